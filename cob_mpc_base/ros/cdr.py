"""
The node's messages in CDR, by hand: encoders for what it publishes, a decoder for joint_states.

rclpy converts every message between Python and C on publish and on take, field by field;
for a node that sends three messages and takes a few each period, that conversion is much
of what it costs. A ``Publisher`` also accepts the serialized bytes, and a raw subscription
hands them out, so the node encodes and decodes its few message types itself with
``struct``: the parts that do not change from one period to the next (joint names, frame
ids) are encoded once, and only the stamp and the numbers are packed each period.

The format is plain (little-endian) CDR as ROS 2's middleware writes it: a 4-byte
encapsulation header (``00 01 00 00``), then the fields in order, each number aligned to
its own size (float64 to 8 bytes) relative to the end of that header, a string as its
length (with the terminating NUL) then its bytes and the NUL, a sequence as its length then
its elements (an empty sequence is the length alone, no alignment). Padding is written as
zeros and nothing is appended after the last field (byte for byte what the rosbags
serializer writes); ``rclpy.serialization`` leaves the padding bytes uninitialised and
appends a few bytes after the last field (its buffer is sized by an estimate), which no
reader looks at.

The decoders read a JointState, and a Twist or TwistStamped, straight to the numbers the
controller needs, as rclpy would read them, and raise ``CdrError`` for bytes that are not a
well-formed message (truncated, a length that points beyond the end): the caller drops that
message and says why.
"""

import math
import struct
from typing import List, NamedTuple, Optional, Sequence, Tuple

CDR_LE = b'\x00\x01\x00\x00'      # encapsulation header: plain CDR, little-endian
HEADER_SIZE = 4

_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')
_TWIST = struct.Struct('<6d')


class CdrError(ValueError):
    """Bytes that are not a well-formed message; the text says what is wrong."""


# ====================================================================== encoding
class _Layout:
    """
    Lay out a message body: constant bytes folded together, numbers left as ``struct`` fields.

    ``fixed`` adds bytes known when the layout is built (lengths, strings, padding);
    ``numbers`` adds a field packed per message (a ``struct`` code such as ``'iI'`` or
    ``'8d'``, aligned to ``align``). ``build`` returns the ``struct.Struct`` of the whole body
    and the constant pieces, in the order they are passed to ``pack`` between the numbers.
    """

    def __init__(self):
        self.fmt = '<'
        self.size = 0                 # bytes so far, after the encapsulation header
        self.consts: List[bytes] = []
        self._pending = bytearray()

    def fixed(self, data: bytes) -> None:
        self._pending += data
        self.size += len(data)

    def align(self, n: int) -> None:
        self.fixed(b'\x00' * (-self.size % n))

    def u32(self, value: int) -> None:
        self.align(4)
        self.fixed(_U32.pack(value))

    def string(self, text: str) -> None:
        data = text.encode()
        self.u32(len(data) + 1)
        self.fixed(data + b'\x00')

    def numbers(self, code: str, align: int) -> None:
        self.align(align)
        if self._pending:
            self.fmt += f'{len(self._pending)}s'
            self.consts.append(bytes(self._pending))
            self._pending = bytearray()
        self.fmt += code
        self.size += struct.calcsize('<' + code)

    def build(self) -> Tuple[struct.Struct, Tuple[bytes, ...]]:
        if self._pending:
            self.fmt += f'{len(self._pending)}s'
            self.consts.append(bytes(self._pending))
            self._pending = bytearray()
        return struct.Struct(self.fmt), tuple(self.consts)


def stamp_of_ns(nanoseconds: int) -> Tuple[int, int]:
    """Return (sec, nanosec) of a time in ns, as ``rclpy.time.Time.to_msg`` splits it."""
    return divmod(int(nanoseconds), 1_000_000_000)


class JointStateEncoder:
    """
    Encode sensor_msgs/JointState with fixed names and frame id; positions, velocities per call.

    ``n_position`` and ``n_velocity`` values (each 0 or the number of names); effort empty.
    """

    def __init__(self, names: Sequence[str], n_position: int, n_velocity: int,
                 frame_id: str = ''):
        self.names, self.frame_id = tuple(names), frame_id
        self.n_position, self.n_velocity = n_position, n_velocity
        lay = _Layout()
        lay.numbers('iI', 4)                          # header.stamp
        lay.string(frame_id)
        lay.u32(len(self.names))
        for name in self.names:
            lay.string(name)
        for n in (n_position, n_velocity):
            lay.u32(n)
            if n:
                lay.numbers(f'{n}d', 8)
        lay.u32(0)                                    # effort: empty
        self._struct, c = lay.build()
        if n_position and n_velocity:
            self._pack = lambda s, ns, p, v: self._struct.pack(s, ns, c[0], *p, c[1], *v, c[2])
        elif n_velocity:
            self._pack = lambda s, ns, p, v: self._struct.pack(s, ns, c[0], *v, c[1])
        elif n_position:
            self._pack = lambda s, ns, p, v: self._struct.pack(s, ns, c[0], *p, c[1])
        else:
            self._pack = lambda s, ns, p, v: self._struct.pack(s, ns, c[0])

    def encode(self, sec: int, nanosec: int, position: Sequence[float] = (),
               velocity: Sequence[float] = ()) -> bytes:
        """Return the serialized message (positions and velocities as floats)."""
        return CDR_LE + self._pack(sec, nanosec, position, velocity)


class OdometryEncoder:
    """
    Encode nav_msgs/Odometry of a planar pose and twist, frame ids fixed.

    ``encode`` takes the pose (x, y), the orientation quaternion (x, y, z, w), the twist
    (vx, vy, w) and both covariances (36 values each, row-major); z, roll and pitch and
    their rates are 0.
    """

    def __init__(self, frame_id: str, child_frame_id: str):
        self.frame_id, self.child_frame_id = frame_id, child_frame_id
        lay = _Layout()
        lay.numbers('iI', 4)
        lay.string(frame_id)
        lay.string(child_frame_id)
        lay.numbers('3d4d36d3d3d36d', 8)   # pose (position, orientation, cov), twist
        self._struct, (self._frames,) = lay.build()

    def encode(self, sec: int, nanosec: int, x: float, y: float,
               quaternion: Sequence[float], twist: Sequence[float],
               pose_covariance: Sequence[float], twist_covariance: Sequence[float]) -> bytes:
        """Return the serialized message."""
        vx, vy, w = twist
        return CDR_LE + self._struct.pack(sec, nanosec, self._frames, x, y, 0.0, *quaternion,
                                          *pose_covariance, vx, vy, 0.0, 0.0, 0.0, w,
                                          *twist_covariance)


class TransformEncoder:
    """Encode tf2_msgs/TFMessage of one planar transform (z 0), frame ids fixed."""

    def __init__(self, frame_id: str, child_frame_id: str):
        self.frame_id, self.child_frame_id = frame_id, child_frame_id
        lay = _Layout()
        lay.u32(1)                          # one transform
        lay.numbers('iI', 4)
        lay.string(frame_id)
        lay.string(child_frame_id)
        lay.numbers('3d4d', 8)              # translation, rotation
        self._struct, (self._count, self._frames) = lay.build()

    def encode(self, sec: int, nanosec: int, x: float, y: float,
               quaternion: Sequence[float]) -> bytes:
        """Return the serialized message."""
        return CDR_LE + self._struct.pack(self._count, sec, nanosec, self._frames, x, y, 0.0,
                                          *quaternion)


class Float64ArrayEncoder:
    """Encode std_msgs/Float64MultiArray of ``n`` values, layout empty (no dims, offset 0)."""

    def __init__(self, n: int):
        self.n = n
        lay = _Layout()
        lay.u32(0)                          # layout.dim: empty
        lay.u32(0)                          # layout.data_offset
        lay.u32(n)
        if n:
            lay.numbers(f'{n}d', 8)
        self._struct, c = lay.build()
        self._head = c[0]

    def encode(self, values: Sequence[float]) -> bytes:
        """Return the serialized message."""
        if not self.n:
            return CDR_LE + self._head
        return CDR_LE + self._struct.pack(self._head, *values)


# ====================================================================== decoding
class JointStateData(NamedTuple):
    """What a JointState holds, decoded (the numbers as tuples of floats)."""

    sec: int
    nanosec: int
    frame_id: str
    name: List[str]
    position: Tuple[float, ...]
    velocity: Tuple[float, ...]
    effort: Tuple[float, ...]


class _Reader:
    """Read CDR fields from bytes with bounds checks; CdrError past the end."""

    def __init__(self, data: bytes):
        self.data, self.end, self.pos = data, len(data), HEADER_SIZE

    def align(self, n: int) -> None:
        self.pos += -(self.pos - HEADER_SIZE) % n

    def need(self, n: int, what: str) -> None:
        if self.pos + n > self.end:
            raise CdrError(f'truncated: {what} needs {n} bytes at offset {self.pos}, '
                           f'{self.end - self.pos} left')

    def u32(self, what: str) -> int:
        self.align(4)
        self.need(4, what)
        (v,) = _U32.unpack_from(self.data, self.pos)
        self.pos += 4
        return v

    def string(self, what: str) -> str:
        n = self.u32(what)
        self.need(n, what)
        raw = self.data[self.pos:self.pos + n]
        self.pos += n
        # as rclpy reads it: up to the first NUL (a C string), what is not UTF-8 replaced
        return raw.partition(b'\x00')[0].decode(errors='replace')

    def doubles(self, what: str) -> Tuple[float, ...]:
        n = self.u32(what + ' length')
        if not n:
            return ()
        self.align(8)
        self.need(8 * n, f'{what} ({n} values)')
        v = struct.unpack_from(f'<{n}d', self.data, self.pos)
        self.pos += 8 * n
        return v


def decode_joint_state(data: bytes) -> JointStateData:
    """
    Decode a serialized sensor_msgs/JointState; CdrError if the bytes are not one.

    Read as rclpy reads it: a string ends at its first NUL, bytes that are not UTF-8 are
    replaced. Little-endian plain CDR is read here; any other encapsulation (big-endian,
    XCDR2) is handed to rclpy's deserializer.
    """
    if len(data) < HEADER_SIZE:
        raise CdrError(f'{len(data)} bytes: shorter than the encapsulation header')
    if data[:2] != CDR_LE[:2]:
        return _decode_by_rclpy(data)
    r = _Reader(data)
    r.need(8, 'header.stamp')
    sec, nanosec = _STAMP.unpack_from(data, r.pos)
    r.pos += 8
    frame_id = r.string('header.frame_id')
    n = r.u32('name length')
    r.need(4 * n, f'name ({n} strings)')        # every string takes 4 bytes at least
    names = [r.string('name') for _ in range(n)]
    position = r.doubles('position')
    velocity = r.doubles('velocity')
    effort = r.doubles('effort')
    return JointStateData(sec, nanosec, frame_id, names, position, velocity, effort)


def _decode_by_rclpy(data: bytes) -> JointStateData:
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    try:
        m = deserialize_message(data, JointState)
    except Exception as e:          # rclpy says what the middleware found wrong
        raise CdrError(f'encapsulation {data[:2].hex()}: {e}') from None
    s = m.header.stamp
    return JointStateData(s.sec, s.nanosec, m.header.frame_id, list(m.name),
                          tuple(m.position), tuple(m.velocity), tuple(m.effort))


def decode_twist(data: bytes, stamped: bool = False
                 ) -> Tuple[Optional[Tuple[int, int]], Tuple[float, float, float]]:
    """
    Decode a serialized geometry_msgs/Twist (TwistStamped if ``stamped``); CdrError if not one.

    Return the header stamp (sec, nanosec) (None unstamped) and (linear.x, linear.y,
    angular.z), the numbers as rclpy reads them. Bytes after the last field are not looked
    at (rclpy's serializer appends some). Little-endian plain CDR is read here; any other
    encapsulation is handed to rclpy's deserializer.
    """
    if len(data) < HEADER_SIZE:
        raise CdrError(f'{len(data)} bytes: shorter than the encapsulation header')
    if data[:2] != CDR_LE[:2]:
        return _twist_by_rclpy(data, stamped)
    r = _Reader(data)
    stamp = None
    if stamped:
        r.need(8, 'header.stamp')
        stamp = _STAMP.unpack_from(data, r.pos)
        r.pos += 8
        r.string('header.frame_id')
        r.align(8)
    r.need(48, 'twist (6 values)')
    v = _TWIST.unpack_from(data, r.pos)
    return stamp, (v[0], v[1], v[5])


def _twist_by_rclpy(data: bytes, stamped: bool):
    from geometry_msgs.msg import Twist, TwistStamped
    from rclpy.serialization import deserialize_message
    try:
        m = deserialize_message(data, TwistStamped if stamped else Twist)
    except Exception as e:          # rclpy says what the middleware found wrong
        raise CdrError(f'encapsulation {data[:2].hex()}: {e}') from None
    stamp = (m.header.stamp.sec, m.header.stamp.nanosec) if stamped else None
    t = m.twist if stamped else m
    return stamp, (t.linear.x, t.linear.y, t.angular.z)


class JointSample(NamedTuple):
    """The base's joints of one JointState, in the order asked for."""

    sec: int
    nanosec: int
    position: List[float]
    velocity: List[float]


class JointStateReader:
    """
    Read the positions and velocities of some joints from serialized JointState messages.

    ``read`` returns None for a message that holds none of the joints (another part of the
    robot), else a ``JointSample``; a message that holds some of them but cannot be used
    raises ``ValueError`` (``CdrError`` for malformed bytes; the checks of
    ``common.read_joint_state`` with its texts otherwise). A publisher sends the same names
    every time: the names' bytes of the last layouts seen are kept (lengths and characters;
    the padding between them, which a writer may leave uninitialised, is not compared), and
    a message that holds them at the same place is read without decoding its names again.
    """

    CACHE_SIZE = 8

    def __init__(self, joints: Sequence[str], error=ValueError):
        self.joints = tuple(joints)
        self.joint_set = frozenset(self.joints)
        self.error = error        # raised for a message of the base that cannot be used
        # per names layout seen: (pieces (offset from the names' count, bytes), length of the
        # names' part, (number of names, where each joint is or None, what is wrong or ''))
        self._layouts: List[Tuple[Tuple[Tuple[int, bytes], ...], int, tuple]] = []

    def read(self, data: bytes) -> Optional[JointSample]:
        """Read one message (see the class)."""
        if data[:2] != CDR_LE[:2] or len(data) < 20:
            return self._slow(data)
        # header: stamp, frame id; then the names (their count first)
        (flen,) = _U32.unpack_from(data, 12)
        start = 16 + flen + (-(12 + flen) % 4)
        startswith = data.startswith
        for pieces, size, layout in self._layouts:
            for off, piece in pieces:
                if not startswith(piece, start + off):
                    break
            else:
                return self._numbers(data, start + size, layout)
        return self._slow(data, start)

    def _slow(self, data: bytes, start: Optional[int] = None) -> Optional[JointSample]:
        m = decode_joint_state(data)
        if self.joint_set.isdisjoint(m.name):
            return None
        layout = self._layout(m.name)
        if start is not None and len(self._layouts) < self.CACHE_SIZE:
            pieces, off = [(0, _U32.pack(len(m.name)))], 4
            for name in m.name:
                off += -off % 4           # start is 4-aligned (from the end of the header)
                raw = name.encode()
                pieces.append((off, _U32.pack(len(raw) + 1) + raw + b'\x00'))
                off += len(pieces[-1][1])
            if all(data.startswith(p, start + o) for o, p in pieces):   # as written
                self._layouts.append((tuple(pieces), off, layout))
        return self._sample(m.sec, m.nanosec, m.position, m.velocity, layout)

    def _layout(self, names: List[str]) -> Tuple[int, Optional[List[int]], str]:
        """Return (number of names, where each joint is or None, what is wrong or '')."""
        n = len(names)
        index = {name: i for i, name in enumerate(names)}
        if len(index) != n:
            return n, None, 'duplicate joint names'
        missing = [j for j in self.joints if j not in index]
        if missing:
            return n, None, 'missing joints ' + ', '.join(missing)
        return n, [index[j] for j in self.joints], ''

    def _numbers(self, data: bytes, pos: int, layout) -> JointSample:
        r = _Reader(data)
        r.pos = pos
        (sec, nanosec) = _STAMP.unpack_from(data, HEADER_SIZE)
        position = r.doubles('position')
        velocity = r.doubles('velocity')
        r.doubles('effort')
        return self._sample(sec, nanosec, position, velocity, layout)

    def _sample(self, sec, nanosec, position, velocity, layout) -> JointSample:
        n, sel, problem = layout
        if len(velocity) != n:
            raise self.error(f'{len(velocity)} velocities for {n} joint names')
        if len(position) != n:
            raise self.error(f'{len(position)} positions for {n} joint names')
        if sel is None:
            raise self.error(problem)
        return JointSample(sec, nanosec, [position[i] for i in sel],
                           [velocity[i] for i in sel])


def all_finite(values: Sequence[float]) -> bool:
    """Tell whether every value is finite."""
    isfinite = math.isfinite
    for v in values:
        if not isfinite(v):
            return False
    return True
