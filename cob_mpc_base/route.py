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

from dataclasses import dataclass
import functools
import math
from typing import Sequence, Tuple

import numpy as np

from .params import Config, Geometry
from .twist_space import singular_points, TWO_PI

ROUTE_STEER_RATE = 1.6   # rad/s: steering rate the route is planned (and followed) at
ROUTE_SPEED = 3.0        # rad/s: ICM speed along the route where steering is cheap
GRID_N_PHI = 48          # grid points per 2 pi of phi (theta rows: half as many)
SAMPLE_STEP = 0.03       # rad: segment costs are summed over steps at most this long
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

    def segments(self, p0: np.ndarray, p1: np.ndarray):
        """
        (cost, steering) of straight segments p0 (B, 2) -> p1 (B, 2): two (B,) arrays.

        Each segment is cut into ceil(length / step) equal steps; all samples of the batch
        are evaluated in one flat array.
        """
        p0 = np.atleast_2d(np.asarray(p0, dtype=float))
        p1 = np.atleast_2d(np.asarray(p1, dtype=float))
        d = p1 - p0
        length = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)
        n = np.maximum(1, np.ceil(length / self.step - 1e-9).astype(int))
        first = np.r_[0, np.cumsum(n + 1)[:-1]]           # index of each segment's p0
        seg = np.repeat(np.arange(len(n)), n + 1)
        t = (np.arange(len(seg)) - first[seg]) / n[seg]
        phi = p0[seg, 0] + t * d[seg, 0]
        theta = p0[seg, 1] + t * d[seg, 1]
        z = self.headings(phi, theta)
        steer = np.abs(np.angle(z[1:] * np.conj(z[:-1]))).max(axis=-1)
        step_len = (length / n)[seg[:-1]]
        cost = np.maximum(steer, self.kappa * step_len)
        last = first[1:] - 1                               # step from one segment to the next
        steer[last] = 0.0
        cost[last] = 0.0
        return np.add.reduceat(cost, first), np.add.reduceat(steer, first)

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
        jj, kk = self._dj + j0, self._dk + k0
        pos = np.empty((16, 2))
        pos[:, 0] = jj * self.h
        pos[:, 1] = -math.pi / 2 + (kk + 0.5) * self.h
        return self.node(jj, kk), pos

    _dj = np.repeat(np.arange(-1, 3), 4)
    _dk = np.tile(np.arange(-1, 3), 4)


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

    def _query(self, start: np.ndarray, goal: np.ndarray):
        """
        Attachments of start and goal to the grid and the straight segment, one batch.

        Returns (straight cost, straight steering, start nodes, their costs, goal nodes,
        their costs); attachments are cached by point, so a repeated start or goal is free.
        """
        todo, p0, p1 = [], [], []
        for q in (start, goal):
            hit = self._attach_cache.get(self._key(q))
            if hit is None:
                nodes, pos = self.grid.around(q)
                todo.append((q, nodes, len(p0)))
                p0.extend([q] * len(pos))
                p1.extend(pos)
        p0.append(start)
        p1.append(goal)
        c, s = self.metric.segments(np.array(p0), np.array(p1))
        if len(self._attach_cache) > 256:
            self._attach_cache.clear()
        for q, nodes, at in todo:
            cq = np.where(self.grid.alive[nodes], c[at:at + len(nodes)], np.inf)
            self._attach_cache[self._key(q)] = (nodes, cq)
        ns, cs = self._attach_cache[self._key(start)]
        ng, cg = self._attach_cache[self._key(goal)]
        return float(c[-1]), float(s[-1]), ns, cs, ng, cg

    def _through_table(self, ns, cs, ng, cg):
        """Best (cost, start node, goal node) through the grid table."""
        total = cs[:, None] + self.grid.dist[np.ix_(ns, ng)] + cg[None, :]
        i, j = np.unravel_index(int(np.argmin(total)), total.shape)
        return float(total[i, j]), int(ns[i]), int(ng[j])

    def route_cost(self, start, goal) -> float:
        """
        Cost of the route from start to goal, fast (no shortcutting: an upper bound).

        The goal stands for its twist direction: any of its representations gives the same
        cost. Used by the pipeline to choose among the equivalent targets.
        """
        start = np.asarray(start, dtype=float)
        g_near = np.array(nearest_rep(goal, start))
        straight, _, ns, cs, ng, cg = self._query(start, g_near)
        return min(straight, self._through_table(ns, cs, ng, cg)[0])

    # ------------------------------------------------------------ routes
    def plan(self, start, goal) -> Route:
        """Plan the least-cost route from start (its own representation) to goal (any rep)."""
        start = np.asarray(start, dtype=float)
        g_near = np.array(nearest_rep(goal, start))
        straight, straight_steer, ns, cs, ng, cg = self._query(start, g_near)
        table, a, b = self._through_table(ns, cs, ng, cg)
        best = np.array([start, g_near])
        best_cost, best_steer = straight, straight_steer
        if table < straight - 1e-12:
            pts = self._unfold(start, self._node_path(a, b), goal)
            pts, c, s = self._shortcut(pts)
            if c < best_cost:
                best, best_cost, best_steer = pts, c, s
        length = float(np.linalg.norm(np.diff(best, axis=0), axis=1).sum())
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
