"""
The potentials' regions in the route: the toll, the exits of a passing target, the goal.

Oracles: the toll in closed form (weight times the length of a segment that lies wholly
inside a region, nothing outside); the exits of a target on a singular point at the ellipse's
half-axis b (1 + fade) r0 straight above and below it; the normalised distance of every sample
of a planned route from the singular points; a target moving at a known speed.
"""

import math

from cob_mpc_base.config import default_config
from cob_mpc_base.icm.route.follower import DEADBAND, RouteMpc
from cob_mpc_base.icm.route.metric import extended_points, Metric
from cob_mpc_base.icm.route.passing import Passing, PASSING_PERIODS
from cob_mpc_base.icm.route.planner import RoutePlanner
from cob_mpc_base.icm.route.regions import exits, inside, Regions
from cob_mpc_base.model.twist_space import singular_points
import numpy as np

CFG = default_config()
REG = Regions.of(CFG.mpc)
POINT = singular_points(CFG.geometry)[1][:2]          # (0.904, pi/4)
PTS = extended_points(CFG.geometry, -4.0, 10.0)


def _min_r(samples: np.ndarray) -> float:
    """Return the smallest normalised distance (potential ellipse) of samples from a point."""
    dp = (samples[:, None, 0] - PTS[None, :, 0]) / REG.a
    dt = (samples[:, None, 1] - PTS[None, :, 1]) / REG.b
    return float(np.sqrt(dp * dp + dt * dt).min())


def _fine(points: np.ndarray, step: float = 0.005) -> np.ndarray:
    out = [points[:1]]
    for a, b in zip(points[:-1], points[1:]):
        n = max(1, math.ceil(float(np.hypot(*(b - a))) / step))
        out.append(a + (np.arange(1, n + 1) / n)[:, None] * (b - a))
    return np.vstack(out)


def test_regions_follow_the_mpc_settings():
    """The regions are the potentials' ellipses, grown by the fade margin."""
    m = CFG.mpc
    assert (REG.a, REG.b) == (m.a, m.b)
    assert math.isclose(REG.radius, m.r0 * (1.0 + m.fade))


def test_toll_is_weight_times_length_inside_and_nothing_outside():
    """A short segment round a singular point costs the plain cost plus weight * length."""
    plain = Metric(CFG.geometry, 2.0 / 3.0)
    tolled = Metric(CFG.geometry, 2.0 / 3.0, regions=REG)
    p0 = POINT + np.array([0.1, 0.1])                 # r = 0.45 < radius all along
    p1 = POINT + np.array([0.3, 0.1])
    c0, s0 = plain.segment(p0, p1)
    c1, s1 = tolled.segment(p0, p1)
    assert s1 == s0                                   # the steering part is untouched
    assert math.isclose(c1 - c0, REG.weight * 0.2, rel_tol=1e-9)
    q0, q1 = np.array([0.0, -0.2]), np.array([0.3, -0.2])       # far below every region
    assert tolled.segment(q0, q1) == plain.segment(q0, q1)


def test_batched_toll_is_the_formula():
    """``segments`` with regions gives ``segment``'s cost for each segment."""
    m = Metric(CFG.geometry, 2.0 / 3.0, regions=REG)
    rng = np.random.default_rng(3)
    p0 = rng.uniform([-1.0, -1.2], [4.0, 1.2], (40, 2))
    p1 = p0 + rng.uniform(-0.8, 0.8, (40, 2))
    c, s = m.segments(p0, p1, alone=range(40))
    for k in range(40):
        ck, sk = m.segment(p0[k], p1[k])
        assert math.isclose(c[k], ck, rel_tol=1e-12, abs_tol=1e-12)
        assert math.isclose(s[k], sk, rel_tol=1e-12, abs_tol=1e-12)


def test_exits_of_a_target_on_a_singular_point():
    """Straight above and below the point, at b times the grown radius."""
    up, down = exits(POINT, PTS, REG)
    half = REG.b * REG.radius
    assert up[0] == down[0] == POINT[0]
    assert math.isclose(up[1], POINT[1] + half, abs_tol=1e-5)
    assert math.isclose(down[1], POINT[1] - half, abs_tol=1e-5)
    for g in (up, down):
        assert not inside(g[:1], g[1:], PTS, REG)[0]


def test_a_target_outside_every_region_is_its_own_exit():
    """Below the row, far from every point: the target itself."""
    q = np.array([0.9, 0.2])
    (g,) = exits(q, PTS, REG)
    assert np.array_equal(g, q)


def test_route_with_toll_goes_round_the_regions():
    """From below to above a singular point: the tolled route never enters a region."""
    plain = RoutePlanner(CFG)
    tolled = RoutePlanner(CFG, regions=REG)
    start, goal = np.array([POINT[0], 0.3]), np.array([POINT[0], 1.25])
    assert _min_r(_fine(plain.plan(start, goal).points)) < CFG.mpc.r0   # straight through
    r = tolled.plan(start, goal)
    assert _min_r(_fine(r.points)) >= CFG.mpc.r0 * 0.98, r.points


def test_passing_tells_a_sweep_from_a_step():
    """A jump then held: never passing; a steady sweep: passing, at its own velocity."""
    dt = CFG.period
    step = Passing()
    for k in range(60):
        assert not step.update(1.0 if k else 0.0, 0.5)
    sweep = Passing()
    speed = 0.8                                        # rad/s along phi
    seen = []
    for k in range(60):
        seen.append(sweep.update(speed * dt * k, 0.5))
    assert not any(seen[:PASSING_PERIODS]) and all(seen[PASSING_PERIODS + 10:])
    v = sweep.velocity(dt)
    assert math.isclose(v[0], speed, rel_tol=1e-9) and abs(v[1]) < 1e-12


def test_route_mpc_steers_a_passing_target_to_an_exit():
    """
    A target sweeping along the row through a point: the goal lies outside every region.

    The goal follows the target's phi within the follower's dead band for small moves.
    """
    ctrl = RouteMpc(CFG)
    x = np.array([0.0, 0.4, 0.0, 0.0])
    dt = CFG.period
    for k in range(PASSING_PERIODS + 30):
        target = np.array([POINT[0] - 0.6 + 0.8 * dt * k, POINT[1]])
        ctrl.step(x, target)
    assert ctrl._active is ctrl.passing_planner
    goal = ctrl.route.goal
    assert abs(goal[0] - target[0]) <= DEADBAND and abs(goal[1] - target[1]) > 0.1
    assert not inside(goal[:1], goal[1:], PTS, REG)[0]


def test_route_mpc_goes_to_a_held_target_itself():
    """The same target near a singular point, held: the goal is the target, no toll."""
    ctrl = RouteMpc(CFG)
    x = np.array([0.0, 0.4, 0.0, 0.0])
    target = np.array([POINT[0] + 0.1, POINT[1]])
    for _ in range(PASSING_PERIODS + 10):
        ctrl.step(x, target)
    assert ctrl._active is ctrl.planner
    assert np.array_equal(ctrl.route.goal, target)


def test_exits_in_a_batch_are_the_formula(monkeypatch):
    """``exits_many`` gives ``exits`` of every target, also where the rounds run out."""
    from cob_mpc_base.icm.route import regions
    rng = np.random.default_rng(5)
    qs = np.vstack([rng.uniform([-1.0, -2.0], [7.0, 2.0], (400, 2)), PTS[:16, :2]])
    for reg, rounds in ((REG, regions.EXIT_ROUNDS), (REG._replace(radius=3.5), 2)):
        monkeypatch.setattr(regions, 'EXIT_ROUNDS', rounds)
        one = [exits(q, PTS, reg) for q in qs]
        many = regions.exits_many(qs, PTS, reg)
        assert any(len(e) == 2 for e in one) and any(len(e) == 1 for e in one)
        for a, b in zip(one, many):
            assert len(a) == len(b) and all(np.array_equal(u, w) for u, w in zip(a, b))
