"""
mpc_controller + mock_plant over DDS: tracking, command timeout, bad and huge commands.

Oracles: the commanded twist itself (the plant's true motion must reach it), the actuator
limits of doc/design.md section 14 (every joint_command within rate limits and rate changes within
acceleration x period), and the geometry of a stop (steering held where it was).
"""

import math
import time

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from ros_helpers import (check_joint_commands, D_MAX, DRIVE_ACC, DRIVE_RATE, joint_arrays,
                         odom_arrays, passes, pause, RosTest, TEST_CONTROLLER, twist,
                         wait_until)
from sensor_msgs.msg import JointState

W = np.array([1.0, 1.0, D_MAX])      # (vx, vy, w) weights: commensurable in m/s
STOP_WITHIN = 2.5      # [s] after the timeout: drives below 0.05 rad/s
# The tests that are not about the timeouts give the command and the feedback more time to
# age out: a loaded machine stalls the test's own publisher or the plant now and then (seen
# up to 0.2 s, beyond both default timeouts), and a stop for want of a command or of
# feedback is not what they check.
PATIENT = 0.6          # [s] cmd_vel_timeout and joint_state_timeout of those tests
SEGMENT_EXTRA = 3.0    # [s] a command segment may take longer on a loaded machine


@pytest.fixture
def ros(tmp_path):
    with RosTest(tmp_path) as r:
        yield r


def start_pair(ros, plant=None, **ctrl):
    """Plant and controller running, joint_command flowing; returns the recordings."""
    rec = {'jc': ros.record('joint_command', JointState),
           'gt': ros.record('ground_truth/odom', Odometry),
           'odom': ros.record('odom', Odometry),
           'js': ros.record('joint_states', JointState)}
    ros.plant(**(plant or {}))
    ros.controller(**{'controller': TEST_CONTROLLER, **ctrl})
    pub = ros.publisher('cmd_vel', Twist)
    ros.wait_for_subscriber(pub)
    ros.wait_flowing(*rec.values())      # every recording matched before the test starts
    return pub, rec


def gt_twist_between(rec, t0, t1):
    """Mean true body twist received in [t0, t1]."""
    _, _, tw = odom_arrays(rec['gt'].sent(t0, t1))
    t = rec['gt'].times()
    assert len(tw) > 10, f'{len(tw)} ground truth messages in [{t0}, {t1}] of {len(t)} ' \
        f'[{t[0] if len(t) else None}, {t[-1] if len(t) else None}]'
    return tw.mean(axis=0)


@pytest.mark.timeout(60)
def test_follows_cmd_vel_sequence(ros):
    pub, rec = start_pair(ros, cmd_vel_timeout=PATIENT, joint_state_timeout=PATIENT)
    segments = [(0.3, 0.0, 0.0), (0.0, 0.2, 0.0), (0.2, 0.05, 0.15), (0.0, 0.0, -0.6),
                (0.0, 0.0, 0.0)]
    t_start = rec['jc'][-1][0]
    for v in segments:
        # until the base has the command (it gets there in about 1.5 s): 2.5 s, longer only
        # where a loaded machine held a process up in the change: what is judged is that
        # the base follows each command, not how fast (the route figures in bench/ are
        # about that). A moving command's stream ends once the base has it; the zero
        # command is held its 2.5 s (the drives are then at rest to the last bit).

        def follows(t_end):
            achieved = gt_twist_between(rec, t_end - 0.5, t_end)
            err = np.linalg.norm((achieved - np.array(v)) * W)
            assert err < 0.02, f'command {v}: achieved {achieved} (err {err:.3f} m/s)'
        if any(v):
            t_end = ros.stream(pub, twist(*v), 2.5 + SEGMENT_EXTRA,
                               until=lambda t: passes(follows, t))
        else:
            t_end, t_limit = ros.stream(pub, twist(*v), 2.5), time.monotonic() + SEGMENT_EXTRA
            while not passes(follows, t_end) and time.monotonic() <= t_limit:
                t_end = ros.stream(pub, twist(*v), 0.25)
        follows(t_end)
    pause(0.3)
    _, steer, rates = check_joint_commands(rec['jc'].msgs(t_start))
    assert np.abs(rates).max() > 1.0          # it did move
    assert np.abs(rates[-5:]).max() < 1e-6    # and is at rest after the zero command
    # odometry from the measured joints agrees with the true motion
    t_od, pose_od, tw_od = odom_arrays(rec['odom'].msgs(t_start))
    t_gt, pose_gt, tw_gt = odom_arrays(rec['gt'].msgs(t_start))
    gt_at = np.stack([np.interp(t_od, t_gt, tw_gt[:, k]) for k in range(3)], axis=1)
    assert np.sqrt(np.mean(np.sum(((tw_od - gt_at) * W) ** 2, axis=1))) < 0.02
    travelled = np.hypot(*(pose_gt[-1, :2] - pose_gt[0, :2]))
    assert travelled > 0.5
    drift = np.hypot(*((pose_od[-1, :2] - pose_od[0, :2]) - (pose_gt[-1, :2] - pose_gt[0, :2])))
    assert drift < 0.03 * travelled + 0.01, (drift, travelled)
    m = rec['odom'][-1][1]
    assert (m.header.frame_id, m.child_frame_id) == ('odom', 'base_link')
    assert all(m.pose.covariance[7 * i] > 0 for i in range(6))
    assert all(m.twist.covariance[7 * i] > 0 for i in range(6))


@pytest.mark.timeout(40)
def test_cmd_vel_timeout_stops_within_limits_steering_held(ros):
    timeout = 0.2
    pub, rec = start_pair(ros)
    cmd = (0.25, 0.12, 0.3)                 # every wheel steered away from 0
    t_stop = ros.stream(pub, twist(*cmd), 2.5)
    pause(2.0)
    _, steer, rates = check_joint_commands(rec['jc'].msgs(t_stop - 1.0))
    t = rec['jc'].times()
    t = t[t >= t_stop - 1.0]
    drive = np.abs(rates[:, 4:]).max(axis=1)
    cruise = drive[t < t_stop].mean()
    assert cruise > 2.0
    # still moving until the timeout (minus the message latency), stopped soon after it
    assert drive[(t > t_stop) & (t < t_stop + timeout - 0.05)].min() > 0.9 * cruise
    # decelerating from the timeout on, never faster than the limit allows (checked above)
    after = t > t_stop + timeout + 0.05
    assert np.all(np.diff(drive[after]) <= 1e-9), 'the drives speed up again'
    stop_time = t[drive > 0.05].max() - t_stop
    assert timeout + 0.9 * cruise / DRIVE_ACC < stop_time < timeout + STOP_WITHIN, stop_time
    assert drive[-1] < 1e-6
    # steering held where it was, not snapped back
    before = steer[t < t_stop][-1]
    assert np.abs(before).min() > 0.1
    assert np.abs(steer[-1] - before).max() < 0.05, (before, steer[-1])
    _, pos, _ = joint_arrays(rec['js'].msgs(t_stop + 1.5))
    assert np.abs(pos[-1, :4] - before).max() < 0.05


@pytest.mark.timeout(40)
def test_nonfinite_commands_are_ignored(ros):
    pub, rec = start_pair(ros, cmd_vel_timeout=PATIENT, joint_state_timeout=PATIENT)
    bad = [twist(math.nan, 0, 0), twist(0, math.inf, 0), twist(0, 0, -math.inf),
           twist(math.nan, math.nan, math.nan)]
    k = [0]

    def next_bad():
        k[0] += 1
        return bad[k[0] % len(bad)]
    t0 = rec['jc'][-1][0]
    t1 = ros.stream(pub, next_bad, 1.0)            # from rest: nothing moves
    _, steer, rates = check_joint_commands(rec['jc'].msgs(t0, t1 + 0.1))
    assert np.all(rates == 0.0) and np.all(steer == steer[0])
    t2 = ros.stream(pub, twist(0.2, 0.0, 0.0), 1.5)
    t3 = ros.stream(pub, next_bad, 3.5)            # the good one ages out: stops
    _, _, rates = check_joint_commands(rec['jc'].msgs(t0, t3))
    t = rec['jc'].times()
    t = t[(t >= t0) & (t <= t3)]
    assert np.abs(rates[(t > t2 - 0.3) & (t < t2), 4:]).min() > 2.0
    assert np.abs(rates[t > t2 + PATIENT + STOP_WITHIN]).max() < 0.05
    assert 'non-finite cmd_vel' in ros.procs[1].output()


@pytest.mark.timeout(40)
def test_command_beyond_limits_is_scaled_keeping_direction(ros):
    pub, rec = start_pair(ros)
    cmd = np.array([30.0, 10.0, 20.0])
    t0 = rec['jc'][-1][0]
    t1 = ros.stream(pub, twist(*cmd), 3.0)
    check_joint_commands(rec['jc'].msgs(t0, t1 + 0.1))
    achieved = gt_twist_between(rec, t1 - 0.5, t1)
    w_cmd, w_got = cmd * W, achieved * W
    cos = w_cmd @ w_got / (np.linalg.norm(w_cmd) * np.linalg.norm(w_got))
    assert cos > 0.999, (achieved, cos)
    _, _, rates = joint_arrays(rec['jc'].msgs(t1 - 0.5, t1))
    assert np.abs(rates[:, 4:]).max() > 0.7 * DRIVE_RATE   # scaled to what it can, not zeroed
    wait_until(lambda: 'beyond the limits' in ros.procs[1].output(), 5.0, 'a warning')
