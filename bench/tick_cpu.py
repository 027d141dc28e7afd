#!/usr/bin/env python3
"""
Where a tick of mpc_controller spends its time: thread CPU per part, and up to the publish.

In one run (one ROS domain on this machine): mock_plant (joint_states at 100 Hz), a cmd_vel
publisher at 50 Hz whose direction of travel keeps turning (the controller works every
period) and mpc_controller, run by this script with its tick instrumented (``--node``:
the node's own code, its methods wrapped at class level). Per tick it records the thread
CPU time (``time.thread_time_ns``) and the wall time (``time.perf_counter_ns``) of each
part: taking the inputs (per topic; the checks and odometry of the joint_states), the
controller (``BaseController.update``), the command's encoding and publish, what comes
after it in the tick (odometry, odom and /tf, stats), and the time
from the tick's start to the ``joint_command`` publish (its start and its return), how
late the tick started after its grid time (``lateness``, on the node's clock), and the
garbage collections in the tick (``gc``; ``gc_to_publish``: those before the publish). Only ticks
that publish a ``joint_command`` count. ``--baseline DIR`` runs the same instrumented node
from another checkout beside it, on the same inputs (outputs under ``baseline/``): before
and after a change, in one run. Prints median, p99 and mean [us]
per part; ``--profile`` also a cProfile of the ticks (it inflates them several times),
``--profile-slow`` one of the slowest 2 % of them only (by thread CPU to the publish, each
tick profiled on its own): what makes the p99 ticks slow.

    python bench/tick_cpu.py [--duration 60] [--warmup 5] [--controller mpc_route]
                             [--baseline DIR] [--profile | --profile-slow] [--json FILE]
"""

import argparse
import json
import os
from pathlib import Path
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[1]

# part name -> method of ControllerNode (wrapped where the checkout has it)
NODE_PARTS = (('inputs', '_take_inputs'), ('joint_states', '_on_joint_states'),
              ('odometry', '_integrate_odometry'), ('command', '_publish_command'),
              ('odom', '_publish_odom'))
PARTS = ('inputs', 'take_emergency_stop', 'take_joint_states', 'take_cmd_vel',
         'joint_states', 'controller', 'command', 'odometry', 'odom', 'to_publish',
         'published', 'tick', 'lateness', 'gc', 'gc_to_publish')


class Recorder:
    """Per-tick sums of thread CPU and wall time [ns] per part."""

    def __init__(self):
        self.ticks = []           # one dict per tick: part -> [thread ns, wall ns]
        self.cur = None
        self.t0 = None
        self.profile = None       # a cProfile.Profile of the ticks (``--profile``)
        self.slow = None          # (CPU to the publish, profile) per tick (``--profile-slow``)

    def start(self):
        """Begin a tick."""
        self.cur, self.t0 = {}, (time.thread_time_ns(), time.perf_counter_ns())

    def add(self, part, thread_ns, wall_ns):
        """Add time to a part of the current tick."""
        if self.cur is not None:
            s = self.cur.setdefault(part, [0, 0])
            s[0] += thread_ns
            s[1] += wall_ns

    def mark(self, part):
        """Note the time since the tick's start as a part (first mark wins)."""
        if self.cur is not None and part not in self.cur:
            self.cur[part] = [time.thread_time_ns() - self.t0[0],
                              time.perf_counter_ns() - self.t0[1]]

    def end(self):
        """End a tick; keep it if it published a joint_command."""
        if self.cur is not None and 'published' in self.cur:
            self.cur['tick'] = [time.thread_time_ns() - self.t0[0],
                                time.perf_counter_ns() - self.t0[1]]
            self.ticks.append(self.cur)
        self.cur = None


def _timed(rec, part, fn):
    def wrapper(*args, **kwargs):
        c0, w0 = time.thread_time_ns(), time.perf_counter_ns()
        try:
            return fn(*args, **kwargs)
        finally:
            rec.add(part, time.thread_time_ns() - c0, time.perf_counter_ns() - w0)
    return wrapper


def instrument(rec: Recorder) -> None:
    """Wrap the node's parts, the controller and the publish of joint_command."""
    from cob_mpc_base.pipeline.controller import BaseController
    from cob_mpc_base.ros import controller_node as cn
    from rclpy.publisher import Publisher
    node_cls = cn.ControllerNode
    for part, name in NODE_PARTS:
        if hasattr(node_cls, name):
            setattr(node_cls, name, _timed(rec, part, getattr(node_cls, name)))
    BaseController.update = _timed(rec, 'controller', BaseController.update)
    from cob_mpc_base.ros.inbox import Inbox
    take = Inbox.take

    def timed_take(self, sub):
        c0, w0 = time.thread_time_ns(), time.perf_counter_ns()
        try:
            return take(self, sub)
        finally:
            rec.add('take_' + sub.topic_name.strip('/'), time.thread_time_ns() - c0,
                    time.perf_counter_ns() - w0)
    Inbox.take = timed_take
    tick = node_cls._tick

    def timed_tick(self):
        rec.start()
        start_ns = self.get_clock().now().nanoseconds
        if rec.slow is not None:
            import cProfile
            rec.profile = cProfile.Profile()
        if rec.profile is not None:
            rec.profile.enable()
        try:
            return tick(self)
        finally:
            if rec.profile is not None:
                rec.profile.disable()
            if rec.slow is not None and rec.cur is not None and 'to_publish' in rec.cur:
                rec.slow.append((rec.cur['to_publish'][0], rec.profile))
            if rec.cur is not None and self.timeline.grid is not None:
                # how late the tick started after its grid time (its stamp) [ns]
                late = start_ns - int(round(self.timeline.grid * 1e9))
                rec.cur['lateness'] = [late, late]
            rec.end()
    node_cls._tick = timed_tick
    publish = Publisher.publish

    def timed_publish(self, msg):
        command = self.topic_name.endswith('joint_command')
        if command:
            rec.mark('to_publish')
        try:
            return publish(self, msg)
        finally:
            if command:
                rec.mark('published')
    Publisher.publish = timed_publish
    import gc
    began = []

    def on_gc(phase, info):
        if phase == 'start':
            began[:] = [time.thread_time_ns(), time.perf_counter_ns()]
        elif began:
            c, w = time.thread_time_ns() - began[0], time.perf_counter_ns() - began[1]
            rec.add('gc', c, w)
            if rec.cur is not None and 'to_publish' not in rec.cur:
                rec.add('gc_to_publish', c, w)
            began.clear()
    gc.callbacks.append(on_gc)


def node_main(out: str, argv) -> None:
    """Run the instrumented mpc_controller; write the per-tick figures to ``out`` at exit."""
    rec = Recorder()
    if os.environ.get('TICK_CPU_PROFILE') == 'slow':
        rec.slow = []
    elif os.environ.get('TICK_CPU_PROFILE'):
        import cProfile
        rec.profile = cProfile.Profile()
    instrument(rec)
    from cob_mpc_base.ros import common, controller_node as cn
    code = cn.common.run(cn.ControllerNode, cn.NODE_NAME, cn.USAGE, argv)
    Path(out).write_text(json.dumps(rec.ticks))
    if rec.slow:
        import pstats
        slow = sorted(rec.slow, key=lambda x: x[0])[-max(1, len(rec.slow) // 50):]
        stats = pstats.Stats(slow[0][1])
        for _, p in slow[1:]:
            stats.add(p)
        stats.dump_stats(out + '.prof')
    elif rec.profile is not None:
        rec.profile.dump_stats(out + '.prof')
    common.end_process(code)


def summary(ticks, skip: int = 0) -> dict:
    """Return per part {median, p99, mean} [us] of thread CPU and wall time."""
    import numpy as np
    ticks = ticks[skip:]
    out = {'ticks': len(ticks)}
    for part in PARTS:
        for i, kind in enumerate(('cpu', 'wall')):
            x = np.array([t.get(part, [0, 0])[i] for t in ticks], dtype=float) * 1e-3
            out[f'{part}_{kind}'] = {'median_us': float(np.median(x)),
                                     'p99_us': float(np.percentile(x, 99)),
                                     'mean_us': float(x.mean())}
    return out


def run(duration, warmup, controller, tmp, baseline=None, profile=False):
    """Measure; return the figures of this checkout (and of the baseline)."""
    sys.path.insert(0, str(ROOT / 'test'))
    from node_cost import BASELINE_REMAPS, load_average
    from ros_helpers import fault_source, pause, PARAMS_FILE, Proc, RosTest
    from sensor_msgs.msg import JointState
    from cob_mpc_base.tools.compare import machine
    tmp = Path(tmp)
    with RosTest(tmp) as ros:
        jc = ros.record('joint_command', JointState)
        if baseline:                     # the same subscribers for both
            ros.record('baseline/joint_command', JointState)
        ros.plant()
        nodes = {'this': (str(ROOT), ())}
        if baseline:
            nodes['baseline'] = (str(Path(baseline).resolve()), BASELINE_REMAPS)
        procs = {}
        for name, (checkout, remaps) in nodes.items():
            cmd = [sys.executable, str(Path(__file__).resolve()), '--node',
                   str(tmp / f'{name}.json'), '--ros-args', '--params-file',
                   str(PARAMS_FILE), '-p', f'controller:={controller}']
            for r in remaps:
                cmd += ['-r', r]
            env = dict(ros.env, PYTHONPATH=checkout)
            if profile:
                env['TICK_CPU_PROFILE'] = profile
            procs[name] = Proc(f'tick_{name}', cmd, env, tmp / f'tick_{name}.log')
            ros.procs.append(procs[name])
        fault_source(ros, 'twist', '--rate', 50, '--twist', 0.25, 0.0, 0.1, '--sweep', 0.5,
                     name='cmd_vel')
        ros.wait_for_messages(jc, 50, timeout=30.0, what='joint_command')
        la0 = load_average()
        pause(warmup + duration)
        la1 = load_average()
        for name, p in procs.items():
            ros.stop(p)
    skip = int(warmup / 0.02)
    out = {'controller': controller, 'duration_s': duration, 'baseline': baseline,
           'load_average': [la0, la1], 'machine': machine()}
    for name in nodes:
        out[name] = summary(json.loads((tmp / f'{name}.json').read_text()), skip)
        if profile:
            import pstats
            print(f'--- {name}: cProfile of the ticks')
            st = pstats.Stats(str(tmp / f'{name}.json.prof'))
            st.sort_stats('cumulative').print_stats(45)
            st.sort_stats('tottime').print_stats(30)
    return out


def main(argv=None):
    """Command line entry point."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ['--node']:
        node_main(argv[1], [sys.argv[0]] + argv[2:])
        return 0
    ap = argparse.ArgumentParser(description="Thread CPU per part of mpc_controller's tick.")
    ap.add_argument('--duration', type=float, default=60.0)
    ap.add_argument('--warmup', type=float, default=5.0)
    ap.add_argument('--controller', default='mpc_route')
    ap.add_argument('--baseline', default=None, metavar='DIR',
                    help='also run the instrumented node from this checkout (same inputs)')
    ap.add_argument('--profile', action='store_const', const='1', default=None,
                    help='also print a cProfile of the ticks (slows them: figures inflated)')
    ap.add_argument('--profile-slow', dest='profile', action='store_const', const='slow',
                    help='also print a cProfile of the slowest 2 %% of the ticks only')
    ap.add_argument('--json', default=None)
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        f = run(a.duration, a.warmup, a.controller, tmp, a.baseline, a.profile)
    names = ['this'] + (['baseline'] if a.baseline else [])
    head = [f'{n + " cpu med / p99 / mean [us]":>34s}' for n in names]
    print(f'{"part":20s} ' + '  '.join(head))
    for part in PARTS:
        cells = []
        for n in names:
            s = f[n][f'{part}_cpu']
            cells.append(f'{s["median_us"]:10.0f} {s["p99_us"]:10.0f} {s["mean_us"]:10.0f}')
        print(f'{part:20s} ' + '  '.join(f'{c:>34s}' for c in cells))
    for n in names:
        s, w = f[n]['to_publish_cpu'], f[n]['to_publish_wall']
        print(f'{n}: {f[n]["ticks"]} ticks; tick start -> joint_command publish: thread CPU '
              f'median {s["median_us"]:.0f} us, p99 {s["p99_us"]:.0f} us; wall median '
              f'{w["median_us"]:.0f} us, p99 {w["p99_us"]:.0f} us')
    print(f'load average {f["load_average"][0]:.2f} -> {f["load_average"][1]:.2f}')
    if a.json:
        Path(a.json).write_text(json.dumps(f, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
