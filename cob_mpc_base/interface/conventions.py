"""
The conventions of the nodes' interface, written once (no ROS needed to read them).

Topics (relative names, resolved in the node's namespace): the controller reads
``cmd_vel`` and ``joint_states`` and publishes ``joint_command`` and ``odom``; the mock
plant reads ``joint_command`` and publishes ``joint_states`` and ``ground_truth/odom``.
Joints are named steer joints first, then drive joints, in the geometry's wheel order
(``Geometry.joint_names``). A
``joint_command`` carries the steer angle targets as positions (NaN for the drive joints:
they are rate controlled) and the steer rates then the drive rates as velocities. Poses
are planar (x, y, yaw) in ``odom``, twists are body twists in ``base_link``.
"""

import math
from typing import Tuple

import numpy as np

CMD_VEL = 'cmd_vel'
JOINT_COMMAND = 'joint_command'
JOINT_STATES = 'joint_states'
ODOM = 'odom'
GROUND_TRUTH = 'ground_truth/odom'
# every topic of a run, in the order the tools record and list them
RUN_TOPICS = (CMD_VEL, JOINT_COMMAND, JOINT_STATES, GROUND_TRUTH, ODOM)
ODOM_FRAME, BASE_FRAME = 'odom', 'base_link'


def quaternion_from_yaw(yaw: float) -> Tuple[float, float, float, float]:
    """Return the quaternion (x, y, z, w) of a rotation by ``yaw`` about z."""
    return 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Return the yaw (rotation about z, in (-pi, pi]) of a quaternion (x, y, z, w)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def joint_command_arrays(steer, steer_rate, drive_rate) -> Tuple[np.ndarray, np.ndarray]:
    """Return (position, velocity) of a joint_command, in ``Geometry.joint_names`` order."""
    steer = np.asarray(steer, dtype=float)
    return (np.r_[steer, np.full(len(steer), np.nan)],
            np.r_[np.asarray(steer_rate, dtype=float), np.asarray(drive_rate, dtype=float)])
