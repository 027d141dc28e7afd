"""
The route's state space and its steering-cost metric.

**State space.** The wheel kinematics are smooth in (phi, theta) for *any* theta, and
(phi + pi, pi - theta) is the same twist direction as (phi, theta). So the ICM state lives in
extended coordinates: phi and theta both unbounded angles, with the identification
(phi, theta) ~ (phi + pi, pi - theta) ~ (phi + 2 pi, theta) ~ (phi, theta + 2 pi).
That is the twist sphere with each pole blown up to the circle of phi (a Klein bottle):
passing "over the pole" is a short straight move of theta through pi/2, with phi kept, rather
than a long slide of phi along theta = pi/2. Routes are polylines in these coordinates,
starting exactly at the state given (whatever its representation); the singular points have
mirrored copies (phi_i + pi, pi - theta_i) beyond the poles (``extended_points``).

**Metric.** The cost of a move is the time it takes when no steering joint turns faster than
``steer_rate`` and the ICM moves no faster than ``speed`` (rad/s, euclidean in the
coordinates, the speed the MPC tracks), expressed in radians of steering:

    cost = sum over small steps of  max( max_i |wrapped d beta_i| ,  kappa * |d q| ),
    kappa = steer_rate / speed

i.e. the steering the move causes (max_i |d beta_i|), but never less than kappa per radian
travelled, so the base does not wander where steering is free (near the poles). A singular
point costs about pi to pass close by (its wheel flips). Following a route at speed
min(speed, steer_rate / max_i |d beta_i / ds|) keeps every steering rate at steer_rate or
below and takes cost / steer_rate seconds: the route is the fastest way to the target at
that steering rate.

With ``regions`` (``regions.Regions``: for a target that only passes through) every step
whose midpoint lies inside a potential's region costs a toll on top, ``weight`` rad per rad
travelled, so routes go round the regions the potentials would defend.

``Metric.segment`` is the formula for one straight segment; ``Metric.segments`` costs many
segments in one flat numpy batch (the speed path, compared with ``segment`` by the tests).
"""

import math
from typing import Optional, Sequence, Tuple

import numpy as np

from .regions import Regions, toll
from ...config import Geometry
from ...model.twist_space import singular_points, TWO_PI

SAMPLE_STEP = 0.05       # rad: segment costs are summed over steps at most this long
POINT_CACHE = 64         # windows whose singular points a metric with regions keeps
_ZERO = np.zeros(1, dtype=np.intp)


def extended_points(geom: Geometry, phi_lo: float, phi_hi: float,
                    theta_lo: float = -math.pi, theta_hi: float = math.pi) -> np.ndarray:
    """
    Return the singular points (phi, theta, wheel) in extended coordinates within a window.

    Besides each wheel's point and its antipode (``singular_points``) these are the mirrored
    copies (phi_i + pi, pi - theta_i) beyond the poles, every 2 pi copy in phi and theta,
    with phi within pi of [phi_lo, phi_hi] and theta within pi/2 of [theta_lo, theta_hi].
    ``extended_points_formula`` is the same, copy by copy; this makes each copy's phi and
    theta once and picks the points that lie in the window, in the formula's order (the
    same sums: bit for bit its answer, in a fifth of the time).
    """
    mts, mps = _copies(phi_lo, phi_hi, theta_lo, theta_hi)
    both = _both(geom)
    # the copies' phi (P, R) and theta (T, R): the formula's sums, each made once
    ph = both[:, 0] + TWO_PI * np.arange(mps.start, mps.stop, dtype=float)[:, None]
    th = both[:, 1] + TWO_PI * np.arange(mts.start, mts.stop, dtype=float)[:, None]
    kp = (ph >= phi_lo - math.pi) & (ph <= phi_hi + math.pi)
    kt = (th >= theta_lo - math.pi / 2) & (th <= theta_hi + math.pi / 2)
    t_i, p_i, r_i = np.nonzero(kt[:, None, :] & kp[None, :, :])    # in the formula's order
    out = np.empty((len(r_i), 3))
    out[:, 0] = ph[p_i, r_i]
    out[:, 1] = th[t_i, r_i]
    out[:, 2] = both[r_i, 2]
    return out


def extended_points_formula(geom: Geometry, phi_lo: float, phi_hi: float,
                            theta_lo: float = -math.pi,
                            theta_hi: float = math.pi) -> np.ndarray:
    """Return ``extended_points``, computed copy by copy (the readable formula)."""
    base = singular_points(geom)
    mir = np.column_stack([base[:, 0] + math.pi, math.pi - base[:, 1], base[:, 2]])
    both = np.vstack([base, mir])
    out = []
    mts, mps = _copies(phi_lo, phi_hi, theta_lo, theta_hi)
    for mt in mts:
        for mp in mps:
            out.append(both + np.array([TWO_PI * mp, TWO_PI * mt, 0.0]))
    pts = np.vstack(out)
    keep = (pts[:, 0] >= phi_lo - math.pi) & (pts[:, 0] <= phi_hi + math.pi) & \
        (pts[:, 1] >= theta_lo - math.pi / 2) & (pts[:, 1] <= theta_hi + math.pi / 2)
    return pts[keep]


def _copies(phi_lo: float, phi_hi: float, theta_lo: float, theta_hi: float):
    """Return the 2 pi copies (in theta, in phi) whose points may lie in the window."""
    return (range(int(math.floor((theta_lo - 2.5 * math.pi) / TWO_PI)),
                  int(math.ceil((theta_hi + 2.5 * math.pi) / TWO_PI)) + 1),
            range(int(math.floor((phi_lo - 3 * math.pi) / TWO_PI)),
                  int(math.ceil((phi_hi + 3 * math.pi) / TWO_PI)) + 1))


_BOTH = {}               # geometry (axes, d_max) -> its points and their mirrors (read-only)


def _both(geom: Geometry) -> np.ndarray:
    """Return the singular points and their mirrored copies beyond the poles (kept)."""
    key = (geom.axes.tobytes(), float(geom.d_max))
    hit = _BOTH.get(key)
    if hit is None:
        base = singular_points(geom)
        mir = np.column_stack([base[:, 0] + math.pi, math.pi - base[:, 1], base[:, 2]])
        hit = np.vstack([base, mir])
        hit.flags.writeable = False
        if len(_BOTH) >= 8:
            _BOTH.clear()
        _BOTH[key] = hit
    return hit


def nearest_rep(q, ref) -> Tuple[float, float]:
    """Return the representation (phi, theta) of point q nearest (euclidean) to ref."""
    rp, rt = float(ref[0]), float(ref[1])
    p0, t0 = float(q[0]), float(q[1])
    p1, t1 = p0 + math.pi, math.pi - t0
    p0 += TWO_PI * round((rp - p0) / TWO_PI)
    t0 += TWO_PI * round((rt - t0) / TWO_PI)
    p1 += TWO_PI * round((rp - p1) / TWO_PI)
    t1 += TWO_PI * round((rt - t1) / TWO_PI)
    if (p1 - rp) ** 2 + (t1 - rt) ** 2 < (p0 - rp) ** 2 + (t0 - rt) ** 2:
        return p1, t1
    return p0, t0


def path_length(pts: np.ndarray) -> float:
    """
    Return the euclidean length of a polyline (K, 2).

    The arithmetic of ``np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()``, without its
    overhead.
    """
    d = pts[1:] - pts[:-1]
    return float(np.sqrt((d * d).sum(axis=1)).sum())


def wheel_max(a: np.ndarray) -> np.ndarray:
    """
    Return ``a.max(axis=-1)`` of a (S, n) array, n small (the wheels): the same values.

    Maxima are exact and both propagate NaN; numpy's reduction over a short last axis costs
    several times n - 1 elementwise maxima of its columns.
    """
    if a.shape[1] == 1:
        return a[:, 0].copy()
    m = np.maximum(a[:, 0], a[:, 1])
    for k in range(2, a.shape[1]):
        np.maximum(m, a[:, k], out=m)
    return m


class Metric:
    """
    The planner's metric: sampled steering along straight segments.

    Headings as complex numbers: z_i = a_i + j b_i = cos(theta) e^(j phi) + j sin(theta) p_i
    with p_i = (x_i + j y_i) / d_max; the wrapped heading change between two samples is
    angle(z_k+1 conj(z_k)), and exactly 0 where a wheel is singular (z = 0).
    """

    def __init__(self, geom: Geometry, kappa: float, step: float = SAMPLE_STEP,
                 regions: Optional[Regions] = None):
        self.jp = 1j * (geom.axes[:, 0] + 1j * geom.axes[:, 1]) / geom.d_max
        self.kappa = float(kappa)
        self.step = float(step)
        self.regions = regions
        self.geom = geom
        self._windows = {}

    def points_of(self, phi_lo: float, phi_hi: float, theta_lo: float,
                  theta_hi: float) -> np.ndarray:
        """
        Return the singular points (M, 3) whose regions may reach into a window (kept).

        The ``extended_points`` of the window rounded out to whole radians: they lie within
        pi in phi and pi/2 in theta of it, further than any region reaches.
        """
        key = (math.floor(phi_lo), math.ceil(phi_hi), math.floor(theta_lo),
               math.ceil(theta_hi))
        hit = self._windows.get(key)
        if hit is None:
            if len(self._windows) >= POINT_CACHE:
                self._windows.clear()
            hit = self._windows[key] = extended_points(self.geom, *key)
        return hit

    def _toll(self, phi: np.ndarray, theta: np.ndarray, steps: np.ndarray) -> np.ndarray:
        """Return the regions' toll of each step (zeros without regions)."""
        if self.regions is None:
            return np.zeros(len(steps))
        return toll(phi, theta, steps, self.regions, self.points_of)

    def headings(self, phi, theta) -> np.ndarray:
        """Return the complex headings z (..., n); beta = angle(z), |z| = speed per rho."""
        phi = np.asarray(phi, dtype=float)[..., None]
        theta = np.asarray(theta, dtype=float)[..., None]
        return np.cos(theta) * np.exp(1j * phi) + np.sin(theta) * self.jp

    def segment(self, p0, p1) -> Tuple[float, float]:
        """
        Return (cost, steering) of the straight segment p0 -> p1: the metric's formula.

        The segment is cut into ceil(length / step) equal steps; the cost sums, over the
        steps, the larger of the largest wrapped heading change and kappa times the step,
        plus the regions' toll of the step (with ``regions``).
        """
        p0 = np.asarray(p0, dtype=float)
        d = np.asarray(p1, dtype=float) - p0
        length = math.sqrt(d[0] * d[0] + d[1] * d[1])
        n = max(1, math.ceil(length / self.step - 1e-9))
        q = p0 + (np.arange(n + 1) / n)[:, None] * d
        z = self.headings(q[:, 0], q[:, 1])
        steer = np.abs(np.angle(z[1:] * np.conj(z[:-1]))).max(axis=-1)
        cost = np.maximum(steer, self.kappa * (length / n))
        if self.regions is not None:
            cost = cost + self._toll(q[:, 0], q[:, 1], np.full(n, length / n))
        return float(np.add.reduceat(cost, _ZERO)[0]), float(np.add.reduceat(steer, _ZERO)[0])

    def segments(self, p0: np.ndarray, p1: np.ndarray, alone: Sequence[int] = ()):
        """
        Return (cost, steering) of straight segments p0 (B, 2) -> p1 (B, 2): two (B,) arrays.

        ``segment`` for a batch: all samples of the batch are evaluated in one flat array.
        A segment's sum includes the zero step to the next segment, except for the last one:
        a sum of n steps and of n steps and a zero can differ in the last bit (numpy's
        pairwise summation, n >= 8), so the segments listed in ``alone`` get the sum they
        would have as the last of a batch, or alone: bit for bit ``segment``'s.
        """
        p0 = np.asarray(p0, dtype=float)
        p1 = np.asarray(p1, dtype=float)
        if p0.ndim == 1:
            p0 = p0[None]
        if p1.ndim == 1:
            p1 = p1[None]
        d = p1 - p0
        length = np.sqrt((d * d).sum(axis=1))             # d_phi^2 + d_theta^2
        n = np.maximum(1, np.ceil(length / self.step - 1e-9).astype(int))
        n1 = n + 1
        first = np.cumsum(n1) - n1                         # index of each segment's p0
        seg = np.repeat(np.arange(len(n)), n1)
        t = (np.arange(len(seg)) - first[seg]) / n[seg]
        phi = p0[seg, 0] + t * d[seg, 0]
        theta = p0[seg, 1] + t * d[seg, 1]
        z = self.headings(phi, theta)
        w = z[1:] * np.conj(z[:-1])
        steer = wheel_max(np.abs(np.arctan2(w.imag, w.real)))     # np.angle: more overhead
        step_len = (length / n)[seg[:-1]]
        cost = np.maximum(steer, self.kappa * step_len)
        if self.regions is not None:
            cost = cost + self._toll(phi, theta, step_len)
        last = first[1:] - 1                               # step from one segment to the next
        steer[last] = 0.0
        cost[last] = 0.0
        cs, ss = np.add.reduceat(cost, first), np.add.reduceat(steer, first)
        if len(alone):
            nl, fl, end = n.tolist(), first.tolist(), len(n) - 1
            for k in alone:
                if nl[k] >= 8 and k != end:
                    f, e = fl[k], fl[k] + nl[k]
                    cs[k] = np.add.reduceat(cost[f:e], _ZERO)[0]
                    ss[k] = np.add.reduceat(steer[f:e], _ZERO)[0]
        return cs, ss
