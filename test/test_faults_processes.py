"""
Processes that die, each a separate process over DDS.

mock_plant killed and restarted, the cmd_vel publisher killed, the controller killed
(SIGKILL) and restarted while the plant runs.

Oracles: the timeouts and limits the controller is configured with (joint_state_timeout
0.1 s, cmd_vel_timeout 0.2 s, stop_deceleration 1.5 m/s^2, the joint limits), the measured
wheel state (steering held where it is, restarts from it), one warning per outage, and the
commanded twist once everything runs again.
"""

import signal
import time

from cob_mpc_base.config import default_config
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from ros_helpers import (check_joint_commands, commanded_fighting, D_MAX, DRIVE_ACC,
                         fault_source, joint_arrays, odom_arrays, pause, RosTest, stamp_s,
                         TEST_CONTROLLER, wait_until)
from sensor_msgs.msg import JointState

CFG = default_config()
W = np.array([1.0, 1.0, D_MAX])
CMD = (0.15, 0.1, 0.2)                 # every wheel steered away from 0
JS_TIMEOUT, CMD_TIMEOUT = 0.1, CFG.cmd_vel_timeout
STOP_DEC = CFG.stop_deceleration


@pytest.fixture
def ros(tmp_path):
    with RosTest(tmp_path) as r:
        yield r


def mean_twist(gt, window=0.5):
    """Return the mean true body twist over the last ``window`` s of ground truth."""
    t = gt.times()
    _, _, tw = odom_arrays(gt.msgs(t[-1] - window))
    return tw.mean(axis=0)


def settle(gt, cmd=CMD, timeout=15.0, tol=0.03):
    """Wait until the base moves with ``cmd`` (mean true twist of 0.5 s within ``tol``)."""
    cmd = np.asarray(cmd, float)
    try:
        wait_until(lambda: len(gt) > 60 and np.linalg.norm((mean_twist(gt) - cmd) * W) < tol,
                   timeout, f'the base to move with {tuple(cmd)}')
    except AssertionError as e:
        raise AssertionError(f'{e}: it moves with {mean_twist(gt)}') from None


def drive(msgs):
    """Largest commanded |drive rate| per joint_command."""
    return np.array([np.abs(m.velocity[4:]).max() for m in msgs])


def kill(ros, proc):
    """SIGKILL a process (its exit code is then not checked)."""
    proc.stop(signal.SIGKILL)
    ros.checked_exit.add(proc.name)


@pytest.mark.timeout(90)
def test_mock_plant_killed_and_restarted_mid_motion(ros):
    jc, js = ros.record('joint_command', JointState), ros.record('joint_states', JointState)
    gt = ros.record('ground_truth/odom', Odometry)
    plant = ros.plant(name='plant_a')
    ctrl = ros.controller(controller=TEST_CONTROLLER)
    ros.wait_flowing(jc, gt)                # (the controller may take seconds to start)
    fault_source(ros, 'twist', '--rate', 50, '--twist', *CMD, name='cmd_vel')
    settle(gt)
    since = len(ctrl.output())      # (a loaded machine may have held the plant up before)
    kill(ros, plant)
    t_last = js.times()[-1]                     # feedback is stale from t_last + 0.1 s on
    _, pos, _ = joint_arrays([js[-1][1]])
    measured = pos[0, :4]
    wait_until(lambda: 'joint_states lost' in ctrl.output(), 5.0, 'the warning')
    pause(1.0)
    # judged on the stamps (send times, the system clock): when the recording took a
    # message depends on the test process, held up on a loaded machine
    s_last = stamp_s(js[-1][1])
    cmds = [m for _, m in list(jc)]                          # one snapshot: jc grows
    lost = [m for m in cmds if stamp_s(m) >= s_last + JS_TIMEOUT + 0.045]
    check_joint_commands(jc.msgs(t_last - 1.0))
    # braking from the first period after the timeout on, in the limits, to rest; the
    # steering held where it was
    d = drive(lost)
    cruise = drive([m for m in cmds if s_last - 0.3 <= stamp_s(m) <= s_last]).min()
    assert d[0] < cruise - 0.5 * DRIVE_ACC * 0.02, (d[0], cruise)
    assert np.all(np.diff(d) <= 1e-9), 'drives speed up without feedback'
    speed = np.linalg.norm(np.asarray(CMD) * W)
    assert d[-1] == 0.0 and len(d) * 0.02 > speed / STOP_DEC
    _, steer_lost, _ = joint_arrays(lost)
    assert np.abs(steer_lost[:, :4] - measured).max() < 0.05, 'steering not held'
    assert ctrl.output()[since:].count('joint_states lost') == 1, 'warned more than once'
    # the plant comes back where the wheels are; the controller resumes from there
    t_back = jc[-1][0]
    ros.plant(name='plant_b', initial_steer=[float(x) for x in measured])
    settle(gt)
    msgs = jc.msgs(t_back)
    check_joint_commands(jc.msgs(t_last - 1.0))      # no jump across the outage either
    _, steer, _ = joint_arrays(msgs[:3])
    assert np.abs(steer[:, :4] - measured).max() < 0.05
    assert commanded_fighting(jc.msgs(t_last - 1.0), ctrl.output()) < 1e-6, \
        'commands fight each other'
    wait_until(lambda: 'joint_states are back' in ctrl.output(), 5.0, 'the log line')


@pytest.mark.timeout(60)
def test_the_cmd_vel_publisher_dies_mid_motion(ros):
    jc, gt = ros.record('joint_command', JointState), ros.record('ground_truth/odom', Odometry)
    ros.plant()
    ros.controller(controller=TEST_CONTROLLER)
    ros.wait_flowing(jc, gt)                # (the controller may take seconds to start)
    src = fault_source(ros, 'twist', '--rate', 50, '--twist', *CMD, name='cmd_vel')
    settle(gt)
    t_last = time.time()                    # its last message was sent before this
    kill(ros, src)
    pause(1.5)
    # judged on the controller's own stamps (the system clock, as time.time()): when the
    # recording took a message depends on the test process, held up on a loaded machine
    msgs = [m for _, m in list(jc)]                          # one snapshot: jc grows
    t = np.array([stamp_s(m) for m in msgs])
    before = [m for ts, m in zip(t, msgs) if t_last - 0.5 <= ts <= t_last]
    assert before, 'no joint_command before the kill'
    check_joint_commands([m for ts, m in zip(t, msgs) if ts >= t_last - 1.0])
    after = [m for ts, m in zip(t, msgs) if ts >= t_last]
    t = t[t >= t_last]
    d = drive(after)
    speed = np.linalg.norm(np.asarray(CMD) * W)
    # rest within the timeout plus the braking the deceleration allows (plus a period and
    # the message latency); a stalled publisher may have let it time out before the kill
    moving = t[d > 1e-9]
    if len(moving):
        assert moving[-1] - t_last < CMD_TIMEOUT + speed / STOP_DEC + 0.1, \
            moving[-1] - t_last
    assert d[-1] == 0.0
    _, s0, _ = joint_arrays(before)
    _, s1, _ = joint_arrays(after)
    assert np.abs(s1[:, :4] - s0[-1, :4]).max() < 0.05, 'steering not held'


@pytest.mark.timeout(90)
def test_controller_killed_and_restarted_while_the_plant_runs(ros):
    jc, js = ros.record('joint_command', JointState), ros.record('joint_states', JointState)
    gt = ros.record('ground_truth/odom', Odometry)
    ros.plant()
    ctrl = ros.controller(controller=TEST_CONTROLLER)
    ros.wait_flowing(jc, gt)                # (the controller may take seconds to start)
    fault_source(ros, 'twist', '--rate', 50, '--twist', *CMD, name='cmd_vel')
    settle(gt)
    kill(ros, ctrl)
    pause(0.3)
    t_kill = jc.times()[-1]                 # (the recording has caught up meanwhile)
    ctrl2 = ros.start('mpc_controller', {'controller': TEST_CONTROLLER},
                      name='mpc_controller_2')
    wait_until(lambda: jc.times()[-1] > t_kill, 20.0, 'the new controller')
    first = jc.msgs(t_kill + 1e-6)[0]
    # what the new controller measured before its first command: the newest joint_states
    # stamped before it (by stamps: the client's receive times are late on a loaded machine)
    known = [m for m in js.msgs() if stamp_s(m) <= stamp_s(first)]
    _, pos, vel = joint_arrays(known[-1:])
    _, steer0, rates0 = joint_arrays([first])
    # it starts from the measured steering: no jump of the steer targets
    assert np.abs(steer0[0, :4] - pos[-1, :4]).max() < 0.05, (steer0[0], pos[-1, :4])
    settle(gt)
    new = jc.msgs(t_kill + 1e-6)
    check_joint_commands(new)
    assert commanded_fighting(new, ctrl2.output()) < 1e-6
    # ... and from the measured wheel speeds: the base rolls on while the controller is
    # away (the drivers hold the last rates), and the new controller takes it over from
    # there instead of commanding a stop first
    assert np.abs(rates0[0, 4:] - vel[-1, 4:]).max() < 0.5, \
        f'the new controller starts from rest: drive rates {rates0[0, 4:]} against ' \
        f'measured {vel[-1, 4:]}'
