"""
The hand-written CDR of ros/cdr.py against two independent serializers, and fuzzed.

Encoders: byte for byte what rosbags' CDR serializer writes for the same message, and what
rclpy reads back is the message; rclpy's own serializer differs only in padding bytes (it
leaves them uninitialised) and in a few bytes it appends after the last field. The names
and frame ids take every length mod 8, so every alignment case is met. Decoder: on valid
messages of any names and lengths, exactly what rclpy's deserializer reads; on truncated,
mutated and random bytes, it fails where rclpy fails and reads what rclpy reads where
rclpy succeeds, and never raises anything but CdrError (the JointState and the Twist and
TwistStamped decoders alike). The JointState reader gives what
``common.read_joint_state`` gives (or its error text), first and from its names cache.
"""

import math
import random
import struct

from cob_mpc_base.ros import cdr, common
from geometry_msgs.msg import TransformStamped, Twist, TwistStamped
from hypothesis import given, HealthCheck, settings, strategies as st
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import get_typestore, Stores
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from tf2_msgs.msg import TFMessage

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
JOINTS = tuple(w + s for s in ('_caster_rotation_joint', '_caster_r_wheel_joint')
               for w in ('fl', 'bl', 'br', 'fr'))
LENGTHS = range(0, 10)          # name / frame id lengths: every alignment of what follows
FAST = settings(max_examples=200, deadline=None,
                suppress_health_check=[HealthCheck.too_slow])
c_text = st.text(st.characters(blacklist_characters='\x00', blacklist_categories=('Cs',)),
                 max_size=12)
number = st.floats(allow_nan=True, allow_infinity=True)


def same_numbers(a, b) -> bool:
    """Tell whether two float sequences are equal, NaN equal to NaN, -0.0 to -0.0."""
    a, b = list(a), list(b)
    return len(a) == len(b) and all(struct.pack('<d', x) == struct.pack('<d', y)
                                    for x, y in zip(a, b))


def rosbags_bytes(msg, typename: str) -> bytes:
    """Return what rosbags' CDR serializer writes."""
    return bytes(TS.serialize_cdr(msg, typename))


def stamp(sec, nanosec):
    """Build a rosbags header of a stamp and a frame id."""
    return T['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec)


def header(sec, nanosec, frame_id):
    """Build a rosbags std_msgs/Header."""
    return T['std_msgs/msg/Header'](stamp=stamp(sec, nanosec), frame_id=frame_id)


def assert_rclpy_agrees(mine: bytes, msg_type):
    """Read the bytes with rclpy; its own serialization differs only where mine has padding."""
    msg = deserialize_message(mine, msg_type)
    ref = serialize_message(msg)
    assert 0 <= len(ref) - len(mine) < 16     # what rclpy appends, no reader looks at
    assert ref[:4] == mine[:4] == cdr.CDR_LE
    for i, (a, b) in enumerate(zip(mine, ref)):
        assert a == b or a == 0, f'byte {i}: {a} written, rclpy {b}'
    return msg


# ====================================================================== encoders
@pytest.mark.parametrize('length', LENGTHS)
@pytest.mark.parametrize('with_positions', [True, False])
def test_joint_state_encoder_is_the_cdr_of_the_message(length, with_positions):
    names = ['j' * length, 'k' * ((length + 3) % 10), 'fl_caster_rotation_joint']
    frame = 'f' * ((3 * length) % 10)
    n = len(names)
    pos = [0.25 * i - 0.5 for i in range(n)] if with_positions else []
    vel = [math.nan, -1.5, 1e300]
    enc = cdr.JointStateEncoder(names, len(pos), n, frame_id=frame)
    mine = enc.encode(1765000000 + length, 999_999_999, pos, vel)
    ref = rosbags_bytes(T['sensor_msgs/msg/JointState'](
        header=header(1765000000 + length, 999_999_999, frame), name=names,
        position=np.array(pos, dtype=float), velocity=np.array(vel), effort=np.array([])),
        'sensor_msgs/msg/JointState')
    assert mine == ref
    m = assert_rclpy_agrees(mine, JointState)
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == (1765000000 + length, 999_999_999)
    assert m.header.frame_id == frame and list(m.name) == names
    assert same_numbers(m.position, pos) and same_numbers(m.velocity, vel)
    assert len(m.effort) == 0


def test_joint_state_encoder_of_the_base_joints():
    enc = cdr.JointStateEncoder(JOINTS, 8, 8)
    pos = [0.1, -0.2, 3.0, -3.1] + [math.nan] * 4
    vel = [1.0, -2.0, 0.0, -0.0, 5.0, 6.0, -7.0, 8.0]
    mine = enc.encode(12, 34, pos, vel)
    m = assert_rclpy_agrees(mine, JointState)
    assert list(m.name) == list(JOINTS)
    assert same_numbers(m.position, pos) and same_numbers(m.velocity, vel)
    assert cdr.decode_joint_state(mine).name == list(JOINTS)


@pytest.mark.parametrize('length', LENGTHS)
def test_odometry_encoder_is_the_cdr_of_the_message(length):
    frame, child = 'o' * length, 'b' * ((length + 5) % 10)
    pcov = [float(i) for i in range(36)]
    tcov = [0.5 * i for i in range(36)]
    q = (0.0, 0.0, math.sin(0.3), math.cos(0.3))
    mine = cdr.OdometryEncoder(frame, child).encode(7, 8, 1.5, -2.5, q, (0.1, -0.2, 0.3),
                                                    pcov, tcov)
    V3, Q = T['geometry_msgs/msg/Vector3'], T['geometry_msgs/msg/Quaternion']
    ref = rosbags_bytes(T['nav_msgs/msg/Odometry'](
        header=header(7, 8, frame), child_frame_id=child,
        pose=T['geometry_msgs/msg/PoseWithCovariance'](
            pose=T['geometry_msgs/msg/Pose'](
                position=T['geometry_msgs/msg/Point'](x=1.5, y=-2.5, z=0.0),
                orientation=Q(x=q[0], y=q[1], z=q[2], w=q[3])),
            covariance=np.array(pcov)),
        twist=T['geometry_msgs/msg/TwistWithCovariance'](
            twist=T['geometry_msgs/msg/Twist'](linear=V3(x=0.1, y=-0.2, z=0.0),
                                               angular=V3(x=0.0, y=0.0, z=0.3)),
            covariance=np.array(tcov))), 'nav_msgs/msg/Odometry')
    assert mine == ref
    m = assert_rclpy_agrees(mine, Odometry)
    assert m.header.frame_id == frame and m.child_frame_id == child
    assert (m.pose.pose.position.x, m.pose.pose.position.y) == (1.5, -2.5)
    assert m.pose.pose.orientation.z == q[2] and m.twist.twist.angular.z == 0.3
    assert list(m.pose.covariance) == pcov and list(m.twist.covariance) == tcov


@pytest.mark.parametrize('length', LENGTHS)
def test_transform_encoder_is_the_cdr_of_the_message(length):
    frame, child = 'o' * ((length + 1) % 10), 'b' * length
    q = (0.0, 0.0, -0.6, 0.8)
    mine = cdr.TransformEncoder(frame, child).encode(3, 4, -1.0, 2.0, q)
    ref = rosbags_bytes(T['tf2_msgs/msg/TFMessage'](transforms=[
        T['geometry_msgs/msg/TransformStamped'](
            header=header(3, 4, frame), child_frame_id=child,
            transform=T['geometry_msgs/msg/Transform'](
                translation=T['geometry_msgs/msg/Vector3'](x=-1.0, y=2.0, z=0.0),
                rotation=T['geometry_msgs/msg/Quaternion'](x=q[0], y=q[1], z=q[2],
                                                           w=q[3])))]),
        'tf2_msgs/msg/TFMessage')
    assert mine == ref
    m = assert_rclpy_agrees(mine, TFMessage)
    tf = m.transforms[0]
    assert isinstance(tf, TransformStamped) and len(m.transforms) == 1
    assert tf.header.frame_id == frame and tf.child_frame_id == child
    assert (tf.transform.translation.x, tf.transform.translation.y) == (-1.0, 2.0)
    assert (tf.transform.rotation.z, tf.transform.rotation.w) == (-0.6, 0.8)


@pytest.mark.parametrize('n', [0, 1, 4, 5])
def test_float64_array_encoder_is_the_cdr_of_the_message(n):
    values = [1.0 + i for i in range(n)]
    mine = cdr.Float64ArrayEncoder(n).encode(values)
    ref = rosbags_bytes(T['std_msgs/msg/Float64MultiArray'](
        layout=T['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0),
        data=np.array(values, dtype=float)), 'std_msgs/msg/Float64MultiArray')
    assert mine == ref
    assert list(assert_rclpy_agrees(mine, Float64MultiArray).data) == values


def test_stamp_of_ns_splits_as_rclpy_does():
    from rclpy.time import Time
    for ns in (0, 1, 999_999_999, 1_000_000_000, 1765432109_876543210):
        t = Time(nanoseconds=ns).to_msg()
        assert cdr.stamp_of_ns(ns) == (t.sec, t.nanosec)


# ====================================================================== decoder
def joint_state(frame, names, position, velocity, effort, sec=0, nanosec=0) -> JointState:
    """Build a JointState message."""
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
    m.header.frame_id = frame
    m.name, m.position, m.velocity, m.effort = names, position, velocity, effort
    return m


def assert_decoded_as_rclpy(data: bytes):
    """Decode with both; both fail, or both read the same."""
    try:
        ref = deserialize_message(data, JointState)
    except Exception:
        ref = None
    try:
        got = cdr.decode_joint_state(data)
    except cdr.CdrError:
        got = None
    assert (ref is None) == (got is None), (data.hex(), ref, got)
    if ref is not None:
        assert (got.sec, got.nanosec) == (ref.header.stamp.sec, ref.header.stamp.nanosec)
        assert got.frame_id == ref.header.frame_id and got.name == list(ref.name)
        assert same_numbers(got.position, ref.position)
        assert same_numbers(got.velocity, ref.velocity)
        assert same_numbers(got.effort, ref.effort)
    return got


messages = st.builds(joint_state, c_text, st.lists(c_text, max_size=6),
                     st.lists(number, max_size=7), st.lists(number, max_size=7),
                     st.lists(number, max_size=3), st.integers(-2**31, 2**31 - 1),
                     st.integers(0, 2**32 - 1))


@FAST
@given(messages)
def test_decoder_reads_valid_messages_as_rclpy(m):
    data = serialize_message(m)
    got = assert_decoded_as_rclpy(data)
    assert got is not None
    assert got.name == list(m.name)


@FAST
@given(messages, st.data())
def test_decoder_on_broken_bytes_fails_or_reads_as_rclpy(m, data):
    raw = bytearray(serialize_message(m))
    kind = data.draw(st.sampled_from(['truncate', 'flip', 'lie', 'random']))
    if kind == 'truncate':
        raw = raw[:data.draw(st.integers(0, len(raw)))]
    elif kind == 'flip':
        for _ in range(data.draw(st.integers(1, 4))):
            raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    elif kind == 'lie':             # a length (any 4-aligned word) that says something else
        i = 4 + 4 * data.draw(st.integers(0, (len(raw) - 8) // 4))
        raw[i:i + 4] = struct.pack('<I', data.draw(st.sampled_from(
            [0, 1, 2, 3, 5, 8, 255, 1000, 2**31, 2**32 - 1])))
    else:
        raw = bytearray(data.draw(st.binary(max_size=80)))
    assert_decoded_as_rclpy(bytes(raw))


def test_decoder_reads_other_encapsulations_through_rclpy():
    data = serialize_message(joint_state('f', ['a'], [1.0], [2.0], []))
    big = b'\x00\x00\x00\x00' + data[4:]      # the same bytes read as big-endian
    assert_decoded_as_rclpy(big)
    with pytest.raises(cdr.CdrError):
        cdr.decode_joint_state(b'\x00\x01')


# ====================================================================== twist decoder
def twist_message(stamped, frame, v, sec=0, nanosec=0):
    """Build a Twist (or a TwistStamped) of six numbers."""
    m = TwistStamped() if stamped else Twist()
    t = m.twist if stamped else m
    t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z = v
    if stamped:
        m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
        m.header.frame_id = frame
    return m


def assert_twist_decoded_as_rclpy(data: bytes, stamped: bool):
    """Decode with both; both fail, or both read the same stamp and numbers."""
    try:
        ref = deserialize_message(data, TwistStamped if stamped else Twist)
    except Exception:
        ref = None
    try:
        got = cdr.decode_twist(data, stamped)
    except cdr.CdrError:
        got = None
    assert (ref is None) == (got is None), (data.hex(), ref, got)
    if ref is not None:
        t = ref.twist if stamped else ref
        assert same_numbers(got[1], (t.linear.x, t.linear.y, t.angular.z))
        assert got[0] == ((ref.header.stamp.sec, ref.header.stamp.nanosec) if stamped
                          else None)
    return got


twists = st.builds(twist_message, st.booleans(), c_text, st.tuples(*[number] * 6),
                   st.integers(-2**31, 2**31 - 1), st.integers(0, 2**32 - 1))


@FAST
@given(twists)
def test_twist_decoder_reads_valid_messages_as_rclpy(m):
    stamped = isinstance(m, TwistStamped)
    got = assert_twist_decoded_as_rclpy(serialize_message(m), stamped)
    assert got is not None


@pytest.mark.parametrize('length', LENGTHS)
def test_twist_decoder_reads_what_rosbags_writes(length):
    v = (0.25, -1.5, 3.0, 4.0, 5.0, -0.125)
    msg = T['geometry_msgs/msg/TwistStamped'](
        header=header(7, 9, 'f' * length),
        twist=T['geometry_msgs/msg/Twist'](linear=T['geometry_msgs/msg/Vector3'](*v[:3]),
                                           angular=T['geometry_msgs/msg/Vector3'](*v[3:])))
    got = cdr.decode_twist(rosbags_bytes(msg, 'geometry_msgs/msg/TwistStamped'), True)
    assert got == ((7, 9), (0.25, -1.5, -0.125))
    plain = rosbags_bytes(msg.twist, 'geometry_msgs/msg/Twist')
    assert cdr.decode_twist(plain) == (None, (0.25, -1.5, -0.125))


@FAST
@given(twists, st.data())
def test_twist_decoder_on_broken_bytes_fails_or_reads_as_rclpy(m, data):
    stamped = isinstance(m, TwistStamped)
    raw = bytearray(serialize_message(m))
    kind = data.draw(st.sampled_from(['truncate', 'flip', 'random']))
    if kind == 'truncate':
        raw = raw[:data.draw(st.integers(0, len(raw)))]
    elif kind == 'flip':
        for _ in range(data.draw(st.integers(1, 4))):
            raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    else:
        raw = bytearray(data.draw(st.binary(max_size=80)))
    assert_twist_decoded_as_rclpy(bytes(raw), stamped)


def test_twist_decoder_reads_other_encapsulations_through_rclpy():
    data = serialize_message(twist_message(False, '', (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)))
    big = b'\x00\x00\x00\x00' + data[4:]      # the same bytes read as big-endian
    assert_twist_decoded_as_rclpy(big, False)
    with pytest.raises(cdr.CdrError):
        cdr.decode_twist(b'\x00\x01')
    with pytest.raises(cdr.CdrError):
        cdr.decode_twist(data[:50])


# ====================================================================== reader
def oracle(m: JointState, joints):
    """Return what the node did with a message object: None (not ours), values or the error."""
    if set(joints).isdisjoint(m.name):
        return None
    try:
        pos, vel = common.read_joint_state(m, joints)
    except common.JointStateError as e:
        return str(e)
    return pos.tolist(), vel.tolist()


def read(reader, data: bytes):
    """Return what the reader says, in the oracle's terms."""
    try:
        s = reader.read(data)
    except common.JointStateError as e:
        return str(e)
    return None if s is None else (s.position, s.velocity)


base_names = st.lists(st.sampled_from(JOINTS + ('arm_1_joint', 'x', '')), max_size=12)
vals = st.lists(st.floats(-10, 10), max_size=12)


@FAST
@given(st.lists(st.tuples(c_text, base_names, vals, vals), min_size=1, max_size=4))
def test_reader_gives_what_read_joint_state_gives(batch):
    reader = cdr.JointStateReader(JOINTS, common.JointStateError)
    for frame, names, pos, vel in batch + batch:       # the second time from the cache
        m = joint_state(frame, names, pos, vel, [])
        expected = oracle(m, JOINTS)
        for data in (serialize_message(m), cdr.JointStateEncoder(
                names, len(pos), len(vel), frame).encode(0, 0, pos, vel)
                if (len(pos) in (0, len(names)) and len(vel) in (0, len(names))) else None):
            if data is not None:
                got = read(reader, data)
                if isinstance(expected, tuple):
                    assert isinstance(got, tuple)
                    assert same_numbers(got[0], expected[0])
                    assert same_numbers(got[1], expected[1])
                else:
                    assert got == expected


def test_reader_keeps_the_names_and_is_not_fooled_by_a_near_miss():
    reader = cdr.JointStateReader(JOINTS, common.JointStateError)
    rng = random.Random(4)
    for k in range(5):              # rclpy's serializer leaves padding uninitialised
        pos = [rng.uniform(-3, 3) for _ in JOINTS]
        vel = [rng.uniform(-3, 3) for _ in JOINTS]
        data = bytearray(serialize_message(joint_state('base', list(JOINTS), pos, vel, [],
                                                       sec=k + 1, nanosec=5)))
        # padding after the first name (24 characters and its NUL): any bytes
        first = 4 + 8 + 4 + len('base') + 1
        first += -(first - 4) % 4 + 4 + 4 + 25
        data[first:first + 3] = bytes(rng.randrange(256) for _ in range(3))
        s = reader.read(bytes(data))
        assert (s.sec, s.nanosec) == (k + 1, 5)
        assert s.position == pos and s.velocity == vel
    assert len(reader._layouts) == 1          # one layout, read from the cache since
    # one character of one name changed: not the cached layout, read again
    names = list(JOINTS)
    names[5] = names[5].replace('bl', 'bx')
    m = joint_state('base', names, [0.0] * 8, [0.0] * 8, [])
    assert read(reader, serialize_message(m)) == 'missing joints bl_caster_r_wheel_joint'
    # the cached names, and a lying velocity length after them
    good = bytearray(cdr.JointStateEncoder(JOINTS, 8, 8, 'base').encode(1, 2, pos, vel))
    i = good.index(b'fr_caster_r_wheel_joint\x00') + 24
    i += -(i - 4) % 4 + 4                         # position count
    i += -(i - 4) % 8 + 8 * 8                     # positions (8-aligned)
    assert struct.unpack_from('<I', good, i) == (8,)
    good[i:i + 4] = struct.pack('<I', 1000)
    with pytest.raises(cdr.CdrError, match='truncated'):
        reader.read(bytes(good))
    assert len(reader._layouts) == 2


def test_all_finite():
    assert cdr.all_finite([0.0, -1e308, 5e-324])
    assert cdr.all_finite([])
    for bad in (math.nan, math.inf, -math.inf):
        assert not cdr.all_finite([1.0, bad])
