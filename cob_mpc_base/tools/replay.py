"""
Offline replay of a bag's velocity command through the controller and the plant model.

    cob_mpc_replay BAG [--topic T] [--controller mpc|pf|...] [--out DIR]
                   [--storage mcap|sqlite3] [--params-file YAML] [--tail S] [--quiet]
                   [--plant kinematic|mujoco]

The bag's Twist or TwistStamped messages are fed with their receive timing (relative to the
first one, each held until the next, with the node's cmd_vel timeout) into the core
controller at 50 Hz and the plant model at 100 Hz (``sim.simulate``): no DDS, deterministic,
faster than real time. ``DIR`` receives ``bag/`` (a rosbag2 with ``cmd_vel``,
``joint_command``, ``joint_states``, ``ground_truth/odom``, Jazzy types, stamped from the
first command's receive time), ``metrics.json`` and ``replay.png``.

A bag that cannot be used gives one error line on stderr and exit code 1.
"""

import argparse
import json
import os
from pathlib import Path
import sys
import time
from typing import Any, Callable, Dict, Optional

from ..config import Config, CONTROLLERS, default_config, default_config_path, load_config
from ..interface import bags
from ..model.mujoco.plant import PLANT_MODELS

PROG = 'cob_mpc_replay'
PNG_NAME = 'replay.png'
PHYSICS_PNG_NAME = 'replay_physics.png'
BAG_NAME = 'bag'
METRICS_NAME = 'metrics.json'
TAIL_S = 2.0                # simulated after the last command: timeout, then the stop


class ReplayError(Exception):
    """A replay cannot run; the message is one line."""


def load_cfg(params_file: Optional[str] = None) -> Config:
    """Return the controller's config: a parameter file, else config/cob3.yaml, else defaults."""
    try:
        if params_file:
            return load_config(params_file)
        try:
            default_config_path()
        except FileNotFoundError:
            return default_config()
        return load_config()
    except FileNotFoundError as e:
        raise ReplayError(f'parameter file: {e}') from None
    except Exception as e:       # ParamError, YAML errors
        raise ReplayError(f'parameter file {params_file or "config/cob3.yaml"}: '
                          f'{bags._one_line(e)}') from None


class Progress:
    """Print a line to a stream about every ``step`` fraction of the simulated time."""

    def __init__(self, label: str, stream=None, step: float = 0.1, min_duration: float = 10.0):
        self.label, self.stream, self.step = label, stream or sys.stderr, step
        self.min_duration = min_duration
        self.next = step
        self.t0 = time.perf_counter()

    def __call__(self, t: float, duration: float) -> None:
        """Report ``t`` of ``duration`` simulated seconds when a new step is reached."""
        frac = t / duration if duration > 0 else 1.0
        if duration < self.min_duration or frac + 1e-9 < self.next:
            return
        while self.next <= frac + 1e-9:
            self.next += self.step
        wall = time.perf_counter() - self.t0
        print(f'{self.label}: {100 * frac:3.0f} %  ({t:.1f} of {duration:.1f} s simulated, '
              f'{wall:.1f} s wall)', file=self.stream, flush=True)


def plot(log, path: str, title: str) -> None:
    """Draw the replay picture (``plots.plot_run``)."""
    from ..evaluation.plots import plot_run
    plot_run(log, path, title)


def replay(bag_path, out: Optional[str] = None, topic: Optional[str] = None,
           controller: Optional[str] = None, storage: str = 'mcap',
           cfg: Optional[Config] = None, tail: float = TAIL_S, png: bool = True,
           progress: Optional[Callable[[float, float], None]] = None,
           plant: str = 'kinematic') -> Dict[str, Any]:
    """
    Replay a bag; return {'metrics', 'log', 'velocity', 'out'} (out None: nothing written).

    ``plant`` is the plant model, ``kinematic`` or ``mujoco`` (the physics plant: the
    metrics then include the floor figures and ``replay_physics.png`` is drawn).

    Raises bags.BagError or ReplayError with one-line messages.
    """
    from ..evaluation import metrics as M
    from ..sim.closed_loop import simulate
    wall: Dict[str, float] = {}
    t0 = time.perf_counter()
    vb = bags.read_velocity(bag_path, topic)
    wall['read'] = time.perf_counter() - t0
    cfg = cfg or load_cfg()
    controller = controller or cfg.controller
    if controller not in CONTROLLERS:
        raise ReplayError(f'unknown controller {controller!r}: use one of '
                          + ', '.join(CONTROLLERS))
    if storage not in bags.STORAGES:
        raise ReplayError(f'unknown storage {storage!r}: use mcap or sqlite3')
    if plant not in PLANT_MODELS:
        raise ReplayError(f'unknown plant {plant!r}: use ' + ' or '.join(PLANT_MODELS))
    if plant == 'mujoco':
        from ..model.mujoco import MujocoUnavailable, require_mujoco
        try:
            require_mujoco()
        except MujocoUnavailable as e:
            raise ReplayError(f'--plant mujoco: {e}') from None
    out_dir = None
    if out is not None:
        out_dir = Path(out)
        if out_dir.exists() and not out_dir.is_dir():
            raise ReplayError(f'--out {out_dir} exists and is not a directory')
        if (out_dir / BAG_NAME).exists() and not (out_dir / BAG_NAME / 'metadata.yaml').exists():
            raise ReplayError(f'{out_dir / BAG_NAME} exists and is not a bag; not overwriting')
        out_dir.mkdir(parents=True, exist_ok=True)
    duration = vb.duration + max(0.0, float(tail))
    try:
        # start-up (e.g. the route planner's table, built once per process) is timed apart:
        # the realtime factor is that of the control loop
        t_s = time.perf_counter()
        from ..pipeline.factory import check_controller
        check_controller(cfg, controller)
        wall['startup'] = time.perf_counter() - t_s
        t1, c1 = time.perf_counter(), time.process_time()
        log = simulate(cfg, vb.events, duration=duration, controller=controller,
                       progress=progress, plant_model=plant)
    except ImportError as e:
        raise ReplayError(f'controller {controller!r} is not available: {e}') from None
    wall['simulate'] = time.perf_counter() - t1
    cpu_sim = time.process_time() - c1
    fig = M.figures(log)
    from ..evaluation.physics import physical_figures
    fig.update(physical_figures(log))
    sim_s = float(fig['duration_s'])
    result: Dict[str, Any] = dict(fig)
    result.update({
        'realtime_factor': round(sim_s / max(wall['simulate'], 1e-9), 2),
        # the same on CPU time: what the machine can do when other processes load it
        'realtime_factor_cpu': round(sim_s / max(cpu_sim, 1e-9), 2),
        'duration_s': sim_s,
        'bag_duration_s': round(vb.duration, 6),
        'messages_in': int(len(vb.stamps_ns)),
        'topic': vb.topic,
        'msgtype': vb.msgtype,
        'controller': controller,
        'plant': plant,
        'bag': str(bag_path),
        'start_ns': vb.start_ns,
        'limited_ticks': int(log.limited.sum()),
        'ticks': int(len(log.t)),
    })
    if out_dir is not None:
        t2 = time.perf_counter()
        cmd_events = [(int(s), tuple(v)) for s, v in zip(vb.stamps_ns, vb.twists)]
        counts = bags.write_run(log, out_dir / BAG_NAME, vb.start_ns, storage, cmd_events)
        wall['write'] = time.perf_counter() - t2
        result['output_counts'] = counts
        result['storage'] = storage
        if png:
            t3 = time.perf_counter()
            plot(log, str(out_dir / PNG_NAME),
                 f'{Path(str(bag_path)).name} {vb.topic} - {controller}')
            if log.physics is not None:
                from ..evaluation.physics import plot_physics
                plot_physics({controller: log}, str(out_dir / PHYSICS_PNG_NAME),
                             f'{Path(str(bag_path)).name} {vb.topic} - {controller} on the '
                             'MuJoCo plant')
            wall['plot'] = time.perf_counter() - t3
    wall['total'] = time.perf_counter() - t0
    result['realtime_factor_total'] = round(sim_s / max(wall['total'], 1e-9), 2)
    result['wall_s'] = {k: round(v, 4) for k, v in wall.items()}
    if out_dir is not None:
        (out_dir / METRICS_NAME).write_text(json.dumps(result, indent=2, sort_keys=True) + '\n')
    return {'metrics': result, 'log': log, 'velocity': vb, 'out': out_dir}


def build_parser() -> argparse.ArgumentParser:
    """Return the command line parser."""
    p = argparse.ArgumentParser(
        prog=PROG,
        description='Replay the velocity command of a bag (rosbag2 sqlite3/mcap or ROS 1) '
                    'through the controller and the plant model, offline and deterministic; '
                    'write a rosbag2 of the setpoints and motion, metrics.json and a PNG.')
    p.add_argument('bag', help='rosbag2 directory, .mcap or .db3 file, or ROS 1 .bag')
    p.add_argument('--topic', help='velocity topic (needed when the bag has several)')
    p.add_argument('--controller', choices=CONTROLLERS,
                   help="ICM controller (default: the parameter file's, mpc_route)")
    p.add_argument('--out', help='output directory (default: ./<bag name>_replay)')
    p.add_argument('--storage', choices=bags.STORAGES, default='mcap',
                   help='storage of the output bag (default mcap)')
    p.add_argument('--params-file', help='ROS parameter YAML (default config/cob3.yaml)')
    p.add_argument('--plant', choices=PLANT_MODELS, default='kinematic',
                   help='plant model: kinematic (default) or mujoco (physics; adds slip, '
                        'internal force, slip energy and odometry drift to metrics.json)')
    p.add_argument('--tail', type=float, default=TAIL_S,
                   help=f'seconds simulated after the last command (default {TAIL_S:g})')
    p.add_argument('--no-plot', action='store_true', help='do not write the PNG')
    p.add_argument('--quiet', action='store_true', help='no progress lines')
    return p


def main(argv=None) -> int:
    """Run the command line tool; return the exit code (0 ok, 1 bad input, 2 usage)."""
    args = build_parser().parse_args(argv)
    bag_path = Path(args.bag)
    out = args.out or f'{bag_path.name.rstrip("/") or "bag"}_replay'
    try:
        cfg = load_cfg(args.params_file)
        prog = None if args.quiet else Progress(PROG)
        res = replay(bag_path, out, args.topic, args.controller, args.storage, cfg,
                     args.tail, not args.no_plot, prog, args.plant)
    except (bags.BagError, ReplayError) as e:
        print(f'{PROG}: error: {e}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f'{PROG}: interrupted', file=sys.stderr)
        return 130
    except Exception as e:           # a bug, not a bad bag: still one line (traceback on demand)
        if os.environ.get('COB_MPC_DEBUG'):
            raise
        print(f'{PROG}: internal error: {type(e).__name__}: {bags._one_line(e)} '
              '(set COB_MPC_DEBUG=1 for the traceback)', file=sys.stderr)
        return 3
    m = res['metrics']
    if not args.quiet:
        print(f'{PROG}: {m["messages_in"]} commands on {m["topic"]} over {m["bag_duration_s"]:.1f}'
              f' s, {m["controller"]}: realtime_factor {m["realtime_factor"]:.0f}, '
              f'limit_violations {m["limit_violations"]}, nonfinite {m["nonfinite"]}, '
              f'tracking_rms {m["tracking_rms"]:.4f}, max_steer_rate '
              f'{m["max_steer_rate"]:.2f} rad/s -> {res["out"]}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
