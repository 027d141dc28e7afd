#!/usr/bin/env python3
"""
Control-loop timing of mpc_controller: period error and missed cycles, with and without load.

mock_plant, mpc_controller and a cmd_vel publisher at 50 Hz (direction of travel turning)
run for ``--duration`` s unloaded, then as long with one core kept busy by a spinning
process. The header stamps of joint_command lie on the control grid (a tick that ran late
catches up the periods that passed and is stamped with its grid time), so they give the
missed cycles (grid points with no joint_command: a stamp gap of k periods misses k - 1);
the period error |gap - period| (median, p99, max) is taken from the receive times at this
client, what a driver sees (it includes the DDS delivery). ``--baseline DIR`` times a
second mpc_controller from another checkout beside it, on the same inputs (its outputs
under ``baseline/``, bench/node_cost.py).

    python bench/loop_timing.py [--duration 600] [--controller mpc_route] [--baseline DIR]
                                [--json FILE]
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
from node_cost import load_average, start_baseline, start_spinner  # noqa: E402
import numpy as np  # noqa: E402
from ros_helpers import fault_source, pause, RosTest, stamp_s  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

PERIOD = 0.02
PHASES = ('unloaded', 'one_core_loaded')


def figures(stamps, receive):
    """Return the timing figures of one phase."""
    gaps = np.diff(np.asarray(stamps))
    missed = int(np.maximum(np.round(gaps / PERIOD) - 1, 0).sum())
    err = 1e3 * np.abs(np.diff(np.asarray(receive)) - PERIOD)
    return {'cycles': len(stamps), 'period_error_median_ms': float(np.median(err)),
            'period_error_p99_ms': float(np.percentile(err, 99)),
            'period_error_max_ms': float(err.max()), 'missed_cycles': missed,
            'load_average': load_average()}


def run(duration, controller, tmp, baseline=None, phases=PHASES):
    """Measure the phases (unloaded, one core loaded); return the figures."""
    out = {}
    with RosTest(tmp) as ros:
        jc = ros.record('joint_command', JointState)
        bc = ros.record('baseline/joint_command', JointState)
        ros.plant()
        ros.controller(controller=controller)
        if baseline:
            start_baseline(ros, baseline, controller)
        fault_source(ros, 'twist', '--rate', 50, '--twist', 0.25, 0.0, 0.1, '--sweep', 0.5,
                     name='cmd_vel')
        ros.wait_for_messages(jc, 100, timeout=30.0, what='joint_command')
        for phase in phases:
            spinner = start_spinner(ros) if phase != 'unloaded' else None
            n0, b0 = len(jc), len(bc)
            pause(duration)
            msgs = list(jc)[n0:]
            out[phase] = figures([stamp_s(m) for _, m in msgs], [t for t, _ in msgs])
            if baseline:
                msgs = list(bc)[b0:]
                out['baseline_' + phase] = figures([stamp_s(m) for _, m in msgs],
                                                   [t for t, _ in msgs])
            if spinner is not None:
                ros.stop(spinner)
    return out


def main(argv=None):
    """Command line entry point."""
    ap = argparse.ArgumentParser(description='Control-loop period error and missed cycles.')
    ap.add_argument('--duration', type=float, default=600.0, help='seconds per phase')
    ap.add_argument('--controller', default='mpc_route')
    ap.add_argument('--baseline', default=None, metavar='DIR',
                    help='also time mpc_controller from this checkout (same inputs)')
    ap.add_argument('--phases', default=','.join(PHASES),
                    help='the phases to run, comma-separated (default: both)')
    ap.add_argument('--json', default=None)
    a = ap.parse_args(argv)
    phases = tuple(p for p in a.phases.split(',') if p)
    if not phases or set(phases) - set(PHASES):
        ap.error(f'--phases: a comma-separated choice of {", ".join(PHASES)}')
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory() as tmp:
        f = run(a.duration, a.controller, tmp, a.baseline, phases)
    for phase, s in f.items():
        print(f'{phase:25s} cycles {s["cycles"]:6d}  period error median '
              f'{s["period_error_median_ms"]:.2f} ms  p99 {s["period_error_p99_ms"]:.2f} ms  '
              f'max {s["period_error_max_ms"]:.1f} ms  missed {s["missed_cycles"]}  '
              f'(load average {s["load_average"]:.2f})')
    f.update(duration_s=a.duration, controller=a.controller, baseline=a.baseline,
             machine=machine(),
             wall_s=time.monotonic() - t0)
    if a.json:
        Path(a.json).write_text(json.dumps(f, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
