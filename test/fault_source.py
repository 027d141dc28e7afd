"""
A separate publisher process for the fault tests: cmd_vel or joint_states, at any rate.

Run as ``python fault_source.py KIND --rate HZ ...`` with the test's ROS environment; it
publishes until it is ended (SIGINT, or SIGKILL to play a publisher that dies). KIND:

- ``twist``: geometry_msgs/Twist ``--twist VX VY W`` (``--alternate VX VY W``: every
  other message that one instead: a second, conflicting command source in one process;
  ``--sweep RATE``: its direction of travel turning at RATE rad/s);
- ``stamped``: geometry_msgs/TwistStamped, stamped with the send time; ``--stale TWIST``
  adds after every message one with a stamp ``--stale-age`` s older and the other twist
  (a delayed, out-of-order message), ``--duplicate`` repeats every message with the same
  stamp;
- ``joint_states``: sensor_msgs/JointState of joints that are not the base's (another
  driver's joints on the same topic: the controller must drop them one by one).

``--batch N`` publishes N messages back to back at each wake-up (``--rate`` stays the
message rate): rates of several kHz that one sleep per message cannot keep. The source
prints ``matched`` once a subscriber of its topic is matched.
"""

import argparse
import math
import signal
import sys
import time

from geometry_msgs.msg import Twist, TwistStamped
import rclpy
from rclpy.executors import ExternalShutdownException
from sensor_msgs.msg import JointState


def twist(v):
    """Build a Twist of (vx, vy, w)."""
    m = Twist()
    m.linear.x, m.linear.y, m.angular.z = (float(x) for x in v)
    return m


def main(argv=None):
    """Publish until ended."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('kind', choices=('twist', 'stamped', 'joint_states'))
    ap.add_argument('--rate', type=float, default=50.0)
    ap.add_argument('--topic', default=None)
    ap.add_argument('--twist', type=float, nargs=3, default=(0.2, 0.0, 0.0))
    ap.add_argument('--alternate', type=float, nargs=3, default=None)
    ap.add_argument('--sweep', type=float, default=0.0,
                    help='turn the direction of travel of --twist at this rate [rad/s]')
    ap.add_argument('--stale', type=float, nargs=3, default=None)
    ap.add_argument('--stale-age', type=float, default=0.5)
    ap.add_argument('--duplicate', action='store_true')
    ap.add_argument('--batch', type=int, default=1)
    a = ap.parse_args(argv)
    rclpy.init()
    node = rclpy.create_node('fault_source')
    if a.kind == 'joint_states':
        pub = node.create_publisher(JointState, a.topic or 'joint_states', 10)
    else:
        pub = node.create_publisher(Twist if a.kind == 'twist' else TwistStamped,
                                    a.topic or 'cmd_vel', 10)
    signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown())
    t0, k, clock, matched = time.monotonic(), 0, node.get_clock(), False
    batch = max(1, a.batch)
    try:
        while rclpy.ok():
            if k % batch == 0:
                due = t0 + k / a.rate
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                if not matched and pub.get_subscription_count() > 0:
                    matched = True
                    print('matched', flush=True)
            k += 1
            if a.kind == 'joint_states':
                m = JointState()
                m.header.stamp = clock.now().to_msg()
                m.name = ['arm_joint_%d' % i for i in range(7)]
                m.position = [0.01 * k] * 7
                m.velocity = [0.0] * 7
                pub.publish(m)
                continue
            v = a.alternate if (a.alternate is not None and k % 2) else a.twist
            if a.sweep:
                c, s = math.cos(a.sweep * k / a.rate), math.sin(a.sweep * k / a.rate)
                v = (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])
            if a.kind == 'twist':
                pub.publish(twist(v))
                continue
            m = TwistStamped()
            m.header.stamp = clock.now().to_msg()
            m.header.frame_id = 'base_link'
            m.twist = twist(v)
            pub.publish(m)
            if a.duplicate:
                pub.publish(m)
            if a.stale is not None:
                old = TwistStamped()
                ns = clock.now().nanoseconds - int(a.stale_age * 1e9)
                old.header.stamp.sec, old.header.stamp.nanosec = divmod(ns, 10 ** 9)
                old.header.frame_id = 'base_link'
                old.twist = twist(a.stale)
                pub.publish(old)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:               # a publish racing the shutdown a signal started
        if rclpy.ok():
            raise
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
