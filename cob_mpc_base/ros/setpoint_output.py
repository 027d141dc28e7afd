"""
The controller's setpoint output: the publishers of one output mode, and their encoders.

- ``joint_state``: ``joint_command`` (sensor_msgs/JointState), steer targets as positions
  (NaN for the drive joints), steer rates then drive rates as velocities.
- ``joint_state_velocity``: the same message with NaN positions.
- ``forward_controllers``: two std_msgs/Float64MultiArray, the steer values (positions, or
  rates for a steer velocity interface) and the drive rates, in joint order.

Published serialized (``ros/cdr.py``): the names and the frame are encoded once, the stamp
and the numbers every period.
"""

import math

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from . import cdr


class SetpointOutput:
    """The setpoint publishers of a node in one output mode."""

    def __init__(self, node, mode: str, joints, n: int, depth: int, steer_topic: str,
                 drive_topic: str, steer_velocity: bool):
        self.mode, self.steer_velocity = mode, steer_velocity
        if mode == 'forward_controllers':
            self.steer_pub = node.create_publisher(Float64MultiArray, steer_topic, depth)
            self.drive_pub = node.create_publisher(Float64MultiArray, drive_topic, depth)
            self.pubs = (self.steer_pub, self.drive_pub)
            self._array_encoder = cdr.Float64ArrayEncoder(n)
        else:
            self.cmd_pub = node.create_publisher(JointState, 'joint_command', depth)
            self.pubs = (self.cmd_pub,)
            self._command_encoder = cdr.JointStateEncoder(joints, 2 * n, 2 * n)
            self._nan_drive = [math.nan] * n
            self._nan_positions = [math.nan] * (2 * n)

    def send(self, stamp, steer, sr, dr) -> None:
        """Publish one period's setpoints, stamped ``stamp`` (sec, nanosec)."""
        if self.mode == 'forward_controllers':
            values = sr if self.steer_velocity else steer
            self.steer_pub.publish(self._array_encoder.encode(floats(values)))
            self.drive_pub.publish(self._array_encoder.encode(floats(dr)))
            return
        if self.mode == 'joint_state_velocity':
            position = self._nan_positions
        else:
            position = floats(steer) + self._nan_drive
        self.cmd_pub.publish(self._command_encoder.encode(*stamp, position,
                                                          floats(sr) + floats(dr)))


def floats(values) -> list:
    """Return a numpy array or any sequence of numbers as a list of Python floats."""
    if isinstance(values, np.ndarray):
        return values.astype(float, copy=False).tolist()
    return [float(x) for x in values]
