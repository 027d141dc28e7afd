#!/usr/bin/env python3
"""
What the paper's solver needs to converge: iterations, step size, preconditioning.

The paper's solver (``mpc_paper``) takes a fixed number of gradient steps of size K per
cycle. How far that gets is measured against the minimum of the same problem:
convergence = (J(0) - J(U)) / (J(0) - J(U*)), 1 solved, 0 no better than zero input,
below 0 worse (``icm/mpc/convergence.py``; U* by Gauss-Newton run to convergence, checked
here against a full BFGS minimisation). Printed:

1. The problems: the cycles a closed-loop ``mpc_paper`` run met (built-in scenario, or
   ``--seed N``), ``--samples`` of them evenly spread. The minimiser against BFGS.
2. The Hessian at the minimum (central differences of the exact gradient): its smallest and
   largest eigenvalues, the step bound 2 / lambda_max, the condition number, and where the
   possible decrease lies along the spectrum (from U = 0, share of the decrease of the
   quadratic model in eigen-directions with lambda below 0.1, 1, 10).
3. From a cold start (U = 0): the share of the possible decrease after k steps of
   K = ``pmp_step``; of the best fixed step for the problem (2 / (lambda_min +
   lambda_max)); and of the same gradient preconditioned by the inverse of the constant
   part of the Hessian (the tracking and input terms, no potentials; step 1), and by its
   diagonal (step 1 / largest eigenvalue of the diagonally scaled matrix).
4. In closed loop (warm starts as in operation): ``mpc.paper_iterations`` swept, each
   run's median convergence, the share of cycles whose inputs cost more than zero input,
   max steer rate, reversals, time to each target and the solve time; beside them the
   default Gauss-Newton solver (with and without its steering budget: ``mpc_paper`` runs
   without), the paper's step started from the cheaper of the warm start and zero (as the
   Gauss-Newton solver starts), and the preconditioned step (1 and 3 iterations, with and
   without that start).
5. The cost of a paper iteration and of a Gauss-Newton solve, on the sampled problems.

    python bench/paper_convergence.py [--seed N] [--samples 60]
        [--iterations 3,10,30,100,300] [--json FILE]
"""

import argparse
import json
import math
import time

from cob_mpc_base.config import default_config
from cob_mpc_base.evaluation import metrics, scenarios as sc
from cob_mpc_base.icm.mpc import controller as mpc_controller, convergence as cv
from cob_mpc_base.icm.mpc.costs import CostModel
from cob_mpc_base.icm.mpc.gauss_newton import GaussNewton, Solution
from cob_mpc_base.icm.mpc.paper import costates, DIVERGED
from cob_mpc_base.sim.closed_loop import simulate
from cob_mpc_base.tools.compare import machine
import numpy as np
from scipy.optimize import minimize

STEPS = (1, 3, 10, 30, 100, 300, 1000, 3000)


# ---------------------------------------------------------------------- problems
def problems(cfg, scenario, samples):
    """Return (SolveLog, records) of a closed-loop mpc_paper run, ``samples`` spread."""
    events, _, _ = sc.sim_inputs(scenario)
    log = simulate(cfg, events, duration=scenario.duration, controller='mpc_paper')
    recs = log.solves.records
    idx = np.unique(np.linspace(0, len(recs) - 1, samples).round().astype(int))
    return log.solves, [recs[i] for i in idx]


def prepared(solves, rec):
    """Return a cost model prepared with the record's problem."""
    costs = CostModel(solves.settings, solves.horizon)
    costs.prepare(rec.x, rec.target, rec.pts, rec.r0, rec.vs, rec.pref)
    return costs


def minimiser(costs, n2):
    """Return the minimiser U* (Gauss-Newton to convergence from 0) and J(U*)."""
    sol = GaussNewton(costs, cv.MINIMISER_ITERATIONS, cv.MINIMISER_TOLERANCE).solve(
        np.zeros(n2))
    return sol.U, sol.cost


def cost(costs, U):
    """Return J(U) of the prepared problem (inf when not finite)."""
    with np.errstate(over='ignore', invalid='ignore'):
        j = float(costs.evaluate(np.asarray(U, float)[None])[0])
    return j if math.isfinite(j) else math.inf


def gradient(costs, U):
    """Return dJ/dU of the prepared problem."""
    costs.evaluate(U[None])
    return costs.gradient(U, 0)


def hessian(costs, U, h=1e-5):
    """Return the Hessian at U by central differences of the exact gradient."""
    n2 = U.size
    H = np.array([(gradient(costs, U + h * e) - gradient(costs, U - h * e)) / (2 * h)
                  for e in np.eye(n2)])
    return 0.5 * (H + H.T)


def descent(costs, n2, step, iterations, precondition=None):
    """Return J after each of ``iterations`` steps from U = 0 (the paper's update)."""
    U = np.zeros(n2)
    out = [cost(costs, U)]
    with np.errstate(over='ignore', invalid='ignore'):
        for _ in range(iterations):
            costs.evaluate(U[None])
            _, bl = costates(costs, 0)
            dH = costs.r * U + np.concatenate([bl[:, 0], bl[:, 1]])
            if precondition is not None:
                dH = precondition @ dH
            U = U - step * dH
            if not np.all(np.isfinite(U)) or np.abs(U).max() > DIVERGED:
                out += [math.inf] * (iterations - len(out) + 1)
                break
            out.append(cost(costs, U))
    return np.array(out)


def constant_hessian(solves):
    """Return the Hessian of the tracking and input terms (no potentials, unsaturated)."""
    costs = CostModel(solves.settings, solves.horizon)
    costs.prepare(np.zeros(4), np.zeros(2), np.zeros((0, 2)), np.zeros(0), None, None)
    costs.evaluate(np.zeros((1, 2 * costs.n)))
    return GaussNewton(costs, 1, 0.0).constant_system('lin').H


def share(j0, js, j):
    """Return (J(0) - J) / (J(0) - J*), floored as the figure is."""
    if not math.isfinite(j):
        return cv.RATIO_FLOOR
    return max(cv.RATIO_FLOOR, (j0 - j) / (j0 - js))


def pct(a, q):
    """Return percentile q of a (NaN-free)."""
    return float(np.percentile(np.asarray(a, float), q))


# ---------------------------------------------------------------------- 1-3: cold start
def analyse(cfg, solves, recs):
    """Sections 1-3; return the figures."""
    m = cfg.mpc
    n2 = 2 * m.horizon
    H0 = constant_hessian(solves)
    P_full = np.linalg.inv(H0)
    d = 1.0 / np.sqrt(np.diag(H0))
    P_diag = np.diag(d * d)
    k_diag = 1.0 / np.linalg.eigvalsh(d[:, None] * H0 * d[None, :]).max()
    rows, bfgs_gap = [], []
    for i, rec in enumerate(recs):
        costs = prepared(solves, rec)
        j0 = cost(costs, np.zeros(n2))
        Us, js = minimiser(costs, n2)
        js = min(js, cv.minimum(costs, rec.U))
        if not j0 - js > cv.MIN_DECREASE * max(j0, 1e-12):
            continue
        if i % 6 == 0:          # the minimiser against a full BFGS minimisation
            opt = minimize(lambda u: cost(costs, u), np.zeros(n2), method='BFGS',
                           jac=lambda u: gradient(costs, u),
                           options={'gtol': 1e-10, 'maxiter': 5000})
            bfgs_gap.append((js - opt.fun) / max(abs(opt.fun), 1e-12))
        H = hessian(costs, Us)
        lam, V = np.linalg.eigh(H)
        costs.evaluate(np.zeros((1, n2)))
        g0 = costs.gradient(np.zeros(n2), 0)
        H0p = hessian(costs, np.zeros(n2))         # the quadratic model at U = 0
        l0, V0 = np.linalg.eigh(H0p)
        c = (V0.T @ g0) ** 2 / np.maximum(l0, 1e-12)
        k_best = 2.0 / (max(lam.min(), 1e-9) + lam.max())
        runs = {'paper': descent(costs, n2, m.pmp_step, max(STEPS)),
                'best_step': descent(costs, n2, k_best, max(STEPS)),
                'precond_full': descent(costs, n2, 1.0, 30, P_full),
                'precond_diag': descent(costs, n2, k_diag, max(STEPS), P_diag)}
        rows.append({
            'lam_min': float(lam.min()), 'lam_max': float(lam.max()),
            'cond': float(lam.max() / max(lam.min(), 1e-12)),
            'k_bound': 2.0 / float(lam.max()), 'k_best': k_best,
            'decrease_below': {t: float(c[l0 < t].sum() / c.sum()) for t in (0.1, 1.0, 10.0)},
            'share': {name: {k: share(j0, js, r[k]) for k in STEPS if k < len(r)}
                      for name, r in runs.items()},
            'worse_than_zero_after_3': bool(runs['paper'][3] > j0)})
    return rows, bfgs_gap, k_diag


def summarise(rows):
    """Return the medians and percentiles of the per-problem figures."""
    out = {k: {'p10': pct([r[k] for r in rows], 10), 'median': pct([r[k] for r in rows], 50),
               'p90': pct([r[k] for r in rows], 90)}
           for k in ('lam_min', 'lam_max', 'cond', 'k_bound', 'k_best')}
    out['decrease_below'] = {t: pct([r['decrease_below'][t] for r in rows], 50)
                             for t in (0.1, 1.0, 10.0)}
    out['share'] = {}
    for name in rows[0]['share']:
        out['share'][name] = {k: {'median': pct([r['share'][name][k] for r in rows], 50),
                                  'p10': pct([r['share'][name][k] for r in rows], 10),
                                  'below_zero': float(np.mean([r['share'][name][k] < 0
                                                               for r in rows]))}
                              for k in rows[0]['share'][name]}
    out['k_paper_above_bound'] = float(np.mean([r['k_bound'] < 0.065 for r in rows]))
    return out


# ---------------------------------------------------------------------- 4: closed loop
def preconditioned_pmp(P):
    """Return a drop-in for ``paper.solve_pmp`` whose gradient is premultiplied by P."""
    def solve(costs, start, step, iterations):
        U = start.copy()
        if not np.all(np.isfinite(U)) or np.abs(U).max(initial=0.0) > DIVERGED:
            U = np.zeros_like(U)
        J = float(costs.evaluate(U[None])[0])
        hist = [J]
        for _ in range(iterations):
            _, bl = costates(costs, 0)
            dH = P @ (costs.r * U + np.concatenate([bl[:, 0], bl[:, 1]]))
            U = U - dH                   # step 1 on the preconditioned gradient
            J = float(costs.evaluate(U[None])[0])
            hist.append(J)
        return Solution(U, J, int(iterations), costs.last.Z[0], hist)
    return solve


def cheaper_start(solve_pmp):
    """Return a drop-in for ``paper.solve_pmp`` that starts from the cheaper of start and 0."""
    def solve(costs, start, step, iterations):
        both = np.vstack([start, np.zeros_like(start)])
        with np.errstate(over='ignore', invalid='ignore'):
            j = costs.evaluate(both)
        pick = start if np.isfinite(j[0]) and j[0] <= j[1] else both[1]
        return solve_pmp(costs, pick, step, iterations)
    return solve


def closed_loop(cfg, scenario, label, controller, overrides, solver=None):
    """Run one closed loop; return its figures (solver: a stand-in for solve_pmp)."""
    events, switches, targets = sc.sim_inputs(scenario)
    c = cfg.replace(**overrides) if overrides else cfg
    original = mpc_controller.solve_pmp
    if solver is not None:
        mpc_controller.solve_pmp = solver
    try:
        t0 = time.perf_counter()
        log = simulate(c, events, duration=scenario.duration, controller=controller)
        wall = time.perf_counter() - t0
    finally:
        mpc_controller.solve_pmp = original
    fig = metrics.figures(log, switches, targets)
    r = cv.ratios(log.solves, metrics.CONVERGENCE_SAMPLES)
    r = r[~np.isnan(r)]
    return {'run': label, 'convergence': fig['convergence'],
            'worse_than_zero': round(float(np.mean(r < 0)), 3) if r.size else None,
            'max_steer_rate': fig['max_steer_rate'], 'p99_steer_rate': fig['p99_steer_rate'],
            'reversals': fig['reversals'], 'time_to_targets': fig['time_to_targets'],
            'tracking_rms': fig['tracking_rms'], 'min_clearance': fig['min_clearance'],
            'limit_violations': fig['limit_violations'], 'nonfinite': fig['nonfinite'],
            'solve_ms_median': fig['solve_ms_median'], 'wall_s': round(wall, 2)}


# ---------------------------------------------------------------------- 5: cost
def iteration_cost(solves, recs, repeat=5):
    """
    Return (us per paper iteration, us per Gauss-Newton solve) on the records' problems.

    Per problem the fastest of ``repeat`` interleaved runs (a shared machine's load only
    ever adds time), then the median over the problems.
    """
    from cob_mpc_base.icm.mpc.paper import solve_pmp
    models = [prepared(solves, r) for r in recs]
    n2 = 2 * solves.horizon.n
    best = np.full((len(models), 3), np.inf)
    gn = [GaussNewton(c, solves.settings.max_iterations, solves.settings.tolerance)
          for c in models]
    for _ in range(repeat):                  # interleaved, so load hits all alike
        for i, (c, g) in enumerate(zip(models, gn)):
            c.prepare(recs[i].x, recs[i].target, recs[i].pts, recs[i].r0, recs[i].vs,
                      recs[i].pref)
            for j, k in enumerate((3, 30)):
                t0 = time.perf_counter()
                with np.errstate(over='ignore', invalid='ignore'):
                    solve_pmp(c, np.zeros(n2), solves.settings.pmp_step, k)
                best[i, j] = min(best[i, j], time.perf_counter() - t0)
            t0 = time.perf_counter()
            g.solve(np.zeros(n2))
            best[i, 2] = min(best[i, 2], time.perf_counter() - t0)
    per_it = np.median((best[:, 1] - best[:, 0]) / 27.0)
    return 1e6 * float(per_it), 1e6 * float(np.median(best[:, 2]))


# ---------------------------------------------------------------------- main
def main(argv=None) -> int:
    """Run the measurements and print them."""
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--seed', type=int, help='a random scenario instead of the built-in')
    p.add_argument('--samples', type=int, default=60, help='cold-start problems (default 60)')
    p.add_argument('--iterations', default='3,10,30,100,300',
                   help='paper_iterations of the closed-loop runs (default 3,10,30,100,300)')
    p.add_argument('--json', help='write the figures to this file')
    a = p.parse_args(argv)
    cfg = default_config()
    scenario = sc.builtin(cfg) if a.seed is None else sc.random_scenario(a.seed, cfg)
    m = cfg.mpc
    solves, recs = problems(cfg, scenario, a.samples)
    rows, gap, k_diag = analyse(cfg, solves, recs)
    s = summarise(rows)
    print(f'scenario {scenario.name}: {len(rows)} of {len(recs)} sampled mpc_paper cycles with '
          f'something to gain; K = {m.pmp_step}, r = {m.r_input}')
    print(f'1. minimiser (Gauss-Newton to convergence) vs BFGS: relative cost difference '
          f'max {max(gap):.2e} over {len(gap)} problems (negative: lower than BFGS)')
    print('2. Hessian at the minimum        p10       median    p90')
    for k in ('lam_min', 'lam_max', 'cond', 'k_bound', 'k_best'):
        print(f'   {k:28s} {s[k]["p10"]:<9.4g} {s[k]["median"]:<9.4g} {s[k]["p90"]:<9.4g}')
    print(f'   cycles where K = {m.pmp_step} > 2 / lambda_max: '
          f'{100 * s["k_paper_above_bound"]:.0f} %')
    print('   share of the possible decrease (from U = 0) in directions with lambda < 0.1 / 1 / '
          f'10: {s["decrease_below"][0.1]:.2f} / {s["decrease_below"][1.0]:.2f} / '
          f'{s["decrease_below"][10.0]:.2f} (median)')
    print('3. cold start, share of the possible decrease after k steps '
          '(median, p10, cycles worse than zero input)')
    names = {'paper': f'K = {m.pmp_step}', 'best_step': 'best fixed K per cycle',
             'precond_full': 'precond. H0^-1, step 1',
             'precond_diag': f'precond. diag, K = {k_diag:.3g}'}
    for name, by_k in s['share'].items():
        cells = '  '.join(f'k={k}: {v["median"]:.3f} ({v["p10"]:.2f}, '
                          f'{100 * v["below_zero"]:.0f}%)' for k, v in by_k.items())
        print(f'   {names[name]:26s} {cells}')
    H0 = constant_hessian(solves)
    runs = [closed_loop(cfg, scenario, 'mpc (Gauss-Newton)', 'mpc', {}),
            closed_loop(cfg, scenario, 'mpc, no steering budget', 'mpc',
                        {'mpc.steer_rate_budget': 0.0})]
    iterations = [int(v) for v in a.iterations.split(',') if v]
    for it in iterations:
        runs.append(closed_loop(cfg, scenario, f'mpc_paper, {it} iterations', 'mpc_paper',
                                {'mpc.paper_iterations': it}))
    for it in iterations[:2]:
        runs.append(closed_loop(cfg, scenario, f'  start min(warm, 0), {it} it.', 'mpc_paper',
                                {'mpc.paper_iterations': it},
                                cheaper_start(mpc_controller.solve_pmp)))
    precond = preconditioned_pmp(np.linalg.inv(H0))
    for it in (1, 3):
        runs.append(closed_loop(cfg, scenario, f'  precond. H0^-1, {it} it.', 'mpc_paper',
                                {'mpc.paper_iterations': it}, precond))
        runs.append(closed_loop(cfg, scenario, f'  precond. + min(warm, 0), {it} it.',
                                'mpc_paper', {'mpc.paper_iterations': it},
                                cheaper_start(precond)))
    print('4. closed loop (warm starts)')
    print('   run                              conv.   worse0  max sr  p99 sr  rev  '
          'track    clear  viol  solve ms  times to targets')
    for r in runs:
        print(f'   {r["run"]:32s} {r["convergence"]!s:7.7s} {r["worse_than_zero"]!s:7.7s} '
              f'{r["max_steer_rate"]:<7.3f} {r["p99_steer_rate"]:<7.3f} {r["reversals"]:<4d} '
              f'{r["tracking_rms"]:<8.4f} {r["min_clearance"]:<6.3f} '
              f'{r["limit_violations"] + r["nonfinite"]:<5d} {r["solve_ms_median"]:<9.3f} '
              f'{r["time_to_targets"]}')
    us_it, us_gn = iteration_cost(solves, recs)
    print(f'5. cost: {us_it:.0f} us per paper iteration (so 300 iterations take '
          f'{300 * us_it / 1e3:.1f} ms of a {1e3 * cfg.period:.0f} ms period); a Gauss-Newton '
          f'solve from U = 0 (at most {m.max_iterations} iterations) {us_gn:.0f} us (medians)')
    if a.json:
        with open(a.json, 'w', encoding='utf-8') as fh:
            json.dump({'scenario': scenario.name, 'pmp_step': m.pmp_step,
                       'samples': len(rows), 'bfgs_gap_max': max(gap), 'summary': s,
                       'closed_loop': runs, 'us_per_paper_iteration': us_it,
                       'us_per_gauss_newton_solve': us_gn, 'machine': machine()}, fh,
                      indent=2, default=str)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
