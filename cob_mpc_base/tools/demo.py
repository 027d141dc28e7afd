"""
The demo: mock_plant, mpc_controller and a scripted cmd_vel sequence over real DDS.

Three processes talk over DDS exactly as on the robot: ``mock_plant`` (the wheel modules),
``mpc_controller`` and a small publisher of a scripted ``cmd_vel`` sequence (this module
started with ``--publish-script``). This process records every topic from raw
subscriptions, shows progress while the base drives, then prints a table of figures and
writes ``OUT/demo.png``, ``OUT/figures.json`` and a rosbag2 ``OUT/bag`` of the run.

    cob_mpc_demo [--out DIR] [--controller mpc|mpc_route|mpc_paper|pf] [--params-file F]
                 [--plant kinematic|mujoco]
"""

import argparse
import json
import os
from pathlib import Path
import random
import shutil
import signal
import subprocess
import sys
import time
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..interface.conventions import (CMD_VEL, GROUND_TRUTH, JOINT_COMMAND, JOINT_STATES, ODOM,
                                     RUN_TOPICS, yaw_from_quaternion)

# The scripted drive: (twist vx, vy, w; seconds held). A tour of what a base does: drive
# straight, curve, the comparison's targets near singular points, rotate on the spot,
# sideways, reverse, stop.
SCRIPT: List[Tuple[Tuple[float, float, float], float]] = [
    ((0.3, 0.0, 0.0), 2.5),
    ((0.25, 0.0, 0.4), 2.0),
    ((0.06, 0.145, 0.855), 2.5),
    ((0.01, -0.226, 0.657), 2.5),
    ((0.074, -0.065, -0.947), 2.5),
    ((0.0, 0.0, 0.6), 2.0),
    ((0.0, 0.25, 0.0), 2.0),
    ((-0.3, 0.0, 0.0), 2.0),
    ((0.0, 0.0, 0.0), 1.5),
]
RATE_HZ = 50.0
TOPICS = RUN_TOPICS
_JOINT_STATE, _ODOMETRY = 'sensor_msgs/msg/JointState', 'nav_msgs/msg/Odometry'
TYPES = {CMD_VEL: 'geometry_msgs/msg/Twist', JOINT_COMMAND: _JOINT_STATE,
         JOINT_STATES: _JOINT_STATE, GROUND_TRUTH: _ODOMETRY, ODOM: _ODOMETRY}
RECORDER_NODE = 'cob_mpc_demo'


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    """Parse the command line."""
    ap = argparse.ArgumentParser(prog='cob_mpc_demo', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--out', default='demo_out', help='output directory (default demo_out)')
    ap.add_argument('--controller', default=None,
                    help="ICM controller (default: the parameter file's, i.e. mpc)")
    ap.add_argument('--params-file', default=None,
                    help="ROS parameter file (default: the package's config/cob3.yaml)")
    ap.add_argument('--plant', choices=('kinematic', 'mujoco'), default='kinematic',
                    help="mock_plant's plant model: kinematic (default) or mujoco (physics)")
    ap.add_argument('--ready-timeout', type=float, default=20.0,
                    help='seconds to wait for the nodes to come up')
    ap.add_argument('--publish-script', action='store_true', help=argparse.SUPPRESS)
    return ap.parse_args(argv)


def _exe(name: str) -> str:
    """Find a console script beside this interpreter, else on PATH."""
    here = Path(sys.executable).parent / name
    if here.exists():
        return str(here)
    found = shutil.which(name)
    if not found:
        raise SystemExit(f'cob_mpc_demo: executable {name} not found (is the package '
                         'installed in this environment?)')
    return found


def publish_script() -> int:
    """Run as the scripted cmd_vel publisher (a separate process)."""
    import rclpy
    from geometry_msgs.msg import Twist
    rclpy.init()
    node = rclpy.create_node('demo_cmd_vel_script')
    pub = node.create_publisher(Twist, CMD_VEL, 10)

    def controller_listens():                # the controller must hear it, not just the recorder
        return any(i.node_name == 'mpc_controller'
                   for i in node.get_subscriptions_info_by_topic(CMD_VEL))
    deadline = time.monotonic() + 10.0
    while not controller_listens() and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    t0 = time.monotonic()
    print(f'START {time.time():.6f}', flush=True)      # wall clock of the first command
    k = 0
    try:
        for twist, dur in SCRIPT:
            for _ in range(int(round(dur * RATE_HZ))):
                wait = t0 + k / RATE_HZ - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                m = Twist()
                m.linear.x, m.linear.y, m.angular.z = (float(v) for v in twist)
                pub.publish(m)
                k += 1
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _start_recording(domain: int):
    """Return (LiveNode, Recorder) of this process recording the package's topics."""
    from .bag_live import LiveNode, Recorder
    live = LiveNode(RECORDER_NODE, domain_id=domain, spin=False)
    return live, Recorder(live.node, TYPES, depth=100)


def _subscribers(node, topic: str) -> int:
    """Count subscribers of a topic other than the recording node."""
    return sum(1 for i in node.get_subscriptions_info_by_topic(topic)
               if i.node_name != RECORDER_NODE)


def _stop(procs: Dict[str, subprocess.Popen]) -> Dict[str, Optional[int]]:
    # the last started first: the controller ends while its feedback still runs (stopping
    # the plant first made it warn "joint_states lost" and hold on stale angles at exit)
    codes = {}
    for name, p in reversed(list(procs.items())):
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        codes[name] = p.returncode
    return codes


def _joint_arrays(msgs, names: Sequence[str]):
    """
    Return stamps and (N, len(names)) positions and velocities in ``names`` order.

    msgs: [(receive time [ns], message)]; a message without a stamp takes its receive time.
    """
    t, pos, vel = [], [], []
    for tr, m in msgs:
        idx = {n: i for i, n in enumerate(m.name)}
        if not all(n in idx for n in names) or len(m.position) != len(m.name) \
                or len(m.velocity) != len(m.name):
            continue
        stamp = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
        t.append(stamp if stamp > 0 else 1e-9 * tr)
        pos.append([m.position[idx[n]] for n in names])
        vel.append([m.velocity[idx[n]] for n in names])
    k = len(names)
    return (np.array(t), np.array(pos).reshape(-1, k), np.array(vel).reshape(-1, k))


def _odom_arrays(msgs):
    t, pose, tw = [], [], []
    for tr, m in msgs:
        q, p, v = m.pose.pose.orientation, m.pose.pose.position, m.twist.twist
        yaw = yaw_from_quaternion(q.x, q.y, q.z, q.w)
        stamp = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
        t.append(stamp if stamp > 0 else 1e-9 * tr)
        pose.append((p.x, p.y, yaw))
        tw.append((v.linear.x, v.linear.y, v.angular.z))
    return np.array(t), np.array(pose).reshape(-1, 3), np.array(tw).reshape(-1, 3)


def analyse(cfg, rec, out: Path):
    """Turn the recording (a ``bag_live.Recorder``) into a RunLog, figures and a picture."""
    from cob_mpc_base.evaluation import metrics
    from cob_mpc_base.sim.runlog import runlog_from_topics
    g = cfg.geometry
    # The commands as the script sent them (its own clock, written to its log): receive
    # times in this process lag behind when its executor is busy, header stamps do not.
    start = None
    for line in (out / 'logs' / 'cmd_vel_script.log').read_text().splitlines():
        if line.startswith('START '):
            start = float(line.split()[1])
    if start is None:
        raise SystemExit('cob_mpc_demo: the cmd_vel script did not start')
    t_origin = start - 0.5                        # time 0: half a second before the script
    cmds, t = [], 0.5
    for twist, dur in SCRIPT:
        for _ in range(int(round(dur * RATE_HZ))):
            cmds.append((t, tuple(float(v) for v in twist)))
            t += 1.0 / RATE_HZ
    jt, jp, jv = _joint_arrays(rec.decode(JOINT_COMMAND), g.joint_names)
    st, sp, sv = _joint_arrays(rec.decode(JOINT_STATES), g.joint_names)
    gt, gpose, gtw = _odom_arrays(rec.decode(GROUND_TRUTH))
    n = g.n
    log = runlog_from_topics(cfg, cmds, jt - t_origin, jp[:, :n], jv[:, :n], jv[:, n:],
                             st - t_origin, sp[:, :n], sv[:, :n], sp[:, n:], sv[:, n:],
                             gt - t_origin, gpose, gtw)
    switches, targets, last = [], [], None
    for t, tw in cmds:
        if tw != last:
            switches.append(t)
            targets.append(tw)
            last = tw
    keep = [i for i, tw in enumerate(targets) if any(abs(v) > 1e-9 for v in tw)]
    fig = metrics.figures(log, [switches[i] for i in keep], [targets[i] for i in keep])
    fig['joint_command_rate_hz'] = round((len(jt) - 1) / (jt[-1] - jt[0]), 2) \
        if len(jt) > 1 else 0.0
    fig['messages'] = {t: rec.count(t) for t in TOPICS}
    fig.update(stall_figures(log))
    try:
        from cob_mpc_base.evaluation import plots
        plots.plot_run(log, str(out / 'demo.png'), 'cob_mpc_demo: mock_plant + '
                       f'mpc_controller ({cfg.controller}) over DDS')
    except ImportError as e:                      # plots need matplotlib
        print(f'(no picture: {e})')
    return fig


STALL_FACTOR = 3.0        # a gap of this many periods in a process's stamps: a stall
STALL_SETTLE = 0.25       # [s] after a stall, the plant's samples are not steady yet


def _stall_ends(t):
    """Return the times at which a gap of more than ``STALL_FACTOR`` periods in ``t`` ends."""
    import numpy as np
    t = np.asarray(t, float)
    if len(t) < 3:
        return t[:0]
    gap = np.diff(t)
    return t[1:][gap > STALL_FACTOR * np.median(gap)]


def stall_figures(log) -> dict:
    """
    Return how often the machine held a process up, and the fighting outside those moments.

    A plant process the machine does not run for a while steps every period it missed at
    once when it runs again, on the setpoints that are there then; a controller held up
    leaves the drivers on their last setpoint meanwhile, and its next one stands for the
    time that passed. The wheels then show a residual for a moment that is the machine's,
    not the controller's. ``machine_stalls`` counts the gaps of more than ``STALL_FACTOR``
    periods in the stamps of the plant's samples and of the setpoints;
    ``fighting_max_outside_stalls`` is the fighting figure without the plant's samples up
    to ``STALL_SETTLE`` s after each.
    """
    import numpy as np
    from cob_mpc_base.evaluation import metrics
    t = np.asarray(log.plant_t, float)
    fight = metrics.fighting(log)
    ends = np.r_[_stall_ends(t), _stall_ends(log.t)]
    steady = np.ones(len(t), bool)
    for e in ends:
        steady &= ~((t >= e) & (t <= e + STALL_SETTLE))
    return {'machine_stalls': int(len(ends)),
            'fighting_max_outside_stalls': round(float(fight[steady].max(initial=0.0)), 6)}


def write_bag(rec, path: Path) -> None:
    """Write the raw recording as a rosbag2 (sqlite3), receive times as timestamps."""
    if path.exists():
        shutil.rmtree(path)
    rec.write(path, 'sqlite3')


def print_table(fig: dict) -> None:
    """Print the figures as a two-column table."""
    rows = [('targets reached after [s]', fig['time_to_targets']),
            ('max steer rate [rad/s]', fig['max_steer_rate']),
            ('p99 steer rate [rad/s]', fig['p99_steer_rate']),
            ('max drive rate [rad/s]', fig['max_drive_rate']),
            ('ICM reversals', fig['reversals']),
            ('closest approach to a singularity (r)', fig['min_clearance']),
            ('actuator fighting max / rms [m/s]',
             f"{fig['fighting_max']:.4f} / {fig['fighting_rms']:.4f}"),
            ('  max outside stalls of the machine [m/s]',
             f"{fig['fighting_max_outside_stalls']:.4f} ({fig['machine_stalls']} stalls)"),
            ('limit violations', fig['limit_violations']),
            ('non-finite setpoints', fig['nonfinite']),
            ('twist tracking rms [m/s]', fig['tracking_rms']),
            ('joint_command rate [Hz]', fig['joint_command_rate_hz'])]
    w = max(len(r[0]) for r in rows)
    print('\n' + '-' * (w + 30))
    for k, v in rows:
        print(f'{k.ljust(w)}  {v}')
    print('-' * (w + 30))


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the demo."""
    args = parse_args(argv)
    if args.publish_script:
        return publish_script()
    from cob_mpc_base.config import default_config_path, load_config
    params = args.params_file or default_config_path()
    overrides = {'controller': args.controller} if args.controller else {}
    cfg = load_config(params, overrides=overrides)
    out = Path(args.out)
    (out / 'logs').mkdir(parents=True, exist_ok=True)
    domain = random.SystemRandom().randint(1, 100)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1')
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE=env['ROS_AUTOMATIC_DISCOVERY_RANGE'])
    procs: Dict[str, subprocess.Popen] = {}
    total = sum(d for _, d in SCRIPT)

    def spawn(name, cmd):
        log = open(out / 'logs' / f'{name}.log', 'w')
        procs[name] = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                       stdin=subprocess.DEVNULL, env=env,
                                       start_new_session=True)
    print(f'[demo] ROS_DOMAIN_ID={domain}; parameters {params}; controller {cfg.controller}')
    ros = ['--ros-args', '--params-file', params]
    spawn('mock_plant', [_exe('mock_plant')] + ros + ['-p', f'plant_model:={args.plant}'])
    spawn('mpc_controller',
          [_exe('mpc_controller')] + ros + ['-p', f'controller:={cfg.controller}'])
    live, rec = _start_recording(domain)
    try:
        deadline = time.monotonic() + args.ready_timeout
        while not (_subscribers(live.node, CMD_VEL) and rec.count(JOINT_COMMAND) > 10
                   and rec.count(JOINT_STATES) > 10):
            dead = [n for n, p in procs.items() if p.poll() is not None]
            if dead or time.monotonic() > deadline:
                why = f'{dead} exited' if dead else 'topics did not appear in time'
                print(f'[demo] ERROR: the nodes did not come up ({why}); logs in {out}/logs')
                return 1
            live.spin_for(0.05)
        print('[demo] nodes up; driving the script '
              f'({len(SCRIPT)} commands, {total:.0f} s)')
        t_origin = time.time()
        spawn('cmd_vel_script', [sys.executable, '-m', 'cob_mpc_base.tools.demo',
                                 '--publish-script'])
        next_report = time.monotonic() + 1.0
        while procs['cmd_vel_script'].poll() is None:
            live.spin_for(0.05)
            if time.monotonic() >= next_report:
                next_report += 1.0
                _progress(rec, t_origin, total)
        live.spin_for(1.5)                            # the base comes to rest
    finally:
        codes = _stop(procs)
        live.spin_for(0.1)
    fig = analyse(cfg, rec, out)
    fig['exit_codes'] = codes
    write_bag(rec, out / 'bag')
    rec.stop()
    live.close()
    print_table(fig)
    (out / 'figures.json').write_text(json.dumps(fig, indent=1))
    print(f'[demo] wrote {out}/demo.png, {out}/figures.json, {out}/bag (rosbag2); '
          f'node logs in {out}/logs')
    return 0 if fig['nonfinite'] == 0 else 1


def _progress(rec, t_origin: float, total: float) -> None:
    last = {t: rec.decode(t, last=1) for t in (CMD_VEL, GROUND_TRUTH, JOINT_COMMAND)}
    if not all(last.values()):
        return
    cmd, gt, jc = (last[t][0][1] for t in (CMD_VEL, GROUND_TRUTH, JOINT_COMMAND))
    t = time.time() - t_origin
    v = gt.twist.twist
    sr = max((abs(x) for x in jc.velocity[:len(jc.velocity) // 2]), default=0.0)
    bar = '#' * int(20 * min(1.0, t / total))
    print(f'[demo] {bar:<20} {t:5.1f}/{total:.0f} s  cmd ({cmd.linear.x:+.2f} '
          f'{cmd.linear.y:+.2f} {cmd.angular.z:+.2f})  base ({v.linear.x:+.2f} '
          f'{v.linear.y:+.2f} {v.angular.z:+.2f})  steer rate {sr:4.1f} rad/s', flush=True)


if __name__ == '__main__':
    sys.exit(main())
