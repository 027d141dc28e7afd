"""
ros/lean_spin.py: a node spun by LeanSpinner runs its timers and answers what it offers.

An in-process node (its own context, spun by ``LeanSpinner`` in the test's thread) beside
the test's client node (spun by rclpy's executor in its own thread), over DDS in a fresh
domain. Oracles: the timer runs at its period; a service request is answered at once
(services are waited on, not left for the hand-over); what is not waited on (a guard
condition) runs within the hand-over period; a subscription with a callback is served
too (the node is handed to the executor); a timer's error reaches the caller.
"""

import time

from cob_mpc_base.ros import lean_spin
from cob_mpc_base.ros.inbox import Inbox
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from ros_helpers import RosTest
from std_msgs.msg import Bool
from std_srvs.srv import Empty

PERIOD = 0.02


@pytest.fixture
def ros(tmp_path):
    with RosTest(tmp_path) as r:
        yield r


class Spun:
    """A node of its own context, a 50 Hz timer and a service, spun by LeanSpinner."""

    def __init__(self, domain):
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node('lean_spun', context=self.ctx)
        self.ticks, self.calls = [], []
        self.node.create_timer(PERIOD, lambda: self.ticks.append(time.monotonic()))
        self.node.create_service(Empty, 'poke', self._poke)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.spinner = lean_spin.LeanSpinner(self.executor, self.node)

    def _poke(self, request, response):
        self.calls.append(time.monotonic())
        return response

    def spin_until(self, cond, timeout, what):
        """Spin until ``cond()``; fail after ``timeout`` s."""
        end = time.monotonic() + timeout
        while not cond():
            assert time.monotonic() < end, f'timed out waiting for {what}'
            self.spinner.spin_once(timeout_sec=0.05)

    def close(self):
        """Destroy the node and its context."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture
def spun(ros):
    s = Spun(ros.domain)
    yield s
    s.close()


@pytest.mark.timeout(60)
def test_timers_run_and_services_are_answered_at_once(ros, spun):
    spun.spin_until(lambda: len(spun.ticks) >= 10, 5.0, 'ticks')
    cli = ros.node.create_client(Empty, 'poke')
    spun.spin_until(cli.service_is_ready, 10.0, 'the service')
    n0 = len(spun.ticks)
    sent = time.monotonic()
    future = cli.call_async(Empty.Request())
    spun.spin_until(future.done, 5.0, 'the answer')
    assert len(spun.calls) == 1
    # answered in the wake-up the request arrived in, not at the next hand-over (1 s)
    assert spun.calls[0] - sent < 0.5 * lean_spin.HANDOVER_PERIOD
    spun.spin_until(lambda: len(spun.ticks) >= n0 + 50, 5.0, 'more ticks')
    periods = sorted(b - a for a, b in zip(spun.ticks[n0:], spun.ticks[n0 + 1:]))
    assert abs(periods[len(periods) // 2] - PERIOD) < 0.003


@pytest.mark.timeout(60)
def test_what_is_not_waited_on_runs_within_the_hand_over_period(spun):
    fired = []
    gc = spun.node.create_guard_condition(lambda: fired.append(time.monotonic()))
    spun.spin_until(lambda: len(spun.ticks) >= 3, 5.0, 'ticks')
    t0 = time.monotonic()
    gc.trigger()
    spun.spin_until(lambda: fired, 3.0 * lean_spin.HANDOVER_PERIOD, 'the guard condition')
    assert fired[0] - t0 <= lean_spin.HANDOVER_PERIOD + 0.5


@pytest.mark.timeout(60)
def test_a_subscription_with_a_callback_is_served(ros, spun):
    got = []
    spun.node.create_subscription(Bool, 'lean_flag', got.append, 10)
    pub = ros.publisher('lean_flag', Bool)
    spun.spin_until(lambda: pub.get_subscription_count() > 0, 10.0, 'the subscription')
    pub.publish(Bool(data=True))
    spun.spin_until(lambda: got, 5.0, 'the message')
    assert got[0].data is True


@pytest.mark.timeout(60)
def test_subscriptions_taken_in_the_tick_are_not_waited_on(ros, spun):
    inbox = Inbox(spun.node)
    sub = inbox.subscribe(Bool, 'lean_taken', 10)
    taken = []
    spun.node.create_timer(PERIOD, lambda: taken.extend(inbox.take(sub)))
    pub = ros.publisher('lean_taken', Bool)
    spun.spin_until(lambda: pub.get_subscription_count() > 0, 10.0, 'the subscription')
    assert not spun.spinner._callback_subscriptions()
    pub.publish(Bool(data=True))
    spun.spin_until(lambda: taken, 5.0, 'the message taken in the timer')
    assert taken[0].msg.data is True


@pytest.mark.timeout(60)
def test_an_error_in_a_timer_reaches_the_caller(spun):
    def broken():
        raise RuntimeError('broken timer')
    spun.node.create_timer(PERIOD, broken)
    with pytest.raises(RuntimeError, match='broken timer'):
        spun.spin_until(lambda: False, 5.0, 'the error')
