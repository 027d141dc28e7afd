"""
Base-space speed and acceleration limits of the command, keeping its direction.

The joint limits alone let the base go as fast as its wheels allow (0.92 m/s on
Care-O-bot 3). These limits act on the commanded twist (vx, vy, w) where it enters the
pipeline, before the target choice:

- speed: the twist is scaled by one factor until |(vx, vy)| <= ``max_linear_velocity`` and
  |w| <= ``max_angular_velocity``: the direction of the twist, and so the ICM the base
  heads for, stays what was commanded;
- acceleration: the change of the command per period is scaled by one factor until
  |(dvx, dvy)| / period <= ``max_linear_acceleration`` and |dw| / period <=
  ``max_angular_acceleration``. From rest, and between two commands of the same
  direction, the limited command therefore keeps the commanded direction too; it ramps
  along the straight line between the two twists otherwise.

A limit of 0 means none (only the joint limits). With all four at 0 the command passes
through unchanged, as the same object.
"""

from dataclasses import dataclass
import math
from typing import Mapping, Sequence, Tuple

Twist = Tuple[float, float, float]
NAMES = ('max_linear_velocity', 'max_angular_velocity', 'max_linear_acceleration',
         'max_angular_acceleration')


@dataclass(frozen=True)
class BaseLimits:
    """Base-space limits (0 = none): m/s, rad/s, m/s^2, rad/s^2; and the control period."""

    linear_velocity: float = 0.0
    angular_velocity: float = 0.0
    linear_acceleration: float = 0.0
    angular_acceleration: float = 0.0
    period: float = 0.02

    @property
    def active(self) -> bool:
        """Tell whether any limit is set."""
        return any(x > 0.0 for x in (self.linear_velocity, self.angular_velocity,
                                     self.linear_acceleration, self.angular_acceleration))

    @property
    def limits_acceleration(self) -> bool:
        """Tell whether an acceleration limit is set (the limiter then has a state)."""
        return self.linear_acceleration > 0.0 or self.angular_acceleration > 0.0

    @classmethod
    def from_values(cls, values: Mapping[str, float], period: float) -> 'BaseLimits':
        """Read the four parameters from flat parameter values (missing ones: 0)."""
        v, w, a, b = (float(values.get(n, 0.0)) for n in NAMES)
        return cls(v, w, a, b, float(period))


def _factor(limit: float, size: float) -> float:
    """Return the factor that brings ``size`` down to ``limit`` (1 if within or no limit)."""
    if limit > 0.0 and size > limit:
        return limit / size
    return 1.0


def limit_speed(lim: BaseLimits, twist: Sequence[float]) -> Twist:
    """Scale a twist by one factor so that it keeps both speed limits."""
    vx, vy, w = (float(x) for x in twist)
    s = min(_factor(lim.linear_velocity, math.hypot(vx, vy)),
            _factor(lim.angular_velocity, abs(w)))
    if s == 1.0:
        return vx, vy, w
    return vx * s, vy * s, w * s


def limit_acceleration(lim: BaseLimits, twist: Sequence[float],
                       previous: Sequence[float]) -> Twist:
    """Move from ``previous`` towards ``twist`` by at most the acceleration limits allow."""
    vx, vy, w = (float(x) for x in twist)
    px, py, pw = (float(x) for x in previous)
    dx, dy, dw = vx - px, vy - py, w - pw
    dt = lim.period
    s = min(_factor(lim.linear_acceleration * dt, math.hypot(dx, dy)),
            _factor(lim.angular_acceleration * dt, abs(dw)))
    if s == 1.0:
        return vx, vy, w
    return px + s * dx, py + s * dy, pw + s * dw


def limit_base_twist(lim: BaseLimits, twist: Sequence[float],
                     previous: Sequence[float] = (0.0, 0.0, 0.0)):
    """
    Apply the speed limits, then the acceleration limits from ``previous``.

    ``previous`` is the limited command of the period before (the limiter's state; only
    read when an acceleration limit is set). Returns ``twist`` itself when no limit is
    set, so a caller that caches by the command sees the same command.
    """
    if not lim.active:
        return twist
    out = limit_speed(lim, twist)
    if lim.limits_acceleration:
        out = limit_acceleration(lim, out, previous)
    return out
