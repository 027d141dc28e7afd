#!/usr/bin/env python3
"""
Golden outputs of the closed loop, for refactoring: record them once, check after every step.

    .venv/bin/python scripts/golden.py record DIR     # run logs of every controller
    .venv/bin/python scripts/golden.py check DIR      # the same runs again, compared

Each controller is run through ``simulate`` on the built-in scenario, the Neato bag and
random scenarios; every array of the run log (timing aside) is kept. ``check`` reports the
largest difference per run and exits 1 above ``--tol`` (default 1e-12).
"""

import argparse
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONTROLLERS = ('mpc', 'mpc_route', 'mpc_paper', 'pf')
SEEDS = (1, 7)
BAG = os.path.join(ROOT, 'test', 'data', 'bags', 'neato_person_follower')
SKIP = {'solve_ms', 'cfg', 'events', 'solves'}


def _imports():
    """Return (simulate, default_config, scenarios module, read_velocity) in either layout."""
    try:
        from cob_mpc_base.config import default_config
        from cob_mpc_base.evaluation import scenarios
        from cob_mpc_base.interface.bags import read_velocity
    except ImportError:
        from cob_mpc_base import scenarios
        from cob_mpc_base.bags import read_velocity
        from cob_mpc_base.params import default_config
    from cob_mpc_base.sim import simulate
    return simulate, default_config, scenarios, read_velocity


def runs():
    """Yield (name, run log) for every golden run."""
    simulate, default_config, sc, read_velocity = _imports()
    cfg = default_config()
    inputs = {'builtin': sc.sim_inputs(sc.builtin(cfg))[0]}
    for seed in SEEDS:
        inputs[f'random{seed}'] = sc.sim_inputs(sc.random_scenario(seed, cfg))[0]
    bag = read_velocity(BAG)
    inputs['neato'] = bag.events
    for src, events in inputs.items():
        for ctrl in CONTROLLERS:
            yield f'{src}.{ctrl}', simulate(cfg, events, controller=ctrl)


def arrays(log):
    """Return the run log's arrays by field name."""
    return {k: np.asarray(v, dtype=float) for k, v in vars(log).items() if k not in SKIP}


def main(argv=None) -> int:
    """Record or check the golden runs."""
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('mode', choices=('record', 'check'))
    p.add_argument('dir')
    p.add_argument('--tol', type=float, default=1e-12)
    a = p.parse_args(argv)
    os.makedirs(a.dir, exist_ok=True)
    worst = 0.0
    for name, log in runs():
        path = os.path.join(a.dir, name + '.npz')
        data = arrays(log)
        if a.mode == 'record':
            np.savez(path, **data)
            print(f'{name}: recorded {len(log.t)} cycles')
            continue
        ref = np.load(path)
        diff = 0.0
        for k in ref.files:
            x, y = data[k], ref[k]
            if x.shape != y.shape:
                diff = np.inf
                print(f'  {name}.{k}: shape {x.shape} != {y.shape}')
                continue
            same = (x == y) | (np.isnan(x) & np.isnan(y))
            with np.errstate(invalid='ignore'):
                d = np.where(same, 0.0, np.abs(x - y))
            diff = max(diff, float(d.max(initial=0.0)) if not np.isnan(d).any() else np.inf)
        worst = max(worst, diff)
        print(f'{name}: max |diff| {diff:.3g}')
    if a.mode == 'check':
        print(f'worst {worst:.3g} (tol {a.tol:g})')
        return 0 if worst <= a.tol else 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
