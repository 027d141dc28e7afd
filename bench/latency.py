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
tick wait (per trial: latency - tick wait - echo).

    python bench/latency.py [--trials 100] [--controller mpc_route] [--load] [--json FILE]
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
from node_cost import load_average, start_spinner  # noqa: E402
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


def run(trials, controller, load, tmp):
    """Measure; return the figures."""
    lat, echo, wait, added = [], [], [], []
    with RosTest(tmp) as ros:
        jc, ec = ros.record('joint_command', JointState), ros.record('cmd_vel_echo', Twist)
        ros.plant()
        ros.controller(controller=controller)
        p = Proc('echo', [sys.executable, str(ROOT / 'bench' / 'minimal_node.py'), 'echo'],
                 ros.env, ros.dir / 'echo.log')
        ros.procs.append(p)
        if load:
            start_spinner(ros)
        pub = ros.publisher('cmd_vel', Twist)
        ros.wait_for_subscriber(pub, count=2)
        ros.wait_for_messages(jc, 20, timeout=30.0, what='joint_command')
        for _ in range(trials):
            wait_until(lambda: at_rest(jc[-1][1]), 10.0, 'rest')
            pause(0.05 + 0.02 * np.random.rand())           # a random phase to the tick
            n_jc, n_ec = len(jc), len(ec)
            t_prev = jc[-1][0]
            t_send = time.monotonic()
            pub.publish(twist(0.2, 0.0, 0.0))
            wait_until(lambda: any(not at_rest(m) for _, m in list(jc)[n_jc:]), 5.0,
                       'the reflecting joint_command')
            wait_until(lambda: len(ec) > n_ec, 5.0, 'the echo')
            t_ref = next(t for t, m in list(jc)[n_jc:] if not at_rest(m))
            t_echo = ec[n_ec][0]
            t_tick = t_prev + PERIOD * np.ceil((t_send - t_prev) / PERIOD)
            lat.append(t_ref - t_send)
            echo.append(t_echo - t_send)
            wait.append(t_tick - t_send)
            added.append(lat[-1] - wait[-1] - echo[-1])
            for _ in range(200):                              # back to rest
                pub.publish(twist(0.0, 0.0, 0.0))
                pause(PERIOD)
                if at_rest(jc[-1][1]):
                    break
    return {'trials': trials, 'controller': controller, 'loaded_core': load,
            'latency': stats(lat), 'echo': stats(echo), 'tick_wait': stats(wait),
            'added_beyond_echo_and_tick_wait': stats(added),
            'load_average': load_average(), 'machine': machine()}


def main(argv=None):
    """Command line entry point."""
    ap = argparse.ArgumentParser(description='cmd_vel -> joint_command latency.')
    ap.add_argument('--trials', type=int, default=100)
    ap.add_argument('--controller', default='mpc_route')
    ap.add_argument('--load', action='store_true', help='keep one core busy meanwhile')
    ap.add_argument('--json', default=None)
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        f = run(a.trials, a.controller, a.load, tmp)
    for k in ('latency', 'echo', 'tick_wait', 'added_beyond_echo_and_tick_wait'):
        s = f[k]
        print(f'{k:32s} median {s["median_ms"]:6.2f} ms  p99 {s["p99_ms"]:6.2f} ms  '
              f'max {s["max_ms"]:6.2f} ms')
    print(f'load average {f["load_average"]:.2f}')
    if a.json:
        Path(a.json).write_text(json.dumps(f, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
