"""
The potentials' regions as the route sees them: where a route to a moving target may not go.

The MPC guards every singular point with a repulsive potential inside an ellipse, the region
r_i < r0 of the normalised distance r_i = sqrt(((phi - phi_i)/a)^2 + ((theta - theta_i)/b)^2)
(``potentials.py``). While the target is held the regions are faded at the target, so it can
be reached; while it moves they keep their full size (``potentials.faded_radii``). A route
that runs through a region the potentials then defend is pushed off it at the last moment,
fast, and far from where the route planned its steering. So for a moving target the route
knows the regions (doc/design.md, section 7.7):

- **In the metric** (``Regions`` given to ``metric.Metric``): each step of a move that lies
  inside a region (grown by the margin ``fade``, the margin the potentials keep a held target
  outside by) costs ``weight`` rad per rad travelled on top of its steering; the grid's table
  and every segment the planner compares are costed so, and routes go round the regions.
- **At the goal** (``exits``): a target inside a region that only passes through is not a
  place to steer to. The goal is the nearest place straight above or below it in theta that
  is outside every grown region; of the two the planner takes the cheaper route.

Both use the same grown radius (1 + fade) r0, so the goal lies outside the regions the metric
penalises and, by the margin, outside the potentials' own regions (the potentials vanish
there).
"""

from typing import Callable, List, NamedTuple, Optional, Tuple

import numpy as np

REGION_WEIGHT = 10.0     # rad of steering per rad travelled inside a region (a route's toll)
EXIT_EPS = 1e-6          # rad: an exit lies this far beyond the region's boundary
EXIT_ROUNDS = 8          # an exit that lands in a further region moves on, this many times
INSIDE_LOOP = 10         # inside: up to this many points one by one ...
INSIDE_LOOP_SAMPLES = 32  # ... for at least this many places (else all in one broadcast)


class Regions(NamedTuple):
    """The regions round the singular points: ellipse half-axes, radius, and the toll."""

    a: float                 # rad: half-axis in phi (the potentials' ``mpc.a``)
    b: float                 # rad: half-axis in theta (``mpc.b``)
    radius: float            # normalised: (1 + fade) r0
    weight: float = REGION_WEIGHT

    @classmethod
    def of(cls, settings, weight: float = REGION_WEIGHT) -> 'Regions':
        """Return the regions of the MPC settings (``mpc.a``, ``b``, ``r0``, ``fade``)."""
        return cls(float(settings.a), float(settings.b),
                   float(settings.r0) * (1.0 + max(0.0, float(settings.fade))), float(weight))


def inside(phi: np.ndarray, theta: np.ndarray, points: np.ndarray, reg: Regions) -> np.ndarray:
    """Return whether each (phi, theta) (S,) lies inside the region of any of points (M, 2+)."""
    phi = np.asarray(phi, dtype=float)
    theta = np.asarray(theta, dtype=float)
    if not len(points):
        return np.zeros(phi.shape, dtype=bool)
    if len(points) <= INSIDE_LOOP and len(phi) >= INSIDE_LOOP_SAMPLES:
        # a few points, many places (the toll's): point by point, a running minimum of the
        # same distances (numpy's minimum over a short axis costs more than the arithmetic)
        m = None
        for p0, p1 in points[:, :2].tolist():
            dp = (phi - p0) / reg.a
            dt = (theta - p1) / reg.b
            d2 = dp * dp + dt * dt
            m = d2 if m is None else np.minimum(m, d2, out=m)
        return m < reg.radius * reg.radius
    dp = (phi[:, None] - points[None, :, 0]) / reg.a
    dt = (theta[:, None] - points[None, :, 1]) / reg.b
    return (dp * dp + dt * dt).min(axis=1) < reg.radius * reg.radius


def _exit(q0: float, q1: float, points: np.ndarray, reg: Regions, up: bool) -> Optional[float]:
    """Return the theta of the exit from (q0, q1) straight up (or down), None past the rounds."""
    t = q1
    r2 = reg.radius * reg.radius
    for _ in range(EXIT_ROUNDS):
        dp = (q0 - points[:, 0]) / reg.a
        dt = (t - points[:, 1]) / reg.b
        hit = dp * dp + dt * dt < r2
        if not hit.any():
            return t
        half = reg.b * np.sqrt(np.maximum(0.0, r2 - dp[hit] ** 2))
        if up:
            t = float((points[hit, 1] + half).max()) + EXIT_EPS
        else:
            t = float((points[hit, 1] - half).min()) - EXIT_EPS
    return None


def exits(q, points: np.ndarray, reg: Regions) -> List[np.ndarray]:
    """
    Return the goals for a target q (2,) that only passes through: [q] or its exits.

    [q] itself where it lies outside every region of points (M, 2+); else the nearest
    points straight above and below it in theta outside every region (each moving on past
    a further region it lands in).
    """
    q0, q1 = float(q[0]), float(q[1])
    if not inside(np.array([q0]), np.array([q1]), points, reg)[0]:
        return [np.array([q0, q1])]
    out = []
    for up in (True, False):
        t = _exit(q0, q1, points, reg, up)
        if t is not None:
            out.append(np.array([q0, t]))
    return out or [np.array([q0, q1])]


def exits_many(qs: np.ndarray, points: np.ndarray, reg: Regions) -> List[List[np.ndarray]]:
    """
    Return ``exits`` of each of qs (S, 2): the same values, in one batch of numpy calls.

    Every target's rounds run side by side (a target whose exit is found stays where it
    is), with the same arithmetic per target as ``exits``.
    """
    return exits_inside(qs, points, reg)[0]


def exits_inside(qs: np.ndarray, points: np.ndarray, reg: Regions
                 ) -> Tuple[List[List[np.ndarray]], np.ndarray]:
    """Return ``exits_many`` of qs (S, 2) and ``inside`` of each of them (S,) bool."""
    qs = np.asarray(qs, dtype=float)
    if not len(points):
        return [[q.copy()] for q in qs], np.zeros(len(qs), dtype=bool)
    q0, q1 = qs[:, 0], qs[:, 1]
    r2 = reg.radius * reg.radius
    dp2 = ((q0[:, None] - points[None, :, 0]) / reg.a) ** 2
    half = reg.b * np.sqrt(np.maximum(0.0, r2 - dp2))                       # (S, M)
    dt0 = (q1[:, None] - points[None, :, 1]) / reg.b
    start_in = (dp2 + dt0 * dt0).min(axis=1) < r2        # ``inside`` (x ** 2 is x * x)
    # both sides in one set of rounds: the search down is the search up mirrored in theta
    # (t -> -t, the points' theta -> -theta: the same distances, negated steps), exactly
    n = len(qs)
    pp = np.empty((2 * n, len(points)))
    pp[:n] = points[None, :, 1]
    pp[n:] = -points[None, :, 1]
    dp2, half = np.concatenate([dp2, dp2]), np.concatenate([half, half])
    t = np.concatenate([q1, -q1])
    done = np.concatenate([~start_in, ~start_in])
    for _ in range(EXIT_ROUNDS):
        dt = (t[:, None] - pp) / reg.b
        hit = dp2 + dt * dt < r2
        done = done | ~hit.any(axis=1)
        if done.all():
            break
        step = np.where(hit, pp + half, -np.inf).max(axis=1) + EXIT_EPS
        t = np.where(done, t, step)
    # (as ``_exit``: the place after the last round unchecked)
    found = {True: (t[:n], done[:n]), False: (-t[n:], done[n:])}
    out = []
    for i in range(len(qs)):
        if not start_in[i]:
            out.append([np.array([q0[i], q1[i]])])
            continue
        e = [np.array([q0[i], found[up][0][i]]) for up in (True, False) if found[up][1][i]]
        out.append(e or [np.array([q0[i], q1[i]])])
    return out, start_in


def toll(phi: np.ndarray, theta: np.ndarray, steps: np.ndarray, reg: Regions,
         points_of: Callable[[float, float, float, float], np.ndarray]) -> np.ndarray:
    """
    Return the toll of steps (S,) from sample k to k + 1 of (phi, theta) (S + 1,).

    ``weight`` times the step's length where its midpoint lies inside a region, else 0;
    ``points_of(phi_lo, phi_hi, theta_lo, theta_hi)`` returns the points of a window.
    """
    if not len(steps):
        return np.zeros(0)
    mp = 0.5 * (phi[1:] + phi[:-1])
    mt = 0.5 * (theta[1:] + theta[:-1])
    box = (float(mp.min()), float(mp.max()), float(mt.min()), float(mt.max()))
    pts = near_box(points_of(*box), *box, reg)
    return np.where(inside(mp, mt, pts, reg), reg.weight * steps, 0.0)


def near_box(points: np.ndarray, phi_lo: float, phi_hi: float, theta_lo: float,
             theta_hi: float, reg: Regions) -> np.ndarray:
    """
    Return the points (M, 2+) whose region may reach into a box; ``inside`` is unchanged.

    A point is left out only when its normalised distance from the box, computed with a
    margin of 1e-9 of the radius, is at least the radius: no place in the box lies inside
    its region, so it is never the point ``inside`` finds a place inside of.
    """
    if len(points) < 2:
        return points
    gp = np.maximum(np.maximum(phi_lo - points[:, 0], points[:, 0] - phi_hi), 0.0) / reg.a
    gt = np.maximum(np.maximum(theta_lo - points[:, 1], points[:, 1] - theta_hi), 0.0) / reg.b
    return points[gp * gp + gt * gt < (reg.radius * (1.0 + 1e-9)) ** 2]
