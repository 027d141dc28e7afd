"""
The tick of mpc_controller publishes the command first, and leaves the odometry as it was.

Over DDS, in this process: joint_states sent to a ControllerNode whose tick is called by
the test. Of the messages taken, only the newest valid one decides the command (the
feedback); every valid one is integrated by the odometry, in arrival order, after the
command is published (the pose is the closed-form integral of the samples, whatever
batches the middleware hands them in); a newer malformed message is dropped and counted.
"""

import os
import random

from cob_mpc_base.ros.controller_node import ControllerNode
import pytest
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import DRIVE, STEER, wait_until
from sensor_msgs.msg import JointState

RADIUS = 0.075            # Care-O-bot 3 wheel radius [m] (config/cob3.yaml)


@pytest.fixture
def rig():
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    rclpy.init(domain_id=random.SystemRandom().randint(1, 200))    # the node's context
    node = ControllerNode()
    helper = rclpy.create_node('tick_order_client')
    pub = helper.create_publisher(JointState, 'joint_states', QoSProfile(
        depth=100, reliability=ReliabilityPolicy.RELIABLE))
    try:
        wait_until(lambda: pub.get_subscription_count() >= 1, 10.0, 'the controller')
        yield node, pub
    finally:
        helper.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown()


def joint_state(stamp_ns: int, drive_rate: float, nan: bool = False) -> JointState:
    """Build a JointState: every wheel at steer 0, driving at ``drive_rate``."""
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    m.name = list(STEER + DRIVE)
    m.position = [0.0] * 8
    m.velocity = [0.0] * 4 + [float('nan') if nan else drive_rate] * 4
    return m


def take_all(node, last_stamp: float) -> None:
    """Take and settle inputs as ticks do until the message stamped ``last_stamp`` came."""
    def done():
        node._take_inputs(node.get_clock().now().nanoseconds)
        node._settle_inputs()
        return node.fb_stamp == last_stamp
    wait_until(done, 10.0, 'the joint_states')


def test_every_valid_joint_states_is_integrated_and_the_newest_is_the_feedback(rig):
    node, pub = rig
    rates = [1.0, 2.0, 3.0, 4.0, 5.0]
    t0 = 100_000_000_000
    for k, r in enumerate(rates):
        pub.publish(joint_state(t0 + 10_000_000 * k, r))
    pub.publish(joint_state(t0 + 10_000_000 * len(rates), 9.0, nan=True))   # newer, bad
    take_all(node, 100.04)
    wait_until(lambda: node._take_inputs(node.get_clock().now().nanoseconds)
               or node._settle_inputs() or node.stats['malformed_js'] == 1, 10.0,
               'the malformed one')
    # each sample's twist over the time since the one before (the first: none)
    x = sum(RADIUS * r * 0.01 for r in rates[1:])
    assert node.odometry.pose[0] == pytest.approx(x, rel=1e-9, abs=1e-12)
    assert node.odometry.pose[1:].tolist() == pytest.approx([0.0, 0.0], abs=1e-12)
    assert node.fb_rates[1].tolist() == [5.0] * 4           # the newest valid one
    assert node.stats['malformed_js'] == 1


def test_the_command_is_published_before_the_odometry_integrates(rig):
    node, pub = rig
    events = []
    update, publish = node.odometry.update, node.output.cmd_pub.publish
    node.odometry.update = lambda *a: events.append('odometry') or update(*a)
    node.output.cmd_pub.publish = lambda m: events.append('joint_command') or publish(m)
    t0 = 200_000_000_000
    sent = 0

    def ticked_with_both():
        nonlocal sent
        pub.publish(joint_state(t0 + 10_000_000 * sent, 1.0))
        sent += 1
        events.clear()
        node._tick()
        return 'odometry' in events and 'joint_command' in events
    wait_until(ticked_with_both, 10.0, 'a tick that took joint_states and published')
    assert events.index('joint_command') < events.index('odometry'), events
