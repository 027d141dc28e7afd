"""
cob_mpc_base: ICM-space model-predictive base controller for swerve robots.

The control core (every module except ``nodes`` and ``tools``) is plain numpy and imports
no ROS package, so it can be used and tested without rclpy.
"""

__version__ = '0.1.0'
