"""
Moving and noisy commands: the figures of each controller on sweeps, noisy holds and steps.

A phi sweep once round at a theta on a row of singular points (0.3 m/s, +-0.01 rad of
jitter at 50 Hz, 8 s; seed 0 is the reference case at theta = 0.79, other seeds vary the
theta, start, direction, speed and time), a held target with the same jitter, and the
built-in steps. Run: ``python bench/hold.py [--seeds N] [--controllers pf,mpc,mpc_route]
[--budget B] [--steps]``. ``--budget`` gives every controller, pf too, the same steering
budget (the pipeline's coordinated desaturation at B rad/s).
"""

import argparse
import json
import math
import random
import sys

from cob_mpc_base.config import default_config
from cob_mpc_base.evaluation import metrics, scenarios
from cob_mpc_base.icm import registry
from cob_mpc_base.model.twist_space import from_sph
from cob_mpc_base.sim.closed_loop import simulate
import numpy as np

RATE = 50.0
NOISE = 0.01


def sweep_events(seed=0, d=0.299):
    """Return (events, duration, theta) of a noisy phi sweep (seed 0: the reference case)."""
    rng = random.Random(1_000_003 + seed)
    if seed == 0:
        theta, phi0, direction, rho, secs = 0.79, 0.0, 1.0, 0.3, 8.0
    else:
        theta = rng.choice((-1.0, 1.0)) * math.pi / 4 + rng.uniform(-0.1, 0.1)
        phi0 = rng.uniform(-math.pi, math.pi)
        direction = rng.choice((-1.0, 1.0))
        rho, secs = rng.uniform(0.2, 0.4), rng.uniform(6.0, 10.0)
    n = int(round(secs * RATE))
    events = []
    for k in range(n):
        phi = phi0 + direction * 2.0 * math.pi * k / max(n - 1, 1)
        tw = from_sph(rho, phi + rng.uniform(-NOISE, NOISE),
                      theta + rng.uniform(-NOISE, NOISE), d)
        events.append((k / RATE, tuple(float(v) for v in tw)))
    events += [(n / RATE + k / RATE, (0.0, 0.0, 0.0)) for k in range(int(RATE))]
    return events, (n + RATE) / RATE, theta


def held_events(phi, theta, rho=0.3, secs=4.0, seed=0, d=0.299):
    """Return the events of one target held with +-NOISE rad of jitter on phi and theta."""
    rng = random.Random(seed)
    n = int(round(secs * RATE))
    return [(k / RATE, tuple(float(v) for v in from_sph(
        rho, phi + rng.uniform(-NOISE, NOISE), theta + rng.uniform(-NOISE, NOISE), d)))
        for k in range(n)]


def equal_budget(budget):
    """Give pf the steering budget the MPCs get from ``mpc.steer_rate_budget`` (bench only)."""
    from cob_mpc_base.pipeline import controller as pipeline
    make = registry.make_icm_controller

    def made(cfg, name=None):
        icm = make(cfg, name)
        if budget > 0 and (name or cfg.controller) == 'pf':
            icm.steer_rate_budget = budget
        return icm

    pipeline.make_icm_controller = made


def row(cfg, name, events, duration, switches=None, targets=None):
    """Return the figures of one run."""
    log = simulate(cfg, events, duration, controller=name)
    f = metrics.figures(log, switches, targets)
    return {k: f[k] for k in ('max_steer_rate', 'reversals', 'min_clearance',
                              'fighting_max', 'tracking_rms', 'limit_violations',
                              'nonfinite', 'time_to_targets')}


def main(argv=None):
    """Print the figures of every controller on the sweeps and a noisy hold."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--seeds', type=int, default=1)
    ap.add_argument('--controllers', default='pf,mpc,mpc_route')
    ap.add_argument('--json', default='')
    ap.add_argument('--budget', type=float, default=None)
    ap.add_argument('--steps', action='store_true')
    a = ap.parse_args(argv)
    cfg = default_config()
    if a.budget is not None:
        cfg = cfg.replace(**{'mpc.steer_rate_budget': a.budget})
        equal_budget(a.budget)
    names = a.controllers.split(',')
    out = {}
    for seed in range(a.seeds):
        ev, dur, th = sweep_events(seed, cfg.geometry.d_max)
        out[f'sweep{seed}'] = {n: row(cfg, n, ev, dur) for n in names}
    out['held'] = {n: row(cfg, n, held_events(0.3, 0.4), 5.0) for n in names}
    if a.steps:
        scn = scenarios.builtin(cfg)
        ev, sw, tg = scenarios.sim_inputs(scn)
        out['steps'] = {n: row(cfg, n, ev, scn.duration, sw, tg) for n in names}
    for case, rows in out.items():
        for n, f in rows.items():
            print(f'{case:8s} {n:10s} steer {f["max_steer_rate"]:6.2f} rev {f["reversals"]:3d}'
                  f' clr {f["min_clearance"]:5.2f} fight {1e3 * f["fighting_max"]:5.1f}'
                  f' track {f["tracking_rms"]:.4f} viol {f["limit_violations"]}'
                  f' nonfin {f["nonfinite"]}'
                  + (f' times {f["time_to_targets"]}' if f['time_to_targets'] else ''))
        sys.stdout.flush()
    if 'pf' in names:
        for n in names:
            if n == 'pf':
                continue
            for key in ('max_steer_rate', 'reversals', 'min_clearance', 'tracking_rms'):
                rs = [rows[n][key] / max(rows['pf'][key], 1e-9)
                      for case, rows in out.items() if case.startswith('sweep')]
                print(f'sweeps {n:10s} {key:15s} x pf: median {np.median(rs):.3f} '
                      f'min {min(rs):.3f} max {max(rs):.3f}')
    if a.json:
        with open(a.json, 'w') as fh:
            json.dump(out, fh, indent=1)


if __name__ == '__main__':
    main()
