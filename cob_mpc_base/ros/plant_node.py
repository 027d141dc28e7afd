"""
The ``mock_plant`` node: the core's ``Plant`` (8 actuators and the base) over ROS.

Subscribes ``joint_command`` (the controller's convention: steer targets as positions, NaN
for drive joints, rates as velocities; an empty position list or a NaN steer position means
"follow the rate"), steps the plant at ``rate`` on the node clock (so ``use_sim_time``
works) and publishes ``joint_states`` (positions and velocities of the 8 joints, with
optional measurement noise) and ``ground_truth/odom`` (true pose and body twist). Malformed
commands are dropped with a throttled warning; the plant keeps the last good one. The plant
itself limits rates and accelerations, whatever it is sent.
"""

import dataclasses

from nav_msgs.msg import Odometry as OdometryMsg
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState

from . import common
from ..config import config_from_dict, ParamError, PARAMS, ParamSpec
from ..model.mujoco.plant import MujocoUnavailable, PLANT_MODELS
from ..sim.closed_loop import make_plant

NODE_NAME = 'mock_plant'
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
)

USAGE = f"""usage: mock_plant [--help] [--ros-args ...]

ROS 2 node {NODE_NAME!r}: simulated wheel modules and base for cob_mpc_base (rate and
acceleration limits, transport delay, steer/drive coupling, base motion).

Subscribes  joint_command      sensor_msgs/JointState (steer targets, NaN drive positions,
                               rates as velocities)
Publishes   joint_states       sensor_msgs/JointState at `rate`: positions and velocities
            ground_truth/odom  nav_msgs/Odometry: true pose and body twist

Example:
  mock_plant --ros-args --params-file config/cob3.yaml -p initial_steer:="[0.5, 0.0, 0.0, 0.0]"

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
        g = self.cfg.geometry
        self.n, self.joints = g.n, g.joint_names
        if len(p['initial_steer']) != g.n:
            raise common.StartupError(f'initial_steer needs {g.n} values, got '
                                      f'{p["initial_steer"]}')
        self.frames = p['ground_truth_frame'], p['ground_truth_child_frame']
        try:
            self.plant = make_plant(
                p['plant_model'], g, self.cfg.limits, dt=1.0 / p['rate'],
                delay=p['transport_delay'], pose=(p['start_x'], p['start_y'], p['start_yaw']),
                steer=p['initial_steer'], position_gain=p['steer_position_gain'],
                noise_steer=p['noise_steer'], noise_rate=p['noise_rate'], seed=p['noise_seed'])
        except MujocoUnavailable as e:
            raise common.StartupError(f'plant_model mujoco: {e}') from None
        except ValueError as e:
            raise common.StartupError(f'parameter plant_model: {e}') from None
        self.create_subscription(JointState, 'joint_command', self._on_command, QOS_DEPTH)
        self.js_pub = self.create_publisher(JointState, 'joint_states', QOS_DEPTH)
        self.gt_pub = self.create_publisher(OdometryMsg, 'ground_truth/odom', QOS_DEPTH)
        self.create_timer(1.0 / p['rate'], self._tick)
        self.get_logger().info(f'{p["plant_model"]} plant at {p["rate"]:g} Hz, delay '
                               f'{p["transport_delay"]} s, steer {p["initial_steer"]}')

    def _on_command(self, msg: JointState) -> None:
        n = self.n
        try:
            pos, vel = common.read_joint_state(msg, self.joints, position_optional=True)
            if np.any(np.isinf(pos[:n])) or not np.all(np.isfinite(vel)):
                raise common.JointStateError('non-finite rates or infinite steer targets')
            if not self.plant.command(pos[:n], vel[:n], vel[n:]):
                raise common.JointStateError('refused by the plant')
        except common.JointStateError as e:
            self.get_logger().warning(f'ignoring malformed joint_command ({e}): holding the '
                                      f'last good command', throttle_duration_sec=WARN_PERIOD)

    def _tick(self) -> None:
        st = self.plant.step()
        stamp = self.get_clock().now().to_msg()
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
