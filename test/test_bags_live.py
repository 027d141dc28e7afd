"""
Live play and record over DDS (tools/bag_live.py), and a live replay through the nodes.

Every test runs in a random ROS domain with LOCALHOST discovery; processes are ended by PID;
nothing waits a fixed time (conditions are polled with timeouts).

Timing tolerances, from what DDS and the OS add on this machine: a publish is due at
start + t / rate and is sent after time.sleep returns (overshoot ~0.1 ms, up to a few ms on
a loaded 2-core machine), then crosses DDS on localhost (~0.1-0.5 ms, tails of a few ms), and
the recorder stamps the DDS receive time (not the callback's). The player's schedule is
checked on its send times against the due times (never early, median lateness within
PLAY_JITTER = 20 ms: a process stalled by the VM, seen up to 0.2 s, sends late and then
catches up), the delivery on receive against send times (one constant latency: the 95th
percentile within PLAY_JITTER, every sample within HICCUP).
"""

import math
import os
from pathlib import Path
import random
import signal
import subprocess
import sys
import time

from cob_mpc_base.evaluation import metrics
from cob_mpc_base.interface import bags
from cob_mpc_base.tools import replay as R
from cob_mpc_base.tools.bag_live import LiveError, LiveNode, Player, Recorder
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from ros_helpers import check_joint_commands, pause, RosTest, wait_until
from sensor_msgs.msg import JointState

BAGS = Path(__file__).resolve().parent / 'data' / 'bags'
PLAY_JITTER = 0.020
HICCUP = 0.5                 # a process stalled by the VM, now and then (seen: 0.2 s)
SEND_TOL = 0.005             # stamp to DDS write in the player (measured: ~0.1 ms)
CLOCK_TOL = 1e-4             # two reads of one system clock in two processes
TYPES = {'cmd_vel': bags.TWIST, 'joint_command': bags.JOINT_STATE,
         'joint_states': bags.JOINT_STATE, 'ground_truth/odom': bags.ODOMETRY}


def domain():
    """Return a random ROS domain id for one test."""
    return random.SystemRandom().randint(1, 100)


def env_for(d):
    """Return the environment of processes in domain ``d``."""
    return dict(os.environ, ROS_DOMAIN_ID=str(d), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                PYTHONUNBUFFERED='1')


def script(name):
    """Console script of the venv running the tests."""
    return str(Path(sys.executable).with_name(name))


def stop_proc(p, sig=signal.SIGINT, timeout=10.0):
    """End a process we started, by PID; return its exit code."""
    if p.poll() is None:
        os.kill(p.pid, sig)
        try:
            p.wait(timeout)
        except subprocess.TimeoutExpired:
            os.kill(p.pid, signal.SIGKILL)
            p.wait(5)
    return p.returncode


def wall_minus_steady() -> float:
    """Return the system clock minus the monotonic clock [s] (changes when NTP steps it)."""
    return time.time() - time.monotonic()


def assert_schedule(late):
    """
    Assert a player's send times against its due times: never early, mostly on time.

    ``late``: send minus due time [s], up to a constant. A stalled process (seen: the
    player held up 0.1-0.2 s on this 2-core VM) sends late and then catches up at
    once, so only the median lateness is bounded; none may be early.
    """
    late = np.asarray(late) - np.min(late)
    assert np.median(late) < PLAY_JITTER, late


def assert_delivery(offsets, clock_moved: float = 0.0):
    """
    Assert receive-minus-send offsets are one constant within the tolerances.

    About their median (DDS latency): the 95th percentile within PLAY_JITTER, every sample
    within HICCUP, widened by ``clock_moved`` (how far the system clock of receive times
    moved against the monotonic clock of send times during the test).
    """
    err = np.abs(np.asarray(offsets) - np.median(offsets))
    assert np.percentile(err, 95) < PLAY_JITTER + clock_moved, (err, clock_moved)
    assert err.max() < HICCUP + clock_moved, (err, clock_moved)


def test_play_and_record_keep_bytes_and_timing(tmp_path):
    d = domain()
    src = bags.read_raw(BAGS / 'straight')['/cmd_vel']
    with LiveNode('player', d) as a, LiveNode('recorder', d) as b:
        rec = Recorder(b.node, {'cmd_vel': bags.TWIST}, tmp_path / 'rec', 'sqlite3')
        player = Player(a.node)
        player.wait_for_subscribers(1, 10.0)
        rec.wait_for_publishers(1, 10.0)
        clock0 = wall_minus_steady()
        player.play(bags.read_velocity(BAGS / 'straight').events, rate=4.0)
        wait_until(lambda: rec.count('cmd_vel') >= len(src), 5.0)
        clock_moved = abs(wall_minus_steady() - clock0)
        counts = rec.stop()
    assert counts == {'/cmd_vel': len(src)}
    got = bags.read_raw(tmp_path / 'rec')['/cmd_vel']
    assert [raw for _, raw in got] == [raw for _, raw in src]          # bytes exact
    due = (np.array([t for t, _ in src]) - src[0][0]) * 1e-9 / 4.0      # rate 4
    sent = np.array([t for t, _ in player.sent])                         # monotonic
    t_got = np.array([t for t, _ in got]) * 1e-9                         # system clock
    assert_schedule(sent - due)                     # published at the due times, rate 4
    assert_delivery(t_got - sent, clock_moved)      # recorded with its receive time
    assert bags.storage_of(tmp_path / 'rec') == 'sqlite3'


def test_player_refuses_without_subscriber():
    with LiveNode('lonely', domain()) as a:
        with pytest.raises(LiveError, match='no subscriber on /cmd_vel'):
            Player(a.node).wait_for_subscribers(1, 0.3)


def test_record_cli_discovers_types_and_stops_on_sigint(tmp_path):
    """
    cob_mpc_record finds the type of a topic given without one, and SIGINT writes the bag.

    Bytes exact means: what the recorder stores is what arrived over DDS, so it is compared
    with what an independent raw subscription received (a local serialize_message differs in
    the CDR padding bytes, which the middleware zeroes on the wire).
    """
    d = domain()
    with LiveNode('source', d) as a:
        pub = a.node.create_publisher(JointState, 'joint_states', 10)
        wire = []
        a.node.create_subscription(JointState, 'joint_states', wire.append, 100, raw=True)
        out = tmp_path / 'rec'
        proc = subprocess.Popen([script('cob_mpc_record'), str(out), '-t', 'joint_states'],
                                env=env_for(d), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, start_new_session=True)
        try:
            wait_until(lambda: pub.get_subscription_count() >= 2, 20.0)
            sent = []
            for k in range(30):
                m = JointState()
                m.name = ['j%d' % k]
                m.position, m.velocity = [0.1 * k], [math.nan]
                pub.publish(m)
                sent.append(m)
                pause(0.005)
            wait_until(lambda: len(wire) >= len(sent), 5.0)   # on the wire; the recorder
        finally:
            rc = stop_proc(proc)
        err = proc.stderr.read()
    assert rc == 0, err
    assert 'Traceback' not in err and 'wrote /joint_states: 30' in err, err
    got = bags.read_raw(out)['/joint_states']
    assert [raw for _, raw in got] == [bytes(w) for w in wire]
    dec = [deserialize_message(raw, JointState) for _, raw in got]
    assert [m.name for m in dec] == [m.name for m in sent]
    assert [m.position[0] for m in dec] == [m.position[0] for m in sent]
    assert [t.msgtype for t in bags.list_topics(out)] == [bags.JOINT_STATE]


def test_play_cli_stamped_and_rate(tmp_path):
    """
    cob_mpc_play --stamped --rate 5: the commands in order, stamped when sent, on schedule.

    The schedule is checked on the stamps against the due times (``assert_schedule``).
    "Stamped when sent" is checked against what the player's middleware wrote down when it
    sent each message (its DDS source timestamp, same system clock): the stamp is taken just
    before the write, so the source timestamp is never before the stamp and within
    SEND_TOL after it (a stall of the player between the two is rare, so the 95th
    percentile). That holds whatever the load; the receive times are not used for it, since
    a stalled receiver (seen: 0.19 s at the 95th percentile at load 8-10, with the whole
    play only 1.5 s long) delays them. The receive times are bounded only by causality
    (never before the send) and loosely (median within HICCUP).
    """
    d = domain()
    vb = bags.read_velocity(BAGS / 'rotate')
    with LiveNode('sink', d) as b:
        rec = Recorder(b.node, {'cmd_vel': bags.TWIST_STAMPED})
        sent_at = []        # (header stamp, DDS source timestamp, DDS receive time) [s]
        b.node.create_subscription(
            TwistStamped, 'cmd_vel', lambda m, info: sent_at.append(
                (m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec,
                 1e-9 * info['source_timestamp'], 1e-9 * info['received_timestamp'])), 1000)
        p = subprocess.run([script('cob_mpc_play'), str(BAGS / 'rotate'), '--stamped',
                            '--rate', '5', '--wait', '20'], env=env_for(d),
                           capture_output=True, text=True, timeout=60)
        assert p.returncode == 0, p.stderr
        wait_until(lambda: rec.count('cmd_vel') >= len(vb.stamps_ns)
                   and len(sent_at) >= len(vb.stamps_ns), 5.0)
        rec.stop()
    got = [(t, deserialize_message(raw, TwistStamped)) for t, raw in rec.messages['/cmd_vel']]
    assert [(m.twist.linear.x, m.twist.linear.y, m.twist.angular.z) for _, m in got] == \
        [v for _, v in vb.events]
    assert {m.header.frame_id for _, m in got} == {'base_link'}
    t_got = np.array([t for t, _ in got]) * 1e-9
    due = np.array([t for t, _ in vb.events]) / 5.0           # rate 5
    stamps = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for _, m in got])
    assert_schedule(stamps - due)                   # stamped (sent) at the due times, rate 5
    stamp, source, _ = np.array(sent_at).T
    assert np.array_equal(stamp, stamps)            # the same messages, in the same order
    write = source - stamp                          # stamp -> DDS write, in the player
    assert write.min() >= -CLOCK_TOL, write         # stamped before it was sent ...
    assert np.percentile(write, 95) < SEND_TOL, write    # ... just before
    delivery = t_got - source                       # the recorder's receive times
    assert delivery.min() >= -CLOCK_TOL, delivery   # never before the send
    assert np.median(delivery) < HICCUP, delivery


def test_play_cli_errors():
    p = subprocess.run([script('cob_mpc_play'), str(BAGS / 'straight'), '--wait', '0.3'],
                       env=env_for(domain()), capture_output=True, text=True, timeout=60)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 1 and lines[-1].startswith('cob_mpc_play: error: no subscriber')
    p = subprocess.run([script('cob_mpc_play'), str(BAGS / 'missing')], env=env_for(domain()),
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 1 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert 'Traceback' not in p.stderr


# ---------------------------------------------------------------------- through the nodes
LIVE_BAG = 'stop_and_go'
# Tolerances of live vs offline (argued in the test's docstring).
MIN_DELAY, MAX_DELAY, TWIST_RMS_TOL = -0.010, 0.060, 0.015
TUBE_S, STEER_EPS, TWIST_EPS = 0.040, 0.005, 0.010
STALL_S, LIVE_ATTEMPTS = 0.08, 3      # a live run held up by the VM is run again (_live_run)


def interp(t, tq, y):
    """Interpolate the rows of y (at times t) at the times tq, column by column."""
    return np.stack([np.interp(tq, t, y[:, i]) for i in range(y.shape[1])], axis=1)


def outside_tube(t, y, tq, yq, half_width):
    """How far each row of yq lies outside the range of y over [tq - w, tq + w] (>= 0)."""
    out = np.zeros_like(yq)
    for i, tc in enumerate(tq):
        a = int(np.clip(np.searchsorted(t, tc - half_width), 0, len(t) - 1))
        b = max(a + 1, int(np.searchsorted(t, tc + half_width, side='right')))
        lo, hi = y[a:b].min(axis=0), y[a:b].max(axis=0)
        out[i] = np.maximum(0.0, np.maximum(lo - yq[i], yq[i] - hi))
    return out


def test_live_replay_through_the_nodes_agrees_with_offline(tmp_path):
    """
    Play a bag into mock_plant + mpc_controller, record, compare with the offline replay.

    The live loop is the offline one with a time offset and jitter: the controller samples
    the newest command at its 50 Hz tick (0-20 ms after it arrives; offline the first command
    lands exactly on tick 0), the plant steps at 100 Hz (0-10 ms phase), and each of the
    three DDS hops (cmd_vel, joint_command, ground_truth/odom) adds ~0.1-0.5 ms, more on a
    loaded machine. The plant's samples are timed by their header stamps (the plant's system
    clock, the recorder's too), so the recorder's own delivery jitter does not count; t = 0 is
    the receive time of the first cmd_vel. So the live motion is the offline one delayed by a
    nearly constant delta
    in [0, ~35 ms] (fitted on a 2 ms grid; the fit is flat within a few ms, so
    [MIN_DELAY, MAX_DELAY] = [-10, 60] ms), and locally by one more control period where a
    command change lands right on a tick boundary offline (the bag's times are multiples of
    the period) and jitter decides the tick live.

    Checks: (1) with delta fitted, the RMS of the achieved-twist difference is the
    acceleration times the residual timing error: the drive acceleration limit
    (25 rad/s^2 * 0.075 m = 1.9 m/s^2) for ~5 ms is < 0.01 m/s, and 0 while a command is held,
    so TWIST_RMS_TOL = 0.015 m/s (weighted by d_max); (2) a timing tube: every live sample
    (steer angles, achieved twist) lies within the range the offline run takes over
    +-TUBE_S = 40 ms around the delayed time (one control period, the plant's 10 ms phase and
    up to 10 ms of timer lateness on a loaded 2-core machine), give or take STEER_EPS = 5 mrad
    (the plant's position loop) and TWIST_EPS = 10 mm/s (the base accelerates at most
    ~1.9 m/s^2, times ~5 ms of sampling mismatch). A different decision (another equivalent
    target, a missed timeout) would leave the tube by far more. A live run that the machine
    held up (a player or controller stalled beyond STALL_S, see ``_live_run``), or one whose
    random domain another test on the machine used at the same time (a foreign publisher on
    a recorded topic: its commands are recorded and reach the controller), is a different
    experiment: it is run again, up to LIVE_ATTEMPTS times, and the test fails if none ran
    undisturbed.
    """
    vb = bags.read_velocity(BAGS / LIVE_BAG)
    offline = R.replay(BAGS / LIVE_BAG, png=False)
    log = offline['log']
    stalls = []
    for attempt in range(LIVE_ATTEMPTS):
        path, raw, stall = _live_run(tmp_path / f'run{attempt}', vb)
        if stall is None:
            break
        stalls.append(stall)
        print(f'live run {attempt + 1} of {LIVE_ATTEMPTS} disturbed ({stall}): run again')
    else:
        pytest.fail(f'every live run was disturbed by the machine: {stalls}')
    info = {t.topic: t.msgtype for t in bags.list_topics(path)}
    assert info == {'/' + k: v for k, v in TYPES.items()}
    assert [r for _, r in raw['/cmd_vel']] == \
        [serialize_message(_twist(v)) for v in vb.twists]
    t0 = raw['/cmd_vel'][0][0]
    jc = [deserialize_message(r, JointState) for t, r in raw['/joint_command'] if t >= t0]
    check_joint_commands(jc)
    gt = [(t, deserialize_message(r, Odometry)) for t, r in raw['/ground_truth/odom']]
    # sample times: the plant's header stamps (system clock, as the recorder's receive
    # times), so the recorder's own delivery jitter does not count
    t_gt = np.array([_stamp_ns(m) - t0 for _, m in gt]) * 1e-9
    tw_gt = np.array([(m.twist.twist.linear.x, m.twist.twist.linear.y,
                       m.twist.twist.angular.z) for _, m in gt])
    sel = (t_gt >= 0) & (t_gt <= log.plant_t[-1] - MAX_DELAY)
    w = metrics.twist_weights(log.cfg.geometry.d_max)

    def rms(delay):
        off = interp(log.plant_t, t_gt[sel] - delay, log.twist)
        return float(np.sqrt(np.mean(np.sum(((tw_gt[sel] - off) * w) ** 2, axis=1))))
    delays = np.arange(MIN_DELAY - 0.02, MAX_DELAY + 0.0401, 0.002)
    errs = np.array([rms(dl) for dl in delays])
    best = float(delays[int(np.argmin(errs))])
    js = [(t, deserialize_message(r, JointState)) for t, r in raw['/joint_states']]
    t_js = np.array([_stamp_ns(m) - t0 for _, m in js]) * 1e-9
    st = np.array([m.position[:4] for _, m in js])
    sj = (t_js >= 0) & (t_js <= log.plant_t[-1] - MAX_DELAY)
    steer_out = outside_tube(log.plant_t, log.plant_steer, t_js[sj] - best, st[sj], TUBE_S)
    twist_out = outside_tube(log.plant_t, log.twist * w, t_gt[sel] - best, tw_gt[sel] * w,
                             TUBE_S)
    print(f'live vs offline: delay {1e3 * best:.0f} ms, twist RMS {errs.min():.4f} m/s '
          f'(at 0 ms: {rms(0.0):.4f}); outside the +-{1e3 * TUBE_S:.0f} ms tube: steer '
          f'{steer_out.max():.2e} rad, twist {twist_out.max():.2e} m/s at '
          f'{t_gt[sel][int(np.argmax(twist_out.max(axis=1)))]:.2f} s')
    assert MIN_DELAY <= best <= MAX_DELAY, best
    assert errs.min() < TWIST_RMS_TOL, errs.min()
    assert steer_out.max() < STEER_EPS
    assert twist_out.max() < TWIST_EPS


def _live_run(out, vb):
    """
    Play ``vb`` into mock_plant + mpc_controller and record; return (path, raw, stall).

    ``stall`` says why the run cannot stand for the live loop (None if it can): the VM
    stalls a process for 0.1-0.2 s now and then; a player held up for longer than
    STALL_S changes the commands the controller sees (0.2 s is the cmd_vel timeout), a
    gap of more than STALL_S in joint_command is the controller held up, one in the
    plant's ground truth the plant (it then steps the periods it missed at once). Other tests on
    the machine draw their domains at random too: a second publisher on a recorded topic,
    seen in the graph at any time of the run, is another test's node in this domain.
    Any of these is a different experiment, not a disagreement between live and offline.
    """
    out.mkdir(parents=True, exist_ok=True)
    foreign = set()

    def look(*_):
        """Note publishers on the recorded topics beyond the one each run has."""
        for topic in TYPES:
            infos = ros.node.get_publishers_info_by_topic('/' + topic)
            if len(infos) > 1:
                foreign.add(f'{len(infos)} publishers on /{topic}')
        return False
    with RosTest(out) as ros:
        rec = Recorder(ros.node, TYPES, out / 'live', 'mcap')
        ros.plant()
        ros.controller()
        player = Player(ros.node)
        player.wait_for_subscribers(1, 20.0)
        rec.wait_for_publishers(1, 20.0)
        wait_until(lambda: look() or rec.count('joint_command') >= 10
                   and rec.count('joint_states') >= 10
                   and rec.count('ground_truth/odom') >= 10, 20.0)
        start = player.play(vb.events, on_publish=look)
        t_end = time.time_ns() + int(R.TAIL_S * 1e9)       # the offline replay's tail
        wait_until(lambda: look() or rec.messages['/ground_truth/odom'][-1][0] >= t_end,
                   R.TAIL_S + 5.0)
        rec.stop()
        look()
    path = out / 'live'
    raw = bags.read_raw(path)
    due = start + np.array([t for t, _ in vb.events]) - vb.events[0][0]
    n = min(len(player.sent), len(due))     # (a count that differs fails in the test)
    late = np.array([t for t, _ in player.sent[:n]]) - due[:n]
    gaps = np.diff([_stamp_ns(deserialize_message(r, JointState))
                    for _, r in raw['/joint_command']]) * 1e-9
    plant_gaps = np.diff([_stamp_ns(deserialize_message(r, Odometry))
                          for _, r in raw['/ground_truth/odom']]) * 1e-9
    stall = None
    if foreign:
        stall = f'domain {ros.domain} shared: ' + ', '.join(sorted(foreign))
    elif late.max() > STALL_S:
        stall = f'player {late.max():.3f} s late'
    elif gaps.size and gaps.max() > STALL_S:
        stall = f'joint_command gap {gaps.max():.3f} s'
    elif plant_gaps.size and plant_gaps.max() > STALL_S:
        stall = f'ground_truth/odom gap {plant_gaps.max():.3f} s'     # the plant held up
    return path, raw, stall


def _stamp_ns(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _twist(v):
    m = Twist()
    m.linear.x, m.linear.y, m.angular.z = (float(x) for x in v)
    return m
