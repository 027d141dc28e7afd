"""
Least-steering routes in ICM space, and the MPC that follows them (issue 5).

Why a route: distances in (phi, theta) are not what the wheels feel. Near theta = +-pi/2
(almost pure rotation) phi moves no wheel, and each singular point can be passed on the side
where its wheel turns less. A local MPC or the potential field takes the straight way round
the potentials and steers about as much as the other; the route is a global decision.

**State space.** The kinematics (a_i, b_i of spec §2) are smooth in (phi, theta) for *any*
theta, and (phi + pi, pi - theta) is the same twist direction as (phi, theta). So the ICM
state lives in extended coordinates: phi and theta both unbounded angles, with the
identification (phi, theta) ~ (phi + pi, pi - theta) ~ (phi + 2 pi, theta) ~ (phi, theta + 2 pi).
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

i.e. the steering the move causes (the metric of spec §7, max_i |d beta_i|), but never less
than kappa per radian travelled, so the base does not wander where steering is free (near the
poles). A singular point costs about pi to pass close by (its wheel flips) and is never a grid
node. Following a route at speed min(speed, steer_rate / max_i |d beta_i / ds|) keeps every
steering rate at steer_rate or below and takes cost / steer_rate seconds: the route is the
fastest way to the target at that steering rate.

**Planner.** ``RoutePlanner`` builds, once per geometry and setting (cached per process), a
graph on a uniform grid of the extended space (one period in phi, theta rows at half steps
between the poles, the pole crossings glued with the phi + pi shift), 16-neighbour stencil,
edge costs sampled as above, and the all-pairs table of shortest costs and predecessors
(scipy's Dijkstra). A query attaches start and goal to the 4 x 4 grid nodes around them,
takes the cheapest combination through the table, shortcuts the node path wherever a straight
segment is no more expensive, and compares the result with the straight segment: the route
returned is never more expensive than the straight segment. A query is a few small numpy
operations (no search), so replanning every cycle on a moving target is cheap.
"""

import bisect
from dataclasses import dataclass
import functools
import math
import time
from typing import Optional, Sequence, Tuple

import numpy as np
try:                     # np.interp's compiled core, without its Python wrapper (same result)
    from numpy._core.multiarray import interp as _c_interp
except ImportError:      # pragma: no cover (numpy < 2)
    def _c_interp(x, xp, fp, left, right):
        return np.interp(x, xp, fp, left, right)

from ..base import IcmStep, StepContext
from ..mpc.controller import Mpc
from ..potentials import faded_radii
from ...config import Config, Geometry
from ...model.twist_space import singular_points, TWO_PI

ROUTE_STEER_RATE = 2.0   # rad/s: steering rate the route is planned (and followed) at
ROUTE_SPEED = 3.0        # rad/s: planner default ICM speed (RouteMpc: ROUTE_MPC_SPEED)
GRID_N_PHI = 48          # grid points per 2 pi of phi (theta rows: half as many)
SAMPLE_STEP = 0.05       # rad: segment costs are summed over steps at most this long
NEAR_GOAL = 3.0          # grid steps: route_cost compares with the straight segment within
_ZERO = np.zeros(1, dtype=np.intp)
_STENCIL = ((1, 0), (0, 1), (1, 1), (1, -1), (1, 2), (2, 1), (1, -2), (2, -1))


@dataclass
class Route:
    """A route in extended (phi, theta) coordinates, from the start given to the goal."""

    points: np.ndarray      # (K, 2) waypoints; points[0] = start, points[-1] = goal
    cost: float             # its cost in the planner's metric [rad of steering]
    steer: float            # the steering part alone: sum of max_i |d beta_i| [rad]
    length: float           # euclidean length in (phi, theta) [rad]
    straight_cost: float    # cost of the straight segment from start to goal

    @property
    def goal(self) -> np.ndarray:
        """Return the goal in the representation the route arrives at."""
        return self.points[-1]


def extended_points(geom: Geometry, phi_lo: float, phi_hi: float,
                    theta_lo: float = -math.pi, theta_hi: float = math.pi) -> np.ndarray:
    """
    Singular points (phi, theta, wheel) in extended coordinates within a window.

    Besides each wheel's point and its antipode (``singular_points``) these are the mirrored
    copies (phi_i + pi, pi - theta_i) beyond the poles, every 2 pi copy in phi and theta,
    with phi within pi of [phi_lo, phi_hi] and theta within pi/2 of [theta_lo, theta_hi].
    """
    base = singular_points(geom)
    mir = np.column_stack([base[:, 0] + math.pi, math.pi - base[:, 1], base[:, 2]])
    both = np.vstack([base, mir])
    out = []
    for mt in range(int(math.floor((theta_lo - 2.5 * math.pi) / TWO_PI)),
                    int(math.ceil((theta_hi + 2.5 * math.pi) / TWO_PI)) + 1):
        for mp in range(int(math.floor((phi_lo - 3 * math.pi) / TWO_PI)),
                        int(math.ceil((phi_hi + 3 * math.pi) / TWO_PI)) + 1):
            out.append(both + np.array([TWO_PI * mp, TWO_PI * mt, 0.0]))
    pts = np.vstack(out)
    keep = (pts[:, 0] >= phi_lo - math.pi) & (pts[:, 0] <= phi_hi + math.pi) & \
        (pts[:, 1] >= theta_lo - math.pi / 2) & (pts[:, 1] <= theta_hi + math.pi / 2)
    return pts[keep]


def canonical(phi: float, theta: float) -> Tuple[float, float]:
    """Return the representation with theta in [-pi/2, pi/2] and phi in [-pi, pi)."""
    t = (theta + math.pi) % TWO_PI - math.pi
    p = phi
    if t > math.pi / 2:
        p, t = p + math.pi, math.pi - t
    elif t < -math.pi / 2:
        p, t = p + math.pi, -math.pi - t
    return (p + math.pi) % TWO_PI - math.pi, t


def canonical_path(phi, theta, gap: float = 1.0) -> Tuple[np.ndarray, np.ndarray]:
    """
    Return a path (phi, theta arrays) in canonical coordinates, for plots.

    Each point goes to its representation with theta in [-pi/2, pi/2] (phi is kept
    continuous otherwise); where that makes the path jump (a pole crossing: phi by pi), a
    NaN is put in between so a plotted line breaks there instead of crossing the map.
    """
    phi = np.asarray(phi, dtype=float)
    theta = np.asarray(theta, dtype=float)
    t = (theta + math.pi) % TWO_PI - math.pi
    far = np.abs(t) > math.pi / 2
    p = np.where(far, phi + math.pi, phi)
    t = np.where(far, np.sign(t) * math.pi - t, t)
    if len(p) < 2:
        return p, t
    jump = np.flatnonzero(np.hypot(np.diff(p), np.diff(t)) > gap) + 1
    return np.insert(p, jump, np.nan), np.insert(t, jump, np.nan)


def representations(phi, theta) -> np.ndarray:
    """Return both reps (phi, theta), (phi + pi, pi - theta) of points: (..., 2, 2)."""
    phi = np.asarray(phi, dtype=float)
    theta = np.asarray(theta, dtype=float)
    a = np.stack([phi, theta], axis=-1)
    b = np.stack([phi + math.pi, math.pi - theta], axis=-1)
    return np.stack([a, b], axis=-2)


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


def _interp1(x: float, xp: list, fp: list) -> float:
    """
    Return ``np.interp(x, xp, fp)`` for one float x and lists xp (ascending), fp.

    The same interval choice (the last xp[j] <= x), end values and formula as numpy's, so
    the result is bit for bit the same; a scalar call of np.interp costs ~1.5 us.
    """
    if x != x:
        return x
    j = bisect.bisect_right(xp, x) - 1
    if j < 0:
        return fp[0]
    if j >= len(xp) - 1:
        return fp[-1]
    if xp[j] == x:
        return fp[j]
    return (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j]) * (x - xp[j]) + fp[j]


def _wheel_max(a: np.ndarray) -> np.ndarray:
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


def _length(pts: np.ndarray) -> float:
    """Return the euclidean length of a polyline (K, 2) (np.linalg.norm's arithmetic)."""
    d = pts[1:] - pts[:-1]
    return float(np.sqrt((d * d).sum(axis=1)).sum())


class _Metric:
    """
    The planner's metric: sampled steering along straight segments, vectorised.

    Headings as complex numbers: z_i = a_i + j b_i = cos(theta) e^(j phi) + j sin(theta) p_i
    with p_i = (x_i + j y_i) / d_max; the wrapped heading change between two samples is
    angle(z_k+1 conj(z_k)), and exactly 0 where a wheel is singular (z = 0).
    """

    def __init__(self, geom: Geometry, kappa: float, step: float = SAMPLE_STEP):
        self.jp = 1j * (geom.axes[:, 0] + 1j * geom.axes[:, 1]) / geom.d_max
        self.kappa = float(kappa)
        self.step = float(step)

    def headings(self, phi, theta) -> np.ndarray:
        """Complex headings z (..., n); beta = angle(z), |z| = the wheel's speed per rho."""
        phi = np.asarray(phi, dtype=float)[..., None]
        theta = np.asarray(theta, dtype=float)[..., None]
        return np.cos(theta) * np.exp(1j * phi) + np.sin(theta) * self.jp

    def step_costs(self, pts: np.ndarray):
        """Per-step (cost, steering) of polylines pts (..., S + 1, 2): two (..., S) arrays."""
        z = self.headings(pts[..., 0], pts[..., 1])
        steer = np.abs(np.angle(z[..., 1:, :] * np.conj(z[..., :-1, :]))).max(axis=-1)
        dq = np.diff(pts, axis=-2)
        dist = np.sqrt(dq[..., 0] ** 2 + dq[..., 1] ** 2)
        return np.maximum(steer, self.kappa * dist), steer

    def segments(self, p0: np.ndarray, p1: np.ndarray, alone=()):
        """
        (cost, steering) of straight segments p0 (B, 2) -> p1 (B, 2): two (B,) arrays.

        Each segment is cut into ceil(length / step) equal steps; all samples of the batch
        are evaluated in one flat array. A segment's sum includes the zero step to the next
        segment, except for the last one: a sum of n steps and of n steps and a zero can
        differ in the last bit (numpy's pairwise summation, n >= 8), so the segments listed
        in ``alone`` get the sum they would have as the last of a batch, or alone.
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
        steer = _wheel_max(np.abs(np.arctan2(w.imag, w.real)))     # np.angle: more overhead
        step_len = (length / n)[seg[:-1]]
        cost = np.maximum(steer, self.kappa * step_len)
        last = first[1:] - 1                               # step from one segment to the next
        steer[last] = 0.0
        cost[last] = 0.0
        cs, ss = np.add.reduceat(cost, first), np.add.reduceat(steer, first)
        if alone:
            nl, fl, end = n.tolist(), first.tolist(), len(n) - 1
            for k in alone:
                if nl[k] >= 8 and k != end:
                    f, e = fl[k], fl[k] + nl[k]
                    cs[k] = np.add.reduceat(cost[f:e], _ZERO)[0]
                    ss[k] = np.add.reduceat(steer[f:e], _ZERO)[0]
        return cs, ss

    def polyline(self, pts: np.ndarray):
        """Return cost and steering of the polyline through pts (K, 2), segment by segment."""
        pts = np.asarray(pts, dtype=float)
        if len(pts) < 2:
            return 0.0, 0.0
        c, s = self.segments(pts[:-1], pts[1:])
        return float(c.sum()), float(s.sum())


class _Grid:
    """The grid graph on the extended space and its all-pairs shortest-path table."""

    def __init__(self, geom: Geometry, kappa: float, n_phi: int):
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import dijkstra
        if n_phi % 2:
            raise ValueError('n_phi must be even')
        self.n_phi, self.m = n_phi, n_phi // 2
        self._around = {}
        self._all_alive = {}
        self.h = TWO_PI / n_phi
        self.metric = _Metric(geom, kappa)
        j, k = np.meshgrid(np.arange(self.n_phi), np.arange(self.m), indexing='ij')
        self.pos = np.column_stack([j.ravel() * self.h, self.row_theta(k.ravel())])
        # nodes on (or within 1e-6 of) a singular point are left out: never passed through
        pts = singular_points(geom)
        dp = (self.pos[:, None, 0] - pts[None, :, 0] + math.pi) % TWO_PI - math.pi
        dt = self.pos[:, None, 1] - pts[None, :, 1]
        self.alive = np.hypot(dp, dt).min(axis=1) > 1e-6
        rows, cols, cost = [], [], []
        for dj, dk in _STENCIL:
            src = np.arange(self.n_phi * self.m)
            dst = self.node(j.ravel() + dj, k.ravel() + dk)
            p1 = self.pos[src] + np.array([dj, dk]) * self.h
            c, _ = self.metric.segments(self.pos[src], p1)
            rows.append(src)
            cols.append(dst)
            cost.append(c)
        rows, cols, cost = (np.concatenate(v) for v in (rows, cols, cost))
        keep = self.alive[rows] & self.alive[cols] & (rows != cols)
        rows, cols, cost = rows[keep], cols[keep], cost[keep]
        # one undirected edge per node pair (the pole gluing meets some pairs twice)
        lo, hi = np.minimum(rows, cols), np.maximum(rows, cols)
        key = lo.astype(np.int64) * len(self.pos) + hi
        order = np.lexsort((cost, key))
        key, lo, hi, cost = key[order], lo[order], hi[order], cost[order]
        first = np.r_[True, key[1:] != key[:-1]]
        lo, hi, cost = lo[first], hi[first], np.maximum(cost[first], 1e-9)
        n = len(self.pos)
        graph = coo_matrix((np.r_[cost, cost], (np.r_[lo, hi], np.r_[hi, lo])),
                           shape=(n, n)).tocsr()
        dist, pred = dijkstra(graph, directed=True, return_predecessors=True)
        self.dist = dist.astype(np.float32)
        self.pred = pred.astype(np.int32 if n > 32000 else np.int16)

    def row_theta(self, k):
        """Theta of row k (extended: rows beyond the poles continue the spacing)."""
        return -math.pi / 2 + (np.asarray(k, dtype=float) + 0.5) * self.h

    def node(self, j, k):
        """Index of grid point (j, k) of the extended grid, folded over the poles."""
        j = np.asarray(j, dtype=int)
        k = np.asarray(k, dtype=int)
        # theta periodic with 2 m rows; rows m..2m-1 are the far side of the north pole
        k = np.mod(k, 2 * self.m)
        far = k >= self.m
        k = np.where(far, 2 * self.m - 1 - k, k)
        j = np.mod(np.where(far, j + self.n_phi // 2, j), self.n_phi)
        return j * self.m + k

    def around(self, q: np.ndarray):
        """
        Return the 4 x 4 grid nodes around q (2,): node indices (16,), positions (16, 2).

        Positions are in q's own representation (extended coordinates near q).
        """
        j0 = int(math.floor(q[0] / self.h))
        k0 = int(math.floor((q[1] + math.pi / 2) / self.h - 0.5))
        hit = self._around.get((j0, k0))           # a function of the cell: kept (read-only)
        if hit is None:
            jj, kk = self._dj + j0, self._dk + k0
            pos = np.empty((16, 2))
            pos[:, 0] = jj * self.h
            pos[:, 1] = -math.pi / 2 + (kk + 0.5) * self.h
            nodes = self.node(jj, kk)
            pos.flags.writeable = nodes.flags.writeable = False
            if len(self._around) > 4096:
                self._around.clear()
            hit = self._around[(j0, k0)] = (nodes, pos)
        return hit

    def all_alive(self, nodes: np.ndarray) -> bool:
        """Return whether every node of an ``around`` answer is alive (kept per answer)."""
        key = id(nodes)
        hit = self._all_alive.get(key)
        if hit is None or hit[0] is not nodes:
            if len(self._all_alive) > 4096:
                self._all_alive.clear()
            hit = self._all_alive[key] = (nodes, bool(self.alive[nodes].all()))
        return hit[1]

    _dj = np.repeat(np.arange(-1, 3), 4)
    _dk = np.tile(np.arange(-1, 3), 4)


class _Pending:
    """A value of ``RoutePlanner.route_costs``' batch still to compute (a cache placeholder)."""

    __slots__ = ('i',)

    def __init__(self, i: int):
        self.i = i


@functools.lru_cache(maxsize=8)
def _grid_cached(key) -> _Grid:
    axes, d_max, kappa, n_phi = key
    geom = _GeomLite(np.array(axes, dtype=float).reshape(-1, 2), d_max)
    return _Grid(geom, kappa, n_phi)


@dataclass(frozen=True)
class _GeomLite:
    """The part of the geometry the headings depend on (hashable cache key source)."""

    axes: np.ndarray
    d_max: float

    @property
    def n(self) -> int:
        """Return the number of wheels."""
        return len(self.axes)


class RoutePlanner:
    """
    Least-steering routes between two ICMs (see the module docstring for the method).

    ``steer_rate`` and ``speed`` fix the metric (kappa = steer_rate / speed); the grid is
    built once per process for each geometry and setting.
    """

    def __init__(self, cfg: Config, steer_rate: float = ROUTE_STEER_RATE,
                 speed: float = ROUTE_SPEED, n_phi: int = GRID_N_PHI):
        self.cfg = cfg
        g = cfg.geometry
        self.kappa = float(steer_rate) / float(speed)
        self.steer_rate, self.speed = float(steer_rate), float(speed)
        key = (tuple(np.round(g.axes.ravel(), 12)), round(float(g.d_max), 12),
               round(self.kappa, 12), int(n_phi))
        self.grid = _grid_cached(key)
        self.metric = self.grid.metric
        self._attach_cache = {}
        self._cost_cache = {}
        self._table_cache = {}
        self._straight_cache = {}

    # ------------------------------------------------------------ costs
    def segment_cost(self, p0, p1) -> float:
        """Cost of the straight segment p0 -> p1 (extended coordinates, as given)."""
        return float(self.metric.segments(np.asarray(p0, float)[None],
                                          np.asarray(p1, float)[None])[0][0])

    def path_cost(self, points) -> float:
        """Cost of a polyline (K, 2) in the planner's metric."""
        return self.metric.polyline(points)[0]

    @staticmethod
    def _key(q) -> Tuple[float, float]:
        return (round(float(q[0]), 9), round(float(q[1]), 9))

    def _attach(self, points, extra=()):
        """
        Attach points to the grid (cached by point) and cost extra segments, in one batch.

        Returns the attachments (nodes, costs) of the points, in order, and (costs,
        steering) of the ``extra`` segments (p0, p1).
        """
        cache = self._attach_cache
        keys = [self._key(q) for q in points]
        got = [cache.get(k) for k in keys]
        todo, src, rep, p1 = [], [], [], []
        at = 0
        for i, (q, key, hit) in enumerate(zip(points, keys, got)):
            if hit is None:
                nodes, pos = self.grid.around(q)
                todo.append((key, i, nodes, at))
                src.append(q)
                rep.append(len(pos))
                p1.append(pos)
                at += len(pos)
        for a, b in extra:
            src.append(a)
            rep.append(1)
            p1.append(np.reshape(np.asarray(b, dtype=float), (1, 2)))
        if not src:
            return got, (np.zeros(0), np.zeros(0))
        c, s = self.metric.segments(np.repeat(np.array(src, dtype=float), rep, axis=0),
                                    np.concatenate(p1))
        if len(cache) > 256:
            cache.clear()
        alive = self.grid.alive
        for key, i, nodes, at in todo:
            got[i] = (nodes, np.where(alive[nodes], c[at:at + len(nodes)], np.inf))
            cache[key] = got[i]
        k = len(extra)
        return got, (c[len(c) - k:], s[len(s) - k:])

    def _attachments(self, start: np.ndarray, goal: np.ndarray, extra=()):
        """
        Attach start and goal to the grid (cached by point) and cost extra segments.

        Everything missing is costed in one batch. Returns ((start nodes, costs), (goal
        nodes, costs), (costs, steering) of the ``extra`` segments (p0, p1)).
        """
        (a, b), cs = self._attach((start, goal), extra)
        return a, b, cs

    def _through_table(self, ns, cs, ng, cg):
        """Best (cost, start node, goal node) through the grid table."""
        total = cs[:, None] + self.grid.dist[ns[:, None], ng] + cg[None, :]
        i, j = divmod(int(np.argmin(total)), total.shape[1])
        return float(total[i, j]), int(ns[i]), int(ng[j])

    def _through_tables(self, att_s, att_gs) -> list:
        """
        ``_through_table`` from one start to several goals at once, the same arithmetic.

        Each result is cached under the start's and goal's attachments (by identity: an
        attachment recomputed after its cache was cleared is a new object) for ``plan``.
        """
        ns, cs = att_s
        if len(att_gs) == 1:
            out = [self._through_table(ns, cs, *att_gs[0])]
        else:
            ng = np.array([a[0] for a in att_gs])                   # (G, 16)
            cg = np.array([a[1] for a in att_gs])
            total = cs[None, :, None] + self.grid.dist[ns[None, :, None], ng[:, None, :]] + \
                cg[:, None, :]
            m = total.shape[2]
            flat = total.reshape(len(att_gs), -1)
            best = flat.argmin(axis=1).tolist()
            vals = flat.min(axis=1).tolist()                   # = flat[i, best[i]]
            nsl = ns.tolist()
            out = [(v, nsl[k // m], int(g[0][k % m])) for v, k, g in zip(vals, best, att_gs)]
        tc = self._table_cache
        if len(tc) > 64:
            tc.clear()
        for g, r in zip(att_gs, out):
            tc[(id(att_s[1]), id(g[1]))] = (att_s, g, r)
        return out

    def _table(self, att_s, att_g):
        """``_through_table`` of two attachments, from the cache if it was computed."""
        hit = self._table_cache.get((id(att_s[1]), id(att_g[1])))
        if hit is not None and hit[0] is att_s and hit[1] is att_g:
            return hit[2]
        return self._through_tables(att_s, [att_g])[0]

    def _keep_straight(self, start, goal, cost_steer) -> None:
        """Keep the straight segment's (cost, steering) under its exact end points."""
        if len(self._straight_cache) > 64:
            self._straight_cache.clear()
        self._straight_cache[(float(start[0]), float(start[1]), float(goal[0]),
                              float(goal[1]))] = cost_steer

    def route_cost(self, start, goal) -> float:
        """
        Return the cost of the route from start to goal, fast: an estimate of ``plan``'s.

        Through the table from the grid nodes attached to start and goal (as ``plan``, but
        without shortcutting: an upper bound up to sampling), and where the goal is near
        (within NEAR_GOAL grid steps) the straight segment if that is cheaper. The goal
        stands for its twist direction: any of its representations gives the same cost.
        Used by the pipeline to choose among the equivalent targets; repeated questions are
        answered from a cache.
        """
        return float(self.route_costs(start, [goal])[0])

    def route_costs(self, start, goals) -> np.ndarray:
        """
        Return ``route_cost`` from one start to each of goals (G, 2), with one metric batch.

        The questions are gone through as ``route_cost`` one by one would (its caches, what
        each question attaches and costs), with placeholders (``_Pending``) for the values
        still to compute; then all of them are costed in one call of the metric (each
        segment's sum as it was in its own question's batch: ``segments``' ``alone``) and
        the table is read for all goals at once. Bit for bit the values, and cache states,
        of ``route_cost`` goal by goal. The straight segments to the goals are kept for
        ``plan``, which usually follows for one of them.
        """
        start = np.asarray(start, dtype=float)
        s0, s1 = float(start[0]), float(start[1])
        ks = self._key(start)
        att, costs = self._attach_cache, self._cost_cache
        near_h = NEAR_GOAL * self.grid.h
        out, blocks, calls = [], [], []
        ref = (s0, s1)
        for goal in (goals.tolist() if isinstance(goals, np.ndarray) else goals):
            gp, gt = nearest_rep(goal, ref)
            g = (gp, gt)
            kg = (round(gp, 9), round(gt, 9))                       # self._key(g)
            kc = ks + kg
            hit = costs.get(kc)
            if hit is not None:
                out.append(hit)
                continue
            near = bool(np.hypot(gp - s0, gt - s1) < near_h)
            a_s, a_g = att.get(ks), att.get(kg)
            new = []
            if a_s is None:
                a_s = _Pending(len(blocks))
                blocks.append((ks, start, a_s))
                new.append(a_s)
            if a_g is None:
                a_g = _Pending(len(blocks))
                blocks.append((kg, g, a_g))
                new.append(a_g)
            if new or near:              # that question costed a batch (and checked the size)
                if len(att) > 256:
                    att.clear()
                for p in new:
                    att[blocks[p.i][0]] = p
            # its batch's last segment: the straight one if near, else the last attachment's
            calls.append((a_s, a_g, g, near, kc, new[-1].i if new and not near else None))
            if len(costs) > 64:
                costs.clear()
            p = _Pending(len(calls) - 1)
            costs[kc] = p
            out.append(p)
        if not calls:
            return np.array(out, dtype=float)
        # one batch: every attachment (16 segments each), then the straight segment of each
        src, pos, alone = [], [], []
        cells = [self.grid.around(q) for _, q, _ in blocks]
        for (_, q, _), cell in zip(blocks, cells):
            src.append(q)
            pos.append(cell[1])
        nb = 16 * len(blocks)
        for i, (_, _, g, _, _, final) in enumerate(calls):
            pos.append(np.array([g]))
            alone.append(nb + i)
            if final is not None:
                alone.append(16 * final + 15)
        p0 = np.empty((nb + len(calls), 2))
        if blocks:
            p0[:nb] = np.repeat(np.array(src, dtype=float), 16, axis=0)
        p0[nb:] = start
        c, s = self.metric.segments(p0, np.concatenate(pos), alone)
        alive = self.grid.alive
        vals = []
        for i, ((key, q, p), (nodes, _)) in enumerate(zip(blocks, cells)):
            ci = c[16 * i:16 * i + 16]
            # (np.where(alive, c, inf) is c itself where every node is alive: most cells)
            v = (nodes, ci if self.grid.all_alive(nodes) else np.where(alive[nodes], ci, np.inf))
            vals.append(v)
            if att.get(key) is p:
                att[key] = v
        c, s = c[nb:].tolist(), s[nb:].tolist()
        pairs = [tuple(vals[a.i] if isinstance(a, _Pending) else a for a in call[:2])
                 for call in calls]
        if all(a is pairs[0][0] for a, _ in pairs):
            tables = self._through_tables(pairs[0][0], [b for _, b in pairs])
        else:
            tables = [self._through_tables(a, [b])[0] for a, b in pairs]
        res = []
        for (_, _, g, near, kc, _), tab, ci, si in zip(calls, tables, c, s):
            self._keep_straight(start, g, (ci, si))
            cost = min(tab[0], ci) if near else tab[0]
            res.append(cost)
            if isinstance(costs.get(kc), _Pending) and costs[kc].i == len(res) - 1:
                costs[kc] = cost
        return np.array([res[v.i] if isinstance(v, _Pending) else v for v in out], dtype=float)

    # ------------------------------------------------------------ routes
    def plan(self, start, goal) -> Route:
        """Plan the least-cost route from start (its own representation) to goal (any rep)."""
        start = np.asarray(start, dtype=float)
        g_near = np.array(nearest_rep(goal, start))
        att = self._attach_cache
        a_s, a_g = att.get(self._key(start)), att.get(self._key(g_near))
        known = self._straight_cache.get((float(start[0]), float(start[1]),
                                          float(g_near[0]), float(g_near[1])))
        if a_s is None or a_g is None:
            # what is missing and the straight segment in one batch (the straight one last)
            (a_s, a_g), (c, s) = self._attach((start, g_near), [(start, g_near)])
            straight, straight_steer = float(c[0]), float(s[0])
        else:
            if len(att) > 256:            # (as when the straight segment was costed here)
                att.clear()
            if known is None:
                c, s = self.metric.segments(start, g_near)
                known = (float(c[0]), float(s[0]))
            straight, straight_steer = known
        self._keep_straight(start, g_near, (straight, straight_steer))
        table, a, b = self._table(a_s, a_g)
        best = np.array([start, g_near])
        best_cost, best_steer = straight, straight_steer
        if table < straight - 1e-12:
            pts = self._unfold(start, self._node_path(a, b), goal)
            pts, c, s = self._shortcut(pts)
            if c < best_cost:
                best, best_cost, best_steer = pts, c, s
        length = _length(best)
        return Route(best, best_cost, best_steer, length, straight)

    def _node_path(self, a: int, b: int) -> list:
        path = [b]
        pred = self.grid.pred[a]
        while path[-1] != a:
            p = int(pred[path[-1]])
            if p < 0:
                break
            path.append(p)
        return path[::-1]

    def _unfold(self, start: np.ndarray, nodes: Sequence[int], goal) -> np.ndarray:
        """Node path to extended coordinates, continuous from start, ending at the goal."""
        out = np.empty((len(nodes) + 2, 2))
        out[0] = start
        pos = self.grid.pos
        for i, nd in enumerate(nodes):
            out[i + 1] = nearest_rep(pos[nd], out[i])
        out[-1] = nearest_rep(goal, out[-2])
        return out

    def _shortcut(self, pts: np.ndarray):
        """
        Shortest path over straight segments between the corners of a polyline.

        Collinear grid steps are merged first; then every segment between two corners is
        costed in one batch and the cheapest chain from the first corner to the last is
        taken (the polyline itself is one of the chains, so this never costs more).
        Returns (points, cost, steering).
        """
        if len(pts) > 2:
            d = np.diff(pts, axis=0)
            turn = np.abs(d[1:, 0] * d[:-1, 1] - d[1:, 1] * d[:-1, 0]) > 1e-9
            pts = np.vstack([pts[:1], pts[1:-1][turn], pts[-1:]])
        k = len(pts)
        ii, jj = np.triu_indices(k, 1)
        c, s = self.metric.segments(pts[ii], pts[jj])
        cost = np.full((k, k), np.inf)
        steer = np.zeros((k, k))
        cost[ii, jj], steer[ii, jj] = c, s
        best = np.full(k, np.inf)
        best[0] = 0.0
        back = np.zeros(k, dtype=int)
        for j in range(1, k):
            cand = best[:j] + cost[:j, j]
            back[j] = int(np.argmin(cand))
            best[j] = cand[back[j]]
        chain = [k - 1]
        while chain[-1] != 0:
            chain.append(int(back[chain[-1]]))
        chain = chain[::-1]
        st = float(sum(steer[a, b] for a, b in zip(chain[:-1], chain[1:])))
        return pts[chain], float(best[-1]), st


# ====================================================================== the route-following MPC
ROUTE_ACCEL = 20.0       # rad/s^2: ICM acceleration along the route in the speed profile
CORNER_DV = 1.2          # rad/s: velocity change a corner of the route may ask at once
ROUTE_MPC_SPEED = 3.0    # rad/s: ICM speed along the route (None: the MPC's rdot_max)
POSITION_WEIGHT = 10.0   # weight of the distance to the route's time-parametrised point
PROFILE_STEP = 0.02      # rad: the route is sampled this finely for its speed profile
RHO_STEPS = 250          # periods of the rho filter predicted for the speed profile
CONTACT_ACC = 0.45       # m/s^2: turning rate of a wheel's contact velocity (see speed_profile)
REPLAN_DEVIATION = 0.3   # rad: the ICM further than this from its route -> plan again
REPLAN_PERIOD = 25       # cycles: while the target moves, a full plan at least this often
SMALL_MOVE = 0.05        # rad: a target moving less than this only moves the route's end
SCALAR_SEGMENTS = 64     # _project: up to this many segments in plain floats (numpy above)
SCALAR_PROFILE = 12      # speed_profile: up to this many samples in plain floats


@dataclass
class Profile:
    """A route sampled finely, with its speed profile and time along it."""

    pts: np.ndarray         # (J+1, 2) samples
    s: np.ndarray           # (J+1,) arc length
    v: np.ndarray           # (J+1,) speed [rad/s]
    t: np.ndarray           # (J+1,) time from the start [s]
    tangent: np.ndarray     # (J+1, 2) unit direction of travel at each sample
    steer_density: np.ndarray   # (J,) max_i |d beta_i / ds| per step

    @property
    def length(self) -> float:
        """Return the route's arc length."""
        return float(self.s[-1])

    @property
    def duration(self) -> float:
        """Return the time the profile takes."""
        return float(self.t[-1])


class _ProfileData:
    """
    A profile's samples as float lists and its segments, for ``RouteMpc``'s scalar paths.

    The profile changes only when the route is planned, while ``_project`` and
    ``_reference`` run every cycle on its (mostly few) samples, where plain floats are
    much cheaper than numpy calls on tiny arrays (~1 us each).
    """

    def __init__(self, p: Profile):
        pts = p.pts
        d = pts[1:] - pts[:-1]
        self.s, self.t = p.s.tolist(), p.t.tolist()
        self.p0, self.p1 = pts[:, 0].tolist(), pts[:, 1].tolist()
        self.d0, self.d1 = d[:, 0].tolist(), d[:, 1].tolist()
        self.ll = np.maximum((d * d).sum(axis=1), 1e-18).tolist()
        # per sample j: slopes over [s_j, s_j+1] of (phi, theta, v) as np.interp computes
        # them (0 at the last sample, where np.interp returns the value itself), the values,
        # the tangent, s_j: one gather per cycle interpolates all three (``_reference``)
        f = np.column_stack([pts, p.v])
        slope = np.zeros_like(f)
        slope[:-1] = (f[1:] - f[:-1]) / (p.s[1:] - p.s[:-1])[:, None]
        table = np.concatenate([slope, f, p.tangent, p.s[:, None]], axis=1)
        # row j + 1 is sample j's (searchsorted's answer indexes it directly)
        self.table = np.concatenate([table[:1], table])


def _passes(ucap: np.ndarray, s: np.ndarray, accel: float) -> np.ndarray:
    """
    Squared speeds u <= ucap with |du/ds| <= 2 accel (accelerating from u[0], braking).

    Forward u_j = min_k<=j (ucap_k + 2a (s_j - s_k)) and backward u_j = min_k>=j (ucap_k +
    2a (s_k - s_j)): two running minima, no loop.
    """
    a2s = 2.0 * accel * s                  # = (2 a) s; and (-2 a) s = -(2 a s) exactly
    u = a2s + np.minimum.accumulate(ucap - a2s)
    return np.minimum(u, np.minimum.accumulate((u + a2s)[::-1])[::-1] - a2s)


def _mn(a: float, b: float) -> float:
    """Return ``np.minimum(a, b)`` of two floats (NaN propagates)."""
    return a if a <= b or a != a else b


def _mx(a: float, b: float) -> float:
    """Return ``np.maximum(a, b)`` of two floats (NaN propagates)."""
    return a if a >= b or a != a else b


def _profile_scalar(metric: '_Metric', points: np.ndarray, seg: np.ndarray,
                    seg_len: np.ndarray, n: list, steer_rate: float, speed: float,
                    accel: float, v0: float, corner_dv: float, rho_t: Optional[np.ndarray],
                    contact_acc: float) -> 'Profile':
    """
    ``speed_profile`` for a few samples: the same operations on plain floats.

    The headings and their changes (transcendental functions, complex abs) stay numpy's,
    on all samples at once; everything per sample (sampling, caps, the two passes, time)
    is done in floats, in the same order as the vectorised code: bit for bit equal.
    """
    pl = points.tolist()
    sl = seg.tolist()
    ll = seg_len.tolist()
    ph, th, ds, tan = [], [], [], []
    for (p0, p1), (d0, d1), ln, k in zip(pl, sl, ll, n):
        step = ln / k
        u0, u1 = d0 / ln, d1 / ln
        for i in range(k):
            f = i / k
            ph.append(p0 + f * d0)
            th.append(p1 + f * d1)
            ds.append(step)
            tan.append((u0, u1))
    ph.append(pl[-1][0])
    th.append(pl[-1][1])
    pts = np.empty((len(ph), 2))            # C order: the columns strided as numpy's
    pts[:, 0] = ph
    pts[:, 1] = th
    s = [0.0]
    acc = 0.0
    for d in ds:
        acc = acc + d
        s.append(acc)
    # metric.headings(pts[:, 0], pts[:, 1]) without its conversions (the same ufunc calls)
    col = pts[:, :, None]
    z = np.cos(col[:, 1]) * np.exp(1j * col[:, 0]) + np.sin(col[:, 1]) * metric.jp
    w = z[1:] * np.conj(z[:-1])
    dbeta = np.abs(np.arctan2(w.imag, w.real))                   # (J, n)
    density = [b / d for b, d in zip(_wheel_max(dbeta).tolist(), ds)]
    vcap_step = [_mn(speed, steer_rate / _mx(x, 1e-9)) for x in density]
    jj = len(ds)
    corner = [math.inf] * (jj + 1)
    if len(n) > 1:
        at = 0
        for i in range(len(n) - 1):
            at += n[i]
            (a0, a1), (b0, b1) = sl[i], sl[i + 1]
            c = (a0 * b0 + a1 * b1) / (ll[i] * ll[i + 1])
            c = _mn(_mx(c, -1.0), 1.0)
            half = math.sqrt(_mx(0.0, 0.5 * (1.0 - c)))
            corner[at] = corner_dv / _mx(2.0 * half, 1e-9)
    turn = None
    if rho_t is not None and math.isfinite(contact_acc):
        tm = _wheel_max(dbeta * 0.5 * (np.abs(z[1:]) + np.abs(z[:-1]))).tolist()
        turn = [x / d for x, d in zip(tm, ds)]
        top = -math.inf
        for x, c in zip(turn, vcap_step):
            top = _mx(top, x * c)
        if float(rho_t[1].max()) * top <= contact_acc:
            turn = None                              # the cap cannot bind anywhere
    rho_step = None
    a2 = 2.0 * accel
    a2s = [a2 * x for x in s]
    last_vs = None
    for _ in range(3 if turn is not None else 1):
        vs = vcap_step
        if turn is not None and rho_step is not None:
            vs = [_mn(c, contact_acc / _mx(r * x, 1e-9))
                  for c, r, x in zip(vcap_step, rho_step, turn)]
        if vs == last_vs:
            break                        # the same caps as the last pass: the same profile
        last_vs = vs
        # vcap (the step caps at the samples, the corners, v0) and _passes' forward running
        # minimum, then its backward one and the speeds, then the time: three loops
        # (min / max written out as np.minimum / np.maximum: NaN propagates)
        u = [0.0] * (jj + 1)
        run = 0.0
        prev = vs[0]
        for j in range(jj + 1):
            if j == 0:
                c = prev
            elif j < jj:
                c = vs[j]
                c, prev = (prev if prev <= c or prev != prev else c), c
            else:
                c = 0.0
            k = corner[j]
            c = c if c <= k or c != c else k
            if j == 0:
                c = min(c, max(0.0, v0))
            x = c * c - a2s[j]
            run = x if j == 0 else (run if run <= x or run != run else x)
            u[j] = a2s[j] + run
        v = [0.0] * (jj + 1)
        for j in range(jj, -1, -1):
            x = u[j] + a2s[j]
            run = x if j == jj else (run if run <= x or run != run else x)
            x = run - a2s[j]
            x = u[j] if u[j] <= x or u[j] != u[j] else x
            v[j] = math.sqrt(x if x >= 0.0 or x != x else 0.0)
        t = [0.0] * (jj + 1)
        acc = 0.0
        for j in range(jj):
            x = v[j] + v[j + 1]
            acc = acc + 2.0 * ds[j] / (x if x >= 1e-9 or x != x else 1e-9)
            t[j + 1] = acc
        if turn is not None:
            rho_step = _c_interp([0.5 * (a + b) for a, b in zip(t[:-1], t[1:])],
                                 rho_t[0], rho_t[1], None, None).tolist()
    tan.append(tan[-1])
    return Profile(pts, np.array(s), np.array(v), np.array(t), np.array(tan),
                   np.array(density))


def speed_profile(metric: _Metric, points: np.ndarray, steer_rate: float, speed: float,
                  accel: float, v0: float = 0.0, step: float = PROFILE_STEP,
                  corner_dv: float = CORNER_DV, rho_t: Optional[np.ndarray] = None,
                  contact_acc: float = math.inf) -> Profile:
    """
    Arc-length speed profile of a polyline: the fastest motion within the route's caps.

    Speed <= ``speed``; steering rate max_i |d beta_i/dt| <= ``steer_rate`` (speed <=
    steer_rate / steering density); a velocity change of at most ``corner_dv`` at a corner;
    the turning rate of each wheel's contact velocity |rho| |w_i| |d beta_i/dt| <=
    ``contact_acc`` (w_i the wheel's velocity per unit rho: a wheel that turns while it
    rolls fast is what the four wheels fight over, a wheel near its singular point barely
    rolls), with rho(t) from ``rho_t`` = (times, |rho|) (the rho filter's prediction; the
    cap is applied at the time each point is reached, found by iterating the profile);
    |acceleration| <= ``accel`` along the path, from v0 at the start to rest at the end.
    Time by the trapezoid rule.
    """
    # (np.r_, np.vstack, np.diff, np.angle are avoided: called on a few samples per plan,
    # their Python overhead was most of the cost)
    points = np.asarray(points, dtype=float)
    seg = points[1:] - points[:-1]
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    keep = seg_len > 1e-12
    if not keep.all():
        if not keep.any():
            z = np.zeros(1)
            return Profile(points[:1].copy(), z, z, z.copy(), np.zeros((1, 2)), np.zeros(0))
        points = np.concatenate([points[:1], points[1:][keep]])
        seg, seg_len = seg[keep], seg_len[keep]
    n = np.maximum(1, np.ceil(seg_len / step).astype(int))
    if int(n.sum()) <= SCALAR_PROFILE:
        return _profile_scalar(metric, points, seg, seg_len, n.tolist(), steer_rate, speed,
                               accel, v0, corner_dv, rho_t, contact_acc)
    which = np.repeat(np.arange(len(n)), n)
    first = np.cumsum(n) - n
    t_in = (np.arange(len(which)) - first[which]) / n[which]
    pts = np.empty((len(which) + 1, 2))
    pts[:-1] = points[which] + t_in[:, None] * seg[which]
    pts[-1] = points[-1]
    ds = np.repeat(seg_len / n, n)
    s = np.empty(len(ds) + 1)
    s[0] = 0.0
    np.cumsum(ds, out=s[1:])
    z = metric.headings(pts[:, 0], pts[:, 1])
    w = z[1:] * np.conj(z[:-1])
    dbeta = np.abs(np.arctan2(w.imag, w.real))                   # (J, n)
    density = _wheel_max(dbeta) / ds
    tan_step = seg[which] / seg_len[which, None]
    vcap_step = np.minimum(speed, steer_rate / np.maximum(density, 1e-9))
    # corners: the velocity vector turns by alpha -> |dv| = 2 v sin(alpha / 2)
    corner = np.full(len(s), np.inf)
    if len(n) > 1:
        c = np.clip((seg[:-1] * seg[1:]).sum(axis=1) / (seg_len[:-1] * seg_len[1:]), -1, 1)
        half = np.sqrt(np.maximum(0.0, 0.5 * (1.0 - c)))
        corner[first[1:]] = corner_dv / np.maximum(2.0 * half, 1e-9)
    turn = None
    if rho_t is not None and math.isfinite(contact_acc):
        turn = _wheel_max(dbeta * 0.5 * (np.abs(z[1:]) + np.abs(z[:-1]))) / ds
        if float(rho_t[1].max()) * float((turn * vcap_step).max()) <= contact_acc:
            turn = None                              # the cap cannot bind anywhere
    rho_step = None
    for _ in range(3 if turn is not None else 1):
        vs = vcap_step
        if turn is not None and rho_step is not None:
            vs = np.minimum(vs, contact_acc / np.maximum(rho_step * turn, 1e-9))
        vcap = np.empty(len(s))
        vcap[0], vcap[-1] = vs[0], 0.0
        np.minimum(vs[:-1], vs[1:], out=vcap[1:-1])
        np.minimum(vcap, corner, out=vcap)
        vcap[0] = min(vcap[0], max(0.0, v0))
        v = np.sqrt(np.maximum(_passes(vcap ** 2, s, accel), 0.0))
        dt = 2.0 * ds / np.maximum(v[:-1] + v[1:], 1e-9)
        t = np.empty(len(s))
        t[0] = 0.0
        np.cumsum(dt, out=t[1:])
        if turn is not None:
            rho_step = np.interp(0.5 * (t[:-1] + t[1:]), rho_t[0], rho_t[1])
    tangent = np.empty((len(s), 2))
    tangent[:-1] = tan_step
    tangent[-1] = tan_step[-1]
    return Profile(pts, s, v, t, tangent, density)


class RouteMpc(Mpc):
    """
    The MPC following the least-steering route (issue 5); controller name ``mpc_route``.

    On a new target the route is planned from the state (``RoutePlanner``) and given its
    speed profile (``speed_profile``: steering rate <= ROUTE_STEER_RATE, ICM speed <=
    rdot_max, accelerations bounded, at rest at the goal). Every cycle the state is
    projected onto the route, and the time-parametrised route from that point on is the
    MPC's reference over the horizon: position p_ref,k (``position_reference``, weight
    POSITION_WEIGHT) and velocity v_ref,k (``velocity_reference``), both functions of
    the state x0 only, so the cost is one fixed function of the inputs within a solve and
    the Gauss-Newton line search of ``Mpc`` keeps it non-increasing and bounded. The goal
    handed to the core MPC is the route's end, in the representation the route arrives at
    (it may have crossed a pole: theta beyond pi/2 is the same twist direction as
    (phi + pi, pi - theta)). The potentials still guard every singular point, with the
    copies mirrored over the poles (``extended_points``), faded at the goal as in ``Mpc``.
    The pipeline's guarantees (desaturation keeps every limit, one ICM for all wheels) are
    untouched: this class only chooses the ICM motion. ``route_cost`` serves the pipeline's
    choice among the equivalent targets.
    """

    name = 'mpc_route'

    def __init__(self, cfg: Config, steer_rate: Optional[float] = None,
                 speed: Optional[float] = None, accel: Optional[float] = None):
        super().__init__(cfg)
        self.name = 'mpc_route'
        speed = speed if speed is not None else ROUTE_MPC_SPEED
        self.speed = float(speed if speed is not None else cfg.mpc.rdot_max)
        self.steer_rate = float(steer_rate if steer_rate is not None else ROUTE_STEER_RATE)
        self.accel = float(accel if accel is not None else ROUTE_ACCEL)
        self.planner = RoutePlanner(cfg, self.steer_rate, self.speed)
        self.w_pos = np.full(2, POSITION_WEIGHT)
        self.corner_dv = CORNER_DV
        self.contact_acc = CONTACT_ACC
        self._pts_cache = {}
        self._zero_jac = {}
        self._pp_sel, self._pp_set, self._pp_val = None, None, None
        self._pd_for, self._pd = None, None
        self._fresh = False
        self.reset()

    # ------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the route and the warm start."""
        super().reset()
        self.route: Optional[Route] = None
        self.profile: Optional[Profile] = None
        self._plan_target = None
        self._way_s = np.zeros(1)
        self._since_plan = 0
        self._s0 = 0.0
        self._ref = None
        self._ref_key = None
        self._vview = None
        self._theta = 0.0
        self.plan_ms = 0.0
        self.replans = 0

    def route_cost(self, x_from, x_to) -> float:
        """Cost of the least-steering route between two ICMs (for the equivalent targets)."""
        return self.planner.route_cost(x_from, x_to)

    def route_costs(self, x_from, goals) -> np.ndarray:
        """``route_cost`` from one ICM to each of goals (G, 2), in one batch."""
        return self.planner.route_costs(x_from, goals)

    # ------------------------------------------------------------ planning
    def _plan(self, x: np.ndarray, target: np.ndarray, full: bool,
              context: Optional[StepContext]) -> None:
        """
        Plan a route from x to target (full) or only move its end (small target moves).

        A small move keeps the waypoints still ahead of the state and replaces the end; the
        speed profile always starts at the state with its current speed along the route.
        """
        t0 = time.perf_counter()
        if full or self.route is None:
            self.route = self.planner.plan(x[:2], target)
            self._since_plan = 0
            self.replans += 1
        else:
            ahead = self.route.points[1:-1][self._way_s[1:-1] > self._s0 + 1e-9]
            pts = np.concatenate([x[None, :2], ahead,
                                  [nearest_rep(target, self.route.points[-1])]])
            length = _length(pts)
            # cost and steering stay those of the last full plan (an estimate: not needed
            # to follow the route, and a full plan follows within REPLAN_PERIOD cycles)
            self.route = Route(pts, self.route.cost, self.route.steer, length,
                               self.route.straight_cost)
        self._plan_target = np.array(target, dtype=float)
        pts = self.route.points
        d = pts[1] - pts[0] if len(pts) > 1 else np.zeros(2)
        nrm = float(np.hypot(*d))
        v0 = float(x[2:] @ d / nrm) if nrm > 1e-12 else 0.0
        self.profile = speed_profile(self.planner.metric, pts, self.steer_rate,
                                     self.speed, self.accel, v0, corner_dv=self.corner_dv,
                                     rho_t=self._rho_prediction(context),
                                     contact_acc=self.contact_acc)
        d = pts[1:] - pts[:-1]
        self._way_s = np.zeros(len(pts))
        np.cumsum(np.hypot(d[:, 0], d[:, 1]), out=self._way_s[1:])
        self._s0 = 0.0
        self._fresh = True
        self.plan_ms = 1e3 * (time.perf_counter() - t0)

    @staticmethod
    def _rho_prediction(context: Optional[StepContext]) -> Optional[np.ndarray]:
        """Return (times, |rho|) of the pipeline's rho filter run towards its goal, or None."""
        if context is None:
            return None
        return context.rho_filter.prediction(float(context.rho), float(context.rho_dot),
                                             float(context.rho_goal), RHO_STEPS)

    def _update_route(self, x: np.ndarray, target: np.ndarray,
                      context: Optional[StepContext]) -> None:
        """Plan when the target changed (or the ICM left its route), else keep the route."""
        self.plan_ms = 0.0
        self._since_plan += 1
        if self.route is None or self._plan_target is None:
            self._plan(x, target, True, context)
            return
        pt = self._plan_target
        if target[0] == pt[0] and target[1] == pt[1]:
            # the same target: nearest_rep gives pt itself, moved = 0
            if self._project(x) > REPLAN_DEVIATION:
                self._plan(x, target, True, context)
            return
        q = nearest_rep(target, pt)
        moved = np.hypot(q[0] - float(pt[0]), q[1] - float(pt[1]))
        if moved > 1e-9:
            small = moved < SMALL_MOVE and self._since_plan < REPLAN_PERIOD
            if not small:
                self._plan(x, target, True, context)
                return
            self._project(x)                    # the waypoints still ahead are kept
            self._plan(x, target, False, context)
            return
        if self._project(x) > REPLAN_DEVIATION:
            self._plan(x, target, True, context)

    def _project(self, x: np.ndarray) -> float:
        """
        Set the arc length of the route point nearest the state; return the distance.

        The search starts a little behind the last projection, so the state never jumps to
        a later part of the route that happens to pass close by.
        """
        p = self.profile
        if len(p.s) < 2:
            self._s0 = 0.0
            return float(np.hypot(*(p.pts[0] - x[:2])))
        pd = self._profile_data()
        lo = bisect.bisect_left(pd.s, self._s0 - 0.1)
        if len(p.s) - 1 - lo <= SCALAR_SEGMENTS and lo < len(p.s) - 1:
            dist = self._project_scalar(pd, lo, float(x[0]), float(x[1]))
            if dist is not None:
                return dist
        a, b = p.pts[lo:-1], p.pts[lo + 1:]
        d = b - a
        ll = np.maximum((d * d).sum(axis=1), 1e-18)
        u = np.clip(((x[:2] - a) * d).sum(axis=1) / ll, 0.0, 1.0)
        c = a + u[:, None] * d
        d2 = ((c - x[:2]) ** 2).sum(axis=1)
        k = int(np.argmin(d2))
        self._s0 = float(p.s[lo + k] + u[k] * (p.s[lo + k + 1] - p.s[lo + k]))
        return float(math.sqrt(d2[k]))

    def _project_scalar(self, pd: '_ProfileData', lo: int, x0: float, x1: float
                        ) -> Optional[float]:
        """
        ``_project`` for a few segments, in plain floats (numpy's overhead dominates there).

        The same operations in the same order as the vectorised version: bit for bit equal.
        None (nothing set) if no distance is finite: the vectorised version handles that.
        """
        s, a0, a1, d0, d1, ll = pd.s, pd.p0, pd.p1, pd.d0, pd.d1, pd.ll
        best, bu, bk = math.inf, 0.0, lo
        for k in range(lo, len(s) - 1):
            u = ((x0 - a0[k]) * d0[k] + (x1 - a1[k]) * d1[k]) / ll[k]
            u = u if u > 0.0 else 0.0
            u = u if u < 1.0 else 1.0
            e0 = a0[k] + u * d0[k] - x0
            e1 = a1[k] + u * d1[k] - x1
            d2 = e0 * e0 + e1 * e1
            if d2 < best:
                best, bu, bk = d2, u, k
        if best == math.inf:
            return None
        self._s0 = s[bk] + bu * (s[bk + 1] - s[bk])
        return math.sqrt(best)

    def _profile_data(self) -> '_ProfileData':
        """Return the profile's ``_ProfileData``, made once per profile."""
        p = self.profile
        if self._pd_for is not p:
            self._pd, self._pd_for = _ProfileData(p), p
        return self._pd

    def _reference(self) -> None:
        """
        Time-parametrised route over the horizon, from the state's projection on.

        It depends on the profile and the projection s0 only: kept while both stay (at the
        end of a route, or holding).
        """
        p = self.profile
        n = self.n
        key = (p, self._s0)
        if self._ref_key is not None and self._ref_key[0] is p and self._ref_key[1] == key[1]:
            return
        self._ref_key = key
        self._vview = None
        if len(p.s) < 2:
            self._ref = (np.repeat(p.pts[:1], n, axis=0), np.zeros((n, 2)))
            return
        pd = self._profile_data()
        t0 = _interp1(self._s0, pd.s, pd.t)
        sk = _c_interp(t0 + self.kdt, p.t, p.s, None, None)
        # np.interp(sk, s, .) of phi, theta and v at once, the same arithmetic: the interval
        # j (the last s_j <= sk; s_0 = 0 <= sk, so 0 <= j <= len - 1), then
        # slope_j (sk - s_j) + f_j; that j also picks the tangent (and s_j): row j + 1
        g = pd.table[p.s.searchsorted(sk, side='right')]
        r = g[:, 0:3] * (sk - g[:, 8])[:, None] + g[:, 3:6]
        self._ref = (r[:, :2], r[:, 2:3] * g[:, 6:8])

    # ------------------------------------------------------------ MPC hooks
    def state_velocity_reference(self, x0: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Return the route's velocity over the horizon: a function of the state only."""
        return self._ref[1]

    def velocity_reference(self, pos: np.ndarray, target: np.ndarray
                           ) -> Tuple[np.ndarray, np.ndarray]:
        """
        Return the route's velocity over the horizon (independent of the prediction).

        A batch (B, N, 2) gets a slice of one read-only broadcast view made once per
        reference (the solver asks at every evaluation of a batch).
        """
        vref = self._ref[1]
        shape = pos.shape[:-2] + vref.shape
        jac = self._zero_jac.get(shape)
        if jac is None:
            jac = self._zero_jac[shape] = np.zeros(shape + (2,))
        if len(shape) != 3:
            return np.broadcast_to(vref, shape), jac
        view = self._vview
        if view is None or len(view) < shape[0]:
            if vref.flags.c_contiguous:       # the view by hand: 0.7 us (broadcast_to: 2.5)
                view = np.ndarray((max(8, shape[0]),) + vref.shape, vref.dtype, vref, 0,
                                  (0,) + vref.strides)
                view.flags.writeable = False
            else:
                view = np.broadcast_to(vref, (max(8, shape[0]),) + vref.shape)
            self._vview = view
        return view[:shape[0]], jac

    def position_reference(self, x0: np.ndarray, target: np.ndarray):
        """Return the route's time-parametrised positions over the horizon and weights."""
        return self._ref[0], self.w_pos

    def _points(self, phi_lo, phi_hi, theta_lo, theta_hi) -> np.ndarray:
        return self._points_sorted(phi_lo, phi_hi, theta_lo, theta_hi)[0]

    def _points_sorted(self, phi_lo, phi_hi, theta_lo, theta_hi):
        """Return the points of the window (rounded out) and their phi, theta sorted (lists)."""
        key = (math.floor(phi_lo), math.ceil(phi_hi), math.floor(theta_lo),
               math.ceil(theta_hi))
        hit = self._pts_cache.get(key)
        if hit is None:
            if len(self._pts_cache) > 64:
                self._pts_cache.clear()
            pts = extended_points(self.cfg.geometry, key[0], key[1], key[2], key[3])
            hit = self._pts_cache[key] = (pts, sorted(pts[:, 0].tolist()),
                                          sorted(pts[:, 1].tolist()))
        return hit

    def points_near(self, phi_lo: float, phi_hi: float) -> np.ndarray:
        """Singular points in extended coordinates near phi and the last state's theta."""
        return self._points(phi_lo, phi_hi, self._theta, self._theta)

    def potential_points(self, x0: np.ndarray, target: np.ndarray
                         ) -> Tuple[np.ndarray, np.ndarray]:
        """
        Return the singular points near the motion (mirrored copies too), faded radii.

        The answer depends on the state only through which points fall inside the window:
        with the point set's coordinates sorted, four bisections tell that, so the last
        answer is kept while they and the target stay the same (like ``Mpc``'s cache).
        """
        m = self.settings
        x_0, x_1 = float(x0[0]), float(x0[1])
        g_0, g_1 = float(target[0]), float(target[1])
        w = 1.2 + m.a * m.r0
        lo, hi = min(x_0, g_0) - w, max(x_0, g_0) + w
        tl = min(x_1, g_1) - 1.2 - m.b * m.r0
        th = max(x_1, g_1) + 1.2 + m.b * m.r0
        allp, sp, st = self._points_sorted(lo, hi, tl, th)
        sel = (g_0, g_1, bisect.bisect_right(sp, lo), bisect.bisect_left(sp, hi),
               bisect.bisect_right(st, tl), bisect.bisect_left(st, th))
        if sel == self._pp_sel and allp is self._pp_set and x_0 == x_0 and x_1 == x_1:
            return self._pp_val
        pts = allp[:, :2]
        pts = pts[(pts[:, 0] > lo) & (pts[:, 0] < hi) & (pts[:, 1] > tl) & (pts[:, 1] < th)]
        rt = np.sqrt(((target[0] - pts[:, 0]) / m.a) ** 2 + ((target[1] - pts[:, 1]) / m.b) ** 2)
        r0 = faded_radii(m.r0, rt, m.fade)
        keep = r0 > 1e-9           # a target on a singular point: that point's region is gone
        self._pp_sel, self._pp_set, self._pp_val = sel, allp, (pts[keep], r0[keep])
        return self._pp_val

    def warm_start(self) -> np.ndarray:
        """
        Return the shifted last solution, or right after a (re)plan the route's own inputs.

        The route's inputs are the accelerations of its velocity reference; the core solver
        still starts from whichever of this and U = 0 is cheaper.
        """
        if not self._fresh:
            return super().warm_start()
        vref = self._ref[1]
        acc = np.diff(np.vstack([self._x0[None, 2:], vref]), axis=0) / self.dt    # (N, 2)
        return np.concatenate([acc[:, 0], acc[:, 1]])

    # ------------------------------------------------------------ one cycle
    def step(self, x: np.ndarray, target: np.ndarray,
             context: Optional[StepContext] = None) -> IcmStep:
        """
        Plan if needed, set the route reference, solve the MPC towards the route's end.

        ``context``: rho as the pipeline knows it, for the speed profile's contact cap.
        """
        x = np.asarray(x, dtype=float)
        target = np.asarray(target, dtype=float)
        self._theta = float(x[1])
        self._fresh = False
        self._update_route(x, target, context)
        self._reference()
        return super().step(x, self.route.goal, context)
