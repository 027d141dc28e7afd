"""Closed-loop steering of the velocity output modes (no ROS)."""

import math

from cob_mpc_base.config import default_config
from cob_mpc_base.model import kinematics as kin
from cob_mpc_base.pipeline.steer_loop import (angle_error, close_steer_loop, planned_now,
                                              SteerLoopLimits)
import numpy as np
import pytest

CFG = default_config()
G = CFG.geometry
LIM = SteerLoopLimits(24.4, 12.267, 120.0, 25.0, 0.02)


def test_rate_is_planned_rate_plus_gain_times_error_and_coupling_follows():
    plan = np.array([0.3, -0.2, 0.1, 0.0])
    meas = plan - np.array([0.01, -0.02, 0.0, 0.03])
    sr_plan = np.array([0.5, 0.4, -0.3, 0.0])
    v_c = np.array([0.2, 0.21, 0.19, 0.2])
    dr_plan = kin.drive_rates(G, v_c, sr_plan)
    r = close_steer_loop(plan, sr_plan, dr_plan, meas, 10.0, G.f, LIM)
    assert r.error == pytest.approx([0.01, -0.02, 0.0, 0.03])
    assert r.steer_rate == pytest.approx(sr_plan + 10.0 * r.error)
    # the wheel rolls with the planned contact speed: coupling of the rate actually sent
    assert r.drive_rate == pytest.approx(kin.drive_rates(G, v_c, r.steer_rate))


def test_rate_and_acceleration_limits():
    plan, meas = np.array([2.0, -2.0, 0.0, 0.0]), np.zeros(4)
    r = close_steer_loop(plan, np.zeros(4), np.zeros(4), meas, 100.0, G.f, LIM)
    assert r.steer_rate == pytest.approx([24.4, -24.4, 0.0, 0.0])
    last = np.array([1.0, -1.0, 0.0, 0.0])
    r = close_steer_loop(plan, np.zeros(4), np.zeros(4), meas, 100.0, G.f, LIM, last,
                         np.zeros(4))
    assert r.steer_rate == pytest.approx([1.0 + 2.4, -1.0 - 2.4, 0.0, 0.0])
    assert np.abs(r.drive_rate).max() <= 25.0 * 0.02 + 1e-12
    big = close_steer_loop(np.zeros(4), np.zeros(4), np.full(4, 12.2), np.full(4, 1.0),
                           10.0, -1.0, LIM)
    assert np.abs(big.drive_rate).max() == pytest.approx(12.267)


def test_wrapping_only_without_joint_limits():
    assert angle_error([math.pi - 0.1], [-math.pi + 0.1], True) == pytest.approx([-0.2])
    assert angle_error([math.pi - 0.1], [-math.pi + 0.1], False) == pytest.approx(
        [2 * math.pi - 0.2])


def test_a_biased_velocity_loop_is_held_on_target():
    """A joint that turns `bias` faster than sent settles at bias / gain (closed form)."""
    gain, bias, dt, delay = 10.0, 0.05, 0.01, 3
    plan_rate = 0.8
    angle, sent, t = 0.0, [0.0] * delay, 0.0
    errors = []
    for k in range(400):                     # 4 s, the plan steering at 0.8 rad/s
        t = k * dt
        plan = plan_rate * t
        r = close_steer_loop([plan], [plan_rate], [0.0], [angle], gain, G.f,
                             SteerLoopLimits(24.4, 12.267, 120.0, 25.0, dt))
        sent.append(float(r.steer_rate[0]))
        angle += (sent.pop(0) + bias) * dt   # the driver integrates, with a delay
        errors.append(plan + plan_rate * dt - angle)
    assert abs(np.mean(errors[-100:]) + bias / gain) < 2e-3
    open_loop = bias * 4.0                    # what the same bias does without the loop
    assert open_loop > 10 * abs(np.mean(errors[-100:]))


@pytest.mark.parametrize('lead', [False, True])
def test_steady_steering_is_tracked_without_a_lead(lead):
    """A velocity driver steering at a constant planned rate ends on the plan, not ahead."""
    dt, rate, gain = 0.02, 1.5, 10.0
    theta = np.zeros(4)                          # the wheels' measured angles
    prev = None
    errors = []
    for k in range(1, 200):
        setpoint = np.full(4, rate * k * dt)      # where the plan is at the period's end
        sr = np.full(4, rate)
        ref = setpoint if lead else planned_now(prev, setpoint, sr, dt)
        now = planned_now(prev, setpoint, sr, dt)
        errors.append(float(np.abs(now - theta).max()))
        r = close_steer_loop(ref, sr, kin.drive_rates(G, np.full(4, 0.2), sr), theta, gain,
                             G.f, LIM, wrap_angles=False)
        theta = theta + dt * r.steer_rate          # the driver integrates the rate
        prev = setpoint
    if lead:        # the wheels settle one period ahead of the plan: rate * dt
        assert errors[-1] == pytest.approx(rate * dt, rel=1e-3)
    else:
        assert errors[-1] < 1e-6
