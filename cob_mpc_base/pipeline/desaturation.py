"""
Coordinated desaturation: the whole motion slowed in time until every joint keeps its limits.

The ICM step and the rho step of one period are scaled together by a time scale s in
[0, 1], so the wheels stay on one ICM instead of one wheel being clamped. A setpoint's steer
rate is its angle step over the period (``steer_rates``): the rate at which the wheel goes
from the last setpoint's angle to the new one, the slope a position servo interpolating its
setpoints follows, and the rate the limits are checked for; so angles and rates describe one
motion whatever s is (the ICM velocity at the end of the step, scaled by s, is not: the
angles move by s times the step, which the end rate does not describe where the ICM
accelerates, nor where s < 1). A lookahead over
the ICM controller's predicted horizon caps s early where the path ahead would need it
(steer rates above the budget, accelerations above the limits), so the base brakes in time.

``Desaturation.evaluate_scales`` is the formula (numpy, many scales at once);
``evaluate_scale`` is the same formulas for one scale with scalar math, the common case of
every period.
"""

import math
from typing import NamedTuple, Optional

import numpy as np

from .limits import ACC_MARGIN, RATE_MARGIN
from ..config import Config
from ..model import kinematics as kin
from ..model.lookahead import lookahead_table

SCALE_STEPS = 41          # candidate time scales evaluated by the desaturation


class Scaled(NamedTuple):
    """The time scale the desaturation applies and the setpoints at that scale."""

    scale: float
    command: kin.WheelCommand


class RateRecovery(NamedTuple):
    """Steer rate each lookahead step may use, and the bounds of the common-case test."""

    per_step: np.ndarray             # (k n,): the rate budget plus what acceleration adds
    bounds: Optional[np.ndarray]     # rates, then steer / drive acceleration limits


class ScalarLimits(NamedTuple):
    """The limits one setpoint is checked against (margins applied, per period for acc)."""

    steer_rate: float
    drive_rate: float
    steer_acc: float
    drive_acc: float


class Scales(NamedTuple):
    """Setpoints at each candidate scale and their overload (1 = at a limit)."""

    over: np.ndarray
    beta: np.ndarray
    steer_rate: np.ndarray
    drive_rate: np.ndarray


def steer_rates(prev, steer, dt: float):
    """
    Return the steer rates that take the wheels from ``prev`` to ``steer`` in one period dt.

    ``steer`` is the heading copy nearest ``prev`` (differences within pi), before any fold
    into the joint range (a 2 pi shift does not turn the wheel). Floats or arrays.
    """
    return (steer - prev) / dt


def fold_steer(cfg: Config, steer: np.ndarray) -> np.ndarray:
    """Shift steer targets by 2 pi into the joint ranges where they left them."""
    g = cfg.geometry
    steer = np.where(steer > g.steer_upper, steer - 2 * np.pi, steer)
    steer = np.where(steer < g.steer_lower, steer + 2 * np.pi, steer)
    return np.clip(steer, g.steer_lower, g.steer_upper)


class _Fallback:
    """
    The candidate setpoints of one desaturation, searched in order of preference.

    ``consider`` returns the first candidate that keeps the hardware limits and the steer
    rate budget; meanwhile it remembers, among those that keep the hardware limits only,
    the one with the smallest steer rate, else the least overloaded (``result``).
    """

    def __init__(self) -> None:
        self.key = (math.inf, math.inf)      # (hardware feasible ? 0 : overload, steer rate)
        self.pick = None
        self.lam = 0.0

    def consider(self, S: np.ndarray, sc: 'Scales', steer_cap: float, lam: float
                 ) -> Optional[Scaled]:
        """Return the first scale of S within limits and budget, else None (remembered)."""
        over, beta, srs, drs = sc
        peak = np.abs(srs).max(axis=1)
        feasible = over <= 1.0
        ok = np.flatnonzero(feasible & (peak <= steer_cap))
        if len(ok):
            i = int(ok[0])
            return Scaled(float(S[i]), kin.WheelCommand(beta[i], srs[i], drs[i]))
        if feasible.any():
            i = int(np.flatnonzero(feasible)[np.argmin(peak[feasible])])
            key = (0.0, float(peak[i]))
        else:
            i = int(np.argmin(over))
            key = (float(over[i]), float(peak[i]))
        if key < self.key:
            self.key, self.lam = key, lam
            self.pick = Scaled(float(S[i]), kin.WheelCommand(beta[i], srs[i], drs[i]))
        return None

    def result(self) -> Scaled:
        """Return the remembered candidate."""
        return self.pick


class Desaturation:
    """The time scaling of one configuration (what depends on the limits only, cached)."""

    def __init__(self, cfg: Config):
        self.cfg = cfg
        g, lim = cfg.geometry, cfg.limits
        self._inv_rate = 1.0 / (RATE_MARGIN * lim.rate_vector(g.n))
        self._inv_acc = 1.0 / (ACC_MARGIN * lim.acc_vector(g.n) * cfg.period)
        self._k_steps = np.arange(cfg.mpc.horizon + 200, dtype=float)
        self._recovery_key = None
        self._recovery: Optional[RateRecovery] = None
        self._scalar_limits = ScalarLimits(RATE_MARGIN * lim.steer_rate,
                                           RATE_MARGIN * lim.drive_rate,
                                           ACC_MARGIN * lim.steer_acc * cfg.period,
                                           ACC_MARGIN * lim.drive_acc * cfg.period)
        self._steer_limits = g.has_steer_limits
        self._axes = [tuple(p) for p in g.axes.tolist()]
        self.guarded = False       # the last step had to be replaced (blended, or overloaded)
        self.clamped = False       # ... and each joint clamped on its own (not one ICM)

    def desaturate(self, x0: np.ndarray, rho0: float, last: kin.WheelCommand, x1: np.ndarray,
                   r1: float, horizon: Optional[np.ndarray], budget) -> Scaled:
        """
        Find the largest time scale s in [0, 1] for which the step keeps every limit.

        From the state x0 (phi, theta, phi_dot, theta_dot), rho0 and the last setpoints to
        the step x1, r1. Lookahead: if the predicted horizon needs s_k < 1 at step k, the
        scale now is capped by s_k plus what the acceleration limits let it recover in k
        steps, so the base brakes early instead of too late; likewise for the
        accelerations the horizon shows (``acc_scale``); ``budget`` is the ICM
        controller's steering rate budget (None or 0: the hardware limit).

        Every candidate must keep the hardware limits and should keep the budget. The cap
        is tried first (almost always feasible); otherwise a grid of smaller scales is
        searched and the feasible one closest to the cap taken, then scales above the
        cap, then the step blended towards coasting on with the current ICM velocity
        (which continues the last setpoints, so it keeps the budget whenever they did).
        Only when no candidate keeps the budget is the one that keeps the hardware limits
        with the smallest steer rate taken (the least overloaded as the very last
        resort). x1 may be changed in place (the blend).
        """
        dt = self.cfg.period
        self.guarded = self.clamped = False
        lim = self.cfg.limits
        steer_cap = min(lim.steer_rate, budget or lim.steer_rate)
        s_cap = self.lookahead_cap(horizon, r1, budget)
        fast = self.evaluate_scale(s_cap, x0, rho0, last, x1, r1, steer_cap)
        if fast is not None:
            return Scaled(s_cap, fast)
        best = _Fallback()
        grids = [np.linspace(s_cap, 0.0, SCALE_STEPS)]
        if s_cap < 1.0:
            # the lookahead cap is advice: if nothing below it keeps the limits now, the
            # smallest feasible scale above it is better than a violation
            grids.append(np.linspace(s_cap, 1.0, SCALE_STEPS))
        for S in grids:
            found = best.consider(S, self.evaluate_scales(S, x0, rho0, last, x1, r1),
                                  steer_cap, 0.0)
            if found is not None:
                return self._folded(found)
        self.guarded = True              # the controller's step is not kept as it is
        # no time scale of the controller's step keeps the limits and the budget (its ICM
        # velocity turned too sharply, e.g. a PF pushed by a potential, or an ICM close to
        # a singular point): blend the step towards coasting on with the current ICM
        # velocity, which continues the last setpoints (x1 is changed in place: the caller
        # applies the scale to the blended step)
        coast = np.concatenate([x0[:2] + dt * x0[2:], x0[2:]])
        step = x1.copy()
        S = np.linspace(1.0, 0.0, SCALE_STEPS)
        for lam in np.linspace(0.1, 1.0, 10):
            x1[:] = (1.0 - lam) * step + lam * coast
            found = best.consider(S, self.evaluate_scales(S, x0, rho0, last, x1, r1),
                                  steer_cap, float(lam))
            if found is not None:
                return self._folded(found)
        x1[:] = (1.0 - best.lam) * step + best.lam * coast
        out = best.result()
        if best.key[0] > 1.0:
            # not even that keeps the hardware limits: the limits are hard, one ICM is not
            # (the very last resort): each joint's rate clamped to what it may do now
            out = Scaled(out.scale, self._clamped(out.command, last))
            self.clamped = True
        return self._folded(out)

    def _clamped(self, cmd: kin.WheelCommand, last: kin.WheelCommand) -> kin.WheelCommand:
        """Return ``cmd`` with each rate clamped to the rate and acceleration limits."""
        n, dt = self.cfg.geometry.n, self.cfg.period
        rate_max, step_max = 1.0 / self._inv_rate, 1.0 / self._inv_acc
        prev = last.rates()
        rates = np.clip(cmd.rates(), np.maximum(-rate_max, prev - step_max),
                        np.minimum(rate_max, prev + step_max))
        return kin.WheelCommand(last.steer + dt * rates[:n], rates[:n], rates[n:])

    def _folded(self, scaled: Scaled) -> Scaled:
        """Return the setpoints with the steer targets folded into the joint ranges."""
        if self._steer_limits:
            scaled.command.steer = fold_steer(self.cfg, scaled.command.steer)
        return scaled

    def lookahead_cap(self, horizon: Optional[np.ndarray], rho: float, budget) -> float:
        """
        Return the time scale the predicted horizon allows now (1 without a horizon).

        The steer rate cap: step k may need at most its rate budget plus what the
        acceleration limit lets the scale recover in k steps; and ``acc_scale``.
        """
        if horizon is None or len(horizon) < 2:
            return 1.0
        g, lim = self.cfg.geometry, self.cfg.limits
        h = horizon[1:]
        k, n = len(h), g.n
        srs, vc = lookahead_table(g, h, rho)         # flat: step j at [j n, (j + 1) n)
        # the ICM controller's steering budget (if any) joins the hardware limit here:
        # the whole motion is slowed in time, early, where a wheel would steer faster
        budget = min(lim.steer_rate, budget or lim.steer_rate)
        recovery, bounds = self.rate_recovery(budget, k)
        if k > 2:
            vc = vc / g.radius
            d_s, d_v = srs[n:] - srs[:-n], vc[n:] - vc[:-n]
            if bounds is not None and (np.abs(np.concatenate(
                    (srs, d_s, d_v + g.f * d_s))) <= bounds).all():
                # the common case, in one comparison: no steer rate above its budget
                # (then R_k / max(|sr|, 1e-9) >= 1: the rate cap is 1 exactly) and no
                # acceleration over its limit (``acc_scale`` would return 1)
                return 1.0
        # min_k R_k / max(max_i |sr_ki|, 1e-9) taken over all (k, i) at once (the same
        # number: the division is monotonic)
        sr = np.maximum(np.abs(srs), 1e-9)
        s_cap = min(1.0, float((recovery / sr).min()))
        if k > 2:
            s_cap = min(s_cap, self.acc_scale(d_s, d_v))
        return s_cap

    def rate_recovery(self, budget: float, k: int) -> RateRecovery:
        """
        Return the steer rate each of k lookahead steps may use at full time scale.

        The rate budget plus what the acceleration limit adds over the steps before it,
        repeated for each wheel: shape (k * n,); and the bounds of the common-case test
        in ``lookahead_cap``: these rates, then the steer and the drive acceleration
        limits per period for the (k - 1) n differences each (None if a rate is below
        1e-9: then the test would not be exact). Cached: they depend on the limits and
        the budget only.
        """
        key = (budget, k)
        if self._recovery_key != key:
            lim, dt, n = self.cfg.limits, self.cfg.period, self.cfg.geometry.n
            steps = self._k_steps[:k]
            self._recovery_key = key
            per_step = np.repeat(RATE_MARGIN * budget + steps * ACC_MARGIN * lim.steer_acc * dt,
                                 n)
            a_s, a_d = ACC_MARGIN * lim.steer_acc * dt, ACC_MARGIN * lim.drive_acc * dt
            bounds = np.concatenate((per_step, np.full((k - 1) * n, a_s),
                                     np.full((k - 1) * n, a_d)))
            self._recovery = RateRecovery(per_step,
                                          bounds if per_step.min() >= 1e-9 else None)
        return self._recovery

    def acc_scale(self, d_s: np.ndarray, d_v: np.ndarray) -> float:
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

    def evaluate_scale(self, s, x0: np.ndarray, rho0: float, last: kin.WheelCommand,
                       x1: np.ndarray, r1, steer_cap: Optional[float] = None
                       ) -> Optional[kin.WheelCommand]:
        """
        Return the setpoints at time scale s if they keep every limit, else None.

        ``steer_cap``: a steer rate the setpoints must not exceed either (the budget).

        Scalar math per wheel (the same formulas as ``evaluate_scales``): the common case
        costs a few microseconds instead of a few dozen numpy calls.
        """
        g = self.cfg.geometry
        x0, x1 = x0.tolist(), x1.tolist()
        s, r0, r1 = float(s), float(rho0), float(r1)
        phi = x0[0] + s * (x1[0] - x0[0])
        th = x0[1] + s * (x1[1] - x0[1])
        rho = r0 + s * (r1 - r0)
        f, radius, offset = g.f, g.radius, g.offset
        c, sn, cp, sp = math.cos(th), math.sin(th), math.cos(phi), math.sin(phi)
        d = g.d_max
        vx, vy, w = rho * c * cp, rho * c * sp, rho * sn / d
        prev = last.steer.tolist()
        last_s, last_d = last.steer_rate.tolist(), last.drive_rate.tolist()
        rmax_s, rmax_d, amax_s, amax_d = self._scalar_limits
        if steer_cap is not None and steer_cap < rmax_s:
            rmax_s = steer_cap
        ccp, csp = c * cp, c * sp
        pi, two_pi, eps = math.pi, 2 * math.pi, kin.SINGULAR_EPS
        inv_dt = 1.0 / self.cfg.period
        beta, srs, drs = [], [], []
        for (x, y), prev_i, last_si, last_di in zip(self._axes, prev, last_s, last_d):
            a = ccp - sn * y / d
            b = csp + sn * x / d
            n2 = a * a + b * b
            if n2 < eps:
                return None
            bt = math.atan2(b, a)
            bt = prev_i + (bt - prev_i + pi) % two_pi - pi
            sr = (bt - prev_i) * inv_dt                 # steer_rates, as floats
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
            cmd.steer = fold_steer(self.cfg, cmd.steer)
        return cmd

    def evaluate_scales(self, S: np.ndarray, x0: np.ndarray, rho0: float,
                        last: kin.WheelCommand, x1: np.ndarray, r1) -> Scales:
        """Compute setpoints and their overload (max rate/limit ratio, 1 = at a limit) per s."""
        g = self.cfg.geometry
        Sc = S[:, None]
        pos = x0[:2] + Sc * (x1[:2] - x0[:2])
        rho = rho0 + S * (r1 - rho0)
        a, b = kin.wheel_ab(g, pos[:, 0], pos[:, 1])
        prev = last.steer
        raw = np.arctan2(b, a)
        beta = prev + (raw - prev + np.pi) % (2 * np.pi) - np.pi
        beta = np.where(a * a + b * b < kin.SINGULAR_EPS, prev, beta)
        srs = steer_rates(prev, beta, self.cfg.period)
        vc = kin.contact_speed(g, pos[:, 0], pos[:, 1], rho, beta)
        drs = vc / g.radius + g.f * srs
        rates = np.concatenate([srs, drs], axis=1)
        over = np.maximum(np.abs(rates) * self._inv_rate,
                          np.abs(rates - last.rates()) * self._inv_acc).max(axis=1)
        return Scales(np.where(np.isfinite(over), over, np.inf), beta, srs, drs)
