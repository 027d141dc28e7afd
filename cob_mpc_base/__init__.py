"""
cob_mpc_base: ICM-space model-predictive base controller for swerve robots.

Layers, each a package (lower ones never import higher ones):
``config`` (parameters), ``model`` (twist space, kinematics, odometry, plant), ``icm`` (the
controllers in ICM space), ``pipeline`` (command to wheel setpoints), ``sim`` (closed loop
without DDS), ``evaluation`` (figures, scenarios, plots), ``interface`` (bags, conventions),
``ros`` (the nodes) and ``tools`` (command-line tools). Only ``ros`` and ``tools`` import
ROS packages.
"""

__version__ = '0.1.0'
