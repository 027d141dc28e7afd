"""
mpc_controller on a real robot's drivers, over DDS with mock_plant in the matching mode.

Output modes against mock_plant's ``command_interface`` (a velocity driver with a biased
steer loop, ros2_control's forward command controllers), the e-stop, the clean stop on a
signal, base limits, odometry (stamps, covariances, reset, TF), joint_states of other
joints and best-effort publishers, and a run-time switch of the controller.
"""

import math
import os
import re
import signal
import time

from cob_mpc_base.config import default_config
from cob_mpc_base.model import kinematics as kin
from cob_mpc_base.model.twist_space import to_sph
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ros_helpers import (check_joint_commands, DRIVE_ACC, DRIVE_RATE, joint_arrays, JOINTS,
                         odom_arrays, passes, pause, Recording, RosTest, stamp_s,
                         STEER_RATE, TEST_CONTROLLER, twist, wait_until)
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray
from std_srvs.srv import Empty

GEOMETRY = default_config().geometry
BIAS = [0.05, -0.05, 0.05, -0.05]
FWD = ('steer_controller/commands', 'drive_controller/commands')


@pytest.fixture
def ros(tmp_path):
    with RosTest(tmp_path) as r:
        yield r


def heading_error(steer, cmd):
    """Largest angle of a wheel from its heading for twist ``cmd`` (either sense: mod pi)."""
    rho, phi, theta = to_sph(*cmd, GEOMETRY.d_max)
    goal = kin.steer_angles(GEOMETRY, phi, theta)
    d = np.asarray(steer) - goal
    return float(np.abs((d + 0.5 * math.pi) % math.pi - 0.5 * math.pi).max())


def diag_values(rec):
    """Return the key/values of the last /diagnostics status."""
    return {v.key: v.value for v in rec[-1][1].status[0].values}


PATIENT = 0.6          # [s] cmd_vel_timeout and joint_state_timeout of these tests


def start_pair(ros, ctrl=None, plant=None):
    """
    Start plant and controller; return the cmd_vel publisher once everything flows.

    The command and the feedback are given ``PATIENT`` to age out unless ``ctrl`` says
    otherwise: none of these tests is about the timeouts, and a loaded machine holds up the
    test's publisher, the plant or the middleware beyond the default ones now and then (a
    stop the controller then makes, rightly, is not what these tests check).
    """
    js = ros.record('joint_states', JointState)
    ros.plant(**(plant or {}))
    ros.controller(**{'controller': TEST_CONTROLLER, 'cmd_vel_timeout': PATIENT,
                      'joint_state_timeout': PATIENT, **(ctrl or {})})
    pub = ros.publisher('cmd_vel', Twist)
    ros.wait_for_subscriber(pub)
    ros.wait_flowing(js)
    return pub, js


def drive(ros, pub, commands):
    """Stream each (twist, seconds); return the send time of the end of each."""
    return [ros.stream(pub, twist(*cmd), seconds) for cmd, seconds in commands]


# ====================================================================== output modes
VELOCITY_CASES = {
    'joint_state_velocity': ({'output_mode': 'joint_state_velocity'},
                             {'command_interface': 'velocity', 'steer_rate_bias': BIAS}),
    'forward_velocity': ({'output_mode': 'forward_controllers', 'steer_interface': 'velocity'},
                         {'command_interface': 'forward_controllers',
                          'steer_interface': 'velocity', 'steer_rate_bias': BIAS}),
}


@pytest.mark.timeout(60)
@pytest.mark.parametrize('case', sorted(VELOCITY_CASES))
def test_velocity_modes_close_the_steering_loop_on_a_biased_driver(ros, case):
    ctrl, plant = VELOCITY_CASES[case]
    diag = ros.record('/diagnostics', DiagnosticArray)
    if ctrl['output_mode'] == 'forward_controllers':
        steer_rec, drive_rec = (ros.record(t, Float64MultiArray) for t in FWD)
        jc = ros.record('joint_command', JointState)
    else:
        jc = ros.record('joint_command', JointState)
    pub, js = start_pair(ros, ctrl, plant)
    cmd1, cmd2 = (0.2, 0.0, 0.0), (0.1, 0.15, 0.3)       # the second needs other steering
    t1, t2 = drive(ros, pub, [(cmd1, 2.5), (cmd2, 3.0)])
    ros.wait_for_messages(diag, 3, what='diagnostics')
    _, pos, vel = joint_arrays(js.msgs(t2 - 0.5, t2))
    # the measured wheels agree with one rigid motion: the commanded one
    assert heading_error(pos[-1, :4], cmd2) < 0.02
    residual = [kin.forward(GEOMETRY, p[:4], v[:4], v[4:])[1] for p, v in zip(pos, vel)]
    assert max(residual) < 0.01                                      # m/s
    if ctrl['output_mode'] == 'forward_controllers':
        assert not jc, 'joint_command published in forward_controllers mode'
        for rec in (steer_rec, drive_rec):
            assert len(rec) > 100
            assert all(len(m.data) == 4 and all(map(math.isfinite, m.data))
                       for m in rec.msgs())
        rates = np.array([list(s.data) + list(d.data) for s, d in
                          zip(steer_rec.msgs(), drive_rec.msgs())])
    else:
        msgs = jc.msgs()
        assert len(msgs) > 100
        for m in msgs:
            assert tuple(m.name) == JOINTS and len(m.position) == 8
            assert all(math.isnan(x) for x in m.position), m.position
            assert all(math.isfinite(x) for x in m.velocity), m.velocity
        rates = np.array([m.velocity for m in msgs])
    assert np.abs(rates[:, :4]).max() <= STEER_RATE and np.abs(rates[:, 4:]).max() <= DRIVE_RATE
    # the loop holds the bias off: the steady steer rate sent is -bias (closed form)
    assert np.abs(rates[-10:, :4].mean(axis=0) + np.array(BIAS)).max() < 0.01
    kv = diag_values(diag)
    assert float(kv['steer_tracking_error_rad']) < 0.02, kv
    assert kv['output_mode'] == ctrl['output_mode']
    assert t1 < t2


@pytest.mark.timeout(60)
def test_open_loop_drifts_where_the_closed_loop_holds(ros):
    """steer_position_gain 0: the biased velocity loop drifts (what the gain corrects)."""
    pub, js = start_pair(ros, {'output_mode': 'joint_state_velocity',
                               'steer_position_gain': 0.0},
                         {'command_interface': 'velocity', 'steer_rate_bias': BIAS})
    cmd = (0.2, 0.0, 0.0)

    def drifted(t1):
        _, pos, _ = joint_arrays(js.msgs(t1 - 0.2, t1))
        assert heading_error(pos[-1, :4], cmd) > 0.08    # ~0.05 rad/s for ~3 s
    # streamed until the wheels have drifted that far, at most the 4 s it always had
    drifted(ros.stream(pub, twist(*cmd), 4.0, until=lambda t: passes(drifted, t)))


@pytest.mark.timeout(60)
def test_forward_controllers_with_steer_positions(ros):
    steer_rec, drive_rec = (ros.record(t, Float64MultiArray) for t in FWD)
    gt = ros.record('ground_truth/odom', Odometry)
    pub, js = start_pair(ros, {'output_mode': 'forward_controllers'},
                         {'command_interface': 'forward_controllers'})
    cmd = (0.1, 0.15, 0.3)

    def there(t1):
        _, _, tw = odom_arrays(gt.sent(t1 - 0.5, t1))
        assert np.abs(tw.mean(axis=0) - cmd).max() < 0.02
        steer = np.array([m.data for m in steer_rec.msgs(t1 - 0.5, t1)])
        drive_rates = np.array([m.data for m in drive_rec.msgs(t1 - 0.5, t1)])
        assert steer.shape[1] == 4 and drive_rates.shape[1] == 4
        assert heading_error(steer[-1], cmd) < 0.02           # positions: the headings of cmd
        _, pos, _ = joint_arrays(js.msgs(t1 - 0.2, t1))
        assert np.abs(pos[-1, :4] - steer[-1]).max() < 0.02  # and the driver is there
    # streamed until all of it holds, at most the 3.5 s it always had
    there(ros.stream(pub, twist(*cmd), 3.5, until=lambda t: passes(there, t)))


# ====================================================================== e-stop
@pytest.mark.timeout(60)
def test_estop_holds_and_the_controller_restarts_after_release(ros):
    jc = ros.record('joint_command', JointState)
    gt = ros.record('ground_truth/odom', Odometry)
    estop = ros.node.create_publisher(Bool, 'emergency_stop', QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    pub, js = start_pair(ros)
    ros.wait_for_subscriber(estop)
    (sub,) = ros.others('emergency_stop', 'sub')
    assert sub.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
    v1, v2 = (0.2, 0.1, 0.2), (0.1, -0.2, -0.3)
    (t_on,) = drive(ros, pub, [(v1, 2.5)])
    estop.publish(Bool(data=True))
    t_mid, t_off = drive(ros, pub, [(v1, 0.7), (v2, 0.7)])
    estop.publish(Bool(data=False))

    def restarted(t_end):
        _, _, tw = odom_arrays(gt.sent(t_end - 0.5, t_end))   # v2 after the release
        assert np.abs(tw.mean(axis=0) - v2).max() < 0.02
    # streamed until the base has v2, at most the 3 s it always had
    t_end = ros.stream(pub, twist(*v2), 3.0, until=lambda t: passes(restarted, t))
    _, steer, rates = joint_arrays(jc.msgs(t_on + 0.1, t_off))
    assert len(rates) > 40
    assert np.abs(rates).max() == 0.0                    # drive rates 0, steering still
    assert np.ptp(steer[:, :4], axis=0).max() == 0.0     # held, whatever cmd_vel says
    _, _, tw = odom_arrays(gt.sent(t_on + 0.6, t_off))   # the plant braked and stays
    assert np.abs(tw).max() < 0.01
    restarted(t_end)
    check_joint_commands(jc.msgs(t_off))                 # restarted smoothly, in the limits
    assert t_mid < t_off


# ====================================================================== clean stop
@pytest.mark.timeout(60)
def test_sigint_brakes_within_the_limits_and_ends_with_a_hold(ros):
    jc = ros.record('joint_command', JointState)
    js = ros.record('joint_states', JointState)
    ros.plant()
    # a long cmd_vel timeout: a stall between the last command and the signal (load) must
    # not stop the base before the signal does
    ctrl = ros.controller(controller=TEST_CONTROLLER, cmd_vel_timeout=5.0)
    pub = ros.publisher('cmd_vel', Twist)
    ros.wait_for_subscriber(pub)
    ros.wait_flowing(js)
    ros.stream(pub, twist(0.6, 0.0, 0.0), 2.5)
    before = len(jc)
    _, _, rates = joint_arrays(jc.msgs())
    top = np.abs(rates[-1, 4:]).max()
    assert top > 7.0                                     # 0.6 m/s: about 8 rad/s
    ros.stop(ctrl, signal.SIGINT)                        # exit code 0, no traceback
    wait_until(lambda: len(js) > 0, 1.0)
    msgs = jc.msgs()
    assert len(msgs) > before
    t, steer, rates = check_joint_commands(msgs)         # braking within the limits
    last = msgs[-1]
    assert np.abs(np.array(last.velocity)).max() == 0.0, last.velocity
    measured = [m for m in js.msgs() if stamp_s(m) <= stamp_s(last)][-1]
    _, meas, _ = joint_arrays([measured])
    assert np.abs(np.array(last.position[:4]) - meas[0, :4]).max() < 0.01
    # braking at the drive acceleration limit: top / 25 rad/s^2 (+ a few periods)
    braking = stamp_s(last) - t[len(t) - (len(msgs) - before) - 1]
    assert braking < top / DRIVE_ACC + 0.15, braking
    assert 'final hold published' in ctrl.output()


@pytest.mark.timeout(60)
def test_second_signal_holds_at_once(ros):
    # a low drive acceleration limit makes the braking long (about 2 s from 8 rad/s), so
    # the second signal comes while it still goes on however late a busy machine delivers
    # the messages or runs this client
    jc = ros.record('joint_command', JointState)
    pub, js = start_pair(ros, {'cmd_vel_timeout': 5.0, 'max_drive_acc': 4.0})
    ctrl = [p for p in ros.procs if p.name == 'mpc_controller'][0]
    ros.stream(pub, twist(0.6, 0.0, 0.0), 3.0)
    top = np.abs(jc.msgs()[-1].velocity[4:]).max()
    assert top > 7.0, top
    os.kill(ctrl.pid, signal.SIGTERM)
    wait_until(lambda: 'exiting: braking' in ctrl.output(), 5.0, 'braking to start')
    os.kill(ctrl.pid, signal.SIGTERM)
    ros.stop(ctrl, signal.SIGTERM)
    msgs = jc.msgs()
    check_joint_commands(msgs[:-1], drive_acc=4.0)     # braking within the lowered limit
    last = msgs[-1]
    assert np.abs(np.array(last.velocity)).max() == 0.0
    # it did not brake all the way: the message before the hold still drives
    assert np.abs(np.array(msgs[-2].velocity[4:])).max() > 1.0, msgs[-2].velocity
    assert 'final hold published' in ctrl.output()


@pytest.mark.timeout(60)
def test_without_hold_on_exit_the_last_command_stands(ros):
    jc = ros.record('joint_command', JointState)
    pub, js = start_pair(ros, {'hold_on_exit': False, 'cmd_vel_timeout': 5.0})
    ctrl = [p for p in ros.procs if p.name == 'mpc_controller'][0]
    ros.stream(pub, twist(0.3, 0.0, 0.0), 2.0)
    ros.stop(ctrl, signal.SIGINT)
    _, _, rates = joint_arrays(jc.msgs()[-1:])
    assert np.abs(rates[0, 4:]).min() > 3.0               # still driving: no brake, no hold
    assert 'final hold' not in ctrl.output()


@pytest.mark.timeout(60)
def test_a_latched_estop_holds_a_controller_that_starts_later(ros):
    jc = ros.record('joint_command', JointState)
    estop = ros.node.create_publisher(Bool, 'emergency_stop', QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    estop.publish(Bool(data=True))                        # before the controller exists
    pub, js = start_pair(ros)
    # the history comes when the controller's subscription has matched the publisher, which
    # may be after its cmd_vel subscription did: it holds from when it has the message on
    ctrl = next(p for p in ros.procs if p.name == 'mpc_controller')
    wait_until(lambda: 'emergency stop: drive rates 0' in ctrl.output(), 15.0,
               'the latched emergency stop to reach the controller')
    drive(ros, pub, [((0.3, 0.0, 0.0), 1.5)])
    ros.wait_for_messages(jc, 10, what='joint_command')    # the holds go on regardless
    _, _, rates = joint_arrays(jc.msgs())
    assert np.abs(rates).max() == 0.0


# ====================================================================== base limits
@pytest.mark.timeout(60)
def test_base_limits_keep_the_direction(ros):
    gt = ros.record('ground_truth/odom', Odometry)
    pub, _ = start_pair(ros, {'max_linear_velocity': 0.2, 'max_angular_velocity': 0.5})
    cmd = (0.4, 0.3, 1.0)

    def scaled(t1):
        _, _, tw = odom_arrays(gt.sent(t1 - 0.5, t1))
        assert np.abs(tw.mean(axis=0) - (0.16, 0.12, 0.4)).max() < 0.02
    # streamed until the base moves at the scaled command, at most the 3 s it always had;
    # within the limits all the way
    t0 = time.monotonic()
    t1 = ros.stream(pub, twist(*cmd), 3.0, until=lambda t: passes(scaled, t))
    _, _, tw = odom_arrays(gt.sent(min(t0, t1 - 3.0), t1))
    assert np.hypot(tw[:, 0], tw[:, 1]).max() < 0.2 + 0.01
    assert np.abs(tw[:, 2]).max() < 0.5 + 0.02
    scaled(t1)


# ====================================================================== odometry and TF
@pytest.mark.timeout(60)
def test_odometry_stamps_covariances_reset_and_tf(ros):
    od = ros.record('odom', Odometry)
    try:
        from tf2_msgs.msg import TFMessage
    except ImportError:
        TFMessage = None
    tf = ros.record('/tf', TFMessage) if TFMessage is not None else None
    pose_cov = [0.01, 0.02, 1e3, 1e3, 1e3, 0.03]
    twist_cov = [0.001, 0.002, 1e3, 1e3, 1e3, 0.003]
    pub, _ = start_pair(ros, {'pose_covariance_diagonal': pose_cov,
                              'twist_covariance_diagonal': twist_cov})
    js = Recording()                    # a deep queue: none missed while the client lags
    ros.node.create_subscription(JointState, 'joint_states',
                                 lambda m: js.append((time.monotonic(), m)), 1000)
    ctrl = [p for p in ros.procs if p.name == 'mpc_controller'][0]
    ros.wait_flowing(od, js)
    (t1,) = drive(ros, pub, [((0.3, 0.0, 0.0), 2.5)])
    ros.stream(pub, twist(), 1.0)
    # every odom is stamped with the joint_states it comes from
    js_stamps = [stamp_s(m) for m in js.msgs()]
    odoms = od.msgs()
    assert len(odoms) > 50
    seen = [stamp_s(m) for m in odoms if min(js_stamps) <= stamp_s(m) <= max(js_stamps)]
    missing = sorted(set(seen) - set(js_stamps))
    assert len(seen) > 50 and not missing, missing[:5]
    assert len({stamp_s(m) for m in odoms}) == len(odoms)          # no stamp twice
    m = odoms[-1]
    assert [m.pose.covariance[7 * i] for i in range(6)] == pytest.approx(pose_cov)
    tw_diag = [m.twist.covariance[7 * i] for i in range(6)]
    r = float(np.sqrt(max(0.0, tw_diag[0] - twist_cov[0])))
    assert tw_diag == pytest.approx([twist_cov[0] + r * r, twist_cov[1] + r * r, 1e3, 1e3, 1e3,
                                     twist_cov[5] + (r / GEOMETRY.d_max) ** 2])
    _, pose, _ = odom_arrays(odoms[-1:])
    assert pose[0, 0] > 0.4
    cli = ros.node.create_client(Empty, 'reset_odometry')      # in the node's namespace
    wait_until(cli.service_is_ready, 10.0, 'the reset_odometry service')
    fut = cli.call_async(Empty.Request())
    wait_until(fut.done, 10.0, 'the reset_odometry reply')
    n = len(od)
    ros.wait_for_messages(od, n + 5, timeout=5.0, what='odom after the reset')
    _, pose, _ = odom_arrays(od.msgs()[-1:])
    assert np.abs(pose[0]).max() < 0.01                 # back at the origin (+ a last roll)
    if TFMessage is not None:
        ros.wait_for_messages(tf, 10, what='/tf')
        stamps = {stamp_s(o): o for o in od.msgs()}
        hits = 0
        for msg in tf.msgs():
            (tr,) = msg.transforms
            assert tr.header.frame_id == 'odom' and tr.child_frame_id == 'base_link'
            o = stamps.get(stamp_s(tr))
            if o is not None:
                hits += 1
                assert tr.transform.translation.x == o.pose.pose.position.x
                assert tr.transform.rotation.z == o.pose.pose.orientation.z
        assert hits > 10
    else:
        assert ctrl.output().count('tf2_msgs cannot be imported') == 1
    assert t1 > 0


# ====================================================================== joint_states
@pytest.mark.timeout(60)
def test_an_odometry_reset_without_new_feedback_repeats_no_stamp(ros):
    """
    A reset while no joint_states come: odom starts again from the origin with new ones.

    An odom (or a transform) at once would carry the last stamp with another pose: a
    repeated stamp with other data, which tf refuses and an odometry filter takes as a jump.
    The plant is held up (SIGSTOP) across the reset, as a busy machine may hold it up.
    """
    od = ros.record('odom', Odometry)
    # the feedback counts as valid across the hold-up: the node would publish odom at once
    pub, _ = start_pair(ros, {'joint_state_timeout': 10.0})
    plant = [p for p in ros.procs if p.name == 'mock_plant'][0]
    ctrl = [p for p in ros.procs if p.name == 'mpc_controller'][0]
    ros.wait_flowing(od)
    drive(ros, pub, [((0.3, 0.0, 0.0), 1.0), ((0.0, 0.0, 0.0), 1.5)])     # moved, and at rest
    os.kill(plant.pid, signal.SIGSTOP)
    try:
        n_before = len(od)
        cli = ros.node.create_client(Empty, 'reset_odometry')
        wait_until(cli.service_is_ready, 10.0, 'the reset_odometry service')
        fut = cli.call_async(Empty.Request())
        wait_until(fut.done, 10.0, 'the reset_odometry reply')
        wait_until(lambda: 'odometry reset' in ctrl.output(), 5.0, 'the reset')
        n_reset = len(od)
        pause(0.3)                                  # 15 periods without feedback
    finally:
        os.kill(plant.pid, signal.SIGCONT)
    ros.wait_for_messages(od, len(od) + 5, timeout=10.0, what='odom after the reset')
    after = od.msgs()[n_reset:]
    stamps = [stamp_s(m) for m in od.msgs()]
    repeated = sorted({t for t in stamps if stamps.count(t) > 1})
    assert not repeated, f'odom stamped twice: {repeated[:3]}'
    assert n_reset >= n_before
    _, pose, _ = odom_arrays(after[-1:])
    assert np.abs(pose[0]).max() < 0.01                # from the origin again


@pytest.mark.timeout(60)
def test_foreign_joint_states_and_a_best_effort_publisher(ros):
    diag = ros.record('/diagnostics', DiagnosticArray)
    gt = ros.record('ground_truth/odom', Odometry)
    best_effort = ros.node.create_publisher(JointState, 'joint_states', QoSProfile(
        depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    arm = [f'arm_joint_{i}' for i in range(1, 8)]

    def relay(m):
        best_effort.publish(m)
        best_effort.publish(JointState(header=m.header, name=arm, position=[0.1] * 7,
                                       velocity=[0.0] * 7, effort=[0.0] * 7))
    ros.node.create_subscription(JointState, 'plant_joint_states', relay, 10)
    ros.plant(remaps=['joint_states:=plant_joint_states'])
    ctrl = ros.controller(controller=TEST_CONTROLLER)
    pub = ros.publisher('cmd_vel', Twist)
    ros.wait_for_subscriber(pub)
    ros.wait_for_subscriber(best_effort)
    ros.wait_flowing(gt)
    cmd = (0.2, 0.0, 0.2)

    def there(t1):
        _, _, tw = odom_arrays(gt.sent(t1 - 0.5, t1))
        assert np.abs(tw.mean(axis=0) - cmd).max() < 0.02
    # streamed until the base has the command (at most the 3.5 s it always had), then on
    # until a status comes that counts all of it; the base still has the command then
    ros.stream(pub, twist(*cmd), 3.5, until=lambda t: passes(there, t))
    n = len(diag)
    there(ros.stream(pub, twist(*cmd), 2.5, until=lambda t: len(diag) > n, every=0.02))
    assert len(diag) > n, 'no diagnostics for 2.5 s'
    st = diag[-1][1].status[0]
    kv = diag_values(diag)
    assert st.level == DiagnosticStatus.OK, st
    assert kv['malformed_joint_states'] == '0'
    assert 'malformed' not in ctrl.output()


# ====================================================================== controller switch
@pytest.mark.timeout(60)
def test_runtime_controller_switch_does_not_stall_the_loop(ros):
    jc = ros.record('joint_command', JointState)
    diag = ros.record('/diagnostics', DiagnosticArray)
    js = ros.record('joint_states', JointState)
    ros.plant()
    ctrl = ros.controller(controller='pf')
    pub = ros.publisher('cmd_vel', Twist)
    ros.wait_for_subscriber(pub)
    ros.wait_flowing(js, jc)
    t0 = ros.stream(pub, twist(0.2, 0.0, 0.1), 1.0)
    (res,) = ros.set_parameters('mpc_controller', controller='mpc_route')
    assert res.successful, res
    t1 = ros.stream(pub, twist(0.2, 0.0, 0.1), 2.5)
    stamps = np.array([stamp_s(m) for m in jc.msgs(t0, t1)])
    gaps = np.diff(stamps)
    # the route planner's table takes ~0.3 s of CPU to build: at start, not in the loop. The
    # switch's own cost is judged on the loop thread's CPU time, which a loaded machine does
    # not stretch; the stamps only show that the loop went on (a loaded machine may hold the
    # process up for a few tenths of a second, not for seconds)
    assert np.median(gaps) == pytest.approx(0.02, abs=2e-3)
    assert gaps.max() < 0.5, gaps.max()
    wait_until(lambda: 'controller switched' in ctrl.output(), 5.0, 'the switch logged')
    cpu_ms = float(re.search(r"controller switched from 'pf' to 'mpc_route' in ([0-9.]+) ms",
                             ctrl.output()).group(1))
    assert cpu_ms < 50.0, cpu_ms
    wait_until(lambda: diag and diag_values(diag)['controller'] == 'mpc_route', 5.0,
               'the switch')
    assert ros.get_parameters('mpc_controller', 'controller') == ['mpc_route']
