"""
The interface every ICM controller implements (MPC, PF, route-following MPC).

An ICM controller moves the state x = (phi, theta, phi_dot, theta_dot) towards a target
(phi_d, theta_d) over one control period and predicts where it is heading. It does not
move rho, wheels or limits: the pipeline (``pipeline``) does the rest. What the pipeline
knows of rho at the step (its value, rate, goal and filter) it hands over in a
``StepContext``, for a controller that plans with the speed to come (the route's speed
profile); the others ignore it.
"""

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..config import Config
from ..model.rho_filter import RhoDynamics
from ..model.twist_space import singular_copies


@dataclass
class IcmStep:
    """One control period's result."""

    x_next: np.ndarray                 # (4,) state after one period
    horizon: Optional[np.ndarray]      # (N+1, 4) predicted states, horizon[0] = x; or None
    cost: float = 0.0
    iterations: int = 0


@dataclass(slots=True)
class StepContext:
    """
    What the pipeline knows of rho at a step: now, its goal, and how it will get there.

    Made anew for every step and only read by the controller (a slotted record: it costs a
    third of a frozen one to build, once per period).
    """

    rho: float                         # the speed now
    rho_dot: float                     # its rate
    rho_goal: float                    # the speed the filter aims at (the command's)
    rho_filter: RhoDynamics            # the filter that moves rho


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

    def step(self, x: np.ndarray, target: np.ndarray,
             context: Optional[StepContext] = None) -> IcmStep:
        """Advance x one period towards target (context: rho's, if known); in subclasses."""
        raise NotImplementedError
