"""
A lean wait for a node whose work is its timers: one wait set, kept, and the timers called.

rclpy's executor builds its wait set anew in Python for every wake-up (every entity of
the node, the QoS event handlers of every publisher, a timer for the timeout) and walks
every entity again to find what is ready; for a node that wakes up once per period to
run one timer, that costs several times what taking its inputs costs. ``LeanSpinner``
waits on the node's timers and services only, in one wait set it keeps, and calls a
ready timer itself, as the executor would. Whatever else is ready (a service request:
the parameter services, a node's own services) is left to the executor at once, and once
a second the executor is asked for anything else (the QoS event handlers, guard
conditions), so that nothing the node offers is lost: it only comes later.

For nodes that take their subscriptions in a timer (``ros/inbox.py``): a subscription with
a callback the executor would run is not waited on here (``LeanSpinner`` hands a node that
has one to the executor on every wake-up, which is as slow as the executor alone).
"""

import time
from typing import Optional

from rclpy.executors import ConditionReachedException, ShutdownException, TimeoutException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

HANDOVER_PERIOD = 1.0       # [s] between calls of the executor for what is not waited on here
MAX_HANDOVER = 100          # callbacks the executor runs at most in one hand-over


class LeanSpinner:
    """Wait on a node's timers and services; call ready timers, hand the rest over."""

    def __init__(self, executor, node):
        self.executor, self.node = executor, node
        self._wait_set = None
        self._counts = None
        self._next_handover = time.monotonic() + HANDOVER_PERIOD

    def _callback_subscriptions(self):
        return [s for s in self.node.subscriptions if s.callback_group.can_execute(s)]

    def spin_once(self, timeout_sec: Optional[float] = None) -> None:
        """Wait for a timer or a service at most ``timeout_sec`` (None: no limit); run it."""
        node = self.node
        timers, services = list(node.timers), list(node.services)
        if self._callback_subscriptions():       # not a node for this wait
            self.executor.spin_once(timeout_sec=timeout_sec)
            return
        counts = (len(timers), len(services))
        if counts != self._counts:
            self._wait_set = _rclpy.WaitSet(0, 0, counts[0], 0, counts[1], 0,
                                            node.context.handle)
            self._counts = counts
        ws = self._wait_set
        ws.clear_entities()
        for t in timers:
            ws.add_timer(t.handle)
        for s in services:
            ws.add_service(s.handle)
        ws.wait(-1 if timeout_sec is None else int(timeout_sec * 1e9))
        ready = ws.get_ready_entities('timer')
        for t in timers:
            if t.handle.pointer in ready and t.handle.is_timer_ready():
                t.handle.call_timer()
                t.callback()
        now = time.monotonic()
        if ws.get_ready_entities('service') or now >= self._next_handover:
            self._next_handover = now + HANDOVER_PERIOD
            self.hand_over()

    def hand_over(self) -> int:
        """Let the executor run what is ready now (without waiting); return how many."""
        ran = 0
        while ran < MAX_HANDOVER:
            try:
                handler, _, _ = self.executor.wait_for_ready_callbacks(timeout_sec=0)
            except (TimeoutException, ShutdownException, ConditionReachedException):
                break
            handler()
            if handler.exception() is not None:
                raise handler.exception()
            handler.result()
            ran += 1
        return ran
