"""
The ``mpc_controller`` node: cmd_vel and measured joint states in, wheel setpoints out.

A thin adapter around ``pipeline.BaseController`` and the command gate
(``pipeline.gate.CommandGate``). The node wakes up once per period: its tick takes every
message that arrived since the last one (``ros/inbox.py``; no callback per message) and
hands each to the gate with its receive time on the node clock (the middleware's receive
stamp; on simulated time the tick's time); then the gate says what the controller may do
(wait, run with or without a command and feedback, hold for the e-stop, brake and hold for
an exit) and the node publishes the result in its output mode. Only what decides the
command comes before its publish (the e-stop, the newest valid joint_states, cmd_vel, the
gate and the controller); what it does not need follows it in the same tick, the garbage
collector's due work last (``ros/collector.py``). Odometry comes
from the measured joint states through the core's ``Odometry`` (every valid message, in
arrival order), stamped with the joint states it comes from, and is broadcast as odom ->
base_link on ``/tf`` too; ``/diagnostics`` reports the controller's health.

Output modes (``output_mode``):

- ``joint_state``: ``joint_command`` (sensor_msgs/JointState): steer targets as positions
  (NaN for the drive joints), steer rates then drive rates as velocities.
- ``joint_state_velocity``: the same message with NaN positions; the steer rates close the
  loop on the measured angles (``pipeline.steer_loop``), the drive rates carry the coupling
  compensation of the steer rates actually sent.
- ``forward_controllers``: two std_msgs/Float64MultiArray, steer values on
  ``steer_command_topic`` (positions, or the closed-loop rates with ``steer_interface``
  velocity) and drive rates on ``drive_command_topic``, in joint order.

Behaviour at the edges (each one tested in test/test_nodes_*.py):

- Start-up: nothing is published until the first valid ``joint_states`` arrives. Before
  that no steer angle is known, and any position target (0 or otherwise) would turn the
  wheels of a position-controlled driver; silence is what a driver's own watchdog handles.
  A throttled warning and /diagnostics (ERROR) say what is missing. The first valid message
  resets the controller to the measured steer angles, and the core aligns wheels that
  disagree with one ICM before any drive motion.
- ``joint_states`` stale (older than ``joint_state_timeout``) or only malformed (wrong
  lengths, unknown or missing joint names, non-finite values, bytes that are no JointState;
  extra joints are fine): the controller runs with ``feedback_ok=False``, i.e. brings the
  base to rest within the limits and holds the steering. Malformed messages are dropped one
  by one, so a bad publisher beside a good one does not make the good feedback look stale.
  Messages that hold none of the base's joints (an arm, a torso) are not for this node:
  ignored, without a warning.
  When good feedback returns with the base at rest, the controller restarts from the
  measured angles.
- The process held up: a late tick catches up the periods that passed (``pipeline.timeline``);
  beyond its bound (0.3 s) nothing is sent until joint_states received after it are in,
  and the controller restarts from them (the measured angles and rates; a warning).
- ``cmd_vel`` with NaN/Inf, or bytes that are no Twist, is ignored (throttled warning); the
  last good command ages out.
  A command the drives cannot follow is scaled down by the core keeping its direction
  (throttled warning).
- ``emergency_stop`` true: drive rates 0 and the steering held, whatever cmd_vel says; after
  the release the controller restarts from the measured wheel state.
- SIGINT, SIGTERM or an unhandled error: the base brakes (all rates slowed by one factor,
  within the acceleration limits) and a final hold (drive rates 0, steering at the measured
  angles) is published before the node ends (``hold_on_exit``); a second signal holds at
  once.
- No setpoint is ever non-finite (except the NaN positions of the convention): a non-finite
  setpoint (which the core guarantees not to produce) is replaced by a hold at the last
  published steer angles with zero rates, and logged as an error.
"""

import math
import time
from typing import Optional

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist, TwistStamped
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import Empty

from . import cdr, common
from .collector import Collector
from .controller_diagnostics import diagnostics_message
from .controller_params import (NODE_NAME, OUTPUT_MODES, OWN_BY_NAME, OWN_PARAMS,  # noqa: F401
                                USAGE)
from .inbox import Inbox, receive_time_ns
from .joint_states_check import JointStatesCheck
from .odom_output import OdomOutput
from .setpoint_output import SetpointOutput
from ..config import config_from_dict, CONTROLLERS, PARAM_BY_NAME, ParamError, PARAMS
from ..model.odometry import Odometry
from ..pipeline import gate as gt
from ..pipeline.factory import check_controller, make_pipeline, reconfigure, same_kind
from ..pipeline.limits import ACC_MARGIN, RATE_MARGIN
from ..pipeline.steer_loop import (angle_error, close_steer_loop, planned_now,
                                   SteerLoopLimits)
from ..pipeline.timeline import advance, MAX_CATCH_UP, RESTART, Resync, Timeline, WAIT

QOS_DEPTH = 10            # the publishers
# The input queues, emptied every period: deep enough that a flood cannot push out what
# matters before the tick takes it (joint_states: 0.2 s of a 5 kHz flood of another driver's
# joints, 10 s of the plant's own; cmd_vel: 50 ms of a 2 kHz burst, the newest wins anyway;
# emergency_stop: a quick on-off within one period is still seen).
JOINT_STATES_DEPTH = 1000
CMD_VEL_DEPTH = 100
ESTOP_DEPTH = 10
WARN_PERIOD = 2.0         # [s] between repeats of a throttled warning
ODOM_MAX_GAP = 0.5        # [s] joint_states further apart are not integrated across


def _icm_key(cfg):
    """Return what the ICM controller is built from (a change needs a new one)."""
    return cfg.controller, cfg.mpc, cfg.pf


class ControllerNode(Node):
    """ROS 2 wrapper of ``BaseController`` and the command gate."""

    # its work is the tick (inputs taken in it): spun by ros/lean_spin.py, not the executor
    lean_spin = True

    def __init__(self, parameter_overrides=None):
        super().__init__(NODE_NAME, parameter_overrides=parameter_overrides)
        self.cfg = self._config(common.declare(self, PARAMS))
        self.own = common.declare(self, OWN_PARAMS)
        for key in ('pose_covariance_diagonal', 'twist_covariance_diagonal'):
            try:
                self._six(key, self.own[key])
            except ParamError as e:
                raise common.StartupError(str(e)) from None
        try:
            self.ctrl = make_pipeline(self.cfg)
        except Exception as e:
            raise common.StartupError(f'controller {self.cfg.controller!r} cannot be built: '
                                      f'{e}') from None
        self._warm_up()
        self.timeline = Timeline(self.cfg.period)
        self.resync = Resync()     # after a hold-up beyond the catch-up bound
        g = self.cfg.geometry
        self.n, self.joints = g.n, g.joint_names
        self.mode = self.own['output_mode']
        self.closed_loop = self.mode == 'joint_state_velocity' or (
            self.mode == 'forward_controllers' and self.own['steer_interface'] == 'velocity')
        self.gate = gt.CommandGate(self._gate_settings())
        self.odometry = Odometry(g)
        # feedback
        self.fb_steer = np.zeros(self.n)
        self.fb_rates = np.zeros(self.n), np.zeros(self.n)   # measured steer, drive rates
        self.fb_stamp: Optional[float] = None    # header stamp [s] of the last joint_states
        self.fb_stamp_msg = None                 # the same stamp as (sec, nanosec), exact
        self.fb_fresh = False                    # good joint_states since the last period
        self.odom_due = False                    # joint_states integrated, odom not yet sent
        # joint_states taken, not yet settled: [bytes, received_ns, judgement]
        self._js_pending: list = []
        # what was sent
        self.last_steer: Optional[np.ndarray] = None   # last steer targets (planned)
        self.last_sr, self.last_dr = np.zeros(self.n), np.zeros(self.n)
        self.plan_steer: Optional[np.ndarray] = None   # planned angles of the last period
        self.hold_steer: Optional[np.ndarray] = None   # e-stop: where the steering is held
        self.last_out = None
        self.finished = False
        self.grid_time: Optional[float] = None   # grid time of the tick being sent [s]
        self._reset_stats()

        # the inputs are taken in the tick (one wake-up per period, ros/inbox.py)
        self.inbox = Inbox(self)
        self.stamped = self.own['use_stamped_cmd_vel']
        self.cmd_sub = self.inbox.subscribe(TwistStamped if self.stamped else Twist,
                                            'cmd_vel', CMD_VEL_DEPTH, raw=True)
        self.js_sub = self.inbox.subscribe(
            JointState, 'joint_states',
            QoSProfile(depth=JOINT_STATES_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT),
            raw=True)
        self.estop_sub = self.inbox.subscribe(
            Bool, 'emergency_stop',
            QoSProfile(depth=ESTOP_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL))
        # a message that holds one of these joints holds its name's bytes (CDR strings)
        self.joint_bytes = tuple(j.encode() for j in self.joints)
        self.js_check = JointStatesCheck(self.joints, self.n)
        # the outputs are published serialized (ros/cdr.py)
        self.output = SetpointOutput(self, self.mode, self.joints, self.n, QOS_DEPTH,
                                     self.own['steer_command_topic'],
                                     self.own['drive_command_topic'],
                                     self.own['steer_interface'] == 'velocity')
        self.odom_out = OdomOutput(self, QOS_DEPTH, self.own['publish_tf'])
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', QOS_DEPTH)
        self.create_service(Empty, 'reset_odometry', self._on_reset_odometry)
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        self.create_timer(self.cfg.period, self._tick)
        self.create_timer(self.own['diagnostics_period'], self._diagnostics)
        # the garbage collector works after the publish (ros/collector.py); what start-up
        # made stays out of its way
        self.collector = Collector()
        self.collector.freeze()
        self.get_logger().info(
            f'controller {self.cfg.controller!r}, output {self.mode!r}, period '
            f'{self.cfg.period * 1e3:.0f} ms, cmd_vel_timeout {self.cfg.cmd_vel_timeout} s; '
            f'waiting for joint_states')

    # ------------------------------------------------------------ parameters
    @staticmethod
    def _config(vals):
        try:
            return config_from_dict(vals)
        except ParamError as e:
            raise common.StartupError(str(e)) from None

    @staticmethod
    def _six(key, values):
        if len(values) != 6:
            raise ParamError(key, 'needs 6 values (x, y, z, roll, pitch, yaw)', values)
        return values

    def _warm_up(self) -> None:
        """
        Build every other controller once, so that a switch at run time is quick.

        The route planner's table takes a few tenths of a second of CPU, once per process
        (then it is cached); built here, before the loop starts, a later switch to
        ``mpc_route`` takes a few ms in the parameter callback instead of stalling the loop
        (a thread would not help: the build holds the interpreter).
        """
        for name in CONTROLLERS:
            if name != self.cfg.controller:
                try:
                    check_controller(self.cfg, name)
                except Exception as e:      # said when somebody switches to it
                    self.get_logger().warning(f'controller {name!r} cannot be built: {e}')

    def _gate_settings(self) -> gt.GateSettings:
        lim = self.cfg.limits
        return gt.GateSettings(self.cfg.cmd_vel_timeout, self.own['joint_state_timeout'],
                               self.cfg.period, lim.steer_acc, lim.drive_acc)

    def _validate(self, params) -> SetParametersResult:
        """Accept a change only if the whole configuration stays valid; say why not."""
        try:
            own = common.check_changes(params, OWN_BY_NAME)
            for key in ('odom_frame', 'base_frame'):
                if key in own:
                    common.non_empty(key, own[key])
            for key in ('pose_covariance_diagonal', 'twist_covariance_diagonal'):
                if key in own:
                    self._six(key, own[key])
            core = common.check_changes(params, PARAM_BY_NAME)
            if core:
                cfg = config_from_dict({**self.cfg.values, **core})
                if _icm_key(cfg) != _icm_key(self.cfg):
                    if not same_kind(self.ctrl, cfg) and not self.ctrl.at_rest:
                        return SetParametersResult(
                            successful=False, reason=f'controller {cfg.controller!r}: '
                            'switching to or from per_wheel only while the base is at rest')
                    check_controller(cfg)    # quick: what is slow was built at start
        except ParamError as e:
            return SetParametersResult(successful=False, reason=str(e))
        except Exception as e:      # a controller that cannot be built
            return SetParametersResult(successful=False, reason=f'controller cannot be built: '
                                                                f'{e}')
        return SetParametersResult(successful=True)

    def _apply(self, params) -> None:
        names = [p.name for p in params]
        if any(n in PARAM_BY_NAME for n in names):
            before, cpu0 = self.cfg.controller, time.thread_time()
            self.cfg = config_from_dict(common.values(self, PARAMS))
            self.ctrl = reconfigure(self.ctrl, self.cfg)
            if self.cfg.controller != before:
                # what the switch cost the loop's thread (its CPU time: what a build in
                # the loop would cost, however busy the machine is)
                self.get_logger().info(
                    f'controller switched from {before!r} to {self.cfg.controller!r} in '
                    f'{1e3 * (time.thread_time() - cpu0):.1f} ms of CPU')
        if any(n in OWN_BY_NAME for n in names):
            self.own = common.values(self, OWN_PARAMS)
        if any(n in PARAM_BY_NAME or n == 'joint_state_timeout' for n in names):
            self.gate.settings = self._gate_settings()
        changed = [n for n in names if n in PARAM_BY_NAME or n in OWN_BY_NAME]
        if changed:
            self.get_logger().info('parameters changed: ' + ', '.join(
                f'{p.name}={p.value!r}' for p in params if p.name in changed))

    # ------------------------------------------------------------ inputs
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _take_inputs(self, now_ns: int) -> None:
        """
        Take every message waiting since the last period, each at its receive time.

        In arrival order per topic, as callbacks would have taken them: the e-stop, then
        the joint states, then cmd_vel (the newest good one is the command). Of the joint
        states only what decides the command is done here: the newest good one is the
        feedback (the newest first, until one is good). The rest waits for
        ``_settle_inputs``, after the command is out: the odometry of every good one, in
        arrival order, and the warnings for those dropped (those of other joints are
        dropped unread).
        """
        clock = self.get_clock()
        system = not clock.ros_time_is_active      # else simulated time: the tick's time
        inbox = self.inbox
        for m, rx in inbox.take(self.estop_sub):
            self._on_estop(m, receive_time_ns(rx, now_ns, system) * 1e-9)
        joint_bytes, pending = self.joint_bytes, self._js_pending
        for raw, rx in inbox.take(self.js_sub):
            # none of the base's joint names in it: another part of the robot (arm, torso),
            # dropped before it is decoded (a flood of them costs little)
            if any(b in raw for b in joint_bytes):
                pending.append([raw, receive_time_ns(rx, now_ns, system), None])
        for item in reversed(pending):
            if item[2] is not None:     # judged in an earlier take, not settled yet
                break
            if self.js_check.judge(item, self.cfg.geometry):
                self._feedback(item[2], item[1])
                break
        stamped = self.stamped
        for raw, rx in inbox.take(self.cmd_sub):
            try:
                stamp, v = cdr.decode_twist(raw, stamped)
            except cdr.CdrError as e:
                self.get_logger().warning(f'dropping malformed cmd_vel: {e}',
                                          throttle_duration_sec=WARN_PERIOD)
                continue
            now = receive_time_ns(rx, now_ns, system) * 1e-9
            if stamped:
                self._on_stamped_command(stamp, v, now)
            else:
                self._on_command(v, now)

    def _settle_inputs(self) -> None:
        """
        Do what the command did not wait for: the joint states' odometry and warnings.

        Every joint_states message taken since the last call, in arrival order: a dropped
        one is warned about, a good one is integrated by the odometry (as if it had been
        taken alone, so the odometry is the same as when each is integrated on arrival).
        """
        pending, self._js_pending = self._js_pending, []
        for item in pending:
            if item[2] is None:
                self.js_check.judge(item, self.cfg.geometry)
            if isinstance(item[2], Exception):
                self._drop_joint_states(item[2])
            elif isinstance(item[2], cdr.JointSample):
                self._integrate_odometry(item[2], item[1])

    def _on_stamped_command(self, stamp_msg, v, now: float) -> None:
        stamp = stamp_msg[0] + 1e-9 * stamp_msg[1]
        if not self.gate.in_order(stamp, now):
            self.stats['stale_cmd'] += 1
            self.get_logger().warning(
                f'ignoring cmd_vel stamped {stamp:.3f} s: not newer than the command taken '
                f'({self.gate.cmd_stamp:.3f} s; out of order or a duplicate)',
                throttle_duration_sec=WARN_PERIOD)
            return
        self._on_command(v, now, stamp)

    def _on_command(self, v, now: float, stamp: Optional[float] = None) -> None:
        """Take a command (vx, vy, w) received at ``now`` (stamped: ``stamp``) [s]."""
        if not self.gate.command(v, now, stamp):
            self.stats['nonfinite_cmd'] += 1
            self.get_logger().warning(
                f'ignoring non-finite cmd_vel {v}; the last good command times out after '
                f'{self.cfg.cmd_vel_timeout} s', throttle_duration_sec=WARN_PERIOD)

    def _drop_joint_states(self, e: Exception) -> None:
        self.stats['malformed_js'] += 1
        self.get_logger().warning(f'dropping malformed joint_states: {e}',
                                  throttle_duration_sec=WARN_PERIOD)

    def _feedback(self, js: cdr.JointSample, received_ns: int) -> None:
        """Take a good joint_states message as the feedback (the newest good one)."""
        n = self.n
        self.gate.feedback(received_ns * 1e-9)
        self.fb_fresh = True
        self.fb_steer = np.array(js.position[:n])
        vel = np.array(js.velocity)
        self.fb_rates = vel[:n], vel[n:]

    def _integrate_odometry(self, js: cdr.JointSample, received_ns: int) -> None:
        """Integrate one good joint_states message by the odometry (in arrival order)."""
        n = self.n
        pos, vel = np.array(js.position), np.array(js.velocity)
        stamp_msg = js.sec, js.nanosec
        stamp = js.sec + 1e-9 * js.nanosec
        if stamp <= 0.0:                  # unstamped: the receive time
            stamp = received_ns * 1e-9
            stamp_msg = cdr.stamp_of_ns(received_ns)
        dt = 0.0 if self.fb_stamp is None else stamp - self.fb_stamp
        if not 0.0 < dt <= ODOM_MAX_GAP:  # first, repeated, reordered or after a long gap
            dt = 0.0
        if self.fb_stamp is None or stamp > self.fb_stamp:
            self.odom_due, self.fb_stamp_msg = True, stamp_msg
        self.fb_stamp = stamp if self.fb_stamp is None else max(stamp, self.fb_stamp)
        self.odometry.update(pos[:n], vel[:n], vel[n:], dt)

    def _on_estop(self, msg: Bool, now: float) -> None:
        for level, text in self.gate.set_estop(msg.data, now):
            self._log(level, text)

    def _on_reset_odometry(self, request, response):
        # published with the next joint_states: an odom (and a transform) now would carry
        # the stamp of the last one with another pose, which tf refuses as repeated data
        self._settle_inputs()           # what arrived before the reset is integrated first
        self.odometry.reset()
        self.get_logger().info('odometry reset to the origin')
        return response

    def _log(self, level: str, text: str) -> None:
        # one call site per severity: rclpy refuses a call site whose severity changes
        if level == 'warning':
            self.get_logger().warning(text)
        else:
            self.get_logger().info(text)

    # ------------------------------------------------------------ exit
    def request_exit(self, immediate: bool = False) -> bool:
        """Start the exit sequence; return False if there is none (``hold_on_exit`` off)."""
        if not self.own['hold_on_exit']:
            return False
        self.get_logger().info('exiting: braking, then a final hold')
        self.gate.request_exit(self._now(), immediate)
        return True

    def finish_now(self) -> None:
        """Publish the final hold at once and end (a second signal, or a timeout)."""
        if not self.finished:
            self._take_inputs(self.get_clock().now().nanoseconds)   # the latest angles
            self._final_hold()
            self._settle_inputs()

    def _final_hold(self) -> None:
        self.finished = True
        if self.gate.fb_time is None:
            return                      # no angle known: nothing to hold
        self._send(self.fb_steer.copy(), np.zeros(self.n), np.zeros(self.n))
        self.get_logger().info('final hold published: drive rates 0, steering at the '
                               'measured angles')
        for pub in self.output.pubs:
            try:
                pub.wait_for_all_acked(Duration(seconds=0.5))
            except Exception:           # best effort: the hold was published
                pass

    # ------------------------------------------------------------ control period
    def _tick(self) -> None:
        if self.finished:
            return
        now_ns = self.get_clock().now().nanoseconds
        now = now_ns * 1e-9
        tick = self.timeline.tick(now)
        held = self.resync.held_up(tick)
        if held:
            # beyond the catch-up bound the plan would lag the clock, and the drivers did
            # whatever they do without setpoints: nothing is sent until the controller
            # restarts from joint_states received after this tick
            self.get_logger().warning(
                f'held up {tick.stall:.3f} s, beyond the catch-up bound ({MAX_CATCH_UP} s): '
                f'restarting from the measured wheel state with the next joint_states')
        elif not tick.late:
            try:
                self._take_inputs(now_ns)
                self._control(now, tick)
            finally:
                self._settle_inputs()
                self.collector.after_tick()     # (after the publish: the command is out)
            return
        # A late tick (the process was held up) stands for the periods that passed: they
        # are caught up with the inputs they had. The messages sent meanwhile are newer
        # than those periods, and the middleware, held up too, stamped them only now: they
        # are taken after this tick, for the next one (the gate does not count the stall
        # in the inputs' ages).
        try:
            if not held:
                self._control(now, tick)
        finally:
            self._take_inputs(self.get_clock().now().nanoseconds)
            self.fb_fresh = self.fb_fresh and not held
            self._settle_inputs()
            self.collector.after_tick()

    def _control(self, now: float, tick) -> None:
        """Run one control period (``tick`` says how many it stands for) and publish."""
        self.grid_time = self.timeline.grid
        d = self.gate.step(now, self.ctrl.at_rest, self.last_sr, self.last_dr,
                           grace=tick.stall)
        for level, text in d.events:
            self._log(level, text)
        if d.action == gt.WAIT:
            self.grid_time = None
            self.get_logger().warning('waiting for the first valid joint_states: no '
                                      'joint_command until then',
                                      throttle_duration_sec=WARN_PERIOD)
            return
        if d.action == gt.FINAL:
            self._final_hold()
            return
        if not d.feedback_ok:
            self.get_logger().warning(f'no valid joint_states for '
                                      f'{self.gate.feedback_age(now):.3f} s',
                                      throttle_duration_sec=WARN_PERIOD)
        if d.action == gt.HOLD:
            if self.hold_steer is None:
                self.hold_steer = self.fb_steer.copy()
                self.plan_steer = None
            self._track(self.hold_steer)
            self._send(self.hold_steer, np.zeros(self.n), np.zeros(self.n))
        elif d.action == gt.BRAKE:
            steer = self.fb_steer if self.last_steer is None else self.last_steer
            steer = steer + self.cfg.period * d.steer_rate
            self._send(steer, d.steer_rate, d.drive_rate)
        else:
            self.hold_steer = None
            if self._resynced(d):
                self._run(d, tick)
            else:                       # waiting for fresh joint_states: nothing sent
                self.grid_time = None
        # the command is out: now what it did not wait for (odometry, odom and /tf)
        self._settle_inputs()
        if d.feedback_ok and self.odom_due:
            self._publish_odom()

    def _resynced(self, d: gt.Decision) -> bool:
        """Restart from the wheels after a long hold-up; False: wait for joint_states."""
        fresh, self.fb_fresh = self.fb_fresh, False
        step = self.resync.step(fresh, d.feedback_ok)
        if step == RESTART:             # the plan lags the clock: go on from the wheels
            self.ctrl.reset(self.fb_steer, *self.fb_rates)
            self.plan_steer, d.reset = None, False      # (restarted: from the motion)
            self.get_logger().info('restarted from the measured wheel state after a '
                                   f'hold-up of {self.resync.stall:.3f} s')
        return step != WAIT

    def _run(self, d: gt.Decision, tick) -> None:
        """Run the controller for the periods ``tick`` stands for, and publish."""
        if d.reset:
            # a fresh node (nothing sent yet, e.g. restarted while the base still rolls
            # on the last setpoints) starts from the measured motion; later restarts
            # follow a stop or a hold this node sent, and go on from its zero rates
            rates = self.fb_rates if self.last_steer is None else (None, None)
            self.ctrl.reset(self.fb_steer, *rates)
            self.plan_steer = None
        if tick.periods > 1:            # a late tick: catch up the periods that elapsed;
            # the angles planned for now are those of the period before the last
            prev = advance(self.ctrl, d.twist, d.feedback_ok, tick.periods - 1)
            self.plan_steer = np.array(prev.command.steer, dtype=float)
        out = self.ctrl.update(d.twist, d.feedback_ok)
        if out.limited:
            self.stats['limited'] += 1
            self.get_logger().warning(
                f'cmd_vel {tuple(round(x, 3) for x in self.gate.cmd)} is beyond the '
                f'limits: scaled down, direction kept', throttle_duration_sec=WARN_PERIOD)
        self._publish_command(out.command)
        self.last_out = out
        self.stats['solve_ms'].append(out.solve_ms)
        self.stats['min_clearance'] = min(self.stats['min_clearance'], out.clearance)
        self.stats['min_scale'] = min(self.stats['min_scale'], out.scale)

    def _track(self, planned: np.ndarray) -> None:
        """Note the steer tracking error: the measured angles against the planned ones."""
        if self.gate.fb_time is None:
            return
        err = float(np.abs(angle_error(planned, self.fb_steer,
                                       not self.cfg.geometry.has_steer_limits)).max())
        self.stats['steer_error'] = err
        self.stats['steer_error_max'] = max(self.stats['steer_error_max'], err)
        if err > self.own['steer_error_warning']:
            self.get_logger().warning(
                f'steer tracking error {err:.3f} rad (measured vs planned angle) above '
                f'steer_error_warning ({self.own["steer_error_warning"]} rad)',
                throttle_duration_sec=WARN_PERIOD)

    def _publish_command(self, cmd) -> None:
        steer, sr, dr = (np.asarray(a, dtype=float) for a in (cmd.steer, cmd.steer_rate,
                                                              cmd.drive_rate))
        if not (np.all(np.isfinite(steer)) and np.all(np.isfinite(sr))
                and np.all(np.isfinite(dr))):
            self.get_logger().error(f'non-finite setpoint {cmd}: publishing a hold instead')
            steer = self.fb_steer.copy() if self.last_steer is None else self.last_steer
            sr, dr = np.zeros(self.n), np.zeros(self.n)
            self.ctrl.reset(self.fb_steer)
        # the angles the wheels should be at now: those planned one period ago
        now = planned_now(self.plan_steer, steer, sr, self.cfg.period)
        self.plan_steer = steer
        if self.closed_loop:
            lim, g = self.cfg.limits, self.cfg.geometry
            loop = close_steer_loop(
                now, sr, dr, self.fb_steer, self.own['steer_position_gain'], g.f,
                SteerLoopLimits(RATE_MARGIN * lim.steer_rate, RATE_MARGIN * lim.drive_rate,
                                ACC_MARGIN * lim.steer_acc, ACC_MARGIN * lim.drive_acc,
                                self.cfg.period),
                self.last_sr, self.last_dr, wrap_angles=not g.has_steer_limits)
            sr, dr = loop.steer_rate, loop.drive_rate
        self._send(steer, sr, dr)
        self._track(now)                # (after the publish: the command does not need it)

    def _send(self, steer: np.ndarray, sr: np.ndarray, dr: np.ndarray) -> None:
        """Publish setpoints in the output mode (velocity modes send no positions)."""
        stamp = self._stamp()
        self.last_steer, self.last_sr, self.last_dr = steer, sr, dr
        self.output.send(stamp, steer, sr, dr)

    def _stamp(self):
        """Return the stamp (sec, nanosec) of this period's setpoints: the tick's grid time."""
        grid, self.grid_time = self.grid_time, None
        if grid is None:                  # not from a tick (the final hold): the clock
            return cdr.stamp_of_ns(self.get_clock().now().nanoseconds)
        return cdr.stamp_of_ns(int(round(grid * 1e9)))

    def _publish_odom(self) -> None:
        """Publish odom (and the odom -> base_link transform), stamped with the joint states."""
        self.odom_due = False
        self.odom_out.publish(self.odometry, self.fb_stamp_msg, self.own,
                              self.cfg.geometry.d_max)

    # ------------------------------------------------------------ diagnostics
    def _reset_stats(self) -> None:
        self.stats = {'solve_ms': [], 'limited': 0, 'nonfinite_cmd': 0, 'malformed_js': 0,
                      'stale_cmd': 0,
                      'min_clearance': math.inf, 'min_scale': 1.0,
                      'steer_error': getattr(self, 'stats', {}).get('steer_error', math.nan),
                      'steer_error_max': 0.0}

    def _diagnostics(self) -> None:
        self.diag_pub.publish(diagnostics_message(self))
        self._reset_stats()


def main(argv=None) -> None:
    """Console script ``mpc_controller``."""
    common.end_process(common.run(ControllerNode, NODE_NAME, USAGE, argv))


if __name__ == '__main__':
    main()
