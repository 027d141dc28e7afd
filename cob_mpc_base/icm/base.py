"""
The interface every ICM controller implements (MPC, PF, route-following MPC).

An ICM controller moves the state x = (phi, theta, phi_dot, theta_dot) towards a target
(phi_d, theta_d) over one control period and predicts where it is heading. It knows
nothing of rho, wheels or limits: the pipeline (``BaseController``) does the rest.
"""

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..config import Config
from ..model.twist_space import singular_copies


@dataclass
class IcmStep:
    """One control period's result."""

    x_next: np.ndarray                 # (4,) state after one period
    horizon: Optional[np.ndarray]      # (N+1, 4) predicted states, horizon[0] = x; or None
    cost: float = 0.0
    iterations: int = 0


class IcmController:
    """Base class: holds the config and the singular points near the state."""

    name = 'base'
    steer_rate_budget = None           # rad/s the pipeline plans the steering with, if any

    def __init__(self, cfg: Config):
        self.cfg = cfg
        self.dt = cfg.period
        self._pts_range = None
        self._pts = None

    def reset(self) -> None:
        """Forget warm starts and internal memory."""

    def points_near(self, phi_lo: float, phi_hi: float) -> np.ndarray:
        """(M, 3) singular points (phi, theta, wheel) whose phi is within pi of [lo, hi]."""
        lo = np.floor(phi_lo / np.pi) * np.pi
        hi = np.ceil(phi_hi / np.pi) * np.pi
        if self._pts_range != (lo, hi):
            self._pts_range = (lo, hi)
            self._pts = singular_copies(self.cfg.geometry, lo, hi)
        return self._pts

    def step(self, x: np.ndarray, target: np.ndarray) -> IcmStep:
        """Advance x one period towards target; subclasses implement this."""
        raise NotImplementedError
