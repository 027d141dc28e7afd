"""
The ``mpc_controller`` node's own parameters (beside the core's table) and its ``--help``.

The core parameters (geometry, limits, controller tuning) are ``config.PARAMS``; these are
what only the node has: the output mode, the steering loop, odometry, timeouts.
"""

from ..config import PARAMS, ParamSpec

NODE_NAME = 'mpc_controller'
OUTPUT_MODES = ('joint_state', 'joint_state_velocity', 'forward_controllers')
UNOBSERVED = 1e6          # variance of what a planar base does not observe (z, roll, pitch)

OWN_PARAMS = (
    ParamSpec('use_stamped_cmd_vel', False,
              'Subscribe cmd_vel as geometry_msgs/TwistStamped instead of Twist.',
              read_only=True),
    ParamSpec('output_mode', 'joint_state',
              'What the driver is sent: joint_state (steer positions and rates), '
              'joint_state_velocity (rates only, steering loop closed on the measured '
              'angles) or forward_controllers (two Float64MultiArray topics).',
              choices=OUTPUT_MODES, read_only=True),
    ParamSpec('steer_interface', 'position',
              'forward_controllers: the steer values are positions or (velocity) the '
              'closed-loop steer rates.', choices=('position', 'velocity'), read_only=True),
    ParamSpec('steer_command_topic', 'steer_controller/commands',
              'forward_controllers: topic of the steer values (std_msgs/Float64MultiArray).',
              read_only=True),
    ParamSpec('drive_command_topic', 'drive_controller/commands',
              'forward_controllers: topic of the drive rates (std_msgs/Float64MultiArray).',
              read_only=True),
    ParamSpec('steer_position_gain', 10.0,
              'Closed steering loop: steer rate added per rad of angle error [1/s] (output '
              'modes that send steer rates only).', 0.0, 1000.0),
    ParamSpec('steer_error_warning', 0.2,
              'Steer tracking error (measured vs planned angle, max over the wheels) above '
              'which /diagnostics warns [rad].', 0.0, 10.0, lo_open=True),
    ParamSpec('hold_on_exit', True,
              'On SIGINT, SIGTERM or an error: brake within the limits and publish a final '
              'hold (drive rates 0, steering at the measured angles) before exiting.'),
    ParamSpec('odom_frame', 'odom', 'Frame id of odom (header.frame_id).'),
    ParamSpec('base_frame', 'base_link', 'Frame id of the base (odom child_frame_id).'),
    ParamSpec('publish_odom', True, 'Publish odom from the measured joint states.'),
    ParamSpec('publish_tf', True, 'Broadcast odom -> base_link on /tf.'),
    ParamSpec('pose_covariance_diagonal', [1e-3, 1e-3, UNOBSERVED, UNOBSERVED, UNOBSERVED,
                                           1e-3],
              'odom pose covariance diagonal (x, y, z, roll, pitch, yaw).', 0.0, 1e9),
    ParamSpec('twist_covariance_diagonal', [1e-4, 1e-4, UNOBSERVED, UNOBSERVED, UNOBSERVED,
                                            1e-3],
              'odom twist covariance diagonal (vx, vy, vz, wx, wy, wz) when the wheels agree; '
              'the rigid-body fit residual r [m/s] adds r^2 to vx, vy and (r / d_max)^2 to '
              'wz.', 0.0, 1e9),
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
            joint_states   sensor_msgs/JointState, measured (other joints are ignored;
                           best-effort publishers are accepted)
            emergency_stop std_msgs/Bool, transient local: true = drive rates 0, steering
                           held; on release the controller restarts from the wheels
Publishes   joint_command  sensor_msgs/JointState every `period` (output_mode joint_state
                           and joint_state_velocity): steer joints then drive joints;
                           position = steer targets (NaN for drive joints; all NaN in
                           joint_state_velocity), velocity = steer rates then drive rates
            steer_controller/commands, drive_controller/commands
                           std_msgs/Float64MultiArray (output_mode forward_controllers)
            odom           nav_msgs/Odometry from the measured joint states
            /tf            odom -> base_link (tf2_msgs/TFMessage) if publish_tf
            /diagnostics   diagnostic_msgs/DiagnosticArray every diagnostics_period
Services    reset_odometry std_srvs/Empty: odom back to the origin

SIGINT/SIGTERM: the base brakes within the limits and a final hold is published
(hold_on_exit); a second signal holds at once.

Examples:
  mpc_controller --ros-args --params-file config/cob3.yaml -p controller:=pf
  mpc_controller --ros-args -r __ns:=/base -r cmd_vel:=/nav/cmd_vel
  mpc_controller --ros-args -p output_mode:=forward_controllers -p steer_interface:=velocity

Node parameters:
""" + '\n'.join(f'  {p.name} (default {p.default!r}): {p.description}' for p in OWN_PARAMS) + """

Core parameters (geometry read-only; the rest can change at run time, validated first):
""" + '\n'.join(f'  {p.name} (default {p.default!r}): {p.description}' for p in PARAMS)
