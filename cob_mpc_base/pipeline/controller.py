"""
From a commanded twist to the wheel setpoints, one control period at a time.

    command -> limiter -> equivalent target -> ICM controller -> rho filter
            -> coordinated desaturation (time scaling with lookahead) -> inverse kinematics

``BaseController`` is what the ROS node, the bag replay and the comparison all call. It
keeps the ICM state (phi, theta, phi_dot, theta_dot), rho and its rate, the last setpoints
and the start-up alignment, and guarantees that every setpoint it returns is finite and
within the rate and acceleration limits, with all wheels on one ICM.
"""

from dataclasses import dataclass, field
import math
import time
from typing import Dict, Optional, Sequence

import numpy as np

from ..config import Config
from ..icm.base import IcmController
from ..icm.potentials import clearance
from ..icm.registry import make_icm_controller
from ..model import kinematics as kin
from ..model.twist_space import equivalents, to_sph, wrap

ALIGN_TOL = 0.05          # rad: wheels further than this from one ICM are aligned first
ALIGN_CLEARANCE = 1.0     # normalised distance from a singular point an aligned ICM keeps
ICM_BRAKE = 20.0          # rad/s^2: the ICM of a stopped base comes to rest at this rate
ALIGN_RATE = 3.0          # rad/s: steer rate used while aligning at rest
SCALE_STEPS = 41          # candidate time scales evaluated by the desaturation
RATE_MARGIN = 0.995       # fraction of each rate limit the setpoints may use
ACC_MARGIN = 0.98         # fraction of each acceleration limit per period
SPEED_MARGIN = 0.9        # fraction of the drive rate limit a commanded speed may use
_PATH_SAMPLES = np.linspace(0.0, 1.0, 17)[:, None, None]   # where path_costs samples a path


@dataclass
class Output:
    """Setpoints and what the controller knows about them."""

    command: kin.WheelCommand
    phi: float
    theta: float
    rho: float
    target: np.ndarray                 # (phi_d, theta_d, rho_d) chosen representation
    scale: float = 1.0                 # time scale applied by the desaturation (1 = none)
    clearance: float = math.inf        # normalised distance of the ICM to a singular point
    solve_ms: float = 0.0
    iterations: int = 0
    cost: float = 0.0
    aligning: bool = False
    limited: bool = False              # the command was scaled down to what the base can do
    info: Dict[str, float] = field(default_factory=dict)
    guarded: bool = False              # a non-finite or over-limit output had to be replaced


def speed_limit(cfg: Config, phi, theta):
    """Return the largest |rho| at (phi, theta) keeping every drive within SPEED_MARGIN."""
    g = cfg.geometry
    a, b = kin.wheel_ab(g, phi, theta)
    per_rho = np.sqrt(a * a + b * b).max(axis=-1) + \
        np.abs(np.sin(theta)) * abs(g.offset) / g.d_max
    return SPEED_MARGIN * cfg.limits.drive_rate * g.radius / np.maximum(per_rho, 1e-9)


def speed_limit_at(cfg: Config, phi: float, theta: float) -> float:
    """
    Return ``speed_limit`` at one finite (phi, theta), with scalar math.

    The same operations on the same numbers, without the few dozen numpy calls: it runs
    whenever the command changes. (Exact as long as math's and numpy's cos and sin agree,
    as they do on the platforms this runs on; test_core_speed_limit checks it.)
    """
    g = cfg.geometry
    c, s, cp, sp = math.cos(theta), math.sin(theta), math.cos(phi), math.sin(phi)
    d = g.d_max
    n2 = 0.0
    for x, y in g.axes.tolist():
        a, b = c * cp - s * y / d, c * sp + s * x / d
        n2 = max(n2, a * a + b * b)
    # sqrt is monotonic: the largest |(a, b)| is the square root of the largest a^2 + b^2
    per_rho = math.sqrt(n2) + abs(s) * abs(g.offset) / d
    return SPEED_MARGIN * cfg.limits.drive_rate * g.radius / max(per_rho, 1e-9)


def limit_twist(cfg: Config, twist: Sequence[float]):
    """
    Scale a twist down, keeping its direction, until the drives can follow it.

    Returns (twist, limited): limited is True when it had to be scaled.
    """
    vx, vy, w = (float(v) for v in twist)
    rho, phi, theta = to_sph(vx, vy, w, cfg.geometry.d_max)
    if math.isfinite(phi + theta):
        rmax = speed_limit_at(cfg, phi, theta)
    else:
        rmax = float(speed_limit(cfg, phi, theta))
    if rho <= rmax:
        return (vx, vy, w), False
    s = rmax / rho
    return (vx * s, vy * s, w * s), True


class BaseController:
    """The whole base controller of one robot; pure numpy, no ROS."""

    def __init__(self, cfg: Config, steer: Optional[Sequence[float]] = None):
        self.cfg = cfg
        self.icm: IcmController = make_icm_controller(cfg)
        self._limits_changed()
        self.reset(steer)

    # ------------------------------------------------------------ state
    def reset(self, steer: Optional[Sequence[float]] = None) -> None:
        """Start at rest from measured steer angles (default: all zero)."""
        g = self.cfg.geometry
        steer = np.zeros(g.n) if steer is None else np.asarray(steer, float)
        phi, theta, mis = kin.icm_from_steer(g, steer)
        if mis > ALIGN_TOL:
            pts = self.icm.points_near(phi, phi)[:, :2]
            if clearance(phi, theta, pts, self.cfg.mpc.a, self.cfg.mpc.b) < ALIGN_CLEARANCE:
                phi, theta = self._alignment_icm(steer)
        self.x = np.array([phi, theta, 0.0, 0.0])
        self.rho, self.rho_dot = 0.0, 0.0
        self.target = np.array([phi, theta, 0.0])
        self._branch = None
        self._target_key = None
        self._stopping = False
        self.last = kin.WheelCommand(steer.copy(), np.zeros(g.n), np.zeros(g.n))
        goal = kin.steer_angles(g, phi, theta, steer)
        self.align_goal = goal if mis > ALIGN_TOL else None
        self.icm.reset()

    def _alignment_icm(self, steer: np.ndarray):
        """
        Pick the ICM misaligned wheels are turned to when the best fit is near a singularity.

        The one that needs the least steering, but clear of the singular points: at a
        singular point one wheel's heading is undefined, and leaving it later would turn
        that wheel by up to pi in one period.
        """
        g, m = self.cfg.geometry, self.cfg.mpc
        p, t = np.meshgrid(np.linspace(-np.pi, np.pi, 145), np.linspace(-1.5, 1.5, 61))
        p, t = p.ravel(), t.ravel()
        cost = (1.0 - np.cos(kin.steer_angles(g, p, t) - steer)).sum(axis=-1)
        pts = self.icm.points_near(-np.pi, np.pi)[:, :2]
        cost = np.where(clearance(p, t, pts, m.a, m.b) < ALIGN_CLEARANCE, np.inf, cost)
        i = int(np.argmin(cost))
        return float(p[i]), float(t[i])

    def set_config(self, cfg: Config) -> None:
        """Change tuning at run time; the state is kept, the ICM controller renewed."""
        changed = cfg.controller != self.cfg.controller or cfg.mpc != self.cfg.mpc \
            or cfg.pf != self.cfg.pf
        self.cfg = cfg
        self._limits_changed()
        if changed:
            self.icm = make_icm_controller(cfg)

    def _limits_changed(self) -> None:
        g, lim = self.cfg.geometry, self.cfg.limits
        self._inv_rate = 1.0 / (RATE_MARGIN * lim.rate_vector(g.n))
        self._inv_acc = 1.0 / (ACC_MARGIN * lim.acc_vector(g.n) * self.cfg.period)
        self._k_steps = np.arange(self.cfg.mpc.horizon + 200, dtype=float)
        self._recovery_key = None
        self._clr_key = None
        self._scalar_limits = (RATE_MARGIN * lim.steer_rate, RATE_MARGIN * lim.drive_rate,
                               ACC_MARGIN * lim.steer_acc * self.cfg.period,
                               ACC_MARGIN * lim.drive_acc * self.cfg.period)
        self._steer_limits = g.has_steer_limits
        self._axes = [tuple(p) for p in g.axes.tolist()]
        self._limit_key = None
        # the speed limit is never below this anywhere on the sphere (grid, 2 % margin)
        p, t = np.meshgrid(np.linspace(-np.pi, np.pi, 91), np.linspace(-1.57, 1.57, 61))
        self._speed_floor = 0.98 * float(speed_limit(self.cfg, p.ravel(), t.ravel()).min())

    @property
    def at_rest(self) -> bool:
        """Tell whether the setpoints are all zero rates."""
        return not (self.last.steer_rate.any() or self.last.drive_rate.any())

    # ------------------------------------------------------------ target choice
    def choose_target(self, twist: Sequence[float]) -> np.ndarray:
        """
        Return (phi_d, theta_d, rho_d): the cheapest equivalent form of the command.

        Zero twist keeps the current (phi, theta). Among (phi + pi, -theta, -rho) and the
        2 pi copies, the one whose path steers the wheels least (plus a small term for
        rho having to change) is taken for all wheels together; a new choice must save
        ``target_hysteresis`` rad of steering before it replaces the old one. The choice
        is made again only when the command changes.
        """
        cfg = self.cfg
        key = tuple(map(float, twist))
        if key == self._target_key:
            return self.target
        self._target_key = key
        rho, phi, theta = to_sph(*twist, cfg.geometry.d_max)
        if rho < cfg.rho_epsilon:
            self._branch = None
            return np.array([self.x[0], self.x[1], 0.0])
        cands = np.array(equivalents(rho, phi, theta, self.x[0]))
        costs = self.path_costs(cands[:, 1:]) + np.abs(cands[:, 0] - self.rho)
        best = int(np.argmin(costs))
        if self._branch is not None and self._branch != best:
            if costs[best] > costs[self._branch] - cfg.target_hysteresis:
                best = self._branch
        self._branch = best
        return np.array([cands[best][1], cands[best][2], cands[best][0]])

    def path_costs(self, goals: np.ndarray) -> np.ndarray:
        """Steering cost of moving the ICM from the state to each (phi, theta) of goals."""
        routes = getattr(self.icm, 'route_costs', None)
        if routes is not None:
            return routes(self.x[:2], goals)
        route = getattr(self.icm, 'route_cost', None)
        if route is not None:
            return np.array([route(self.x[:2], gl) for gl in goals])
        path = self.x[:2] + _PATH_SAMPLES * (goals - self.x[:2])          # (17, C, 2)
        beta = kin.steer_angles(self.cfg.geometry, path[..., 0], path[..., 1])
        steer = np.abs(wrap(np.diff(beta, axis=0))).sum(axis=0).max(axis=-1)
        return steer + 0.05 * np.hypot(*(goals - self.x[:2]).T)

    # ------------------------------------------------------------ one period
    def update(self, twist: Optional[Sequence[float]], feedback_ok: bool = True) -> Output:
        """
        One control period. ``twist`` None means: no valid command (stop).

        With ``feedback_ok`` False (joint states missing or bad) the base is brought to rest
        and held there, steering where it is.
        """
        cfg, g = self.cfg, self.cfg.geometry
        limited = False
        self._stopping = twist is None or not feedback_ok or \
            not all(map(math.isfinite, twist))
        if self._stopping:
            twist = (0.0, 0.0, 0.0)
        else:
            key = tuple(twist)
            if key != self._limit_key:
                self._limit_key, self._limited = key, limit_twist(cfg, twist)
            twist, limited = self._limited
        if self.align_goal is not None:
            return self._align(limited)
        t0 = time.perf_counter()
        self.target = self.choose_target(twist)
        x = self.x.tolist()
        settled = self.target[2] == 0.0 and self.rho == 0.0 and self.rho_dot == 0.0
        if settled and x[2] == 0.0 and x[3] == 0.0 and self.at_rest:
            # at rest and told to stay: nothing to solve, the setpoints stay what they are
            self.icm.reset()
            return Output(self.last, x[0], x[1], 0.0,
                          self.target.copy(), 1.0, math.inf, 1e3 * (time.perf_counter() - t0),
                          0, 0.0, False, limited)
        self.icm.rho_context = (float(self.rho), float(self.rho_dot), float(self.target[2]))
        res = self.icm.step(self.x, self.target[:2])
        x1 = np.array(res.x_next, dtype=float)          # a copy: desaturation may blend it
        self._guarded = not math.isfinite(x1.sum()) and not settled
        if not math.isfinite(x1.sum()) or settled:
            # a controller must never break the loop; and once the base has stopped and is
            # told to stay, moving the ICM only turns wheels: it is braked to a hold, so
            # the steering comes to rest and is kept exactly (an ICM controller may still
            # creep, e.g. pushed by a potential or easing along a route)
            v = self.x[2:]
            sp = float(np.hypot(v[0], v[1]))
            v = v * max(0.0, 1.0 - ICM_BRAKE * cfg.period / sp) if sp > 0 else v
            x1 = np.concatenate([self.x[:2] + cfg.period * v, v])
        rho_goal = self._rho_goal(res.horizon)
        r1, rd1 = self._rho_step(rho_goal)
        s, cmd = self._desaturate(x1, r1, rd1, res.horizon)
        x1 = x1.tolist()                                # (after: desaturation may blend it)
        phi, theta = x[0] + s * (x1[0] - x[0]), x[1] + s * (x1[1] - x[1])
        self.x = np.array([phi, theta, s * x1[2], s * x1[3]])
        self.rho = self.rho + s * (r1 - self.rho)
        self.rho_dot = s * rd1
        self._settle()
        if not self._finite(cmd):                # cannot happen with finite state; be safe
            cmd = kin.WheelCommand(self.last.steer.copy(), np.zeros(g.n), np.zeros(g.n))
            self.x[2:], self.rho_dot = 0.0, 0.0
            self._guarded = True
        self.last = cmd
        solve_ms = 1e3 * (time.perf_counter() - t0)
        # (phi, theta are self.x[:2]: _settle and the fallback change the rates only)
        clr = self._clearance(phi, theta) if abs(self.rho) > cfg.rho_epsilon else math.inf
        return Output(cmd, phi, theta, float(self.rho),
                      self.target.copy(), float(s), clr, solve_ms, res.iterations,
                      float(res.cost), False, limited, guarded=self._guarded)

    # ------------------------------------------------------------ pieces
    def _clearance(self, phi: float, theta: float) -> float:
        """
        Return ``potentials.clearance`` of (phi, theta) to the singular points near it.

        The same numbers, cheaper per period: the points are kept while phi stays between
        the same multiples of pi (the range ``points_near`` picks the points by), as
        floats: for the few points (eight on four wheels) scalar math is cheaper than
        numpy's per-call overhead (x * x is numpy's ``** 2``), and the square root is taken
        of the smallest squared distance only.
        """
        key = (self.icm, math.floor(phi / math.pi), math.ceil(phi / math.pi))
        if key != self._clr_key:           # the point set changes with these (points_near)
            pts = self.icm.points_near(phi, phi)
            self._clr_key, self._clr_pts = key, [tuple(p) for p in pts[:, :2].tolist()]
        m = self.cfg.mpc
        a, b = m.a, m.b
        d2 = [((phi - p) / a) * ((phi - p) / a) + ((theta - t) / b) * ((theta - t) / b)
              for p, t in self._clr_pts]
        # (phi is finite: math.floor took it; a NaN theta gives NaN, as numpy's min does)
        return math.sqrt(min(d2)) if theta == theta else math.nan

    def _rho_goal(self, horizon: Optional[np.ndarray]) -> float:
        """
        Return the rho the filter aims at now: the command's, projected and capped.

        Projected: while the ICM is still on its way, the twist that best approximates the
        command in the current direction (phi, theta) is rho_d cos(gamma), gamma the angle
        between the two directions on the twist sphere. rho does not grow beyond that (a
        forward command with rotation added would otherwise overshoot vx while theta
        catches up), but a speed the base already has is kept while it turns.
        Capped: the drives stay within limits along the predicted path.
        """
        p, t = self.x.tolist()[:2]
        pd, td, rd = self.target.tolist()
        cos_g = math.cos(t) * math.cos(td) * math.cos(p - pd) + math.sin(t) * math.sin(td)
        keep = abs(self.rho) / abs(rd) if self.rho * rd > 0.0 else 0.0
        goal = rd * min(1.0, max(cos_g, keep, 0.0))
        if abs(goal) <= self._speed_floor:
            return goal
        pts = self.x[None, :2] if horizon is None else horizon[::4, :2]
        pts = np.vstack([pts, self.target[None, :2]])
        cap = float(speed_limit(self.cfg, pts[:, 0], pts[:, 1]).min())
        return min(max(goal, -cap), cap)

    def _rho_step(self, goal: float):
        """
        Advance rho one step: the second-order filter (semi-implicit Euler), or the stop.

        A stop for want of a valid command or feedback brakes at ``stop_deceleration``
        instead of easing out through the filter: the base should not coast for a second
        when nobody commands it (the desaturation keeps the drive limits).
        """
        f, dt = self.cfg.rho_filter, self.cfg.period
        if self._stopping:
            dv = self.cfg.stop_deceleration * dt
            rho = self.rho - min(max(self.rho, -dv), dv)
            return rho, (0.0 if rho == 0.0 else (rho - self.rho) / dt)
        acc = (f.stiffness * (goal - self.rho) - f.damping * self.rho_dot) / f.mass
        rd = self.rho_dot + dt * acc
        return self.rho + dt * rd, rd

    def _fold(self, steer: np.ndarray) -> np.ndarray:
        """Shift steer targets by 2 pi into the joint ranges where they left them."""
        g = self.cfg.geometry
        steer = np.where(steer > g.steer_upper, steer - 2 * np.pi, steer)
        steer = np.where(steer < g.steer_lower, steer + 2 * np.pi, steer)
        return np.clip(steer, g.steer_lower, g.steer_upper)

    @staticmethod
    def _finite(cmd: kin.WheelCommand) -> bool:
        return math.isfinite(sum(cmd.steer.tolist()) + sum(cmd.steer_rate.tolist())
                             + sum(cmd.drive_rate.tolist()))

    def _desaturate(self, x1, r1, rd1, horizon):
        """
        Find the largest time scale s in [0, 1] for which the step keeps every limit.

        The ICM step and the rho step are scaled together (the motion is slowed in time,
        the wheels stay on one ICM). Lookahead: if the predicted horizon needs s_k < 1 at
        step k, the scale now is capped by s_k plus what the acceleration limits let it
        recover in k steps, so the base brakes early instead of too late; likewise for the
        accelerations the horizon shows (``_acc_cap``). The cap is tried first (almost
        always feasible); otherwise a grid of smaller scales is searched and the feasible
        one closest to the cap taken, then scales above the cap, then the step blended
        towards coasting on (the least overloaded as the very last resort).
        """
        dt = self.cfg.period
        s_cap = self._lookahead_cap(horizon, r1)
        fast = self._evaluate_scale(s_cap, x1, r1)
        if fast is not None:
            return s_cap, fast
        S = np.linspace(s_cap, 0.0, SCALE_STEPS)
        over, beta, srs, drs = self._evaluate_scales(S, x1, r1)
        ok = np.flatnonzero(over <= 1.0)
        if not len(ok) and s_cap < 1.0:
            # the lookahead cap is advice: if nothing below it keeps the limits now, the
            # smallest feasible scale above it is better than a violation
            S = np.linspace(s_cap, 1.0, SCALE_STEPS)
            over, beta, srs, drs = self._evaluate_scales(S, x1, r1)
            ok = np.flatnonzero(over <= 1.0)
        if not len(ok):
            # no time scale of the controller's step keeps the limits (its ICM velocity
            # turned too sharply, e.g. a PF pushed by a potential): blend the step towards
            # coasting on with the current ICM velocity, which continues the last setpoints
            # (x1 is changed in place: the caller applies the scale to the blended step)
            self._guarded = True             # the controller's step is not kept as it is
            coast = np.concatenate([self.x[:2] + dt * self.x[2:], self.x[2:]])
            step = x1.copy()
            for lam in np.linspace(0.1, 1.0, 10):
                x1[:] = (1.0 - lam) * step + lam * coast
                S = np.linspace(1.0, 0.0, SCALE_STEPS)
                over, beta, srs, drs = self._evaluate_scales(S, x1, r1)
                ok = np.flatnonzero(over <= 1.0)
                if len(ok):
                    break
        if not len(ok):
            self._guarded = True
        i = int(ok[0]) if len(ok) else int(np.argmin(over))
        cmd = kin.WheelCommand(beta[i], srs[i], drs[i])
        if self._steer_limits:
            cmd.steer = self._fold(cmd.steer)
        return float(S[i]), cmd

    def _lookahead_cap(self, horizon: Optional[np.ndarray], rho: float) -> float:
        """
        Return the time scale the predicted horizon allows now (1 without a horizon).

        The steer rate cap: step k may need at most its rate budget plus what the
        acceleration limit lets the scale recover in k steps; and ``_acc_cap``.
        """
        if horizon is None or len(horizon) < 2:
            return 1.0
        g, lim = self.cfg.geometry, self.cfg.limits
        h = horizon[1:]
        k, n = len(h), g.n
        srs, vc = kin.lookahead_table(g, h, rho)     # flat: step j at [j n, (j + 1) n)
        # the ICM controller's steering budget (if any) joins the hardware limit here:
        # the whole motion is slowed in time, early, where a wheel would steer faster
        budget = min(lim.steer_rate, self.icm.steer_rate_budget or lim.steer_rate)
        recovery, bounds = self._rate_recovery(budget, k)
        if k > 2:
            vc = vc / g.radius
            d_s, d_v = srs[n:] - srs[:-n], vc[n:] - vc[:-n]
            if bounds is not None and (np.abs(np.concatenate(
                    (srs, d_s, d_v + g.f * d_s))) <= bounds).all():
                # the common case, in one comparison: no steer rate above its budget
                # (then R_k / max(|sr|, 1e-9) >= 1: the rate cap is 1 exactly) and no
                # acceleration over its limit (``_acc_scale`` would return 1)
                return 1.0
        # min_k R_k / max(max_i |sr_ki|, 1e-9) taken over all (k, i) at once (the same
        # number: the division is monotonic)
        sr = np.maximum(np.abs(srs), 1e-9)
        s_cap = min(1.0, float((recovery / sr).min()))
        if k > 2:
            s_cap = min(s_cap, self._acc_scale(d_s, d_v))
        return s_cap

    def _rate_recovery(self, budget: float, k: int):
        """
        Return the steer rate each of k lookahead steps may use at full time scale.

        The rate budget plus what the acceleration limit adds over the steps before it,
        repeated for each wheel: shape (k * n,); and the bounds of the common-case test
        in ``_lookahead_cap``: these rates, then the steer and the drive acceleration
        limits per period for the (k - 1) n differences each (None if a rate is below
        1e-9: then the test would not be exact). Cached: they depend on the limits and
        the budget only.
        """
        key = (budget, k)
        if self._recovery_key != key:
            lim, dt, n = self.cfg.limits, self.cfg.period, self.cfg.geometry.n
            steps = self._k_steps[:k]
            self._recovery_key = key
            per_step = RATE_MARGIN * budget + steps * ACC_MARGIN * lim.steer_acc * dt
            self._recovery = np.repeat(per_step, n)
            a_s, a_d = ACC_MARGIN * lim.steer_acc * dt, ACC_MARGIN * lim.drive_acc * dt
            bounds = np.concatenate((self._recovery, np.full((k - 1) * n, a_s),
                                     np.full((k - 1) * n, a_d)))
            self._recovery_bounds = bounds if self._recovery.min() >= 1e-9 else None
        return self._recovery, self._recovery_bounds

    def _acc_cap(self, srs: np.ndarray, vc: np.ndarray) -> float:
        """
        Return the largest time scale keeping the accelerations along the horizon.

        srs, vc: the steer rates and contact speeds along the horizon (``lookahead_table``).
        """
        n = self.cfg.geometry.n
        srs, vc = srs.ravel(), vc.ravel() / self.cfg.geometry.radius
        return self._acc_scale(srs[n:] - srs[:-n], vc[n:] - vc[:-n])

    def _acc_scale(self, d_s: np.ndarray, d_v: np.ndarray) -> float:
        """
        Return the largest time scale keeping the accelerations along the horizon.

        d_s, d_v: the changes of the steer rates and of the contact speeds / radius from
        one lookahead step to the next, flat (step k at [k n, (k + 1) n)). Slowed down in
        time by s, the predicted steer rates change by s^2 times as much per period; the
        drive rates by s times the change of the contact speed plus s^2 times f times
        that of the steer rates (coupling). Braking early for what the horizon shows, as
        the rate cap does, keeps a fast pass near a singular point feasible.
        """
        g, lim, dt = self.cfg.geometry, self.cfg.limits, self.cfg.period
        n = g.n
        a_s, a_d = ACC_MARGIN * lim.steer_acc * dt, ACC_MARGIN * lim.drive_acc * dt
        if np.abs(d_s).max() <= a_s and np.abs(d_v + g.f * d_s).max() <= a_d:
            return 1.0                                   # the common case: no braking
        d_s, d_v = d_s.reshape(-1, n), d_v.reshape(-1, n)
        S = np.linspace(1.0, 0.0, SCALE_STEPS)[:, None, None]
        steer_ok = (S * S * np.abs(d_s) <= a_s).all(axis=(1, 2))
        drive_ok = (np.abs(S * d_v + S * S * g.f * d_s) <= a_d).all(axis=(1, 2))
        ok = np.flatnonzero(steer_ok & drive_ok)
        return float(S[ok[0], 0, 0]) if len(ok) else 0.0

    def _evaluate_scale(self, s, x1, r1) -> Optional[kin.WheelCommand]:
        """
        Return the setpoints at time scale s if they keep every limit, else None.

        Scalar math per wheel (the same formulas as ``_evaluate_scales``): the common case
        costs a few microseconds instead of a few dozen numpy calls.
        """
        g = self.cfg.geometry
        x0, x1 = self.x.tolist(), x1.tolist()
        s, r0, r1 = float(s), float(self.rho), float(r1)
        phi = x0[0] + s * (x1[0] - x0[0])
        th = x0[1] + s * (x1[1] - x0[1])
        dphi, dth = s * x1[2], s * x1[3]
        rho = r0 + s * (r1 - r0)
        f, radius, offset = g.f, g.radius, g.offset
        c, sn, cp, sp = math.cos(th), math.sin(th), math.cos(phi), math.sin(phi)
        d = g.d_max
        vx, vy, w = rho * c * cp, rho * c * sp, rho * sn / d
        prev = self.last.steer.tolist()
        last_s, last_d = self.last.steer_rate.tolist(), self.last.drive_rate.tolist()
        rmax_s, rmax_d, amax_s, amax_d = self._scalar_limits
        ccp, csp, scp, ssp = c * cp, c * sp, sn * cp, sn * sp
        da0, db0 = -c * sp * dphi, ccp * dphi
        pi, two_pi, eps = math.pi, 2 * math.pi, kin.SINGULAR_EPS
        beta, srs, drs = [], [], []
        for (x, y), prev_i, last_si, last_di in zip(self._axes, prev, last_s, last_d):
            a = ccp - sn * y / d
            b = csp + sn * x / d
            n2 = a * a + b * b
            if n2 < eps:
                return None
            da = da0 - (scp + c * y / d) * dth
            db = db0 + (c * x / d - ssp) * dth
            sr = (a * db - b * da) / n2
            bt = math.atan2(b, a)
            bt = prev_i + (bt - prev_i + pi) % two_pi - pi
            vc = (vx - w * y) * math.cos(bt) + (vy + w * x) * math.sin(bt) + w * offset
            dr = vc / radius + f * sr
            if abs(sr) > rmax_s or abs(dr) > rmax_d or abs(sr - last_si) > amax_s \
                    or abs(dr - last_di) > amax_d:
                return None
            beta.append(bt)
            srs.append(sr)
            drs.append(dr)
        cmd = kin.WheelCommand(np.array(beta), np.array(srs), np.array(drs))
        if self._steer_limits:
            cmd.steer = self._fold(cmd.steer)
        return cmd

    def _evaluate_scales(self, S, x1, r1):
        """Compute setpoints and their overload (max rate/limit ratio, 1 = at a limit) per s."""
        g = self.cfg.geometry
        Sc = S[:, None]
        pos = self.x[:2] + Sc * (x1[:2] - self.x[:2])
        vel = Sc * x1[2:]
        rho = self.rho + S * (r1 - self.rho)
        a, b, srs = kin.ab_and_rates(g, pos[:, 0], pos[:, 1], vel[:, 0], vel[:, 1])
        prev = self.last.steer
        raw = np.arctan2(b, a)
        beta = prev + (raw - prev + np.pi) % (2 * np.pi) - np.pi
        beta = np.where(a * a + b * b < kin.SINGULAR_EPS, prev, beta)
        vc = kin.contact_speed(g, pos[:, 0], pos[:, 1], rho, beta)
        drs = vc / g.radius + g.f * srs
        rates = np.concatenate([srs, drs], axis=1)
        over = np.maximum(np.abs(rates) * self._inv_rate,
                          np.abs(rates - self.last.rates()) * self._inv_acc).max(axis=1)
        return np.where(np.isfinite(over), over, np.inf), beta, srs, drs

    def _settle(self) -> None:
        """Snap tiny residual motion to exact rest, so a stopped base commands exact zeros."""
        if abs(self.target[2]) < self.cfg.rho_epsilon and abs(self.rho) < 1e-4 \
                and abs(self.rho_dot) < 1e-3:
            self.rho, self.rho_dot = 0.0, 0.0
            if np.hypot(*self.x[2:]) < 1e-3:
                self.x[2:] = 0.0

    def _align(self, limited: bool) -> Output:
        """At start-up: turn each wheel to the common ICM, no drive motion."""
        g, lim, dt = self.cfg.geometry, self.cfg.limits, self.cfg.period
        err = self.align_goal - self.last.steer
        rate_cap = min(ALIGN_RATE, lim.steer_rate)
        want = np.clip(4.0 * err, -rate_cap, rate_cap)
        acc = ACC_MARGIN * lim.steer_acc * dt
        sr = self.last.steer_rate + np.clip(want - self.last.steer_rate, -acc, acc)
        steer = self.last.steer + sr * dt
        done = np.abs(err).max() < 2e-3 and np.abs(sr).max() < 0.05
        if done:
            steer, sr = self.align_goal.copy(), np.zeros(g.n)
            self.align_goal = None
        drive = kin.drive_rates(g, np.zeros(g.n), sr)     # v_c = 0: the wheels do not roll
        drive_acc = ACC_MARGIN * lim.drive_acc * dt
        drive = self.last.drive_rate + np.clip(drive - self.last.drive_rate, -drive_acc,
                                               drive_acc)
        self.last = kin.WheelCommand(steer, sr, drive)
        return Output(self.last, float(self.x[0]), float(self.x[1]), 0.0, self.target.copy(),
                      0.0, math.inf, 0.0, 0, 0.0, True, limited)
