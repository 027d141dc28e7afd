"""
Bag reading and writing (cob_mpc_base.bags): formats, topic choice, exact bytes, bad bags.

Oracles: the scripted events of test/data/make_bags.py (what each bag must contain), the
shared real recording (the trimmed copy must hold its /cmd_vel bytes and times unchanged)
and the figures its README states.
"""

import importlib.util
from pathlib import Path

from cob_mpc_base.interface import bags
import numpy as np
import pytest

DATA = Path(__file__).resolve().parent / 'data'
BAGS = DATA / 'bags'
REALBAG = Path(__file__).resolve().parents[2] / 'shared' / 'realbags' / 'neato_person_follower'


def load_make_bags():
    """Import test/data/make_bags.py (not a package)."""
    spec = importlib.util.spec_from_file_location('make_bags', DATA / 'make_bags.py')
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


MAKE = load_make_bags()
SCENARIOS = MAKE.scenarios()


@pytest.mark.parametrize('name', sorted(SCENARIOS))
def test_scripted_bag_holds_its_scenario(name):
    storage, stamped, events = SCENARIOS[name]
    vb = bags.read_velocity(BAGS / name)
    assert bags.storage_of(BAGS / name) == storage
    assert vb.topic == '/cmd_vel'
    assert vb.msgtype == (bags.TWIST_STAMPED if stamped else bags.TWIST)
    want_t = np.array([MAKE.START_S * 10**9 + int(round(t * 1e9)) for t, _ in events])
    np.testing.assert_array_equal(vb.stamps_ns, want_t)
    np.testing.assert_array_equal(vb.twists, np.array([v for _, v in events]))
    if stamped:
        assert set(vb.frame_ids) == {'base_link'}
    assert vb.events[0][0] == 0.0
    assert (BAGS / name).stat().st_size < 100_000 or (BAGS / name).is_dir()


def test_committed_bags_are_what_the_script_writes(tmp_path):
    MAKE.write_all(tmp_path, realbag=tmp_path / 'absent')
    for name in SCENARIOS:
        new, old = bags.read_raw(tmp_path / name), bags.read_raw(BAGS / name)
        assert new == old, name


def test_all_formats_read_alike():
    """ROS 1, sqlite3 and the same events: the readers agree exactly."""
    a = bags.read_velocity(BAGS / 'straight')
    b = bags.read_velocity(BAGS / 'straight_ros1.bag')
    assert a.events == b.events
    assert b.msgtype == bags.TWIST


def test_bag_sizes_are_small():
    total = sum(f.stat().st_size for f in BAGS.rglob('*') if f.is_file())
    assert total < 500_000, total


def test_neato_copy_keeps_the_real_commands():
    vb = bags.read_velocity(BAGS / 'neato_person_follower')
    # the figures the recording came with
    assert len(vb.stamps_ns) == 276 and vb.msgtype == bags.TWIST
    assert vb.duration == pytest.approx(27.5, abs=0.05)
    assert vb.twists[:, 0].min() == pytest.approx(0.0, abs=1e-9)
    assert vb.twists[:, 0].max() == pytest.approx(0.3, abs=1e-3)
    assert vb.twists[:, 2].min() == pytest.approx(-3.42, abs=0.005)
    assert vb.twists[:, 2].max() == pytest.approx(1.32, abs=0.005)
    assert [t.topic for t in vb.topics] == ['/cmd_vel']
    if REALBAG.exists():          # on the project machine: the bytes are the original's
        assert bags.read_raw(REALBAG, ['/cmd_vel']) == \
            bags.read_raw(BAGS / 'neato_person_follower')


def test_topic_choice(tmp_path):
    path = tmp_path / 'two'
    with bags.BagWriter(path, 'mcap') as w:
        w.add('/cmd_vel', bags.TWIST)
        w.add('/nav/cmd_vel', bags.TWIST_STAMPED)
        w.add('/joint_states', bags.JOINT_STATE)
        w.write('/cmd_vel', 1_000, bags.twist_msg((0.1, 0.0, 0.0)))
        w.write('/nav/cmd_vel', 2_000, bags.twist_stamped_msg(2_000, (0.0, 0.2, 0.3)))
        w.write('/joint_states', 3_000, bags.joint_state_msg(3_000, ['a'], [0.0], [0.0]))
    with pytest.raises(bags.BagError) as e:
        bags.read_velocity(path)
    assert '/cmd_vel [geometry_msgs/msg/Twist]' in str(e.value)
    assert '/nav/cmd_vel [geometry_msgs/msg/TwistStamped]' in str(e.value)
    assert '--topic' in str(e.value)
    vb = bags.read_velocity(path, 'nav/cmd_vel')
    assert vb.topic == '/nav/cmd_vel' and vb.events == [(0.0, (0.0, 0.2, 0.3))]
    assert bags.read_velocity(path, '/cmd_vel').events == [(0.0, (0.1, 0.0, 0.0))]
    with pytest.raises(bags.BagError, match='has type sensor_msgs/msg/JointState'):
        bags.read_velocity(path, 'joint_states')
    with pytest.raises(bags.BagError, match='/odom is not in the bag'):
        bags.read_velocity(path, 'odom')


def test_bare_storage_files_read(tmp_path):
    """A .mcap or .db3 file without its metadata.yaml reads too."""
    for name in ('rotate', 'straight'):
        f = next(p for p in (BAGS / name).iterdir() if p.suffix in ('.mcap', '.db3'))
        assert bags.read_velocity(f).events == bags.read_velocity(BAGS / name).events


def test_unordered_log_times_are_sorted(tmp_path):
    path = tmp_path / 'unordered'
    bags.write_velocity_bag(path, [(3_000_000_000, (0.3, 0, 0)), (1_000_000_000, (0.1, 0, 0)),
                                   (2_000_000_000, (0.2, 0, 0))], 'sqlite3')
    vb = bags.read_velocity(path)
    assert [v[0] for _, v in vb.events] == [0.1, 0.2, 0.3]
    assert [t for t, _ in vb.events] == [0.0, 1.0, 2.0]


def test_raw_bytes_round_trip(tmp_path):
    """Store raw bytes unchanged; message objects serialize as rclpy serializes them."""
    from geometry_msgs.msg import Twist
    from rclpy.serialization import serialize_message
    m = Twist()
    m.linear.x, m.linear.y, m.angular.z = 0.25, -0.5, 1.5
    ours = bags.typestore().serialize_cdr(bags.twist_msg((0.25, -0.5, 1.5)), bags.TWIST)
    assert bytes(ours) == serialize_message(m)
    blob = b'\x00\x01\x00\x00' + bytes(range(44))
    with bags.BagWriter(tmp_path / 'raw', 'mcap') as w:
        w.add('/x', bags.TWIST)
        w.write('/x', 5, blob)
    assert bags.read_raw(tmp_path / 'raw') == {'/x': [(5, blob)]}


def test_writer_refuses_an_unknown_type(tmp_path):
    with bags.BagWriter(tmp_path / 'u', 'mcap') as w:
        with pytest.raises(bags.BagError, match='unknown'):
            w.add('/x', 'my_msgs/msg/Nothing')
