#!/usr/bin/env python3
"""
Solver benchmark: the MPC per cycle against CasADi + IPOPT on the same problem.

1. Runs the comparison scenario in closed loop (``sim.simulate``, default config, MPC) and
   records the states the ICM controller was called with (state, chosen target).
2. Replays those states through a fresh default ``Mpc`` in the same order (so the warm
   starts are those of operation) and times every solve (``Mpc.step``: set-up, solver,
   prediction), ``--repeat`` times.
3. Solves the same optimal-control problem from the same states with CasADi + IPOPT:
   the same cost (velocity tracking of the saturated reference at the predicted states,
   inputs, the faded potentials of the same singular points), the same horizon, no
   constraints but the dynamics, exact Hessian, started from the same warm start.
   Both solutions are scored with the one cost function, ``Mpc.cost``.
4. Times whole control cycles (``BaseController.update``: pipeline, planner and MPC) of
   ``mpc`` and ``mpc_route`` side by side in the same closed loop.

CasADi is a benchmark dependency only (imported here, never by the package).

    python bench/solver.py --json bench_out/solver.json [--scenario FILE | --seed N]
"""

import argparse
import json
import os
import sys
import time

from cob_mpc_base.config import default_config
from cob_mpc_base.evaluation import scenarios as sc
from cob_mpc_base.icm.mpc.controller import Mpc
from cob_mpc_base.icm.potentials import R_FLOOR
from cob_mpc_base.sim.closed_loop import simulate
from cob_mpc_base.tools.compare import machine as compare_machine
import numpy as np

M_MAX = 24                     # singular points per problem in the CasADi model (padded)


def load_scenario(path, seed):
    """Return the comparison's scenario: a file, a seeded random variant or the built-in."""
    if path:
        return sc.load_scenario(path)
    if seed is not None:
        return sc.random_scenario(seed)
    return sc.builtin()


def machine():
    """Describe the machine the figures come from (as cob_mpc_compare does, plus casadi)."""
    import casadi
    return dict(compare_machine(), casadi=casadi.__version__)


def visited_states(cfg, scenario):
    """Closed-loop run; return [(x (4,), target (2,)), ...] as the MPC saw them."""
    events, _, _ = sc.sim_inputs(scenario)
    log = simulate(cfg, events, duration=scenario.duration, controller='mpc')
    out = []
    for k in range(1, len(log.t)):
        before = log.icm[k - 1]             # phi, theta, phi_dot, theta_dot, rho
        at_rest = log.target[k, 2] == 0.0 and before[4] == 0.0 and not before[2:4].any()
        if log.aligning[k] or at_rest:
            continue                         # the pipeline does not call the MPC then
        out.append((before[:4].copy(), log.target[k, :2].copy()))
    return out


def time_ours(cfg, states, repeat):
    """Per-cycle solve times [ms] over ``repeat`` replays; starts, solutions, costs."""
    times = []
    starts, sols, costs, iters = [], [], [], []
    for rep in range(repeat):
        mpc = Mpc(cfg)
        for x, tgt in states:
            start = mpc.warm_start()
            t0 = time.perf_counter()
            res = mpc.step(x, tgt)
            times.append(1e3 * (time.perf_counter() - t0))
            if rep == 0:
                starts.append(start)
                sols.append(mpc._U.copy())
                costs.append(res.cost)
                iters.append(res.iterations)
    return np.array(times), starts, sols, np.array(costs), np.array(iters)


def cycle_times(cfg, scenario, controller, repeat):
    """Whole control cycles (``BaseController.update``) [ms] in closed loop, ``repeat`` runs."""
    events, _, _ = sc.sim_inputs(scenario)
    times = []
    for _ in range(repeat):
        log = simulate(cfg, events, duration=scenario.duration, controller=controller)
        times.append(log.solve_ms[~log.aligning & (log.iterations > 0)])
    return np.concatenate(times)


def casadi_solver(cfg, n):
    """Build the IPOPT problem once; parameters: x0, target, points, radii."""
    import casadi as ca
    m = cfg.mpc
    ref = Mpc(cfg)
    U = ca.SX.sym('U', 2 * n)
    p = ca.SX.sym('p', 6 + 3 * M_MAX)
    x0, tgt = p[0:4], p[4:6]
    hor = ref.horizon
    Tp, Tv, kdt = ca.DM(hor.Tp), ca.DM(hor.Tv), ca.DM(hor.kdt)
    up, ut = U[:n], U[n:]
    P_phi = x0[0] + kdt * x0[2] + ca.mtimes(Tp, up)
    P_th = x0[1] + kdt * x0[3] + ca.mtimes(Tp, ut)
    V_phi = x0[2] + ca.mtimes(Tv, up)
    V_th = x0[3] + ca.mtimes(Tv, ut)
    g1, g2 = m.q_phi / m.q_dphi, m.q_theta / m.q_dtheta
    ve_p = -g1 * (P_phi - tgt[0])
    ve_t = -g2 * (P_th - tgt[1])
    nrm = ca.sqrt(ve_p ** 2 + ve_t ** 2 + 1e-18)
    s = ca.fmin(1.0, m.rdot_max / nrm)
    J = 0.5 * m.q_dphi * ca.sumsqr(V_phi - s * ve_p) + 0.5 * m.q_dtheta * ca.sumsqr(
        V_th - s * ve_t) + 0.5 * m.r_input * ca.sumsqr(U)
    sk = np.sqrt(m.k_rep)
    for i in range(M_MAX):
        pp, pt, r0 = p[6 + i], p[6 + M_MAX + i], p[6 + 2 * M_MAX + i]
        r = ca.sqrt(((P_phi - pp) / m.a) ** 2 + ((P_th - pt) / m.b) ** 2)
        e = ca.if_else(r <= r0, sk * (1.0 / ca.fmax(r, R_FLOOR) - 1.0 / r0), 0.0)
        J = J + ca.sumsqr(e)
    opts = {'ipopt.print_level': 0, 'print_time': False, 'ipopt.sb': 'yes',
            'ipopt.tol': 1e-10, 'ipopt.max_iter': 500}
    return ca.nlpsol('mpc', 'ipopt', {'x': U, 'f': J, 'p': p}, opts)


def solve_ipopt(cfg, states, starts):
    """IPOPT from the same states and warm starts; times [ms] and solutions."""
    n = cfg.mpc.horizon
    solver = casadi_solver(cfg, n)
    ref = Mpc(cfg)
    times, sols, ok = [], [], []
    for (x, tgt), start in zip(states, starts):
        pts, r0 = ref.potential_points(x, tgt)
        if len(pts) > M_MAX:
            raise RuntimeError(f'{len(pts)} singular points; raise M_MAX')
        pp = np.full(M_MAX, 1e3)
        pt = np.zeros(M_MAX)
        rr = np.ones(M_MAX)
        pp[:len(pts)], pt[:len(pts)], rr[:len(pts)] = pts[:, 0], pts[:, 1], r0
        pvec = np.concatenate([x, tgt, pp, pt, rr])
        t0 = time.perf_counter()
        res = solver(x0=start, p=pvec)
        times.append(1e3 * (time.perf_counter() - t0))
        sols.append(np.asarray(res['x']).ravel())
        ok.append(bool(solver.stats().get('success', False)))
    return np.array(times), sols, np.array(ok)


def main(argv=None):
    """Run the benchmark, print the figures and write the JSON file."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--json', required=True, help='output file')
    ap.add_argument('--scenario', help='scenario JSON (as cob_mpc_compare --scenario)')
    ap.add_argument('--seed', type=int, help='seeded random scenario (as cob_mpc_compare)')
    ap.add_argument('--repeat', type=int, default=3, help='replays of the states timed')
    args = ap.parse_args(argv)

    cfg = default_config()
    scenario = load_scenario(args.scenario, args.seed)
    states = visited_states(cfg, scenario)
    ours_ms, starts, sols, _, iters = time_ours(cfg, states, args.repeat)
    ip_ms, ip_sols, ip_ok = solve_ipopt(cfg, states, starts)
    judge = Mpc(cfg)
    ours_c = np.array([judge.cost(x, t, u) for (x, t), u in zip(states, sols)])
    ip_c = np.array([judge.cost(x, t, u) for (x, t), u in zip(states, ip_sols)])
    per = ours_c / np.maximum(ip_c, 1e-12)
    big = ip_c > 1e-9                      # ratios of ~0 / ~0 at rest say nothing
    cycles = {name: cycle_times(cfg, scenario, name, args.repeat) for name in ('mpc', 'mpc_route')}
    out = {
        'solve_ms_median': round(float(np.median(ours_ms)), 4),
        'solve_ms_p99': round(float(np.percentile(ours_ms, 99)), 4),
        'solve_ms_max': round(float(ours_ms.max()), 4),
        'ipopt_ms_median': round(float(np.median(ip_ms)), 4),
        'speed_ratio': round(float(np.median(ip_ms) / np.median(ours_ms)), 2),
        'cost_ratio': round(float(ours_c.sum() / ip_c.sum()), 5),
        'cost_ratio_per_state_p95': round(float(np.percentile(per[big], 95)), 5),
        'cost_ratio_per_state_max': round(float(per[big].max()), 5),
        'ipopt_success': round(float(ip_ok.mean()), 4),
        'iterations_mean': round(float(iters.mean()), 3),
        'iterations_max': int(iters.max()),
        # the whole cycle (pipeline + ICM controller), beside each other in the same run
        'mpc_cycle_ms_median': round(float(np.median(cycles['mpc'])), 4),
        'mpc_cycle_ms_p99': round(float(np.percentile(cycles['mpc'], 99)), 4),
        'mpc_route_cycle_ms_median': round(float(np.median(cycles['mpc_route'])), 4),
        'mpc_route_cycle_ms_p99': round(float(np.percentile(cycles['mpc_route'], 99)), 4),
        'route_over_mpc_cycle_ratio': round(float(np.median(cycles['mpc_route'])
                                                  / np.median(cycles['mpc'])), 3),
        'states': len(states),
        'repeat': args.repeat,
        'horizon': cfg.mpc.horizon,
        'solver': cfg.mpc.solver,
        'scenario': scenario.name,
        'machine': machine(),
    }
    os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
    with open(args.json, 'w', encoding='utf-8') as fh:
        json.dump(out, fh, indent=2)
    mach = out['machine']
    print(f"machine: {mach['cpu']} ({mach['cores']} cores), python {mach['python']}, "
          f"numpy {mach['numpy']}, casadi {mach['casadi']}")
    print(f"states: {out['states']} (x{args.repeat} timed), iterations mean "
          f"{out['iterations_mean']} max {out['iterations_max']}")
    for k in ('solve_ms_median', 'solve_ms_p99', 'solve_ms_max', 'ipopt_ms_median',
              'speed_ratio', 'cost_ratio', 'cost_ratio_per_state_p95',
              'cost_ratio_per_state_max', 'ipopt_success', 'mpc_cycle_ms_median',
              'mpc_cycle_ms_p99', 'mpc_route_cycle_ms_median', 'mpc_route_cycle_ms_p99',
              'route_over_mpc_cycle_ratio'):
        print(f'{k:28s} {out[k]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
