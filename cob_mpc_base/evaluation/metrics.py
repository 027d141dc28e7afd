"""
The figures of merit (doc/design.md, section 16), computed from a closed-loop run (``sim.RunLog``).

Keys (a contract: compare.json, metrics.json and the README use them):
time_to_targets, max_steer_rate, p99_steer_rate, reversals, min_clearance, fighting_max,
fighting_rms, limit_violations, nonfinite, tracking_rms, guarded, steer_jerk_rms; and beside
them max_drive_rate, max_steer_acc, max_drive_acc, solve_ms_median, solve_ms_p99, duration_s,
convergence (the MPC's achieved share of the possible cost decrease, median).

The fighting figures come from the plant's measured wheel velocities (what the floor
feels), ``guarded`` counts the periods in which the pipeline had to replace what the
controller asked for (a non-finite or over-limit output), ``steer_jerk_rms`` is the RMS of
the plant's steer accelerations (rad/s^2): how jerky the steering looks.
"""

from typing import Dict, List, Optional, Sequence

import numpy as np

from ..icm.mpc import convergence as _convergence
from ..icm.potentials import clearance
from ..model.kinematics import rigid_fit
from ..model.twist_space import fold_poles, singular_copies, to_sph
from ..sim.runlog import RunLog

CLEARANCE_A, CLEARANCE_B = 0.5, 0.15   # the paper's ellipse: one scale for every controller
REVERSAL_THRESHOLD = 0.05              # rad/s: a reversal goes from above +thr to below -thr
REACH_TOLERANCE = 0.1                  # fraction of rho: the achieved twist is "there"
REACH_DWELL = 0.2                      # s it must stay there
RHO_MOVING = 0.02                      # m/s: below this the ICM does not matter
CONVERGENCE_SAMPLES = 100              # solves rated per run (evenly spread)


def twist_weights(d_max: float) -> np.ndarray:
    """Weights that make (vx, vy, w) commensurable, in m/s."""
    return np.array([1.0, 1.0, d_max])


def reversals(rate: np.ndarray, threshold: float = REVERSAL_THRESHOLD) -> int:
    """Sign reversals of a rate signal, with a dead band of +-threshold."""
    sign, count = 0, 0
    for v in np.asarray(rate, dtype=float):
        s = 1 if v > threshold else (-1 if v < -threshold else 0)
        if s and sign and s != sign:
            count += 1
        if s:
            sign = s
    return count


def elapsed_periods(log: RunLog) -> np.ndarray:
    """
    Return the time since each setpoint's predecessor, in whole control periods [s].

    A live run can skip a tick; its rate change then spreads over two periods. The first
    setpoint counts from rest one period earlier.
    """
    p = log.cfg.period
    if len(log.t) == 0:
        return np.zeros(0)
    steps = np.maximum(1.0, np.round(np.diff(log.t) / p))
    return np.r_[1.0, steps] * p


def limit_violations(log: RunLog) -> int:
    """Setpoints over a rate limit, or changing faster than an acceleration limit."""
    g, lim = log.cfg.geometry, log.cfg.limits
    r = log.rates
    rl, al = lim.rate_vector(g.n), lim.acc_vector(g.n)
    rate_v = (np.abs(r) > rl * (1 + 1e-9)).sum()
    acc = np.abs(np.diff(np.vstack([np.zeros((1, r.shape[1])), r]), axis=0)) / \
        elapsed_periods(log)[:, None]
    acc_v = (acc > al * (1 + 1e-6)).sum()
    return int(rate_v + acc_v)


def nonfinite(log: RunLog) -> int:
    """Non-finite values among the setpoints."""
    return int(sum((~np.isfinite(a)).sum() for a in (log.steer, log.steer_rate,
                                                     log.drive_rate)))


def reach_times(log: RunLog, switches: Sequence[float], targets: Sequence[Sequence[float]],
                tol: float = REACH_TOLERANCE, dwell: float = REACH_DWELL
                ) -> List[Optional[float]]:
    """Per target: seconds from its switch until the true twist stays within tol*rho."""
    w = twist_weights(log.cfg.geometry.d_max)
    ends = list(switches[1:]) + [log.plant_t[-1] + 1e-9]
    out: List[Optional[float]] = []
    for a, b, tw in zip(switches, ends, targets):
        tw = np.asarray(tw, dtype=float)
        rho = to_sph(*tw, log.cfg.geometry.d_max)[0]
        sel = (log.plant_t >= a) & (log.plant_t < b)
        ts = log.plant_t[sel]
        err = np.linalg.norm((log.twist[sel] - tw) * w, axis=1)
        inside = err <= tol * max(rho, 1e-3)
        hit = None
        # first sample from which it stays inside for `dwell`
        run_start = None
        for i in range(len(ts)):
            if inside[i]:
                run_start = i if run_start is None else run_start
                if ts[i] - ts[run_start] >= dwell - 1e-9:
                    hit = round(float(ts[run_start] - a), 3)
                    break
            else:
                run_start = None
        out.append(hit)
    return out


def tracking_rms(log: RunLog) -> float:
    """RMS of commanded minus achieved twist [m/s, w scaled by d_max]; no command = rest."""
    w = twist_weights(log.cfg.geometry.d_max)
    idx = np.minimum(np.searchsorted(log.t, log.plant_t - 1e-9, side='right') - 1,
                     len(log.t) - 1)
    ref = np.nan_to_num(log.cmd[np.maximum(idx, 0)], nan=0.0)
    e = np.linalg.norm((ref - log.twist) * w, axis=1)
    return float(np.sqrt(np.mean(e ** 2))) if len(e) else 0.0


def min_clearance(log: RunLog) -> float:
    """Smallest normalised distance of the ICM to a singular point while moving."""
    phi, theta, rho = log.icm[:, 0], log.icm[:, 1], log.icm[:, 4]
    m = np.abs(rho) > RHO_MOVING
    if not m.any():
        return float('inf')
    # a route over a pole leaves theta in [-pi/2, pi/2]: (phi + pi, +-pi - theta) is the
    # same ICM, and there the singular points of singular_copies apply
    phi, theta = fold_poles(phi, (theta + np.pi) % (2 * np.pi) - np.pi)
    pts = singular_copies(log.cfg.geometry, float(phi[m].min()), float(phi[m].max()))
    return float(clearance(phi[m], theta[m], pts[:, :2], CLEARANCE_A, CLEARANCE_B).min())


def fighting(log: RunLog) -> np.ndarray:
    """
    Return the slip per plant sample [m/s] from the plant's measured wheel velocities.

    The residual of the least-squares rigid-body fit of the four contact velocities the
    measured joints give (``kinematics.rigid_fit``): zero when the wheels agree on one ICM.
    """
    g = log.cfg.geometry
    if len(log.plant_t) == 0:
        return np.zeros(0)
    steer = np.asarray(log.plant_steer, float)
    v_c = g.radius * (np.asarray(log.plant_drive_rate, float)
                      - g.f * np.asarray(log.plant_steer_rate, float))
    _, res = rigid_fit(g, steer, v_c)
    return np.where(np.isfinite(res), res, 0.0)


def guarded(log: RunLog) -> int:
    """Count the periods whose controller output the pipeline had to replace."""
    g = getattr(log, 'guarded', None)
    return 0 if g is None else int(np.asarray(g, bool).sum())


def steer_jerk_rms(log: RunLog) -> float:
    """Return the RMS of the plant's steer accelerations [rad/s^2], all wheels."""
    t = np.asarray(log.plant_t, float)
    if len(t) < 2:
        return 0.0
    dt = np.diff(t)
    ok = dt > 1e-9
    acc = np.diff(np.asarray(log.plant_steer_rate, float), axis=0)[ok] / dt[ok, None]
    acc = acc[np.isfinite(acc)]
    return float(np.sqrt(np.mean(acc * acc))) if acc.size else 0.0


def convergence(log: RunLog, samples: int = CONVERGENCE_SAMPLES) -> Optional[float]:
    """
    Return the median of the MPC's achieved / possible cost decrease, None without an MPC.

    Per rated solve (``samples`` evenly spread over the run): (J(0) - J(U)) / (J(0) - J(U*)),
    U the inputs the solver returned and U* the minimiser of the same problem (1: solved,
    0: no better than zero input, below 0: worse; ``icm.mpc.convergence``).
    """
    solves = getattr(log, 'solves', None)
    if solves is None or not solves.records:
        return None
    return _convergence.median(_convergence.ratios(solves, samples))


def figures(log: RunLog, switches: Optional[Sequence[float]] = None,
            targets: Optional[Sequence[Sequence[float]]] = None) -> Dict[str, object]:
    """All figures of one run; time_to_targets only when switches and targets are given."""
    sr = np.abs(log.steer_rate[np.isfinite(log.steer_rate)])
    dr = np.abs(log.drive_rate[np.isfinite(log.drive_rate)])
    acc = np.abs(np.diff(log.rates, axis=0)) / elapsed_periods(log)[1:, None]
    n = log.cfg.geometry.n
    fight = fighting(log)
    fig: Dict[str, object] = {
        'time_to_targets': reach_times(log, switches, targets) if targets else [],
        'max_steer_rate': round(float(sr.max()) if sr.size else 0.0, 4),
        'p99_steer_rate': round(float(np.percentile(sr, 99)) if sr.size else 0.0, 4),
        'reversals': reversals(log.icm[:, 2]) + reversals(log.icm[:, 3]),
        'min_clearance': round(min_clearance(log), 4),
        'fighting_max': round(float(fight.max()) if fight.size else 0.0, 6),
        'fighting_rms': round(float(np.sqrt(np.mean(fight ** 2))) if fight.size else 0.0, 6),
        'limit_violations': limit_violations(log),
        'nonfinite': nonfinite(log),
        'tracking_rms': round(tracking_rms(log), 5),
        'guarded': guarded(log),
        'steer_jerk_rms': round(steer_jerk_rms(log), 3),
        'max_drive_rate': round(float(dr.max()) if dr.size else 0.0, 4),
        'max_steer_acc': round(float(acc[:, :n].max()) if len(acc) else 0.0, 3),
        'max_drive_acc': round(float(acc[:, n:].max()) if len(acc) else 0.0, 3),
        'solve_ms_median': round(float(np.median(log.solve_ms)), 4),
        'solve_ms_p99': round(float(np.percentile(log.solve_ms, 99)), 4),
        'duration_s': round(float(log.t[-1] + log.cfg.period) if len(log.t) else 0.0, 3),
    }
    conv = convergence(log)
    fig['convergence'] = None if conv is None else round(conv, 4)
    return fig
