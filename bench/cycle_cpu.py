#!/usr/bin/env python3
"""
Per-cycle CPU time of a controller on command files, and a check that its setpoints stay.

Runs ``sim.simulate`` on built-in command files (``--runs kind:seed,...``; ``steps:-1`` is
the built-in scenario) and prints per kind the median, p99, max and mean CPU time
(``time.process_time``) of one controller period (``BaseController.update``), after one
warm-up run (``--cold``: none, so the first run of a fresh process is timed, its caches
empty, as in a node that has just started). Two kinds more are the commands of the node
benchmarks, run offline: ``turn:SECONDS``, the command of bench/tick_cpu.py (0.25 m/s and
0.1 rad/s, its direction of travel turning at 0.5 rad/s, 50 Hz), and ``rest:TRIALS``, the
trials of bench/latency.py (from rest, 0.2 m/s ahead for 0.1 s, then zero for 0.9 s); for
``rest`` the cycles that take each step are also given alone (``rest-step``: the work the
latency trial waits for). ``--record DIR`` keeps the per-cycle setpoints and the plant's motion of
every run, ``--check DIR`` compares them with a recorded set and exits 1 on any
difference (speed work must leave them bit for bit). Compare two trees by running this
in fresh processes, the trees interleaved (the machine's load hits both alike).

    python bench/cycle_cpu.py [--controller mpc_route] [--runs sweep:0,teleop:0,steps:-1]
                              [--repeat 1] [--cold] [--record DIR | --check DIR]
    python bench/cycle_cpu.py --runs turn:60,rest:100
"""

import argparse
import math
import os
import statistics
import sys
import time

from cob_mpc_base.config import default_config
from cob_mpc_base.evaluation import commands as cm
from cob_mpc_base.sim import closed_loop
import numpy as np

RUNS = 'sweep:0,sweep:1,sweep:2,teleop:0,teleop:1,steps:-1,steps:1'
KEYS = ('steer', 'steer_rate', 'drive_rate', 'icm', 'target', 'scale', 'clearance',
        'iterations', 'aligning', 'limited', 'guarded', 'plant_steer', 'pose', 'twist',
        'residual')


TURN_TWIST = (0.25, 0.0, 0.1)   # bench/tick_cpu.py's command, turning at TURN_RATE
TURN_RATE = 0.5                 # rad/s
REST_STEP = (0.2, 0.0, 0.0)     # bench/latency.py's step from rest
REST_ON, REST_OFF = 0.1, 0.9    # s: the step, then zero until at rest


def turn_run(seconds: float) -> cm.CommandRun:
    """Return the command of bench/tick_cpu.py for ``seconds``: a twist whose direction turns."""
    events = []
    vx, vy, w = TURN_TWIST
    for k in range(int(round(seconds * cm.RATE))):
        a = TURN_RATE * k / cm.RATE
        c, s = math.cos(a), math.sin(a)
        events.append((k / cm.RATE, (c * vx - s * vy, s * vx + c * vy, w)))
    return cm.CommandRun(f'turn{seconds:g}', 'turn', tuple(events), float(seconds))


def rest_run(trials: int) -> cm.CommandRun:
    """Return the trials of bench/latency.py: from rest, a step ahead, then zero."""
    events, period = [], REST_ON + REST_OFF
    for i in range(trials):
        events += [(i * period, REST_STEP), (i * period + REST_ON, (0.0, 0.0, 0.0))]
    return cm.CommandRun(f'rest{trials}', 'rest', tuple(events), trials * period)


def command_run(kind: str, seed: int, cfg):
    """Return the command run of kind and seed (``steps`` seed -1: the built-in one)."""
    if kind == 'steps':
        return cm.steps(None if seed < 0 else seed, cfg)
    if kind == 'turn':
        return turn_run(seed)
    if kind == 'rest':
        return rest_run(seed)
    return cm.make_kind(kind, seed, cfg)


def timed_run(cfg, run, controller: str, steps: list = None):
    """
    Return (run log, per-cycle CPU times [ms]) of one closed-loop run.

    ``steps``: if given, the indices of the cycles whose twist differs from the last
    cycle's and is not zero (a new command taken) are appended to it.
    """
    per = []
    last = [(0.0, 0.0, 0.0)]
    orig = closed_loop.make_pipeline

    def make(*args, **kwargs):
        bc = orig(*args, **kwargs)
        update = bc.update

        def timed(twist):
            if steps is not None:
                tw = tuple(float(v) for v in (twist or (0.0, 0.0, 0.0)))
                if tw != last[0] and any(tw):
                    steps.append(len(per))
                last[0] = tw
            t0 = time.process_time()
            out = update(twist)
            per.append(1e3 * (time.process_time() - t0))
            return out
        bc.update = timed
        return bc
    closed_loop.make_pipeline = make
    try:
        events, _, _ = run.sim_inputs()
        log = closed_loop.simulate(cfg, events, duration=run.duration, controller=controller)
    finally:
        closed_loop.make_pipeline = orig
    return log, per


def largest_difference(a: np.ndarray, b: np.ndarray) -> float:
    """Return max |a - b| (inf on a shape change; equal values, inf and NaN alike, are 0)."""
    if a.shape != b.shape:
        return float('inf')
    same = (a == b) | (np.isnan(a) & np.isnan(b))
    with np.errstate(invalid='ignore'):
        d = np.where(same, 0.0, np.abs(a - b))
    return float(np.where(np.isnan(d), np.inf, d).max()) if d.size else 0.0


def main(argv=None) -> int:
    """Run the benchmark; see the module docstring."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--controller', default='mpc_route')
    ap.add_argument('--runs', default=RUNS,
                    help='kind:seed,... (steps:-1: built-in; turn:SECONDS, rest:TRIALS)')
    ap.add_argument('--repeat', type=int, default=1, help='timed runs per file')
    ap.add_argument('--record', metavar='DIR', help='keep the setpoints of every run here')
    ap.add_argument('--check', metavar='DIR', help='compare the setpoints with DIR')
    ap.add_argument('--cold', action='store_true',
                    help='no warm-up run: time the first run of the process (empty caches)')
    a = ap.parse_args(argv)
    cfg = default_config()
    times, worst = {}, 0.0
    for item in [r for r in a.runs.split(',') if r]:
        kind, seed = item.split(':')
        run = command_run(kind, int(seed), cfg)
        if not a.cold:
            log, _ = timed_run(cfg, run, a.controller)      # warm-up (the grid tables)
        for _ in range(max(1, a.repeat)):
            steps = []
            log, per = timed_run(cfg, run, a.controller, steps)
            times.setdefault(kind, []).extend(per)
            if kind == 'rest':
                times.setdefault('rest-step', []).extend(per[i] for i in steps)
        data = {k: np.asarray(getattr(log, k), dtype=float) for k in KEYS}
        name = f'{a.controller}.{kind}{seed}.npz'
        if a.record:
            os.makedirs(a.record, exist_ok=True)
            np.savez(os.path.join(a.record, name), **data)
        if a.check:
            ref = np.load(os.path.join(a.check, name))
            diff = max(largest_difference(data[k], ref[k]) for k in KEYS)
            worst = max(worst, diff)
            print(f'{kind} {seed}: max |diff| {diff:g}')
    print(f'{"kind":9s} {"median ms":>10s} {"p99 ms":>8s} {"max ms":>8s} {"mean ms":>8s} '
          f'{"cycles":>7s}')
    for kind, per in times.items():
        arr = np.array(per)
        print(f'{kind:9s} {statistics.median(per):10.3f} {np.percentile(arr, 99):8.3f} '
              f'{arr.max():8.3f} {arr.mean():8.3f} {len(per):7d}')
    if a.check:
        print(f'worst {worst:g}')
        return 1 if worst > 0.0 else 0
    return 0


if __name__ == '__main__':
    sys.exit(main())
