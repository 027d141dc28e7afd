#!/usr/bin/env python3
"""
The MPC's tuning against the paper's values, one departure at a time.

The paper gives N = 16, a 20 ms step, K = 0.065, an ICM speed of 1 rad/s and, in its figure
3, a potential of gain about 6-8, radius r0 = 1.4 in an ellipse a = 0.5, b = 0.15; its
weights Q and R are not legible. This script runs the closed loop of ``mpc`` and
``mpc_route`` on the built-in scenario and random ones (``--seeds``) with the package's
defaults and with each of the paper's values put back alone (and all of them together),
and prints per variant (``--budget 0``: without the steering budget, which otherwise caps
the peak steer rate of every variant alike) the medians over the scenarios of: the
slowest target's time against PF's (same run, PF at its defaults), max steer rate,
reversals, closest approach to a singular point (normalised in the paper's ellipse),
tracking RMS, and the count of targets not reached and of limit violations.

    python bench/paper_tuning.py [--seeds 1,2,3] [--controllers mpc,mpc_route] [--budget B]
        [--json FILE]
"""

import argparse
import json

from cob_mpc_base.config import default_config
from cob_mpc_base.evaluation import metrics, scenarios as sc
from cob_mpc_base.sim.closed_loop import simulate
from cob_mpc_base.tools.compare import machine
import numpy as np

PAPER = {'mpc.k_rep': 7.0, 'mpc.r0': 1.4, 'mpc.b': 0.15, 'mpc.rdot_max': 1.0}
VARIANTS = [('defaults', {})] + [(f'{k} = {v}', {k: v}) for k, v in PAPER.items()] + [
    ('paper k, r0, b', {k: PAPER[k] for k in ('mpc.k_rep', 'mpc.r0', 'mpc.b')}),
    ('all four', dict(PAPER)),
    ('equal gains 10/10', {'mpc.q_theta': 50.0})]


def run(cfg, scenario, controller):
    """Return the figures of one closed-loop run."""
    events, switches, targets = sc.sim_inputs(scenario)
    log = simulate(cfg, events, duration=scenario.duration, controller=controller)
    return metrics.figures(log, switches, targets)


def slowest_ratio(fig, base):
    """Return the slowest ratio of time to a target against PF's (None if one is missed)."""
    r = [a / b for a, b in zip(fig['time_to_targets'], base['time_to_targets'])
         if a is not None and b]
    return max(r) if len(r) == len(fig['time_to_targets']) else None


def main(argv=None) -> int:
    """Run the variants and print the table."""
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--seeds', default='1,2,3', help='random scenarios besides the built-in')
    p.add_argument('--controllers', default='mpc,mpc_route')
    p.add_argument('--budget', type=float,
                   help='mpc.steer_rate_budget of every run (default: the configured; 0 = off, '
                        'so the peak steer rates are those of the method, not of the cap)')
    p.add_argument('--json', help='write the figures to this file')
    a = p.parse_args(argv)
    cfg = default_config()
    if a.budget is not None:
        cfg = cfg.replace(**{'mpc.steer_rate_budget': a.budget})
    scenarios = [sc.builtin(cfg)] + [sc.random_scenario(int(s), cfg)
                                     for s in a.seeds.split(',') if s]
    base = [run(cfg, s, 'pf') for s in scenarios]
    out = {}
    print(f'{len(scenarios)} scenarios (built-in, seeds {a.seeds}); medians; time: slowest '
          f'target against PF; steering budget {cfg.mpc.steer_rate_budget:g} rad/s')
    print(f'{"controller":10s} {"variant":28s} time   max sr  rev  clear  track   '
          'missed viol')
    for ctrl in a.controllers.split(','):
        for label, over in VARIANTS:
            c = cfg.replace(**over) if over else cfg
            figs = [run(c, s, ctrl) for s in scenarios]
            times = [slowest_ratio(f, b) for f, b in zip(figs, base)]
            row = {
                'time_vs_pf': float(np.median([t for t in times if t is not None]))
                if any(t is not None for t in times) else None,
                'max_steer_rate': float(np.median([f['max_steer_rate'] for f in figs])),
                'reversals': float(np.median([f['reversals'] for f in figs])),
                'min_clearance': float(np.median([f['min_clearance'] for f in figs])),
                'tracking_rms': float(np.median([f['tracking_rms'] for f in figs])),
                'missed': int(sum(t is None for f in figs for t in f['time_to_targets'])),
                'violations': int(sum(f['limit_violations'] for f in figs))}
            out[f'{ctrl}: {label}'] = row
            t = '-' if row['time_vs_pf'] is None else f'{row["time_vs_pf"]:.2f}'
            print(f'{ctrl:10s} {label:28s} {t:6s} {row["max_steer_rate"]:<7.3f} '
                  f'{row["reversals"]:<4.0f} {row["min_clearance"]:<6.3f} '
                  f'{row["tracking_rms"]:<7.4f} {row["missed"]:<6d} {row["violations"]}')
    if a.json:
        with open(a.json, 'w', encoding='utf-8') as fh:
            json.dump({'budget': cfg.mpc.steer_rate_budget, 'variants': out,
                       'machine': machine()}, fh, indent=2)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
