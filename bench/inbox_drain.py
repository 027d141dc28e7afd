#!/usr/bin/env python3
"""
What it costs to empty a deep queue in the tick: the CPU time of ``Inbox.take`` per message.

One process, one ROS domain: a publisher sends ``--count`` JointState messages of another
driver's joints (7 names, as a flood does) and one of the base's 8 joints, and a
subscription of the controller's depth (``mpc_controller``'s JOINT_STATES_DEPTH) is emptied
in one take, the way the node's tick does it: serialized (``raw``), a message without any
of the base's joint names dropped unread, the others deserialized and checked. Beside it
the same with message objects (a plain take). Reported: the thread CPU time of the take per
message [us], and per period at 5 kHz (100 foreign messages per 20 ms period) as a share
of one core; ``--repeat`` takes, the median.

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
from rclpy.serialization import deserialize_message  # noqa: E402
from ros_helpers import JOINTS, wait_until  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

FLOOD_PER_PERIOD = 100          # 5 kHz at 50 Hz


def foreign(k: int) -> JointState:
    """Return a JointState of another driver's joints (none of the base's)."""
    return JointState(name=[f'arm_joint_{i}' for i in range(7)], position=[0.01 * k] * 7,
                      velocity=[0.0] * 7)


def take_raw(inbox, sub, names, base):
    """Take like the controller's tick: unread unless a base joint name is in the bytes."""
    got = []
    for raw, _ in inbox.take(sub):
        if any(b in raw for b in names):
            m = deserialize_message(raw, JointState)
            if not base.isdisjoint(m.name):
                got.append(m)
    return got


def take_objects(inbox, sub, names, base):
    """Take message objects and check their names."""
    return [m for m, _ in inbox.take(sub) if not base.isdisjoint(m.name)]


def run(count, repeat):
    """Measure; return the figures."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=random.SystemRandom().randint(1, 200))
    node = rclpy.create_node('inbox_drain', context=ctx)
    qos = QoSProfile(depth=JOINT_STATES_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
    inbox = Inbox(node)
    subs = {'raw': (inbox.subscribe(JointState, 'joint_states', qos, raw=True), take_raw),
            'objects': (inbox.subscribe(JointState, 'joint_states', qos), take_objects)}
    pub = node.create_publisher(JointState, 'joint_states', qos)
    base = frozenset(JOINTS)
    names = tuple(j.encode() for j in JOINTS)
    per_msg = {k: [] for k in subs}
    taken = {k: [] for k in subs}
    try:
        wait_until(lambda: pub.get_subscription_count() == len(subs), 10.0,
                   'the subscriptions')
        for _ in range(repeat):
            for k in range(count - 1):
                pub.publish(foreign(k))
            good = JointState(name=list(JOINTS), position=[0.0] * 8, velocity=[0.0] * 8)
            good.position[0] = math.pi      # the sentinel: the last message, the base's own
            pub.publish(good)
            time.sleep(0.3)                 # the middleware delivers the burst meanwhile
            for key, (sub, take) in subs.items():
                t0 = time.thread_time()
                got = take(inbox, sub, names, base)
                dt = time.thread_time() - t0
                assert got and got[-1].position[0] == math.pi, 'the base message was lost'
                taken[key].append(len(got))
                per_msg[key].append(dt / count)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    out = {'count': count, 'depth': JOINT_STATES_DEPTH, 'repeat': repeat, 'machine': machine()}
    for key in subs:
        us = 1e6 * float(np.median(per_msg[key]))
        out[key] = {'us_per_message_median': us, 'us_per_message_max': 1e6 * max(per_msg[key]),
                    'base_messages_kept': taken[key],
                    'share_of_a_core_at_5khz': us * 1e-6 * FLOOD_PER_PERIOD / 0.02}
    return out


def main(argv=None):
    """Command line entry point."""
    ap = argparse.ArgumentParser(description='CPU time of emptying a deep queue in the tick.')
    ap.add_argument('--count', type=int, default=1000)
    ap.add_argument('--repeat', type=int, default=5)
    ap.add_argument('--json', default=None)
    a = ap.parse_args(argv)
    f = run(a.count, a.repeat)
    for key in ('raw', 'objects'):
        g = f[key]
        print(f'{key:8s} {f["count"]} messages (depth {f["depth"]}) taken in one tick: '
              f'{g["us_per_message_median"]:.1f} us per message (median of {f["repeat"]}, '
              f'max {g["us_per_message_max"]:.1f}); a 5 kHz flood costs '
              f'{100 * g["share_of_a_core_at_5khz"]:.1f} % of a core; the base message kept '
              f'in every take: {g["base_messages_kept"]}')
    if a.json:
        Path(a.json).write_text(json.dumps(f, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
