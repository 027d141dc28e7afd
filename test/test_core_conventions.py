"""
The interface conventions: yaw <-> quaternion, the joint_command layout, the topics.

Oracles: the quaternion of a rotation about z by hand (cos, sin of the half angle) and the
layout as the README's interface section states it.
"""

import math

from cob_mpc_base.config import default_config
from cob_mpc_base.interface import conventions as cv
import numpy as np


def test_quaternion_of_a_yaw_and_back():
    for yaw in np.linspace(-3.1, 3.1, 63).tolist() + [math.pi, 0.0]:
        x, y, z, w = cv.quaternion_from_yaw(yaw)
        assert (x, y) == (0.0, 0.0)
        assert math.isclose(z, math.sin(yaw / 2), abs_tol=1e-15)
        assert math.isclose(w, math.cos(yaw / 2), abs_tol=1e-15)
        assert math.isclose(x * x + y * y + z * z + w * w, 1.0, abs_tol=1e-15)
        back = cv.yaw_from_quaternion(x, y, z, w)
        assert math.isclose(math.cos(back), math.cos(yaw), abs_tol=1e-12)
        assert math.isclose(math.sin(back), math.sin(yaw), abs_tol=1e-12)
    # half a turn about z
    assert math.isclose(cv.yaw_from_quaternion(0.0, 0.0, 1.0, 0.0), math.pi)


def test_joint_command_layout():
    g = default_config().geometry
    steer, sr, dr = np.arange(4.0), np.arange(4.0) + 10, np.arange(4.0) + 20
    pos, vel = cv.joint_command_arrays(steer, sr, dr)
    assert g.joint_names[:4] == list(g.steer_joints) and len(g.joint_names) == 8
    assert np.array_equal(pos[:4], steer) and np.isnan(pos[4:]).all()
    assert vel.tolist() == [10.0, 11.0, 12.0, 13.0, 20.0, 21.0, 22.0, 23.0]


def test_topics():
    assert cv.RUN_TOPICS == ('cmd_vel', 'joint_command', 'joint_states', 'ground_truth/odom',
                             'odom')
