#!/usr/bin/env python3
"""
The controller held up by the machine (SIGSTOP) while the base turns and the wheels steer.

mock_plant and mpc_controller over DDS, a 50 Hz cmd_vel whose direction of travel turns
while the base rotates (the wheels steer at different rates); the controller is stopped
for each of ``--holds`` seconds in turn, 1.5 s apart. Per hold-up, from the stamps of
joint_command and of the plant's joint_states: the gap in joint_command, how far the first
target after it is from the measured wheels (the newest joint_states stamped before it),
the fighting (rigid-fit residual of the measured wheel velocities) when the controller
went on and at most afterwards, how long after the first command it stays above 5 mm/s,
and the fighting of the commands themselves after the hold-up. ``--plot FILE`` draws the
targets, rates and fighting around one hold-up (``--plot-hold``, its index).

    python bench/controller_stall.py [--holds 0.35,0.45,0.6,1.0] [--controller mpc_route]
                                     [--json FILE] [--plot FILE] [--plot-hold 1]
"""

import argparse
import json
import math
import os
from pathlib import Path
import signal
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'test'))

from cob_mpc_base.config import default_config  # noqa: E402
from cob_mpc_base.model.kinematics import forward  # noqa: E402
from cob_mpc_base.tools.compare import machine  # noqa: E402
from geometry_msgs.msg import Twist  # noqa: E402
import numpy as np  # noqa: E402
from ros_helpers import joint_arrays, pause, RosTest, twist  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

SPEED, TURN, SPIN = 0.25, 0.8, 0.4      # m/s, rad/s the direction turns, rad/s of the base
FIGHT = 0.005                           # m/s: "fighting" above this


def fighting(pos, vel) -> np.ndarray:
    """Return the rigid-fit residual [m/s] of each row of joint positions and rates."""
    g = default_config().geometry
    return np.array([forward(g, p[:4], v[:4], v[4:])[1] for p, v in zip(pos, vel)])


def run(holds, controller, workdir):
    """Run the hold-ups; return (joint_command arrays, joint_states arrays, controller log)."""
    os.environ.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE',
                          str(ROOT / 'test' / 'fastdds_discovery.xml'))
    with RosTest(workdir) as ros:
        jc = ros.record('joint_command', JointState)
        ros.plant()
        ctrl = ros.controller(controller=controller)
        pub = ros.publisher('cmd_vel', Twist)
        ros.wait_for_subscriber(pub)
        ros.wait_for_messages(jc, 5, what='joint_command')
        k = [0]

        def sweep():
            k[0] += 1
            a = TURN * k[0] / 50.0
            return twist(SPEED * math.cos(a), SPEED * math.sin(a), SPIN)
        ros.stream(pub, sweep, 2.0)
        for hold in holds:
            st = {'t0': time.monotonic()}

            def tick():
                now = time.monotonic()
                if 'stop' not in st and now - st['t0'] > 0.3:
                    os.kill(ctrl.pid, signal.SIGSTOP)
                    st['stop'] = time.monotonic()
                elif 'stop' in st and 'cont' not in st and now - st['stop'] >= hold:
                    os.kill(ctrl.pid, signal.SIGCONT)
                    st['cont'] = time.monotonic()
            try:
                ros.stream(pub, sweep, 0.3 + hold + 1.2, on_tick=tick)
            finally:
                if 'stop' in st and 'cont' not in st:
                    os.kill(ctrl.pid, signal.SIGCONT)
        pause(0.3)
        return (joint_arrays([m for _, m in list(jc)]),
                joint_arrays([m for _, m in list(ros.measured)]), ctrl.output())


def hold_ups(t, n_holds) -> np.ndarray:
    """Return the indices of the last command before each hold-up (the largest gaps)."""
    return np.sort(np.argsort(np.diff(t))[-n_holds:])


def figures(cmd, meas, n_holds):
    """Return one dict of figures per hold-up (the ``n_holds`` largest joint_command gaps)."""
    t, p, v = cmd
    mt, mp, mv = meas
    fight_js, fight_cmd = fighting(mp, mv), fighting(p, v)
    out = []
    for k in hold_ups(t, n_holds):
        first = k + 1
        i = np.flatnonzero(mt <= t[first])[-1]
        after = (mt > t[first]) & (mt < t[first] + 0.5)
        above = mt[after][fight_js[after] > FIGHT]
        out.append({
            'gap_s': round(float(t[first] - t[k]), 4),
            'first_target_from_wheels_rad': round(float(np.abs(p[first, :4] - mp[i, :4]).max()),
                                                  4),
            'fighting_at_restart_mm_s': round(1e3 * float(fight_js[i]), 1),
            'fighting_max_after_mm_s': round(1e3 * float(fight_js[after].max()), 1),
            'fighting_above_5_mm_s_until_s': round(float(above.max() - t[first]), 3)
            if len(above) else 0.0,
            'command_fighting_max_after_mm_s': round(
                1e3 * float(fight_cmd[first:first + 10].max()), 1)})
    return out


def plot(cmd, meas, n_holds, which, path):
    """Draw targets (dots) and measured angles (lines), rates and fighting around a hold-up."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    t, p, v = cmd
    mt, mp, mv = meas
    k = hold_ups(t, n_holds)[which]
    t0 = t[k]
    sel, ms = (t > t0 - 0.3) & (t < t[k + 1] + 0.5), (mt > t0 - 0.3) & (mt < t[k + 1] + 0.5)
    fig, ax = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    for w in range(4):
        c = f'C{w}'
        ax[0].plot(t[sel] - t0, p[sel, w], 'o', ms=3, color=c)
        ax[0].plot(mt[ms] - t0, mp[ms, w], '-', color=c, lw=1)
        ax[1].plot(t[sel] - t0, v[sel, w], 'o', ms=3, color=c)
        ax[1].plot(mt[ms] - t0, mv[ms, w], '-', color=c, lw=1)
    ax[2].plot(mt[ms] - t0, 1e3 * fighting(mp[ms], mv[ms]), '-', label='measured wheels')
    ax[2].plot(t[sel] - t0, 1e3 * fighting(p[sel], v[sel]), 'o', ms=3, label='joint_command')
    for a in ax:
        a.axvspan(0.0, t[k + 1] - t0, color='0.9')
    ax[0].set_title(f'controller held up: joint_command gap {t[k + 1] - t0:.2f} s')
    ax[0].set_ylabel('steer [rad] (dots: targets)')
    ax[1].set_ylabel('steer rate [rad/s]')
    ax[2].set_ylabel('fighting [mm/s]')
    ax[2].set_xlabel('time after the last setpoint before the hold-up [s]')
    ax[2].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=80)


def main(argv=None) -> int:
    """Run the hold-ups and print (and optionally write) the figures."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--holds', default='0.35,0.45,0.6,1.0',
                    help='hold-ups of the controller [s], comma separated')
    ap.add_argument('--controller', default='mpc_route')
    ap.add_argument('--json', help='write the figures here')
    ap.add_argument('--plot', help='draw one hold-up into this PNG')
    ap.add_argument('--plot-hold', type=int, default=1, help='which hold-up (0 = the first)')
    a = ap.parse_args(argv)
    holds = [float(x) for x in a.holds.split(',') if x.strip()]
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        cmd, meas, log = run(holds, a.controller, Path(tmp))
    rows = figures(cmd, meas, len(holds))
    print(f'controller {a.controller}, load average {load0:.2f} -> {os.getloadavg()[0]:.2f}')
    keys = list(rows[0]) if rows else []
    print(' | '.join(['hold [s]'] + keys))
    for hold, r in zip(holds, rows):
        print(' | '.join([f'{hold:.2f}'] + [str(r[key]) for key in keys]))
    print(f"restarts logged: {log.count('restarted from the measured wheel state')}")
    if a.plot and rows:
        plot(cmd, meas, len(rows), min(a.plot_hold, len(rows) - 1), a.plot)
    if a.json:
        Path(a.json).write_text(json.dumps({'holds': holds, 'figures': rows,
                                            'controller': a.controller,
                                            'machine': machine()}, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
