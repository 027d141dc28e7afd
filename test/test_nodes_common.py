"""The nodes' shared helpers without DDS: joint states by name, -p overrides, descriptors."""

import math

from builtin_interfaces.msg import Time
from cob_mpc_base.config import PARAM_BY_NAME
from cob_mpc_base.ros import common
import numpy as np
import pytest
from rcl_interfaces.msg import ParameterType
from ros_helpers import JOINTS
from sensor_msgs.msg import JointState


def js(names, pos, vel):
    """Build a JointState."""
    return JointState(name=list(names), position=[float(x) for x in pos],
                      velocity=[float(x) for x in vel])


def test_joint_state_by_name_with_extra_joints_in_any_order():
    names = ['torso'] + list(reversed(JOINTS)) + ['head']
    pos = [9.0] + [float(8 - i) for i in range(8)] + [9.0]       # joint k holds k + 1
    vel = [math.nan] + [10.0 * (8 - i) for i in range(8)] + [9.0]
    p, v = common.read_joint_state(js(names, pos, vel), JOINTS)
    assert p.tolist() == [float(k + 1) for k in range(8)]
    assert v.tolist() == [10.0 * (k + 1) for k in range(8)]


@pytest.mark.parametrize('names, npos, nvel, reason', [
    (JOINTS, 3, 8, '3 positions'),
    (JOINTS, 8, 20, '20 velocities'),
    ([f'j{i}' for i in range(8)], 8, 8, 'missing joints'),
    (JOINTS[:2], 2, 2, 'missing joints'),
    ([], 0, 0, 'no joint names'),
    ((JOINTS[0],) + JOINTS[:7], 8, 8, 'duplicate'),
])
def test_malformed_joint_states_say_why(names, npos, nvel, reason):
    with pytest.raises(common.JointStateError, match=reason):
        common.read_joint_state(js(names, [0.0] * npos, [0.0] * nvel), JOINTS)


def test_position_may_be_omitted_only_where_allowed():
    msg = js(JOINTS, [], [1.0] * 8)
    p, v = common.read_joint_state(msg, JOINTS, position_optional=True)
    assert np.isnan(p).all() and (v == 1.0).all()
    with pytest.raises(common.JointStateError):
        common.read_joint_state(msg, JOINTS)


def test_command_line_overrides_are_read_like_rcl():
    argv = ['mpc_controller', '--ros-args', '--params-file', 'x.yaml', '-p', 'controller:=pf',
            '-p', 'max_steer_rate:=1e9', '--param', 'mpc.horizon:=8', '-p',
            'initial_steer:=[0.5, 0, 0, 1]', '-p', 'use_sim_time:=true', '-r', 'a:=b',
            '-p', 'mock_plant:rate:=5.0', '--', '-p', 'not_ros:=1']
    got = {p.name: p.value for p in common.command_line_overrides(argv)}
    assert got == {'controller': 'pf', 'max_steer_rate': 1e9, 'mpc.horizon': 8,
                   'initial_steer': [0.5, 0.0, 0.0, 1.0], 'use_sim_time': True}


def test_descriptors_carry_ranges_and_read_only():
    d = common.descriptor(PARAM_BY_NAME['max_steer_rate'])
    assert d.type == ParameterType.PARAMETER_DOUBLE and not d.read_only
    assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == \
        (0.0, 1000.0)
    assert '(0, 1000]' in d.additional_constraints          # the open lower bound said
    d = common.descriptor(PARAM_BY_NAME['mpc.horizon'])
    assert d.type == ParameterType.PARAMETER_INTEGER and d.integer_range[0].to_value == 200
    d = common.descriptor(PARAM_BY_NAME['wheel_x'])
    assert d.type == ParameterType.PARAMETER_DOUBLE_ARRAY and d.read_only
    assert 'each value in [-10, 10]' in d.additional_constraints


def test_odometry_message():
    m = common.odometry_msg(Time(sec=5), 'odom', 'base_link', (1.0, 2.0, 3.0), (0.1, 0.2, 0.3),
                            common.planar_covariance(1.0, 2.0, 3.0))
    q = m.pose.pose.orientation
    assert math.isclose(2 * math.atan2(q.z, q.w), 3.0)
    assert (m.pose.pose.position.x, m.twist.twist.angular.z) == (1.0, 0.3)
    assert [m.pose.covariance[7 * i] for i in (0, 1, 5)] == [1.0, 2.0, 3.0]
    assert m.pose.covariance[14] == common.UNOBSERVED_VARIANCE


def test_measured_steer_angles_outside_the_joint_range_are_malformed():
    lower, upper = np.full(4, -1e9), np.array([1e9, 1e9, 1e9, 3.0])
    common.check_steer_range(np.array([0.0, -1e9, 1e9 + 1.0, 3.0 + 6.0]), lower, upper)
    for bad in (1e308, -1e308, 1e9 + 7.0):
        with pytest.raises(common.JointStateError, match='outside its joint range'):
            common.check_steer_range(np.array([0.0, bad, 0.0, 0.0]), lower, upper)
    with pytest.raises(common.JointStateError, match='wheel 3'):
        common.check_steer_range(np.array([0.0, 0.0, 0.0, 3.0 + 2 * math.pi + 0.01]),
                                 lower, upper)
    with pytest.raises(common.JointStateError):
        common.check_steer_range(np.array([0.0, math.nan, 0.0, 0.0]), lower, upper)
