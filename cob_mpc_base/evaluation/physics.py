"""
Figures of what the wheels do to the floor, from a run on the physics plant.

Keys (a contract: compare.json, metrics.json and the README use them), present only for
runs on the MuJoCo plant: ``slip_long_max``, ``slip_long_rms``, ``slip_lat_max``,
``slip_lat_rms`` [m/s] (slip of each wheel's contact point along its heading and along its
axle, over every physics step and wheel), ``internal_force_max``, ``internal_force_rms`` [N]
(the part of the horizontal contact forces that cancels across wheels: what is left after
the least-norm distribution of their net force and moment over the contact points, RMS over
the wheels), ``slip_energy`` [J] (work done by friction on the slipping contacts) and
``odom_drift`` [m] (distance between the pose integrated from the measured joints and the
true pose at the end of the run). The rigid-fit residual of the measured joints is the
run's ``fighting_max`` / ``fighting_rms``, as for the kinematic plant.
"""

from typing import Dict, Mapping, Optional, Sequence

import numpy as np

from ..model.kinematics import rigid_fit
from ..model.odometry import integrate_pose
from ..sim.runlog import RunLog

PHYSICS_KEYS = ('slip_long_max', 'slip_long_rms', 'slip_lat_max', 'slip_lat_rms',
                'internal_force_max', 'internal_force_rms', 'slip_energy', 'odom_drift')


def odometry_poses(log: RunLog) -> np.ndarray:
    """
    Return the poses integrated from the measured joints, from the first true pose.

    Each sample's least-squares twist of the measured joints is held over the period up
    to it (as the odometry of the controller does); (P, 3).
    """
    g = log.cfg.geometry
    P = len(log.plant_t)
    out = np.zeros((P, 3))
    if P == 0:
        return out
    vc = g.radius * (log.plant_drive_rate - g.f * log.plant_steer_rate)
    tw, _ = rigid_fit(g, log.plant_steer, vc)
    pose = np.asarray(log.pose[0], dtype=float)
    out[0] = pose
    for k in range(1, P):
        pose = integrate_pose(pose, tw[k], float(log.plant_t[k] - log.plant_t[k - 1]))
        out[k] = pose
    return out


def odom_drift(log: RunLog) -> float:
    """Return the distance between odometry and the true position at the end [m]."""
    if len(log.plant_t) == 0:
        return 0.0
    odo = odometry_poses(log)
    return float(np.hypot(*(odo[-1, :2] - log.pose[-1, :2])))


def _rms(a: np.ndarray) -> float:
    a = np.asarray(a, dtype=float)
    return float(np.sqrt(np.mean(a * a))) if a.size else 0.0


def physical_figures(log: RunLog) -> Dict[str, float]:
    """Return the floor figures of a run (PHYSICS_KEYS); {} for a kinematic run."""
    ph = log.physics
    if not ph:
        return {}
    mx = (lambda a: float(np.max(a)) if np.size(a) else 0.0)
    return {
        'slip_long_max': round(mx(ph['slip_long_max']), 7),
        'slip_long_rms': round(_rms(ph['slip_long_rms']), 7),
        'slip_lat_max': round(mx(ph['slip_lat_max']), 7),
        'slip_lat_rms': round(_rms(ph['slip_lat_rms']), 7),
        'internal_force_max': round(mx(ph['internal_max']), 3),
        'internal_force_rms': round(_rms(ph['internal_rms']), 3),
        'slip_energy': round(float(np.sum(ph['energy'])), 4),
        'odom_drift': round(odom_drift(log), 5),
    }


def series(log: RunLog) -> Optional[Dict[str, np.ndarray]]:
    """Return per-sample time series for a picture (None for a kinematic run)."""
    ph = log.physics
    if not ph:
        return None
    return {'t': ph['t'],
            'slip_long': np.sqrt(np.mean(ph['slip_long_rms'] ** 2, axis=1)),
            'slip_lat': np.sqrt(np.mean(ph['slip_lat_rms'] ** 2, axis=1)),
            'internal': ph['internal_rms'],
            'energy': np.cumsum(ph['energy'])}


def plot_physics(runs: Mapping[str, RunLog], path: str, title: str = '',
                 switches: Optional[Sequence[float]] = None) -> Optional[str]:
    """
    Draw slip and internal force over time, one line per controller; return the path.

    Panels: longitudinal and lateral slip (RMS over the wheels, mm/s), internal force (N,
    log scale from 0.1 N) and the slip energy accumulated (J). Returns None (nothing
    drawn) without physics runs.
    """
    from .plots import _figure, _style
    data = {name: series(log) for name, log in runs.items()}
    data = {k: v for k, v in data.items() if v is not None}
    if not data:
        return None
    fig = _figure(10, 9)
    axes = fig.subplots(4, 1, sharex=True)
    panels = (('slip_long', 1e3, 'longitudinal slip [mm/s]'),
              ('slip_lat', 1e3, 'lateral slip [mm/s]'),
              ('internal', 1.0, 'internal force [N]'),
              ('energy', 1.0, 'slip energy [J]'))
    for i, (name, s) in enumerate(data.items()):
        colour, style, label = _style(name, i)
        for ax, (key, scale, _) in zip(axes, panels):
            ax.plot(s['t'], s[key] * scale, color=colour, ls=style, lw=1.0, label=label)
    for ax, (_, _, ylabel) in zip(axes, panels):
        ax.set_ylabel(ylabel, fontsize=8)
        ax.grid(alpha=0.3)
        for t in switches or ():
            ax.axvline(t, color='0.6', lw=0.6, ls=':')
    axes[2].set_yscale('log')
    axes[2].set_ylim(bottom=0.1)
    axes[0].legend(fontsize=7, ncol=2)
    axes[-1].set_xlabel('t [s]')
    fig.suptitle(title or 'What the wheels do to the floor (MuJoCo plant)', fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    return path
