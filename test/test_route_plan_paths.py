"""
The route MPC's planning cycles give exactly what their readable formulas give.

Oracles: the readable formulas kept beside the fast paths (``RouteMpc._old_rest_formula``,
the old route's rest costed before it is compared; ``RoutePlanner.plan`` and
``Metric.segment`` for a plan with extra segments) and the metric's batch as first written
(``test_route_batch.ref_segments``, with the regions' toll). The route's paths are checked
inside closed-loop runs of moving commands (sweeps), where the planning cycles happen, and
with the rules that decide forced either way, so every branch is reached; equality is exact
(NaN and inf too).
"""

from cob_mpc_base.config import default_config
from cob_mpc_base.evaluation import commands as cm
from cob_mpc_base.icm.route import follower as rt
from cob_mpc_base.icm.route.follower import RouteMpc
from cob_mpc_base.icm.route.planner import RoutePlanner
from cob_mpc_base.icm.route.regions import Regions
from cob_mpc_base.sim import closed_loop
import numpy as np
import pytest
from test_route_batch import ref_segments

CFG = default_config()


def _run(kind: str, seed: int) -> None:
    """Run mpc_route in the closed loop on a command file of kind and seed."""
    run = cm.make_kind(kind, seed, CFG)
    events, _, _ = run.sim_inputs()
    closed_loop.simulate(CFG, events, duration=run.duration, controller='mpc_route')


def _same_route(a, b) -> bool:
    """Tell whether two routes (or None) are the same, bit for bit."""
    if a is None or b is None:
        return a is None and b is None
    return a.points.shape == b.points.shape and bool((a.points == b.points).all()) and \
        (a.cost, a.steer, a.length, a.straight_cost) == \
        (b.cost, b.steer, b.length, b.straight_cost)


@pytest.mark.parametrize('forced', [None, True])
def test_old_rest_is_the_formula(monkeypatch, forced):
    """``_old_rest`` answers as the rest costed first would, and projects the state alike."""
    if forced is not None:
        monkeypatch.setattr(rt, 'follows', lambda x, pts: forced)
        monkeypatch.setattr(rt, 'other_side', lambda new, old, points: forced)
    fast = RouteMpc._old_rest
    seen = {'calls': 0, 'kept': 0}

    def both(self, x, target, new):
        keep = (self._s0, self._passed)
        want = RouteMpc._old_rest_formula(self, x, target, new)
        after = (self._s0, self._passed)
        self._s0, self._passed = keep
        got = fast(self, x, target, new)
        assert (self._s0, self._passed) == after
        assert _same_route(got, want)
        seen['calls'] += 1
        seen['kept'] += got is not None
        return got

    monkeypatch.setattr(RouteMpc, '_old_rest', both)
    _run('sweep', 1)
    assert seen['calls'] > 10
    if forced:
        assert seen['kept'] > 0          # the costed branch, with its choice, is reached


def test_old_rest_costs_only_where_the_cost_decides(monkeypatch):
    """Where the ICM does not move along the old route, the rest is not costed at all."""
    monkeypatch.setattr(rt, 'follows', lambda x, pts: False)
    costed = []
    orig = RouteMpc._costed
    monkeypatch.setattr(RouteMpc, '_costed',
                        lambda self, pts: costed.append(len(pts)) or orig(self, pts))
    m = RouteMpc(CFG)
    x = np.array([0.0, 0.0, 0.5, 0.0])
    new = m.planner.plan(x[:2], np.array([1.0, 0.2]))
    m.route = new
    m._plan(x, np.array([1.0, 0.2]), True, None)
    assert m._old_rest(x, np.array([1.2, 0.3]), new) is None
    assert costed == []


def _ref_with_toll(m, p0, p1):
    """Return ``ref_segments`` with the regions' toll of each step added (the oracle)."""
    d = p1 - p0
    length = np.sqrt((d * d).sum(axis=1))
    n = np.maximum(1, np.ceil(length / m.step - 1e-9).astype(int))
    first = np.cumsum(n + 1) - (n + 1)
    seg = np.repeat(np.arange(len(n)), n + 1)
    t = (np.arange(len(seg)) - first[seg]) / n[seg]
    phi = p0[seg, 0] + t * d[seg, 0]
    theta = p0[seg, 1] + t * d[seg, 1]
    z = m.headings(phi, theta)
    steer = np.abs(np.angle(z[1:] * np.conj(z[:-1]))).max(axis=-1)
    step_len = (length / n)[seg[:-1]]
    cost = np.maximum(steer, m.kappa * step_len) + m._toll(phi, theta, step_len)
    steer[first[1:] - 1] = 0.0
    cost[first[1:] - 1] = 0.0
    return np.add.reduceat(cost, first), np.add.reduceat(steer, first)


@pytest.mark.filterwarnings('ignore::RuntimeWarning')
@pytest.mark.parametrize('regions', [None, Regions.of(CFG.mpc)])
def test_segments_of_repeated_counts_are_the_original_formula(regions):
    """Batches of repeated sample counts, far-out points; inf and NaN without the toll."""
    m = RoutePlanner(CFG, 2.0, 3.0, regions=regions).metric
    ref = ref_segments if regions is None else _ref_with_toll
    rng = np.random.default_rng(4)
    base = rng.normal(size=(16, 2)) * 0.3
    for i in range(300):
        shift = rng.normal(size=2) * rng.choice([0.01, 1.0, 40.0])
        p0 = np.repeat(shift[None], 16, axis=0)
        p1 = p0 + base                           # the same sample counts every time
        if i % 50 == 7 and regions is None:
            p1[3] = (np.inf, 0.0) if i % 100 == 7 else (np.nan, 0.2)
        for a, b in zip(m.segments(p0, p1), ref(m, p0, p1)):
            assert np.array_equal(a, b, equal_nan=True)
    for a, b in zip(m.segments(p0[:1], p1[:1]), m.segment(p0[0], p1[0])):
        assert a[0] == b


@pytest.mark.parametrize('regions', [None, Regions.of(CFG.mpc)])
def test_plan_with_extra_segments_is_plan_and_segments_alone(regions):
    """A plan with extra segments: the plan's route, and each segment's ``segment`` cost."""
    a = RoutePlanner(CFG, 2.0, 3.0, regions=regions)
    b = RoutePlanner(CFG, 2.0, 3.0, regions=regions)        # the same questions, the formula
    rng = np.random.default_rng(8)
    prev = np.zeros(2)
    for i in range(60):
        start = rng.uniform(-3.0, 3.0, 2)
        goal = start + rng.normal(size=2) * rng.choice([0.05, 0.5, 2.0])
        if i % 3 == 2:                            # a start asked before: its attachment kept
            start = prev
        extra = [(rng.normal(size=2), rng.normal(size=2) * rng.choice([0.1, 1.0]))
                 for _ in range(int(rng.integers(0, 3)))]
        got, (c, s) = a.plan_with(start, goal, extra)
        want = b.plan(start, goal)
        assert _same_route(got, want)
        assert len(c) == len(s) == len(extra)
        for k, (p0, p1) in enumerate(extra):
            assert (c[k], s[k]) == b.metric.segment(p0, p1)
        prev = start
