"""
The rclpy nodes: thin adapters between ROS messages and the numpy control core.

``controller_node`` (executable ``mpc_controller``) and ``plant_node`` (``mock_plant``); the
helpers they share (parameters, joint states, odometry, process entry) are in ``common``.
Everything below this package and ``tools`` is plain numpy and imports no ROS package.
"""

from . import signals  # noqa: F401  (first: a signal during the imports ends the process)
