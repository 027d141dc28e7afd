"""
The least-steering route planner: ``RoutePlanner`` and its ``Route``.

A query attaches start and goal to the 4 x 4 grid nodes around them (``grid.Grid``),
takes the cheapest combination through the all-pairs table, shortcuts the node path wherever
a straight segment is no more expensive, and compares the result with the straight segment:
the route returned is never more expensive than the straight segment. A query is a few small
numpy operations (no search), so replanning every cycle on a moving target is cheap.

``route_cost`` is the quick estimate the pipeline chooses among the equivalent targets with;
``route_costs`` answers it for several goals at once, from caches and with one batch of the
metric (the speed path; the tests compare it with ``route_cost``).
"""

from dataclasses import dataclass
import functools
from typing import List, NamedTuple, Optional, Sequence, Tuple

import numpy as np

from .grid import Cell, grid_for, GRID_N_PHI
from .metric import nearest_rep, path_length
from .regions import Regions
from ...config import Config

ROUTE_STEER_RATE = 2.0   # rad/s: steering rate the route is planned (and followed) at
ROUTE_SPEED = 3.0        # rad/s: planner default ICM speed (RouteMpc: ROUTE_MPC_SPEED)
NEAR_GOAL = 3.0          # grid steps: route_cost compares with the straight segment within
ATTACH_CACHE = 256       # points whose attachments are kept
COST_CACHE = 64          # (start, goal) pairs whose route cost / straight segment are kept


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


class Attachment(NamedTuple):
    """A point attached to the grid: the nodes of its cell and the cost to reach each."""

    nodes: np.ndarray       # (16,) node indices
    costs: np.ndarray       # (16,) cost of the straight segment to each (inf: dead node)


class Through(NamedTuple):
    """The cheapest way through the table between two attachments."""

    cost: float
    start_node: int
    goal_node: int


def _put(cache: dict, key, value, size: int):
    """Keep value under key in a cache of at most ``size`` entries (emptied when full)."""
    if len(cache) >= size:
        cache.clear()
    cache[key] = value
    return value


class RoutePlanner:
    """
    Least-steering routes between two ICMs (the method: this module, ``metric`` and ``grid``).

    ``steer_rate`` and ``speed`` fix the metric (kappa = steer_rate / speed); the grid is
    built once per process for each geometry and setting. With ``regions`` every cost (the
    table, the attachments, the shortcuts, the straight segment) carries the regions' toll:
    the planner for a target that only passes through.
    """

    def __init__(self, cfg: Config, steer_rate: float = ROUTE_STEER_RATE,
                 speed: float = ROUTE_SPEED, n_phi: int = GRID_N_PHI,
                 regions: Optional[Regions] = None):
        self.cfg = cfg
        self.kappa = float(steer_rate) / float(speed)
        self.steer_rate, self.speed = float(steer_rate), float(speed)
        self.regions = regions
        self.grid = grid_for(cfg.geometry, self.kappa, n_phi, regions)
        self.metric = self.grid.metric
        self._attached = {}     # point (rounded) -> Attachment
        self._costs = {}        # (start, goal) (rounded) -> route_cost
        self._straight = {}     # (start, goal) (exact) -> (cost, steering) of the segment

    # ------------------------------------------------------------ attachments
    @staticmethod
    def _key(q) -> Tuple[float, float]:
        """Return the cache key of a point (rounded to 1e-9 rad)."""
        return (round(float(q[0]), 9), round(float(q[1]), 9))

    def _attachment(self, q) -> Attachment:
        """Attach q (2,) to the grid: its cell's nodes, costed in one call of the metric."""
        cell = self.grid.around(q)
        c, _ = self.metric.segments(np.repeat(np.asarray(q, dtype=float)[None], 16, axis=0),
                                    cell.pos)
        return self._attached_to(cell, c)

    def _attached_to(self, cell: Cell, costs: np.ndarray) -> Attachment:
        """Return the attachment of a cell with the costs of its 16 segments."""
        if cell.all_alive:                 # (np.where(alive, c, inf) is c itself there)
            return Attachment(cell.nodes, costs)
        return Attachment(cell.nodes, np.where(self.grid.alive[cell.nodes], costs, np.inf))

    def _attach(self, points: Sequence, extra: Sequence = (), keys: Optional[list] = None):
        """
        Return the attachments of points (cached) and (cost, steering) of ``extra`` segments.

        The ``_attachment`` of each point not cached and the ``extra`` segments (p0, p1),
        each as if costed alone (``Metric.segments``' ``alone``), in one batch. ``keys``:
        the points' ``_key``, if already known.
        """
        have, todo = {}, {}
        if keys is None:
            keys = [self._key(q) for q in points]
        for q, k in zip(points, keys):
            hit = self._attached.get(k)
            if hit is not None:
                have[k] = hit
            elif k not in todo:
                todo[k] = q
        if not todo and not len(extra):
            return [have[k] for k in keys], (np.zeros(0), np.zeros(0))
        cells = [self.grid.around(q) for q in todo.values()]
        nb = 16 * len(cells)
        p0 = np.empty((nb + len(extra), 2))
        p1 = np.empty((nb + len(extra), 2))
        if cells:
            p0[:nb] = np.repeat(np.array(list(todo.values()), dtype=float), 16, axis=0)
            p1[:nb] = np.concatenate([c.pos for c in cells])
        if len(extra):
            p0[nb:] = [a for a, _ in extra]
            p1[nb:] = [b for _, b in extra]
        alone = [16 * i + 15 for i in range(len(cells))] + list(range(nb, len(p0)))
        c, s = self.metric.segments(p0, p1, alone)
        for i, (k, cell) in enumerate(zip(todo, cells)):
            have[k] = _put(self._attached, k, self._attached_to(cell, c[16 * i:16 * i + 16]),
                           ATTACH_CACHE)
        return [have[k] for k in keys], (c[nb:], s[nb:])

    # ------------------------------------------------------------ the table
    def _through_table(self, att_s: Attachment, att_g: Attachment) -> Through:
        """Return the best (cost, start node, goal node) through the grid table."""
        total = att_s.costs[:, None] + self.grid.dist[att_s.nodes[:, None], att_g.nodes] + \
            att_g.costs[None, :]
        i, j = divmod(int(np.argmin(total)), total.shape[1])
        return Through(float(total[i, j]), int(att_s.nodes[i]), int(att_g.nodes[j]))

    def _through_tables(self, att_s: Attachment, att_gs: List[Attachment]) -> List[Through]:
        """Return ``_through_table`` from one start to several goals: the same arithmetic."""
        if len(att_gs) == 1:
            return [self._through_table(att_s, att_gs[0])]
        ns, cs = att_s
        ng = np.array([a.nodes for a in att_gs])                    # (G, 16)
        cg = np.array([a.costs for a in att_gs])
        total = cs[None, :, None] + self.grid.dist[ns[None, :, None], ng[:, None, :]] + \
            cg[:, None, :]
        m = total.shape[2]
        flat = total.reshape(len(att_gs), -1)
        best = flat.argmin(axis=1).tolist()
        vals = flat.min(axis=1).tolist()                       # = flat[i, best[i]]
        nsl = ns.tolist()
        return [Through(v, nsl[k // m], int(g.nodes[k % m]))
                for v, k, g in zip(vals, best, att_gs)]

    def _through_pairs(self, att_ss: List[Attachment], att_gs: List[Attachment]
                       ) -> List[Through]:
        """Return ``_through_table`` of each (start, goal) attachment pair: the same arithmetic."""
        if len(att_gs) == 1:
            return [self._through_table(att_ss[0], att_gs[0])]
        ns = np.array([a.nodes for a in att_ss])                    # (P, 16)
        cs = np.array([a.costs for a in att_ss])
        ng = np.array([a.nodes for a in att_gs])
        cg = np.array([a.costs for a in att_gs])
        total = cs[:, :, None] + self.grid.dist[ns[:, :, None], ng[:, None, :]] + \
            cg[:, None, :]
        m = total.shape[2]
        flat = total.reshape(len(att_gs), -1)
        best = flat.argmin(axis=1).tolist()
        vals = flat.min(axis=1).tolist()                       # = flat[i, best[i]]
        return [Through(v, int(a.nodes[k // m]), int(g.nodes[k % m]))
                for v, k, a, g in zip(vals, best, att_ss, att_gs)]

    # ------------------------------------------------------------ costs
    def _near(self, start, goal) -> bool:
        """Tell whether the goal is near enough for the straight segment to count."""
        return bool(np.hypot(goal[0] - float(start[0]), goal[1] - float(start[1]))
                    < NEAR_GOAL * self.grid.h)

    def route_cost(self, start, goal) -> float:
        """
        Return the cost of the route from start to goal, fast: an estimate of ``plan``'s.

        Through the table from the grid nodes attached to start and goal (as ``plan``, but
        without shortcutting: an upper bound up to sampling), and where the goal is near
        (within NEAR_GOAL grid steps) the straight segment if that is cheaper. The goal
        stands for its twist direction: any of its representations gives the same cost.
        This is the formula, computed afresh; ``route_costs`` is the cached batch of it.
        """
        start = np.asarray(start, dtype=float)
        g = nearest_rep(goal, start)
        cost = self._through_table(self._attachment(start), self._attachment(g)).cost
        if self._near(start, g):
            cost = min(cost, self.metric.segment(start, g)[0])
        return cost

    def route_costs(self, start, goals) -> np.ndarray:
        """
        Return ``route_cost`` from one start to each of goals (G, 2), bit for bit.

        Repeated questions are answered from a cache; the others are costed with one batch
        of the metric (the attachments not cached and the straight segments to the goals
        near enough to count, which are kept for ``plan``: it usually follows for one of
        them) and one read of the table for all goals (``route_costs_pairs``).
        """
        start = np.asarray(start, dtype=float)
        s = (float(start[0]), float(start[1]))
        return self.route_costs_pairs(
            [(s, g) for g in (goals.tolist() if isinstance(goals, np.ndarray) else goals)])

    def route_costs_pairs(self, pairs: Sequence) -> np.ndarray:
        """
        Return ``route_cost`` of each (start, goal) of ``pairs``, bit for bit, in one batch.

        As ``route_costs``, for questions from several starts at once: the attachments not
        cached and the straight segments that count (goal within NEAR_GOAL grid steps; a
        farther one's cost is not used) in one batch of the metric, then one read of the
        table for all questions (``_through_pairs``).
        """
        found, todo = {}, {}
        keys = []
        last, ks = None, None
        for start, goal in pairs:
            s = (float(start[0]), float(start[1]))
            if s != last:                # (the key of a start asked again is not recomputed)
                last, ks = s, self._key(s)
            g = nearest_rep(goal, s)
            kc = ks + self._key(g)
            keys.append(kc)
            if kc in found or kc in todo:
                continue
            hit = self._costs.get(kc)
            if hit is not None:
                found[kc] = hit
            else:
                todo[kc] = (s, g)
        if todo:
            near = [self._near(s, g) for s, g in todo.values()]
            points, pkeys = [], []
            for kc, sg in todo.items():
                points += sg
                pkeys += (kc[:2], kc[2:])
            atts, (c, st) = self._attach(
                points, [sg for sg, nr in zip(todo.values(), near) if nr], pkeys)
            c, st = iter(c.tolist()), iter(st.tolist())
            tables = self._through_pairs(atts[0::2], atts[1::2])
            for kc, (s, g), tab, nr in zip(todo, todo.values(), tables, near):
                cost = tab.cost
                if nr:
                    ci = next(c)
                    _put(self._straight, s + g, (ci, next(st)), COST_CACHE)
                    cost = min(cost, ci)
                found[kc] = _put(self._costs, kc, cost, COST_CACHE)
        return np.array([found[k] for k in keys], dtype=float)

    # ------------------------------------------------------------ routes
    def plan(self, start, goal) -> Route:
        """Plan the least-cost route from start (its own representation) to goal (any rep)."""
        return self.plan_with(start, goal)[0]

    def plan_with(self, start, goal, extra: Sequence = ()):
        """
        Return ``plan(start, goal)`` and (cost, steering) of ``extra`` segments (two arrays).

        The extra segments (p0, p1) are costed each as if alone (``Metric.segments``'
        ``alone``: bit for bit ``segment``'s), in the plan's first batch of the metric, so
        a caller that needs a segment beside a plan saves a batch of its own.
        """
        start = np.asarray(start, dtype=float)
        g_near = np.array(nearest_rep(goal, start))
        key = (float(start[0]), float(start[1]), float(g_near[0]), float(g_near[1]))
        known = self._straight.get(key)
        # (what is missing in one batch: the attachments, the straight segment, the extra)
        first = [(start, g_near)] if known is None else []
        (a_s, a_g), (c, s) = self._attach((start, g_near), first + list(extra))
        if known is None:
            known = _put(self._straight, key, (float(c[0]), float(s[0])), COST_CACHE)
        out = (c[len(first):], s[len(first):])
        straight, straight_steer = known
        through = self._through_table(a_s, a_g)
        best = np.array([start, g_near])
        best_cost, best_steer = straight, straight_steer
        if through.cost < straight - 1e-12:
            pts = self._unfold(start, self._node_path(through.start_node, through.goal_node),
                               goal)
            pts, c, s = self._shortcut(pts)
            if c < best_cost:
                best, best_cost, best_steer = pts, c, s
        return Route(points=best, cost=best_cost, steer=best_steer, length=path_length(best),
                     straight_cost=straight), out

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
        Returns (points, cost, steering). ``_shortcut_formula`` is the same with the chain
        found by numpy on a cost matrix; this finds it in plain floats (``cheapest_chain``:
        the same sums and the same choices, bit for bit).
        """
        pts = _merged(pts)
        k = len(pts)
        ii, jj, _ = _pairs(k)
        c, s = self.metric.segments(pts[ii], pts[jj])
        chain, cost = cheapest_chain(k, c.tolist())
        sl = s.tolist()
        st = 0.0                  # added in turn (sum() of floats would compensate)
        for a, b in zip(chain[:-1], chain[1:]):
            st += sl[_pair_index(k, a, b)]
        return pts[chain], cost, st

    def _shortcut_formula(self, pts: np.ndarray):
        """Return ``_shortcut``, the chain found on a cost matrix (the readable formula)."""
        pts = _merged(pts)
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


def _merged(pts: np.ndarray) -> np.ndarray:
    """Return a polyline with its collinear steps merged (the corners and both ends)."""
    if len(pts) > 2:
        d = np.diff(pts, axis=0)
        turn = np.abs(d[1:, 0] * d[:-1, 1] - d[1:, 1] * d[:-1, 0]) > 1e-9
        pts = np.vstack([pts[:1], pts[1:-1][turn], pts[-1:]])
    return pts


@functools.lru_cache(maxsize=64)
def _pairs(k: int):
    """
    Return ``np.triu_indices(k, 1)`` (read-only) and, per corner j, the pairs (i, j) i < j.

    The pairs as their indices in the triu order (``_pair_index``).
    """
    ii, jj = np.triu_indices(k, 1)
    ii.flags.writeable = jj.flags.writeable = False
    cols = tuple(tuple(_pair_index(k, i, j) for i in range(j)) for j in range(k))
    return ii, jj, cols


def _pair_index(k: int, i: int, j: int) -> int:
    """Return the index of the pair (i, j), i < j, in ``np.triu_indices(k, 1)``'s order."""
    return i * k - i * (i + 1) // 2 + (j - i - 1)


def cheapest_chain(k: int, cost: list) -> Tuple[List[int], float]:
    """
    Return the cheapest chain of corners 0 -> k - 1 and its cost, in plain floats.

    ``cost``: the cost of each pair (i, j), i < j, in ``np.triu_indices(k, 1)``'s order.
    The dynamic programme of ``_shortcut_formula``: best_j = min over i < j of best_i +
    cost_ij, the first minimum as ``np.argmin`` takes it (the first NaN where there is
    one), the same sums.
    """
    cols = _pairs(k)[2]
    best = [0.0] * k
    back = [0] * k
    for j in range(1, k):
        idx = cols[j]
        bi, bv = 0, best[0] + cost[idx[0]]
        if bv == bv:
            for i in range(1, j):
                v = best[i] + cost[idx[i]]
                if v < bv:
                    bi, bv = i, v
                elif v != v:
                    bi, bv = i, v
                    break
        back[j], best[j] = bi, bv
    chain = [k - 1]
    while chain[-1] != 0:
        chain.append(back[chain[-1]])
    return chain[::-1], best[-1]
