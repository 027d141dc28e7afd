"""
Closed-loop steering for drivers that take velocities only.

Wheel modules run in velocity mode (CANopen profile velocity, a ros2_control velocity
interface) integrate the steer rates they are sent; nothing pulls a steer angle back to its
target when the integration drifts (an uncalibrated velocity loop, a wheel held for a
moment). The controller therefore closes the loop on the measured angles:

    steer rate = planned rate + gain * (planned angle - measured angle)

kept within the steer rate limit and, from the rate sent the period before, within the steer
acceleration limit. The drive rate of a wheel carries the coupling compensation
``coupling_factor * steer rate`` (the gearbox turns the wheel when the module steers): it is
recomputed for the steer rate actually sent, so the correction does not roll the wheel.
The drive rate is then kept within the drive limits as well.
"""

from dataclasses import dataclass
import math
from typing import Optional, Sequence

import numpy as np


@dataclass
class SteerLoopResult:
    """The rates to send and the error they correct."""

    steer_rate: np.ndarray          # (n,) [rad/s]
    drive_rate: np.ndarray          # (n,) [rad/s]
    error: np.ndarray               # (n,) planned - measured angle [rad]


@dataclass(frozen=True)
class SteerLoopLimits:
    """Joint limits the sent rates keep: rates [rad/s], accelerations [rad/s^2], period [s]."""

    steer_rate: float
    drive_rate: float
    steer_acc: float
    drive_acc: float
    period: float


def angle_error(planned: Sequence[float], measured: Sequence[float],
                wrap_angles: bool) -> np.ndarray:
    """
    Return planned - measured, per wheel.

    ``wrap_angles`` (unlimited steer joints): the shortest way, in [-pi, pi); with joint
    limits the plain difference, so the correction never turns a wheel through its limit.
    """
    e = np.asarray(planned, dtype=float) - np.asarray(measured, dtype=float)
    if wrap_angles:
        e = (e + math.pi) % (2.0 * math.pi) - math.pi
    return e


def planned_now(previous_setpoint: Optional[Sequence[float]], setpoint: Sequence[float],
                setpoint_rate: Sequence[float], period: float) -> np.ndarray:
    """
    Return the angles the wheels should be at now, for a setpoint that is due a period ahead.

    A steer setpoint is where a wheel should be at the end of the coming period; the one
    published a period ago is where it should be now (``previous_setpoint``). Without one
    (the first period) it is the setpoint moved back by a period at its rate. Closing the
    loop on the setpoint itself would make the wheels lead the plan by one period.
    """
    if previous_setpoint is not None:
        return np.asarray(previous_setpoint, dtype=float)
    return np.asarray(setpoint, dtype=float) - period * np.asarray(setpoint_rate, dtype=float)


def close_steer_loop(planned_steer: Sequence[float], planned_steer_rate: Sequence[float],
                     planned_drive_rate: Sequence[float], measured_steer: Sequence[float],
                     gain: float, coupling_factor: float, limits: SteerLoopLimits,
                     last_steer_rate: Optional[Sequence[float]] = None,
                     last_drive_rate: Optional[Sequence[float]] = None,
                     wrap_angles: bool = True) -> SteerLoopResult:
    """
    Return the steer and drive rates that track ``planned_steer`` on the measured angles.

    ``planned_steer`` is where each wheel should be now, ``planned_steer_rate`` and
    ``planned_drive_rate`` the planned rates (the drive rates with the coupling
    compensation of the planned steer rates), ``coupling_factor`` the factor f of
    ``drive = v_c / R + f * steer_rate``. ``last_*``: the rates sent the period before
    (None: no acceleration limit applied, e.g. the first period).
    """
    err = angle_error(planned_steer, measured_steer, wrap_angles)
    sr_plan = np.asarray(planned_steer_rate, dtype=float)
    dr_plan = np.asarray(planned_drive_rate, dtype=float)
    sr = sr_plan + gain * err
    sr = np.clip(sr, -limits.steer_rate, limits.steer_rate)
    if last_steer_rate is not None:
        a = limits.steer_acc * limits.period
        last = np.asarray(last_steer_rate, dtype=float)
        sr = np.clip(sr, last - a, last + a)
    dr = dr_plan + coupling_factor * (sr - sr_plan)
    dr = np.clip(dr, -limits.drive_rate, limits.drive_rate)
    if last_drive_rate is not None:
        a = limits.drive_acc * limits.period
        last = np.asarray(last_drive_rate, dtype=float)
        dr = np.clip(dr, last - a, last + a)
    return SteerLoopResult(sr, dr, err)
