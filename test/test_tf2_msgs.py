"""
tf2_msgs in the venv: built from its definition by scripts/build_tf2_msgs.sh (setup_venv.sh).

The built TFMessage must be the ROS 2 Jazzy type (the same type hash as the apt package, so a
robot's tf2 tools accept it), travel over DDS, and the build script must skip quickly when
the package imports and fail with a clear message (exit 1) when it cannot build.
"""

import os
from pathlib import Path
import subprocess
import sys
import time

from geometry_msgs.msg import TransformStamped
import pytest
from ros_helpers import RosTest, START_TIMEOUT, wait_until

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / 'scripts' / 'build_tf2_msgs.sh'
# The type hash of tf2_msgs/msg/TFMessage in ROS 2 Jazzy (RIHS01 over its type description).
JAZZY_TFMESSAGE_HASH = 'RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087'


@pytest.fixture
def ros(tmp_path):
    with RosTest(tmp_path) as r:
        yield r


@pytest.mark.timeout(60)
def test_tfmessage_is_jazzys_type_and_travels_over_dds(ros):
    from tf2_msgs.msg import TFMessage
    pub = ros.publisher('tf', TFMessage)
    info = ros.node.get_publishers_info_by_topic('/tf')
    assert [str(i.topic_type_hash) for i in info] == [JAZZY_TFMESSAGE_HASH]
    assert info[0].topic_type == 'tf2_msgs/msg/TFMessage'
    rec = ros.record('tf', TFMessage)
    ros.wait_for_subscriber(pub)
    t = TransformStamped()
    t.header.frame_id, t.child_frame_id = 'odom', 'base_link'
    t.transform.translation.x, t.transform.rotation.z, t.transform.rotation.w = 1.5, 0.6, 0.8
    msg = TFMessage(transforms=[t, t])

    def sent_and_received():
        pub.publish(msg)
        return rec
    wait_until(sent_and_received, START_TIMEOUT, 'the TFMessage back')
    got = rec[0][1].transforms
    assert len(got) == 2 and got[1].child_frame_id == 'base_link'
    assert (got[0].transform.translation.x, got[0].transform.rotation.z) == (1.5, 0.6)


@pytest.mark.timeout(60)
def test_build_script_skips_when_tf2_msgs_imports():
    t0 = time.monotonic()
    done = subprocess.run(['bash', str(SCRIPT)], capture_output=True, text=True, timeout=50,
                          env=dict(os.environ, VENV=sys.prefix))
    assert done.returncode == 0, done
    assert 'tf2_msgs imports already' in done.stdout, done.stdout
    assert time.monotonic() - t0 < 20.0


@pytest.mark.timeout(60)
def test_build_script_fails_cleanly_without_cmake(tmp_path):
    venv = tmp_path / 'venv'
    (venv / 'bin').mkdir(parents=True)
    python = venv / 'bin' / 'python'             # a venv where tf2_msgs does not import
    python.write_text('#!/bin/sh\nexit 1\n')
    python.chmod(0o755)
    done = subprocess.run(['bash', str(SCRIPT)], capture_output=True, text=True, timeout=50,
                          env=dict(os.environ, VENV=str(venv),
                                   CMAKE=str(tmp_path / 'no_cmake')))
    assert done.returncode == 1, done
    assert 'no_cmake not found: cannot build tf2_msgs' in done.stderr, done.stderr
    assert 'Traceback' not in done.stderr
