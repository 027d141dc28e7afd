#!/usr/bin/env python3
"""
CPU time per cycle of the bag replay's closed loop, this tree against another, in one process.

Copies the other tree's package (``OTHER/cob_mpc_base``; its imports are relative) into a
temporary directory as ``cob_mpc_base_other``, imports both, and runs ``sim.simulate`` on
the bag's commands (plus 2 s of stop, as the replay tool) with each in turn, alternating
run by run (the order swapped every round), so that a load on the machine hits both alike:
on a shared machine this tells a few per cent apart where fresh processes per tree swing
by 10-20 %. Prints per controller the median and minimum thread CPU time per 50 Hz cycle
of each tree, the median of the paired ratios (this tree / the other) and the realtime
factors on CPU time at the minimum; checks that both give the same setpoints.

    python bench/ab_trees.py OTHER [--controllers mpc_route,mpc,pf] [--rounds 10]
                             [--bag DIR] [--json FILE]
"""

import argparse
import importlib
import json
from pathlib import Path
import shutil
import statistics
import sys
import tempfile
import time

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_BAG = ROOT / 'test' / 'data' / 'bags' / 'neato_person_follower'
TAIL_S = 2.0
SAME = ('steer', 'steer_rate', 'drive_rate', 'icm', 'pose', 'twist', 'residual')


def load_other(other: Path, where: Path):
    """Import ``other/cob_mpc_base`` as ``cob_mpc_base_other`` (copied into ``where``)."""
    shutil.copytree(other / 'cob_mpc_base', where / 'cob_mpc_base_other',
                    ignore=shutil.ignore_patterns('__pycache__'))
    sys.path.insert(0, str(where))
    return (importlib.import_module('cob_mpc_base_other.config'),
            importlib.import_module('cob_mpc_base_other.sim.closed_loop'))


def compare(other: Path, bag: str, controllers, rounds: int):
    """Return {controller: figures} of this tree ('this') against ``other`` ('other')."""
    from cob_mpc_base import config
    from cob_mpc_base.interface.bags import read_velocity
    from cob_mpc_base.sim import closed_loop
    events = read_velocity(bag).events
    duration = (max(t for t, _ in events) if events else 0.0) + TAIL_S
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        other_config, other_loop = load_other(other, Path(tmp))
        trees = {'this': (config.default_config(), closed_loop.simulate),
                 'other': (other_config.default_config(), other_loop.simulate)}
        for c in controllers:
            logs = {k: sim(cfg, events, duration=duration, controller=c)    # warm up
                    for k, (cfg, sim) in trees.items()}
            same = all(np.array_equal(getattr(logs['this'], k), getattr(logs['other'], k),
                                      equal_nan=True) for k in SAME)
            per = {'this': [], 'other': []}
            for i in range(max(1, rounds)):
                for k in ('other', 'this') if i % 2 == 0 else ('this', 'other'):
                    cfg, sim = trees[k]
                    t0 = time.thread_time()
                    log = sim(cfg, events, duration=duration, controller=c)
                    per[k].append(1e6 * (time.thread_time() - t0) / len(log.t))
            ratios = [a / b for a, b in zip(per['this'], per['other'])]
            cycle_s = float(logs['this'].cfg.period)
            out[c] = {'us_per_cycle_median': {k: round(statistics.median(v), 1)
                                              for k, v in per.items()},
                      'us_per_cycle_min': {k: round(min(v), 1) for k, v in per.items()},
                      'ratio_this_to_other_median': round(statistics.median(ratios), 3),
                      'cpu_rtf_at_min': {k: round(cycle_s * 1e6 / min(v), 1)
                                         for k, v in per.items()},
                      'same_setpoints': same}
    return out


def main(argv=None) -> int:
    """Entry point."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('other', help='the other tree (a checkout with cob_mpc_base/ in it)')
    ap.add_argument('--controllers', default='mpc_route,mpc,pf', help='comma-separated')
    ap.add_argument('--rounds', type=int, default=10, help='runs per tree and controller')
    ap.add_argument('--bag', default=str(DEFAULT_BAG), help='bag to replay (the Neato one)')
    ap.add_argument('--json', help='also write the figures to this file')
    a = ap.parse_args(argv)
    controllers = [c for c in a.controllers.split(',') if c]
    res = compare(Path(a.other), a.bag, controllers, a.rounds)
    print(f'thread CPU per 50 Hz cycle [us], {a.rounds} runs per tree, alternated')
    print(f"{'controller':<12}{'this':>8}{'other':>8}{'min this':>10}{'min other':>11}"
          f"{'this/other':>12}{'cpu rtf this':>14}{'other':>7}  same setpoints")
    for c, f in res.items():
        m, lo, rtf = f['us_per_cycle_median'], f['us_per_cycle_min'], f['cpu_rtf_at_min']
        print(f"{c:<12}{m['this']:>8.1f}{m['other']:>8.1f}{lo['this']:>10.1f}"
              f"{lo['other']:>11.1f}{f['ratio_this_to_other_median']:>12.3f}"
              f"{rtf['this']:>13.0f}x{rtf['other']:>6.0f}x  {f['same_setpoints']}")
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps({'other': a.other, 'rounds': a.rounds,
                                            'controllers': res}, indent=2) + '\n')
    return 0 if all(f['same_setpoints'] for f in res.values()) else 1


if __name__ == '__main__':
    sys.exit(main())
