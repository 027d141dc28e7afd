"""
The rclpy nodes: thin adapters between ROS messages and the numpy control core.

``controller_node`` (executable ``mpc_controller``) and ``plant_node`` (``mock_plant``); the
helpers they share (parameters, joint states, odometry, process entry) are in ``common``.
"""
