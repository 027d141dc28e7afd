#!/usr/bin/env bash
# Run `make test` N times, each from a fresh clone of this checkout's HEAD, with one core
# kept busy by another process meanwhile, and print the tally (runs passed, and per failing
# test how often it failed). The clones use this checkout's .venv as it is (run `make venv`
# here first; VENV=<dir> for another): it is not set up again from a clone, and the tests
# run with its interpreter by its real path.
#
#   bash scripts/load_suite.sh [N]        # N runs (default 5)
#   LOAD=0 bash scripts/load_suite.sh 3   # without the busy core
#   PYTEST_ARGS='-q -k faults' bash ...   # a part of the suite only
#
# Exit code 0 when every run passed.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
N="${1:-5}"
LOAD="${LOAD:-1}"
VENV="${VENV:-$ROOT/.venv}"
PYTEST_ARGS="${PYTEST_ARGS:--q -p no:cacheprovider}"
WORK="$(mktemp -d -t cob_mpc_load.XXXXXX)"
SPIN_PID=""
cleanup() {
  if [[ -n "$SPIN_PID" ]]; then kill "$SPIN_PID" 2>/dev/null; wait "$SPIN_PID" 2>/dev/null; fi
}
trap cleanup EXIT
if [[ "$LOAD" != "0" ]]; then
  "$VENV/bin/python" -c 'while True: pass' &
  SPIN_PID=$!
  echo "[load_suite] one core kept busy by PID $SPIN_PID"
fi
passed=0
: > "$WORK/failures"
for i in $(seq 1 "$N"); do
  clone="$WORK/run$i"
  git clone -q "$ROOT" "$clone"
  git -C "$clone" checkout -q "$(git -C "$ROOT" rev-parse HEAD)"
  start=$(date +%s)
  # PYTHONPATH: the venv's console scripts import the clone's code (not the editable
  # install). `-o venv`: the venv is used as it is; set up again from the clone it would
  # be re-pointed (editable install) at a clone that is gone afterwards.
  if (cd "$clone" && PYTHONPATH="$clone" \
        make -o venv test VENV="$VENV" PYTEST_ARGS="$PYTEST_ARGS" > "$WORK/run$i.log" 2>&1)
  then
    passed=$((passed + 1)); verdict=passed
  else
    verdict=FAILED
    grep -E '^FAILED ' "$WORK/run$i.log" | sed 's/^FAILED \([^ ]*\).*/\1/' >> "$WORK/failures"
  fi
  rm -rf "$clone"
  echo "[load_suite] run $i/$N: $verdict in $(( $(date +%s) - start )) s" \
       "($(tail -1 "$WORK/run$i.log"))"
done
echo "[load_suite] $passed of $N runs passed (load: $([[ "$LOAD" != "0" ]] && echo one busy core || echo none))"
if [[ -s "$WORK/failures" ]]; then
  echo "[load_suite] failures per test:"
  sort "$WORK/failures" | uniq -c | sort -rn
fi
echo "[load_suite] logs in $WORK"
[[ "$passed" == "$N" ]]
