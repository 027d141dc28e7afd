"""
The ``mock_plant`` node: the core's ``Plant`` (8 actuators and the base) over ROS.

``command_interface`` says which kind of driver it behaves like:

- ``joint_state``: subscribes ``joint_command`` (the controller's convention: steer targets
  as positions, NaN for drive joints, rates as velocities; an empty position list or a NaN
  steer position means "follow the rate").
- ``velocity``: the same topic, but a driver in velocity mode: positions are ignored (NaN
  or anything), the eight velocities are realised, the steer rates plus ``steer_rate_bias``.
- ``forward_controllers``: two ``std_msgs/Float64MultiArray`` topics as ros2_control's
  forward command controllers take them, ``steer_command_topic`` and
  ``drive_command_topic``, one value per wheel in wheel order each; ``steer_interface``
  says whether the steer values are positions or rates (rates get ``steer_rate_bias``).
  Each keeps its last command, as those controllers do.

The node steps the plant at ``rate`` on the node clock (so ``use_sim_time`` works) and
publishes ``joint_states`` (positions and velocities of the 8 joints, with optional
measurement noise) and ``ground_truth/odom`` (true pose and body twist). Malformed commands
are dropped with a throttled warning; the plant keeps the last good one. The plant itself
limits rates and accelerations, whatever it is sent.

When the machine holds the process up, its timer fires once, late: that call steps the
plant by every period that elapsed (``pipeline.timeline``, at most 0.3 s' worth), with the
last command held meanwhile as a driver does, so the simulated base keeps to the clock.
"""

import dataclasses
import math

from nav_msgs.msg import Odometry as OdometryMsg
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from . import common
from ..config import coerce, config_from_dict, ParamError, PARAMS, ParamSpec
from ..model.mujoco.plant import MujocoUnavailable, PLANT_MODELS
from ..model.plant import PositionSetpoints
from ..model.plants import make_plant
from ..pipeline.timeline import Timeline

NODE_NAME = 'mock_plant'
COMMAND_INTERFACES = ('joint_state', 'velocity', 'forward_controllers')
STEER_INTERFACES = ('position', 'velocity')
QOS_DEPTH = 10
WARN_PERIOD = 2.0

# The plant is hardware: geometry and limits come from the shared (/**) section, read-only.
CORE_PARAMS = tuple(dataclasses.replace(p, read_only=True) for p in PARAMS
                    if (p.read_only and p.name != 'period') or p.name.startswith('max_'))
OWN_PARAMS = (
    ParamSpec('rate', 100.0, 'Plant step rate [Hz] (joint_states and ground_truth/odom).',
              1.0, 2000.0, read_only=True),
    ParamSpec('transport_delay', 0.01, 'Delay before a command takes effect [s].', 0.0, 1.0,
              read_only=True),
    ParamSpec('start_x', 0.0, 'Start pose x [m].', -1e6, 1e6, read_only=True),
    ParamSpec('start_y', 0.0, 'Start pose y [m].', -1e6, 1e6, read_only=True),
    ParamSpec('start_yaw', 0.0, 'Start pose yaw [rad].', -100.0, 100.0, read_only=True),
    ParamSpec('initial_steer', [0.0, 0.0, 0.0, 0.0],
              'Steer angle of each wheel at start [rad], in wheel order.', read_only=True),
    ParamSpec('noise_steer', 0.0, 'Std dev of the measured steer angles [rad].', 0.0, 1.0,
              read_only=True),
    ParamSpec('noise_rate', 0.0, 'Std dev of the measured joint rates [rad/s].', 0.0, 10.0,
              read_only=True),
    ParamSpec('noise_seed', 0, 'Seed of the measurement noise.', 0, 2 ** 31 - 1,
              read_only=True),
    ParamSpec('steer_position_gain', 10.0,
              'Steer actuators: rate added per rad of position error [1/s].', 0.0, 1000.0,
              read_only=True),
    ParamSpec('plant_model', 'kinematic',
              'Plant model: kinematic (rates, delay, coupling) or mujoco (physics: contacts, '
              'suspension, modelled drivers; needs the mujoco package).', read_only=True,
              choices=PLANT_MODELS),
    ParamSpec('ground_truth_frame', 'odom', 'Frame id of ground_truth/odom.', read_only=True),
    ParamSpec('ground_truth_child_frame', 'base_link',
              'Child frame id of ground_truth/odom.', read_only=True),
    ParamSpec('command_interface', 'joint_state',
              'Driver kind: joint_state (steer positions and rates on joint_command), '
              'velocity (the rates on joint_command only, positions ignored), '
              'forward_controllers (two Float64MultiArray topics).', read_only=True,
              choices=COMMAND_INTERFACES),
    ParamSpec('steer_command_topic', 'steer_controller/commands',
              'forward_controllers: topic of the steer values (one per wheel).',
              read_only=True),
    ParamSpec('drive_command_topic', 'drive_controller/commands',
              'forward_controllers: topic of the drive rates [rad/s] (one per wheel).',
              read_only=True),
    ParamSpec('steer_interface', 'position',
              'forward_controllers: the steer values are positions [rad] or velocities '
              '[rad/s].', read_only=True, choices=STEER_INTERFACES),
    ParamSpec('steer_rate_bias', [0.0, 0.0, 0.0, 0.0],
              'Velocity interfaces: rate added to each commanded steer rate [rad/s] (an '
              'uncalibrated velocity loop), in wheel order.', -10.0, 10.0, read_only=True),
)

USAGE = f"""usage: mock_plant [--help] [--ros-args ...]

ROS 2 node {NODE_NAME!r}: simulated wheel modules and base for cob_mpc_base (rate and
acceleration limits, transport delay, steer/drive coupling, base motion).

Subscribes (command_interface joint_state or velocity)
            joint_command      sensor_msgs/JointState (joint_state: steer targets, NaN drive
                               positions, rates as velocities; velocity: the eight rates,
                               positions ignored)
Subscribes (command_interface forward_controllers)
            steer_controller/commands  std_msgs/Float64MultiArray, one value per wheel:
                               steer positions or rates (steer_interface)
            drive_controller/commands  std_msgs/Float64MultiArray, drive rates per wheel
Publishes   joint_states       sensor_msgs/JointState at `rate`: positions and velocities
            ground_truth/odom  nav_msgs/Odometry: true pose and body twist

Examples:
  mock_plant --ros-args --params-file config/cob3.yaml -p initial_steer:="[0.5, 0.0, 0.0, 0.0]"
  mock_plant --ros-args --params-file config/cob3.yaml -p command_interface:=forward_controllers \\
      -p steer_interface:=velocity -p steer_rate_bias:="[0.05, -0.05, 0.05, -0.05]"

Parameters (all read-only; geometry and limits from the /** section of the parameter file):
""" + '\n'.join(f'  {p.name} (default {p.default!r}): {p.description}' for p in OWN_PARAMS) + \
    '\n  ' + ', '.join(p.name for p in CORE_PARAMS)


class PlantNode(Node):
    """ROS 2 wrapper of ``Plant``."""

    def __init__(self, parameter_overrides=None):
        super().__init__(NODE_NAME, parameter_overrides=parameter_overrides)
        try:
            self.cfg = config_from_dict(common.declare(self, CORE_PARAMS))
        except ParamError as e:
            raise common.StartupError(str(e)) from None
        p = common.declare(self, OWN_PARAMS)
        try:
            p = {spec.name: coerce(spec, p[spec.name]) for spec in OWN_PARAMS}
            for key in ('steer_command_topic', 'drive_command_topic'):
                common.non_empty(key, p[key])
        except ParamError as e:
            raise common.StartupError(str(e)) from None
        g = self.cfg.geometry
        self.n, self.joints = g.n, g.joint_names
        for key in ('initial_steer', 'steer_rate_bias'):
            if len(p[key]) != g.n:
                raise common.StartupError(f'{key} needs {g.n} values, got {p[key]}')
        self.frames = p['ground_truth_frame'], p['ground_truth_child_frame']
        self.interface = p['command_interface']
        forward = self.interface == 'forward_controllers'
        self.steer_positions = forward and p['steer_interface'] == 'position'
        # the plant's own interface: position targets with rates, or rates only
        plant_interface = 'joint_state' if self.interface == 'joint_state' or \
            self.steer_positions else 'velocity'
        # the node publishes no floor figures: it does not keep them (they grow per period)
        extra = {'record': False} if p['plant_model'] == 'mujoco' else {}
        try:
            self.plant = make_plant(
                p['plant_model'], g, self.cfg.limits, dt=1.0 / p['rate'],
                delay=p['transport_delay'], pose=(p['start_x'], p['start_y'], p['start_yaw']),
                steer=p['initial_steer'], position_gain=p['steer_position_gain'],
                noise_steer=p['noise_steer'], noise_rate=p['noise_rate'], seed=p['noise_seed'],
                command_interface=plant_interface, steer_rate_bias=p['steer_rate_bias'],
                **extra)
        except MujocoUnavailable as e:
            raise common.StartupError(f'plant_model mujoco: {e}') from None
        except ValueError as e:
            raise common.StartupError(f'parameter plant_model: {e}') from None
        if forward:
            # the last command of each controller, merged into one setpoint per plant step
            self.steer_cmd = list(p['initial_steer']) if self.steer_positions else [0.0] * g.n
            self.drive_cmd = [0.0] * g.n
            self.setpoints = PositionSetpoints(p['initial_steer'])
            self.steer_seen, self.steer_interval = None, math.inf
            self.steer_new = self.pending = False
            self.create_subscription(Float64MultiArray, p['steer_command_topic'],
                                     self._on_steer, QOS_DEPTH)
            self.create_subscription(Float64MultiArray, p['drive_command_topic'],
                                     self._on_drive, QOS_DEPTH)
        else:
            self.create_subscription(JointState, 'joint_command', self._on_command, QOS_DEPTH)
        self.js_pub = self.create_publisher(JointState, 'joint_states', QOS_DEPTH)
        self.gt_pub = self.create_publisher(OdometryMsg, 'ground_truth/odom', QOS_DEPTH)
        self.timeline = Timeline(1.0 / p['rate'])
        self.create_timer(1.0 / p['rate'], self._tick)
        how = self.interface
        if forward:
            how += (f' (steer {p["steer_interface"]} on {p["steer_command_topic"]}, '
                    f'drive velocity on {p["drive_command_topic"]})')
        if plant_interface == 'velocity' and any(p['steer_rate_bias']):
            how += f', steer rate bias {p["steer_rate_bias"]} rad/s'
        elif any(p['steer_rate_bias']):
            how += ', steer_rate_bias ignored (position interface)'
        self.get_logger().info(f'{p["plant_model"]} plant at {p["rate"]:g} Hz, delay '
                               f'{p["transport_delay"]} s, steer {p["initial_steer"]}, '
                               f'interface {how}')

    def _on_command(self, msg: JointState) -> None:
        n = self.n
        try:
            pos, vel = common.read_joint_state(msg, self.joints, position_optional=True)
            if self.interface == 'velocity':        # a velocity-mode driver: rates only
                pos = np.full(2 * n, np.nan)
            if np.any(np.isinf(pos[:n])) or not np.all(np.isfinite(vel)):
                raise common.JointStateError('non-finite rates or infinite steer targets')
            if not self.plant.command(pos[:n], vel[:n], vel[n:]):
                raise common.JointStateError('refused by the plant')
        except common.JointStateError as e:
            self.get_logger().warning(f'ignoring malformed joint_command ({e}): holding the '
                                      f'last good command', throttle_duration_sec=WARN_PERIOD)

    def _read_array(self, msg: Float64MultiArray):
        """Return (the n values of a forward controller's command or None, why not)."""
        data = [float(v) for v in msg.data]
        if len(data) != self.n:
            return None, f'{len(data)} values for {self.n} wheels'
        if not all(map(math.isfinite, data)):
            return None, 'non-finite values'
        return data, ''

    def _on_steer(self, msg: Float64MultiArray) -> None:
        data, why = self._read_array(msg)
        if data is None:        # (one warning line per topic: rclpy throttles per call site)
            self.get_logger().warning(f'ignoring malformed steer command ({why}): holding the '
                                      f'last good command', throttle_duration_sec=WARN_PERIOD)
            return
        if self.steer_positions:
            now = self.get_clock().now().nanoseconds * 1e-9
            self.steer_interval = math.inf if self.steer_seen is None else now - self.steer_seen
            self.steer_seen, self.steer_new = now, True
        self.steer_cmd, self.pending = data, True

    def _on_drive(self, msg: Float64MultiArray) -> None:
        data, why = self._read_array(msg)
        if data is None:
            self.get_logger().warning(f'ignoring malformed drive command ({why}): holding the '
                                      f'last good command', throttle_duration_sec=WARN_PERIOD)
            return
        self.drive_cmd, self.pending = data, True

    def _forward(self) -> None:
        """Hand the controllers' latest commands to the plant as one setpoint."""
        if self.steer_positions:
            # positions only: interpolated between setpoints and held, as a servo drive does
            # (a setpoint every step, so it stops exactly at the last one)
            t = self.plant.t
            if self.steer_new:
                self.setpoints.take(self.steer_cmd, t, self.steer_interval)
                self.steer_new = False
            steer, rate = self.setpoints.command(t, self.plant.dt)
            self.plant.command_lists(steer, rate, self.drive_cmd)
        elif self.pending:
            self.plant.command_lists([math.nan] * self.n, self.steer_cmd, self.drive_cmd)
        self.pending = False

    def _tick(self) -> None:
        now = self.get_clock().now()
        forward = self.interface == 'forward_controllers'
        # one step per period that elapsed (more than one after a stall of the process)
        for _ in range(self.timeline.tick(now.nanoseconds * 1e-9).periods):
            if forward:
                self._forward()
            st = self.plant.step()
        stamp = now.to_msg()
        self.js_pub.publish(common.joint_state_msg(stamp, self.joints,
                                                   np.r_[st.steer, st.drive_pos],
                                                   np.r_[st.steer_rate, st.drive_rate]))
        self.gt_pub.publish(common.odometry_msg(stamp, *self.frames, self.plant.pose,
                                                self.plant.twist))


def main(argv=None) -> None:
    """Console script ``mock_plant``."""
    raise SystemExit(common.run(PlantNode, NODE_NAME, USAGE, argv))


if __name__ == '__main__':
    main()
