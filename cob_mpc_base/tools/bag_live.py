"""
Live play and record over DDS (rclpy), for tests and for the command line.

    cob_mpc_play BAG [--topic T] [--rate R] [--stamped] [--out-topic cmd_vel]
                 [--wait S] [--subscribers N]
    cob_mpc_record OUT [--topic NAME[:TYPE] ...] [--duration S] [--storage mcap|sqlite3]
                   [--discover-timeout S]

Play publishes the velocity command of a bag (Twist or TwistStamped, any format ``bags``
reads) with its original receive timing, divided by ``--rate``, as ``geometry_msgs/Twist``
on ``cmd_vel`` (``--stamped``: ``TwistStamped``, stamped when sent); it first waits until a
subscriber is matched. Record subscribes raw (the CDR bytes exactly as they arrived) to the
chosen topics, with the types given or discovered from the graph, and writes a rosbag2 with
receive times; it stops after ``--duration`` or on SIGINT / SIGTERM. Both use plain
default-QoS endpoints, like ``ros2 topic pub`` and ``ros2 bag record``.

In tests: ``with LiveNode(domain_id=d) as ln:`` then ``Player(ln.node)`` / ``Recorder(ln.node,
{...})``; ``LiveNode`` spins its node in a background thread.
"""

import argparse
import importlib
import os
import signal
import sys
import threading
import time
from typing import Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from ..interface import bags
from ..interface.conventions import CMD_VEL, RUN_TOPICS

Event = Tuple[float, Sequence[float]]
DEFAULT_RECORD_TOPICS = RUN_TOPICS


class LiveError(Exception):
    """Playing or recording cannot go on; the message is one line."""


def message_class(msgtype: str):
    """Return the rclpy message class of 'pkg/msg/Type' (raise LiveError if unknown)."""
    parts = msgtype.split('/')
    if len(parts) != 3:
        raise LiveError(f'bad message type {msgtype!r}: expected pkg/msg/Type')
    try:
        return getattr(importlib.import_module(f'{parts[0]}.{parts[1]}'), parts[2])
    except (ImportError, AttributeError):
        raise LiveError(f'message type {msgtype} is not installed') from None


def wait_until(cond: Callable[[], bool], timeout: float, period: float = 0.01) -> bool:
    """Poll ``cond`` until it is true or ``timeout`` seconds pass; return its last value."""
    deadline = time.monotonic() + timeout
    while True:
        if cond():
            return True
        if time.monotonic() >= deadline:
            return bool(cond())
        time.sleep(period)


# ====================================================================== the node
class LiveNode:
    """
    An rclpy context of its own with one node, spun in a background thread.

    ``domain_id`` defaults to ROS_DOMAIN_ID. Use as a context manager, or call close().
    """

    def __init__(self, name: str = 'cob_mpc_bag', domain_id: Optional[int] = None,
                 spin: bool = True, args: Optional[List[str]] = None):
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id, args=args,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = None
        if spin:
            self._thread = threading.Thread(target=self._spin, daemon=True)
            self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:        # context shut down under us: the owner is closing
                if not self.context.ok():
                    break
                raise

    def spin_once(self, timeout: float = 0.05) -> None:
        """Process callbacks in the calling thread (when constructed with spin=False)."""
        self.executor.spin_once(timeout_sec=timeout)

    def spin_for(self, seconds: float) -> None:
        """Process callbacks in the calling thread for ``seconds`` (spin=False)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.02, max(0.0, end - time.monotonic())))

    def close(self) -> None:
        """Stop the thread, destroy the node, shut the context down (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
        try:
            self.executor.shutdown(0.5)
            self.node.destroy_node()
        except Exception:
            pass
        if self.context.ok():
            rclpy.shutdown(context=self.context)

    def __enter__(self) -> 'LiveNode':
        """Return self."""
        return self

    def __exit__(self, *exc) -> bool:
        """Close."""
        self.close()
        return False


# ====================================================================== play
class Player:
    """Publish velocity commands on a topic with a given timing."""

    def __init__(self, node: Node, topic: str = CMD_VEL, stamped: bool = False,
                 frame_id: str = bags.BASE_FRAME, depth: int = 10):
        from geometry_msgs.msg import Twist, TwistStamped
        self.node, self.stamped, self.frame_id = node, stamped, frame_id
        self._Twist, self._TwistStamped = Twist, TwistStamped
        self.pub = node.create_publisher(TwistStamped if stamped else Twist, topic, depth)
        self.topic = self.pub.topic_name
        self.sent: List[Tuple[float, Tuple[float, float, float]]] = []   # (monotonic, twist)

    def wait_for_subscribers(self, count: int = 1, timeout: float = 10.0) -> None:
        """Wait until ``count`` subscribers are matched; raise LiveError after ``timeout``."""
        if not wait_until(lambda: self.pub.get_subscription_count() >= count, timeout):
            raise LiveError(f'no subscriber on {self.topic} after {timeout:g} s '
                            f'({self.pub.get_subscription_count()} of {count} matched)')

    def publish(self, twist: Sequence[float]) -> None:
        """Publish one command now."""
        tw = self._Twist()
        tw.linear.x, tw.linear.y, tw.angular.z = (float(v) for v in twist)
        if self.stamped:
            msg = self._TwistStamped()
            msg.header.stamp = self.node.get_clock().now().to_msg()
            msg.header.frame_id = self.frame_id
            msg.twist = tw
        else:
            msg = tw
        self.pub.publish(msg)
        self.sent.append((time.monotonic(), (tw.linear.x, tw.linear.y, tw.angular.z)))

    def play(self, events: Sequence[Event], rate: float = 1.0,
             stop: Optional[threading.Event] = None,
             on_publish: Optional[Callable[[int], None]] = None) -> float:
        """
        Publish ``events`` [(t [s], twist)] at monotonic start + t / rate; return the start.

        Blocks until the last event is sent or ``stop`` is set.
        """
        if rate <= 0:
            raise LiveError(f'--rate must be > 0 (got {rate})')
        t_first = events[0][0] if events else 0.0
        start = time.monotonic()
        for i, (t, twist) in enumerate(events):
            due = start + (t - t_first) / rate
            while True:
                left = due - time.monotonic()
                if stop is not None and stop.is_set():
                    return start
                if left <= 0:
                    break
                time.sleep(min(left, 0.05))
            self.publish(twist)
            if on_publish is not None:
                on_publish(i)
        return start


# ====================================================================== record
TopicSpec = Union[Mapping[str, Optional[str]], Sequence[str]]


def parse_topics(specs: Sequence[str]) -> Dict[str, Optional[str]]:
    """['name', 'name:pkg/msg/Type', ...] -> {name: type or None}."""
    out: Dict[str, Optional[str]] = {}
    for s in specs:
        name, _, typ = s.partition(':')
        if not name:
            raise LiveError(f'bad topic {s!r}: expected NAME or NAME:pkg/msg/Type')
        out[name] = typ or None
    return out


class Recorder:
    """
    Record topics from DDS by raw subscription (bytes exact), with receive times.

    ``topics`` maps a topic name (relative names resolve in the node's namespace) to its type
    'pkg/msg/Type', or None to discover it from the graph (``discover_timeout``); a list means
    all discovered. ``path`` set: the bag is written on stop(). ``messages`` holds
    {resolved topic: [(t_ns, bytes)]} for tests.
    """

    def __init__(self, node: Node, topics: TopicSpec, path=None, storage: str = 'mcap',
                 discover_timeout: float = 5.0, depth: int = 1000, require_all: bool = True):
        self.node, self.path, self.storage = node, path, storage
        if storage not in bags.STORAGES:
            raise LiveError(f'unknown storage {storage!r}: use mcap or sqlite3')
        if path is not None and os.path.exists(path):
            raise LiveError(f'{path} exists already; not overwriting')
        if not isinstance(topics, Mapping):
            topics = dict.fromkeys(topics)
        self.types: Dict[str, str] = {}
        self.skipped: Dict[str, str] = {}
        self.messages: Dict[str, List[Tuple[int, bytes]]] = {}
        self._lock = threading.Lock()
        self._subs = []
        self.stopped = False
        resolved = {self._resolve(t): typ for t, typ in topics.items()}
        unknown = [t for t, typ in resolved.items() if not typ]
        if unknown:
            found = self._discover(unknown, discover_timeout)
            for t in unknown:
                if t in found:
                    resolved[t] = found[t]
                else:
                    self.skipped[t] = 'not discovered'
            if require_all and self.skipped:
                seen = ', '.join(sorted(n for n, _ in node.get_topic_names_and_types())) \
                    or 'none'
                raise LiveError(f'cannot find the type of {", ".join(self.skipped)} after '
                                f'{discover_timeout:g} s (topics seen: {seen}); give it as '
                                'NAME:pkg/msg/Type')
        for t, typ in resolved.items():
            if not typ:
                continue
            if typ not in bags.typestore().fielddefs:     # checked now, not when writing
                raise LiveError(f'cannot record {t}: {typ} is not a ROS 2 Jazzy type known to '
                                'rosbags, so its definition cannot be stored')
            cls = message_class(typ)
            self.types[t] = typ
            self.messages[t] = []
            self._subs.append(node.create_subscription(
                cls, t, lambda data, info, k=t: self._on(k, data, info), depth, raw=True))

    def _resolve(self, topic: str) -> str:
        try:
            return self.node.resolve_topic_name(topic)
        except Exception:
            return bags._norm_topic(topic)

    def _discover(self, topics: Sequence[str], timeout: float) -> Dict[str, str]:
        found: Dict[str, str] = {}

        def look() -> bool:
            for name, types in self.node.get_topic_names_and_types():
                if name in topics and types:
                    found[name] = types[0]
            return all(t in found for t in topics)
        wait_until(look, timeout, 0.05)
        return found

    def _on(self, topic: str, data: bytes, info=None) -> None:
        # DDS receive time (system clock, like `ros2 bag record`), not the callback's time
        t = int(info['received_timestamp']) if info and info.get('received_timestamp') \
            else time.time_ns()
        with self._lock:
            if not self.stopped:
                self.messages[topic].append((t, bytes(data)))

    def count(self, topic: str) -> int:
        """Return how many messages of ``topic`` were received so far."""
        with self._lock:
            return len(self.messages.get(self._resolve(topic), ()))

    def decode(self, topic: str, last: Optional[int] = None) -> List[Tuple[int, object]]:
        """Return [(receive time [ns], message)] of ``topic`` (only the ``last`` few if set)."""
        from rclpy.serialization import deserialize_message
        t = self._resolve(topic)
        if t not in self.types:
            return []
        cls = message_class(self.types[t])
        with self._lock:
            msgs = list(self.messages[t][-last:] if last else self.messages[t])
        return [(ts, deserialize_message(data, cls)) for ts, data in msgs]

    def wait_for_publishers(self, count: int = 1, timeout: float = 10.0) -> None:
        """Wait until every recorded topic has ``count`` matched publishers (raise LiveError)."""
        def ok() -> bool:
            return all(s.get_publisher_count() >= count for s in self._subs)
        if not wait_until(ok, timeout):
            missing = [s.topic_name for s in self._subs if s.get_publisher_count() < count]
            raise LiveError(f'no publisher on {", ".join(missing)} after {timeout:g} s')

    def stop(self) -> Dict[str, int]:
        """Stop recording, write the bag if a path was given; return message counts."""
        with self._lock:
            self.stopped = True
        for s in self._subs:
            try:
                self.node.destroy_subscription(s)
            except Exception:
                pass
        self._subs = []
        counts = {t: len(m) for t, m in self.messages.items()}
        if self.path is not None:
            self.write(self.path, self.storage)
        return counts

    def write(self, path, storage: str = 'mcap') -> None:
        """Write what was recorded as a rosbag2 (one connection per topic)."""
        with bags.BagWriter(path, storage) as w:
            for t, typ in self.types.items():
                w.add(t, typ)
            merged = sorted((ts, t, data) for t, msgs in self.messages.items()
                            for ts, data in msgs)
            for ts, t, data in merged:
                w.write(t, ts, data)


def drain(ln: LiveNode, rec: Recorder, quiet: float = 0.05, limit: float = 1.0) -> None:
    """Take what has arrived already: spin until ``quiet`` s pass without a new message."""
    def total() -> int:
        return sum(rec.count(t) for t in rec.types)
    end, last_n, last_t = time.monotonic() + limit, total(), time.monotonic()
    while time.monotonic() < end and time.monotonic() - last_t < quiet:
        ln.spin_once(0.01)
        n = total()
        if n != last_n:
            last_n, last_t = n, time.monotonic()


# ====================================================================== command line
class _Stop:
    """SIGINT / SIGTERM set a flag instead of raising."""

    def __init__(self):
        self.event = threading.Event()
        self.signal = None
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, self._handle)

    def _handle(self, signum, frame) -> None:
        self.signal = signum
        self.event.set()


def play_parser() -> argparse.ArgumentParser:
    """Return the parser of cob_mpc_play."""
    p = argparse.ArgumentParser(
        prog='cob_mpc_play',
        description='Publish the velocity command of a bag over DDS with its original timing.')
    p.add_argument('bag', help='rosbag2 directory, .mcap or .db3 file, or ROS 1 .bag')
    p.add_argument('--topic', help='velocity topic in the bag (needed when it has several)')
    p.add_argument('--rate', type=float, default=1.0, help='playback speed factor (default 1)')
    p.add_argument('--stamped', action='store_true', help='publish TwistStamped, not Twist')
    p.add_argument('--out-topic', default=CMD_VEL, help='topic to publish on (cmd_vel)')
    p.add_argument('--wait', type=float, default=10.0,
                   help='seconds to wait for a matched subscriber (default 10)')
    p.add_argument('--subscribers', type=int, default=1,
                   help='subscribers to wait for (default 1)')
    p.add_argument('--ros-args', nargs=argparse.REMAINDER, dest='ros_args',
                   help='ROS arguments (remapping, namespace)')
    return p


def play_main(argv=None) -> int:
    """Entry point of cob_mpc_play."""
    a = play_parser().parse_args(argv)
    try:
        vb = bags.read_velocity(a.bag, a.topic)
        if a.rate <= 0:
            raise LiveError(f'--rate must be > 0 (got {a.rate})')
    except (bags.BagError, LiveError) as e:
        print(f'cob_mpc_play: error: {e}', file=sys.stderr)
        return 1
    stop = _Stop()
    ros_args = ['--ros-args'] + a.ros_args if a.ros_args else None
    with LiveNode('cob_mpc_play', args=ros_args) as ln:
        try:
            player = Player(ln.node, a.out_topic, a.stamped)
            print(f'cob_mpc_play: {len(vb.stamps_ns)} commands from {vb.topic} '
                  f'({vb.duration:.1f} s) -> {player.topic} at rate {a.rate:g}; waiting for '
                  f'{a.subscribers} subscriber(s)', file=sys.stderr, flush=True)
            t_wait = time.monotonic()
            while player.pub.get_subscription_count() < a.subscribers:
                if stop.event.is_set():
                    return 130
                if time.monotonic() - t_wait > a.wait:
                    raise LiveError(f'no subscriber on {player.topic} after {a.wait:g} s')
                time.sleep(0.02)
            t0 = time.monotonic()
            player.play(vb.events, a.rate, stop.event)
        except LiveError as e:
            print(f'cob_mpc_play: error: {e}', file=sys.stderr)
            return 1
        print(f'cob_mpc_play: published {len(player.sent)} in {time.monotonic() - t0:.2f} s'
              + (' (interrupted)' if stop.event.is_set() else ''), file=sys.stderr)
    return 130 if stop.event.is_set() else 0


def record_parser() -> argparse.ArgumentParser:
    """Return the parser of cob_mpc_record."""
    p = argparse.ArgumentParser(
        prog='cob_mpc_record',
        description='Record topics from DDS (raw bytes, receive times) into a rosbag2; stop '
                    'after --duration or on Ctrl-C.')
    p.add_argument('out', help='bag directory to create')
    p.add_argument('--topic', '-t', action='append', metavar='NAME[:TYPE]',
                   help='topic to record, optionally with its type pkg/msg/Type; repeat. '
                        'Default: ' + ' '.join(DEFAULT_RECORD_TOPICS))
    p.add_argument('--duration', type=float, default=0.0,
                   help='stop after this many seconds (default: until Ctrl-C)')
    p.add_argument('--storage', choices=bags.STORAGES, default='mcap', help='default mcap')
    p.add_argument('--discover-timeout', type=float, default=5.0,
                   help='seconds to discover the types of topics given without one')
    p.add_argument('--ros-args', nargs=argparse.REMAINDER, dest='ros_args',
                   help='ROS arguments (remapping, namespace)')
    return p


def record_main(argv=None) -> int:
    """Entry point of cob_mpc_record."""
    a = record_parser().parse_args(argv)
    stop = _Stop()
    try:
        topics = parse_topics(a.topic or DEFAULT_RECORD_TOPICS)
    except LiveError as e:
        print(f'cob_mpc_record: error: {e}', file=sys.stderr)
        return 1
    ros_args = ['--ros-args'] + a.ros_args if a.ros_args else None
    with LiveNode('cob_mpc_record', spin=False, args=ros_args) as ln:
        try:
            rec = Recorder(ln.node, topics, a.out, a.storage, a.discover_timeout,
                           require_all=bool(a.topic))
        except (LiveError, bags.BagError) as e:
            print(f'cob_mpc_record: error: {e}', file=sys.stderr)
            return 1
        if not rec.types:
            print('cob_mpc_record: error: none of the topics was found: '
                  + ', '.join(topics), file=sys.stderr)
            return 1
        for t, why in rec.skipped.items():
            print(f'cob_mpc_record: skipping {t}: {why}', file=sys.stderr)
        print('cob_mpc_record: recording ' + ', '.join(f'{t} [{typ}]' for t, typ in
                                                       rec.types.items())
              + f' -> {a.out}', file=sys.stderr, flush=True)
        end = time.monotonic() + a.duration if a.duration > 0 else None
        while not stop.event.is_set() and (end is None or time.monotonic() < end):
            ln.spin_once(0.05)
        drain(ln, rec)
        counts = rec.stop()
    print('cob_mpc_record: wrote ' + ', '.join(f'{t}: {n}' for t, n in counts.items())
          + f' to {a.out}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(record_main())
