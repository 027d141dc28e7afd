"""
mock_plant with ``plant_model: mujoco`` over DDS: real time at 100 Hz, and the clear error.

Oracles: the plant process can keep real time at 100 Hz (its CPU time per simulated second
well below one core-second), every message it publishes is one 10 ms step of simulated time
(no steps dropped or doubled: the wheels advance by rate x 10 ms per published message),
``joint_states`` leave at about 100 Hz on the wall clock (a loose check: the machine's load
can hold the process up), and the true motion reaches the commanded twist; without the
``mujoco`` package the node exits at start with a message that says what to install.
"""

import os
from pathlib import Path
import time

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from ros_helpers import (D_MAX, odom_arrays, RosTest, stamp_s, TEST_CONTROLLER, twist,
                         wait_until)
from sensor_msgs.msg import JointState

W = np.array([1.0, 1.0, D_MAX])
RATE, DT = 100.0, 0.01
# CPU time of the plant process per simulated second it may take to count as able to keep
# real time: one core-second per second is the limit, half of it leaves room for the
# scheduler, the controller and DDS on the same cores (measured on this machine: ~0.2).
CPU_PER_SIM_S = 0.5
# Loose wall-clock rate: a loaded 2-core machine holds the process up and its timer skips
# missed periods (seen: 88 Hz at load 8-10), a plant at half the rate or slower still fails.
WALL_RATE_MIN = 0.6


def cpu_seconds(pid: int) -> float:
    """Return the CPU time (user + system, all threads) process ``pid`` used so far [s]."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


@pytest.fixture
def ros(tmp_path):
    with RosTest(tmp_path) as r:
        yield r


@pytest.mark.timeout(60)
def test_mujoco_plant_keeps_real_time_at_100_hz(ros):
    js = []            # (publication sequence number, message): what the plant published
    ros.node.create_subscription(
        JointState, 'joint_states',
        lambda m, info: js.append((info['publication_sequence_number'], m)), 100)
    gt = ros.record('ground_truth/odom', Odometry)
    plant = ros.plant(plant_model='mujoco', rate=RATE)
    # the command and the feedback given 0.6 s to age out: this test is about the plant, and
    # a loaded machine holds the publisher or the plant up beyond the default timeouts now
    # and then (the controller then stops the base, rightly, and (4) would see that)
    ros.controller(controller=TEST_CONTROLLER, cmd_vel_timeout=0.6, joint_state_timeout=0.6)
    pub = ros.publisher('cmd_vel', Twist)
    ros.wait_for_subscriber(pub)
    wait_until(lambda: len(js) >= 5, 15.0, 'joint_states')
    ros.wait_flowing(gt)
    v = (0.2, 0.0, 0.2)
    cpu = []           # (system clock, plant CPU time) at every publish of the stream

    def sample():
        cpu.append((time.time(), cpu_seconds(plant.pid)))
    t_end = ros.stream(pub, twist(*v), 3.0, on_tick=sample)
    wait_until(lambda: stamp_s(js[-1][1]) >= cpu[-1][0], 5.0, 'the last joint_states')
    # one plant in the domain (another test's plant in the same domain mixes its messages in)
    assert len(ros.others('joint_states')) == 1, \
        f'another joint_states publisher in domain {ros.domain}: {ros.others("joint_states")}'
    # the window: from 0.5 s into the stream (the controller has settled) to its end
    (ta, ca), (tb, cb) = next(s for s in cpu if s[0] >= cpu[0][0] + 0.5), cpu[-1]
    seq = np.array([s for s, _ in js])
    stamp = np.array([stamp_s(m) for _, m in js])
    inside = (stamp >= ta) & (stamp <= tb)
    steps = int(seq[inside][-1] - seq[inside][0])        # published, received or not
    sim_s, wall_s = steps * DT, float(stamp[inside][-1] - stamp[inside][0])
    cpu_rate = (cb - ca) / sim_s
    print(f'plant: {steps} steps in {wall_s:.2f} s ({steps / wall_s:.1f} Hz on the wall '
          f'clock), CPU {cb - ca:.2f} s = {cpu_rate:.2f} core-s per simulated s')
    # (1) able to keep real time: CPU time per simulated second, which load hardly changes
    assert cpu_rate < CPU_PER_SIM_S, (cb - ca, sim_s)
    # (2) every published message is one step of DT simulated time: between consecutive
    # received messages the drive wheels turn by their rate x DT per published message
    # (trapezoid rule; the drive accelerations are limited, so the rule is exact to
    # acc x DT^2 / 2 per step)
    dpos, rate, n = [], [], []
    for (s0, m0), (s1, m1) in zip(js, js[1:]):
        if stamp_s(m0) >= ta and stamp_s(m1) <= tb:
            dpos.append(np.subtract(m1.position[4:], m0.position[4:]))
            rate.append(0.5 * np.add(m1.velocity[4:], m0.velocity[4:]))
            n.append(s1 - s0)
    dpos, rate, n = np.array(dpos), np.array(rate), np.array(n, float)[:, None]
    # (the wheels turn, ~2.3-3.3 rad/s, for most of the window: the check has teeth)
    assert np.median(np.abs(rate)) > 1.0, np.median(np.abs(rate), axis=0)
    per_step = dpos / n
    assert np.abs(per_step - rate * DT).max() < 1e-3, np.abs(per_step - rate * DT).max()
    # (3) about RATE on the wall clock (loose), and never faster: the median of the plant's
    # own stamp intervals per step is its timer period
    assert steps >= WALL_RATE_MIN * RATE * wall_s, (steps, wall_s)
    dstamp = np.diff(stamp[inside]) / np.diff(seq[inside])
    assert np.median(dstamp) == pytest.approx(DT, abs=0.002), np.median(dstamp)
    # (4) the true motion reaches the command
    _, _, tw = odom_arrays(gt.sent(t_end - 0.8, t_end))
    err = np.linalg.norm((tw.mean(axis=0) - np.array(v)) * W)
    assert err < 0.03, (tw.mean(axis=0), err)


@pytest.mark.timeout(60)
def test_without_mujoco_the_node_fails_at_start_with_a_clear_message(ros, tmp_path):
    stub = Path(tmp_path) / 'no_mujoco' / 'mujoco'
    stub.mkdir(parents=True)
    (stub / '__init__.py').write_text("raise ImportError('mujoco hidden by the test')\n")
    path = ros.env.get('PYTHONPATH', '')
    ros.env['PYTHONPATH'] = str(stub.parent) + (':' + path if path else '')
    proc = ros.plant(plant_model='mujoco')
    wait_until(lambda: not proc.alive(), 30.0, 'mock_plant to exit')
    ros.checked_exit.add(proc.name)
    out = proc.output()
    assert proc.stop() != 0
    assert 'plant_model mujoco' in out and 'pip install mujoco' in out, out[-2000:]
    assert 'Traceback' not in out, out[-2000:]
