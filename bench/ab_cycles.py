#!/usr/bin/env python3
"""
Per-cycle CPU time of a controller on moving commands, this tree against another, in one process.

The commands of ``bench/cycle_cpu.py`` (``--runs kind:seed,...``: sweeps, teleop, ``turn:``
the node benchmarks' turning command, ...) run through ``sim.simulate`` of both trees (the
other one imported as in ``bench/ab_trees.py``), alternating run by run (the order swapped
every round), each period (``BaseController.update``) timed on its own in thread CPU time.
Prints per kind and tree the median, p99 and max over all rounds, and the median over the
rounds of the paired ratios (this tree / the other) of each figure; checks that both trees
give the same setpoints. On a shared machine this tells apart what fresh processes cannot:
a load hits both trees alike.

    python bench/ab_cycles.py OTHER [--controller mpc_route] [--runs sweep:0,teleop:0,turn:60]
                              [--rounds 6] [--json FILE]
"""

import argparse
import json
from pathlib import Path
import statistics
import sys
import tempfile
import time

from ab_trees import load_other
from cycle_cpu import command_run
import numpy as np

RUNS = 'sweep:0,sweep:1,sweep:2,teleop:0,teleop:1,turn:60'
SAME = ('steer', 'steer_rate', 'drive_rate', 'icm', 'pose', 'twist', 'residual')


def timed(loop, cfg, events, duration: float, controller: str):
    """Return (log, per-cycle thread CPU times [ms]) of one run of a tree's closed loop."""
    per = []
    orig = loop.make_pipeline

    def make(*args, **kwargs):
        bc = orig(*args, **kwargs)
        update = bc.update

        def one(twist, *rest):
            t0 = time.thread_time()
            out = update(twist, *rest)
            per.append(1e3 * (time.thread_time() - t0))
            return out
        bc.update = one
        return bc
    loop.make_pipeline = make
    try:
        log = loop.simulate(cfg, events, duration=duration, controller=controller)
    finally:
        loop.make_pipeline = orig
    return log, per


def figures(per) -> dict:
    """Return median, p99 and max [ms] of per-cycle times."""
    a = np.asarray(per)
    return {'median': float(np.median(a)), 'p99': float(np.percentile(a, 99)),
            'max': float(a.max())}


def compare(other: Path, runs, controller: str, rounds: int) -> dict:
    """Return {kind: figures} of this tree ('this') against ``other`` ('other')."""
    from cob_mpc_base import config
    from cob_mpc_base.sim import closed_loop
    cfg_this = config.default_config()
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        other_config, other_loop = load_other(other, Path(tmp))
        trees = {'this': (config.default_config(), closed_loop),
                 'other': (other_config.default_config(), other_loop)}
        kinds = {}
        for item in runs:
            kind, seed = item.split(':')
            kinds.setdefault(kind, []).append(command_run(kind, int(seed), cfg_this))
        for kind, cruns in kinds.items():
            inputs = []
            for run in cruns:
                events, _, _ = run.sim_inputs()
                inputs.append((events, run.duration))
            same = True
            for events, duration in inputs:                 # warm-up, and the setpoints
                logs = {k: loop.simulate(cfg, events, duration=duration, controller=controller)
                        for k, (cfg, loop) in trees.items()}
                same = same and all(np.array_equal(getattr(logs['this'], f),
                                                   getattr(logs['other'], f), equal_nan=True)
                                    for f in SAME)
            per = {'this': [], 'other': []}
            rnd = {'this': [], 'other': []}
            for i in range(max(1, rounds)):
                for k in ('other', 'this') if i % 2 == 0 else ('this', 'other'):
                    cfg, loop = trees[k]
                    cycles = []
                    for events, duration in inputs:
                        cycles += timed(loop, cfg, events, duration, controller)[1]
                    per[k] += cycles
                    rnd[k].append(figures(cycles))
            ratio = {f: statistics.median(a[f] / b[f] for a, b in zip(rnd['this'], rnd['other']))
                     for f in ('median', 'p99', 'max')}
            out[kind] = {'this': figures(per['this']), 'other': figures(per['other']),
                         'ratio_median_of_rounds': ratio, 'cycles_per_round':
                         len(per['this']) // max(1, rounds), 'same_setpoints': same}
    return out


def main(argv=None) -> int:
    """Entry point."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('other', help='the other tree (a checkout with cob_mpc_base/ in it)')
    ap.add_argument('--controller', default='mpc_route')
    ap.add_argument('--runs', default=RUNS, help='kind:seed,... as bench/cycle_cpu.py')
    ap.add_argument('--rounds', type=int, default=6, help='runs per tree and kind')
    ap.add_argument('--json', help='also write the figures to this file')
    a = ap.parse_args(argv)
    res = compare(Path(a.other), [r for r in a.runs.split(',') if r], a.controller, a.rounds)
    print(f'thread CPU per cycle [ms], {a.controller}, {a.rounds} rounds per tree, alternated')
    print(f'{"kind":<8}{"median":>16}{"p99":>16}{"max":>16}   this/other (median of rounds:'
          f' median, p99, max)  same setpoints')
    for kind, f in res.items():
        t, o, r = f['this'], f['other'], f['ratio_median_of_rounds']
        cols = ''.join(f'{o[k]:>7.3f}->{t[k]:<7.3f}' for k in ('median', 'p99', 'max'))
        print(f"{kind:<8}{cols}   {r['median']:.3f} {r['p99']:.3f} {r['max']:.3f}"
              f"  {f['same_setpoints']}")
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps({'other': a.other, 'controller': a.controller,
                                            'rounds': a.rounds, 'kinds': res}, indent=2) + '\n')
    return 0 if all(f['same_setpoints'] for f in res.values()) else 1


if __name__ == '__main__':
    sys.exit(main())
