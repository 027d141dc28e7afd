"""
Kinematic plant model: 8 actuators with limits, transport delay, coupling, base motion.

Steer actuators follow the commanded rate plus a position correction towards the commanded
angle, drive actuators follow the commanded rate; both are clipped to the rate limit and
then to the acceleration limit, so the plant never exceeds its limits whatever it is sent.
Commands take effect after the transport delay. The base moves with the least-squares
twist of the four contact-point velocities; the fit residual is the slip the wheels would
fight with.
"""

from collections import deque
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from .kinematics import rigid_fit
from .odometry import integrate_pose
from .params import Geometry, Limits
from .twist_space import wrap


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
        while self._queue and self._queue[0][0] <= self.t:
            self._active = self._queue.popleft()[1:]
        s_cmd, sr_cmd, dr_cmd = self._active
        dt, lim = self.dt, self.lim
        pos_err = np.where(np.isfinite(s_cmd), wrap(np.nan_to_num(s_cmd) - self.steer), 0.0)
        want_s = np.clip(sr_cmd + self.kp * pos_err, -lim.steer_rate, lim.steer_rate)
        want_d = np.clip(dr_cmd, -lim.drive_rate, lim.drive_rate)
        sr = self.steer_rate + np.clip(want_s - self.steer_rate, -lim.steer_acc * dt,
                                       lim.steer_acc * dt)
        dr = self.drive_rate + np.clip(want_d - self.drive_rate, -lim.drive_acc * dt,
                                       lim.drive_acc * dt)
        self.steer = self.steer + 0.5 * (self.steer_rate + sr) * dt
        self.drive_pos = self.drive_pos + 0.5 * (self.drive_rate + dr) * dt
        self.steer_rate, self.drive_rate = sr, dr
        v_c = self.g.radius * (dr - self.g.f * sr)
        tw, res = rigid_fit(self.g, self.steer, v_c)
        self.twist, self.residual = np.asarray(tw, float), float(res)
        self.pose = integrate_pose(self.pose, self.twist, dt)
        self.t += dt
        return self.state()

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
