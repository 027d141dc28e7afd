"""
The route's moving-target speed paths give exactly what the plain computations give.

Oracles: ``RoutePlanner.route_cost`` and ``plan`` of a planner that has cached nothing (the
formula, question by question), and the regions' toll and exits with every singular point of
the window (no box filter); equality is exact.
"""

from cob_mpc_base.config import default_config
from cob_mpc_base.icm.route import passing, regions
from cob_mpc_base.icm.route.metric import extended_points, Metric
from cob_mpc_base.icm.route.planner import RoutePlanner
from cob_mpc_base.icm.route.regions import inside, near_box, Regions
import numpy as np
import pytest

CFG = default_config()
REG = Regions.of(CFG.mpc)
PTS = extended_points(CFG.geometry, -4.0, 10.0)


def _pairs(rng, n):
    """Return random (start, goal) questions: near goals (the straight segment counts), far."""
    out = []
    for _ in range(n):
        s = rng.uniform([-3.0, -1.6], [3.0, 1.6])
        if rng.random() < 0.4:
            g = s + rng.normal(scale=0.15, size=2)
        else:
            g = rng.uniform([-3.0, -1.6], [3.0, 1.6])
        out.append((s, g))
    return out


@pytest.mark.parametrize('with_regions', [False, True])
def test_pairs_from_several_starts_are_route_cost_question_by_question(with_regions):
    """Questions from mixed starts, near and far, in one batch; then plans as alone."""
    reg = REG if with_regions else None
    rng = np.random.default_rng(11)
    new = RoutePlanner(CFG, 2.0, 3.0, regions=reg)
    for it in range(60):
        pairs = _pairs(rng, int(rng.integers(1, 6)))
        if rng.random() < 0.5:            # two questions from one start (as the goals' sides)
            pairs.append((pairs[0][0], rng.uniform([-3.0, -1.6], [3.0, 1.6])))
        got = new.route_costs_pairs(pairs).tolist()
        ref = RoutePlanner(CFG, 2.0, 3.0, regions=reg)
        assert got == [ref.route_cost(s, g) for s, g in pairs], it
        # a plan after the batch: the straight segments it kept (or left out) are its own
        s, g = pairs[int(rng.integers(0, len(pairs)))]
        a, b = new.plan(s, g), RoutePlanner(CFG, 2.0, 3.0, regions=reg).plan(s, g)
        assert np.array_equal(a.points, b.points)
        assert (a.cost, a.steer, a.length, a.straight_cost) == \
            (b.cost, b.steer, b.length, b.straight_cost), it


def test_route_costs_is_the_pairs_of_one_start():
    rng = np.random.default_rng(12)
    a, b = RoutePlanner(CFG, 2.0, 3.0), RoutePlanner(CFG, 2.0, 3.0)
    for _ in range(40):
        x = rng.uniform([-3.0, -1.6], [3.0, 1.6])
        goals = np.vstack([x + rng.normal(scale=0.15, size=(2, 2)),
                           rng.uniform([-3.0, -1.6], [3.0, 1.6], (3, 2))])
        assert a.route_costs(x, goals).tolist() == \
            b.route_costs_pairs([(x, g) for g in goals]).tolist()


def _boundary_samples(rng, n):
    """Return samples on and just inside / outside the regions' boundaries, and random ones."""
    p = PTS[rng.integers(0, len(PTS), n)]
    u = rng.uniform(0.0, 2.0 * np.pi, n)
    r = REG.radius * (1.0 + rng.choice([-1e-7, -1e-12, 0.0, 1e-12, 1e-7], n))
    on = np.column_stack([p[:, 0] + REG.a * r * np.cos(u), p[:, 1] + REG.b * r * np.sin(u)])
    return np.vstack([on, rng.uniform([-3.0, -2.0], [9.0, 2.0], (n, 2))])


def test_box_filter_leaves_inside_unchanged():
    """Every box round some samples: ``inside`` with the filtered points is ``inside``."""
    rng = np.random.default_rng(13)
    q = _boundary_samples(rng, 400)
    hits, left_out = 0, 0
    for _ in range(300):
        k = rng.choice(len(q), int(rng.integers(1, 8)), replace=False)
        box = (q[k, 0].min(), q[k, 0].max(), q[k, 1].min(), q[k, 1].max())
        kept = near_box(PTS, *box, REG)
        want = inside(q[k, 0], q[k, 1], PTS, REG)
        assert np.array_equal(inside(q[k, 0], q[k, 1], kept, REG), want)
        hits += int(want.any())
        left_out += len(PTS) - len(kept)
    assert hits > 50                       # the boxes do reach into regions
    assert left_out > 100 * len(PTS)       # and the filter leaves most points out


def test_tolled_segments_with_the_box_filter_are_the_unfiltered(monkeypatch):
    rng = np.random.default_rng(14)
    m = Metric(CFG.geometry, 2.0 / 3.0, regions=REG)
    batches = []
    for _ in range(80):
        b = int(rng.integers(1, 30))
        p0 = rng.uniform([-2.0, -1.6], [8.0, 1.6], (b, 2))
        p1 = p0 + rng.normal(size=(b, 2)) * rng.choice([0.05, 0.3, 1.0])
        batches.append((p0, p1))
    got = [m.segments(p0, p1) for p0, p1 in batches]
    monkeypatch.setattr(regions, 'near_box', lambda pts, *box: pts)
    for (p0, p1), (c, s) in zip(batches, got):
        c0, s0 = m.segments(p0, p1)
        assert np.array_equal(c, c0) and np.array_equal(s, s0)


def ref_passing_goal(x, target, v, planner, reg, last_side):
    """Return ``passing_goal`` as first written: one question, one exit at a time."""
    q = np.array([float(target[0]), float(target[1])])
    tau = np.concatenate([np.linspace(0.0, passing.LOOK_AHEAD, passing.LOOK_SAMPLES),
                          -np.linspace(0.0, passing.LOOK_BEHIND, passing.LOOK_SAMPLES)[1:]])
    ahead = np.column_stack([q[0] + tau * v[0], np.full(len(tau), q[1])])
    lo, hi = ahead.min(axis=0), ahead.max(axis=0)
    pts = planner.metric.points_of(lo[0] - 1.0, hi[0] + 1.0, lo[1] - 1.0, hi[1] + 1.0)
    if not inside(ahead[:, 0], ahead[:, 1], pts, reg).any():
        return target, 0
    ex = [regions.exits(p, pts, reg) for p in ahead]
    end_ex = regions.exits(q + passing.LOOK_AHEAD * v, pts, reg)
    goals, sides, ends = [], [], []
    for side in (1, -1):
        g = passing.exit_goal(ahead, pts, reg, side, ex)
        if g is not None:
            goals.append(g)
            sides.append(side)
            ends.append(end_ex[0] if len(end_ex) == 1 or side > 0 else end_ex[-1])
    if not goals:
        return target, 0
    follow = [passing.direction_error(g, q) for g in goals]
    if len(goals) == 2:
        if last_side in sides:
            keep = sides.index(last_side)
            best = 1 - keep if follow[1 - keep] < follow[keep] - passing.SIDE_MARGIN else keep
            return goals[best], sides[best]
        if abs(follow[0] - follow[1]) >= passing.SIDE_MARGIN:
            best = int(np.argmin(follow))
            return goals[best], sides[best]
    costs = [planner.route_cost(x[:2], g) + planner.route_cost(g, e)
             for g, e in zip(goals, ends)]
    best = int(np.argmin(costs))
    if last_side in sides and passing.keeps_old(costs[best], costs[sides.index(last_side)]):
        best = sides.index(last_side)
    return goals[best], sides[best]


def test_passing_goal_is_the_formula():
    """Targets on and near the singular rows, moving along them: goal and side exactly."""
    rng = np.random.default_rng(15)
    new = RoutePlanner(CFG, 2.0, 3.0, regions=REG)
    sides = set()
    for it in range(150):
        row = rng.choice([-1.0, 1.0]) * np.pi / 4 + rng.uniform(-0.15, 0.15)
        if it % 4 == 0:                   # between the rows: the target itself
            row = rng.uniform(-0.3, 0.3)
        target = np.array([rng.uniform(-3.0, 3.0), row])
        v = np.array([rng.choice([-1.0, 1.0]) * rng.uniform(0.2, 1.2), rng.normal(0.0, 0.1)])
        if it % 8 == 4:                   # between the rows, moving towards one
            target[1] = rng.uniform(-0.2, 0.2)
            v[1] = rng.choice([-1.0, 1.0]) * rng.uniform(0.3, 0.5)
        x = np.concatenate([target + rng.normal(scale=0.4, size=2), rng.normal(size=2)])
        last = int(rng.choice([-1, 0, 1]))
        got = passing.passing_goal(x, target, v, new, REG, last)
        want = ref_passing_goal(x, target, v, RoutePlanner(CFG, 2.0, 3.0, regions=REG), REG,
                                last)
        assert np.array_equal(got[0], want[0]) and got[1] == want[1], it
        sides.add(got[1])
    assert sides == {-1, 0, 1}


def test_inside_point_by_point_is_the_broadcast(monkeypatch):
    """A few points and many places: the same answer as all points in one broadcast."""
    rng = np.random.default_rng(16)
    q = _boundary_samples(rng, 300)
    cases = []
    for _ in range(100):
        pts = PTS[rng.choice(len(PTS), int(rng.integers(1, regions.INSIDE_LOOP + 1)),
                             replace=False)]
        k = rng.choice(len(q), int(rng.integers(regions.INSIDE_LOOP_SAMPLES, 200)))
        cases.append((q[k, 0], q[k, 1], pts))
    got = [inside(a, b, p, REG) for a, b, p in cases]
    monkeypatch.setattr(regions, 'INSIDE_LOOP', 0)
    want = [inside(a, b, p, REG) for a, b, p in cases]
    assert all(np.array_equal(g, w) for g, w in zip(got, want))
    assert sum(int(w.any()) for w in want) > 20 and not all(w.all() for w in want)


def test_pairs_table_read_is_the_table_read_pair_by_pair():
    rng = np.random.default_rng(17)
    p = RoutePlanner(CFG, 2.0, 3.0, regions=REG)
    for _ in range(40):
        pairs = _pairs(rng, int(rng.integers(2, 6)))
        a_s = [p._attachment(s) for s, _ in pairs]
        a_g = [p._attachment(g) for _, g in pairs]
        assert p._through_pairs(a_s, a_g) == \
            [p._through_table(a, b) for a, b in zip(a_s, a_g)]


def test_exits_with_inside_are_exits_and_inside():
    rng = np.random.default_rng(18)
    q = _boundary_samples(rng, 200)
    for _ in range(100):
        qs = q[rng.choice(len(q), int(rng.integers(1, 14)))]
        ex, within = regions.exits_inside(qs, PTS, REG)
        assert np.array_equal(within, inside(qs[:, 0], qs[:, 1], PTS, REG))
        one = [regions.exits(p, PTS, REG) for p in qs]
        assert all(len(a) == len(b) and all(np.array_equal(u, w) for u, w in zip(a, b))
                   for a, b in zip(ex, one))
