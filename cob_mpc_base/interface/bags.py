"""
Bags in and out, with the ``rosbags`` library only (no rclpy, no ROS install).

Reading: the velocity command of a bag (``geometry_msgs/Twist`` or ``TwistStamped``) from a
rosbag2 directory (sqlite3 or mcap), a bare ``.db3`` / ``.mcap`` file, or a ROS 1 ``.bag``;
its timing is the receive (log) time of each message, as ``ros2 bag play`` replays it.

Writing: a rosbag2 (mcap or sqlite3) with ROS 2 Jazzy message types, serialized by rosbags'
CDR serializer, the same bytes ``ros2 bag record`` stores. ``write_run`` turns a closed-loop
run (``sim.RunLog``) into the topics the ROS nodes publish, with their conventions:
``joint_command`` and ``joint_states`` carry the 8 joint names (steer joints, then drive
joints); ``joint_command.position`` holds the steer angle targets and NaN for the drives,
``velocity`` the steer rates then the drive rates; ``ground_truth/odom`` is the true pose and
body twist in ``odom`` -> ``base_link``.

Every failure to read a bag is a ``BagError`` with a one-line message that says what is wrong.
"""

from dataclasses import dataclass, field
from pathlib import Path
import shutil
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

from .conventions import (BASE_FRAME, CMD_VEL, GROUND_TRUTH, JOINT_COMMAND,
                          joint_command_arrays, JOINT_STATES, ODOM_FRAME, quaternion_from_yaw)

TWIST = 'geometry_msgs/msg/Twist'
TWIST_STAMPED = 'geometry_msgs/msg/TwistStamped'
JOINT_STATE = 'sensor_msgs/msg/JointState'
ODOMETRY = 'nav_msgs/msg/Odometry'
VELOCITY_TYPES = (TWIST, TWIST_STAMPED)
STORAGES = ('mcap', 'sqlite3')

# Topics of a replay bag and their types (the names the nodes use, made absolute as
# `ros2 bag record` stores them).
CMD_VEL_TOPIC, JOINT_COMMAND_TOPIC = '/' + CMD_VEL, '/' + JOINT_COMMAND
JOINT_STATES_TOPIC, GROUND_TRUTH_TOPIC = '/' + JOINT_STATES, '/' + GROUND_TRUTH
RUN_TOPICS = ((CMD_VEL_TOPIC, TWIST), (JOINT_COMMAND_TOPIC, JOINT_STATE),
              (JOINT_STATES_TOPIC, JOINT_STATE), (GROUND_TRUTH_TOPIC, ODOMETRY))


class BagError(Exception):
    """A bag cannot be used; the message is one line that says why."""


def typestore():
    """Return the ROS 2 Jazzy typestore of rosbags (cached)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        from rosbags.typesys import get_typestore, Stores
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


_TYPESTORE = None


def _one_line(err: BaseException) -> str:
    text = ' '.join(str(err).split()) or type(err).__name__
    return text if len(text) <= 300 else text[:297] + '...'


def _norm_topic(topic: str) -> str:
    return topic if topic.startswith('/') else '/' + topic


# ====================================================================== reading
@dataclass
class TopicInfo:
    """One topic of a bag: name, type and message count."""

    topic: str
    msgtype: str
    count: int


@dataclass
class VelocityBag:
    """The velocity command of a bag, ready for ``sim.simulate``."""

    path: str
    topic: str
    msgtype: str
    stamps_ns: np.ndarray          # (M,) receive times [ns since the epoch], sorted
    twists: np.ndarray             # (M, 3) vx, vy, w
    frame_ids: List[str] = field(default_factory=list)   # TwistStamped only
    topics: List[TopicInfo] = field(default_factory=list)

    @property
    def start_ns(self) -> int:
        """Receive time of the first command [ns]: time zero of the replay."""
        return int(self.stamps_ns[0])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last command."""
        return float(self.stamps_ns[-1] - self.stamps_ns[0]) * 1e-9

    @property
    def events(self) -> List[Tuple[float, Tuple[float, float, float]]]:
        """[(t, (vx, vy, w))] with t in seconds after the first command."""
        rel = (self.stamps_ns - self.stamps_ns[0]) * 1e-9
        return [(float(t), (float(v[0]), float(v[1]), float(v[2])))
                for t, v in zip(rel, self.twists)]


def _open_reader(path: Path):
    from rosbags.highlevel import AnyReader
    if not path.exists():
        raise BagError(f'{path}: no such file or directory')
    if path.is_dir() and not (path / 'metadata.yaml').exists():
        found = sorted(p.name for p in path.iterdir() if p.suffix in ('.mcap', '.db3', '.bag'))
        hint = f' (it holds {", ".join(found)}: pass that file instead)' if found else ''
        raise BagError(f'{path}: not a rosbag2 directory, metadata.yaml is missing{hint}')
    if path.is_file() and path.suffix not in ('.mcap', '.db3', '.bag'):
        raise BagError(f'{path}: not a bag (expected a rosbag2 directory, a .mcap or .db3 '
                       'file, or a ROS 1 .bag file)')
    try:
        reader = AnyReader([path], default_typestore=typestore())
        reader.open()
    except BagError:
        raise
    except Exception as e:      # rosbags raises many kinds; every one means: unreadable
        raise BagError(f'{path}: cannot open bag (truncated or corrupt? a killed recording can '
                       f'be repaired with `mcap recover` or `ros2 bag reindex`): '
                       f'{_one_line(e)}') from None
    return reader


def list_topics(path) -> List[TopicInfo]:
    """Return every topic of a bag with its type and message count."""
    reader = _open_reader(Path(path))
    try:
        return _topics(reader)
    finally:
        reader.close()


def _topics(reader) -> List[TopicInfo]:
    out: Dict[str, TopicInfo] = {}
    for c in reader.connections:
        info = out.setdefault(c.topic, TopicInfo(c.topic, c.msgtype, 0))
        info.count += int(c.msgcount or 0)
        if info.msgtype != c.msgtype:
            info.msgtype = info.msgtype + '|' + c.msgtype
    return sorted(out.values(), key=lambda i: i.topic)


def _describe(topics: Sequence[TopicInfo]) -> str:
    return ', '.join(f'{t.topic} [{t.msgtype}]' for t in topics) or 'none'


def choose_velocity_topic(topics: Sequence[TopicInfo], topic: Optional[str] = None
                          ) -> TopicInfo:
    """
    Pick the velocity topic: ``topic`` if given, else the only Twist/TwistStamped topic.

    Raises BagError naming the candidates when there is none, several, or ``topic`` is not
    a velocity topic.
    """
    vel = [t for t in topics if t.msgtype in VELOCITY_TYPES]
    if topic is not None:
        want = _norm_topic(topic)
        match = [t for t in topics if t.topic == want or t.topic == topic]
        if not match:
            raise BagError(f'topic {want} is not in the bag; velocity topics: {_describe(vel)}')
        if match[0].msgtype not in VELOCITY_TYPES:
            raise BagError(f'topic {match[0].topic} has type {match[0].msgtype}, not '
                           f'geometry_msgs/msg/Twist or TwistStamped; velocity topics: '
                           f'{_describe(vel)}')
        return match[0]
    if not vel:
        raise BagError('no Twist or TwistStamped topic in the bag; its topics: '
                       + _describe(topics))
    if len(vel) > 1:
        raise BagError(f'{len(vel)} velocity topics in the bag, choose one with --topic: '
                       + _describe(vel))
    return vel[0]


def read_velocity(path, topic: Optional[str] = None) -> VelocityBag:
    """Read the velocity command of a bag (see the module docstring); raise BagError."""
    path = Path(path)
    reader = _open_reader(path)
    try:
        topics = _topics(reader)
        try:
            info = choose_velocity_topic(topics, topic)
        except BagError as e:
            raise BagError(f'{path}: {e}') from None
        cons = [c for c in reader.connections if c.topic == info.topic]
        stamps, twists, frames = [], [], []
        i = -1
        try:
            for i, (con, t_ns, raw) in enumerate(reader.messages(connections=cons)):
                try:
                    msg = reader.deserialize(raw, con.msgtype)
                except Exception as e:
                    raise BagError(f'{path}: message {i} on {info.topic} cannot be decoded '
                                   f'(truncated or corrupt bag?): {_one_line(e)}') from None
                tw = getattr(msg, 'twist', msg)
                if info.msgtype == TWIST_STAMPED:
                    frames.append(msg.header.frame_id)
                stamps.append(int(t_ns))
                twists.append((float(tw.linear.x), float(tw.linear.y), float(tw.angular.z)))
        except BagError:
            raise
        except Exception as e:
            raise BagError(f'{path}: reading {info.topic} failed after {i + 1} messages '
                           f'(truncated or corrupt bag?): {_one_line(e)}') from None
    finally:
        try:
            reader.close()
        except Exception:
            pass
    if not stamps:
        raise BagError(f'{path}: topic {info.topic} has no messages')
    order = np.argsort(np.asarray(stamps, dtype=np.int64), kind='stable')
    return VelocityBag(str(path), info.topic, info.msgtype,
                       np.asarray(stamps, dtype=np.int64)[order],
                       np.asarray(twists, dtype=float).reshape(-1, 3)[order],
                       [frames[k] for k in order] if frames else [], topics)


def read_raw(path, topics: Optional[Iterable[str]] = None
             ) -> Dict[str, List[Tuple[int, bytes]]]:
    """Return {topic: [(t_ns, raw bytes)]} of a bag (all topics, or the given ones)."""
    reader = _open_reader(Path(path))
    try:
        want = None if topics is None else {_norm_topic(t) for t in topics}
        cons = [c for c in reader.connections if want is None or c.topic in want]
        out: Dict[str, List[Tuple[int, bytes]]] = {c.topic: [] for c in cons}
        for con, t_ns, raw in reader.messages(connections=cons):
            out[con.topic].append((int(t_ns), bytes(raw)))
        return out
    except BagError:
        raise
    except Exception as e:
        raise BagError(f'{path}: cannot read bag: {_one_line(e)}') from None
    finally:
        try:
            reader.close()
        except Exception:
            pass


def read_messages(path, topic: str) -> List[Tuple[int, object]]:
    """Return [(t_ns, message)] of one topic, deserialized with the bag's types."""
    reader = _open_reader(Path(path))
    try:
        cons = [c for c in reader.connections if c.topic == _norm_topic(topic)]
        return [(int(t), reader.deserialize(raw, c.msgtype))
                for c, t, raw in reader.messages(connections=cons)]
    except BagError:
        raise
    except Exception as e:
        raise BagError(f'{path}: cannot read {topic}: {_one_line(e)}') from None
    finally:
        try:
            reader.close()
        except Exception:
            pass


# ====================================================================== writing
class BagWriter:
    """
    A rosbag2 writer for ROS 2 Jazzy types: ``add(topic, type)``, then ``write``.

    ``write`` takes a message object of the typestore (serialized here) or raw CDR bytes
    (stored as they are). Use as a context manager; the directory must not exist yet.
    """

    def __init__(self, path, storage: str = 'mcap', overwrite: bool = False):
        from rosbags.rosbag2 import StoragePlugin, Writer
        if storage not in STORAGES:
            raise BagError(f'unknown storage {storage!r}: use mcap or sqlite3')
        self.path = Path(path)
        if self.path.exists() and overwrite and (self.path / 'metadata.yaml').exists():
            shutil.rmtree(self.path)
        plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
        self._writer = Writer(self.path, version=9, storage_plugin=plugin)
        self._conns: Dict[str, object] = {}
        self._types: Dict[str, str] = {}
        self.counts: Dict[str, int] = {}
        self._open = False

    def __enter__(self) -> 'BagWriter':
        """Open the bag."""
        self.start()
        return self

    def __exit__(self, *exc) -> bool:
        """Close the bag (also after an error, so what was written stays readable)."""
        self.close()
        return False

    def start(self) -> None:
        """Create the bag directory and its storage file."""
        self._writer.open()
        self._open = True

    def close(self) -> None:
        """Write the metadata and the index; safe to call twice."""
        if self._open:
            self._open = False
            self._writer.close()

    def add(self, topic: str, msgtype: str, msgdef: Optional[str] = None,
            rihs01: Optional[str] = None) -> None:
        """Declare a topic; known Jazzy types need no definition."""
        topic = _norm_topic(topic)
        if topic in self._conns:
            return
        if msgdef is None and msgtype not in typestore().fielddefs:
            raise BagError(f'message type {msgtype} is unknown to the Jazzy typestore')
        self._conns[topic] = self._writer.add_connection(
            topic, msgtype, typestore=typestore() if msgdef is None else None,
            msgdef=msgdef, rihs01=rihs01)
        self._types[topic] = msgtype
        self.counts[topic] = 0

    def write(self, topic: str, t_ns: int, msg) -> None:
        """Write one message (object or raw bytes) at log time ``t_ns``."""
        topic = _norm_topic(topic)
        if isinstance(msg, (bytes, bytearray, memoryview)):
            data = bytes(msg)
        else:
            data = typestore().serialize_cdr(msg, self._types[topic])
        self._writer.write(self._conns[topic], int(t_ns), data)
        self.counts[topic] += 1


# ---------------------------------------------------------------- message builders
def _time(t_ns: int):
    Time = typestore().types['builtin_interfaces/msg/Time']
    return Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))


def _header(t_ns: int, frame: str = ''):
    Header = typestore().types['std_msgs/msg/Header']
    return Header(stamp=_time(t_ns), frame_id=frame)


def twist_msg(v: Sequence[float]):
    """Return a geometry_msgs/Twist of (vx, vy, w)."""
    T = typestore().types
    return T[TWIST](linear=T['geometry_msgs/msg/Vector3'](x=float(v[0]), y=float(v[1]), z=0.0),
                    angular=T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=float(v[2])))


def twist_stamped_msg(t_ns: int, v: Sequence[float], frame: str = BASE_FRAME):
    """Return a geometry_msgs/TwistStamped of (vx, vy, w) stamped ``t_ns``."""
    return typestore().types[TWIST_STAMPED](header=_header(t_ns, frame), twist=twist_msg(v))


def joint_state_msg(t_ns: int, names: Sequence[str], position, velocity):
    """Return a sensor_msgs/JointState (effort empty)."""
    return typestore().types[JOINT_STATE](
        header=_header(t_ns), name=list(names),
        position=np.asarray(position, dtype=np.float64),
        velocity=np.asarray(velocity, dtype=np.float64),
        effort=np.zeros(0, dtype=np.float64))


def odometry_msg(t_ns: int, pose: Sequence[float], twist: Sequence[float]):
    """Return a nav_msgs/Odometry: pose (x, y, yaw) in odom, body twist in base_link."""
    T = typestore().types
    V3, cov = T['geometry_msgs/msg/Vector3'], np.zeros(36, dtype=np.float64)
    x, y, yaw = (float(v) for v in pose)
    qx, qy, qz, qw = quaternion_from_yaw(yaw)
    pose_msg = T['geometry_msgs/msg/PoseWithCovariance'](
        pose=T['geometry_msgs/msg/Pose'](
            position=T['geometry_msgs/msg/Point'](x=x, y=y, z=0.0),
            orientation=T['geometry_msgs/msg/Quaternion'](x=qx, y=qy, z=qz, w=qw)),
        covariance=cov)
    twist_cov = T['geometry_msgs/msg/TwistWithCovariance'](
        twist=T[TWIST](linear=V3(x=float(twist[0]), y=float(twist[1]), z=0.0),
                       angular=V3(x=0.0, y=0.0, z=float(twist[2]))),
        covariance=cov.copy())
    return T[ODOMETRY](header=_header(t_ns, ODOM_FRAME), child_frame_id=BASE_FRAME,
                       pose=pose_msg, twist=twist_cov)


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def write_run(log, path, start_ns: int, storage: str = 'mcap',
              cmd_events: Optional[Sequence[Tuple[int, Sequence[float]]]] = None
              ) -> Dict[str, int]:
    """
    Write a closed-loop run as the nodes' topics; return the message count per topic.

    ``cmd_vel``: the commands as received (``cmd_events`` = [(t_ns, twist)], default the
    run's events); ``joint_command``: one per 20 ms tick, stamped at the tick;
    ``joint_states`` and ``ground_truth/odom``: one per 10 ms plant sample. Times are
    ``start_ns`` plus the simulated time, so they line up with the input bag.
    """
    g = log.cfg.geometry
    names = g.joint_names
    if cmd_events is None:
        cmd_events = [(start_ns + _ns(t), v) for t, v in log.events]
    with BagWriter(path, storage, overwrite=True) as w:
        for topic, msgtype in RUN_TOPICS:
            w.add(topic, msgtype)
        for t_ns, v in cmd_events:
            w.write(CMD_VEL_TOPIC, t_ns, twist_msg(v))
        for k in range(len(log.t)):
            t_ns = start_ns + _ns(log.t[k])
            w.write(JOINT_COMMAND_TOPIC, t_ns, joint_state_msg(
                t_ns, names, *joint_command_arrays(log.steer[k], log.steer_rate[k],
                                                   log.drive_rate[k])))
        for j in range(len(log.plant_t)):
            t_ns = start_ns + _ns(log.plant_t[j])
            w.write(JOINT_STATES_TOPIC, t_ns, joint_state_msg(
                t_ns, names, np.r_[log.plant_steer[j], log.plant_drive_pos[j]],
                np.r_[log.plant_steer_rate[j], log.plant_drive_rate[j]]))
            w.write(GROUND_TRUTH_TOPIC, t_ns, odometry_msg(t_ns, log.pose[j], log.twist[j]))
        return dict(w.counts)


# ---------------------------------------------------------------- velocity bags
def write_velocity_bag(path, events: Sequence[Tuple[int, Sequence[float]]],
                       storage: str = 'mcap', topic: str = CMD_VEL_TOPIC, stamped: bool = False,
                       frame: str = BASE_FRAME) -> None:
    """
    Write a bag holding only a velocity topic: ``events`` = [(t_ns, (vx, vy, w))].

    ``storage`` is mcap, sqlite3 or ros1 (a ROS 1 .bag file at ``path``, for reader tests).
    """
    if storage == 'ros1':
        _write_ros1(Path(path), events, topic, stamped, frame)
        return
    with BagWriter(path, storage) as w:
        w.add(topic, TWIST_STAMPED if stamped else TWIST)
        for t_ns, v in events:
            w.write(topic, t_ns, twist_stamped_msg(t_ns, v, frame) if stamped
                    else twist_msg(v))


def _write_ros1(path: Path, events, topic: str, stamped: bool, frame: str) -> None:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import get_typestore, Stores
    ts1 = get_typestore(Stores.ROS1_NOETIC)
    T = ts1.types
    msgtype = 'geometry_msgs/msg/TwistStamped' if stamped else 'geometry_msgs/msg/Twist'
    with Writer(path) as w:
        con = w.add_connection(topic, msgtype, typestore=ts1)
        seq = 0
        for t_ns, v in events:
            tw = T['geometry_msgs/msg/Twist'](
                linear=T['geometry_msgs/msg/Vector3'](x=float(v[0]), y=float(v[1]), z=0.0),
                angular=T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=float(v[2])))
            if stamped:
                hdr = T['std_msgs/msg/Header'](
                    seq=seq, stamp=T['builtin_interfaces/msg/Time'](
                        sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000)),
                    frame_id=frame)
                tw = T['geometry_msgs/msg/TwistStamped'](header=hdr, twist=tw)
            seq += 1
            w.write(con, int(t_ns), ts1.serialize_ros1(tw, msgtype))


def copy_topics(src, dst, topics: Sequence[str], storage: Optional[str] = None) -> Dict[str, int]:
    """
    Copy some topics of a rosbag2 to a new rosbag2, bytes and log times unchanged.

    ``storage`` defaults to the source's storage. Used to trim a recording to its cmd_vel.
    """
    reader = _open_reader(Path(src))
    try:
        if storage is None:
            storage = storage_of(src)
        want = {_norm_topic(t) for t in topics}
        cons = [c for c in reader.connections if c.topic in want]
        with BagWriter(dst, storage) as w:
            for c in cons:
                w.add(c.topic, c.msgtype)
            for c, t_ns, raw in reader.messages(connections=cons):
                w.write(c.topic, t_ns, bytes(raw))
            return dict(w.counts)
    finally:
        reader.close()


def storage_of(path) -> str:
    """Return 'mcap', 'sqlite3' or 'ros1' for a bag path (by its files)."""
    p = Path(path)
    if p.suffix == '.bag':
        return 'ros1'
    files = [p] if p.is_file() else list(p.iterdir())
    if any(f.suffix == '.mcap' for f in files):
        return 'mcap'
    if any(f.suffix == '.db3' for f in files):
        return 'sqlite3'
    raise BagError(f'{path}: no .mcap or .db3 storage file')


__all__ = ['BagError', 'BagWriter', 'VelocityBag', 'TopicInfo', 'read_velocity', 'read_raw',
           'read_messages', 'list_topics', 'choose_velocity_topic', 'write_run',
           'write_velocity_bag', 'copy_topics', 'storage_of']
