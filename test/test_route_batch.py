"""
The route planner's batched and cached paths give exactly what the plain computations give.

Oracles: the planner's computations as first written, copied here (segment costs over flat
samples; ``route_cost`` as one attachment batch and one table read per goal; ``plan``
costing its straight segment itself; the speed profile with np.diff, np.angle and two
running minima), evaluated with fresh planners and no cache; equality is exact (the batched
versions do the same floating-point operations in the same order).
"""

import math

from cob_mpc_base.params import default_config
from cob_mpc_base.pipeline import BaseController
from cob_mpc_base.route import NEAR_GOAL, nearest_rep, Route, RouteMpc, RoutePlanner
from cob_mpc_base.twist_space import equivalents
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


class _RefMetric:
    """The metric with the oracle's segment costs."""

    def __init__(self, metric):
        self.m = metric

    def segments(self, p0, p1):
        return ref_segments(self.m, p0, p1)


class RefPlanner(RoutePlanner):
    """``route_cost`` and ``plan`` as first written: one question, one batch (the oracle)."""

    def __init__(self, *args):
        super().__init__(*args)
        self.metric = _RefMetric(self.grid.metric)

    def _attachments(self, start, goal, extra=()):
        todo, src, rep, p1, got = [], [], [], [], []
        at = 0
        for q in (start, goal):
            key = self._key(q)
            hit = self._attach_cache.get(key)
            got.append(hit)
            if hit is None:
                nodes, pos = self.grid.around(q)
                todo.append((key, len(got) - 1, nodes, at))
                src.append(q)
                rep.append(len(pos))
                p1.append(pos)
                at += len(pos)
        for a, b in extra:
            src.append(a)
            rep.append(1)
            p1.append(np.reshape(np.asarray(b, dtype=float), (1, 2)))
        if not src:
            return got[0], got[1], (np.zeros(0), np.zeros(0))
        c, s = self.metric.segments(np.repeat(np.array(src, dtype=float), rep, axis=0),
                                    np.concatenate(p1))
        if len(self._attach_cache) > 256:
            self._attach_cache.clear()
        for key, i, nodes, at in todo:
            got[i] = (nodes, np.where(self.grid.alive[nodes], c[at:at + len(nodes)], np.inf))
            self._attach_cache[key] = got[i]
        k = len(extra)
        return got[0], got[1], (c[len(c) - k:], s[len(s) - k:])

    def route_cost(self, start, goal):
        start = np.asarray(start, dtype=float)
        gp, gt = nearest_rep(goal, start)
        key = self._key(start) + self._key((gp, gt))
        hit = self._cost_cache.get(key)
        if hit is not None:
            return hit
        g_near = np.array([gp, gt])
        near = np.hypot(gp - float(start[0]), gt - float(start[1])) < NEAR_GOAL * self.grid.h
        (ns, cs), (ng, cg), (c, _) = self._attachments(
            start, g_near, [(start, g_near)] if near else [])
        cost = self._through_table(ns, cs, ng, cg)[0]
        if near:
            cost = min(cost, float(c[0]))
        if len(self._cost_cache) > 64:
            self._cost_cache.clear()
        self._cost_cache[key] = cost
        return cost

    def route_costs(self, start, goals):
        return np.array([self.route_cost(start, g) for g in goals])

    def plan(self, start, goal):
        start = np.asarray(start, dtype=float)
        g_near = np.array(nearest_rep(goal, start))
        (ns, cs), (ng, cg), (c, s) = self._attachments(start, g_near, [(start, g_near)])
        straight, straight_steer = float(c[0]), float(s[0])
        table, a, b = self._through_table(ns, cs, ng, cg)
        best = np.array([start, g_near])
        best_cost, best_steer = straight, straight_steer
        if table < straight - 1e-12:
            pts = self._unfold(start, self._node_path(a, b), goal)
            pts, c, s = self._shortcut(pts)
            if c < best_cost:
                best, best_cost, best_steer = pts, c, s
        length = float(np.sqrt(((best[1:] - best[:-1]) ** 2).sum(axis=1)).sum())
        return Route(best, best_cost, best_steer, length, straight)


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


def test_route_costs_and_plans_are_the_originals_question_by_question():
    """The pipeline's sequence: six targets per command, then a plan (or two, or none)."""
    new, ref = RoutePlanner(CFG, 2.0, 3.0), RefPlanner(CFG, 2.0, 3.0)
    rng = np.random.default_rng(2)
    x = np.zeros(2)
    for it, (x1, cands) in enumerate(random_queries(400, 2)):
        if rng.random() < 0.7:     # mostly the state moves a little; sometimes it stays
            x = x + rng.normal(scale=0.05, size=2) if rng.random() < 0.8 else x
        else:
            x = x1
        if rng.random() < 0.2:     # a target that stays (its attachments are kept)
            cands = cands[rng.permutation(len(cands))]
        a, b = new.route_costs(x, cands), ref.route_costs(x, cands)
        assert a.tolist() == b.tolist(), it
        for _ in range(int(rng.integers(0, 3))):
            k = int(rng.integers(0, len(cands)))
            assert same_route(new.plan(x, cands[k]), ref.plan(x, cands[k])), it
        if rng.random() < 0.2:     # a replan from elsewhere (the ICM left its route)
            x2 = x + rng.normal(scale=0.4, size=2)
            assert same_route(new.plan(x2, cands[0]), ref.plan(x2, cands[0])), it
        assert new._attach_cache.keys() == ref._attach_cache.keys()
        assert new._cost_cache == ref._cost_cache
    for k, v in new._attach_cache.items():
        assert np.array_equal(v[1], ref._attach_cache[k][1])


def test_route_cost_is_the_original():
    new, ref = RoutePlanner(CFG, 2.0, 3.0), RefPlanner(CFG, 2.0, 3.0)
    for x, cands in random_queries(100, 5):
        for g in cands:
            assert new.route_cost(x, g) == ref.route_cost(x, g)


def test_pipeline_uses_the_batch_and_chooses_as_route_cost_does():
    bc = BaseController(CFG)
    assert isinstance(bc.icm, RouteMpc)
    rng = np.random.default_rng(4)
    for x, cands in random_queries(40, 4):
        bc.x = np.array([x[0], x[1], 0.0, 0.0])
        want = np.array([bc.icm.planner.route_cost(x, g) for g in cands])
        assert np.array_equal(bc.path_costs(cands), want)
        bc.choose_target(rng.normal(size=3) * 0.3)
    assert math.isfinite(float(bc.target[0]))
