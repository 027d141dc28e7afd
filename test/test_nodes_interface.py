"""
The ROS interface of the nodes: executables, parameters, message variants, names, time.

Everything a user's launch file or client relies on: --help and exit codes, -p over a
parameter file, run-time parameter validation, TwistStamped, namespaces and remapping,
use_sim_time with a /clock from the test, /diagnostics, and default-QoS endpoints.
"""

import signal
import subprocess
import threading
import time

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from ros_helpers import (check_joint_commands, executable, joint_arrays, passes, pause,
                         reached, RosTest, stamp_s, START_TIMEOUT, TEST_CONTROLLER, twist,
                         wait_until)
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

# the tests that are not about the timeouts: 0.6 s for the command and the feedback to age
# out (a loaded machine holds a publisher or the plant up beyond the defaults now and then)
PATIENT = {'cmd_vel_timeout': 0.6, 'joint_state_timeout': 0.6}


@pytest.fixture
def ros(tmp_path):
    with RosTest(tmp_path) as r:
        yield r


@pytest.mark.timeout(60)
def test_help_bad_parameter_and_sigterm(ros):
    # the three short runs side by side (each is judged on its own output and exit code)
    runs = [(exe, [executable(exe), '--help']) for exe in ('mpc_controller', 'mock_plant')]
    runs.append(('bad', [executable('mpc_controller'), '--ros-args', '-p',
                         'max_steer_rate:=-1.0']))
    started = [(exe, subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      stdin=subprocess.DEVNULL, text=True, env=ros.env))
               for exe, cmd in runs]
    done = {}
    for exe, proc in started:
        try:
            out, err = proc.communicate(timeout=30)
        finally:
            proc.kill()
        done[exe] = (proc.returncode, out, err)
    for exe in ('mpc_controller', 'mock_plant'):
        rc, out, _ = done[exe]
        assert rc == 0 and 'usage: ' + exe in out, done[exe]
    rc, _, err = done['bad']
    assert rc == 2, done['bad']
    assert 'max_steer_rate' in err and 'Traceback' not in err, err
    # both nodes up at once, each ended by SIGTERM
    procs = {exe: ros.start(exe) for exe in ('mpc_controller', 'mock_plant')}
    for exe, proc in procs.items():
        topic = 'cmd_vel' if exe == 'mpc_controller' else 'joint_command'
        wait_until(lambda: ros.others(topic, 'sub'), START_TIMEOUT, f'{exe} to subscribe')
    for proc in procs.values():
        ros.stop(proc, signal.SIGTERM)          # exit code 0, no traceback


@pytest.mark.timeout(60)
def test_parameters_are_validated_at_run_time(ros):
    node = 'mpc_controller'
    jc = ros.record('joint_command', JointState)
    ros.plant()
    ros.controller(controller=TEST_CONTROLLER)        # -p wins over the file's node section
    pub = ros.publisher('cmd_vel', Twist)
    ros.wait_for_subscriber(pub)
    ros.wait_flowing(jc)
    assert ros.get_parameters(node, 'controller') == [TEST_CONTROLLER]
    d = {x.name: x for x in ros.describe_parameters(
        node, 'max_steer_rate', 'wheel_radius', 'mpc.horizon', 'controller',
        'use_stamped_cmd_vel')}
    assert d['max_steer_rate'].description and not d['max_steer_rate'].read_only
    rng = d['max_steer_rate'].floating_point_range[0]
    assert (rng.from_value, rng.to_value) == (0.0, 1000.0)
    assert d['wheel_radius'].read_only and d['use_stamped_cmd_vel'].read_only
    assert d['mpc.horizon'].integer_range[0].from_value == 2
    assert 'pf' in d['controller'].additional_constraints

    def rejected(reason_part, **values):
        (res,) = ros.set_parameters(node, **values)
        assert not res.successful and reason_part in res.reason, res
    rejected('max_steer_rate', max_steer_rate=-1.0)      # out of the declared range
    rejected('must be > 0', max_steer_rate=0.0)          # the core's own rule
    rejected('read-only', wheel_radius=0.1)
    rejected('must be one of', controller='bogus')
    rejected('joint_state_timeout', joint_state_timeout=0.0)
    rejected('empty', odom_frame='')
    rejected('read-only', use_stamped_cmd_vel=True)
    assert ros.get_parameters(node, 'max_steer_rate', 'wheel_radius', 'controller') == \
        [24.4, 0.075, TEST_CONTROLLER]
    # accepted changes take effect: a lower drive limit caps what is commanded
    (res,) = ros.set_parameters(node, max_drive_rate=4.0)
    assert res.successful, res
    assert ros.get_parameters(node, 'max_drive_rate') == [4.0]
    t0 = time.monotonic()
    t1 = ros.stream(pub, twist(5.0, 0.0, 0.0), 2.0)
    _, _, rates = check_joint_commands(jc.msgs(t0), drive_rate=4.0)
    assert np.abs(rates[-10:, 4:]).max() > 3.0
    results = ros.set_parameters(node, cmd_vel_timeout=0.5, **{'pf.kp': 20.0})
    assert all(r.successful for r in results), results
    assert ros.get_parameters(node, 'cmd_vel_timeout', 'pf.kp') == [0.5, 20.0]
    assert t1 > t0


@pytest.mark.timeout(40)
def test_twist_stamped_mode(ros):
    gt = ros.record('ground_truth/odom', Odometry)
    ros.plant()
    ros.controller(controller=TEST_CONTROLLER, use_stamped_cmd_vel=True, **PATIENT)
    pub = ros.publisher('cmd_vel', TwistStamped)
    ros.wait_for_subscriber(pub)
    ros.wait_flowing(gt)
    (info,) = ros.others('cmd_vel', 'sub')
    assert info.topic_type == 'geometry_msgs/msg/TwistStamped'
    cmd = (0.2, 0.1, 0.0)

    def stamped():
        m = TwistStamped(twist=twist(*cmd))
        m.header.stamp = ros.node.get_clock().now().to_msg()
        m.header.frame_id = 'base_link'
        return m
    # streamed until the base has the command (at most the 3 s it was always given)
    reached(gt, cmd, ros.stream(pub, stamped, 3.0, until=lambda t: passes(reached, gt, cmd, t)))


@pytest.mark.timeout(40)
def test_namespace_and_remap(ros):
    ns = '/robot1'
    jc = ros.record(ns + '/joint_command', JointState)
    gt = ros.record(ns + '/ground_truth/odom', Odometry)
    od = ros.record(ns + '/odom', Odometry)
    diag = ros.record('/diagnostics', DiagnosticArray)
    ros.plant(remaps=['__ns:=' + ns])
    ros.controller(remaps=['__ns:=' + ns, 'cmd_vel:=nav/cmd_vel'], controller=TEST_CONTROLLER,
                   **PATIENT)
    pub = ros.publisher(ns + '/nav/cmd_vel', Twist)
    ros.wait_for_subscriber(pub)
    ros.wait_flowing(jc, gt, od)
    cmd = (0.0, 0.0, 0.5)
    reached(gt, cmd, ros.stream(pub, twist(*cmd), 3.0,
                                until=lambda t: passes(reached, gt, cmd, t)))
    assert len(jc) > 50 and len(od) > 50
    for topic in ('/joint_command', '/odom', '/joint_states', '/ground_truth/odom'):
        assert not ros.others(topic), f'something publishes {topic} outside the namespace'
    assert not ros.others('/cmd_vel', 'sub') and not ros.others(ns + '/cmd_vel', 'sub')
    ros.wait_for_messages(diag, 1, what='diagnostics')
    assert diag[-1][1].status[0].name.startswith(ns + '/mpc_controller')


class ClockDriver:
    """Publish /clock from a thread: sim time runs at ``speed`` x wall time, or pauses."""

    def __init__(self, ros, start=100.0, speed=0.5, rate=100.0):
        self.pub = ros.publisher('/clock', Clock)
        self.sim, self.speed, self.rate = start, speed, rate
        self.running, self.stop = True, False
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self):
        due = time.monotonic()
        while not self.stop:
            due += 1.0 / self.rate
            time.sleep(max(0.0, due - time.monotonic()))
            if self.running:
                self.sim += self.speed / self.rate
                sec = int(self.sim)
                self.pub.publish(Clock(clock=Time(sec=sec,
                                                  nanosec=int(round((self.sim - sec) * 1e9)))))


@pytest.mark.timeout(40)
def test_use_sim_time(ros):
    jc = ros.record('joint_command', JointState)
    gt = ros.record('ground_truth/odom', Odometry)
    clock = ClockDriver(ros)
    try:
        ros.plant(use_sim_time=True)
        ros.controller(controller=TEST_CONTROLLER, use_sim_time=True)
        pub = ros.publisher('cmd_vel', Twist)
        ros.wait_for_subscriber(pub)
        ros.wait_flowing(jc, gt)
        cmd = (0.2, 0.0, 0.0)
        sim0, t0 = clock.sim, time.monotonic()
        t1 = ros.stream(pub, twist(*cmd), 4.0)        # 2 s of sim time
        sim1 = clock.sim
        stamps = np.array([stamp_s(m) for m in jc.msgs(t0 + 0.1, t1)])
        assert np.all((stamps >= sim0 - 0.1) & (stamps <= sim1 + 1e-6)), 'not sim time'
        # 20 ms of sim time apart; a tick the machine held up while the clock ran on
        # catches up the periods that passed and is stamped on its own grid point: whole
        # periods, and few of those
        periods = np.diff(stamps) / 0.02
        whole = np.round(periods)
        assert np.all(whole >= 1) and np.all(np.abs(periods - whole) < 0.26), periods
        assert np.sum(whole > 1) <= 0.05 * len(whole), periods
        assert abs(len(stamps) - (sim1 - sim0) / 0.02) < 15         # 50 Hz sim = 25 Hz wall
        reached(gt, cmd, t1, by_stamp=False)          # (stamped on simulated time)
        clock.running = False                         # paused: no control period passes
        pause(0.2)
        t2 = ros.stream(pub, twist(*cmd), 1.0)
        assert not jc.msgs(t2 - 0.8, t2), 'joint_command while the clock stood still'
        clock.running = True
        ros.wait_for_messages(jc, len(jc) + 5, timeout=5.0, what='joint_command again')
        _, _, rates = joint_arrays(jc.msgs(t2))
        assert np.abs(rates[:, 4:]).max() > 1.0
    finally:
        # the nodes end while the clock still runs: their braking to a hold takes sim time
        # (with the clock stopped they wait seconds for it); exit codes and tracebacks are
        # checked at the end as for every test
        signalled = {id(p) for p in ros.procs if p.send_signal()}
        for p in ros.procs:
            p.stop(signalled=id(p) in signalled)
        clock.stop = True
        clock.thread.join(2.0)


@pytest.mark.timeout(40)
def test_diagnostics_and_a_default_qos_client(ros):
    jc = ros.record('joint_command', JointState)
    od = ros.record('odom', Odometry)
    diag = ros.record('/diagnostics', DiagnosticArray)
    plant = ros.plant()
    ros.controller(controller=TEST_CONTROLLER)
    pub = ros.publisher('cmd_vel', Twist)
    ros.wait_for_subscriber(pub)
    for topic in ('joint_command', 'odom', '/diagnostics'):
        (info,) = wait_until(lambda: ros.others(topic), START_TIMEOUT, f'a {topic} publisher')
        assert info.qos_profile.reliability == ReliabilityPolicy.RELIABLE, topic
        assert info.qos_profile.durability == DurabilityPolicy.VOLATILE, topic
    ros.wait_flowing(jc, od)
    n0 = len(diag)
    ros.stream(pub, twist(0.2, 0.0, 0.0), 2.5)
    assert len(diag) >= n0 + 2 and len(jc) > 100 and len(od) > 100
    st = diag[-1][1].status[0]
    kv = {v.key: v.value for v in st.values}
    assert st.level == DiagnosticStatus.OK, st
    assert st.hardware_id == 'cob_mpc_base'
    assert kv['controller'] == TEST_CONTROLLER and kv['aligning'] == 'False'
    assert kv['limited'] == 'False'
    assert 0.0 < float(kv['solve_time_median_ms']) <= float(kv['solve_time_max_ms']) < 20.0
    assert float(kv['cmd_age_s']) < 0.2 and float(kv['feedback_age_s']) < 0.1
    assert float(kv['desaturation_scale']) == 1.0
    assert float(kv['singularity_clearance']) > 0.0
    # no command: WARN; no feedback: ERROR
    n1 = len(diag)
    ros.wait_for_messages(diag, n1 + 2, timeout=5.0, what='diagnostics')
    st = diag[-1][1].status[0]
    assert st.level == DiagnosticStatus.WARN and 'cmd_vel stale' in st.message, st
    ros.stop(plant)
    n2 = len(diag)
    ros.wait_for_messages(diag, n2 + 2, timeout=5.0, what='diagnostics')
    st = diag[-1][1].status[0]
    assert st.level == DiagnosticStatus.ERROR and 'joint_states stale' in st.message, st
