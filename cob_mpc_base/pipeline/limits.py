"""
The speed limit of each direction of the twist sphere, and the command limiter.

A commanded twist is scaled down, keeping its direction, until every drive can follow it
within ``SPEED_MARGIN`` of its rate limit. ``speed_limit`` is the formula (vectorised over
directions); ``speed_limit_at`` is the same numbers for one direction with scalar math, for
the limiter, which runs whenever the command changes.
"""

import math
from typing import NamedTuple, Sequence, Tuple

import numpy as np

from ..config import Config
from ..model import kinematics as kin
from ..model.twist_space import to_sph

RATE_MARGIN = 0.995       # fraction of each joint rate limit the setpoints may use
ACC_MARGIN = 0.98         # fraction of each joint acceleration limit per period
SPEED_MARGIN = 0.9        # fraction of the drive rate limit a commanded speed may use


class LimitedTwist(NamedTuple):
    """A command after the limiter: the twist and whether it had to be scaled down."""

    twist: Tuple[float, float, float]
    limited: bool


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


def speed_floor(cfg: Config) -> float:
    """Return a speed the limit is never below anywhere on the sphere (grid, 2 % margin)."""
    p, t = np.meshgrid(np.linspace(-np.pi, np.pi, 91), np.linspace(-1.57, 1.57, 61))
    return 0.98 * float(speed_limit(cfg, p.ravel(), t.ravel()).min())


def limit_twist(cfg: Config, twist: Sequence[float]) -> LimitedTwist:
    """Scale a twist down, keeping its direction, until the drives can follow it."""
    vx, vy, w = (float(v) for v in twist)
    rho, phi, theta = to_sph(vx, vy, w, cfg.geometry.d_max)
    if math.isfinite(phi + theta):
        rmax = speed_limit_at(cfg, phi, theta)
    else:
        rmax = float(speed_limit(cfg, phi, theta))
    if rho <= rmax:
        return LimitedTwist((vx, vy, w), False)
    s = rmax / rho
    return LimitedTwist((vx * s, vy * s, w * s), True)


class TwistLimiter:
    """``limit_twist`` of the command, worked out again only when the command changes."""

    def __init__(self, cfg: Config):
        self.cfg = cfg
        self._key = None
        self._out = LimitedTwist((0.0, 0.0, 0.0), False)

    def __call__(self, twist: Sequence[float]) -> LimitedTwist:
        """Return ``limit_twist(cfg, twist)`` (kept while the command stays the same)."""
        key = tuple(twist)
        if key != self._key:
            self._key, self._out = key, limit_twist(self.cfg, twist)
        return self._out
