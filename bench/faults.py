#!/usr/bin/env python3
"""
The long fault runs: a 2 kHz cmd_vel burst and a 2 kHz joint_states flood, 30 s each.

mock_plant and mpc_controller, with (1) a cmd_vel publisher at 2 kHz (direction turning),
then (2) a 50 Hz cmd_vel publisher and beside the plant a publisher of another driver's
joints on joint_states (``--flood-rate``, 2 kHz by default, ``--flood-batch`` messages back
to back per wake-up of the publisher). Per phase: the control loop's period error and
missed cycles (joint_command stamps), the controller's CPU share, how often it took the
feedback for lost (and the gaps in the plant's own ground-truth stamps longer than
joint_state_timeout: only a stall of the plant itself makes a loss real), and (burst) how
long after the burst ends the drives are at rest (nothing queued: cmd_vel_timeout plus
the braking, about 0.4 s from 0.27 m/s). ``--baseline DIR`` runs a second controller
from another checkout on the same inputs (bench/node_cost.py) and counts its losses and
CPU share too.

    python bench/faults.py [--duration 30] [--controller mpc_route] [--flood-rate 2000]
                           [--flood-batch 1] [--baseline DIR] [--json FILE]
"""

import argparse
import json
from pathlib import Path
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'test'))
sys.path.insert(0, str(ROOT / 'bench'))

from cob_mpc_base.tools.compare import machine  # noqa: E402
from loop_timing import figures  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from node_cost import start_baseline  # noqa: E402
import numpy as np  # noqa: E402
from ros_helpers import (cpu_seconds, fault_source, pause, Recording, RosTest,  # noqa: E402
                         stamp_s, wait_until)
from sensor_msgs.msg import JointState  # noqa: E402


JS_TIMEOUT = 0.1      # [s] the controller's joint_state_timeout in config/cob3.yaml


def phase(ros, jc, ctrl, duration, others=()):
    """Measure the loop and the CPU share over ``duration`` s."""
    procs = (ctrl,) + tuple(others)
    n0, t0 = len(jc), time.monotonic()
    c0 = [cpu_seconds(p.pid) for p in procs]
    pause(duration)
    msgs = list(jc)[n0:]
    f = figures([stamp_s(m) for _, m in msgs], [t for t, _ in msgs])
    shares = [(cpu_seconds(p.pid) - c) / (time.monotonic() - t0) for p, c in zip(procs, c0)]
    f['cpu_share'] = shares[0]
    if others:
        f['baseline_cpu_share'] = shares[1]
    return f, t0


RECORD_DEPTH = 1000   # this client, on a loaded machine, must not lose what it records


def record_deep(ros, topic, msg_type) -> Recording:
    """Record a topic like ``RosTest.record``, with a deep queue."""
    rec = Recording()
    ros.node.create_subscription(msg_type, topic, lambda m: rec.append((time.monotonic(), m)),
                                 RECORD_DEPTH)
    return rec


def run(duration, controller, tmp, flood_rate=2000.0, flood_batch=1, baseline=None):
    """Both phases; return the figures."""
    out = {}
    with RosTest(tmp) as ros:
        jc = record_deep(ros, 'joint_command', JointState)
        gt = record_deep(ros, 'ground_truth/odom', Odometry)
        ros.plant()
        ctrl = ros.controller(controller=controller)
        others = (start_baseline(ros, baseline, controller),) if baseline else ()
        ros.wait_for_messages(jc, 20, timeout=30.0, what='joint_command')
        src = fault_source(ros, 'twist', '--rate', 2000, '--twist', 0.25, 0.0, 0.1,
                           '--sweep', 0.5, name='burst')
        wait_until(lambda: np.abs(jc[-1][1].velocity[4:]).max() > 1.0, 20.0, 'motion')
        out['cmd_vel_2khz'], _ = phase(ros, jc, ctrl, duration, others)
        t_end = time.monotonic()              # the burst's SIGINT (it ends within ms)
        ros.stop(src)
        wait_until(lambda: np.abs(jc[-1][1].velocity[4:]).max() < 0.05, 10.0, 'the stop')
        out['cmd_vel_2khz']['at_rest_after_s'] = next(
            t for t, m in jc if t > t_end and np.abs(m.velocity[4:]).max() < 0.05) - t_end
        cmd = fault_source(ros, 'twist', '--rate', 50, '--twist', 0.25, 0.0, 0.1, '--sweep',
                           0.5, name='cmd_vel')
        flood = fault_source(ros, 'joint_states', '--rate', flood_rate, '--batch',
                             flood_batch, name='flood')
        wait_until(lambda: 'matched' in flood.output(), 20.0, 'the flood')
        lost0 = [p.output().count('joint_states lost') for p in (ctrl,) + others]
        key = f'joint_states_flood_{flood_rate / 1000:g}khz'
        out[key], t0 = phase(ros, jc, ctrl, duration, others)
        lost = [p.output().count('joint_states lost') - n for p, n in zip((ctrl,) + others,
                                                                          lost0)]
        out[key]['feedback_lost_times'] = lost[0]
        if others:
            out[key]['baseline_feedback_lost_times'] = lost[1]
        gaps = np.diff([stamp_s(m) for m in gt.msgs(t0)])
        out[key]['plant_longest_gap_s'] = float(gaps.max())
        # the plant's own stalls long enough to be a real loss of feedback
        out[key]['plant_gaps_over_timeout'] = int((gaps > JS_TIMEOUT - 0.01).sum())
        ros.stop(flood)
        ros.stop(cmd)
    return out


def main(argv=None):
    """Command line entry point."""
    ap = argparse.ArgumentParser(description='2 kHz cmd_vel burst and joint_states flood.')
    ap.add_argument('--duration', type=float, default=30.0)
    ap.add_argument('--controller', default='mpc_route')
    ap.add_argument('--flood-rate', type=float, default=2000.0)
    ap.add_argument('--flood-batch', type=int, default=1)
    ap.add_argument('--baseline', default=None, metavar='DIR',
                    help='also run mpc_controller from this checkout (same inputs)')
    ap.add_argument('--json', default=None)
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        f = run(a.duration, a.controller, tmp, a.flood_rate, a.flood_batch, a.baseline)
    for k, s in f.items():
        print(k, json.dumps({x: (round(v, 4) if isinstance(v, float) else v)
                             for x, v in s.items()}))
    f.update(duration_s=a.duration, controller=a.controller, baseline=a.baseline,
             flood_rate=a.flood_rate, flood_batch=a.flood_batch, machine=machine())
    if a.json:
        Path(a.json).write_text(json.dumps(f, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
