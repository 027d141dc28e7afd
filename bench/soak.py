#!/usr/bin/env python3
"""
Soak: an hour of simulated time through the core and the plant, random commands of every kind.

The pipeline (``BaseController``) at 50 Hz and the plant model at 100 Hz (10 ms transport
delay), for ``--cycles`` control periods (180 000 = 1 h), with commands drawn at random
segment by segment: steps (feasible and far beyond the limits), sweeps of the direction,
teleop noise, zero, none (a timed-out command), non-finite values, lost feedback and
restarts from the measured angles. Odometry is integrated from the plant's measured joints
as the node does it (with measurement noise: ``--noise-steer``, ``--noise-rate``).
Reported (and checked with ``--check``, exit 1 on a miss):

- limit violations of the setpoints (rates; rate changes per period) and non-finite values:
  must be 0; the largest rigid-fit residual of the commands (all wheels on one ICM);
- odometry against the plant's true pose: the largest position error per metre travelled
  over windows of ``--odom-window`` s (from the true pose at the window's start);
- growth: the median time per cycle and the resident memory over the first and the last
  10 000 cycles (ratio last / first), the resident memory after every 10 000 cycles, and
  how full the route's bounded caches of grid cells are then (``route_cells_cached``: the
  4 x 4 node neighbourhoods of the cells the ICM visited, 4096 per grid at most, kept for
  the planner; they fill while the ICM winds round the extended space, then hold steady).

    python bench/soak.py [--cycles 180000] [--controller mpc_route] [--seed 1] [--json FILE]
"""

import argparse
import gc
import json
import math
from pathlib import Path
import statistics
import sys
import time

from cob_mpc_base.config import default_config
from cob_mpc_base.icm.route.grid import Grid
from cob_mpc_base.model import kinematics as kin
from cob_mpc_base.model.odometry import Odometry
from cob_mpc_base.model.plant import Plant
from cob_mpc_base.pipeline.controller import BaseController
from cob_mpc_base.tools.compare import machine
import numpy as np

WINDOW = 10000


def rss_mb() -> float:
    """Return the resident memory of this process [MB] (Linux /proc)."""
    for line in Path('/proc/self/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024.0
    return math.nan


def segments(rng):
    """Yield (kind, parameters, cycles) forever: commands of every kind."""
    kinds = ['step', 'step', 'huge', 'sweep', 'noise', 'zero', 'none', 'nan', 'lost',
             'reset']
    while True:
        kind = kinds[rng.integers(len(kinds))]
        n = int(rng.integers(10, 300))
        if kind == 'step':
            p = (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-3, 3))
        elif kind == 'huge':
            p = tuple(rng.uniform(-50, 50, 3))
        elif kind == 'sweep':
            p = (rng.uniform(0.05, 0.5), rng.uniform(-3, 3), rng.uniform(-1, 1))
        elif kind == 'noise':
            p = (rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(0.01, 0.3))
        else:
            p = ()
        yield kind, p, n


def route_cells_cached() -> int:
    """Return how many grid cells the route's grids hold in their caches (0 without)."""
    return sum(o.cells_cached() for o in gc.get_objects() if isinstance(o, Grid))


def run(cycles, controller, seed, odom_window, noise=(0.002, 0.02)):
    """Run the soak; return the figures."""
    cfg = default_config().replace(controller=controller)
    g, lim, dt = cfg.geometry, cfg.limits, cfg.period
    ctrl = BaseController(cfg)
    plant = Plant(g, lim, dt=0.01, delay=0.01, noise_steer=noise[0], noise_rate=noise[1],
                  seed=seed)
    odo = Odometry(g)
    rng = np.random.default_rng(seed)
    rate_lim = lim.rate_vector(g.n) * (1 + 1e-9)
    acc_lim = lim.acc_vector(g.n) * dt * (1 + 1e-9)
    last = np.zeros(2 * g.n)
    violations = nonfinite = 0
    worst_res = 0.0
    times, rss, cells = np.empty(cycles), [], []  # preallocated: the bench's own memory flat
    odo_err, travelled = [], 0.0
    win_start = None
    gen = segments(rng)
    kind, p, n = next(gen)
    k_seg = 0
    for k in range(cycles):
        if k_seg >= n:
            kind, p, n = next(gen)
            k_seg = 0
        fb = True
        if kind in ('step', 'huge'):
            tw = p
        elif kind == 'sweep':
            a = p[1] * dt * k_seg
            tw = (p[0] * math.cos(a), p[0] * math.sin(a), p[2])
        elif kind == 'noise':
            tw = tuple(np.array(p[:2] + (0.0,)) + rng.normal(0.0, p[2], 3))
        elif kind == 'zero':
            tw = (0.0, 0.0, 0.0)
        elif kind == 'nan':
            tw = (math.nan, 0.2, 0.0)
        elif kind == 'lost':
            tw, fb = (0.3, 0.1, 0.0), False
        else:
            tw = None
        if kind == 'reset' and k_seg == 0 and ctrl.at_rest:
            ctrl.reset(plant.steer)
        k_seg += 1
        t0 = time.perf_counter()
        out = ctrl.update(tw, fb)
        times[k] = time.perf_counter() - t0
        c = out.command
        rates = np.r_[c.steer_rate, c.drive_rate]
        if not (np.all(np.isfinite(rates)) and np.all(np.isfinite(c.steer))):
            nonfinite += 1
        if np.any(np.abs(rates) > rate_lim) or np.any(np.abs(rates - last) > acc_lim):
            violations += 1
        last = rates
        v_c = g.radius * (c.drive_rate - g.f * c.steer_rate)
        worst_res = max(worst_res, float(kin.rigid_fit(g, c.steer, v_c)[1]))
        plant.command(c.steer, c.steer_rate, c.drive_rate)
        for _ in range(2):
            plant.advance()
            st = plant.state()
            x0 = odo.pose.copy()
            odo.update(st.steer, st.steer_rate, st.drive_rate, 0.01)
            travelled += float(np.hypot(*(odo.pose[:2] - x0[:2])))
        # odometry windows: error of the odometry's displacement against the true one
        if win_start is None or plant.t - win_start[0] >= odom_window:
            if win_start is not None and win_start[3] < travelled - 0.5:
                d_true = plant.pose[:2] - win_start[1][:2]
                d_odo = odo.pose[:2] - win_start[2][:2]
                # both rotated into the frame of the window's start
                ct, st_ = math.cos(win_start[1][2]), math.sin(win_start[1][2])
                co, so = math.cos(win_start[2][2]), math.sin(win_start[2][2])
                tl = np.array([ct * d_true[0] + st_ * d_true[1],
                               -st_ * d_true[0] + ct * d_true[1]])
                ol = np.array([co * d_odo[0] + so * d_odo[1], -so * d_odo[0] + co * d_odo[1]])
                odo_err.append(float(np.hypot(*(tl - ol))) / (travelled - win_start[3]))
            win_start = (plant.t, plant.pose.copy(), odo.pose.copy(), travelled)
        if k % WINDOW == 0 or k == cycles - 1:
            rss.append(rss_mb())
            cells.append(route_cells_cached())
    first, lastw = times[:WINDOW].tolist(), times[-WINDOW:].tolist()
    return {
        'cycles': cycles, 'simulated_s': cycles * dt, 'controller': controller, 'seed': seed,
        'limit_violations': violations, 'nonfinite': nonfinite,
        'max_command_residual_mps': worst_res,
        'travelled_m': travelled,
        'odom_window_s': odom_window, 'noise_steer': noise[0], 'noise_rate': noise[1],
        'odom_error_per_m_max': max(odo_err) if odo_err else None,
        'odom_error_per_m_median': statistics.median(odo_err) if odo_err else None,
        'us_per_cycle_first': 1e6 * statistics.median(first),
        'us_per_cycle_last': 1e6 * statistics.median(lastw),
        'cycle_time_growth': statistics.median(lastw) / statistics.median(first),
        'rss_mb_first': rss[1] if len(rss) > 1 else rss[0], 'rss_mb_last': rss[-1],
        'rss_growth_mb': rss[-1] - (rss[1] if len(rss) > 1 else rss[0]),
        'rss_mb_windows': [round(v, 2) for v in rss],
        'route_cells_cached': cells,
        'machine': machine(),
    }


def main(argv=None):
    """Command line entry point."""
    ap = argparse.ArgumentParser(description='Soak of the core and the plant model.')
    ap.add_argument('--cycles', type=int, default=180000)
    ap.add_argument('--controller', default='mpc_route')
    ap.add_argument('--seed', type=int, default=1)
    ap.add_argument('--odom-window', type=float, default=10.0)
    ap.add_argument('--noise-steer', type=float, default=0.002,
                    help='std dev of the measured steer angles [rad]')
    ap.add_argument('--noise-rate', type=float, default=0.02,
                    help='std dev of the measured joint rates [rad/s]')
    ap.add_argument('--json', default=None)
    ap.add_argument('--check', action='store_true',
                    help='exit 1 on a limit violation, a non-finite value, a residual above '
                         '1e-9 m/s, odometry error above 1 %% per metre or growth above 1.2x')
    a = ap.parse_args(argv)
    if a.cycles < 2 * WINDOW:
        ap.error(f'--cycles must be at least {2 * WINDOW}')
    t0 = time.monotonic()
    f = run(a.cycles, a.controller, a.seed, a.odom_window, (a.noise_steer, a.noise_rate))
    f['wall_s'] = time.monotonic() - t0
    for k, v in f.items():
        if k != 'machine':
            print(f'{k:28s} {v}')
    if a.json:
        Path(a.json).write_text(json.dumps(f, indent=2))
    ok = (f['limit_violations'] == 0 and f['nonfinite'] == 0
          and f['max_command_residual_mps'] <= 1e-9
          and (f['odom_error_per_m_max'] or 0.0) <= 0.01
          and f['cycle_time_growth'] <= 1.2 and f['rss_growth_mb'] < 20.0)
    print('soak', 'ok' if ok else 'FAILED')
    return 0 if ok or not a.check else 1


if __name__ == '__main__':
    sys.exit(main())
