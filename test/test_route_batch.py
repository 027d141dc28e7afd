"""
The route planner's batched and cached paths give exactly what the plain computations give.

Oracles: the planner's computations as first written, copied here (segment costs over flat
samples; the speed profile all in numpy arrays), and the readable formulas the product keeps
beside its batches (``Metric.segment`` for one segment, ``RoutePlanner.route_cost`` for one
question computed afresh, ``plan`` from uncached pieces); equality is exact, signs of zero
included (the batched and scalar versions do the same floating-point operations in the same
order).
"""

import math

from cob_mpc_base.config import default_config
from cob_mpc_base.icm.route import planner as planner_module
from cob_mpc_base.icm.route.follower import RouteMpc
from cob_mpc_base.icm.route.metric import nearest_rep
from cob_mpc_base.icm.route.planner import Route, RoutePlanner
from cob_mpc_base.icm.route.speed import (CORNER_DV, Profile, PROFILE_STEP, SCALAR_PROFILE,
                                          speed_profile)
from cob_mpc_base.model.twist_space import equivalents
from cob_mpc_base.pipeline.controller import BaseController
import numpy as np
import pytest

CFG = default_config()


def ref_segments(metric, p0, p1):
    """Return (cost, steering) of segments p0 -> p1 as first written (the oracle)."""
    p0 = np.atleast_2d(np.asarray(p0, dtype=float))
    p1 = np.atleast_2d(np.asarray(p1, dtype=float))
    d = p1 - p0
    length = np.sqrt((d * d).sum(axis=1))
    n = np.maximum(1, np.ceil(length / metric.step - 1e-9).astype(int))
    n1 = n + 1
    first = np.cumsum(n1) - n1
    seg = np.repeat(np.arange(len(n)), n1)
    t = (np.arange(len(seg)) - first[seg]) / n[seg]
    phi = p0[seg, 0] + t * d[seg, 0]
    theta = p0[seg, 1] + t * d[seg, 1]
    z = np.cos(theta)[..., None] * np.exp(1j * phi)[..., None] + \
        np.sin(theta)[..., None] * metric.jp
    w = z[1:] * np.conj(z[:-1])
    steer = np.abs(np.angle(w)).max(axis=-1)
    cost = np.maximum(steer, metric.kappa * (length / n)[seg[:-1]])
    last = first[1:] - 1
    steer[last] = 0.0
    cost[last] = 0.0
    return np.add.reduceat(cost, first), np.add.reduceat(steer, first)


class Oracle:
    """
    ``route_cost`` and ``plan`` as their formulas read, one question at a time (the oracle).

    Nothing is kept but what stands for a point: the planner answers by points rounded to
    1e-9 rad (``_key``), and the first point asked under a key stands for all later ones (the
    2 pi copies of a goal, brought near the start, differ in their last bits: they are one
    question). Attachments by ``_attachment`` (one metric call per point), straight segments
    by ``Metric.segment``, the table by ``_through_table``.
    """

    def __init__(self, planner):
        self.p = planner
        self.points, self.costs = {}, {}

    def first(self, q):
        """Return the point asked first under q's key."""
        return self.points.setdefault(self.p._key(q), np.asarray(q, dtype=float))

    def table(self, start, goal):
        """Return the table read between the points standing for start and goal."""
        return self.p._through_table(self.p._attachment(self.first(start)),
                                     self.p._attachment(self.first(goal)))

    def route_cost(self, start, goal):
        """Return the route cost of a question (the first answer of its pair of keys)."""
        g = nearest_rep(goal, start)
        kc = self.p._key(start) + self.p._key(g)
        if kc not in self.costs:
            cost = self.table(start, g).cost
            if self.p._near(start, g):
                cost = min(cost, self.p.metric.segment(start, g)[0])
            self.costs[kc] = cost
        return self.costs[kc]

    def plan(self, start, goal):
        """Return the route of a question."""
        start = np.asarray(start, dtype=float)
        g_near = np.array(nearest_rep(goal, start))
        straight, straight_steer = self.p.metric.segment(start, g_near)
        table = self.table(start, g_near)
        best = np.array([start, g_near])
        best_cost, best_steer = straight, straight_steer
        if table.cost < straight - 1e-12:
            pts = self.p._unfold(start, self.p._node_path(table.start_node, table.goal_node),
                                 goal)
            pts, c, s = self.p._shortcut(pts)
            if c < best_cost:
                best, best_cost, best_steer = pts, c, s
        length = float(np.sqrt(((best[1:] - best[:-1]) ** 2).sum(axis=1)).sum())
        return Route(best, best_cost, best_steer, length, straight)


def ref_passes(ucap: np.ndarray, s: np.ndarray, accel: float) -> np.ndarray:
    """
    Squared speeds u <= ucap with |du/ds| <= 2 accel (accelerating from u[0], braking).

    Forward u_j = min_k<=j (ucap_k + 2a (s_j - s_k)) and backward u_j = min_k>=j (ucap_k +
    2a (s_k - s_j)): two running minima, no loop.
    """
    a2s = 2.0 * accel * s                  # = (2 a) s; and (-2 a) s = -(2 a s) exactly
    u = a2s + np.minimum.accumulate(ucap - a2s)
    return np.minimum(u, np.minimum.accumulate((u + a2s)[::-1])[::-1] - a2s)


def ref_speed_profile(metric, points, steer_rate, speed, accel, v0=0.0, step=PROFILE_STEP,
                      corner_dv=CORNER_DV, rho_t=None, contact_acc=math.inf):
    """Return the speed profile as first written (the oracle)."""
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
    density = dbeta.max(axis=1) / ds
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
        turn = (dbeta * 0.5 * (np.abs(z[1:]) + np.abs(z[:-1]))).max(axis=1) / ds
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
        v = np.sqrt(np.maximum(ref_passes(vcap ** 2, s, accel), 0.0))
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


def random_queries(n, seed):
    """Random starts, each with its six equivalent targets (as the pipeline asks)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        x = rng.uniform([-4.0, -2.0], [4.0, 2.0])
        if rng.random() < 0.3:         # goals near the start: the straight segment counts
            goal = x + rng.normal(scale=0.2, size=2)
        else:
            goal = rng.uniform([-4.0, -1.6], [4.0, 1.6])
        cands = np.array(equivalents(1.0, goal[0], goal[1], x[0]))[:, 1:]
        out.append((x, cands))
    return out


@pytest.fixture(scope='module')
def planner():
    return RoutePlanner(CFG, 2.0, 3.0)


def test_segments_are_the_original_formula(planner):
    rng = np.random.default_rng(5)
    m = planner.metric
    for _ in range(500):
        b = int(rng.integers(1, 60))
        p0 = rng.normal(size=(b, 2)) * rng.choice([0.01, 0.3, 2.0])
        p1 = p0 + rng.normal(size=(b, 2)) * rng.choice([0.0, 0.01, 0.3, 2.0])
        for got, want in zip(m.segments(p0, p1), ref_segments(m, p0, p1)):
            assert np.array_equal(got, want)
    # a single segment as (2,) points, and a wheel exactly singular on a sample
    q = np.array([0.2, -0.4])
    for got, want in zip(m.segments(q, q + 0.3), ref_segments(m, q, q + 0.3)):
        assert np.array_equal(got, want)


def same_route(a, b):
    """Return whether two routes are equal bit for bit."""
    return np.array_equal(a.points, b.points) and \
        (a.cost, a.steer, a.length, a.straight_cost) == \
        (b.cost, b.steer, b.length, b.straight_cost)


def test_segments_are_the_segment_formula(planner):
    """Listed ``alone``, a batch gives ``segment``'s sums; else the last one does, bit for bit."""
    rng = np.random.default_rng(6)
    m = planner.metric
    for _ in range(200):
        b = int(rng.integers(1, 12))
        p0 = rng.normal(size=(b, 2)) * rng.choice([0.01, 0.3, 2.0])
        p1 = p0 + rng.normal(size=(b, 2)) * rng.choice([0.0, 0.01, 0.3, 2.0])
        want = np.array([m.segment(a, c) for a, c in zip(p0, p1)])      # (b, 2)
        alone = np.column_stack(m.segments(p0, p1, range(b)))
        assert np.array_equal(alone, want)
        batch = np.column_stack(m.segments(p0, p1))
        assert np.array_equal(batch[-1], want[-1])
        assert np.allclose(batch, want, rtol=1e-14, atol=0.0)      # the order of a sum


def test_route_costs_and_plans_are_the_formulas_question_by_question(monkeypatch):
    """The pipeline's sequence: six targets per command, then a plan (or two, or none)."""
    # (caches that are never emptied: then the first point asked under a key stays)
    monkeypatch.setattr(planner_module, 'ATTACH_CACHE', 10 ** 6)
    monkeypatch.setattr(planner_module, 'COST_CACHE', 10 ** 6)
    new, ref = RoutePlanner(CFG, 2.0, 3.0), Oracle(RoutePlanner(CFG, 2.0, 3.0))
    rng = np.random.default_rng(2)
    x = np.zeros(2)
    for it, (x1, cands) in enumerate(random_queries(400, 2)):
        if rng.random() < 0.7:     # mostly the state moves a little; sometimes it stays
            x = x + rng.normal(scale=0.05, size=2) if rng.random() < 0.8 else x
        else:
            x = x1
        if rng.random() < 0.2:     # a target that stays (its attachments are kept)
            cands = cands[rng.permutation(len(cands))]
        a = new.route_costs(x, cands)
        assert a.tolist() == [ref.route_cost(x, g) for g in cands], it
        for _ in range(int(rng.integers(0, 3))):
            k = int(rng.integers(0, len(cands)))
            assert same_route(new.plan(x, cands[k]), ref.plan(x, cands[k])), it
        if rng.random() < 0.2:     # a replan from elsewhere (the ICM left its route)
            x2 = x + rng.normal(scale=0.4, size=2)
            assert same_route(new.plan(x2, cands[0]), ref.plan(x2, cands[0])), it
    assert not ref.p._attached and not ref.p._costs       # the oracle kept nothing else


def test_copies_of_a_target_tie_exactly(planner):
    """The 2 pi copies are one question: the pipeline's choice among them is the first."""
    for x, cands in random_queries(100, 7):
        c = planner.route_costs(x, cands)
        assert c[0] == c[1] == c[2] and c[3] == c[4] == c[5]
        assert np.allclose(c, [planner.route_cost(x, g) for g in cands], rtol=1e-12)


def test_route_cost_is_route_costs_of_one_goal():
    new, ref = RoutePlanner(CFG, 2.0, 3.0), RoutePlanner(CFG, 2.0, 3.0)
    for x, cands in random_queries(100, 5):
        for g in cands[[0, 3]]:
            assert new.route_costs(x, [g])[0] == ref.route_cost(x, g)


def test_table_batch_is_the_table_read_goal_by_goal(planner):
    for x, cands in random_queries(50, 6):
        a_s = planner._attachment(x)
        a_gs = [planner._attachment(nearest_rep(g, x)) for g in cands]
        assert planner._through_tables(a_s, a_gs) == \
            [planner._through_table(a_s, a_g) for a_g in a_gs]


def test_pipeline_uses_the_batch_and_chooses_as_route_cost_does():
    bc = BaseController(CFG)
    assert isinstance(bc.icm, RouteMpc)
    rng = np.random.default_rng(4)
    ref = Oracle(RoutePlanner(CFG, bc.icm.steer_rate, bc.icm.speed))
    for x, cands in random_queries(40, 4):
        bc.x = np.array([x[0], x[1], 0.0, 0.0])
        want = np.array([ref.route_cost(x, g) for g in cands])
        assert np.array_equal(bc.path_costs(cands), want)
        bc.choose_target(rng.normal(size=3) * 0.3)
    assert math.isfinite(float(bc.target[0]))


def same_profile(a, b):
    """Return whether two profiles are equal bit for bit (signs of zero too)."""
    return all(np.asarray(getattr(a, f)).tobytes() == np.asarray(getattr(b, f)).tobytes()
               for f in ('pts', 's', 'v', 't', 'tangent', 'steer_density'))


@pytest.mark.parametrize('scale', [0.005, 0.02, 0.1, 0.4])
def test_speed_profile_is_the_original(planner, scale):
    """Few samples (plain floats) and many (numpy), every cap binding or not."""
    rng = np.random.default_rng(int(scale * 1000))
    m = planner.metric
    small = 0
    for _ in range(300):
        k = int(rng.integers(1, 5))
        pts = np.cumsum(rng.normal(scale=scale, size=(k + 1, 2)), axis=0)
        if rng.random() < 0.1:
            pts[1] = pts[0]                     # a zero-length segment is dropped
        rho_t = None
        if rng.random() < 0.8:
            rho_t = np.vstack([np.arange(50) * 0.02, np.linspace(0.2, rng.uniform(0.5, 3), 50)])
        args = (2.0, 3.0, float(rng.choice([2.0, 20.0])), float(rng.uniform(-0.5, 3)))
        kw = {'rho_t': rho_t, 'contact_acc': float(rng.choice([0.45, 0.05, math.inf])),
              'corner_dv': float(rng.choice([0.2, 1.2]))}
        got = speed_profile(m, pts, *args, **kw)
        assert isinstance(got, Profile)
        assert same_profile(got, ref_speed_profile(m, pts, *args, **kw))
        small += len(got.s) - 1 <= SCALAR_PROFILE
    assert 0 < small or scale > 0.1
