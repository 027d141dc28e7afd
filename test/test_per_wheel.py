"""
Test the per-wheel baseline (``per_wheel``) against closed-form answers.

A pure translation gives every wheel the same angle and speed; beta + pi is taken when it
is nearer (drive sign with it); a turn on the spot puts every wheel at right angles to its
axis; the clamps bind where the joint limits say; the coupling is compensated; bad input
gives a hold. The factory builds it wherever a controller name is taken.
"""

import math

from cob_mpc_base.config import CONTROLLERS, default_config
from cob_mpc_base.evaluation.metrics import figures
from cob_mpc_base.pipeline.controller import BaseController
from cob_mpc_base.pipeline.factory import make_pipeline, reconfigure
from cob_mpc_base.pipeline.per_wheel import ACC_MARGIN, PerWheelController, RATE_MARGIN
from cob_mpc_base.sim.closed_loop import hold_schedule, simulate
from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
import pytest

CFG = default_config().replace(controller='per_wheel')
G, LIM, DT = CFG.geometry, CFG.limits, CFG.period
R, F = G.radius, G.f


def run(ctrl, twist, periods):
    """Send ``twist`` for ``periods`` periods; return the outputs."""
    return [ctrl.update(twist) for _ in range(periods)]


def test_pure_translation_gives_every_wheel_the_same_angle_and_speed():
    ctrl = PerWheelController(CFG)
    vx, vy = 0.2, 0.1
    out = run(ctrl, (vx, vy, 0.0), 100)[-1]
    cmd = out.command
    assert np.allclose(cmd.steer, math.atan2(vy, vx), atol=1e-9)
    assert np.allclose(cmd.steer_rate, 0.0, atol=1e-9)
    assert np.allclose(cmd.drive_rate, math.hypot(vx, vy) / R, atol=1e-9)
    # the ICM state of the setpoints: a translation at phi = atan2(vy, vx)
    assert ctrl.x[0] == pytest.approx(math.atan2(vy, vx), abs=1e-9)
    assert ctrl.x[1] == pytest.approx(0.0, abs=1e-9)
    assert ctrl.rho == pytest.approx(math.hypot(vx, vy), abs=1e-9)
    assert not out.guarded


def test_backwards_keeps_the_angle_and_drives_backwards():
    ctrl = PerWheelController(CFG, [0.1] * 4)
    out = run(ctrl, (-0.2, 0.0, 0.0), 60)
    # beta = pi is 3.04 rad away, beta - pi = 0 is 0.1 rad away: the wheels turn to 0
    assert np.allclose(out[-1].command.steer, 0.0, atol=1e-9)
    assert np.allclose(out[-1].command.drive_rate, -0.2 / R, atol=1e-9)
    assert max(np.abs(o.command.steer).max() for o in out) <= 0.1 + 1e-12


def test_turn_on_the_spot_puts_each_wheel_at_right_angles_to_its_axis():
    ctrl = PerWheelController(CFG)
    w = 0.5
    cmd = run(ctrl, (0.0, 0.0, w), 150)[-1].command
    x, y = G.axes[:, 0], G.axes[:, 1]
    heading = np.arctan2(w * x, -w * y)              # velocity of the axis under w
    # beta or beta + pi: the heading mod pi
    assert np.allclose(np.mod(cmd.steer - heading + 0.5 * math.pi, math.pi),
                       0.5 * math.pi, atol=1e-9)
    sign = np.cos(cmd.steer - heading)               # +1 forwards, -1 backwards
    vc = sign * w * np.hypot(x, y) + w * G.offset
    assert np.allclose(cmd.drive_rate, vc / R, atol=1e-9)
    # from zero each wheel took the nearer of the two: never more than pi/2 away
    assert np.all(np.abs(cmd.steer) <= 0.5 * math.pi + 1e-9)


def test_a_quarter_turn_is_clamped_to_the_joint_limits():
    cfg = CFG.replace(max_steer_rate=4.0)
    ctrl = PerWheelController(cfg)
    outs = run(ctrl, (0.0, 0.2, 0.0), 80)
    sr = np.array([o.command.steer_rate for o in outs])
    acc = np.diff(np.vstack([np.zeros(G.n), sr]), axis=0) / DT
    # first period: the acceleration clamp binds on every wheel
    assert np.allclose(sr[0], ACC_MARGIN * LIM.steer_acc * DT)
    # then the rate clamp binds: exactly the rate limit, never more
    assert np.allclose(sr[1], RATE_MARGIN * 4.0)
    assert np.abs(sr).max() <= RATE_MARGIN * 4.0 + 1e-12
    assert np.abs(acc).max() <= ACC_MARGIN * LIM.steer_acc * (1 + 1e-9)
    assert outs[0].guarded and outs[10].guarded
    assert np.allclose(outs[-1].command.steer, 0.5 * math.pi, atol=1e-6)
    assert not outs[-1].guarded


def test_the_drive_rate_compensates_the_coupling():
    cfg = CFG.replace(max_drive_acc=1e4)      # no drive clamp: the formula shows
    ctrl = PerWheelController(cfg)
    out = ctrl.update((0.0, 0.1, 0.0))
    sr = out.command.steer_rate
    assert np.all(sr > 0)
    # the wheels point at 0 (heading pi/2 ahead): v_c along the target heading is 0.1
    assert np.allclose(out.command.drive_rate, 0.1 / R + F * sr)


def test_bad_input_gives_finite_setpoints_and_a_stop():
    ctrl = PerWheelController(CFG)
    run(ctrl, (0.3, 0.0, 0.0), 50)
    for tw in [(math.nan, 0.0, 0.0), (0.0, math.inf, 0.0), None]:
        out = ctrl.update(tw)
        assert all(np.isfinite(out.command.rates())) and np.isfinite(out.command.steer).all()
    outs = run(ctrl, None, 100)
    assert ctrl.at_rest and np.allclose(outs[-1].command.steer, 0.0)
    out = ctrl.update((1e9, 1e9, 1e9))          # scaled down to what the drives can do
    assert out.limited and np.isfinite(out.command.rates()).all()


def test_the_factory_builds_per_wheel_wherever_a_controller_is_named():
    assert 'per_wheel' in CONTROLLERS
    assert isinstance(make_pipeline(CFG), PerWheelController)
    assert isinstance(make_pipeline(CFG, name='pf'), BaseController)
    pw = make_pipeline(CFG.replace(controller='pf'), name='per_wheel')
    assert isinstance(pw, PerWheelController)
    assert reconfigure(pw, CFG) is pw
    bc = reconfigure(pw, CFG.replace(controller='pf'))
    assert isinstance(bc, BaseController)
    events = hold_schedule([((0.2, 0.0, 0.3), 1.0), ((0.0, 0.0, 0.0), 0.5)])
    log = simulate(default_config(), events, controller='per_wheel')
    fig = figures(log)
    assert fig['limit_violations'] == 0 and fig['nonfinite'] == 0
    assert log.guarded.any()                # the first periods clamp the acceleration


plain = st.floats(-1.2, 1.2)
twist = st.one_of(st.tuples(plain, plain, st.floats(-4.0, 4.0)),
                  st.tuples(*[st.floats(-1e6, 1e6)] * 3), st.just((0.0, 0.0, 0.0)),
                  st.just((math.nan, 0.1, 0.0)), st.none())


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(twist, st.integers(1, 40)), min_size=1, max_size=5),
       st.lists(st.floats(-math.pi, math.pi), min_size=4, max_size=4))
def test_random_commands_keep_every_joint_limit(seq, steer0):
    ctrl = PerWheelController(CFG, steer0)
    prev = ctrl.last.rates()
    for tw, n in seq:
        for _ in range(n):
            cmd = ctrl.update(tw).command
            rates = cmd.rates()
            assert np.isfinite(cmd.steer).all() and np.isfinite(rates).all()
            assert np.all(np.abs(rates) <= LIM.rate_vector(G.n) * (1 + 1e-9))
            assert np.all(np.abs(rates - prev) <= LIM.acc_vector(G.n) * DT * (1 + 1e-9))
            prev = rates
    # a NaN start is refused: the wheels start at 0 instead
    assert np.isfinite(PerWheelController(CFG, [math.nan] * 4).update((0.1, 0, 0))
                       .command.rates()).all()
