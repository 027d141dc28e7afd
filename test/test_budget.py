"""
One steering budget for pf, mpc and mpc_route; the new figures of a run.

``steer_rate_budget`` is the parameter, ``mpc.steer_rate_budget`` its old name; the paper's
MPC and the per-wheel baseline never get it. The figures guarded and steer_jerk_rms and the
fighting from the plant's measured wheel velocities are checked on signals whose answers
are known.
"""

import dataclasses

from cob_mpc_base.config import config_from_dict, default_config, STEER_RATE_BUDGET
from cob_mpc_base.evaluation import commands as cm
from cob_mpc_base.evaluation import scenarios as sc
from cob_mpc_base.evaluation.metrics import fighting, figures, guarded, steer_jerk_rms
from cob_mpc_base.icm import registry
from cob_mpc_base.icm.registry import make_icm_controller, ROUTE_STEER_LIMIT
from cob_mpc_base.sim.closed_loop import hold_schedule, simulate
import numpy as np
import pytest

CFG = default_config()


@pytest.mark.parametrize('values, budget', [
    ({}, STEER_RATE_BUDGET),
    ({'steer_rate_budget': 2.0}, 2.0),
    ({'mpc.steer_rate_budget': 2.5}, 2.5),                    # the old name still works
    ({'steer_rate_budget': 2.0, 'mpc.steer_rate_budget': 2.5}, 2.0),   # the new one wins
    ({'steer_rate_budget': 0.0}, 0.0),
])
def test_the_budget_in_force(values, budget):
    cfg = config_from_dict(values)
    assert cfg.steer_rate_budget == budget and cfg.mpc.steer_rate_budget == budget


def test_replace_with_either_name():
    assert CFG.replace(steer_rate_budget=1.5).steer_rate_budget == 1.5
    assert CFG.replace(**{'mpc.steer_rate_budget': 1.5}).steer_rate_budget == 1.5


@pytest.mark.parametrize('budget', [2.0, 0.0])
def test_every_controller_but_the_papers_gets_the_same_budget(budget):
    cfg = CFG.replace(steer_rate_budget=budget)
    for name in ('pf', 'mpc'):
        assert make_icm_controller(cfg, name).steer_rate_budget == (budget or None)
    # the route within it to its own limit
    want = min(budget, ROUTE_STEER_LIMIT) if budget else None
    assert make_icm_controller(cfg, 'mpc_route').steer_rate_budget == want
    assert make_icm_controller(cfg, 'mpc_paper').steer_rate_budget is None
    with pytest.raises(ValueError):
        make_icm_controller(cfg, 'per_wheel')          # not an ICM controller


def test_the_budget_slows_the_potential_field():
    s = sc.builtin(CFG)
    events, switches, targets = sc.sim_inputs(s)
    free = figures(simulate(CFG.replace(steer_rate_budget=0.0), events, s.duration, 'pf'),
                   switches, targets)
    held = figures(simulate(CFG.replace(steer_rate_budget=2.0), events, s.duration, 'pf'),
                   switches, targets)
    assert free['max_steer_rate'] > 4.0            # the PF on its own steers up to ~5 rad/s
    assert held['max_steer_rate'] <= 2.0 * 1.1
    assert held['limit_violations'] == 0 and held['guarded'] == 0


def small_log():
    """Return a short closed-loop run of the PF."""
    return simulate(CFG.replace(controller='pf'),
                    hold_schedule([((0.2, 0.1, 0.4), 1.0), ((0.0, 0.0, 0.0), 0.4)]))


def test_fighting_comes_from_the_plants_wheel_velocities():
    log = small_log()
    assert np.allclose(fighting(log), log.residual, atol=1e-12)  # the plant's own fit
    # one wheel turned away by 0.3 rad while all roll at the same rate: a slip appears
    steer = np.zeros_like(log.plant_steer)
    steer[:, 0] = 0.3
    rolled = dataclasses.replace(log, plant_steer=steer,
                                 plant_steer_rate=np.zeros_like(steer),
                                 plant_drive_rate=np.full_like(steer, 2.0))
    assert fighting(rolled).min() > 0.01
    straight = dataclasses.replace(rolled, plant_steer=np.zeros_like(steer))
    assert np.allclose(fighting(straight), 0.0, atol=1e-12)


def test_steer_jerk_rms_and_guarded_on_known_signals():
    log = small_log()
    t = log.plant_t
    ramp = dataclasses.replace(log, plant_steer_rate=np.outer(3.0 * t, np.ones(4)))
    assert steer_jerk_rms(ramp) == pytest.approx(3.0)
    square = np.outer(np.where(np.arange(len(t)) % 2 == 0, 0.0, 0.1), np.ones(4))
    dt = float(t[1] - t[0])
    assert steer_jerk_rms(dataclasses.replace(log, plant_steer_rate=square)) == \
        pytest.approx(0.1 / dt)
    flags = np.zeros(len(log.t), bool)
    flags[[3, 5, 8]] = True
    assert guarded(dataclasses.replace(log, guarded=flags)) == 3
    assert guarded(dataclasses.replace(log, guarded=None)) == 0
    assert figures(log)['guarded'] == 0


def test_the_route_plans_at_the_budget_where_that_is_lower():
    from cob_mpc_base.icm.route.follower import ROUTE_STEER_RATE
    assert make_icm_controller(CFG, 'mpc_route').steer_rate == ROUTE_STEER_RATE
    low = CFG.replace(steer_rate_budget=0.5 * ROUTE_STEER_RATE)
    route = make_icm_controller(low, 'mpc_route')
    assert route.steer_rate == 0.5 * ROUTE_STEER_RATE
    assert route.planner.kappa == pytest.approx(0.5 * ROUTE_STEER_RATE / route.speed)
    off = CFG.replace(steer_rate_budget=0.0)
    assert make_icm_controller(off, 'mpc_route').steer_rate == ROUTE_STEER_RATE


@pytest.mark.parametrize('budget, limit', [
    (STEER_RATE_BUDGET, min(STEER_RATE_BUDGET, ROUTE_STEER_LIMIT)),
    (0.5 * ROUTE_STEER_LIMIT, 0.5 * ROUTE_STEER_LIMIT),       # the budget below the limit
    (ROUTE_STEER_LIMIT + 1.0, ROUTE_STEER_LIMIT),
    (0.0, None),                                               # off stays off
])
def test_the_route_is_held_to_its_own_limit_within_the_budget(budget, limit):
    cfg = CFG.replace(steer_rate_budget=budget)
    route = make_icm_controller(cfg, 'mpc_route')
    assert route.steer_rate_budget == limit
    if limit is not None:
        assert registry.route_steer_limit(cfg) == limit
        # below the rate it plans at, or the budget itself where that is lower
        assert limit <= registry.route_steer_rate(cfg)


def test_the_routes_limit_holds_where_its_peaks_came_from_a_singular_point():
    # a noisy held target near a singular point: without the limit the route's wheels
    # steered at 3.57 rad/s there (the ICM moving fast close to the point), at the budget
    run = cm.make_kind('noisy', 3, CFG)
    events, _, _ = run.sim_inputs()
    log = simulate(CFG, events, duration=run.duration, controller='mpc_route')
    peak = float(np.abs(log.steer_rate).max())
    assert ROUTE_STEER_LIMIT < 0.9 * CFG.steer_rate_budget       # the test means something
    assert peak <= 1.01 * ROUTE_STEER_LIMIT, peak
    assert figures(log)['limit_violations'] == 0
