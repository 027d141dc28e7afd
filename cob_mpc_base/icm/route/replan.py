"""
How a route is replanned while the ICM moves: the lead along its motion and the hysteresis.

- ``lead`` / ``tangent``: a route planned while the ICM moves starts along its motion (its
  stopping distance straight on), so the reference starts at the ICM's own velocity instead
  of only its projection on the new route's first segment.
- ``other_side`` / ``follows`` / ``keeps_old``: when the target moves, a new route round the
  other side of a singular point replaces the old one only when it is cheaper than the old
  route's rest (recomputed from the state) by a margin, and only while the ICM moves along
  the old one.

Plain functions of the state x = (phi, theta, phi_dot, theta_dot, ...) and route points
(K, 2) in extended coordinates; ``RouteMpc`` calls them.
"""

import math
from typing import Callable, Optional

import numpy as np

REPLAN_MARGIN = 0.1      # rad of steering: a new route must beat the old one's rest by this
REPLAN_SHARE = 0.1       # ... plus this share of the old route's remaining cost
STALL_SPEED = 0.1        # rad/s: an ICM slower than this short of its goal is stalled ...
STALL_CYCLES = 5         # ... for this many cycles: a kept route is planned again
LEAD_SPEED = 0.05        # rad/s: an ICM slower than this has no motion a new route must keep
LEAD_ANGLE = 0.05        # rad: a first segment this close to the motion is tangent to it
LEAD_MAX = 0.3           # rad: the longest lead (the stopping distance of 3.5 rad/s at 20)


def keeps_old(new_cost: float, old_cost: float) -> bool:
    """Tell whether the old route stays: the new one is not cheaper by the margin."""
    return not new_cost < old_cost - (REPLAN_MARGIN + REPLAN_SHARE * old_cost)


def other_side(new: np.ndarray, old: np.ndarray,
               points: Callable[[float, float, float, float], np.ndarray]) -> bool:
    """
    Tell whether two routes from the state pass a singular point on different sides.

    They do when the closed loop of the one and the other reversed winds round a singular
    point (extended coordinates, so over a pole too), or when they end in different
    representations of the target. ``points(phi_lo, phi_hi, theta_lo, theta_hi)`` returns
    the singular points (M, 2 or more) of a window that holds that one.
    """
    if abs(float(new[-1][0] - old[-1][0])) + abs(float(new[-1][1] - old[-1][1])) > 1e-6:
        return True
    loop = np.concatenate([new, old[::-1]])
    lo, hi = loop.min(axis=0), loop.max(axis=0)
    q = points(float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))
    q = q[(q[:, 0] > lo[0]) & (q[:, 0] < hi[0]) & (q[:, 1] > lo[1]) & (q[:, 1] < hi[1])]
    if not len(q):
        return False
    z = (loop[:, 0][None, :] - q[:, :1]) + 1j * (loop[:, 1][None, :] - q[:, 1:2])
    turn = np.angle(z[:, 1:] * np.conj(z[:, :-1])).sum(axis=1)
    return bool((np.abs(turn) > math.pi).any())


def follows(x: np.ndarray, pts: np.ndarray) -> bool:
    """
    Tell whether the ICM moves along the first segment of pts (faster than LEAD_SPEED).

    Only a route the ICM makes progress on is worth holding: one it stalls on (e.g. at a
    potential's region it runs through) is replaced by the cheapest at once.
    """
    if len(pts) < 2:
        return False
    d0, d1 = float(pts[1][0] - pts[0][0]), float(pts[1][1] - pts[0][1])
    nrm = math.hypot(d0, d1)
    return nrm > 1e-12 and (d0 * float(x[2]) + d1 * float(x[3])) / nrm > LEAD_SPEED


def lead(x: np.ndarray, accel: float) -> Optional[np.ndarray]:
    """
    Return the end of the lead along the ICM's motion, or None when it is (nearly) still.

    The lead is the stopping distance |v|^2 / (2 accel) along the ICM velocity v (at most
    LEAD_MAX): a route that starts with it can begin at the current velocity and still turn
    at its corner within the speed profile's acceleration and corner caps.
    """
    v0, v1 = float(x[2]), float(x[3])
    speed = math.hypot(v0, v1)
    if not speed > LEAD_SPEED or not math.isfinite(speed):
        return None
    ell = min(LEAD_MAX, speed * speed / (2.0 * accel))
    return np.array([float(x[0]) + ell * v0 / speed, float(x[1]) + ell * v1 / speed])


def tangent(x: np.ndarray, pts: np.ndarray) -> bool:
    """Tell whether the first segment of pts leaves x along its motion (or x is still)."""
    speed = math.hypot(float(x[2]), float(x[3]))
    if not speed > LEAD_SPEED or len(pts) < 2:
        return True
    d0, d1 = float(pts[1][0] - pts[0][0]), float(pts[1][1] - pts[0][1])
    nrm = math.hypot(d0, d1)
    if nrm < 1e-12:
        return True
    cos = (d0 * float(x[2]) + d1 * float(x[3])) / (nrm * speed)
    return cos > math.cos(LEAD_ANGLE)
