"""
mpc_controller against bad command and feedback sources, each a separate process over DDS.

A second, conflicting cmd_vel publisher; a 2 kHz cmd_vel burst; a joint_states flood of
another driver's joints beside the good feedback; bytes on joint_states that are no
JointState; out-of-order and duplicate stamps in stamped mode. Oracles: the limits and the
joint_command convention (check_joint_commands), all wheels on one ICM in every setpoint,
the control loop's period (50 Hz, none missed beyond a loaded machine's hiccups), a CPU
share that stays bounded, nothing queued up (the command stops within cmd_vel_timeout of
the last message), and the commanded twist itself.
(Long versions, 30 s and more, are in bench/faults.py.)
"""

import re
import struct
import time

from cob_mpc_base.config import default_config
from cob_mpc_base.model.kinematics import forward
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from ros_helpers import (check_joint_commands, commanded_fighting, cpu_seconds, D_MAX,
                         fault_source, joint_arrays, JOINTS, odom_arrays, pause, RosTest,
                         stamp_s, TEST_CONTROLLER, wait_until)
from sensor_msgs.msg import JointState

G = default_config().geometry
W = np.array([1.0, 1.0, D_MAX])
BURST_S = 3.0
# joint_states of another driver: 50x the plant's rate, 100 messages per control period
# (in batches of 25 every 5 ms). A queue of 10 taken one callback at a time holds 2 ms of
# it: unless the node takes each good message within that, it is pushed out, and the
# controller stops the base for lost feedback. The controller takes its whole queue every
# period instead, and the queue holds 0.2 s of the flood.
FLOOD_HZ, FLOOD_BATCH = 5000, 25


@pytest.fixture
def ros(tmp_path):
    with RosTest(tmp_path) as r:
        yield r


def start(ros, measured=True, **ctrl):
    """Plant and controller, recordings flowing (``measured``: see ``RosTest.plant``)."""
    jc, gt = ros.record('joint_command', JointState), ros.record('ground_truth/odom', Odometry)
    ros.plant(measured=measured)
    proc = ros.controller(**{'controller': TEST_CONTROLLER, **ctrl})
    ros.wait_flowing(jc, gt)
    return proc, jc, gt


MAX_LOSS_S = 0.5        # [s] a loss of the good feedback the machine may cause: back within
MAX_LOSSES = 2          # this, and at most this many in one test's span


def feedback_losses(output, since=0):
    """
    Return the feedback losses the controller logged: [(lost at, back at or None)] [s].

    ``since``: the offset in ``output`` to start from. Times are the log lines' stamps.
    """
    losses = []
    for m in re.finditer(r'\[(\d+\.\d+)\] \[\w+\]: joint_states (lost|are back)',
                         output[since:]):
        t = float(m.group(1))
        if m.group(2) == 'lost':
            losses.append([t, None])
        elif losses and losses[-1][1] is None:
            losses[-1][1] = t
    return [tuple(x) for x in losses]


def assert_feedback_kept(ctrl, since):
    """
    Assert the good joint_states were kept beside a fault: never lost for long.

    A loaded machine may hold up the plant, or the controller's middleware threads, for a
    few tenths of a second (seen on a shared CI machine: 0.34 s): the controller then takes
    the feedback for lost, rightly, and has it back as soon as it flows. A fault that
    displaces or spoils the good feedback makes it lost for as long as the fault lasts, or
    again and again: what this assertion refuses.
    """
    losses = feedback_losses(ctrl.output(), since)
    assert len(losses) <= MAX_LOSSES, f'the feedback taken for lost {len(losses)} times'
    for lost, back in losses:
        when = 'never' if back is None else f'at {back:.3f}'
        assert back is not None and back - lost < MAX_LOSS_S, \
            f'the feedback lost at {lost:.3f} and back {when}'


def test_feedback_losses_are_read_from_the_log_and_judged():
    def line(t, text, level='WARN'):
        return f'[{level}] [{t:.9f}] [mpc_controller]: {text}\n'
    lost = line(100.0, 'joint_states lost (last valid one 0.303 s ago): stopping the base')
    back = line(100.04, 'joint_states are back', 'INFO')
    other = line(100.02, 'no valid joint_states for 0.303 s')
    assert feedback_losses(lost + other + back) == [(100.0, 100.04)]
    assert feedback_losses(lost + other) == [(100.0, None)]
    assert feedback_losses(lost + back, since=len(lost)) == []

    class Log:
        def __init__(self, text):
            self.text = text

        def output(self):
            return self.text
    assert_feedback_kept(Log(lost + back), 0)
    for bad in (lost, lost + line(100.6, 'joint_states are back', 'INFO'),
                (lost + back) * 3):
        with pytest.raises(AssertionError):
            assert_feedback_kept(Log(bad), 0)


def test_the_loop_check_excuses_missed_ticks_only_with_the_cpu_to_spare():
    class Rec:
        def __init__(self, stamps):
            self.m = []
            for ts in stamps:
                m = JointState()
                m.header.stamp.sec, m.header.stamp.nanosec = int(ts), int(round(ts % 1 * 1e9))
                self.m.append(m)

        def msgs(self, t0, t1):
            return self.m
    every = 1000.0 + 0.02 * np.arange(100)
    loop_ok(Rec(every), 0.0, 1.98, 0.9)
    gappy = np.r_[every[:40], every[60:]]             # 20 periods caught up in one tick
    loop_ok(Rec(gappy), 0.0, 1.98, 0.1)               # the machine held the node up
    with pytest.raises(AssertionError, match='on their own'):
        loop_ok(Rec(gappy), 0.0, 1.98, 0.6)           # the node busy: it did not keep up


def loop_ok(jc, t0, t1, share):
    """
    Assert the control loop kept its 50 Hz between t0 and t1 (receive times).

    Judged on the node's own stamps (the grid time of each tick), not on when the recording
    took the messages (the test process and DDS are held up on a loaded machine as well):
    every setpoint once and in order, the median period on time, and 90 % of the periods
    in the span ticked on their own (a stalled node's catch-up tick stands for the others).
    Fewer only where the machine held the node up: ``share``, the controller's CPU time
    over the span as a share of one core, is then below 35 % (it needs under 20 % here; a
    loop that could not keep up with its own work would use a whole core, and one callback
    per message used about half of one).
    """
    t = np.array([stamp_s(m) for m in jc.msgs(t0, t1)])
    per = np.diff(t)
    assert per.min() > 0.0, 'a setpoint stamped twice or out of order'
    assert abs(np.median(per) - 0.02) < 0.002, np.median(per)
    span = (t[-1] - t[0]) / 0.02
    assert len(per) >= 0.9 * span or share < 0.35, \
        f'{len(per)} ticks of {span:.0f} periods on their own, at {share:.0%} of a core'
    assert t[-1] - t[0] >= 0.9 * (t1 - t0), 'setpoints missing at the end of the span'


def mean_twist(gt, window=0.5):
    """Return the mean true body twist over the last ``window`` s of ground truth."""
    t = gt.times()
    _, _, tw = odom_arrays(gt.msgs(t[-1] - window))
    return tw.mean(axis=0)


def settle(gt, cmd, timeout=10.0, tol=0.03):
    """Wait until the base moves with ``cmd`` (mean true twist of 0.5 s within ``tol``)."""
    cmd = np.asarray(cmd, float)
    try:
        wait_until(lambda: np.linalg.norm((mean_twist(gt) - cmd) * W) < tol, timeout,
                   f'the base to move with {tuple(cmd)}')
    except AssertionError as e:
        raise AssertionError(f'{e}: it moves with {mean_twist(gt)}') from None


def commanded_twist(jc, n=25):
    """Return the mean twist of the last ``n`` joint_commands (rigid fit of the wheels)."""
    return commanded_twist_of(jc.msgs()[-n:])


def commanded_twist_of(msgs, n=25):
    """Return the mean twist of the last ``n`` of these joint_commands."""
    _, pos, vel = joint_arrays(msgs[-n:])
    return np.mean([forward(G, p[:4], v[:4], v[4:])[0] for p, v in zip(pos, vel)], axis=0)


def commanding(jc, cmd, timeout=30.0, tol=0.01):
    """
    Wait until the controller commands ``cmd`` (mean commanded twist of 0.5 s within ``tol``).

    What the controller commands, not what the plant does: how long the plant process, the
    recording and DDS take on a loaded machine is not what a burst test is about.
    """
    cmd = np.asarray(cmd, float)
    try:
        wait_until(lambda: np.linalg.norm((commanded_twist(jc) - cmd) * W) < tol, timeout,
                   f'the controller to command {tuple(cmd)}')
    except AssertionError as e:
        raise AssertionError(f'{e}: it commands {commanded_twist(jc)}') from None


def wait_moving(jc, timeout=10.0):
    """Wait until the drives are commanded to turn."""
    wait_until(lambda: np.abs(jc[-1][1].velocity[4:]).max() > 1.0, timeout, 'drive motion')


@pytest.mark.timeout(60)
def test_a_second_conflicting_cmd_vel_publisher(ros):
    ctrl, jc, gt = start(ros)
    src = fault_source(ros, 'twist', '--rate', 100, '--twist', 0.25, 0, 0,
                       '--alternate', 0, 0.25, 0)         # two sources, interleaved
    wait_moving(jc)
    t0, c0 = jc[-1][0], cpu_seconds(ctrl.pid)
    pause(BURST_S)
    t1, c1 = jc[-1][0], cpu_seconds(ctrl.pid)
    msgs = jc.msgs(t0, t1)
    check_joint_commands(msgs)
    assert commanded_fighting(msgs, ctrl.output()) < 1e-6, 'commands fight each other'
    loop_ok(jc, t0, t1, (c1 - c0) / (t1 - t0))
    ros.stop(src)
    _, _, tw = odom_arrays(gt.sent(t1 - 1.0, t1))
    assert np.linalg.norm(tw.mean(axis=0) * W) < 0.3      # no runaway, whatever it settles on
    assert ctrl.alive()


@pytest.mark.timeout(60)
def test_a_2khz_cmd_vel_burst_keeps_the_loop_and_queues_nothing(ros):
    ctrl, jc, gt = start(ros)
    cmd = (0.2, 0.0, 0.1)
    src = fault_source(ros, 'twist', '--rate', 2000, '--twist', *cmd)
    # the burst's command is taken: the controller commands it (the base's own tracking, a
    # matter of the plant process on a loaded machine, is the closed-loop tests' subject)
    commanding(jc, cmd)
    t0, c0 = jc[-1][0], cpu_seconds(ctrl.pid)
    pause(BURST_S)
    t1, c1 = jc[-1][0], cpu_seconds(ctrl.pid)
    ros.stop(src)
    t_last = time.time()                    # the system clock, as the controller's stamps
    msgs = jc.msgs(t0, t1)
    check_joint_commands(msgs)
    share = (c1 - c0) / (t1 - t0)
    loop_ok(jc, t0, t1, share)
    # ... and kept all along: the commanded wheels moved with it through the burst
    _, pos, vel = joint_arrays(msgs)
    tw = np.array([forward(G, p[:4], v[:4], v[4:])[0] for p, v in zip(pos, vel)])
    # (the median: a stalled plant, lost feedback for a moment, brakes the base on purpose)
    off = float(np.median(np.linalg.norm((tw - cmd) * W, axis=1)))
    assert off < 0.01, f'the commanded twist is {off:.3f} off the command of the burst'
    assert share < 0.9, f'the controller used {share:.0%} of a core during the burst'
    # nothing queued: the stop comes cmd_vel_timeout after the burst ends, not later
    wait_until(lambda: np.abs(jc[-1][1].velocity[4:]).max() < 0.05, 5.0, 'the stop')
    # (on the controller's stamps: the recording's receive times lag on a loaded machine)
    t_stop = max(stamp_s(m) for _, m in list(jc) if np.abs(m.velocity[4:]).max() >= 0.05)
    assert t_stop - t_last < 0.2 + 0.5, t_stop - t_last  # timeout + braking from 0.22 m/s


@pytest.mark.timeout(60)
def test_a_joint_states_flood_of_other_joints_beside_the_good_feedback(ros):
    # joint_state_timeout 0.3 s: on a loaded machine (a 5 kHz Python flood source beside a
    # busy core) the controller's middleware threads were seen not to run for 0.11 s while
    # the plant published every 17 ms; a queue the flood overflows (the plant's message
    # pushed out by the 25 of each batch) loses the feedback for far longer than that
    ctrl, jc, gt = start(ros, measured=False, joint_state_timeout=0.3)
    cmd = fault_source(ros, 'twist', '--rate', 50, '--twist', 0.2, 0.0, 0.0, name='cmd_vel')
    settle(gt, (0.2, 0.0, 0.0))
    since = len(ctrl.output())
    src = fault_source(ros, 'joint_states', '--rate', FLOOD_HZ, '--batch', FLOOD_BATCH)
    # (the controller ignores joint states of other joints without a word: another part
    # of the robot may share the topic; the controller is its only subscriber here)
    wait_until(lambda: 'matched' in src.output(), 15.0, 'the flood to reach the controller')
    t0, c0 = jc[-1][0], cpu_seconds(ctrl.pid)
    pause(BURST_S)
    t1, c1 = jc[-1][0], cpu_seconds(ctrl.pid)
    ros.stop(src)
    ros.stop(cmd)
    msgs = jc.msgs(t0, t1)
    check_joint_commands(msgs)
    loop_ok(jc, t0, t1, (c1 - c0) / (t1 - t0))
    assert (c1 - c0) / (t1 - t0) < 0.9
    assert_feedback_kept(ctrl, since)       # the base kept following the command
    _, _, tw = odom_arrays(gt.sent(t1 - 0.5, t1))
    assert np.linalg.norm((tw.mean(axis=0) - (0.2, 0.0, 0.0)) * W) < 0.03


@pytest.mark.timeout(60)
def test_stamped_duplicates_are_harmless(ros):
    ctrl, jc, gt = start(ros, use_stamped_cmd_vel=True)
    fault_source(ros, 'stamped', '--rate', 50, '--twist', 0.2, 0.0, 0.0, '--duplicate')
    settle(gt, (0.2, 0.0, 0.0))
    t0 = jc[-1][0]
    pause(1.0)
    check_joint_commands(jc.msgs(t0))
    settle(gt, (0.2, 0.0, 0.0), timeout=0.0)       # and still does


@pytest.mark.timeout(60)
def test_stamped_out_of_order_messages_do_not_take_over(ros):
    """
    A message stamped older than the command already taken is out of date: not followed.

    The source sends every command twice: the current one, then one stamped 0.5 s earlier
    with another twist (a delayed message from the past). Followed, the older ones make
    the base switch between the two commands at 50 Hz (and, last in each pair, win).
    """
    ctrl, jc, gt = start(ros, use_stamped_cmd_vel=True)
    fault_source(ros, 'stamped', '--rate', 50, '--twist', 0.2, 0.0, 0.0,
                 '--stale', 0.0, -0.2, 0.0, '--stale-age', 0.5)
    wait_moving(jc)
    t0 = jc[-1][0]
    settle(gt, (0.2, 0.0, 0.0))
    check_joint_commands(jc.msgs(t0))


def broken_joint_states(k: int) -> bytes:
    """Return serialized bytes that name the base's joints but are no JointState (k-th)."""
    m = JointState()
    m.name = list(JOINTS)
    m.position, m.velocity = [0.5] * 8, [100.0] * 8
    good = bytearray(serialize_message(m))
    if k % 3 == 0:                      # truncated after the positions
        return bytes(good[:len(good) - 80])
    if k % 3 == 1:                      # a velocity length that points beyond the end
        i = len(good) - 4 - 8 * 8 - 4 - 8   # effort length, velocities, their length, pad
        i = good.rindex(struct.pack('<I', 8), 0, i + 8)
        good[i:i + 4] = struct.pack('<I', 1 << 28)
        return bytes(good)
    return b'\x00\x01\x00\x00' + JOINTS[k % 8].encode() * 3    # the names, nothing else


@pytest.mark.timeout(60)
def test_malformed_joint_states_bytes_are_dropped_beside_the_good_feedback(ros):
    """
    Bytes on joint_states that are no JointState: each dropped with a warning, never a crash.

    A broken publisher (here the test's own, publishing raw bytes that hold the base's joint
    names: truncated, with a length that lies, or garbage) beside the plant's good feedback:
    the base goes on following the command within the limits, and the node says why it
    drops the messages.
    """
    # joint_state_timeout 0.3 s: what is tested is the broken bytes, not a loaded
    # machine's delivery of the good ones (see the flood test and assert_feedback_kept)
    ctrl, jc, gt = start(ros, joint_state_timeout=0.3)
    cmd = fault_source(ros, 'twist', '--rate', 50, '--twist', 0.2, 0.0, 0.0, name='cmd_vel')
    settle(gt, (0.2, 0.0, 0.0))
    since = len(ctrl.output())
    pub = ros.publisher('joint_states', JointState)
    ros.wait_for_subscriber(pub, count=1)
    t0, k, c0 = jc[-1][0], iter(range(10 ** 6)), cpu_seconds(ctrl.pid)
    ros.stream(pub, lambda: broken_joint_states(next(k)), 2.0, rate=100.0)
    t1, c1 = jc[-1][0], cpu_seconds(ctrl.pid)
    msgs = jc.msgs(t0, t1)
    check_joint_commands(msgs)
    loop_ok(jc, t0, t1, (c1 - c0) / (t1 - t0))
    assert ctrl.alive()
    wait_until(lambda: 'dropping malformed joint_states: truncated' in ctrl.output(), 5.0,
               'the warning')
    assert_feedback_kept(ctrl, since)
    # the controller goes on commanding the motion (rigid fit of its last commands): at
    # once, or, after a loss or a timed-out command the machine caused (it held the plant
    # or the test's cmd_vel source up), once it has accelerated again
    held_up = feedback_losses(ctrl.output(), since) or \
        'cmd_vel timed out' in ctrl.output()[since:]
    if not held_up:
        assert np.linalg.norm((commanded_twist_of(msgs) - (0.2, 0.0, 0.0)) * W) < 0.03
    commanding(jc, (0.2, 0.0, 0.0), timeout=10.0, tol=0.03)
    ros.stop(cmd)
