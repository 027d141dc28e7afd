"""
The route's window and grid look-ups give exactly what their readable formulas give.

Oracles: ``metric.extended_points_formula`` (the singular points of a window, copy by copy)
beside ``extended_points``, and ``Grid.node`` beside the grid's table of every cell's nodes
(``Grid._cell``), and the route's shortcut (``RoutePlanner._shortcut``, its chain by
``cheapest_chain``) beside ``_shortcut_formula``, its chain found by numpy on a cost matrix;
equality is exact (the same sums in the same order, the same integers, the same choices),
over windows and cells anywhere in the extended coordinates (a command that keeps turning
takes the ICM's phi far from 0).
"""

import dataclasses
import math

from cob_mpc_base.config import default_config
from cob_mpc_base.icm.route.follower import RouteMpc
from cob_mpc_base.icm.route.grid import _DJ, _DK, Grid, GRID_N_PHI
from cob_mpc_base.icm.route.metric import extended_points, extended_points_formula
from cob_mpc_base.icm.route.planner import cheapest_chain
import numpy as np
import pytest

CFG = default_config()


def _windows(rng, count: int):
    """Yield random windows (phi_lo, phi_hi, theta_lo, theta_hi), a third in whole radians."""
    for i in range(count):
        a = float(rng.uniform(-80.0, 80.0))
        b = a + float(rng.uniform(0.0, 8.0))
        c = float(rng.uniform(-20.0, 20.0))
        d = c + float(rng.uniform(0.0, 6.0))
        if i % 3 == 0:
            a, b, c, d = math.floor(a), math.ceil(b), math.floor(c), math.ceil(d)
        yield a, b, c, d


def test_extended_points_is_the_formula():
    rng = np.random.default_rng(3)
    for win in _windows(rng, 1500):
        fast = extended_points(CFG.geometry, *win)
        ref = extended_points_formula(CFG.geometry, *win)
        assert fast.shape == ref.shape and fast.dtype == ref.dtype
        assert np.array_equal(fast, ref), win
        assert np.array_equal(np.signbit(fast), np.signbit(ref)), win


def test_extended_points_default_theta_and_a_one_point_window():
    assert np.array_equal(extended_points(CFG.geometry, -4.0, 10.0),
                          extended_points_formula(CFG.geometry, -4.0, 10.0))
    # a window round one point: that point, its 2 pi neighbours within pi, nothing more
    p = extended_points_formula(CFG.geometry, 0.0, 0.0, 0.0, 0.0)
    assert np.array_equal(extended_points(CFG.geometry, 0.0, 0.0, 0.0, 0.0), p)
    assert len(p) and (np.abs(p[:, 0]) <= math.pi).all() and \
        (np.abs(p[:, 1]) <= math.pi / 2).all()


def test_extended_points_of_another_geometry():
    # the points kept per geometry: a second base gets its own, and the first keeps its
    geom = CFG.geometry
    axes = geom.axes * np.array([1.3, 0.8])
    other = dataclasses.replace(geom, axes=axes, d_max=float(np.hypot(*axes.T).max()))
    for g in (geom, other, geom):
        assert np.array_equal(extended_points(g, -2.0, 3.0, -1.0, 1.0),
                              extended_points_formula(g, -2.0, 3.0, -1.0, 1.0))
    assert not np.array_equal(extended_points(geom, -2.0, 3.0, -1.0, 1.0),
                              extended_points(other, -2.0, 3.0, -1.0, 1.0))


def _cell_formula(grid, j0: int, k0: int):
    """Return (nodes, positions, all alive) of cell (j0, k0) by ``Grid.node`` itself."""
    jj, kk = _DJ + j0, _DK + k0
    nodes = grid.node(jj, kk)
    pos = np.column_stack([jj * grid.h, -math.pi / 2 + (kk + 0.5) * grid.h])
    return nodes, pos, bool(grid.alive[nodes].all())


@pytest.mark.parametrize('regions', [False, True])
def test_grid_cells_are_the_formula(regions):
    planner = RouteMpc(CFG)
    grid = (planner.passing_planner if regions else planner.planner).grid
    rng = np.random.default_rng(5)
    cells = [(int(j), int(k)) for j, k in rng.integers(-2000, 2000, size=(600, 2))]
    rows = (-1, 0, grid.m - 1, grid.m, 2 * grid.m - 1, 2 * grid.m)
    cells += [(j, k) for j in range(-2, grid.n_phi + 2) for k in rows]
    for j0, k0 in cells:
        cell = grid._cell(j0, k0)
        nodes, pos, alive = _cell_formula(grid, j0, k0)
        assert cell.nodes.dtype == nodes.dtype and np.array_equal(cell.nodes, nodes)
        assert np.array_equal(cell.pos, pos) and cell.all_alive == alive
        assert not cell.nodes.flags.writeable and not cell.pos.flags.writeable


def test_grid_cells_where_nodes_are_dead():
    # a geometry whose singular points lie on grid nodes: cells round them are not all alive
    h = 2 * math.pi / GRID_N_PHI
    phi, theta = 6 * h, -math.pi / 2 + 18.5 * h          # the node of column 6, row 18
    d_max = 0.3
    r = d_max / math.tan(theta)                          # wheel 0's axis: singular there
    axes = np.array([[-r * math.sin(phi), r * math.cos(phi)], [0.0, -d_max], [0.25, 0.1],
                     [-0.25, 0.1]])
    geom = dataclasses.replace(CFG.geometry, axes=axes, d_max=d_max)
    grid = Grid(geom, 2.0 / 3.0, GRID_N_PHI)
    assert not grid.alive.all()
    dead = 0
    for j0 in range(-GRID_N_PHI, 2 * GRID_N_PHI):
        for k0 in range(-grid.m, 3 * grid.m):
            cell = grid._cell(j0, k0)
            nodes, pos, alive = _cell_formula(grid, j0, k0)
            assert np.array_equal(cell.nodes, nodes) and cell.all_alive == alive
            dead += not alive
    assert dead > 0


def _chain_formula(k: int, cost: np.ndarray):
    """Return (chain, cost) of ``_shortcut_formula``'s dynamic programme on pair costs."""
    ii, jj = np.triu_indices(k, 1)
    m = np.full((k, k), np.inf)
    m[ii, jj] = cost
    best = np.full(k, np.inf)
    best[0] = 0.0
    back = np.zeros(k, dtype=int)
    for j in range(1, k):
        cand = best[:j] + m[:j, j]
        back[j] = int(np.argmin(cand))
        best[j] = cand[back[j]]
    chain = [k - 1]
    while chain[-1] != 0:
        chain.append(int(back[chain[-1]]))
    return chain[::-1], float(best[-1])


def test_cheapest_chain_is_the_formula():
    rng = np.random.default_rng(7)
    for _ in range(3000):
        k = int(rng.integers(2, 14))
        n = k * (k - 1) // 2
        cost = rng.choice([0.5, 1.0, 1.5], size=n) if rng.uniform() < 0.3 else \
            rng.uniform(0.0, 3.0, size=n)           # ties, and continuous costs
        special = rng.uniform(size=n)
        cost = np.where(special < 0.05, np.inf, cost)
        cost = np.where(special > 0.97, np.nan, cost)
        chain, c = cheapest_chain(k, cost.tolist())
        ref_chain, ref_c = _chain_formula(k, cost)
        assert chain == ref_chain
        assert c == ref_c or (math.isnan(c) and math.isnan(ref_c))


@pytest.mark.parametrize('regions', [False, True])
def test_shortcut_is_the_formula(regions):
    m = RouteMpc(CFG)
    p = m.passing_planner if regions else m.planner
    rng = np.random.default_rng(11 + regions)
    checked = 0
    for _ in range(150):
        start = rng.uniform([-4.0, -2.0], [4.0, 2.0])
        goal = rng.uniform([-4.0, -2.0], [4.0, 2.0])
        (a_s, a_g), _ = p._attach((start, goal))
        through = p._through_table(a_s, a_g)
        pts = p._unfold(start, p._node_path(through.start_node, through.goal_node), goal)
        fast, ref = p._shortcut(pts), p._shortcut_formula(pts)
        assert np.array_equal(fast[0], ref[0]) and fast[1] == ref[1] and fast[2] == ref[2]
        checked += len(fast[0]) > 2
    assert checked > 20                     # routes that keep corners, not only straight ones
