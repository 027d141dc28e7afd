#!/usr/bin/env python3
"""
Replay benchmark: the offline replay's realtime factor, controllers side by side.

Runs ``cob_mpc_replay``'s replay (``tools.replay.replay``, nothing written) of a bag
``--repeat`` times per controller, the controllers interleaved run by run so that a load
on the machine hits them alike, and prints per controller the median, min and max of
``realtime_factor`` (simulated seconds per wall second of the control loop: pipeline,
ICM controller and the plant model at 100 Hz; reading the bag and the one-time start-up
excluded, as the tool reports it), the median of ``realtime_factor_cpu`` (the same on the
process's CPU time, which other jobs on a busy machine disturb far less), the microseconds
per 50 Hz cycle and each controller's time relative to the first one in the same run.

    python bench/replay.py [--bag DIR] [--controllers mpc_route,mpc,pf] [--repeat 5]
                           [--json FILE]
"""

import argparse
import json
from pathlib import Path
import statistics
import sys

from cob_mpc_base.tools.compare import machine
from cob_mpc_base.tools.replay import replay

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_BAG = ROOT / 'test' / 'data' / 'bags' / 'neato_person_follower'


def run(bag, controllers, repeat):
    """Return {controller: [metrics of each run]} (runs interleaved over controllers)."""
    for c in controllers:                  # warm up: imports, the route planner's table
        replay(bag, controller=c, png=False)
    runs = {c: [] for c in controllers}
    for _ in range(repeat):
        for c in controllers:
            runs[c].append(replay(bag, controller=c, png=False)['metrics'])
    return runs


def summary(runs):
    """Return the figures per controller (median, min, max realtime factor; us/cycle)."""
    out = {}
    base = None
    for c, ms in runs.items():
        rtf = [m['realtime_factor'] for m in ms]
        cpu = [m['realtime_factor_cpu'] for m in ms]
        us = [1e6 * m['wall_s']['simulate'] / m['ticks'] for m in ms]
        med_us = statistics.median(us)
        base = base or med_us
        out[c] = {'realtime_factor_median': round(statistics.median(rtf), 1),
                  'realtime_factor_min': round(min(rtf), 1),
                  'realtime_factor_max': round(max(rtf), 1),
                  'realtime_factor_cpu_median': round(statistics.median(cpu), 1),
                  'us_per_cycle_median': round(med_us, 1),
                  'time_vs_first': round(med_us / base, 3),
                  'limit_violations': max(m['limit_violations'] for m in ms),
                  'nonfinite': max(m['nonfinite'] for m in ms),
                  'ticks': ms[0]['ticks'], 'duration_s': ms[0]['duration_s']}
    return out


def main(argv=None) -> int:
    """Entry point."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--bag', default=str(DEFAULT_BAG), help='bag to replay (the Neato one)')
    ap.add_argument('--controllers', default='mpc_route,mpc,pf',
                    help='comma-separated controllers (first one: the reference of ratios)')
    ap.add_argument('--repeat', type=int, default=5, help='runs per controller')
    ap.add_argument('--json', help='also write the figures to this file')
    a = ap.parse_args(argv)
    controllers = [c for c in a.controllers.split(',') if c]
    res = summary(run(a.bag, controllers, max(1, a.repeat)))
    doc = {'bag': a.bag, 'repeat': a.repeat, 'machine': machine(), 'controllers': res}
    print(f"bag {Path(a.bag).name}: {next(iter(res.values()))['duration_s']:.1f} s simulated, "
          f'{a.repeat} runs per controller, interleaved')
    print(f"{'controller':<12}{'rtf median':>11}{'min':>8}{'max':>8}{'cpu rtf':>9}"
          f"{'us/cycle':>10}{'time x':>8}{'viol':>6}{'nonfin':>7}")
    for c, f in res.items():
        print(f"{c:<12}{f['realtime_factor_median']:>11.1f}{f['realtime_factor_min']:>8.1f}"
              f"{f['realtime_factor_max']:>8.1f}{f['realtime_factor_cpu_median']:>9.1f}"
              f"{f['us_per_cycle_median']:>10.1f}"
              f"{f['time_vs_first']:>8.3f}{f['limit_violations']:>6}{f['nonfinite']:>7}")
    m = doc['machine']
    print(f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, numpy {m['numpy']}")
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps(doc, indent=2) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
