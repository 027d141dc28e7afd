"""
The inbox of the nodes (ros/inbox.py): queues the tick empties itself, with receive times.

Without DDS: ``drain`` against a scripted ``take`` (order, the bound, missing receive
stamps) and ``receive_time_ns``. Over DDS, in this process: the executor never runs an
inbox subscription, ``take`` returns every waiting message once, in the order sent, each
with a receive time between its send and the take; a queue deeper than the burst keeps
all of it, a shallow one only the newest.
"""

import os
import random
import time

from cob_mpc_base.ros.inbox import drain, Inbox, MAX_TAKE_FACTOR, receive_time_ns, Received
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import wait_until
from std_msgs.msg import Int64


def scripted(items):
    """Return a take() that hands out ``items`` one by one, then None."""
    it = iter(items)
    return lambda: next(it, None)


def test_drain_takes_in_order_until_empty():
    got = drain(scripted([('a', {'received_timestamp': 5}), ('b', {'received_timestamp': 7})]),
                limit=10)
    assert got == [Received('a', 5), Received('b', 7)]
    assert drain(scripted([]), limit=10) == []


def test_drain_stops_at_its_limit_and_leaves_the_rest():
    take = scripted([(k, {'received_timestamp': k + 1}) for k in range(10)])
    assert [r.msg for r in drain(take, limit=4)] == [0, 1, 2, 3]
    assert [r.msg for r in drain(take, limit=100)] == [4, 5, 6, 7, 8, 9]


def test_drain_without_a_receive_stamp_gives_zero():
    got = drain(scripted([('a', {}), ('b', {'received_timestamp': None}), ('c', None)]), 10)
    assert [r.received_ns for r in got] == [0, 0, 0]


def test_receive_time_is_the_stamp_on_the_system_clock_never_after_now():
    assert receive_time_ns(100, 150, True) == 100
    assert receive_time_ns(200, 150, True) == 150       # taken after the tick read its clock
    assert receive_time_ns(0, 150, True) == 150         # not known: the tick's time
    assert receive_time_ns(100, 150, False) == 150      # simulated time: the tick's time


@pytest.fixture
def node():
    ctx = Context()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    rclpy.init(context=ctx, domain_id=random.SystemRandom().randint(1, 200))
    n = rclpy.create_node('inbox_test', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(n)
    try:
        yield n, ex
    finally:
        ex.shutdown()
        n.destroy_node()
        rclpy.try_shutdown(context=ctx)


def reliable(depth):
    """Return a reliable QoS profile of ``depth``."""
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)


def collect(inbox, sub, n, last, timeout=10.0):
    """Take from ``sub`` until message ``last`` came; return everything taken."""
    got = []

    def done():
        batch = inbox.take(sub)
        assert len(batch) <= MAX_TAKE_FACTOR * sub.qos_profile.depth
        got.extend(batch)
        return got and got[-1].msg.data == last
    wait_until(done, timeout, f'message {last}')
    return got


def test_inbox_takes_every_waiting_message_once_in_order_with_receive_times(node):
    n, ex = node
    inbox = Inbox(n)
    sub = inbox.subscribe(Int64, 'inbox_topic', reliable(500))
    seen = []
    n.create_subscription(Int64, 'inbox_topic', lambda m: seen.append(m.data), reliable(500))
    pub = n.create_publisher(Int64, 'inbox_topic', reliable(500))
    wait_until(lambda: pub.get_subscription_count() == 2, 10.0, 'both subscriptions')
    t_send = time.time_ns()
    for k in range(300):
        pub.publish(Int64(data=k))
    # the executor runs the plain subscription's callbacks, never the inbox's
    wait_until(lambda: ex.spin_once(timeout_sec=0.01) or len(seen) == 300, 10.0,
               'the callbacks')
    got = collect(inbox, sub, 300, 299)
    t_take = time.time_ns()
    assert [r.msg.data for r in got] == list(range(300))        # all, once, in order
    rx = [r.received_ns for r in got]
    assert t_send <= rx[0] and rx[-1] <= t_take
    assert rx == sorted(rx)
    assert inbox.take(sub) == []                                # taken means gone


def test_a_shallow_inbox_keeps_only_the_newest_of_a_burst(node):
    n, _ = node
    inbox = Inbox(n)
    deep = inbox.subscribe(Int64, 'inbox_burst', reliable(1000))
    shallow = inbox.subscribe(Int64, 'inbox_burst', reliable(10))
    pub = n.create_publisher(Int64, 'inbox_burst', reliable(1000))
    wait_until(lambda: pub.get_subscription_count() == 2, 10.0, 'both subscriptions')
    for k in range(500):
        pub.publish(Int64(data=k))
    assert [r.msg.data for r in collect(inbox, deep, 500, 499)] == list(range(500))
    got = [r.msg.data for r in collect(inbox, shallow, 500, 499)]
    assert got == list(range(490, 500)), got
