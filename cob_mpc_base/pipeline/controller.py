"""
From a commanded twist to the wheel setpoints, one control period at a time.

    command -> conditioning -> limiter -> equivalent target -> ICM controller -> rho filter
            -> coordinated desaturation (time scaling with lookahead) -> inverse kinematics

``BaseController`` is what the ROS node, the bag replay and the comparison all call. It
keeps the ICM state (phi, theta, phi_dot, theta_dot), rho and its rate, the last setpoints
and the start-up alignment, and guarantees that every setpoint it returns is finite and
within the rate and acceleration limits, with all wheels on one ICM. The stages live
beside it: ``conditioning`` (the command's direction held against jitter), ``limits`` (the
speed limit and the command limiter), ``targets`` (the choice among equivalent targets),
``desaturation`` (the time scaling and its lookahead) and ``alignment`` (start-up
alignment at rest).
"""

from dataclasses import dataclass, field
import math
import time
from typing import Dict, Optional, Sequence

import numpy as np

from .alignment import align_step, measured_motion, start_pose
from .base_limits import BaseLimits, limit_base_twist
from .conditioning import CommandConditioner
from .desaturation import Desaturation
from .limits import limit_twist, speed_floor, speed_limit, speed_limit_at, TwistLimiter
from .targets import path_costs, TargetChoice
from ..config import Config
from ..icm.base import IcmController, StepContext
from ..icm.registry import make_icm_controller
from ..model import kinematics as kin
from ..model.rho_filter import RhoDynamics
from ..model.twist_space import from_sph

ICM_BRAKE = 20.0          # rad/s^2: the ICM of a stopped base comes to rest at this rate


@dataclass(kw_only=True)
class Output:
    """Setpoints and what the controller knows about them (built by keyword)."""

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
    clamped: bool = False              # the last resort: each joint clamped to its limits,
    #                                    so the wheels are not exactly on one ICM


class BaseController:
    """The whole base controller of one robot; pure numpy, no ROS."""

    def __init__(self, cfg: Config, steer: Optional[Sequence[float]] = None):
        self.cfg = cfg
        self.icm: IcmController = make_icm_controller(cfg)
        self._choice = TargetChoice()
        self._limits_changed()
        self.reset(steer)

    # ------------------------------------------------------------ state
    def reset(self, steer: Optional[Sequence[float]] = None,
              steer_rate: Optional[Sequence[float]] = None,
              drive_rate: Optional[Sequence[float]] = None) -> None:
        """
        Start from measured joints: steer angles (default: all zero) and, if given, rates.

        Without rates, or with rates of a base at rest, the controller starts at rest (with
        the start-up alignment if the wheels disagree). Rates of a moving base: it starts
        from that motion (``alignment.measured_motion``), the measured rates as the last
        setpoints, so the next setpoints continue from the real motion within the limits.
        """
        g = self.cfg.geometry
        steer = np.zeros(g.n) if steer is None else np.asarray(steer, float)
        moving = measured_motion(self.cfg, steer, steer_rate, drive_rate)
        if moving is None:
            phi, theta, self.align_goal = start_pose(self.cfg, self.icm, steer)
            rho, self.last = 0.0, kin.WheelCommand(steer.copy(), np.zeros(g.n), np.zeros(g.n))
            self._base_prev = (0.0, 0.0, 0.0)   # base limits: the last limited command
        else:
            phi, theta, rho, self.align_goal = moving.phi, moving.theta, moving.rho, None
            self.last, self._base_prev = moving.command, moving.twist
        self.x = np.array([phi, theta, 0.0, 0.0])
        self.rho, self.rho_dot = rho, 0.0
        self.target = np.array([phi, theta, rho])
        self._choice.forget()
        self._conditioner.reset()
        self._stopping = False
        self.icm.reset()

    def place(self, phi: float, theta: float, rho: float) -> None:
        """
        Put the ICM at (phi, theta) at rest with speed rho, and forget the target choice.

        For questions about the target choice (which form would be chosen from here):
        the setpoints and the alignment are left as they are.
        """
        self.x = np.array([phi, theta, 0.0, 0.0])
        self.rho = rho
        self._choice.forget()

    def set_config(self, cfg: Config) -> None:
        """Change tuning at run time; the state is kept, the ICM controller renewed."""
        changed = cfg.controller != self.cfg.controller or cfg.mpc != self.cfg.mpc \
            or cfg.pf != self.cfg.pf
        self.cfg = cfg
        self._limits_changed()
        if changed:
            self.icm = make_icm_controller(cfg)

    def _limits_changed(self) -> None:
        self._limiter = TwistLimiter(self.cfg)
        self._conditioner = CommandConditioner(self.cfg.geometry.d_max, self.cfg.rho_epsilon,
                                               self.cfg.geometry.axes)
        self.desaturation = Desaturation(self.cfg)
        self._clr_key = None
        self._speed_floor = speed_floor(self.cfg)
        self._base_limits = BaseLimits.from_values(self.cfg.values, self.cfg.period)
        self._base_active = self._base_limits.active

    @property
    def at_rest(self) -> bool:
        """Tell whether the setpoints are all zero rates."""
        return not (self.last.steer_rate.any() or self.last.drive_rate.any())

    # ------------------------------------------------------------ target choice
    def choose_target(self, twist: Sequence[float]) -> np.ndarray:
        """
        Return (phi_d, theta_d, rho_d): the cheapest equivalent form of the command.

        See ``targets.TargetChoice.choose``: made again only when the command changes.
        """
        return self._choice.choose(self.cfg, self.icm, twist, self.x, self.rho, self.target)

    def path_costs(self, goals: np.ndarray) -> np.ndarray:
        """Steering cost of moving the ICM from the state to each (phi, theta) of goals."""
        return path_costs(self.cfg, self.icm, self.x[:2], goals)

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
            self._conditioner.reset()
            if self._base_limits.limits_acceleration:    # base limits: ramp from the stop
                self._base_prev = tuple(float(v) for v in from_sph(self.rho, self.x[0],
                                                                   self.x[1], g.d_max))
        else:
            ph, th = float(self.x[0]), float(self.x[1])
            c = math.cos(th)
            toward = (c * math.cos(ph), c * math.sin(ph), math.sin(th))
            twist = self._conditioner(twist, toward)
            if self._base_active:          # (without limits it would return twist itself)
                twist = limit_base_twist(self._base_limits, twist, self._base_prev)
            self._base_prev = twist
            twist, limited = self._limiter(twist)
        if self.align_goal is not None:
            return self._align(limited)
        t0 = time.perf_counter()
        self.target = self.choose_target(twist)
        x = self.x.tolist()
        rho_d = self.target.tolist()[2]
        settled = rho_d == 0.0 and self.rho == 0.0 and self.rho_dot == 0.0
        if settled and x[2] == 0.0 and x[3] == 0.0 and self.at_rest:
            # at rest and told to stay: nothing to solve, the setpoints stay what they are
            self.icm.reset()
            return Output(command=self.last, phi=x[0], theta=x[1], rho=0.0,
                          target=self.target.copy(), scale=1.0, clearance=math.inf,
                          solve_ms=1e3 * (time.perf_counter() - t0), iterations=0, cost=0.0,
                          aligning=False, limited=limited)
        ctx = StepContext(rho=float(self.rho), rho_dot=float(self.rho_dot),
                          rho_goal=rho_d, rho_filter=RhoDynamics.of(cfg))
        res = self.icm.step(self.x, self.target[:2], context=ctx)
        x1 = np.array(res.x_next, dtype=float)          # a copy: desaturation may blend it
        finite = math.isfinite(x1.sum())
        self._guarded = not finite and not settled
        if not finite or settled:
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
        s, cmd = self.desaturation.desaturate(self.x, self.rho, self.last, x1, r1, res.horizon,
                                              self.icm.steer_rate_budget)
        self._guarded = self._guarded or self.desaturation.guarded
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
        return Output(command=cmd, phi=phi, theta=theta, rho=float(self.rho),
                      target=self.target.copy(), scale=float(s), clearance=clr,
                      solve_ms=solve_ms, iterations=res.iterations, cost=float(res.cost),
                      aligning=False, limited=limited, guarded=self._guarded,
                      clamped=self.desaturation.clamped)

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
        if self._stopping:
            dt = self.cfg.period
            dv = self.cfg.stop_deceleration * dt
            rho = self.rho - min(max(self.rho, -dv), dv)
            return rho, (0.0 if rho == 0.0 else (rho - self.rho) / dt)
        return RhoDynamics.of(self.cfg).step(self.rho, self.rho_dot, goal)

    @staticmethod
    def _finite(cmd: kin.WheelCommand) -> bool:
        return math.isfinite(sum(cmd.steer.tolist()) + sum(cmd.steer_rate.tolist())
                             + sum(cmd.drive_rate.tolist()))

    def _settle(self) -> None:
        """Snap tiny residual motion to exact rest, so a stopped base commands exact zeros."""
        if abs(self.target[2]) < self.cfg.rho_epsilon and abs(self.rho) < 1e-4 \
                and abs(self.rho_dot) < 1e-3:
            self.rho, self.rho_dot = 0.0, 0.0
            if np.hypot(*self.x[2:]) < 1e-3:
                self.x[2:] = 0.0

    def _align(self, limited: bool) -> Output:
        """At start-up: turn each wheel to the common ICM, no drive motion."""
        self.last, done = align_step(self.cfg, self.align_goal, self.last)
        if done:
            self.align_goal = None
        return Output(command=self.last, phi=float(self.x[0]), theta=float(self.x[1]),
                      rho=0.0, target=self.target.copy(), scale=0.0, clearance=math.inf,
                      solve_ms=0.0, iterations=0, cost=0.0, aligning=True, limited=limited)


__all__ = ['BaseController', 'limit_twist', 'Output', 'speed_limit', 'speed_limit_at']
