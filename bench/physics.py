#!/usr/bin/env python3
"""
Physics benchmark: the controllers on the MuJoCo plant, floor figures side by side.

Runs every controller asked for (any name of the controller registry) through the closed
loop on the MuJoCo plant, on the built-in scenario and on random variants of it, and prints
per scenario the floor figures (slip, internal force, slip energy, odometry drift, the
measured-joint residual) with each controller's ratio against a reference controller, plus
the realtime factor of the physics loop (simulated seconds per wall and per CPU second).

    python bench/physics.py [--controllers pf,mpc,mpc_route] [--seeds 1,7] [--ref pf]
                            [--timestep 0.001] [--json FILE]
"""

import argparse
import json
import sys
import time

from cob_mpc_base.config import CONTROLLERS, default_config
from cob_mpc_base.evaluation import scenarios as sc
from cob_mpc_base.evaluation.metrics import figures
from cob_mpc_base.evaluation.physics import physical_figures
from cob_mpc_base.sim.closed_loop import simulate
from cob_mpc_base.tools.compare import available, machine

KEYS = ('slip_energy', 'slip_long_max', 'slip_long_rms', 'slip_lat_max', 'slip_lat_rms',
        'internal_force_max', 'internal_force_rms', 'odom_drift', 'fighting_max',
        'fighting_rms', 'tracking_rms')


def run(cfg, scenario, name, timestep):
    """Return the figures of one controller on one scenario, with its realtime factors."""
    events, switches, targets = sc.sim_inputs(scenario)
    t0, c0 = time.perf_counter(), time.process_time()
    log = simulate(cfg, events, duration=scenario.duration, controller=name,
                   plant_model='mujoco', plant_kwargs={'timestep': timestep})
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    fig = figures(log, switches, targets)
    fig.update(physical_figures(log))
    out = {k: fig[k] for k in KEYS}
    out['time_to_targets'] = fig['time_to_targets']
    out['realtime_factor'] = round(scenario.duration / wall, 2)
    out['realtime_factor_cpu'] = round(scenario.duration / cpu, 2)
    return out


def main(argv=None) -> int:
    """Run the benchmark; print the tables; write JSON when asked."""
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--controllers', default=','.join(CONTROLLERS),
                   help='comma-separated controllers (default: all of ' +
                        ', '.join(CONTROLLERS) + ')')
    p.add_argument('--seeds', default='1,7', help='random scenario seeds (default 1,7)')
    p.add_argument('--ref', default='pf', help='reference controller of the ratios')
    p.add_argument('--timestep', type=float, default=0.001, help='physics step [s]')
    p.add_argument('--json', help='write the figures to this file')
    args = p.parse_args(argv)
    cfg = default_config()
    names = []
    for c in [c.strip() for c in args.controllers.split(',') if c.strip()]:
        why = available(cfg, c) if c in CONTROLLERS else 'not a known controller'
        if why is None:
            names.append(c)
        else:
            print(f'note: {c} left out ({why})', file=sys.stderr)
    scenarios = [('builtin', sc.builtin(cfg))]
    scenarios += [(f'seed {s}', sc.random_scenario(int(s), cfg))
                  for s in args.seeds.split(',') if s.strip()]
    doc = {'machine': machine(), 'timestep': args.timestep, 'scenarios': {}}
    for label, scen in scenarios:
        res = {c: run(cfg, scen, c, args.timestep) for c in names}
        doc['scenarios'][label] = res
        ref = res.get(args.ref)
        head = f'{label} ({scen.duration:.1f} s)'
        cols = []
        for c in names:
            cols.append(c)
            if ref is not None and c != args.ref:
                cols.append('x' + args.ref)
        print(f'\n{head:<22}' + ''.join(f'{c:>12}' for c in cols))
        for k in KEYS + ('realtime_factor', 'realtime_factor_cpu'):
            row = f'{k:<22}'
            for c in names:
                v = res[c][k]
                row += f'{v:>12.4g}'
                if ref is not None and c != args.ref:
                    r = v / ref[k] if ref[k] else float('nan')
                    row += f'{r:>12.3f}'
            print(row)
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as fh:
            json.dump(doc, fh, indent=2)
            fh.write('\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
