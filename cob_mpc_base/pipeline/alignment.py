"""
Start-up alignment at rest: wheels that do not agree on one ICM are turned to one first.

At start the measured steer angles may point every which way. If they are further than
``ALIGN_TOL`` from the best common ICM, each wheel is turned, at rest (no drive motion),
to the heading of that ICM before the base moves; if the best fit lies near a singular
point, an ICM clear of it is taken instead.

A controller started (or restarted) while the base still moves takes the measured motion
instead (``measured_motion``): the rigid fit of the measured wheel velocities gives the
twist, hence rho, phi and theta, and the measured joint rates are the last setpoints, so it
continues from the real motion and then brakes or follows within the limits.
"""

import math
from typing import NamedTuple, Optional

import numpy as np

from .desaturation import ACC_MARGIN
from ..config import Config
from ..icm.base import IcmController
from ..icm.potentials import clearance
from ..model import kinematics as kin
from ..model.twist_space import to_sph

ALIGN_TOL = 0.05          # rad: wheels further than this from one ICM are aligned first
ALIGN_CLEARANCE = 1.0     # normalised distance from a singular point an aligned ICM keeps
ALIGN_RATE = 3.0          # rad/s: steer rate used while aligning at rest


class StartPose(NamedTuple):
    """The ICM the base starts from, and the steer angles to align to first (or None)."""

    phi: float
    theta: float
    align_goal: Optional[np.ndarray]


class AlignStep(NamedTuple):
    """One period of the alignment: the setpoints, and whether the wheels arrived."""

    command: kin.WheelCommand
    done: bool


def start_pose(cfg: Config, icm: IcmController, steer: np.ndarray) -> StartPose:
    """Return the ICM of measured steer angles at rest, and the alignment they need."""
    g = cfg.geometry
    phi, theta, mis = kin.icm_from_steer(g, steer)
    if mis > ALIGN_TOL:
        pts = icm.points_near(phi, phi)[:, :2]
        if clearance(phi, theta, pts, cfg.mpc.a, cfg.mpc.b) < ALIGN_CLEARANCE:
            phi, theta = alignment_icm(cfg, icm, steer)
    goal = kin.steer_angles(g, phi, theta, steer)
    return StartPose(phi, theta, goal if mis > ALIGN_TOL else None)


class MeasuredMotion(NamedTuple):
    """The motion of measured joints: the fitted twist, its (rho, phi, theta), the rates."""

    twist: tuple
    rho: float
    phi: float
    theta: float
    command: kin.WheelCommand       # the measured angles and rates, within the rate limits


def measured_motion(cfg: Config, steer, steer_rate, drive_rate) -> Optional[MeasuredMotion]:
    """
    Return the motion measured joints show, or None if the base is at rest (or unknown).

    The twist is the least-squares rigid fit of the measured wheel velocities; a motion
    slower than ``rho_epsilon`` counts as rest (the start-up alignment applies then). The
    rates are kept within the joint rate limits, so that the setpoints built from them do.
    """
    g, lim = cfg.geometry, cfg.limits
    if steer_rate is None or drive_rate is None:
        return None
    steer = np.asarray(steer, float)
    sr, dr = np.asarray(steer_rate, float), np.asarray(drive_rate, float)
    if not (np.isfinite(steer).all() and np.isfinite(sr).all() and np.isfinite(dr).all()):
        return None
    tw, _ = kin.forward(g, steer, sr, dr)
    vx, vy, w = (float(v) for v in tw)
    rho, phi, theta = to_sph(vx, vy, w, g.d_max)
    if not (math.isfinite(rho) and rho > cfg.rho_epsilon):
        return None
    cmd = kin.WheelCommand(steer.copy(), np.clip(sr, -lim.steer_rate, lim.steer_rate),
                           np.clip(dr, -lim.drive_rate, lim.drive_rate))
    return MeasuredMotion((vx, vy, w), rho, phi, theta, cmd)


def alignment_icm(cfg: Config, icm: IcmController, steer: np.ndarray):
    """
    Pick the ICM misaligned wheels are turned to when the best fit is near a singularity.

    The one that needs the least steering, but clear of the singular points: at a
    singular point one wheel's heading is undefined, and leaving it later would turn
    that wheel by up to pi in one period.
    """
    g, m = cfg.geometry, cfg.mpc
    p, t = np.meshgrid(np.linspace(-np.pi, np.pi, 145), np.linspace(-1.5, 1.5, 61))
    p, t = p.ravel(), t.ravel()
    cost = (1.0 - np.cos(kin.steer_angles(g, p, t) - steer)).sum(axis=-1)
    pts = icm.points_near(-np.pi, np.pi)[:, :2]
    cost = np.where(clearance(p, t, pts, m.a, m.b) < ALIGN_CLEARANCE, np.inf, cost)
    i = int(np.argmin(cost))
    return float(p[i]), float(t[i])


def align_step(cfg: Config, goal: np.ndarray, last: kin.WheelCommand) -> AlignStep:
    """Turn each wheel one period towards its goal, no drive motion (rates and acc capped)."""
    g, lim, dt = cfg.geometry, cfg.limits, cfg.period
    err = goal - last.steer
    rate_cap = min(ALIGN_RATE, lim.steer_rate)
    want = np.clip(4.0 * err, -rate_cap, rate_cap)
    acc = ACC_MARGIN * lim.steer_acc * dt
    sr = last.steer_rate + np.clip(want - last.steer_rate, -acc, acc)
    steer = last.steer + sr * dt
    done = np.abs(err).max() < 2e-3 and np.abs(sr).max() < 0.05
    if done:
        steer, sr = goal.copy(), np.zeros(g.n)
    drive = kin.drive_rates(g, np.zeros(g.n), sr)     # v_c = 0: the wheels do not roll
    drive_acc = ACC_MARGIN * lim.drive_acc * dt
    drive = last.drive_rate + np.clip(drive - last.drive_rate, -drive_acc, drive_acc)
    return AlignStep(kin.WheelCommand(steer, sr, drive), bool(done))
