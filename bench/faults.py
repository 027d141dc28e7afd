#!/usr/bin/env python3
"""
The long fault runs: a 2 kHz cmd_vel burst and a 2 kHz joint_states flood, 30 s each.

mock_plant and mpc_controller, with (1) a cmd_vel publisher at 2 kHz (direction turning),
then (2) a 50 Hz cmd_vel publisher and beside the plant a publisher of another driver's
joints at 2 kHz on joint_states. Per phase: the control loop's period error and missed
cycles (joint_command stamps), the controller's CPU share, how often it took the feedback
for lost, and (burst) how long after the burst ends the drives are at rest (nothing queued:
cmd_vel_timeout plus the braking, about 0.4 s from 0.27 m/s).

    python bench/faults.py [--duration 30] [--controller mpc_route] [--json FILE]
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
import numpy as np  # noqa: E402
from ros_helpers import cpu_seconds, fault_source, pause, RosTest, stamp_s, wait_until  # noqa
from sensor_msgs.msg import JointState  # noqa: E402


def phase(ros, jc, ctrl, duration):
    """Measure the loop and the CPU share over ``duration`` s."""
    n0, c0, t0 = len(jc), cpu_seconds(ctrl.pid), time.monotonic()
    pause(duration)
    msgs = list(jc)[n0:]
    f = figures([stamp_s(m) for _, m in msgs], [t for t, _ in msgs])
    f['cpu_share'] = (cpu_seconds(ctrl.pid) - c0) / (time.monotonic() - t0)
    return f


def run(duration, controller, tmp):
    """Both phases; return the figures."""
    out = {}
    with RosTest(tmp) as ros:
        jc = ros.record('joint_command', JointState)
        ros.plant()
        ctrl = ros.controller(controller=controller)
        ros.wait_for_messages(jc, 20, timeout=30.0, what='joint_command')
        src = fault_source(ros, 'twist', '--rate', 2000, '--twist', 0.25, 0.0, 0.1,
                           '--sweep', 0.5, name='burst')
        wait_until(lambda: np.abs(jc[-1][1].velocity[4:]).max() > 1.0, 20.0, 'motion')
        out['cmd_vel_2khz'] = phase(ros, jc, ctrl, duration)
        ros.stop(src)
        t_end = time.monotonic()
        wait_until(lambda: np.abs(jc[-1][1].velocity[4:]).max() < 0.05, 10.0, 'the stop')
        out['cmd_vel_2khz']['at_rest_after_s'] = next(
            t for t, m in jc if t > t_end and np.abs(m.velocity[4:]).max() < 0.05) - t_end
        cmd = fault_source(ros, 'twist', '--rate', 50, '--twist', 0.25, 0.0, 0.1, '--sweep',
                           0.5, name='cmd_vel')
        flood = fault_source(ros, 'joint_states', '--rate', 2000, name='flood')
        wait_until(lambda: 'dropping malformed' in ctrl.output(), 20.0, 'the flood')
        lost0 = ctrl.output().count('joint_states lost')
        out['joint_states_flood_2khz'] = phase(ros, jc, ctrl, duration)
        out['joint_states_flood_2khz']['feedback_lost_times'] = \
            ctrl.output().count('joint_states lost') - lost0
        ros.stop(flood)
        ros.stop(cmd)
    return out


def main(argv=None):
    """Command line entry point."""
    ap = argparse.ArgumentParser(description='2 kHz cmd_vel burst and joint_states flood.')
    ap.add_argument('--duration', type=float, default=30.0)
    ap.add_argument('--controller', default='mpc_route')
    ap.add_argument('--json', default=None)
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        f = run(a.duration, a.controller, tmp)
    for k, s in f.items():
        print(k, json.dumps({x: (round(v, 4) if isinstance(v, float) else v)
                             for x, v in s.items()}))
    f.update(duration_s=a.duration, controller=a.controller, machine=machine())
    if a.json:
        Path(a.json).write_text(json.dumps(f, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
