#!/usr/bin/env python3
"""
What it costs to empty a deep queue in the tick: the CPU time of ``Inbox.take`` per message.

One process, one ROS domain: a publisher sends ``--count`` JointState messages of another
driver's joints (7 names, as a flood does) and one of the base's 8 joints, and a
subscription of the controller's depth (``mpc_controller``'s JOINT_STATES_DEPTH) is emptied
in one take, the way the node's tick does it, including its check that a message holds
none of the base's joints. Reported: the thread CPU time of the take per message [us], and
per period at 5 kHz (100 foreign messages per 20 ms period) as a share of one core;
``--repeat`` takes, the median.

    python bench/inbox_drain.py [--count 1000] [--repeat 5] [--json FILE]
"""

import argparse
import json
import math
from pathlib import Path
import random
import sys
import time

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'test'))

from cob_mpc_base.ros.controller_node import JOINT_STATES_DEPTH  # noqa: E402
from cob_mpc_base.ros.inbox import Inbox  # noqa: E402
from cob_mpc_base.tools.compare import machine  # noqa: E402
import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from ros_helpers import JOINTS, wait_until  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

FLOOD_PER_PERIOD = 100          # 5 kHz at 50 Hz


def foreign(k: int) -> JointState:
    """Return a JointState of another driver's joints (none of the base's)."""
    return JointState(name=[f'arm_joint_{i}' for i in range(7)], position=[0.01 * k] * 7,
                      velocity=[0.0] * 7)


def run(count, repeat):
    """Measure; return the figures."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=random.SystemRandom().randint(1, 200))
    node = rclpy.create_node('inbox_drain', context=ctx)
    qos = QoSProfile(depth=JOINT_STATES_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
    inbox = Inbox(node)
    sub = inbox.subscribe(JointState, 'joint_states', qos)
    pub = node.create_publisher(JointState, 'joint_states', qos)
    base = frozenset(JOINTS)
    per_msg, taken = [], []
    try:
        wait_until(lambda: pub.get_subscription_count() > 0, 10.0, 'the subscription')
        for _ in range(repeat):
            for k in range(count - 1):
                pub.publish(foreign(k))
            good = JointState(name=list(JOINTS), position=[0.0] * 8, velocity=[0.0] * 8)
            good.position[0] = math.pi      # the sentinel: the last message, the base's own
            pub.publish(good)
            got = []
            time.sleep(0.3)                 # the middleware delivers the burst meanwhile
            t0 = time.thread_time()
            for m, _ in inbox.take(sub):
                if not base.isdisjoint(m.name):
                    got.append(m)
            dt = time.thread_time() - t0
            assert got and got[-1].position[0] == math.pi, 'the base message was lost'
            taken.append(len(got))
            per_msg.append(dt / count)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    us = 1e6 * float(np.median(per_msg))
    return {'count': count, 'depth': JOINT_STATES_DEPTH, 'repeat': repeat,
            'us_per_message_median': us, 'us_per_message_max': 1e6 * max(per_msg),
            'base_messages_kept': taken,
            'share_of_a_core_at_5khz': us * 1e-6 * FLOOD_PER_PERIOD / 0.02,
            'machine': machine()}


def main(argv=None):
    """Command line entry point."""
    ap = argparse.ArgumentParser(description='CPU time of emptying a deep queue in the tick.')
    ap.add_argument('--count', type=int, default=1000)
    ap.add_argument('--repeat', type=int, default=5)
    ap.add_argument('--json', default=None)
    a = ap.parse_args(argv)
    f = run(a.count, a.repeat)
    print(f'{f["count"]} messages (depth {f["depth"]}) taken in one tick: '
          f'{f["us_per_message_median"]:.1f} us per message (median of {f["repeat"]}, max '
          f'{f["us_per_message_max"]:.1f}); a 5 kHz flood costs '
          f'{100 * f["share_of_a_core_at_5khz"]:.1f} % of a core; the base message kept in '
          f'every take: {f["base_messages_kept"]}')
    if a.json:
        Path(a.json).write_text(json.dumps(f, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
