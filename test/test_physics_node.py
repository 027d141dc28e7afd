"""
mock_plant with ``plant_model: mujoco`` over DDS: real time at 100 Hz, and the clear error.

Oracles: ``joint_states`` arrive at the configured 100 Hz (count over a window of wall time,
median interval) while the controller drives the base, and the true motion reaches the
commanded twist; without the ``mujoco`` package the node exits at start with a message
that says what to install.
"""

from pathlib import Path
import time

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from ros_helpers import (D_MAX, odom_arrays, RosTest, TEST_CONTROLLER, twist, wait_until)
from sensor_msgs.msg import JointState

W = np.array([1.0, 1.0, D_MAX])


@pytest.fixture
def ros(tmp_path):
    with RosTest(tmp_path) as r:
        yield r


@pytest.mark.timeout(60)
def test_mujoco_plant_keeps_real_time_at_100_hz(ros):
    js = ros.record('joint_states', JointState)
    gt = ros.record('ground_truth/odom', Odometry)
    ros.plant(plant_model='mujoco', rate=100.0)
    ros.controller(controller=TEST_CONTROLLER)
    pub = ros.publisher('cmd_vel', Twist)
    ros.wait_for_subscriber(pub)
    ros.wait_flowing(js, gt)
    v = (0.2, 0.0, 0.2)
    t0 = time.monotonic()
    t_end = ros.stream(pub, twist(*v), 3.0)
    t = js.times()
    window = t[(t >= t0 + 0.5) & (t <= t_end)]
    span = t_end - (t0 + 0.5)
    # 100 Hz on the wall clock: the count over the window (a VM stall delays messages but
    # a plant slower than real time loses them for good) and the median interval
    assert len(window) >= 0.9 * 100.0 * span, (len(window), span)
    assert np.median(np.diff(window)) == pytest.approx(0.01, abs=0.002)
    _, _, tw = odom_arrays(gt.msgs(t_end - 0.8, t_end))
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
