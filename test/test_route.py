"""
The least-steering route planner and the route-following MPC.

Oracles: the metric recomputed here from ``kinematics.steer_angles`` alone (sum over small
steps of max(max_i |wrapped d beta_i|, kappa |d q|)), evaluated on the route's points; a
brute-force shortest path of that metric on a fine grid of the torus of extended
coordinates, built here with scipy's Dijkstra and no code of the planner; the identities of
twist space (the same twist direction has the representations (phi, theta),
(phi + pi, pi - theta) and the 2 pi copies; at theta = +-pi/2 phi moves no wheel; the
equivalent target (phi + pi, -theta, -rho) turns every wheel by pi); the actuator limits;
the PF run through the same plant.
"""

import math
import time

from cob_mpc_base.config import default_config
from cob_mpc_base.evaluation.metrics import figures
from cob_mpc_base.icm.route.follower import RouteMpc
from cob_mpc_base.icm.route.metric import extended_points
from cob_mpc_base.icm.route.planner import RoutePlanner
from cob_mpc_base.icm.route.speed import speed_profile
from cob_mpc_base.model import kinematics as kin
from cob_mpc_base.model.twist_space import from_sph, singular_points, to_sph
from cob_mpc_base.pipeline.controller import BaseController
from cob_mpc_base.sim.closed_loop import hold_schedule, simulate
import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

CFG = default_config()
G = CFG.geometry
BRUTE_FACTOR = 1.1          # the route costs at most this times the fine-grid shortest path
STRAIGHT_TOL = 1.01         # sampling differences between the planner's and this evaluator
FINE_H = 2 * math.pi / 314  # ~0.02 rad
# the comparison: four targets whose straight paths cross singular regions
TARGETS = [(0.3, 0.0, 0.0), (0.06, 0.145, 0.855), (0.01, -0.226, 0.657),
           (0.074, -0.065, -0.947)]


@pytest.fixture(scope='module')
def planner():
    return RoutePlanner(CFG)


def metric_cost(points, kappa, step=0.01):
    """Return the route metric of a polyline, from kinematics.steer_angles, every step."""
    total = 0.0
    for p0, p1 in zip(points[:-1], points[1:]):
        n = max(1, int(math.ceil(np.hypot(*(p1 - p0)) / step)))
        s = np.linspace(0.0, 1.0, n + 1)[:, None]
        q = p0 + s * (p1 - p0)
        beta = kin.steer_angles(G, q[:, 0], q[:, 1])
        d = np.abs((np.diff(beta, axis=0) + np.pi) % (2 * np.pi) - np.pi).max(axis=1)
        total += float(np.maximum(d, kappa * np.hypot(*np.diff(q, axis=0).T)).sum())
    return total


def same_direction(q0, q1):
    """Tell whether two (phi, theta) are the same twist direction (same unit vector)."""
    u = np.array(from_sph(1.0, q0[0], q0[1], 1.0))
    v = np.array(from_sph(1.0, q1[0], q1[1], 1.0))
    return np.allclose(u, v, atol=1e-9)


def random_pairs(n, seed):
    rng = np.random.default_rng(seed)
    lo, hi = np.array([-math.pi, -1.5]), np.array([math.pi, 1.5])
    return [(rng.uniform(lo, hi), rng.uniform(lo, hi)) for _ in range(n)]


def scenario_pairs():
    sph = [np.array(to_sph(*t, G.d_max)[1:]) for t in TARGETS]
    return list(zip(sph[:-1], sph[1:]))


# ------------------------------------------------------------------ the planner
def test_route_never_costs_more_than_the_straight_segment(planner):
    pts = singular_points(G)[:, :2]
    pairs = random_pairs(40, 1) + scenario_pairs()
    # segments through and right past a singular point, and across a pole
    pairs += [(p - [0.4, 0.1], p + [0.4, 0.1]) for p in pts]
    pairs += [(p - [0.3, 0.0], p + [0.3, 0.02]) for p in pts]
    pairs += [(np.array([0.2, 1.3]), np.array([0.2 + math.pi, 1.3]))]
    for start, goal in pairs:
        r = planner.plan(start, goal)
        assert np.allclose(r.points[0], start)
        assert same_direction(r.points[-1], goal)
        assert r.cost <= r.straight_cost + 1e-9
        mine = metric_cost(r.points, planner.kappa)
        straight = min(metric_cost(np.array([start, g]), planner.kappa)
                       for g in (r.points[-1], goal))
        assert mine <= STRAIGHT_TOL * straight + 1e-6, (start, goal, mine, straight)
        # the quick estimate the pipeline uses: the table route before shortcutting
        rc = planner.route_cost(start, goal)
        assert 0.98 * r.cost - 1e-6 <= rc <= 1.15 * r.cost + 0.05, (start, goal, rc, r.cost)


@pytest.fixture(scope='module')
def fine_graph(planner):
    """Build the metric on a ~0.02 rad grid of the torus phi, theta in [0, 2 pi) x [-pi, pi)."""
    n = 314
    j, k = np.meshgrid(np.arange(n), np.arange(n), indexing='ij')
    beta = kin.steer_angles(G, j * FINE_H, -math.pi + k * FINE_H)
    a, b = kin.wheel_ab(G, j * FINE_H, -math.pi + k * FINE_H)
    bad = ((a * a + b * b) < 1e-10).any(axis=-1)
    rows, cols, cost = [], [], []
    for dj, dk in ((1, 0), (0, 1), (1, 1), (1, -1), (1, 2), (2, 1), (1, -2), (2, -1)):
        j2, k2 = (j + dj) % n, (k + dk) % n
        d = np.abs((beta[j2, k2] - beta + np.pi) % (2 * np.pi) - np.pi).max(axis=-1)
        c = np.maximum(d, planner.kappa * FINE_H * math.hypot(dj, dk))
        ok = ~(bad | bad[j2, k2])
        rows.append((j * n + k)[ok])
        cols.append((j2 * n + k2)[ok])
        cost.append(c[ok])
    r, c, w = (np.concatenate(v) for v in (rows, cols, cost))
    graph = coo_matrix((np.r_[w, w], (np.r_[r, c], np.r_[c, r])), shape=(n * n, n * n))
    return graph.tocsr(), n


def test_route_is_near_the_brute_force_shortest_path(planner, fine_graph):
    graph, n = fine_graph

    def node(p, t):
        return (int(round(p / FINE_H)) % n) * n + int(round((t + math.pi) / FINE_H)) % n

    def snap(q):
        return np.array([round(q[0] / FINE_H) * FINE_H,
                         -math.pi + round((q[1] + math.pi) / FINE_H) * FINE_H])

    pairs = scenario_pairs() + random_pairs(6, 2)
    pairs.append((np.array([0.3, 1.2]), np.array([0.3 + math.pi, 1.25])))   # over the pole
    starts = [snap(s) for s, _ in pairs]
    dist = dijkstra(graph, indices=[node(*s) for s in starts])
    for row, (s, (_, goal)) in zip(dist, zip(starts, pairs)):
        g = snap(goal)
        # the goal's two representations on the torus: (phi, theta), (phi + pi, pi - theta)
        brute = min(row[node(*g)], row[node(g[0] + math.pi, math.pi - g[1])])
        r = planner.plan(s, g)
        mine = metric_cost(r.points, planner.kappa)
        assert mine <= BRUTE_FACTOR * brute, (s, g, mine, brute)
        assert mine >= 0.9 * brute        # a much cheaper route would mean a wrong metric


def test_far_side_of_the_pole(planner):
    # at theta = pi/2 the headings do not depend on phi: the pole is one wheel configuration
    b1 = kin.steer_angles(G, 0.3, math.pi / 2)
    b2 = kin.steer_angles(G, 2.9, math.pi / 2)
    assert np.allclose(np.cos(b1 - b2), 1.0)
    start, goal = np.array([0.2, 1.25]), np.array([0.2 + math.pi, 1.3])
    over = np.array([start, [0.2, math.pi - 1.3]])     # straight over the pole, phi kept
    around = np.array([start, goal])                   # the way phi, theta coordinates go
    r = planner.plan(start, goal)
    assert same_direction(r.points[-1], goal)
    assert r.points[:, 1].max() > math.pi / 2          # it crosses the pole
    assert r.cost <= metric_cost(over, planner.kappa) * STRAIGHT_TOL
    assert r.cost < 0.5 * metric_cost(around, planner.kappa)
    assert r.length < 0.7                              # not a slide of pi in phi


def test_representations_of_one_target_give_one_route_cost(planner):
    for start, goal in random_pairs(10, 3) + scenario_pairs():
        reps = [goal, goal + [2 * math.pi, 0.0], goal - [2 * math.pi, 0.0],
                np.array([goal[0] + math.pi, math.pi - goal[1]]),
                np.array([goal[0] - math.pi, -math.pi - goal[1]])]
        for q in reps:
            assert same_direction(q, goal)
        costs = [planner.plan(start, q).cost for q in reps]
        assert max(costs) - min(costs) < 1e-9
        rc = [planner.route_cost(start, q) for q in reps]
        assert max(rc) - min(rc) < 1e-9


def test_equivalent_targets_are_chosen_consistently():
    cfg = CFG.replace(controller='mpc_route')
    rng = np.random.default_rng(4)
    for _ in range(8):
        rho, phi, theta = 0.3, rng.uniform(-3, 3), rng.uniform(-1.4, 1.4)
        tw1 = np.array(from_sph(rho, phi, theta, G.d_max))
        tw2 = np.array(from_sph(-rho, phi + math.pi, -theta, G.d_max))
        assert np.allclose(tw1, tw2)
        # the equivalent target turns every wheel by pi and drives it backwards
        b1 = kin.steer_angles(G, phi, theta)
        b2 = kin.steer_angles(G, phi + math.pi, -theta)
        assert np.allclose(np.cos(b1 - b2), -1.0)
        start = rng.uniform([-3, -1.4], [3, 1.4])
        chosen = []
        for tw in (tw1, tw2):
            bc = BaseController(cfg)
            bc.x[:2] = start
            chosen.append(bc.choose_target(tw))
            cands = [(rho, phi, theta), (-rho, phi + math.pi, -theta)]
            costs = [bc.icm.route_cost(start, (p, t)) + abs(r) for r, p, t in cands]
            best = cands[int(np.argmin(costs))]
            assert np.sign(chosen[-1][2]) == np.sign(best[0])
            assert same_direction(chosen[-1][:2], best[1:])
        assert np.allclose(chosen[0][2], chosen[1][2])
        assert same_direction(chosen[0][:2], chosen[1][:2])


def test_replanning_on_a_moving_target_fits_the_cycle(planner):
    # the target drifts 0.01 rad per cycle and the state follows: a full plan every cycle
    rng = np.random.default_rng(5)
    ms = []
    for k in range(300):
        start = np.array([0.01 * k - 1.0, 0.3 * math.sin(0.02 * k)])
        goal = np.array([2.0 - 0.01 * k, -0.8 + 0.005 * k]) + rng.normal(0, 1e-3, 2)
        t0 = time.perf_counter()
        planner.plan(start, goal)
        ms.append(1e3 * (time.perf_counter() - t0))
    assert np.median(ms) < 2.0                       # generous; bench/solver.py has figures


def test_speed_profile_keeps_its_caps(planner):
    r = planner.plan(np.array([0.0, 0.0]), np.array([1.178, 1.02]))
    w, v_max, acc = 2.0, 3.0, 20.0
    p = speed_profile(planner.metric, r.points, w, v_max, acc)
    assert p.v[0] == 0.0 and p.v[-1] == 0.0
    dt = np.diff(p.t)
    beta = kin.steer_angles(G, p.pts[:, 0], p.pts[:, 1])
    rate = np.abs((np.diff(beta, axis=0) + np.pi) % (2 * np.pi) - np.pi).max(axis=1) / dt
    assert rate.max() <= w * 1.02
    assert p.v.max() <= v_max + 1e-9
    assert np.abs(np.diff(p.v ** 2) / (2 * np.diff(p.s))).max() <= acc * (1 + 1e-6)
    assert abs(p.length - r.length) < 1e-9


def test_extended_points_are_singular():
    pts = extended_points(G, -4.0, 4.0, -3.0, 3.0)
    a, b = kin.wheel_ab(G, pts[:, 0], pts[:, 1])
    idx = pts[:, 2].astype(int)
    assert np.allclose(a[np.arange(len(pts)), idx], 0.0, atol=1e-12)
    assert np.allclose(b[np.arange(len(pts)), idx], 0.0, atol=1e-12)
    assert (pts[:, 1] > math.pi / 2).any() and (pts[:, 1] < -math.pi / 2).any()


# ------------------------------------------------------------------ the route MPC
def test_route_mpc_cost_never_increases_within_a_solve():
    mpc = RouteMpc(CFG)
    x = np.array([0.0, 0.0, 0.0, 0.0])
    targets = [np.array([1.178, 1.02]), np.array([-1.527, 0.715]), np.array([-0.72, -1.24])]
    for tg in targets:
        for _ in range(125):                        # 2.5 s per target
            res = mpc.step(x, tg)
            c = np.array(mpc.last_costs)
            assert np.all(np.isfinite(c)) and np.all(np.diff(c) <= 1e-12)
            assert np.all(np.isfinite(res.horizon))
            x = res.x_next
        assert same_direction(x[:2], tg) or np.hypot(*(x[:2] - mpc.route.goal)) < 0.05


@pytest.fixture(scope='module')
def scenario_runs():
    events = hold_schedule([(t, 3.0) for t in TARGETS] + [((0.0, 0.0, 0.0), 1.0)])
    switches = [0.0, 3.0, 6.0, 9.0]
    out = {}
    for ctrl in ('pf', 'mpc_route'):
        log = simulate(CFG, events, controller=ctrl)
        out[ctrl] = figures(log, switches, TARGETS)
    # the potential field as published, without the steering budget
    log = simulate(CFG.replace(steer_rate_budget=0.0), events, controller='pf')
    out['pf_free'] = figures(log, switches, TARGETS)
    return out


def test_route_mpc_beats_the_pf_on_the_comparison(scenario_runs):
    pf, rt = scenario_runs['pf'], scenario_runs['mpc_route']
    assert rt['limit_violations'] == 0 and rt['nonfinite'] == 0
    assert rt['fighting_max'] <= 0.005
    assert rt['max_steer_rate'] <= 0.5 * scenario_runs['pf_free']['max_steer_rate']
    assert rt['max_steer_rate'] <= 0.6 * pf['max_steer_rate']      # at the same budget
    for t_pf, t_rt in zip(pf['time_to_targets'], rt['time_to_targets']):
        assert t_rt is not None
        if t_pf is not None:
            assert t_rt <= 1.2 * t_pf + 0.02
