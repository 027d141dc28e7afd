"""
The plant as each kind of driver: velocity mode (positions ignored, a steer rate bias).

Closed forms: a rate within the acceleration limit is reached in one step, so the angle
grows by the trapezoid rule; a bias adds its rate; a ``joint_state`` plant ignores the bias.
A position controller's setpoints, interpolated: the line between them, then held.
"""

import math

from cob_mpc_base.config import default_config
from cob_mpc_base.model.plant import MAX_SETPOINT_PERIOD, Plant, PositionSetpoints
import numpy as np
import pytest

CFG = default_config()
G, LIM = CFG.geometry, CFG.limits
DT = 0.01
BIAS = [0.05, -0.05, 0.05, -0.05]


def test_unknown_interface_is_refused():
    with pytest.raises(ValueError, match='command_interface'):
        Plant(G, LIM, command_interface='position')
    with pytest.raises(ValueError):
        Plant(G, LIM, command_interface='velocity', steer_rate_bias=[0.1, 0.2])


def test_velocity_plant_integrates_the_rates_and_ignores_positions():
    s0 = np.array([0.3, -0.2, 0.1, 0.0])
    rates = np.array([0.5, -0.5, 1.0, 0.0])       # below steer_acc * DT = 1.2 rad/s per step
    plant = Plant(G, LIM, dt=DT, delay=0.0, steer=s0, command_interface='velocity')
    plant.command(s0 + 3.0, rates, np.zeros(4))   # positions far off: ignored
    for _ in range(20):
        st = plant.step()
    # first step ramps 0 -> rate (trapezoid: half), then 19 full steps
    np.testing.assert_allclose(st.steer, s0 + rates * DT * 19.5, atol=1e-12)
    np.testing.assert_allclose(st.steer_rate, rates, atol=1e-12)
    # the same command to a joint_state plant pulls towards the positions
    js = Plant(G, LIM, dt=DT, delay=0.0, steer=s0)
    js.command(s0 + 3.0, rates, np.zeros(4))
    for _ in range(20):
        js.step()
    assert np.all(np.abs(js.steer - st.steer) > 0.5)


def test_velocity_plant_with_bias_drifts_from_the_start():
    s0 = np.array([0.1, 0.2, 0.3, 0.4])
    plant = Plant(G, LIM, dt=DT, steer=s0, command_interface='velocity', steer_rate_bias=BIAS)
    for _ in range(50):
        st = plant.step()
    np.testing.assert_allclose(st.steer, s0 + np.array(BIAS) * DT * 49.5, atol=1e-12)
    plant.command(np.zeros(4), [0.2, 0.2, 0.2, 0.2], np.zeros(4))
    for _ in range(10):
        st = plant.step()
    np.testing.assert_allclose(st.steer_rate, 0.2 + np.array(BIAS), atol=1e-12)
    np.testing.assert_allclose(plant.steer_rate_bias, BIAS)


def test_a_bias_alone_leaves_the_drive_at_rest():
    """A velocity plant's drive starts at rate 0: it rolls only with the steer coupling."""
    plant = Plant(G, LIM, dt=DT, command_interface='velocity', steer_rate_bias=BIAS)
    for _ in range(5):
        st = plant.step()
        assert np.all(st.drive_rate == 0.0)
    np.testing.assert_allclose(st.steer_rate, BIAS, atol=1e-12)


@pytest.mark.parametrize('interface', ['joint_state', 'velocity'])
def test_the_drive_interpolates_alike_in_either_interface(interface):
    """
    The drive rate's rolling part moves to the new setpoint's over the period (two steps).

    Setpoints every 2 steps (the first one at once): rolling parts 0.1, 0.2, 0.1 rad/s,
    the middle one with a steer rate of 0.5 rad/s, whose coupling share (f x 0.5) the drive
    rate carries at once. The step halfway through a period is the mean of the rolling
    parts; a bias (velocity) changes nothing of it.
    """
    f = G.f
    plant = Plant(G, LIM, dt=DT, delay=0.0, command_interface=interface, steer_rate_bias=BIAS)
    drive = []
    for sr, roll in ((0.0, 0.1), (0.5, 0.2), (0.0, 0.1)):
        st = plant.state().steer
        plant.command(st + sr * 2 * DT, np.full(4, sr), np.full(4, roll + f * sr))
        for _ in range(2):
            drive.append(plant.step().drive_rate)
    want = [0.1, 0.1, 0.15 + f * 0.5, 0.2 + f * 0.5, 0.15, 0.1]
    np.testing.assert_allclose(np.array(drive), np.array(want)[:, None] * np.ones(4),
                               atol=1e-12)


def test_joint_state_plant_ignores_the_bias():
    rng = np.random.default_rng(3)
    a = Plant(G, LIM, dt=DT)
    b = Plant(G, LIM, dt=DT, command_interface='joint_state', steer_rate_bias=BIAS)
    for _ in range(30):
        cmd = rng.uniform(-2, 2, (3, 4))
        assert a.command(*cmd) and b.command(*cmd)
        for _ in range(3):
            sa, sb = a.step(), b.step()
            assert np.array_equal(sa.steer, sb.steer) and np.array_equal(sa.pose, sb.pose)


def test_open_loop_drifts_and_an_angle_feedback_holds_the_error():
    """With a bias, rates alone let the angles drift; rate + k x error keeps them near."""
    k, planned_rate = 10.0, 0.3
    open_loop = Plant(G, LIM, dt=DT, delay=0.0, command_interface='velocity',
                      steer_rate_bias=BIAS)
    closed = Plant(G, LIM, dt=DT, delay=0.0, command_interface='velocity',
                   steer_rate_bias=BIAS)
    worst_closed = 0.0
    for i in range(300):                               # 3 s
        planned = planned_rate * i * DT
        open_loop.command(np.full(4, np.nan), np.full(4, planned_rate), np.zeros(4))
        err = planned - closed.steer
        closed.command(np.full(4, np.nan), planned_rate + k * err, np.zeros(4))
        open_loop.step()
        closed.step()
        if i > 50:
            worst_closed = max(worst_closed, np.abs(planned_rate * (i + 1) * DT
                                                    - closed.steer).max())
    planned = planned_rate * 300 * DT
    # open loop: the bias integrates (0.05 rad/s for 3 s)
    np.testing.assert_allclose(open_loop.steer - planned, np.array(BIAS) * 3.0, atol=0.01)
    # closed loop: the steady error of a P loop is bias / k (+ one step of the ramp)
    assert worst_closed < 0.05 / k + planned_rate * DT + 1e-6 < 0.02


def test_position_setpoints_interpolate_then_hold():
    sp = PositionSetpoints([0.0, 1.0, 3.1, -3.1])
    sp.take([0.02, 0.98, -3.1, 3.1], 0.0, 0.02)
    step = 2 * math.pi - 6.2                      # 3.1 -> -3.1 the short way: +0.083
    np.testing.assert_allclose(sp.at(0.01), [0.01, 0.99, 3.1 + step / 2, -3.1 - step / 2],
                               atol=1e-12)
    assert sp.at(0.02) == sp.at(0.5) == [0.02, 0.98, -3.1, 3.1]
    pos, rate = sp.command(0.0, 0.01)
    np.testing.assert_allclose(pos, sp.at(0.01), atol=1e-12)
    np.testing.assert_allclose(rate, [1.0, -1.0, step / 0.02, -step / 0.02], atol=1e-9)
    assert sp.command(0.02, 0.01) == ([0.02, 0.98, -3.1, 3.1], [0.0] * 4)
    # a new setpoint half way through: from where the interpolation stands
    sp = PositionSetpoints([0.0] * 4)
    sp.take([0.02] * 4, 0.0, 0.02)
    sp.take([0.05] * 4, 0.01, 0.02)                # from 0.01 at 2 rad/s
    np.testing.assert_allclose(sp.at(0.02), [0.03] * 4, atol=1e-12)
    np.testing.assert_allclose(sp.at(0.03), [0.05] * 4, atol=1e-12)
    # the first setpoint, or one after a long gap, is a step
    for interval in (math.inf, 0.0, MAX_SETPOINT_PERIOD * 1.01):
        sp = PositionSetpoints([0.0] * 4)
        sp.take([0.5] * 4, 1.0, interval)
        assert sp.command(1.0, 0.01) == ([0.5] * 4, [0.0] * 4)


def test_a_joint_state_plant_fed_by_position_setpoints_follows_a_ramp_and_stops():
    rate, period = 1.0, 0.02
    plant = Plant(G, LIM, dt=DT, delay=0.0)
    sp = PositionSetpoints(plant.steer)
    errors = []
    for k in range(150):                          # 1.5 s of setpoints at 50 Hz, then hold
        if k % 2 == 0 and k < 100:
            sp.take(np.full(4, rate * (k * DT + period)), plant.t, period)
        pos, r = sp.command(plant.t, DT)
        plant.command_lists(pos, r, [0.0] * 4)
        plant.advance()
        if 60 <= k < 100:                         # the wheel moves on the line between them
            errors.append(np.abs(plant.steer - rate * plant.t).max())
    # (once the start-up transient, 5 mrad decaying at the position gain 10/s, is over)
    assert max(errors) < 1e-4
    np.testing.assert_allclose(plant.steer, rate * (98 * DT + period), atol=1e-4)
    np.testing.assert_allclose(plant.steer_rate, 0.0, atol=1e-3)
