#!/usr/bin/env python3
"""
Generate the regression bags of test/data/bags from scripted scenarios (and trim the real one).

    .venv/bin/python test/data/make_bags.py [--out test/data/bags] [--realbag PATH]

Each scenario is a list of command events (t [s], (vx, vy, w)) at a fixed publish rate; a
``None`` segment is silence (nobody publishes, so the controller's cmd_vel timeout acts).
The formats are mixed on purpose so every reader path is exercised: rosbag2 sqlite3 and mcap,
Twist and TwistStamped, and one ROS 1 bag. The real recording (neato_person_follower, see
README.md here) is trimmed to its /cmd_vel, bytes and receive times unchanged.
"""

import argparse
import math
from pathlib import Path
import shutil
import sys

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))

from cob_mpc_base.interface import bags  # noqa: E402

START_S = 1_700_000_000          # receive time of the first command of every scripted bag
REALBAG = HERE.parents[2] / 'shared' / 'realbags' / 'neato_person_follower'


def held(segments, rate):
    """Events for [(twist or None, seconds)], each twist published at ``rate`` Hz."""
    events, t = [], 0.0
    for twist, dur in segments:
        n = int(round(dur * rate))
        if twist is not None:
            events += [(round(t + k / rate, 6), tuple(float(v) for v in twist))
                       for k in range(n)]
        t += n / rate
    return events


def icm_lap(radius, w, seconds, rate, turns=1.0):
    """
    Events that move the commanded ICM once around a circle about the base origin.

    The four steering axes lie on the circle of radius d_max = 0.299 m, so a lap at a radius
    just outside it passes every wheel's singular point (ICM on its steering axis). The twist
    for rotation ``w`` about an ICM c is (w * c_y, -w * c_x, w).
    """
    n = int(round(seconds * rate))
    out = []
    for k in range(n):
        a = 2 * math.pi * turns * k / n + 0.25 * math.pi
        cx, cy = radius * math.cos(a), radius * math.sin(a)
        out.append((round(k / rate, 6), (w * cy, -w * cx, w)))
    return out


def shifted(events, dt):
    """Return the events shifted by ``dt`` seconds."""
    return [(round(t + dt, 6), v) for t, v in events]


def scenarios():
    """Return {name: (storage, stamped, events)} of the scripted regression bags."""
    rate = 20.0
    straight = held([((0.0, 0.0, 0.0), 0.5), ((0.4, 0.0, 0.0), 3.0),
                     ((0.0, 0.0, 0.0), 1.0)], rate)
    rotate = held([((0.0, 0.0, 0.0), 0.5), ((0.0, 0.0, 0.8), 3.0),
                   ((0.0, 0.0, -0.8), 3.0), ((0.0, 0.0, 0.0), 1.0)], rate)
    lap1 = icm_lap(0.31, 0.5, 6.0, rate)
    lap2 = shifted(icm_lap(0.31, -0.5, 6.0, rate), 6.0)
    singular = held([((0.0, 0.0, 0.0), 0.5)], rate) + shifted(lap1 + lap2, 0.5) + \
        shifted(held([((0.0, 0.0, 0.0), 1.0)], rate), 12.5)
    stop_go = held([((0.3, 0.0, 0.0), 2.5), ((0.0, 0.0, 0.0), 1.0), ((0.0, 0.3, 0.0), 2.5),
                    (None, 1.0), ((0.2, 0.2, 0.3), 2.5), (None, 0.5),
                    ((0.0, 0.0, 0.0), 0.5)], 10.0)
    reverse = held([((0.4, 0.0, 0.0), 2.5), ((-0.4, 0.0, 0.0), 2.5), ((0.0, 0.3, 0.0), 2.5),
                    ((0.0, -0.3, 0.0), 2.5), ((0.3, 0.0, 0.4), 2.5), ((-0.3, 0.0, -0.4), 2.5),
                    ((0.0, 0.0, 0.0), 1.0)], rate)
    return {
        'straight': ('sqlite3', False, straight),
        'rotate': ('mcap', True, rotate),
        'singular': ('mcap', False, singular),
        'stop_and_go': ('sqlite3', True, stop_go),
        'reverse': ('mcap', False, reverse),
        'straight_ros1.bag': ('ros1', False, straight),
    }


def write_all(out: Path, realbag: Path = REALBAG) -> None:
    """(Re)write every regression bag into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    for name, (storage, stamped, events) in scenarios().items():
        path = out / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()
        stamped_events = [(START_S * 10**9 + int(round(t * 1e9)), v) for t, v in events]
        bags.write_velocity_bag(path, stamped_events, storage, '/cmd_vel', stamped)
        print(f'{path}: {len(events)} messages, {storage}, '
              f'{"TwistStamped" if stamped else "Twist"}')
    dst = out / 'neato_person_follower'
    if realbag.exists():
        if dst.exists():
            shutil.rmtree(dst)
        counts = bags.copy_topics(realbag, dst, ['/cmd_vel'], 'sqlite3')
        print(f'{dst}: trimmed copy of {realbag}: {counts}')
    else:
        print(f'{realbag} not found: kept {dst} as it is')


def main(argv=None) -> int:
    """Command line entry."""
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--out', default=str(HERE / 'bags'), help='output directory')
    p.add_argument('--realbag', default=str(REALBAG), help='the real recording to trim')
    a = p.parse_args(argv)
    write_all(Path(a.out), Path(a.realbag))
    return 0


if __name__ == '__main__':
    sys.exit(main())
