"""
mock_plant as each kind of driver, over DDS: commands from a plain rclpy client.

- ``velocity``: a JointState with NaN (or any) positions and eight rates; the rates are
  realised (steer rates plus ``steer_rate_bias``), the positions are ignored.
- ``forward_controllers``: two Float64MultiArray topics; steer values as rates (with the
  bias) or as positions (tracked, interpolated between setpoints), drive values as rates;
  malformed arrays are dropped with a warning and the last good command is held.
- a bad ``command_interface`` stops the start with a clear message.

Oracles: a rate within the acceleration limits is realised exactly (the plant is
kinematic), so ``joint_states`` velocities equal the command (plus bias) and the angles
move by rate x time; a held position target is reached.
"""

import math
import subprocess
import time

import numpy as np
import pytest
from ros_helpers import (executable, joint_arrays, pause, RosTest, START_TIMEOUT, wait_until)
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

STEER = tuple(w + '_caster_rotation_joint' for w in ('fl', 'bl', 'br', 'fr'))
DRIVE = tuple(w + '_caster_r_wheel_joint' for w in ('fl', 'bl', 'br', 'fr'))
BIAS = [0.05, -0.05, 0.05, -0.05]


@pytest.fixture
def ros(tmp_path):
    with RosTest(tmp_path) as r:
        yield r


def joint_command(positions, velocities) -> JointState:
    """Build a joint_command JointState of the 8 joints."""
    m = JointState()
    m.name = list(STEER + DRIVE)
    m.position = [float(v) for v in positions]
    m.velocity = [float(v) for v in velocities]
    return m


def array(values) -> Float64MultiArray:
    """Build a Float64MultiArray."""
    m = Float64MultiArray()
    m.data = [float(v) for v in values]
    return m


def settled_rates(rec, since, until=math.inf, least=20):
    """
    Return (t, steer, rates) of the joint_states sent in [since, until] (monotonic s).

    Selected by their stamps (``Recording.sent``, which waits for what was sent until
    ``until``): a test process the machine holds up receives them late.
    """
    t, pos, vel = joint_arrays(rec.sent(since, until))
    assert len(t) >= least, f'only {len(t)} joint_states'
    return t, pos[:, :4], vel


def slope(t, y):
    """Least-squares slope of each column of y over t."""
    a = np.c_[t - t.mean(), np.ones_like(t)]
    return np.linalg.lstsq(a, y, rcond=None)[0][0]


@pytest.mark.timeout(60)
def test_velocity_interface_realises_rates_and_ignores_positions(ros):
    ros.plant(command_interface='velocity', initial_steer=[0.3, -0.3, 0.2, 0.0],
              steer_rate_bias=BIAS)
    js = ros.record('joint_states', JointState)
    ros.wait_flowing(js)
    # before any command the velocity loops drift by their bias
    ros.wait_for_messages(js, 25)
    _, _, vel = settled_rates(js, 0.0)
    np.testing.assert_allclose(vel[-1, :4], BIAS, atol=1e-9)
    pub = ros.publisher('joint_command', JointState)
    ros.wait_for_subscriber(pub)
    steer_rates, drive_rates = [0.4, -0.4, 0.0, 0.8], [2.0, -2.0, 1.0, 0.0]
    nan_cmd = joint_command([math.nan] * 8, steer_rates + drive_rates)
    far_cmd = joint_command([3.0, 3.0, -3.0, 3.0] + [math.nan] * 4, steer_rates + drive_rates)
    ros.stream(pub, nan_cmd, 0.6)
    start = ros.stream(pub, far_cmd, 1.0)      # finite positions far off: still ignored
    t, steer, vel = settled_rates(js, start - 0.7, start)
    want = np.r_[np.array(steer_rates) + BIAS, drive_rates]
    np.testing.assert_allclose(vel, np.broadcast_to(want, vel.shape), atol=1e-9)
    np.testing.assert_allclose(slope(t, steer), want[:4], atol=0.02)


@pytest.mark.timeout(60)
def test_velocity_interface_drops_nonfinite_rates(ros):
    proc = ros.plant(command_interface='velocity')
    js = ros.record('joint_states', JointState)
    pub = ros.publisher('joint_command', JointState)
    ros.wait_flowing(js)
    ros.wait_for_subscriber(pub)
    good = joint_command([math.nan] * 8, [0.5, 0.5, 0.5, 0.5, 1.0, 1.0, 1.0, 1.0])
    bad = joint_command([math.nan] * 8, [math.nan, 0.5, 0.5, 0.5, 1.0, 1.0, 1.0, 50.0])
    ros.stream(pub, good, 0.5)
    last = ros.stream(pub, bad, 0.5)
    _, _, vel = settled_rates(js, last - 0.4, last)
    np.testing.assert_allclose(vel, np.broadcast_to([0.5] * 4 + [1.0] * 4, vel.shape),
                               atol=1e-9)
    wait_until(lambda: 'ignoring malformed joint_command' in proc.output(), 5.0, 'warning')


@pytest.mark.timeout(60)
def test_forward_controllers_with_steer_velocity_and_bias(ros):
    ros.plant(command_interface='forward_controllers', steer_interface='velocity',
              steer_rate_bias=BIAS)
    js = ros.record('joint_states', JointState)
    steer = ros.publisher('steer_controller/commands', Float64MultiArray)
    drive = ros.publisher('drive_controller/commands', Float64MultiArray)
    ros.wait_flowing(js)
    ros.wait_for_subscriber(steer)
    ros.wait_for_subscriber(drive)
    steer_rates, drive_rates = [-0.3, 0.3, 0.6, 0.0], [1.5, 1.5, -1.5, 3.0]
    steer.publish(array(steer_rates))
    last = ros.stream(drive, array(drive_rates), 1.0)   # the steer command is kept
    t, pos, vel = settled_rates(js, last - 0.6, last)
    want = np.r_[np.array(steer_rates) + BIAS, drive_rates]
    np.testing.assert_allclose(vel, np.broadcast_to(want, vel.shape), atol=1e-9)
    np.testing.assert_allclose(slope(t, pos), want[:4], atol=0.02)


@pytest.mark.timeout(60)
def test_forward_controllers_with_steer_positions(ros):
    proc = ros.plant(command_interface='forward_controllers', steer_interface='position',
                     steer_command_topic='base/steer', drive_command_topic='base/drive',
                     steer_rate_bias=BIAS)           # position loops: the bias does not apply
    js = ros.record('joint_states', JointState)
    steer = ros.publisher('base/steer', Float64MultiArray)
    drive = ros.publisher('base/drive', Float64MultiArray)
    ros.wait_flowing(js)
    ros.wait_for_subscriber(steer)
    ros.wait_for_subscriber(drive)
    target = [0.4, -0.4, 0.2, 1.0]
    drive.publish(array([2.0, 2.0, 2.0, 2.0]))
    last = ros.stream(steer, array(target), 1.2)       # a step: the P loop at 10/s settles
    _, pos, vel = settled_rates(js, last - 0.15, last, least=8)
    np.testing.assert_allclose(pos, np.broadcast_to(target, pos.shape), atol=2e-3)
    np.testing.assert_allclose(vel[:, 4:], 2.0, atol=1e-9)
    # a ramp: the setpoints' differences are the feed-forward, the angle lags by about the
    # transport delay and a setpoint period, not by rate / gain (0.1 s) as without it
    rate, t0, s0 = 1.0, None, np.array(target)
    sent = []

    def ramp():
        nonlocal t0
        now = time.monotonic()
        t0 = now if t0 is None else t0
        sent.append(now)
        return array(s0 + rate * (now - t0))
    last = ros.stream(steer, ramp, 1.5)
    recv = np.array([tr for tr, _ in list(js) if last - 0.8 <= tr <= last])
    _, pos, vel = joint_arrays(js.msgs(last - 0.8, last))
    lag = (s0[0] + rate * (recv - t0) - pos[:, 0]) / rate
    assert 0.0 < np.median(lag) < 0.07, np.median(lag)
    assert abs(slope(recv, pos[:, 0]) - rate) < 0.05, (np.median(lag), vel[:, 0])
    # malformed arrays: dropped with a warning, the last good command held
    bad = ros.stream(steer, array([0.0, 0.0, 0.0]), 0.3)
    drive.publish(array([math.nan] * 4))
    wait_until(lambda: 'ignoring malformed steer command' in proc.output(), 5.0, 'warning')
    wait_until(lambda: 'ignoring malformed drive command' in proc.output(), 5.0, 'warning')
    _, _, vel = joint_arrays(js.msgs(bad - 0.2, bad))
    np.testing.assert_allclose(vel[:, 4:], 2.0, atol=1e-9)
    pause(0.3)
    _, pos, _ = joint_arrays(js.msgs(bad))
    np.testing.assert_allclose(pos[-1, 0], s0[0] + rate * (sent[-1] - t0), atol=0.02)


@pytest.mark.timeout(60)
def test_bad_command_interface_is_refused(ros):
    for param, value in (('command_interface', 'effort'), ('steer_interface', 'torque'),
                         ('steer_rate_bias', '[0.1, 0.2]')):
        done = subprocess.run([executable('mock_plant'), '--ros-args', '-p',
                               f'{param}:={value}'], capture_output=True, text=True,
                              timeout=START_TIMEOUT, env=ros.env)
        assert done.returncode == 2, done
        assert param in done.stderr and 'Traceback' not in done.stderr, done.stderr
