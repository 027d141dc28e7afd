"""
The second-order filter that brings the speed rho to its goal.

    mass * rho'' = stiffness * (goal - rho) - damping * rho'

stepped once per control period with semi-implicit Euler (the new rate first, then rho with
it). The pipeline advances rho with ``RhoDynamics.step``; a controller that plans ahead can
predict rho with ``RhoDynamics.prediction`` (the same step, run towards a fixed goal).
"""

import functools
from typing import Tuple

import numpy as np

from ..config import Config, RhoFilter


class RhoDynamics:
    """The rho filter of a configuration (``cfg.rho_filter``) at the control period."""

    def __init__(self, f: RhoFilter, period: float):
        self.stiffness, self.damping = float(f.stiffness), float(f.damping)
        self.mass, self.dt = float(f.mass), float(period)
        self._rows = {}

    @staticmethod
    def of(cfg: Config) -> 'RhoDynamics':
        """Return the filter of a configuration (one object per setting, kept)."""
        f, period = cfg.rho_filter, cfg.period
        last = _LAST
        if last[0] is f and last[1] == period:      # asked twice per period: the last answer
            return last[2]
        dyn = _dynamics(float(f.stiffness), float(f.damping), float(f.mass), float(period))
        last[:] = [f, period, dyn]
        return dyn

    def step(self, rho: float, rho_dot: float, goal: float) -> Tuple[float, float]:
        """Return (rho, rho_dot) one period later, aiming at goal."""
        acc = (self.stiffness * (goal - rho) - self.damping * rho_dot) / self.mass
        rd = rho_dot + self.dt * acc
        return rho + self.dt * rd, rd

    def powers(self, steps: int) -> np.ndarray:
        """
        Return F^k, k = 0 .. steps (steps + 1, 2, 2): the step's matrix on (rho - goal, rho').

        The step is linear in e = rho - goal and rho': rho' <- -kk e + (1 - cc) rho',
        e <- e + dt rho' with kk = dt stiffness / mass, cc = dt damping / mass.
        """
        dt = self.dt
        kk, cc = dt * self.stiffness / self.mass, dt * self.damping / self.mass
        step = np.array([[1.0 - dt * kk, dt * (1.0 - cc)], [-kk, 1.0 - cc]])
        pw = [np.eye(2)]
        for _ in range(steps):
            pw.append(step @ pw[-1])
        return np.array(pw)

    def prediction(self, rho: float, rho_dot: float, goal: float, steps: int) -> np.ndarray:
        """
        Return (times, |rho|) (2, steps + 1) of the filter run towards a fixed goal.

        From the powers of the step (``powers``; the rows of rho alone are kept per number
        of steps, one matrix-vector product per prediction).
        """
        hit = self._rows.get(steps)
        if hit is None:
            hit = self._rows[steps] = (np.arange(steps + 1) * self.dt,
                                       np.ascontiguousarray(self.powers(steps)[:, 0, :]))
        times, row0 = hit
        out = np.empty((2, len(times)))
        out[0] = times
        np.abs(row0 @ np.array([rho - goal, rho_dot]) + goal, out=out[1])
        return out


_LAST = [None, None, None]              # (settings, period, RhoDynamics) of the last ``of``


@functools.lru_cache(maxsize=16)
def _dynamics(stiffness: float, damping: float, mass: float, period: float) -> RhoDynamics:
    """Return the one ``RhoDynamics`` of a setting."""
    return RhoDynamics(RhoFilter(stiffness=stiffness, damping=damping, mass=mass), period)
