"""
The ``mpc_controller`` node: cmd_vel and measured joint states in, wheel setpoints out.

A thin adapter around ``pipeline.BaseController``: every period (timer on the node clock,
so ``use_sim_time`` works) it passes the latest valid command (or None once it is older than
``cmd_vel_timeout``) and whether the feedback is fresh to ``BaseController.update`` and
publishes the result as ``joint_command``. Odometry comes from the measured joint states
through the core's ``Odometry``; ``/diagnostics`` reports the controller's health.

Behaviour at the edges (each one tested in test/test_nodes_*.py):

- Start-up: nothing is published on ``joint_command`` until the first valid ``joint_states``
  arrives. Before that no steer angle is known, and any position target (0 or otherwise)
  would turn the wheels of a position-controlled driver; silence is what a driver's own
  watchdog handles. A throttled warning and /diagnostics (ERROR) say what is missing. The
  first valid message resets the controller to the measured steer angles, and the core
  aligns wheels that disagree with one ICM before any drive motion.
- ``joint_states`` stale (older than ``joint_state_timeout``) or only malformed (wrong
  lengths, unknown or missing joint names, non-finite values; extra joints are fine): the
  controller runs with ``feedback_ok=False``, i.e. brings the base to rest within the limits
  and holds the steering. Malformed messages are dropped one by one, so a bad publisher
  beside a good one does not make the good feedback look stale. When good feedback returns
  with the base at rest, the controller restarts from the measured angles.
- ``cmd_vel`` with NaN/Inf is ignored (throttled warning); the last good command ages out.
  A command the drives cannot follow is scaled down by the core keeping its direction
  (throttled warning).
- ``joint_command`` never carries a non-finite value except the NaN drive positions: a
  non-finite setpoint (which the core guarantees not to produce) is replaced by a hold at
  the last published steer angles with zero rates, and logged as an error.
"""

import math
from typing import Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry as OdometryMsg
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import JointState

from . import common
from ..config import config_from_dict, PARAM_BY_NAME, ParamError, PARAMS, ParamSpec
from ..icm.registry import make_icm_controller
from ..model.odometry import Odometry
from ..pipeline.controller import BaseController
from ..pipeline.timeline import advance, Timeline

NODE_NAME = 'mpc_controller'
QOS_DEPTH = 10
HUGE_TWIST = 1e3          # components beyond this are scaled down first (no float overflow)
POSE_VARIANCE = (1e-3, 1e-3, 1e-3)   # odom pose covariance diagonal (x, y, yaw)
TWIST_STD = 0.01          # odom twist standard deviation [m/s] on top of the fit residual
WARN_PERIOD = 2.0         # [s] between repeats of a throttled warning
ODOM_MAX_GAP = 0.5        # [s] joint_states further apart are not integrated across

OWN_PARAMS = (
    ParamSpec('use_stamped_cmd_vel', False,
              'Subscribe cmd_vel as geometry_msgs/TwistStamped instead of Twist.',
              read_only=True),
    ParamSpec('odom_frame', 'odom', 'Frame id of odom (header.frame_id).'),
    ParamSpec('base_frame', 'base_link', 'Frame id of the base (odom child_frame_id).'),
    ParamSpec('publish_odom', True, 'Publish odom from the measured joint states.'),
    ParamSpec('joint_state_timeout', 0.1,
              'joint_states older than this [s] count as lost: the base is stopped.',
              0.0, 10.0, lo_open=True),
    ParamSpec('diagnostics_period', 1.0, 'Period of /diagnostics [s].', 0.05, 60.0,
              read_only=True),
)
OWN_BY_NAME = {p.name: p for p in OWN_PARAMS}

USAGE = f"""usage: mpc_controller [--help] [--ros-args ...]

ROS 2 node {NODE_NAME!r}: the ICM-space base controller of cob_mpc_base.

Subscribes  cmd_vel        geometry_msgs/Twist (TwistStamped if use_stamped_cmd_vel)
            joint_states   sensor_msgs/JointState, measured (extra joints are ignored)
Publishes   joint_command  sensor_msgs/JointState every `period`: steer joints then drive
                           joints; position = steer targets (NaN for drive joints),
                           velocity = steer rates then drive rates, effort empty
            odom           nav_msgs/Odometry from the measured joint states
            /diagnostics   diagnostic_msgs/DiagnosticArray every diagnostics_period

Examples:
  mpc_controller --ros-args --params-file config/cob3.yaml -p controller:=pf
  mpc_controller --ros-args -r __ns:=/base -r cmd_vel:=/nav/cmd_vel

Node parameters:
""" + '\n'.join(f'  {p.name} (default {p.default!r}): {p.description}' for p in OWN_PARAMS) + """

Core parameters (geometry read-only; the rest can change at run time, validated first):
""" + '\n'.join(f'  {p.name} (default {p.default!r}): {p.description}' for p in PARAMS)


def _age(now: Time, then: Optional[Time]) -> float:
    """Seconds from ``then`` to ``now``; inf if never."""
    return math.inf if then is None else (now - then).nanoseconds * 1e-9


class ControllerNode(Node):
    """ROS 2 wrapper of ``BaseController``."""

    def __init__(self, parameter_overrides=None):
        super().__init__(NODE_NAME, parameter_overrides=parameter_overrides)
        self.cfg = self._config(common.declare(self, PARAMS))
        self.own = common.declare(self, OWN_PARAMS)
        try:
            self.ctrl = BaseController(self.cfg)
        except Exception as e:
            raise common.StartupError(f'controller {self.cfg.controller!r} cannot be built: '
                                      f'{e}') from None
        self.timeline = Timeline(self.cfg.period)
        g = self.cfg.geometry
        self.n, self.joints = g.n, g.joint_names
        self.odometry = Odometry(g)
        self.pose_cov = common.planar_covariance(*POSE_VARIANCE)
        # feedback
        self.fb_time: Optional[Time] = None      # receive time of the last valid joint_states
        self.fb_steer = np.zeros(self.n)
        self.fb_stamp: Optional[float] = None    # its header stamp [s], for odometry
        self.fb_lost = False
        self.need_reset = True                   # restart from the measured angles when at rest
        # command
        self.cmd = (0.0, 0.0, 0.0)
        self.cmd_time: Optional[Time] = None
        self.cmd_fresh = False
        self.last_steer: Optional[np.ndarray] = None   # last published steer targets
        self.last_out = None
        self._reset_stats()

        if self.own['use_stamped_cmd_vel']:
            self.create_subscription(TwistStamped, 'cmd_vel',
                                     lambda m: self._on_command(m.twist), QOS_DEPTH)
        else:
            self.create_subscription(Twist, 'cmd_vel', self._on_command, QOS_DEPTH)
        self.create_subscription(JointState, 'joint_states', self._on_joint_states, QOS_DEPTH)
        self.cmd_pub = self.create_publisher(JointState, 'joint_command', QOS_DEPTH)
        self.odom_pub = self.create_publisher(OdometryMsg, 'odom', QOS_DEPTH)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', QOS_DEPTH)
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        self.create_timer(self.cfg.period, self._tick)
        self.create_timer(self.own['diagnostics_period'], self._diagnostics)
        self.get_logger().info(
            f'controller {self.cfg.controller!r}, period {self.cfg.period * 1e3:.0f} ms, '
            f'cmd_vel_timeout {self.cfg.cmd_vel_timeout} s; waiting for joint_states')

    # ------------------------------------------------------------ parameters
    @staticmethod
    def _config(vals):
        try:
            return config_from_dict(vals)
        except ParamError as e:
            raise common.StartupError(str(e)) from None

    def _validate(self, params) -> SetParametersResult:
        """Accept a change only if the whole configuration stays valid; say why not."""
        try:
            own = common.check_changes(params, OWN_BY_NAME)
            for key in ('odom_frame', 'base_frame'):
                if key in own:
                    common.non_empty(key, own[key])
            core = common.check_changes(params, PARAM_BY_NAME)
            if core:
                cfg = config_from_dict({**self.cfg.values, **core})
                if cfg.controller != self.cfg.controller:
                    make_icm_controller(cfg)
        except ParamError as e:
            return SetParametersResult(successful=False, reason=str(e))
        except Exception as e:      # a controller that cannot be built
            return SetParametersResult(successful=False, reason=f'controller cannot be built: '
                                                                f'{e}')
        return SetParametersResult(successful=True)

    def _apply(self, params) -> None:
        names = [p.name for p in params]
        if any(n in PARAM_BY_NAME for n in names):
            self.cfg = config_from_dict(common.values(self, PARAMS))
            self.ctrl.set_config(self.cfg)
        if any(n in OWN_BY_NAME for n in names):
            self.own = common.values(self, OWN_PARAMS)
        changed = [n for n in names if n in PARAM_BY_NAME or n in OWN_BY_NAME]
        if changed:
            self.get_logger().info('parameters changed: ' + ', '.join(
                f'{p.name}={p.value!r}' for p in params if p.name in changed))

    # ------------------------------------------------------------ inputs
    def _on_command(self, t: Twist) -> None:
        v = (t.linear.x, t.linear.y, t.angular.z)
        if not all(math.isfinite(x) for x in v):
            self.stats['nonfinite_cmd'] += 1
            self.get_logger().warning(
                f'ignoring non-finite cmd_vel {v}; the last good command times out after '
                f'{self.cfg.cmd_vel_timeout} s', throttle_duration_sec=WARN_PERIOD)
            return
        big = max(abs(x) for x in v)
        if big > HUGE_TWIST:            # way beyond any limit: same direction, no overflow
            v = tuple(x * (HUGE_TWIST / big) for x in v)
        self.cmd, self.cmd_time = v, self.get_clock().now()

    def _on_joint_states(self, msg: JointState) -> None:
        try:
            pos, vel = common.read_joint_state(msg, self.joints)
            if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))):
                raise common.JointStateError('non-finite values')
        except common.JointStateError as e:
            self.stats['malformed_js'] += 1
            self.get_logger().warning(f'dropping malformed joint_states: {e}',
                                      throttle_duration_sec=WARN_PERIOD)
            return
        n = self.n
        self.fb_time = self.get_clock().now()
        self.fb_steer = pos[:n]
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        if stamp <= 0.0:                  # unstamped: the receive time
            stamp = self.fb_time.nanoseconds * 1e-9
        dt = 0.0 if self.fb_stamp is None else stamp - self.fb_stamp
        if not 0.0 < dt <= ODOM_MAX_GAP:  # first, repeated, reordered or after a long gap
            dt = 0.0
        self.fb_stamp = stamp
        self.odometry.update(pos[:n], vel[:n], vel[n:], dt)

    # ------------------------------------------------------------ control period
    def _tick(self) -> None:
        now = self.get_clock().now()
        log = self.get_logger()
        if self.fb_time is None:
            log.warning('waiting for the first valid joint_states: no joint_command until then',
                        throttle_duration_sec=WARN_PERIOD)
            return
        tick = self.timeline.tick(now.nanoseconds * 1e-9)
        fb_age = tick.input_age(_age(now, self.fb_time))
        fb_ok = -self.cfg.period <= fb_age <= self.own['joint_state_timeout']
        if not fb_ok:
            if not self.fb_lost:
                log.warning(f'joint_states lost (last valid one {fb_age:.3f} s ago): stopping '
                            f'the base, steering held')
            self.fb_lost, self.need_reset = True, True
            log.warning(f'no valid joint_states for {fb_age:.3f} s',
                        throttle_duration_sec=WARN_PERIOD)
        elif self.fb_lost:
            self.fb_lost = False
            log.info('joint_states are back')
        if fb_ok and self.need_reset:
            self.need_reset = False
            if self.ctrl.at_rest:
                self.ctrl.reset(self.fb_steer)
        fresh = -self.cfg.period <= tick.input_age(_age(now, self.cmd_time)) \
            <= self.cfg.cmd_vel_timeout
        if self.cmd_fresh and not fresh:
            log.info(f'cmd_vel timed out ({self.cfg.cmd_vel_timeout} s): stopping')
        self.cmd_fresh = fresh
        out = advance(self.ctrl, self.cmd if fresh else None, fb_ok, tick.periods)
        if out.limited:
            self.stats['limited'] += 1
            log.warning(f'cmd_vel {tuple(round(x, 3) for x in self.cmd)} is beyond the limits: '
                        f'scaled down, direction kept', throttle_duration_sec=WARN_PERIOD)
        self._publish_command(now, out.command)
        self.last_out = out
        self.stats['solve_ms'].append(out.solve_ms)
        self.stats['min_clearance'] = min(self.stats['min_clearance'], out.clearance)
        self.stats['min_scale'] = min(self.stats['min_scale'], out.scale)
        if fb_ok and self.own['publish_odom']:
            self._publish_odom(now)

    def _publish_command(self, now: Time, cmd) -> None:
        steer, sr, dr = (np.asarray(a, dtype=float) for a in (cmd.steer, cmd.steer_rate,
                                                              cmd.drive_rate))
        if not (np.all(np.isfinite(steer)) and np.all(np.isfinite(sr))
                and np.all(np.isfinite(dr))):
            self.get_logger().error(f'non-finite setpoint {cmd}: publishing a hold instead')
            steer = self.fb_steer.copy() if self.last_steer is None else self.last_steer
            sr, dr = np.zeros(self.n), np.zeros(self.n)
            self.ctrl.reset(self.fb_steer)
        self.last_steer = steer
        position = np.r_[steer, np.full(self.n, np.nan)]
        self.cmd_pub.publish(common.joint_state_msg(now.to_msg(), self.joints, position,
                                                    np.r_[sr, dr]))

    def _publish_odom(self, now: Time) -> None:
        od = self.odometry
        s = TWIST_STD + od.residual
        tw_cov = common.planar_covariance(s * s, s * s, (s / self.cfg.geometry.d_max) ** 2)
        self.odom_pub.publish(common.odometry_msg(
            now.to_msg(), self.own['odom_frame'], self.own['base_frame'], od.pose, od.twist,
            self.pose_cov, tw_cov))

    # ------------------------------------------------------------ diagnostics
    def _reset_stats(self) -> None:
        self.stats = {'solve_ms': [], 'limited': 0, 'nonfinite_cmd': 0, 'malformed_js': 0,
                      'min_clearance': math.inf, 'min_scale': 1.0}

    def _diagnostics(self) -> None:
        now = self.get_clock().now()
        st, out = self.stats, self.last_out
        fb_age, cmd_age = _age(now, self.fb_time), _age(now, self.cmd_time)
        problems = []                 # (level, text)
        if self.fb_time is None:
            problems.append((DiagnosticStatus.ERROR, 'no valid joint_states received'))
        elif fb_age > self.own['joint_state_timeout']:
            problems.append((DiagnosticStatus.ERROR, f'joint_states stale ({fb_age:.2f} s)'))
        if st['malformed_js']:
            problems.append((DiagnosticStatus.WARN,
                             f'{st["malformed_js"]} malformed joint_states dropped'))
        if st['nonfinite_cmd']:
            problems.append((DiagnosticStatus.WARN,
                             f'{st["nonfinite_cmd"]} non-finite cmd_vel ignored'))
        if cmd_age > self.cfg.cmd_vel_timeout:
            problems.append((DiagnosticStatus.WARN, 'no cmd_vel' if self.cmd_time is None
                             else f'cmd_vel stale ({cmd_age:.2f} s): holding at rest'))
        if st['limited']:
            problems.append((DiagnosticStatus.WARN, 'cmd_vel beyond the limits: scaled down'))
        aligning = bool(out is not None and out.aligning)
        level = max((lv for lv, _ in problems), default=DiagnosticStatus.OK)
        message = '; '.join(t for _, t in problems) or ('aligning wheels' if aligning
                                                        else 'running')
        solve = np.asarray(st['solve_ms'])

        def num(x, fmt='.4g'):
            return 'inf' if not math.isfinite(x) else format(x, fmt)
        kv = {
            'controller': self.cfg.controller,
            'cycles': str(len(solve)),
            'solve_time_median_ms': num(float(np.median(solve))) if len(solve) else 'n/a',
            'solve_time_max_ms': num(float(solve.max())) if len(solve) else 'n/a',
            'singularity_clearance_min': num(st['min_clearance']),
            'singularity_clearance': num(out.clearance) if out else 'n/a',
            'desaturation_scale_min': num(st['min_scale']),
            'desaturation_scale': num(out.scale) if out else 'n/a',
            'limited': str(bool(out is not None and out.limited)),
            'limited_cycles': str(st['limited']),
            'cmd_age_s': num(cmd_age),
            'feedback_age_s': num(fb_age),
            'aligning': str(aligning),
            'malformed_joint_states': str(st['malformed_js']),
            'nonfinite_cmd_vel': str(st['nonfinite_cmd']),
            'odom_residual_mps': num(self.odometry.residual),
        }
        status = DiagnosticStatus(level=level,
                                  name=f'{self.get_fully_qualified_name()}: base controller',
                                  message=message, hardware_id='cob_mpc_base',
                                  values=[KeyValue(key=k, value=v) for k, v in kv.items()])
        arr = DiagnosticArray()
        arr.header.stamp = now.to_msg()
        arr.status = [status]
        self.diag_pub.publish(arr)
        self._reset_stats()


def main(argv=None) -> None:
    """Console script ``mpc_controller``."""
    raise SystemExit(common.run(ControllerNode, NODE_NAME, USAGE, argv))


if __name__ == '__main__':
    main()
