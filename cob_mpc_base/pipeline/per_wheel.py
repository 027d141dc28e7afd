"""
The per-wheel baseline ``per_wheel``: swerve inverse kinematics wheel by wheel, clamped.

What a swerve base usually runs (Care-O-bot's own ROS 1 undercarriage controller, the
ros2_controllers swerve controller), kept here as the reference the ICM controllers are
measured against. Every period, for each wheel on its own:

- the velocity of its steering axis under the commanded twist gives the heading beta;
  beta or beta + pi, whichever is nearer the wheel's current angle, is its target, the
  drive sign goes with it (a wheel whose axis does not move keeps its angle);
- the steer rate moves the wheel towards that target as fast as the joint allows: at most
  the rate limit, braking in time at the acceleration limit, each rate change within the
  acceleration limit;
- the drive rate is the contact speed along the target heading over the wheel radius, plus
  the coupling term of this period's steer rate, clamped to the drive rate and
  acceleration limits.

There is no ICM, no coordination between the wheels: a wheel that is clamped lags behind
the others, and the wheels fight until it has caught up. The interface is
``BaseController``'s (``update``, ``reset``, ``set_config``, ``at_rest``, ``x``, ``rho``,
``last``), so the node, the closed loop and the tools run it like any other controller.
``x`` and ``rho`` are the ICM state of the setpoints (the least-squares twist of the four
commanded wheels), for the run log and its figures.
"""

import math
import time
from typing import Optional, Sequence

import numpy as np

from .alignment import measured_motion
from .base_limits import BaseLimits, limit_base_twist
from .controller import limit_twist, Output
from .limits import ACC_MARGIN, RATE_MARGIN
from ..config import Config
from ..icm.potentials import clearance
from ..model import kinematics as kin
from ..model.twist_space import singular_copies, to_sph

AXIS_EPS = 1e-6           # m/s: a steering axis slower than this keeps its wheel's angle
BRAKE_GAIN = 0.5          # the steer rate aims at this fraction of the error per period


class PerWheelController:
    """Per-wheel inverse kinematics with per-wheel clamps (no ICM, no coordination)."""

    name = 'per_wheel'
    align_goal = None                  # no start-up alignment: each wheel turns on its own

    def __init__(self, cfg: Config, steer: Optional[Sequence[float]] = None):
        self.cfg = cfg
        self._limits_changed()
        self.reset(steer)

    # ------------------------------------------------------------ state
    def reset(self, steer: Optional[Sequence[float]] = None,
              steer_rate: Optional[Sequence[float]] = None,
              drive_rate: Optional[Sequence[float]] = None) -> None:
        """
        Start from measured joints: steer angles (default: all zero) and, if given, rates.

        Rates of a moving base are taken as the last setpoints (within the rate limits),
        so the wheels go on from the real motion; otherwise the base starts at rest.
        """
        g = self.cfg.geometry
        steer = np.zeros(g.n) if steer is None else np.asarray(steer, float).copy()
        steer = np.where(np.isfinite(steer), steer, 0.0)       # never start from NaN
        moving = measured_motion(self.cfg, steer, steer_rate, drive_rate)
        self._limit_key = None
        self._limited = ((0.0, 0.0, 0.0), False)
        if moving is None:
            self.last = kin.WheelCommand(steer, np.zeros(g.n), np.zeros(g.n))
            phi, theta, _ = kin.icm_from_steer(g, steer)
            rho, self._base_prev = 0.0, (0.0, 0.0, 0.0)   # base limits: the last command
        else:
            self.last, self._base_prev = moving.command, moving.twist
            phi, theta, rho = moving.phi, moving.theta, moving.rho
        self.x = np.array([phi, theta, 0.0, 0.0])
        self.rho, self.rho_dot = rho, 0.0
        self.target = np.array([phi, theta, rho])

    def set_config(self, cfg: Config) -> None:
        """Change tuning at run time; the state is kept."""
        self.cfg = cfg
        self._limits_changed()

    def _limits_changed(self) -> None:
        lim, dt = self.cfg.limits, self.cfg.period
        self._rate_s = RATE_MARGIN * lim.steer_rate
        self._rate_d = RATE_MARGIN * lim.drive_rate
        self._acc_s = ACC_MARGIN * lim.steer_acc
        self._acc_d = ACC_MARGIN * lim.drive_acc
        self._dt = dt
        self._base_limits = BaseLimits.from_values(self.cfg.values, dt)

    @property
    def at_rest(self) -> bool:
        """Tell whether the setpoints are all zero rates."""
        return not (self.last.steer_rate.any() or self.last.drive_rate.any())

    # ------------------------------------------------------------ the wheels
    def wheel_targets(self, twist: Sequence[float]):
        """
        Return (angles, contact speeds): each wheel's target heading and signed speed.

        The heading of the steering axis velocity, or that plus pi, whichever is nearer
        the wheel's current setpoint angle (the speed's sign goes with it); a wheel whose
        axis is (almost) still keeps its angle. Within the steer joint limits, when set.
        """
        g = self.cfg.geometry
        vx, vy, w = (float(v) for v in twist)
        prev = self.last.steer
        x, y = g.axes[:, 0], g.axes[:, 1]
        ux, uy = vx - w * y, vy + w * x
        speed = np.hypot(ux, uy)
        beta = np.arctan2(uy, ux)
        # the nearest of beta + k pi (k even: drive forwards, odd: backwards)
        k = np.round((prev - beta) / math.pi)
        if g.has_steer_limits:
            cand = beta[None, :] + math.pi * (k[None, :] + np.arange(-2.0, 3.0)[:, None])
            ok = (cand >= g.steer_lower) & (cand <= g.steer_upper)
            dist = np.where(ok, np.abs(cand - prev), np.inf)
            k = k + np.argmin(dist, axis=0) - 2.0
        angle = beta + math.pi * k
        sign = np.where(np.mod(k, 2.0) == 0.0, 1.0, -1.0)
        still = speed < AXIS_EPS
        angle = np.where(still, prev, angle)
        vc = np.where(still, 0.0, sign * speed) + w * g.offset
        return angle, vc

    def _steer_step(self, angle: np.ndarray):
        """Return (steer, steer rate, clamped) moving each wheel towards its angle."""
        dt, a, r = self._dt, self._acc_s, self._rate_s
        prev, last = self.last.steer, self.last.steer_rate
        err = angle - prev
        # as fast as the wheel can still brake at the acceleration limit, never past the
        # target within one period, at most the rate limit
        want = np.sign(err) * np.minimum(np.sqrt(2.0 * a * np.abs(err)),
                                         BRAKE_GAIN * np.abs(err) / dt)
        clamped = np.abs(want) > r
        want = np.clip(want, -r, r)
        step = a * dt
        clamped |= np.abs(want - last) > step
        sr = last + np.clip(want - last, -step, step)
        # the angle a joint following these rates reaches (trapezoid rule, as it integrates)
        return prev + 0.5 * (last + sr) * dt, sr, bool(clamped.any())

    def _drive_step(self, vc: np.ndarray, sr: np.ndarray):
        """Return (drive rate, clamped): contact speed and coupling, clamped."""
        g = self.cfg.geometry
        want = vc / g.radius + g.f * sr
        clamped = np.abs(want) > self._rate_d
        want = np.clip(want, -self._rate_d, self._rate_d)
        step = self._acc_d * self._dt
        last = self.last.drive_rate
        clamped |= np.abs(want - last) > step
        return last + np.clip(want - last, -step, step), bool(clamped.any())

    # ------------------------------------------------------------ one period
    def update(self, twist: Optional[Sequence[float]], feedback_ok: bool = True) -> Output:
        """
        One control period. ``twist`` None means: no valid command (stop).

        With ``feedback_ok`` False the base is brought to rest, steering where it is.
        ``guarded`` in the result: a clamp had to change what the kinematics asked for
        (or a non-finite value was replaced by a hold).
        """
        t0 = time.perf_counter()
        g = self.cfg.geometry
        limited = False
        stop = twist is None or not feedback_ok or not all(map(math.isfinite, twist))
        if stop:
            twist = (0.0, 0.0, 0.0)
            self._base_prev = twist       # a stop is not ramped (the clamps brake the wheels)
        else:
            # the base limits (speed, acceleration) as for the ICM controllers, then the joints'
            twist = limit_base_twist(self._base_limits, tuple(float(v) for v in twist),
                                     self._base_prev)
            self._base_prev = tuple(twist)
            key = tuple(float(v) for v in twist)
            if key != self._limit_key:
                self._limit_key, self._limited = key, limit_twist(self.cfg, key)
            twist, limited = self._limited
        angle, vc = self.wheel_targets(twist)
        steer, sr, clamp_s = self._steer_step(angle)
        dr, clamp_d = self._drive_step(vc, sr)
        cmd = kin.WheelCommand(steer, sr, dr)
        guarded = clamp_s or clamp_d
        if not (np.isfinite(steer).all() and np.isfinite(sr).all() and np.isfinite(dr).all()):
            cmd = kin.WheelCommand(self.last.steer.copy(), np.zeros(g.n), np.zeros(g.n))
            guarded = True
        self.last = cmd
        rho_d, phi_d, theta_d = to_sph(*twist, g.d_max)
        self.target = np.array([phi_d, theta_d, rho_d])
        self._observe(cmd)
        clr = self._clearance() if abs(self.rho) > self.cfg.rho_epsilon else math.inf
        return Output(command=cmd, phi=float(self.x[0]), theta=float(self.x[1]),
                      rho=float(self.rho), target=self.target.copy(), scale=1.0, clearance=clr,
                      solve_ms=1e3 * (time.perf_counter() - t0), limited=limited,
                      guarded=guarded)

    def _observe(self, cmd: kin.WheelCommand) -> None:
        """Set x and rho to the ICM state of the setpoints (least-squares twist)."""
        g, dt = self.cfg.geometry, self._dt
        v_c = g.radius * (cmd.drive_rate - g.f * cmd.steer_rate)
        tw, _ = kin.rigid_fit(g, cmd.steer, v_c)
        rho, phi, theta = to_sph(*tw.tolist(), g.d_max)
        p0, t0 = float(self.x[0]), float(self.x[1])
        if not math.isfinite(rho + phi + theta) or rho < self.cfg.rho_epsilon:
            phi, theta, rho = p0, t0, (rho if math.isfinite(rho) else 0.0)
        else:
            phi = p0 + (phi - p0 + math.pi) % (2.0 * math.pi) - math.pi
        self.rho_dot = (rho - self.rho) / dt
        self.x = np.array([phi, theta, (phi - p0) / dt, (theta - t0) / dt])
        self.rho = rho

    def _clearance(self) -> float:
        """Return the normalised distance of the setpoints' ICM to the nearest singular point."""
        phi, theta = float(self.x[0]), float(self.x[1])
        pts = singular_copies(self.cfg.geometry, phi, phi)
        m = self.cfg.mpc
        return float(clearance(phi, theta, pts[:, :2], m.a, m.b))
