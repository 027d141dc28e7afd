"""The robot as the controller sees it: twist space, kinematics, odometry and a plant."""
