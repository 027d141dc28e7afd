#!/usr/bin/env python3
"""
Cost of the mpc_controller node: CPU share and resident memory beside minimal rclpy nodes.

In one run (one ROS domain on this machine): mock_plant (joint_states at 100 Hz), a cmd_vel
publisher at 50 Hz (direction of travel turning, so the controller works every period),
mpc_controller at 50 Hz, and the minimal nodes of bench/minimal_node.py with the same
subscriptions, timer and publications (``callbacks``: rclpy's default way; ``take``: the
timer takes the waiting messages, one wake-up per period; ``lean``: the same, spun by the
controller's lean wait instead of rclpy's executor). After ``--warmup`` s, the CPU
time (user + system, /proc) of each over ``--duration`` s is a share of one core; resident
memory at the end. ``--load`` keeps one core busy meanwhile (a spinning process).
``--baseline DIR`` runs a second mpc_controller from another checkout of the package
beside it, on the same inputs (its outputs remapped under ``baseline/``): before and
after a change, in one run.

    python bench/node_cost.py [--duration 60] [--warmup 5] [--controller mpc_route]
                              [--load] [--baseline DIR] [--json FILE]
"""

import argparse
import json
from pathlib import Path
import sys
import time

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'test'))

from cob_mpc_base.tools.compare import machine  # noqa: E402
from ros_helpers import (cpu_seconds, executable, fault_source, PARAMS_FILE, pause,  # noqa
                         Proc, RosTest)
from sensor_msgs.msg import JointState  # noqa: E402

SPIN = ('import signal, sys\n'
        'signal.signal(signal.SIGINT, lambda *a: sys.exit(0))\n'
        'while True:\n    pass\n')


def rss_mb(pid: int) -> float:
    """Return the resident memory of a process [MB]."""
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024.0
    return float('nan')


def load_average() -> float:
    """Return the 1-minute load average of the machine."""
    return float(Path('/proc/loadavg').read_text().split()[0])


def start_spinner(ros: RosTest) -> Proc:
    """Start a process that keeps one core busy."""
    proc = Proc('spinner', [sys.executable, '-c', SPIN], ros.env,
                ros.dir / f'spinner.{len(ros.procs)}.log')
    ros.procs.append(proc)
    return proc


BASELINE_REMAPS = ('__node:=mpc_controller_baseline', 'joint_command:=baseline/joint_command',
                   'odom:=baseline/odom', '/tf:=baseline/tf',
                   '/diagnostics:=baseline/diagnostics')


def start_baseline(ros: RosTest, checkout: str, controller: str) -> Proc:
    """Start mpc_controller from another checkout, same inputs, outputs under baseline/."""
    cmd = [executable('mpc_controller'), '--ros-args', '--params-file', str(PARAMS_FILE),
           '-p', f'controller:={controller}']
    for r in BASELINE_REMAPS:
        cmd += ['-r', r]
    env = dict(ros.env, PYTHONPATH=str(Path(checkout).resolve()))
    proc = Proc('baseline', cmd, env, ros.dir / f'baseline.{len(ros.procs)}.log')
    ros.procs.append(proc)
    return proc


def run(duration, warmup, controller, load, tmp, baseline=None):
    """Measure; return the figures."""
    with RosTest(tmp) as ros:
        jc = ros.record('joint_command', JointState)
        ros.plant()
        nodes = {'mpc_controller': ros.controller(controller=controller)}
        if baseline:
            nodes['baseline_controller'] = start_baseline(ros, baseline, controller)
        for mode in ('callbacks', 'take', 'lean'):
            cmd = [sys.executable, str(ROOT / 'bench' / 'minimal_node.py'), mode]
            p = Proc(f'minimal_{mode}', cmd, ros.env, ros.dir / f'minimal_{mode}.log')
            ros.procs.append(p)
            nodes[f'minimal_{mode}'] = p
        fault_source(ros, 'twist', '--rate', 50, '--twist', 0.25, 0.0, 0.1, '--sweep', 0.5,
                     name='cmd_vel')
        if load:
            start_spinner(ros)
        ros.wait_for_messages(jc, 50, timeout=30.0, what='joint_command')
        pause(warmup)
        c0 = {k: cpu_seconds(p.pid) for k, p in nodes.items()}
        t0, la0 = time.monotonic(), load_average()
        pause(duration)
        c1 = {k: cpu_seconds(p.pid) for k, p in nodes.items()}
        t1, la1 = time.monotonic(), load_average()
        rss = {k: rss_mb(p.pid) for k, p in nodes.items()}
    share = {k: (c1[k] - c0[k]) / (t1 - t0) for k in nodes}
    return {
        'duration_s': t1 - t0, 'controller': controller, 'loaded_core': load,
        'baseline': baseline, 'cpu_share': share, 'rss_mb': rss,
        'ratio_to_minimal_callbacks': share['mpc_controller'] / share['minimal_callbacks'],
        'ratio_to_minimal_take': share['mpc_controller'] / share['minimal_take'],
        'load_average': [la0, la1], 'machine': machine(),
    }


def main(argv=None):
    """Command line entry point."""
    ap = argparse.ArgumentParser(description='CPU share and memory of mpc_controller.')
    ap.add_argument('--duration', type=float, default=60.0)
    ap.add_argument('--warmup', type=float, default=5.0)
    ap.add_argument('--controller', default='mpc_route')
    ap.add_argument('--load', action='store_true', help='keep one core busy meanwhile')
    ap.add_argument('--baseline', default=None, metavar='DIR',
                    help='also run mpc_controller from this checkout (same inputs)')
    ap.add_argument('--json', default=None)
    a = ap.parse_args(argv)
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        f = run(a.duration, a.warmup, a.controller, a.load, tmp, a.baseline)
    for k in f['cpu_share']:
        print(f'{k:22s} cpu {100 * f["cpu_share"][k]:5.1f} % of a core   '
              f'rss {f["rss_mb"][k]:6.1f} MB')
    print(f'mpc_controller / minimal (callbacks) {f["ratio_to_minimal_callbacks"]:.2f}x, '
          f'/ minimal (take) {f["ratio_to_minimal_take"]:.2f}x; load average '
          f'{f["load_average"][0]:.2f} -> {f["load_average"][1]:.2f}')
    if a.baseline:
        b = f['cpu_share']['baseline_controller']
        print(f'baseline mpc_controller / minimal (callbacks) '
              f'{b / f["cpu_share"]["minimal_callbacks"]:.2f}x')
    if a.json:
        Path(a.json).write_text(json.dumps(f, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
