"""
Subscriptions a node empties itself, once per control period, instead of one callback each.

rclpy's executor wakes up for every message that arrives and runs its callback; for a node
whose work is one tick per period, those wake-ups are most of what it costs. An ``Inbox``
makes subscriptions the executor never waits on (their callback group refuses to run
anything), and the node's tick takes every message waiting in each queue itself: one
wake-up per period, however many messages came.

``take`` returns the waiting messages in the order they arrived, each with the time the
middleware received it (``Received``): a timeout is measured from when a message arrived,
not from when the tick got round to it. A subscription made ``raw`` hands out the
serialized bytes: a flood of messages a node does not want costs no message objects. The
queue depth decides what a flood can push out: make it hold more than a period's worth of
the fastest publisher on the topic.
"""

from typing import Callable, List, NamedTuple, Optional, Tuple

from rclpy.callback_groups import CallbackGroup

MAX_TAKE_FACTOR = 2       # one take takes at most this many times the queue depth


class TakenInTick(CallbackGroup):
    """A callback group the executor never runs: its subscriptions are emptied by the node."""

    def can_execute(self, entity) -> bool:
        """Tell the executor not to wait on the entity."""
        return False

    def beginning_execution(self, entity) -> bool:
        """Refuse to execute."""
        return False

    def ending_execution(self, entity) -> None:
        """Do nothing (nothing ever begins)."""


class Received(NamedTuple):
    """One message taken from a queue, with its receive time on the middleware's clock."""

    msg: object
    received_ns: int          # [ns] system time the middleware received it (0: not known)


def drain(take: Callable[[], Optional[Tuple[object, dict]]], limit: int) -> List[Received]:
    """
    Take messages with ``take()`` until it returns None, at most ``limit``; oldest first.

    ``take`` returns what rclpy's ``take_message`` does: None when the queue is empty, else
    (message, info) with the middleware's ``received_timestamp`` [ns] in ``info`` (0 or
    missing where the middleware does not say). ``limit`` bounds one call even if messages
    keep coming while it takes them: the rest waits for the next one.
    """
    out = []
    while len(out) < limit:
        got = take()
        if got is None:
            break
        msg, info = got
        out.append(Received(msg, int(info.get('received_timestamp') or 0)
                            if isinstance(info, dict) else 0))
    return out


def receive_time_ns(received_ns: int, now_ns: int, system_clock: bool) -> int:
    """
    Return when a message arrived on the node's clock [ns], never after ``now_ns``.

    The middleware stamps a message with the system time it received it; that is the node's
    clock unless the node runs on simulated time (``system_clock`` False), where the
    receive time is not known on that clock and ``now_ns`` (the tick's time) stands for it.
    """
    if system_clock and received_ns > 0:
        return min(received_ns, now_ns)
    return now_ns


class Inbox:
    """The subscriptions of one node that its tick empties itself."""

    def __init__(self, node):
        self.node = node
        self.group = TakenInTick()

    def subscribe(self, msg_type, topic: str, qos, raw: bool = False):
        """
        Create a subscription the executor leaves alone; empty it with ``take``.

        ``raw``: ``take`` returns the serialized messages (bytes), to be deserialized only
        if they are wanted (``rclpy.serialization.deserialize_message``).
        """
        return self.node.create_subscription(msg_type, topic, _never_called, qos,
                                             callback_group=self.group, raw=raw)

    def take(self, sub) -> List[Received]:
        """Take every message waiting in ``sub``'s queue, oldest first."""
        handle, msg_type, raw = sub.handle, sub.msg_type, sub.raw
        with handle:
            return drain(lambda: handle.take_message(msg_type, raw),
                         MAX_TAKE_FACTOR * max(1, sub.qos_profile.depth))


def _never_called(msg) -> None:
    """Stand in for a callback (the group never runs it)."""
