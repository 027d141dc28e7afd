"""
Fuzz mpc_controller over DDS with hypothesis: any Twist, any JointState, beside the plant.

Random and extreme Twist fields (NaN, infinities, huge, tiny), JointState with any lengths,
names (the base's joints, others, duplicates, none) and values, published on cmd_vel and
joint_states while mock_plant publishes the good feedback. Oracles: the node never dies;
joint_command never carries a non-finite value except the NaN drive positions, nor a rate
or a rate change beyond the joint limits; odom stays finite; and afterwards the base still
follows a plain command.
"""

import math

from geometry_msgs.msg import Twist
from hypothesis import given, HealthCheck, settings, strategies as st
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from ros_helpers import (check_joint_commands, JOINTS, odom_arrays, pause, RosTest,
                         TEST_CONTROLLER, twist, wait_until)
from sensor_msgs.msg import JointState

STEER_LIMIT = 1e9             # the default steer joint range (steer_lower, steer_upper)
EXAMPLES = 120                 # messages of each kind per run (bench: more)
anything = st.floats(allow_nan=True, allow_infinity=True)
extreme = st.sampled_from([0.0, -0.0, 1e-308, 5e-324, 1e308, -1e308, math.nan, math.inf,
                           -math.inf, 1e3, -1e3, 12.267, 24.4])
value = st.one_of(anything, extreme, st.floats(-5.0, 5.0))
names = st.lists(st.one_of(st.sampled_from(JOINTS), st.sampled_from(['', 'x', 'torso'])),
                 max_size=12)
twists = st.tuples(value, value, value)
joint_states = st.tuples(names, st.lists(value, max_size=12), st.lists(value, max_size=12),
                         st.booleans())


@pytest.fixture
def ros(tmp_path):
    with RosTest(tmp_path) as r:
        yield r


def joint_state(name, position, velocity, full):
    """Build a JointState; ``full``: the base's 8 joints, these values cycled (well formed)."""
    m = JointState()
    if full and position and velocity:
        m.name = list(JOINTS)
        m.position = [position[i % len(position)] for i in range(8)]
        m.velocity = [velocity[i % len(velocity)] for i in range(8)]
    else:
        m.name, m.position, m.velocity = name, position, velocity
    return m


@pytest.mark.timeout(120)
def test_fuzzed_messages_never_break_the_node(ros):
    jc, odom = ros.record('joint_command', JointState), ros.record('odom', Odometry)
    gt = ros.record('ground_truth/odom', Odometry)
    ros.plant()
    ctrl = ros.controller(controller=TEST_CONTROLLER)
    cmd = ros.publisher('cmd_vel', Twist)
    js = ros.publisher('joint_states', JointState)
    ros.wait_for_subscriber(cmd)
    ros.wait_for_subscriber(js)
    ros.wait_flowing(jc, odom)
    t0 = jc[-1][0]
    sent = [0]

    @given(twists, joint_states)
    @settings(max_examples=EXAMPLES, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    def send(tw, state):
        cmd.publish(twist(*tw))
        js.publish(joint_state(*state))
        sent[0] += 1
        pause(0.01)                                  # let the node take them
        assert ctrl.alive(), ctrl.output()[-3000:]
    send()
    assert sent[0] >= EXAMPLES
    # and well-formed feedback with extreme finite values, every kind a few times
    for v in (1e308, -1e308, 1e300, 1e154, 5e-324, 1e6):
        for _ in range(3):
            js.publish(joint_state([], [v, -v, 0.5 * v], [v, 0.0, -v], True))
            pause(0.01)
    pause(0.3)
    assert ctrl.alive(), ctrl.output()[-3000:]
    _, steer, _ = check_joint_commands(jc.msgs(t0))
    assert np.abs(steer).max() <= STEER_LIMIT, 'a steer target beyond the joint range'
    _, pose, tw = odom_arrays(odom.msgs(t0))
    assert np.all(np.isfinite(pose)) and np.all(np.isfinite(tw)), 'non-finite odom'
    # it still works: the plain command is followed
    t1 = ros.stream(cmd, twist(0.2, 0.0, 0.0), 3.0)
    _, _, gtw = odom_arrays(gt.sent(t1 - 0.5, t1))
    assert np.abs(gtw.mean(axis=0) - (0.2, 0.0, 0.0)).max() < 0.03, gtw.mean(axis=0)
    check_joint_commands(jc.msgs(t0))
    wait_until(ctrl.alive, 1.0, 'the controller alive')
