"""
Deterministic closed loop without DDS: BaseController at 50 Hz driving the Plant at 100 Hz.

Commands are events (t, twist), as in a bag: each holds until the next one, and a command
older than ``cmd_vel_timeout`` is no command (the controller stops the base), exactly as
the ROS node treats ``cmd_vel``. Used by the comparison, the bag replay and the tests.
"""

from array import array
import functools
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from .runlog import Command, command_at, RunLog, split_columns
from ..config import Config
from ..model.plants import make_plant
from ..pipeline.factory import make_pipeline


def hold_schedule(targets: Sequence[Tuple[Sequence[float], float]], rate: float = 50.0
                  ) -> List[Command]:
    """Command events for targets held in turn: [(twist, seconds), ...] at ``rate`` Hz."""
    events, t = [], 0.0
    for twist, dur in targets:
        n = int(round(dur * rate))
        events += [(t + k / rate, tuple(float(v) for v in twist)) for k in range(n)]
        t += n / rate
    return events


def _sample_into(plant, buf: array) -> None:
    """Append a plant's ``sample`` to ``buf``, flattened (for plants without sample_into)."""
    t, st, sr, dpos, dr, pose, twist, res = plant.sample()
    buf.fromlist([t, *st, *sr, *dpos, *dr, *pose, *twist, res])


def simulate(cfg: Config, events: Sequence[Command], duration: Optional[float] = None,
             controller: Optional[str] = None, plant_steer: Optional[Sequence[float]] = None,
             progress: Optional[Callable[[float, float], None]] = None,
             plant_kwargs: Optional[Dict] = None, plant_model: str = 'kinematic') -> RunLog:
    """
    Run the closed loop over ``events`` and return the log.

    ``duration`` defaults to the last event plus one second (so the base comes to rest);
    ``controller`` overrides cfg.controller; ``progress(t, duration)`` is called about
    once per simulated second. ``plant_model`` is ``kinematic`` (the default) or
    ``mujoco`` (the physics plant; the log then carries its floor figures in ``physics``);
    ``plant_kwargs`` go to the plant's constructor.
    """
    if controller is not None and controller != cfg.controller:
        cfg = cfg.replace(controller=controller)
    events = sorted(((float(t), tuple(float(v) for v in tw)) for t, tw in events),
                    key=lambda e: e[0])
    if duration is None:
        duration = (events[-1][0] if events else 0.0) + 1.0
    g, dt = cfg.geometry, cfg.period
    plant = make_plant(plant_model, g, cfg.limits, dt=dt / 2, steer=plant_steer,
                       **(plant_kwargs or {}))
    bc = make_pipeline(cfg, plant.state().steer)
    icm = getattr(bc, 'icm', None)      # per_wheel has no ICM controller
    record = getattr(icm, 'record_solves', None)
    if record is not None:
        record()                        # for the convergence figure (metrics.convergence)
    k_total = int(round(duration / dt))
    times = np.arange(k_total) * dt
    cmds = command_at(events, times, cfg.cmd_vel_timeout)
    n = g.n
    # Rows are appended as floats to flat array.array buffers and split into columns at
    # the end: cheaper than writing into preallocated arrays row by row, and, unlike
    # keeping lists of lists, it leaves nothing per row the garbage collector tracks (the
    # rows' lists made it run every few dozen cycles, which cost more than the logging)
    shapes = {'steer': (n,), 'steer_rate': (n,), 'drive_rate': (n,), 'icm': (5,),
              'target': (3,), 'scale': (), 'clearance': (), 'solve_ms': (),
              'iterations': (), 'aligning': (), 'limited': (), 'guarded': ()}
    plant_shapes = {'plant_t': (), 'plant_steer': (n,), 'plant_steer_rate': (n,),
                    'plant_drive_pos': (n,), 'plant_drive_rate': (n,), 'pose': (3,),
                    'twist': (3,), 'residual': ()}
    rows, samples = array('d'), array('d')
    twists = [None if np.isnan(c).any() else tuple(c.tolist()) for c in cmds]
    next_report = 1.0
    sample_into = getattr(plant, 'sample_into', None) or functools.partial(_sample_into, plant)
    for k in range(k_total):
        out = bc.update(twists[k])
        w = out.command
        # the setpoint as lists once, for the plant and the log (neither changes them)
        steer, steer_rate, drive_rate = w.steer.tolist(), w.steer_rate.tolist(), \
            w.drive_rate.tolist()
        if len(steer) != n or len(steer_rate) != n or len(drive_rate) != n:
            plant.command(w.steer, w.steer_rate, w.drive_rate)      # refused, as before
        else:
            plant.command_lists(steer, steer_rate, drive_rate)
        rows.fromlist([*steer, *steer_rate, *drive_rate, *bc.x.tolist(), bc.rho,
                       *out.target.tolist(), out.scale, out.clearance, out.solve_ms,
                       out.iterations, out.aligning, out.limited, out.guarded])
        plant.advance()
        sample_into(samples)
        plant.advance()
        sample_into(samples)
        if progress is not None and times[k] >= next_report:
            progress(float(times[k]), float(duration))
            next_report += 1.0
    rec = split_columns(rows, k_total, shapes)
    ps = split_columns(samples, 2 * k_total, plant_shapes)
    rec['aligning'] = rec['aligning'].astype(bool)
    rec['limited'] = rec['limited'].astype(bool)
    rec['guarded'] = rec['guarded'].astype(bool)
    solve_log = getattr(icm, 'solve_log', None)
    physics = plant.physics_log() if hasattr(plant, 'physics_log') else None
    return RunLog(cfg=cfg, t=times, cmd=cmds, events=list(events), **rec, **ps,
                  solves=None if solve_log is None else solve_log(), physics=physics)
