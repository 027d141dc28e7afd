#!/usr/bin/env python3
"""
Physics benchmark: the controllers on the MuJoCo plant, floor figures side by side.

Runs every controller asked for (any name of the controller registry) through the closed
loop on the MuJoCo plant, on the built-in scenario, random variants of it, sweeps of the
direction of travel phi from 0 to 2 pi at fixed theta (0.3 m/s, 8 s, through the rows of
singular points; with +-0.01 rad of noise at 50 Hz when --noise is given) and the built-in
sweep commands (``cob_mpc_compare --kind sweep --seed N``, --sweep-seeds), and prints
per scenario the floor figures (slip, internal force, slip energy, odometry drift, the
measured-joint residual; ``scrub_energy``, the part of the slip energy the internal force
does) with each controller's ratio against a reference controller, plus the realtime factor
of the physics loop (simulated seconds per wall and per CPU second).
At the end, per controller, the lowest CPU realtime factor of its runs (all of them and the
sweeps alone) against the mark of --target (default 12x).

    python bench/physics.py [--controllers pf,mpc,mpc_route] [--seeds 1,7] [--ref pf]
                            [--thetas 0.79,-0.79] [--noise] [--sweep-seeds 0,1,2,3,4]
                            [--timestep 0.001] [--repeat 1] [--target 12] [--json FILE]
"""

import argparse
import json
import math
import sys
import time

from cob_mpc_base.config import CONTROLLERS, default_config
from cob_mpc_base.evaluation import commands as cm
from cob_mpc_base.evaluation import scenarios as sc
from cob_mpc_base.evaluation.metrics import figures
from cob_mpc_base.evaluation.physics import physical_figures
from cob_mpc_base.model.twist_space import from_sph
from cob_mpc_base.sim.closed_loop import simulate
from cob_mpc_base.tools.compare import available, machine
import numpy as np

KEYS = ('slip_energy', 'scrub_energy', 'slip_long_max', 'slip_long_rms', 'slip_lat_max',
        'slip_lat_rms', 'internal_force_max', 'internal_force_rms', 'odom_drift',
        'fighting_max', 'fighting_rms', 'tracking_rms')


SWEEP_S, SWEEP_SPEED, NOISE = 8.0, 0.3, 0.01


def sweep(cfg, theta, noise=0.0, seed=0, rate=50.0):
    """Return (events, duration): phi swept 0 -> 2 pi at ``theta``, optional phi/theta noise."""
    rng = np.random.default_rng(seed)
    d = cfg.geometry.d_max
    events = []
    for k in range(int(round(SWEEP_S * rate))):
        t = k / rate
        phi = 2 * math.pi * t / SWEEP_S + (rng.uniform(-noise, noise) if noise else 0.0)
        th = theta + (rng.uniform(-noise, noise) if noise else 0.0)
        events.append((t, tuple(float(v) for v in from_sph(SWEEP_SPEED, phi, th, d))))
    return events, SWEEP_S + 1.0


def run(cfg, case, name, timestep, repeat=1):
    """
    Return the figures of one controller on one case, with its realtime factors.

    The run is deterministic: with ``repeat`` > 1 it is run again and the realtime factors
    are the best of the repeats (the least disturbed by other jobs).
    """
    events, switches, targets, duration = case
    wall = cpu = float('inf')
    for _ in range(max(1, repeat)):
        t0, c0 = time.perf_counter(), time.process_time()
        log = simulate(cfg, events, duration=duration, controller=name,
                       plant_model='mujoco', plant_kwargs={'timestep': timestep})
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    fig = figures(log, switches, targets)
    fig.update(physical_figures(log))
    # the part of the slip energy the internal force does (scrubbing; the rest is the creep
    # that carrying the motion needs)
    fig['scrub_energy'] = round(float(np.sum(log.physics['energy_internal'])), 4)
    out = {k: fig[k] for k in KEYS}
    out['time_to_targets'] = fig['time_to_targets']
    out['realtime_factor'] = round(duration / wall, 2)
    out['realtime_factor_cpu'] = round(duration / cpu, 2)
    return out


def cases(cfg, seeds, thetas, noise, sweep_seeds=()):
    """Return [(label, (events, switches, targets, duration))] of the benchmark."""
    out = []
    for label, scen in [('builtin', sc.builtin(cfg))] + [
            (f'seed {s}', sc.random_scenario(int(s), cfg)) for s in seeds]:
        events, switches, targets = sc.sim_inputs(scen)
        out.append((label, (events, switches, targets, scen.duration)))
    for th in thetas:
        events, duration = sweep(cfg, th)
        out.append((f'sweep theta {th:g}', (events, [], [], duration)))
        if noise:
            events, duration = sweep(cfg, th, NOISE, seed=1)
            out.append((f'noisy sweep theta {th:g}', (events, [], [], duration)))
    for seed in sweep_seeds:
        run = cm.sweep(int(seed), cfg)
        events, switches, targets = run.sim_inputs()
        out.append((f'kind sweep {seed}', (events, switches, targets, run.duration)))
    return out


def summary(scenarios, names, target):
    """Print and return each controller's lowest CPU realtime factor (all runs, sweeps)."""
    out = {}
    print(f'\nrealtime factor (CPU), lowest per controller, against {target:g}x:')
    for c in names:
        every = [res[c]['realtime_factor_cpu'] for res in scenarios.values()]
        sweeps = [res[c]['realtime_factor_cpu'] for label, res in scenarios.items()
                  if 'sweep' in label]
        low, low_sweep = min(every), (min(sweeps) if sweeps else None)
        out[c] = {'all': low, 'sweeps': low_sweep}
        text = f'  {c:<12} all runs {low:6.2f}x'
        if low_sweep is not None:
            text += f'   sweeps {low_sweep:6.2f}x'
        print(text + ('   ok' if low >= target else f'   below {target:g}x'))
    return out


def main(argv=None) -> int:
    """Run the benchmark; print the tables; write JSON when asked."""
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--controllers', default=','.join(CONTROLLERS),
                   help='comma-separated controllers (default: all of ' +
                        ', '.join(CONTROLLERS) + ')')
    p.add_argument('--seeds', default='1,7', help='random scenario seeds (default 1,7)')
    p.add_argument('--thetas', default='0.79,-0.79',
                   help='theta of the phi sweeps [rad] (default 0.79,-0.79; empty: none)')
    p.add_argument('--noise', action='store_true',
                   help='also each sweep with +-0.01 rad of noise on phi and theta')
    p.add_argument('--sweep-seeds', default='0,1,2,3,4',
                   help='seeds of the built-in sweep commands (--kind sweep; default '
                        '0,1,2,3,4; empty: none)')
    p.add_argument('--ref', default='pf', help='reference controller of the ratios')
    p.add_argument('--timestep', type=float, default=0.001, help='physics step [s]')
    p.add_argument('--repeat', type=int, default=1,
                   help='runs per controller and case; the realtime factors are the best')
    p.add_argument('--target', type=float, default=12.0,
                   help='realtime factor (CPU) the summary checks each controller against')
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
    seeds = [s for s in args.seeds.split(',') if s.strip()]
    thetas = [float(t) for t in args.thetas.split(',') if t.strip()]
    doc = {'machine': machine(), 'timestep': args.timestep, 'scenarios': {}}
    sweep_seeds = [s for s in args.sweep_seeds.split(',') if s.strip()]
    for label, case in cases(cfg, seeds, thetas, args.noise, sweep_seeds):
        res = {c: run(cfg, case, c, args.timestep, args.repeat) for c in names}
        doc['scenarios'][label] = res
        ref = res.get(args.ref)
        head = f'{label} ({case[3]:.1f} s)'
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
        sys.stdout.flush()
    doc['realtime_cpu_min'] = summary(doc['scenarios'], names, args.target)
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as fh:
            json.dump(doc, fh, indent=2)
            fh.write('\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
