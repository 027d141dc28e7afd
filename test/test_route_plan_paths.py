"""
The route MPC's planning cycles give exactly what their readable formulas give.

Oracles: the readable formulas kept beside the fast paths (``RouteMpc._old_rest_formula``,
the old route's rest costed before it is compared). Each is checked inside closed-loop runs
of moving commands (sweeps, teleop), where the planning cycles happen, and with the rules
that decide forced either way, so every branch is reached; equality is exact.
"""

from cob_mpc_base.config import default_config
from cob_mpc_base.evaluation import commands as cm
from cob_mpc_base.icm.route import follower as rt
from cob_mpc_base.icm.route.follower import RouteMpc
from cob_mpc_base.sim import closed_loop
import numpy as np
import pytest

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
