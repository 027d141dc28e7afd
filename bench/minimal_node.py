#!/usr/bin/env python3
"""
The floor a base controller node stands on: minimal rclpy nodes with the same traffic.

``callbacks``: subscribes cmd_vel (Twist) and joint_states (JointState) with callbacks
that keep the latest message, and a 50 Hz timer that publishes an 8-joint JointState on
``minimal/joint_command`` and an Odometry on ``minimal/odom`` (what mpc_controller does,
without any computing). ``take``: the same, but the subscriptions have no callbacks of
their own: the timer takes the waiting messages itself (one wake-up per period). ``lean``:
as ``take``, spun by the controller's lean wait (``cob_mpc_base/ros/lean_spin.py``) instead
of rclpy's executor. ``echo``: republishes each cmd_vel at once on ``cmd_vel_echo`` (the
latency floor).

    python bench/minimal_node.py callbacks|take|lean|echo [--ros-args ...]
"""

import math
import sys

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
import rclpy
from rclpy.callback_groups import CallbackGroup
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from sensor_msgs.msg import JointState


class TakenInTick(CallbackGroup):
    """A callback group the executor never runs: its subscriptions are taken in the tick."""

    def can_execute(self, entity):
        """Tell the executor not to wait on the entity."""
        return False

    def beginning_execution(self, entity):
        """Refuse to execute."""
        return False

    def ending_execution(self, entity):
        """Do nothing."""


JOINTS = [w + s for s in ('_caster_rotation_joint', '_caster_r_wheel_joint')
          for w in ('fl', 'bl', 'br', 'fr')]


def main(argv=None):
    """Run one minimal node until SIGINT."""
    argv = sys.argv if argv is None else argv
    mode = argv[1] if len(argv) > 1 else 'callbacks'
    rclpy.init(args=argv)
    node = rclpy.create_node(f'minimal_{mode}')
    state = {'cmd': None, 'js': None}
    try:
        if mode == 'echo':
            pub = node.create_publisher(Twist, 'cmd_vel_echo', 10)
            node.create_subscription(Twist, 'cmd_vel', pub.publish, 10)
        else:
            jc = node.create_publisher(JointState, 'minimal/joint_command', 10)
            od = node.create_publisher(Odometry, 'minimal/odom', 10)
            if mode in ('take', 'lean'):
                never = TakenInTick()
                waiting = [(node.create_subscription(t, n, lambda m: None, 10,
                                                     callback_group=never), key)
                           for t, n, key in ((Twist, 'cmd_vel', 'cmd'),
                                             (JointState, 'joint_states', 'js'))]
            else:
                waiting = []
                node.create_subscription(Twist, 'cmd_vel', lambda m: state.update(cmd=m), 10)
                node.create_subscription(JointState, 'joint_states',
                                         lambda m: state.update(js=m), 10)

            def tick():
                for s, key in waiting:
                    while True:
                        with s.handle:
                            got = s.handle.take_message(s.msg_type, s.raw)
                        if got is None:
                            break
                        state[key] = got[0]
                m = JointState()
                m.header.stamp = node.get_clock().now().to_msg()
                m.name = JOINTS
                m.position = [0.0] * 4 + [math.nan] * 4
                m.velocity = [0.0] * 8
                jc.publish(m)
                o = Odometry()
                o.header.stamp = m.header.stamp
                od.publish(o)
            node.create_timer(0.02, tick)
        if mode == 'lean':
            from cob_mpc_base.ros.lean_spin import LeanSpinner
            executor = SingleThreadedExecutor()
            executor.add_node(node)
            spinner = LeanSpinner(executor, node)
            while rclpy.ok():
                spinner.spin_once(timeout_sec=0.05)
        else:
            rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
