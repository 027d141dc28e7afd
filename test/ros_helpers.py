"""
Helpers for tests that run the package's nodes as processes and talk to them over DDS.

Every test gets a fresh ROS domain (random id, LOCALHOST discovery), starts the console
scripts of the venv as separate processes, and talks to them through a plain rclpy client
node with default QoS (depth 10), as a user's node would. Nothing waits a fixed time:
``wait_until`` polls a condition with a timeout. Processes are ended by PID (SIGINT, then
SIGKILL if they hang) and must exit with code 0 and without a traceback.

Use in a test module::

    @pytest.fixture
    def ros(tmp_path):
        with RosTest(tmp_path) as r:
            yield r

    def test_something(ros):
        ros.plant()
        ros.controller(controller='pf')
        pub = ros.publisher('cmd_vel', Twist)
        ...
"""

import math
import os
from pathlib import Path
import random
import re
import shutil
import signal
import subprocess
import sys
import threading
import time

from cob_mpc_base.config import default_config
from cob_mpc_base.interface.conventions import yaw_from_quaternion
from cob_mpc_base.model.kinematics import forward
from geometry_msgs.msg import Twist
import numpy as np
from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

ROOT = Path(__file__).resolve().parents[1]
PARAMS_FILE = ROOT / 'config' / 'cob3.yaml'
POLL_S = 0.005               # polling interval of wait_until
RECORD_DEPTH = 1000          # queue of a recording: seconds of a 100 Hz topic
START_TIMEOUT = 15.0         # processes up and endpoints matched

WHEELS = ('fl', 'bl', 'br', 'fr')
STEER = tuple(w + '_caster_rotation_joint' for w in WHEELS)
DRIVE = tuple(w + '_caster_r_wheel_joint' for w in WHEELS)
JOINTS = STEER + DRIVE
# Care-O-bot 3 limits (doc/design.md, section 14), the oracle for limit checks.
STEER_RATE, DRIVE_RATE, STEER_ACC, DRIVE_ACC = 24.4, 12.267, 120.0, 25.0
PERIOD, D_MAX = 0.02, 0.299
STEER_JUMP_TOL = 0.03        # [rad] per period: steer target change beyond rate x time
RESTART_TOL = 0.1            # [rad] a restart's first target from the measured wheels
# The ICM controller the node tests run (what they check is the node, not the controller).
TEST_CONTROLLER = 'mpc_route'


def executable(name: str) -> str:
    """Find console script ``name`` in the venv running the tests, else on PATH."""
    beside = Path(sys.executable).with_name(name)
    if beside.exists():
        return str(beside)
    found = shutil.which(name)
    assert found, f'executable {name} not found beside {sys.executable} or on PATH'
    return found


def param_arg(name: str, value) -> str:
    """Format ``name:=value`` as rcl reads it (bools lower case, lists in brackets)."""
    def fmt(v):
        if isinstance(v, bool):
            return 'true' if v else 'false'
        if isinstance(v, float):
            return repr(v)
        if isinstance(v, (list, tuple)):
            return '[' + ', '.join(fmt(x) for x in v) + ']'
        return str(v)
    return f'{name}:={fmt(value)}'


def wait_until(cond, timeout: float, what: str = 'condition'):
    """Poll ``cond()`` until it is truthy and return its value; fail after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        v = cond()
        if v:
            return v
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout:.1f} s waiting for {what}')
        time.sleep(POLL_S)


def pause(duration: float) -> None:
    """Let ``duration`` seconds pass (while background threads record and publish)."""
    end = time.monotonic() + duration
    wait_until(lambda: time.monotonic() >= end, duration + 1.0, 'time to pass')


def passes(check, *args, **kwargs) -> bool:
    """Tell whether ``check(*args, **kwargs)`` returns without an AssertionError."""
    try:
        check(*args, **kwargs)
    except AssertionError:
        return False
    return True


def twist(vx=0.0, vy=0.0, w=0.0) -> Twist:
    """Build a geometry_msgs/Twist."""
    m = Twist()
    m.linear.x, m.linear.y, m.angular.z = float(vx), float(vy), float(w)
    return m


def stamp_s(msg) -> float:
    """Return the header stamp in seconds."""
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def yaw_of(q) -> float:
    """Return the yaw of a geometry_msgs/Quaternion."""
    return yaw_from_quaternion(q.x, q.y, q.z, q.w)


class Proc:
    """One started process (own session, output to a log file)."""

    def __init__(self, name, cmd, env, log_path):
        self.name, self.cmd, self.log_path = name, cmd, Path(log_path)
        with open(self.log_path, 'w') as log:
            log.write('# ' + ' '.join(cmd) + '\n')
            log.flush()
            self.popen = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                          stdin=subprocess.DEVNULL, env=env,
                                          start_new_session=True)
        self.pid = self.popen.pid
        self.returncode = None

    def alive(self) -> bool:
        """Tell whether the process still runs."""
        return self.popen.poll() is None

    def send_signal(self, sig=signal.SIGINT) -> bool:
        """Send ``sig`` by PID if the process still runs; tell whether it was sent."""
        if self.popen.poll() is not None:
            return False
        os.kill(self.pid, sig)
        return True

    def stop(self, sig=signal.SIGINT, timeout: float = 10.0, signalled: bool = False) -> int:
        """
        Signal the process by PID, wait; SIGKILL if it does not end. Returns the exit code.

        ``signalled``: ``sig`` was sent already (``send_signal()``), only wait for the end.
        """
        if self.popen.poll() is None:
            if not signalled:
                os.kill(self.pid, sig)
            try:
                self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                os.kill(self.pid, signal.SIGKILL)
                self.popen.wait(5.0)
        self.returncode = self.popen.returncode
        return self.returncode

    def output(self) -> str:
        """Return everything the process printed so far."""
        return self.log_path.read_text(errors='replace')


class Recording(list):
    """(receive time [monotonic s], message) pairs of one subscription."""

    def msgs(self, since: float = -math.inf, until: float = math.inf):
        """Return the messages received in [since, until]."""
        return [m for t, m in list(self) if since <= t <= until]

    def times(self) -> np.ndarray:
        """Return the receive times."""
        return np.array([t for t, _ in list(self)])

    def sent(self, since: float = -math.inf, until: float = math.inf, timeout: float = 5.0):
        """
        Return the messages stamped (header stamp: when they were sent) in [since, until].

        ``since`` and ``until`` are monotonic seconds, as the receive times; the stamps are
        wall clock. A client held up by the machine receives messages late, so a window of
        receive times can miss what was sent in it: this waits (up to ``timeout`` s) until a
        message stamped after ``until`` has come in, then selects by stamp.
        """
        off = time.time() - time.monotonic()
        if math.isfinite(until):
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline and not any(
                    stamp_s(m) - off > until for _, m in list(self)[-20:]):
                time.sleep(POLL_S)
        return [m for _, m in list(self) if since <= stamp_s(m) - off <= until]


class RosTest:
    """
    A domain, the processes started in it and a default-QoS client node.

    ``measured``: the joint_states of the test's plant, recorded (by the test, or from the
    first ``plant()`` on); ``RosTest.current``: the one running, for ``check_joint_commands``.
    """

    current = None

    def __init__(self, tmp_path, domain=None):
        self.dir = Path(tmp_path)
        self.domain = domain or random.SystemRandom().randint(1, 200)
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain),
                        ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1',
                        RCUTILS_COLORIZED_OUTPUT='0')
        self.procs = []
        self.checked_exit = set()
        self.clients = {}
        self.measured = None

    # ------------------------------------------------------------ lifetime
    def __enter__(self):
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=self.domain)
        self.node = rclpy.create_node('test_client', context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._stop = False
        self.callback_errors = []
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()
        RosTest.current = self
        return self

    def _spin(self):
        while not self._stop and self.ctx.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception as e:      # a test callback failed: report it, keep spinning
                self.callback_errors.append(repr(e))

    def __exit__(self, exc_type, *_):
        RosTest.current = None
        problems = [f'client callback raised {e}' for e in self.callback_errors[:3]]
        # every process gets its SIGINT at once, then each is waited for: their ends (the
        # controller brakes to a hold, rclpy shuts down) overlap instead of adding up
        signalled = {id(p) for p in self.procs if p.send_signal(signal.SIGINT)}
        for p in self.procs:
            rc = p.stop(signalled=id(p) in signalled)
            if p.name in self.checked_exit:
                continue
            if rc != 0:
                problems.append(f'{p.name} exited with {rc}')
            if 'Traceback' in p.output():
                problems.append(f'{p.name} printed a traceback')
        self._stop = True
        self.thread.join(2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
        if problems and exc_type is None:
            logs = '\n'.join(f'--- {p.name}\n{p.output()[-3000:]}' for p in self.procs)
            raise AssertionError('; '.join(problems) + '\n' + logs)
        return False

    def restarts(self) -> list:
        """Return the log stamps [s] of every controller's restarts after a hold-up."""
        return [t for p in self.procs if p.name.startswith('mpc_controller')
                for t in restart_times(p.output())]

    # ------------------------------------------------------------ processes
    def start(self, exe, params=None, remaps=(), params_file=True, name=None) -> Proc:
        """Start a console script with --ros-args (the package's cob3.yaml by default)."""
        cmd = [executable(exe), '--ros-args']
        if params_file:
            cmd += ['--params-file', str(PARAMS_FILE)]
        for k, v in (params or {}).items():
            cmd += ['-p', param_arg(k, v)]
        for r in remaps:
            cmd += ['-r', r]
        name = name or exe
        proc = Proc(name, cmd, self.env, self.dir / f'{name}.{len(self.procs)}.log')
        self.procs.append(proc)
        return proc

    def controller(self, remaps=(), **params) -> Proc:
        """Start mpc_controller."""
        return self.start('mpc_controller', params, remaps)

    def plant(self, remaps=(), measured=True, **params) -> Proc:
        """
        Start mock_plant; record its joint_states as ``measured`` if none are yet.

        ``measured=False``: not (a test that floods joint_states, where a second subscriber
        would change what is tested).
        """
        if measured and self.measured is None and not remaps:
            self.record('joint_states', JointState)
        return self.start('mock_plant', params, remaps)

    def stop(self, proc: Proc, sig=signal.SIGINT) -> int:
        """Stop one process now; its exit code and log are checked here, not at the end."""
        rc = proc.stop(sig)
        self.checked_exit.add(proc.name)
        assert rc == 0, f'{proc.name} exited with {rc}\n{proc.output()[-3000:]}'
        assert 'Traceback' not in proc.output(), proc.output()[-3000:]
        return rc

    # ------------------------------------------------------------ topics
    def record(self, topic, msg_type, depth: int = RECORD_DEPTH) -> Recording:
        """
        Subscribe (reliable, volatile) and record receive times and messages.

        The queue is deep: a client the machine holds up for a while still gets every
        message afterwards (with depth 10 a 100 Hz topic lost what came in 0.1 s).
        """
        rec = Recording()
        self.node.create_subscription(msg_type, topic,
                                      lambda m: rec.append((time.monotonic(), m)), depth)
        if topic in ('joint_states', '/joint_states') and self.measured is None:
            self.measured = rec
        return rec

    def publisher(self, topic, msg_type):
        """Create a publisher with default QoS, depth 10."""
        return self.node.create_publisher(msg_type, topic, 10)

    def others(self, topic, kind='pub'):
        """Return the endpoint infos of ``topic`` that are not the client's own."""
        get = self.node.get_publishers_info_by_topic if kind == 'pub' \
            else self.node.get_subscriptions_info_by_topic
        return [i for i in get(topic) if i.node_name != self.node.get_name()]

    def wait_for_subscriber(self, pub, count=1, timeout=START_TIMEOUT):
        """Wait until ``pub`` is matched with ``count`` subscriptions."""
        wait_until(lambda: pub.get_subscription_count() >= count, timeout,
                   f'{count} subscriber(s) of {pub.topic_name}')

    def wait_for_messages(self, rec: Recording, count=1, timeout=START_TIMEOUT, what='messages'):
        """Wait until ``rec`` holds ``count`` messages."""
        wait_until(lambda: len(rec) >= count, timeout, f'{count} {what}')

    def wait_flowing(self, *recs, count=5, timeout=START_TIMEOUT):
        """Wait until every recording holds ``count`` messages (subscriptions matched)."""
        for rec in recs:
            self.wait_for_messages(rec, count, timeout)

    def stream(self, pub, msg, duration, rate=50.0, on_tick=None, until=None,
               every=0.1) -> float:
        """
        Publish ``msg`` (or ``msg()``) at ``rate`` for ``duration`` s; return the last send.

        ``until``: a condition of the last send time, asked every ``every`` s; the stream
        ends as soon as it holds (a poll with ``duration`` as its timeout: the test then
        asserts what the condition tells, and fails if it never held within ``duration``).
        """
        t0, k, last = time.monotonic(), 0, time.monotonic()
        next_check = t0 + every
        while True:
            due = t0 + k / rate
            if due - t0 >= duration:
                return last
            wait_until(lambda: time.monotonic() >= due, 1.0, 'the next publish time')
            pub.publish(msg() if callable(msg) else msg)
            last = time.monotonic()
            if on_tick:
                on_tick()
            k += 1
            if until is not None and last >= next_check:
                next_check = last + every
                if until(last):
                    return last

    # ------------------------------------------------------------ parameters
    def _call(self, node_name, srv_type, service, request, timeout=10.0):
        # one client per service, kept for the test: a new client has to be discovered by
        # the node's server first, which made each of hundreds of calls wait for it
        key = (srv_type, f'{node_name}/{service}')
        cli = self.clients.get(key)
        if cli is None:
            cli = self.clients[key] = self.node.create_client(srv_type, key[1])
        wait_until(lambda: cli.service_is_ready(), timeout, f'service {node_name}/{service}')
        fut = cli.call_async(request)
        wait_until(fut.done, timeout, f'reply of {node_name}/{service}')
        return fut.result()

    def set_parameters(self, node_name, **values):
        """Set parameters of a node; returns the list of SetParametersResult."""
        req = SetParameters.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        return self._call(node_name, SetParameters, 'set_parameters', req).results

    def get_parameters(self, node_name, *names):
        """Get the current values of a node's parameters (Python values)."""
        req = GetParameters.Request()
        req.names = list(names)
        res = self._call(node_name, GetParameters, 'get_parameters', req)
        from rclpy.parameter import parameter_value_to_python
        return [parameter_value_to_python(v) for v in res.values]

    def describe_parameters(self, node_name, *names):
        """Get the ParameterDescriptors of a node's parameters."""
        req = DescribeParameters.Request()
        req.names = list(names)
        return self._call(node_name, DescribeParameters, 'describe_parameters', req).descriptors


# ====================================================================== message -> arrays
def joint_arrays(msgs, joints=JOINTS):
    """Return stamps, positions (N, 8), velocities (N, 8) of JointStates in ``joints`` order."""
    t, pos, vel = [], [], []
    for m in msgs:
        idx = [list(m.name).index(j) for j in joints]
        t.append(stamp_s(m))
        pos.append([m.position[i] for i in idx])
        vel.append([m.velocity[i] for i in idx])
    return np.array(t), np.array(pos).reshape(-1, len(joints)), \
        np.array(vel).reshape(-1, len(joints))


def odom_arrays(msgs):
    """Return stamps, poses (N, 3: x y yaw) and body twists (N, 3) of Odometry messages."""
    t = np.array([stamp_s(m) for m in msgs])
    pose = np.array([(m.pose.pose.position.x, m.pose.pose.position.y,
                      yaw_of(m.pose.pose.orientation)) for m in msgs]).reshape(-1, 3)
    tw = np.array([(m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.angular.z)
                   for m in msgs]).reshape(-1, 3)
    return t, pose, tw


def reached(rec, cmd, t_end, tol=0.02, by_stamp=True):
    """
    Assert the true twist over the last 0.5 s before t_end is the command.

    Selected by the messages' stamps (``Recording.sent``): a client the machine holds up
    receives them late, and a window of receive times then misses them. ``by_stamp``
    False: by receive times (stamps on simulated time say nothing of the wall clock).
    """
    msgs = rec.sent(t_end - 0.5, t_end) if by_stamp else rec.msgs(t_end - 0.5, t_end)
    _, _, tw = odom_arrays(msgs)
    assert len(tw) > 10, f'only {len(tw)} ground truth messages'
    assert np.abs(tw.mean(axis=0) - np.asarray(cmd)).max() < tol, (tw.mean(axis=0), cmd)


def on_time(t_samples, t_setpoints, period: float = PERIOD, settle: float = 0.25,
            sample_period: float = 0.01, late: float = 2.5, gap: float = 3.0) -> np.ndarray:
    """
    Mask the samples (receive times) taken while setpoints arrived on time.

    A setpoint more than 2.5 periods after the one before (the VM stalls a process now and
    then, seen up to 0.2 s), or a gap of more than 3 sample periods in the samples
    themselves (the plant stalled), makes the plant extrapolate its setpoint or jump; the
    samples within ``settle`` s after such a gap are left out of checks of the plant's own
    motion. Shorter gaps the plant rides out within the tolerances of those checks.
    ``late`` and ``gap`` (periods, sample periods) set the two thresholds: a check that a
    catch-up of the controller after a stall of one period would disturb needs 1.5.
    """
    t_samples, t_set = np.asarray(t_samples, float), np.asarray(t_setpoints, float)
    ok = np.ones(len(t_samples), dtype=bool)
    for times, limit in ((t_set, late * period), (t_samples, gap * sample_period)):
        if len(times) < 2:
            continue
        for k in np.flatnonzero(np.diff(times) > limit):
            ok &= ~((t_samples >= times[k]) & (t_samples <= times[k + 1] + settle))
    return ok


def check_joint_commands(msgs, steer_rate=STEER_RATE, drive_rate=DRIVE_RATE,
                         steer_acc=STEER_ACC, drive_acc=DRIVE_ACC, measured=None,
                         restarts=None):
    """
    Assert the joint_command convention and the limits; return (t, steer, rates).

    Names are the 8 joints in order, drive positions NaN, everything else finite, effort
    empty; rates within the limits, rate changes between consecutive messages within
    acceleration x elapsed periods (header stamps), and steer targets that move as their
    rates say, but where they go to the measured wheel state from or to zero rates (a
    restart after lost feedback, a hold) or at a restart the controller logged after a
    hold-up (``restarts``, log stamps; default: from the running ``RosTest``'s
    controllers): ``measured`` holds the joint_states to judge that by (default: those
    the running ``RosTest`` recorded, see ``RosTest.measured``).
    """
    assert msgs, 'no joint_command received'
    for m in msgs:
        assert tuple(m.name) == JOINTS, m.name
        assert len(m.position) == 8 and len(m.velocity) == 8 and len(m.effort) == 0, m
        assert all(math.isnan(x) for x in m.position[4:]), m.position
        assert all(math.isfinite(x) for x in m.position[:4]), m.position
        assert all(math.isfinite(x) for x in m.velocity), m.velocity
    t = np.array([stamp_s(m) for m in msgs])
    steer = np.array([m.position[:4] for m in msgs])
    rates = np.array([m.velocity for m in msgs])
    assert np.abs(rates[:, :4]).max() <= steer_rate * (1 + 1e-6), np.abs(rates[:, :4]).max()
    assert np.abs(rates[:, 4:]).max() <= drive_rate * (1 + 1e-6), np.abs(rates[:, 4:]).max()
    if len(t) > 1:
        steps = np.maximum(1.0, np.round(np.diff(t) / PERIOD)) * PERIOD
        acc = np.abs(np.diff(rates, axis=0)) / steps[:, None]
        assert acc[:, :4].max() <= steer_acc * 1.01, acc[:, :4].max()
        assert acc[:, 4:].max() <= drive_acc * 1.01, acc[:, 4:].max()
        # steer targets move as their rates say (trapezoid rule): no jumps of the targets.
        # Across a gap of several periods (a tick the machine held up catches up the periods
        # that passed and sends the last one) the rates in between are not seen: changing
        # at most at the acceleration limit, they move the target by up to
        # STEER_ACC * T**2 / 4 more or less than the trapezoid of the two ends over T
        moved = np.diff(steer, axis=0)
        expected = 0.5 * (rates[1:, :4] + rates[:-1, :4]) * steps[:, None]
        excess = np.abs(moved - expected).max(axis=1)
        unseen = np.where(steps > 1.5 * PERIOD, steer_acc * steps ** 2 / 4, 0.0)
        # one jump is no jump of the wheels: a restart from the measured wheel state (or a
        # hold where the wheels are), which moves the target to where the wheels are
        # measured, from or to zero rates (the wheels may have gone on, or lagged, while the
        # feedback was away); judged on the joint_states the test recorded
        left = excess - unseen
        jumps = np.flatnonzero(left >= STEER_JUMP_TOL)
        if len(jumps) and RosTest.current is not None:
            measured = RosTest.current.measured if measured is None else measured
            restarts = RosTest.current.restarts() if restarts is None else restarts
        if len(jumps) and measured is not None:
            at = _measured_steer(measured)
            jumps = [k for k in jumps if not _to_measured(
                at, t[k + 1], steer[k + 1], rates[k], rates[k + 1], restarts or ())]
        if len(jumps):
            k = int(jumps[int(np.argmax(left[jumps]))])
            raise AssertionError(
                f'steer target jumped by {excess[k]:.3f} rad beyond its rate (over '
                f'{steps[k] / PERIOD:.0f} periods, at stamp {t[k + 1]:.3f} s)')
    return t, steer, rates


def _measured_steer(measured):
    """Return (stamps, steer angles) of recorded joint_states (messages or a Recording)."""
    msgs = [m for _, m in list(measured)] if isinstance(measured, Recording) else measured
    # the plant's messages (a test may publish others on the topic: other joints, bad ones)
    msgs = [m for m in msgs if len(m.position) == len(m.name) == len(m.velocity)
            and all(j in m.name for j in JOINTS)]
    if not msgs:
        return np.zeros(0), np.zeros((0, len(STEER)))
    ts, pos, _ = joint_arrays(msgs)
    return np.array([stamp_s(m) for m in msgs]), pos[:, :len(STEER)]


def _to_measured(at, stamp, target, rates_before, rates_after, restarts=()) -> bool:
    """
    Tell whether a steer target that jumped went to the measured wheel state.

    That is: from zero rates (a restart at rest) or to zero rates (a hold), within
    ``STEER_JUMP_TOL`` of the angles in one of the joint_states stamped in the 0.15 s
    before the command (what the controller can have taken), or of them moved on one
    period at the new rates; or, at any rates, within ``RESTART_TOL`` of them where the
    controller logged a restart after a hold-up (``restarts``: log stamps [s], within
    0.1 s of the command's): the wheels it restarts from moved on meanwhile.
    """
    tol = STEER_JUMP_TOL
    if any(abs(stamp - r) <= 0.1 for r in restarts):
        tol = RESTART_TOL
    elif not (np.all(rates_before == 0.0) or np.all(rates_after == 0.0)):
        return False
    t, steer = at
    near = (t >= stamp - 0.15) & (t <= stamp + 0.005)
    if not near.any():
        return False
    # the target is where the wheels are to be a period after the measured angles: there,
    # or (a restart that steers at once) one period on at the new rates
    best = np.inf
    for goal in (np.asarray(target), np.asarray(target) - PERIOD * rates_after[:len(STEER)]):
        d = np.angle(np.exp(1j * (steer[near] - goal[None, :])))
        best = min(best, float(np.abs(d).max(axis=1).min()))
    return best < tol


RESTART_SETTLE = 0.15       # [s] the commands take to bring the wheels back on one ICM


def restart_times(output: str) -> list:
    """Return the log stamps [s] of the controller's restarts after a hold-up (its log)."""
    return [float(m.group(1)) for m in re.finditer(
        r'\[(\d+\.\d+)\] \[[\w.]+\]: restarted from the measured wheel state', output)]


def commanded_fighting(msgs, output: str = '', settle: float = RESTART_SETTLE) -> float:
    """
    Return the largest rigid-fit residual [m/s] of the commanded wheels in ``msgs``.

    Leaves out the commands stamped in the ``settle`` s after a restart the controller
    logged in ``output``: held up past its catch-up bound by the machine, it restarts from
    wheels the driver took off one ICM meanwhile, and brings them back in a few periods
    (the stall tests judge that on its own).
    """
    g = default_config().geometry
    starts = restart_times(output)
    _, pos, vel = joint_arrays(msgs)
    worst = 0.0
    for m, p, v in zip(msgs, pos, vel):
        t = stamp_s(m)
        if any(0.0 <= t - s <= settle for s in starts):
            continue
        worst = max(worst, forward(g, p[:4], v[:4], v[4:])[1])
    return worst


# ====================================================================== faults
class StallPlan:
    """
    Hold a process up (SIGSTOP, then SIGCONT) at given times, as a busy machine does.

    Call it often (e.g. as the ``on_tick`` of ``RosTest.stream``): at each start time (s
    after the first call) it stops the process, ``duration`` s later it lets it go on.
    ``stalls`` holds the (stop, continue) monotonic times that really happened;
    ``resume()`` lets the process go on in any case (call it in a ``finally``).
    """

    def __init__(self, proc: Proc, starts, duration: float):
        self.proc, self.starts, self.duration = proc, sorted(starts), float(duration)
        self.t0, self.stopped_at, self.stalls = None, None, []

    def __call__(self):
        now = time.monotonic()
        if self.t0 is None:
            self.t0 = now
        if self.stopped_at is not None:
            if now - self.stopped_at >= self.duration:
                os.kill(self.proc.pid, signal.SIGCONT)
                self.stalls.append((self.stopped_at, time.monotonic()))
                self.stopped_at = None
        elif self.starts and now - self.t0 >= self.starts[0]:
            self.starts.pop(0)
            os.kill(self.proc.pid, signal.SIGSTOP)
            self.stopped_at = time.monotonic()

    def resume(self):
        """Let the process go on if it is held (idempotent)."""
        if self.stopped_at is not None and self.proc.alive():
            os.kill(self.proc.pid, signal.SIGCONT)
            self.stalls.append((self.stopped_at, time.monotonic()))
            self.stopped_at = None


def steer_jumps(msgs):
    """
    Return how far steer targets moved beyond their rates, per pair of joint_commands.

    For each consecutive pair: the largest (over wheels) difference [rad] between the move
    of the steer target and the trapezoid of its rates over the time between the stamps;
    and that time [s].
    """
    t = np.array([stamp_s(m) for m in msgs])
    steer = np.array([m.position[:4] for m in msgs])
    rates = np.array([m.velocity[:4] for m in msgs])
    dt = np.diff(t)[:, None]
    expected = 0.5 * (rates[1:] + rates[:-1]) * dt
    return np.abs(np.diff(steer, axis=0) - expected).max(axis=1), np.diff(t)


def fault_source(ros: 'RosTest', *args, name='fault_source') -> Proc:
    """Start test/fault_source.py (a separate publisher process) with these arguments."""
    cmd = [sys.executable, str(Path(__file__).with_name('fault_source.py'))] + \
        [str(a) for a in args]
    proc = Proc(name, cmd, ros.env, ros.dir / f'{name}.{len(ros.procs)}.log')
    ros.procs.append(proc)
    return proc


def cpu_seconds(pid: int) -> float:
    """Return the CPU time (user + system) a process has used so far [s] (Linux /proc)."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def periods_of(rec: 'Recording', since: float, until: float) -> np.ndarray:
    """Return the intervals between the receive times in [since, until] [s]."""
    t = rec.times()
    return np.diff(t[(t >= since) & (t <= until)])
