"""
Kinematic plant model: 8 actuators with limits, transport delay, coupling, base motion.

Steer actuators follow the commanded rate plus a position correction towards the commanded
angle (a setpoint's angle is where the wheel is to be one setpoint period after it takes
effect: the correction pulls towards the point moving there at the commanded rate, as a servo
drive interpolating its setpoints does), drive actuators follow the commanded rate; both
are clipped to the rate limit and then to the acceleration limit, so the plant never
exceeds its limits whatever it is sent.
Commands take effect after the transport delay. The base moves with the least-squares
twist of the four contact-point velocities; the fit residual is the slip the wheels would
fight with.
"""

from collections import deque
from dataclasses import dataclass
import math
from typing import Optional, Sequence

import numpy as np

from .odometry import integrate_pose
from .params import Geometry, Limits

MAX_SETPOINT_PERIOD = 0.1      # s: setpoints further apart than this count as this far


@dataclass
class PlantState:
    """What the plant shows after a step (arrays of length n, twist in base_link)."""

    t: float
    steer: np.ndarray
    steer_rate: np.ndarray
    drive_pos: np.ndarray
    drive_rate: np.ndarray
    pose: np.ndarray
    twist: np.ndarray
    residual: float


class Plant:
    """The wheel modules and the base they carry."""

    def __init__(self, geometry: Geometry, limits: Limits, dt: float = 0.01, delay: float = 0.01,
                 pose: Sequence[float] = (0.0, 0.0, 0.0), steer: Optional[Sequence[float]] = None,
                 position_gain: float = 10.0, noise_steer: float = 0.0, noise_rate: float = 0.0,
                 seed: int = 0):
        self.g, self.lim, self.dt, self.delay = geometry, limits, float(dt), float(delay)
        self._ax, self._ay = geometry.axes[:, 0].tolist(), geometry.axes[:, 1].tolist()
        n = geometry.n
        self.t = 0.0
        self.steer = np.zeros(n) if steer is None else np.asarray(steer, float).copy()
        self.steer_rate = np.zeros(n)
        self.drive_pos = np.zeros(n)
        self.drive_rate = np.zeros(n)
        self.pose = np.asarray(pose, dtype=float).copy()
        self.twist = np.zeros(3)
        self.residual = 0.0
        self.kp = float(position_gain)
        self.noise_steer, self.noise_rate = float(noise_steer), float(noise_rate)
        self.rng = np.random.default_rng(seed)
        self._queue = deque()          # (time it takes effect, steer, steer_rate, drive_rate)
        self._active = (self.steer.copy(), np.zeros(n), np.zeros(n))
        self._since, self._period = 0.0, 0.02

    def command(self, steer, steer_rate, drive_rate, t: Optional[float] = None) -> bool:
        """Queue a setpoint (sent at time t, default now). Malformed input is refused."""
        n = self.g.n
        try:
            s, sr, dr = (np.asarray(v, dtype=float).reshape(n)
                         for v in (steer, steer_rate, drive_rate))
        except (ValueError, TypeError):
            return False
        ok = np.isfinite(sr).all() and np.isfinite(dr).all()
        if not ok:
            return False
        s = np.where(np.isfinite(s), s, np.nan)      # NaN position: follow the rate only
        self._queue.append(((self.t if t is None else t) + self.delay - 1e-9, s, sr, dr))
        return True

    def step(self) -> PlantState:
        """Advance one plant period."""
        self.advance()
        return self.state()

    def advance(self) -> None:
        """
        Advance one plant period without building a PlantState.

        Written with scalar math per wheel: for four wheels this is several times faster
        than numpy's per-call overhead, which matters for replays far faster than real time.
        """
        while self._queue and self._queue[0][0] <= self.t:
            self._active = self._queue.popleft()[1:]
            gap = self.t - self._since
            self._since = self.t
            self._period = min(max(gap, self.dt), MAX_SETPOINT_PERIOD)
        s_cmd, sr_cmd, dr_cmd = (v.tolist() for v in self._active)
        # A setpoint's angle is where the wheel is to be one setpoint period after it took
        # effect, its rate how to get there: the position loop pulls towards that moving
        # point (as a servo drive interpolating its setpoints), not to the end point early.
        lead = self.t - self._since - self._period
        dt, lim, g = self.dt, self.lim, self.g
        kp, two_pi, pi = self.kp, 2.0 * math.pi, math.pi
        smax, dmax = lim.steer_rate, lim.drive_rate
        ds, dd = lim.steer_acc * dt, lim.drive_acc * dt
        steer, srate = self.steer.tolist(), self.steer_rate.tolist()
        dpos, drate = self.drive_pos.tolist(), self.drive_rate.tolist()
        f, radius, e = g.f, g.radius, g.offset
        n = g.n
        scx = scy = srr = sbx = sby = sm = 0.0
        cx, cy, bx, by = [0.0] * n, [0.0] * n, [0.0] * n, [0.0] * n
        for i in range(n):
            err = s_cmd[i] + sr_cmd[i] * lead - steer[i]
            err = 0.0 if err != err else (err + pi) % two_pi - pi
            want = min(max(sr_cmd[i] + kp * err, -smax), smax)
            sr = srate[i] + min(max(want - srate[i], -ds), ds)
            want = min(max(dr_cmd[i], -dmax), dmax)
            dr = drate[i] + min(max(want - drate[i], -dd), dd)
            steer[i] += 0.5 * dt * (srate[i] + sr)
            dpos[i] += 0.5 * dt * (drate[i] + dr)
            srate[i], drate[i] = sr, dr
            cb, sb = math.cos(steer[i]), math.sin(steer[i])
            vc = radius * (dr - f * sr)
            cx[i] = self._ax[i] + e * sb
            cy[i] = self._ay[i] - e * cb
            bx[i], by[i] = vc * cb, vc * sb
            scx += cx[i]
            scy += cy[i]
            srr += cx[i] * cx[i] + cy[i] * cy[i]
            sbx += bx[i]
            sby += by[i]
            sm += cx[i] * by[i] - cy[i] * bx[i]
        # least-squares twist, as kinematics.rigid_fit
        w = (sm - (scx * sby - scy * sbx) / n) / (srr - (scx * scx + scy * scy) / n)
        vx = (sbx + scy * w) / n
        vy = (sby - scx * w) / n
        res = sum((vx - w * cy[i] - bx[i]) ** 2 + (vy + w * cx[i] - by[i]) ** 2
                  for i in range(n))
        self.steer, self.steer_rate = np.array(steer), np.array(srate)
        self.drive_pos, self.drive_rate = np.array(dpos), np.array(drate)
        self.twist, self.residual = np.array([vx, vy, w]), math.sqrt(res / n)
        self.pose = integrate_pose(self.pose.tolist(), (vx, vy, w), dt)
        self.t += dt

    def state(self, noisy: bool = True) -> PlantState:
        """Return the current state; measurement noise is added when configured."""
        steer, sr, dr = self.steer.copy(), self.steer_rate.copy(), self.drive_rate.copy()
        if noisy and self.noise_steer > 0:
            steer += self.rng.normal(0.0, self.noise_steer, steer.shape)
        if noisy and self.noise_rate > 0:
            sr += self.rng.normal(0.0, self.noise_rate, sr.shape)
            dr += self.rng.normal(0.0, self.noise_rate, dr.shape)
        return PlantState(self.t, steer, sr, self.drive_pos.copy(), dr, self.pose.copy(),
                          self.twist.copy(), self.residual)
