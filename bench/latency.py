#!/usr/bin/env python3
"""
End-to-end latency cmd_vel -> joint_command of mpc_controller, beside a plain echo.

In one run: mock_plant, mpc_controller and bench/minimal_node.py ``echo`` (republishes
each cmd_vel at once). Each trial starts with the base at rest (every rate 0), sends one
cmd_vel (0.2 m/s ahead) and times the first joint_command that reflects it (a drive rate
above 0) and the echo of that cmd_vel, both by receive time at this client; then zero
commands until the base is at rest again. The tick wait of a trial is the time from the
send to the next period of the controller's timer (the grid of the joint_command receive
times before the send): a command waits for the next tick by design. Reported: median and
p99 of the latency, of the echo, of the tick wait and of what the node adds beyond echo and
tick wait (per trial: latency - tick wait - echo). That grid is seen late by the delivery
and the tick's own work, so a command sent just before a tick started, but after it took its
inputs, counts a tick wait of about 0 while it waits a whole period: the ``_by_stamp``
figures take the tick wait from the header stamp of the reflecting joint_command instead
(the grid time of the tick that took the command; wall clock, converted to this client's
clock at the send), so what the node adds is the lateness of that tick, its work and the
delivery, beside the echo's two deliveries. ``--baseline DIR`` times a second
mpc_controller from another checkout in the same trials (same inputs, its outputs under
``baseline/``, bench/node_cost.py).

    python bench/latency.py [--trials 100] [--controller mpc_route] [--load]
                            [--baseline DIR] [--json FILE]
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
from geometry_msgs.msg import Twist  # noqa: E402
from node_cost import load_average, start_baseline, start_spinner  # noqa: E402
import numpy as np  # noqa: E402
from ros_helpers import pause, Proc, RosTest, twist, wait_until  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

PERIOD = 0.02


def at_rest(m) -> bool:
    """Tell whether a joint_command commands no motion."""
    return not any(m.velocity)


def stats(x):
    """Return median, p99 and max [ms] of a list of seconds."""
    x = 1e3 * np.asarray(x)
    return {'median_ms': float(np.median(x)), 'p99_ms': float(np.percentile(x, 99)),
            'max_ms': float(x.max())}


def reflecting(rec, n0, t_send, t_prev, wall_offset):
    """
    Return latency, tick wait and tick wait by stamp of the first joint_command with motion.

    ``wall_offset``: wall clock minus this client's monotonic clock at the send.
    """
    t_ref, m = next((t, m) for t, m in list(rec)[n0:] if not at_rest(m))
    t_tick = t_prev + PERIOD * np.ceil((t_send - t_prev) / PERIOD)
    stamp = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec - wall_offset
    return t_ref - t_send, t_tick - t_send, stamp - t_send


def run(trials, controller, load, tmp, baseline=None):
    """Measure; return the figures."""
    lat, echo, wait, added, swait, sadded = [], [], [], [], [], []
    b_lat, b_wait, b_added, b_swait, b_sadded = [], [], [], [], []
    with RosTest(tmp) as ros:
        jc, ec = ros.record('joint_command', JointState), ros.record('cmd_vel_echo', Twist)
        bc = ros.record('baseline/joint_command', JointState)
        ros.plant()
        ros.controller(controller=controller)
        if baseline:
            start_baseline(ros, baseline, controller)
        p = Proc('echo', [sys.executable, str(ROOT / 'bench' / 'minimal_node.py'), 'echo'],
                 ros.env, ros.dir / 'echo.log')
        ros.procs.append(p)
        if load:
            start_spinner(ros)
        pub = ros.publisher('cmd_vel', Twist)
        ros.wait_for_subscriber(pub, count=3 if baseline else 2)
        ros.wait_for_messages(jc, 20, timeout=30.0, what='joint_command')
        recs = (jc, bc) if baseline else (jc,)
        if baseline:
            ros.wait_for_messages(bc, 20, timeout=30.0, what='baseline joint_command')

        def all_at_rest():
            return all(at_rest(r[-1][1]) for r in recs)
        for _ in range(trials):
            wait_until(all_at_rest, 10.0, 'rest')
            pause(0.05 + 0.02 * np.random.rand())           # a random phase to the tick
            n_jc, n_ec, n_bc = len(jc), len(ec), len(bc)
            t_prev, b_prev = jc[-1][0], (bc[-1][0] if baseline else None)
            wall_offset = time.time() - time.monotonic()
            t_send = time.monotonic()
            pub.publish(twist(0.2, 0.0, 0.0))
            for r, n0 in zip(recs, (n_jc, n_bc)):
                wait_until(lambda: any(not at_rest(m) for _, m in list(r)[n0:]), 5.0,
                           'the reflecting joint_command')
            wait_until(lambda: len(ec) > n_ec, 5.0, 'the echo')
            t_echo = ec[n_ec][0]
            echo.append(t_echo - t_send)
            x, w, ws = reflecting(jc, n_jc, t_send, t_prev, wall_offset)
            lat.append(x)
            wait.append(w)
            added.append(x - w - echo[-1])
            swait.append(ws)
            sadded.append(x - ws - echo[-1])
            if baseline:
                x, w, ws = reflecting(bc, n_bc, t_send, b_prev, wall_offset)
                b_lat.append(x)
                b_wait.append(w)
                b_added.append(x - w - echo[-1])
                b_swait.append(ws)
                b_sadded.append(x - ws - echo[-1])
            for _ in range(200):                              # back to rest
                pub.publish(twist(0.0, 0.0, 0.0))
                pause(PERIOD)
                if all_at_rest():
                    break
    out = {'trials': trials, 'controller': controller, 'loaded_core': load,
           'latency': stats(lat), 'echo': stats(echo), 'tick_wait': stats(wait),
           'added_beyond_echo_and_tick_wait': stats(added),
           'tick_wait_by_stamp': stats(swait),
           'added_beyond_echo_and_tick_wait_by_stamp': stats(sadded),
           'load_average': load_average(), 'machine': machine()}
    if baseline:
        out.update(baseline=baseline, baseline_latency=stats(b_lat),
                   baseline_tick_wait=stats(b_wait),
                   baseline_added_beyond_echo_and_tick_wait=stats(b_added),
                   baseline_tick_wait_by_stamp=stats(b_swait),
                   baseline_added_beyond_echo_and_tick_wait_by_stamp=stats(b_sadded))
    return out


def main(argv=None):
    """Command line entry point."""
    ap = argparse.ArgumentParser(description='cmd_vel -> joint_command latency.')
    ap.add_argument('--trials', type=int, default=100)
    ap.add_argument('--controller', default='mpc_route')
    ap.add_argument('--load', action='store_true', help='keep one core busy meanwhile')
    ap.add_argument('--baseline', default=None, metavar='DIR',
                    help='also time mpc_controller from this checkout (same trials)')
    ap.add_argument('--json', default=None)
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        f = run(a.trials, a.controller, a.load, tmp, a.baseline)
    keys = ['latency', 'echo', 'tick_wait', 'added_beyond_echo_and_tick_wait',
            'tick_wait_by_stamp', 'added_beyond_echo_and_tick_wait_by_stamp']
    if a.baseline:
        keys += ['baseline_latency', 'baseline_tick_wait',
                 'baseline_added_beyond_echo_and_tick_wait', 'baseline_tick_wait_by_stamp',
                 'baseline_added_beyond_echo_and_tick_wait_by_stamp']
    for k in keys:
        s = f[k]
        print(f'{k:50s} median {s["median_ms"]:6.2f} ms  p99 {s["p99_ms"]:6.2f} ms  '
              f'max {s["max_ms"]:6.2f} ms')
    print(f'load average {f["load_average"]:.2f}')
    if a.json:
        Path(a.json).write_text(json.dumps(f, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
