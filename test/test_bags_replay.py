"""
Offline replay of the regression bags (cob_mpc_replay's replay()): limits, tracking, output.

Oracles, none of them a snapshot of the current output:
- the actuator limits (doc/design.md, 14), checked again on the joint_command messages of the
  output bag (decoded with rclpy, so the bytes are what a ROS node would read);
- steady-state tracking: the plant is kinematic and the setpoints describe one rigid motion,
  so once a feasible command has been held long enough the base moves exactly as commanded.
  Bound: within TRACK_TOL = 0.01 m/s (twist weighted by d_max, ~1 % of the wheel speed limit)
  from SETTLE_S = 1.75 s after the command changed. Why 1.75 s: the default controller holds
  the wheels' steering to its limit of 1.8 rad/s, so a wheel that turns by pi/2 (from rest
  into a pure rotation) needs ~0.87 s, and the overdamped rho filter (poles -5.5 and
  -14.5 1/s) settles to 1 % in ~0.85 s; measured: the rotation from rest is within the bound
  after 1.56 s (1.44 s with the route steering at 2.0 rad/s);
- after the last command the base comes to rest: the cmd_vel timeout (0.2 s), then the
  overdamped rho filter brings even 0.9 m/s below REST_TOL = 1e-3 m/s within STOP_S = 1.5 s
  (slowest pole 5.5 1/s: 0.9 * exp(-5.5 * 1.5) ~ 2.4e-4, times the double-pole overshoot factor);
- the conventions of the nodes (doc/design.md, section 12) on the output bag.
"""

import json
from pathlib import Path

from cob_mpc_base.config import default_config
from cob_mpc_base.evaluation import metrics
from cob_mpc_base.interface import bags
from cob_mpc_base.tools import replay as R
import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from ros_helpers import check_joint_commands, DRIVE_RATE, JOINTS, yaw_of
from sensor_msgs.msg import JointState

BAGS = Path(__file__).resolve().parent / 'data' / 'bags'
NAMES = ['straight', 'rotate', 'singular', 'stop_and_go', 'reverse', 'straight_ros1.bag',
         'neato_person_follower']
SETTLE_S, TRACK_TOL, REST_TOL, STOP_S = 1.75, 0.01, 1e-3, 1.5


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    """Replay every bag once with the default controller (module-wide, outputs kept)."""
    out = {}
    for name in NAMES:
        d = tmp_path_factory.mktemp(name.replace('.', '_'))
        out[name] = R.replay(BAGS / name, d / 'out', png=(name == 'neato_person_follower'))
    return out


def holds(events, timeout, min_len=SETTLE_S + 0.5):
    """(t0, t1, twist) of every command held unchanged, without a gap, for >= min_len s."""
    out, i = [], 0
    while i < len(events):
        j = i
        while j + 1 < len(events) and events[j + 1][1] == events[i][1] and \
                events[j + 1][0] - events[j][0] <= timeout:
            j += 1
        if events[j][0] - events[i][0] >= min_len:
            out.append((events[i][0], events[j][0], events[i][1]))
        i = j + 1
    return out


def decoded(path, topic, cls):
    """[(t_ns, message)] of a topic, deserialized by rclpy."""
    return [(t, deserialize_message(raw, cls)) for t, raw in bags.read_raw(path)[topic]]


@pytest.mark.parametrize('name', NAMES)
def test_no_limit_violation_nothing_nonfinite(runs, name):
    m = runs[name]['metrics']
    assert m['limit_violations'] == 0 and m['nonfinite'] == 0, m
    assert m['controller'] == default_config().controller
    msgs = [msg for _, msg in decoded(runs[name]['out'] / 'bag', '/joint_command', JointState)]
    check_joint_commands(msgs)         # names, NaN drive positions, finite, rate and acc limits


@pytest.mark.parametrize('name', [n for n in NAMES if n != 'neato_person_follower'])
def test_feasible_commands_are_tracked(runs, name):
    log, vb = runs[name]['log'], runs[name]['velocity']
    w = metrics.twist_weights(log.cfg.geometry.d_max)
    checked = 0
    for t0, t1, tw in holds(vb.events, log.cfg.cmd_vel_timeout):
        assert not log.limited[(log.t >= t0) & (log.t <= t1)].any()     # feasible
        sel = (log.plant_t >= t0 + SETTLE_S) & (log.plant_t <= t1)
        err = np.linalg.norm((log.twist[sel] - np.asarray(tw)) * w, axis=1)
        assert err.max() < TRACK_TOL, (tw, err.max())
        checked += 1
    assert checked >= (0 if name == 'singular' else 1)


@pytest.mark.parametrize('name', NAMES)
def test_base_comes_to_rest_after_the_last_command(runs, name):
    log = runs[name]['log']
    t_rest = runs[name]['velocity'].duration + log.cfg.cmd_vel_timeout + STOP_S
    assert log.t[-1] >= t_rest
    assert np.abs(log.twist[log.plant_t >= t_rest]).max() < REST_TOL
    assert np.abs(log.steer_rate[log.t >= t_rest]).max() < REST_TOL


def test_real_bag_asks_more_than_the_base_can(runs):
    """The Neato asks up to 3.42 rad/s; pure rotation at 0.92 m/s wheel speed is 3.08 rad/s."""
    r = runs['neato_person_follower']
    log, m = r['log'], r['metrics']
    assert np.abs(r['velocity'].twists[:, 2]).max() > 3.4
    assert m['limited_ticks'] > 0
    w_max = DRIVE_RATE * log.cfg.geometry.radius / log.cfg.geometry.d_max
    assert np.abs(log.twist[:, 2]).max() <= w_max * 1.001
    assert np.abs(log.plant_drive_rate).max() <= DRIVE_RATE * (1 + 1e-9)


def test_singular_passes_keep_the_wheels_on_one_icm(runs):
    m = runs['singular']['metrics']
    assert m['fighting_max'] < 0.02, m       # m/s of slip; a clamped wheel fights ~0.1 m/s
    assert m['max_steer_rate'] < 24.4


def test_output_bag_topics_types_counts(runs):
    for name in ('straight', 'rotate'):
        r = runs[name]
        path, log, vb = r['out'] / 'bag', r['log'], r['velocity']
        info = {t.topic: (t.msgtype, t.count) for t in bags.list_topics(path)}
        k = len(log.t)
        assert k == round(r['metrics']['duration_s'] / 0.02)
        assert info == {'/cmd_vel': (bags.TWIST, len(vb.stamps_ns)),
                        '/joint_command': (bags.JOINT_STATE, k),
                        '/joint_states': (bags.JOINT_STATE, 2 * k),
                        '/ground_truth/odom': (bags.ODOMETRY, 2 * k)}
        assert bags.storage_of(path) == 'mcap'
        assert r['metrics']['output_counts'] == {t: c for t, (_, c) in info.items()}


def test_output_bag_conventions(runs):
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    r = runs['rotate']                         # TwistStamped in, Twist out
    path, log, vb = r['out'] / 'bag', r['log'], r['velocity']
    start = vb.start_ns
    cmd = decoded(path, '/cmd_vel', Twist)
    assert [t for t, _ in cmd] == list(vb.stamps_ns)
    assert [(m.linear.x, m.linear.y, m.angular.z) for _, m in cmd] == [v for _, v in vb.events]
    jc = decoded(path, '/joint_command', JointState)
    for k, (t, m) in enumerate(jc):
        assert t == start + round(k * 0.02 * 1e9)
        assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == t
        assert tuple(m.name) == JOINTS and len(m.effort) == 0
        np.testing.assert_array_equal(m.position[:4], log.steer[k])
        assert np.isnan(m.position[4:]).all()
        np.testing.assert_array_equal(m.velocity, np.r_[log.steer_rate[k], log.drive_rate[k]])
    js = decoded(path, '/joint_states', JointState)
    gt = decoded(path, '/ground_truth/odom', Odometry)
    for j in (0, len(js) // 2, len(js) - 1):
        t, m = js[j]
        assert t == start + round(log.plant_t[j] * 1e9) and tuple(m.name) == JOINTS
        np.testing.assert_array_equal(m.position, np.r_[log.plant_steer[j],
                                                        log.plant_drive_pos[j]])
        np.testing.assert_array_equal(m.velocity, np.r_[log.plant_steer_rate[j],
                                                        log.plant_drive_rate[j]])
        t2, o = gt[j]
        assert t2 == t and o.header.frame_id == 'odom' and o.child_frame_id == 'base_link'
        p = o.pose.pose
        assert (p.position.x, p.position.y) == tuple(log.pose[j, :2])
        assert yaw_of(p.orientation) == pytest.approx(np.arctan2(np.sin(log.pose[j, 2]),
                                                                 np.cos(log.pose[j, 2])))
        v = o.twist.twist
        assert (v.linear.x, v.linear.y, v.angular.z) == tuple(log.twist[j])


def test_twist_bytes_pass_through(runs):
    """A Twist bag's cmd_vel comes out byte for byte (same CDR as rclpy)."""
    r = runs['straight']
    assert bags.read_raw(r['out'] / 'bag')['/cmd_vel'] == \
        bags.read_raw(BAGS / 'straight')['/cmd_vel']


def test_replay_twice_gives_identical_bytes(runs, tmp_path):
    again = R.replay(BAGS / 'singular', tmp_path / 'again', png=False)
    a = bags.read_raw(runs['singular']['out'] / 'bag')
    b = bags.read_raw(again['out'] / 'bag')
    assert len(a['/joint_command']) > 100
    for topic in ('/joint_command', '/joint_states', '/ground_truth/odom', '/cmd_vel'):
        assert a[topic] == b[topic], topic


def test_metrics_json(runs):
    r = runs['neato_person_follower']
    m = json.loads((r['out'] / 'metrics.json').read_text())
    for key in ('time_to_targets', 'max_steer_rate', 'p99_steer_rate', 'reversals',
                'min_clearance', 'fighting_max', 'fighting_rms', 'limit_violations',
                'nonfinite', 'tracking_rms', 'realtime_factor', 'duration_s', 'messages_in',
                'topic', 'controller'):
        assert key in m, key
    assert m['messages_in'] == 276 and m['topic'] == '/cmd_vel' \
        and m['controller'] == default_config().controller
    assert m['duration_s'] == pytest.approx(27.5 + R.TAIL_S, abs=0.03)
    assert m['realtime_factor'] > 1.0
    assert m['realtime_factor'] == pytest.approx(m['duration_s'] / m['wall_s']['simulate'],
                                                 rel=0.01)
    png = (r['out'] / 'replay.png').read_bytes()
    assert png[:8] == b'\x89PNG\r\n\x1a\n' and len(png) > 10_000


def test_potential_field_and_sqlite3_output(tmp_path):
    r = R.replay(BAGS / 'singular', tmp_path / 'pf', controller='pf', storage='sqlite3',
                 png=False)
    m = r['metrics']
    assert m['controller'] == 'pf' and m['limit_violations'] == 0 and m['nonfinite'] == 0
    assert bags.storage_of(r['out'] / 'bag') == 'sqlite3'
    assert {t.topic for t in bags.list_topics(r['out'] / 'bag')} == \
        {'/cmd_vel', '/joint_command', '/joint_states', '/ground_truth/odom'}
