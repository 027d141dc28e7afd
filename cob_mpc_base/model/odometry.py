"""Odometry: the base pose integrated from measured joints (midpoint rule)."""

from dataclasses import dataclass, field
import math
from typing import Sequence, Tuple

import numpy as np

from .kinematics import forward
from ..config import Geometry


def integrate_pose(pose: Sequence[float], twist: Sequence[float], dt: float) -> np.ndarray:
    """Advance (x, y, yaw) by a body-frame twist (vx, vy, w) over dt, heading at midpoint."""
    x, y, yaw = pose
    vx, vy, w = twist
    mid = yaw + 0.5 * w * dt
    c, s = math.cos(mid), math.sin(mid)
    return np.array([x + (c * vx - s * vy) * dt, y + (s * vx + c * vy) * dt, yaw + w * dt])


@dataclass
class Odometry:
    """Pose and twist from measured steer angles and rates and drive rates."""

    geometry: Geometry
    pose: np.ndarray = field(default_factory=lambda: np.zeros(3))
    twist: np.ndarray = field(default_factory=lambda: np.zeros(3))
    residual: float = 0.0

    def update(self, steer, steer_rate, drive_rate, dt: float) -> Tuple[np.ndarray, np.ndarray]:
        """Fit the twist to the measured joints and integrate it over dt (>= 0)."""
        tw, res = forward(self.geometry, steer, steer_rate, drive_rate)
        if not np.all(np.isfinite(tw)):
            return self.pose, self.twist
        self.twist, self.residual = tw, res
        if dt > 0:
            self.pose = integrate_pose(self.pose, tw, dt)
        return self.pose, self.twist

    def reset(self, pose=(0.0, 0.0, 0.0)) -> None:
        """Restart from a pose."""
        self.pose = np.asarray(pose, dtype=float).copy()
        self.twist = np.zeros(3)
