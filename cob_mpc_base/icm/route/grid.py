"""
The grid over the extended twist space and its all-pairs table of least steering costs.

``RoutePlanner`` builds, once per geometry and setting (cached per process), a graph on a
uniform grid of the extended space (one period in phi, theta rows at half steps between the
poles, the pole crossings glued with the phi + pi shift), 16-neighbour stencil, edge costs
from the route metric (``metric.Metric``), and the all-pairs table of shortest costs and
predecessors (scipy's Dijkstra). Nodes on a singular point are left out: no route passes
through one. With ``regions`` (a target that only passes through) the edges carry the
regions' toll too (``metric.Metric``), so the table's routes go round the regions.
"""

from dataclasses import dataclass
import functools
import math
from typing import NamedTuple, Optional

import numpy as np

from .metric import Metric
from .regions import Regions
from ...config import Geometry
from ...model.twist_space import singular_points, TWO_PI

GRID_N_PHI = 48          # grid points per 2 pi of phi (theta rows: half as many)
CELL_CACHE = 4096        # cells whose node neighbourhoods ``around`` keeps (bounded memory)
_STENCIL = ((1, 0), (0, 1), (1, 1), (1, -1), (1, 2), (2, 1), (1, -2), (2, -1))
_DJ = np.repeat(np.arange(-1, 3), 4)
_DK = np.tile(np.arange(-1, 3), 4)


class Cell(NamedTuple):
    """The 4 x 4 grid nodes around a point (read-only arrays)."""

    nodes: np.ndarray        # (16,) node indices
    pos: np.ndarray          # (16, 2) their positions, in the point's own representation
    all_alive: bool          # whether every one of them is alive (not on a singular point)


class Grid:
    """The grid graph on the extended space and its all-pairs shortest-path table."""

    def __init__(self, geom: Geometry, kappa: float, n_phi: int,
                 regions: Optional[Regions] = None):
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import dijkstra
        if n_phi % 2:
            raise ValueError('n_phi must be even')
        self.n_phi, self.m = n_phi, n_phi // 2
        self._cells = functools.lru_cache(maxsize=CELL_CACHE)(self._cell)
        self.h = TWO_PI / n_phi
        self.metric = Metric(geom, kappa, regions=regions)
        j, k = np.meshgrid(np.arange(self.n_phi), np.arange(self.m), indexing='ij')
        self.pos = np.column_stack([j.ravel() * self.h, self.row_theta(k.ravel())])
        # nodes on (or within 1e-6 of) a singular point are left out: never passed through
        pts = singular_points(geom)
        dp = (self.pos[:, None, 0] - pts[None, :, 0] + math.pi) % TWO_PI - math.pi
        dt = self.pos[:, None, 1] - pts[None, :, 1]
        self.alive = np.hypot(dp, dt).min(axis=1) > 1e-6
        # the nodes of every cell, made once: a cell's nodes depend on it only modulo the
        # grid's periods (n_phi columns, 2 m rows over both poles), its positions do not
        self._cell_nodes = self.node(_DJ + np.arange(self.n_phi)[:, None, None],
                                     _DK + np.arange(2 * self.m)[None, :, None])
        self._cell_alive = self.alive[self._cell_nodes].all(axis=-1)
        self._cell_nodes.flags.writeable = self._cell_alive.flags.writeable = False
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

    def around(self, q) -> Cell:
        """Return the 4 x 4 grid nodes around q (2,) (positions in q's representation)."""
        return self._cells(int(math.floor(q[0] / self.h)),
                           int(math.floor((q[1] + math.pi / 2) / self.h - 0.5)))

    def cells_cached(self) -> int:
        """Return how many cells ``around`` keeps (a bounded cache: CELL_CACHE at most)."""
        return self._cells.cache_info().currsize

    def _cell(self, j0: int, k0: int) -> Cell:
        """
        Return the ``around`` answer of grid cell (j0, k0).

        Its nodes are ``node(_DJ + j0, _DK + k0)``, read from the table of every cell's
        nodes made with the grid (the same integers: ``node`` folds j0 and k0 modulo the
        grid's periods first); its positions are computed here.
        """
        jj, kk = _DJ + j0, _DK + k0
        pos = np.empty((16, 2))
        pos[:, 0] = jj * self.h
        pos[:, 1] = -math.pi / 2 + (kk + 0.5) * self.h
        pos.flags.writeable = False
        jc, kc = j0 % self.n_phi, k0 % (2 * self.m)
        return Cell(self._cell_nodes[jc, kc], pos, bool(self._cell_alive[jc, kc]))


@functools.lru_cache(maxsize=8)
def _grid_cached(key) -> Grid:
    axes, d_max, kappa, n_phi, regions = key
    geom = _GeomLite(np.array(axes, dtype=float).reshape(-1, 2), d_max)
    return Grid(geom, kappa, n_phi, None if regions is None else Regions(*regions))


def grid_for(geom: Geometry, kappa: float, n_phi: int = GRID_N_PHI,
             regions: Optional[Regions] = None) -> Grid:
    """Return the grid of a geometry and metric (with or without regions), built once."""
    reg = None if regions is None else tuple(round(float(v), 12) for v in regions)
    key = (tuple(np.round(geom.axes.ravel(), 12)), round(float(geom.d_max), 12),
           round(float(kappa), 12), int(n_phi), reg)
    return _grid_cached(key)


@dataclass(frozen=True)
class _GeomLite:
    """The part of the geometry the headings depend on (hashable cache key source)."""

    axes: np.ndarray
    d_max: float

    @property
    def n(self) -> int:
        """Return the number of wheels."""
        return len(self.axes)
