"""
The plant never exceeds its limits whatever it is sent; delay, coupling and base motion.

Odometry: the midpoint rule on a constant twist against its closed form (and the true arc).
"""

import math

from cob_mpc_base.config import default_config
from cob_mpc_base.model import kinematics as kin
from cob_mpc_base.model.odometry import integrate_pose, Odometry
from cob_mpc_base.model.plant import Plant
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

CFG = default_config()
G, LIM = CFG.geometry, CFG.limits
DT = 0.01
value = st.one_of(st.floats(-1e6, 1e6), st.just(math.nan), st.just(math.inf),
                  st.just(-math.inf), st.floats(-30.0, 30.0))
command = st.tuples(st.lists(value, min_size=4, max_size=4),
                    st.lists(value, min_size=4, max_size=4),
                    st.lists(value, min_size=4, max_size=4))
malformed = st.one_of(st.just([1.0, 2.0]), st.just('abc'), st.just(None),
                      st.just([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]))


def check_limits(prev, st_):
    assert np.all(np.isfinite(st_.steer)) and np.all(np.isfinite(st_.twist))
    assert np.all(np.abs(st_.steer_rate) <= LIM.steer_rate * (1 + 1e-12))
    assert np.all(np.abs(st_.drive_rate) <= LIM.drive_rate * (1 + 1e-12))
    assert np.all(np.abs(st_.steer_rate - prev.steer_rate) <= LIM.steer_acc * DT * (1 + 1e-9))
    assert np.all(np.abs(st_.drive_rate - prev.drive_rate) <= LIM.drive_acc * DT * (1 + 1e-9))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(command, st.integers(1, 30)), min_size=1, max_size=8),
       st.lists(malformed, max_size=3))
def test_the_plant_never_exceeds_its_limits(sequence, junk):
    plant = Plant(G, LIM, dt=DT)
    prev = plant.state()
    for (steer, sr, dr), steps in sequence:
        ok = plant.command(steer, sr, dr)
        assert ok == bool(np.all(np.isfinite(sr)) and np.all(np.isfinite(dr)))
        for j in junk:
            assert plant.command(j, j, j) is False
        for _ in range(steps):
            s = plant.step()
            check_limits(prev, s)
            prev = s


def test_commands_take_effect_after_the_transport_delay():
    plant = Plant(G, LIM, dt=DT, delay=0.03)
    plant.command(np.zeros(4), np.zeros(4), np.full(4, 5.0))
    rates = [plant.step().drive_rate[0] for _ in range(6)]
    # steps end at 0.01, 0.02, 0.03 ...: the command is active from t = 0.03 on
    assert rates[:3] == [0.0, 0.0, 0.0]
    assert rates[3] == pytest.approx(LIM.drive_acc * DT)
    assert rates[4] == pytest.approx(2 * LIM.drive_acc * DT)


def test_consistent_wheels_move_the_base_with_the_commanded_twist():
    tw = (0.2, -0.1, 0.4)
    cmd = kin.inverse_twist(G, *tw)
    plant = Plant(G, LIM, dt=DT, delay=0.0, steer=cmd.steer)
    for _ in range(200):
        plant.command(cmd.steer, cmd.steer_rate, cmd.drive_rate)
        s = plant.step()
    assert np.allclose(s.twist, tw, atol=1e-9)
    assert s.residual < 1e-9


def test_steering_on_the_spot_does_not_roll_the_base():
    # steer rate 1 rad/s with the drive turning by f per steer radian: contact speed 0
    plant = Plant(G, LIM, dt=DT, delay=0.0)
    f = -0.5 + 0.022 / 0.075
    for _ in range(100):
        plant.command(np.full(4, np.nan), np.ones(4), np.full(4, f))
        s = plant.step()
    assert np.allclose(s.steer_rate, 1.0)
    assert np.allclose(s.twist, 0.0, atol=1e-12)
    assert np.allclose(s.pose, 0.0, atol=1e-12)


def midpoint_closed_form(pose, twist, dt, n):
    """Return n midpoint steps of a constant twist in closed form (a regular polygon)."""
    x, y, yaw = pose
    vx, vy, w = twist
    a = w * dt
    if abs(a) < 1e-15:
        length, mid = n * dt, yaw
    else:
        length, mid = dt * math.sin(n * a / 2) / math.sin(a / 2), yaw + n * a / 2
    c, s = math.cos(mid), math.sin(mid)
    return np.array([x + length * (c * vx - s * vy), y + length * (s * vx + c * vy),
                     yaw + n * a])


@pytest.mark.parametrize('twist', [(0.3, 0.0, 0.0), (0.2, 0.1, 0.5), (0.0, 0.0, 1.0),
                                   (-0.1, 0.3, -0.8)])
def test_odometry_integrates_a_known_arc(twist):
    pose0, dt, n = (1.0, -2.0, 0.3), 0.02, 250
    pose = np.array(pose0)
    for _ in range(n):
        pose = integrate_pose(pose, twist, dt)
    assert np.allclose(pose, midpoint_closed_form(pose0, twist, dt, n), atol=1e-10)
    # the true arc: the heading is exact, the chord differs by (w dt)^2 / 24 at most
    vx, vy, w = twist
    T = n * dt
    if abs(w) > 0:
        ix, iy = math.sin(w * T) / w, (1 - math.cos(w * T)) / w
    else:
        ix, iy = T, 0.0
    c0, s0 = math.cos(pose0[2]), math.sin(pose0[2])
    dx = ix * vx - iy * vy
    dy = iy * vx + ix * vy
    exact = np.array([pose0[0] + c0 * dx - s0 * dy, pose0[1] + s0 * dx + c0 * dy,
                      pose0[2] + w * T])
    assert pose[2] == pytest.approx(exact[2], abs=1e-12)
    dist = math.hypot(vx, vy) * T
    assert np.hypot(*(pose[:2] - exact[:2])) <= dist * (w * dt) ** 2 / 24 + 1e-12


def test_odometry_from_measured_joints():
    tw = (0.25, 0.05, -0.6)
    cmd = kin.inverse_twist(G, *tw)
    odo = Odometry(G)
    for _ in range(50):
        pose, twist = odo.update(cmd.steer, cmd.steer_rate, cmd.drive_rate, 0.02)
    assert np.allclose(twist, tw, atol=1e-12) and odo.residual < 1e-12
    assert np.allclose(pose, midpoint_closed_form((0, 0, 0), tw, 0.02, 50), atol=1e-10)
    # non-finite measurements leave pose and twist as they were
    odo.update(np.full(4, np.nan), cmd.steer_rate, cmd.drive_rate, 0.02)
    assert np.allclose(odo.pose, pose)
