"""
The per-wheel baseline in the node: selected by the ``controller`` parameter, over DDS.

Oracles: the commanded twist (the plant's true motion reaches it), the joint limits on
every joint_command, and the rule that the node switches between ``per_wheel`` and an ICM
controller only while the base is at rest.
"""

import time

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
import pytest
from ros_helpers import check_joint_commands, passes, reached, RosTest, twist, wait_until
from sensor_msgs.msg import JointState


@pytest.fixture
def ros(tmp_path):
    with RosTest(tmp_path) as r:
        yield r


@pytest.mark.timeout(60)
def test_per_wheel_drives_the_plant_and_switches_only_at_rest(ros):
    node = 'mpc_controller'
    jc = ros.record('joint_command', JointState)
    gt = ros.record('ground_truth/odom', Odometry)
    ros.plant()
    # 0.6 s for the feedback to age out (a loaded machine holds the plant up now and then),
    # and for the command: its timeout is what brings the base to rest for the switch
    ros.controller(controller='per_wheel', cmd_vel_timeout=0.6, joint_state_timeout=0.6)
    pub = ros.publisher('cmd_vel', Twist)
    ros.wait_for_subscriber(pub)
    ros.wait_flowing(jc, gt)
    assert ros.get_parameters(node, 'controller') == ['per_wheel']
    t0 = time.monotonic()
    cmd = (0.2, 0.1, 0.0)
    reached(gt, cmd, ros.stream(pub, twist(*cmd), 2.0,
                                until=lambda t: passes(reached, gt, cmd, t)))
    # moving: a switch to an ICM controller is refused, with the reason
    (res,) = ros.set_parameters(node, controller='pf')
    assert not res.successful and 'at rest' in res.reason, res
    # the command times out, the base stops: then the switch is taken

    def switched():
        (r,) = ros.set_parameters(node, controller='pf')
        return r.successful
    wait_until(switched, 10.0, 'the switch to pf once at rest')
    assert ros.get_parameters(node, 'controller') == ['pf']
    cmd = (0.0, 0.0, 0.4)
    reached(gt, cmd, ros.stream(pub, twist(*cmd), 3.0,
                                until=lambda t: passes(reached, gt, cmd, t)))
    check_joint_commands(jc.msgs(t0))
