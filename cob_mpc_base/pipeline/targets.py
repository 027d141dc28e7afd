"""
The choice among the equivalent forms of a commanded twist.

(phi + pi, -theta, -rho) and the 2 pi copies of phi are the same twist; the pipeline takes,
for all wheels together, the form whose path from the current ICM steers the wheels least.
An ICM controller that plans routes (``route_costs`` or ``route_cost``) prices the paths
itself; otherwise the straight path in the (phi, theta) plane is priced by the steering it
takes.
"""

import math
from typing import Optional, Sequence

import numpy as np

from ..config import Config
from ..icm.base import IcmController
from ..model import kinematics as kin
from ..model.twist_space import equivalents, to_sph, wrap

_PATH_SAMPLES = np.linspace(0.0, 1.0, 17)[:, None, None]   # where path_costs samples a path


def path_costs(cfg: Config, icm: IcmController, start: np.ndarray,
               goals: np.ndarray) -> np.ndarray:
    """Return the steering cost of moving the ICM from start (phi, theta) to each goal."""
    routes = getattr(icm, 'route_costs', None)
    if routes is not None:
        return routes(start, goals)
    route = getattr(icm, 'route_cost', None)
    if route is not None:
        return np.array([route(start, gl) for gl in goals])
    path = start + _PATH_SAMPLES * (goals - start)                     # (17, C, 2)
    beta = kin.steer_angles(cfg.geometry, path[..., 0], path[..., 1])
    steer = np.abs(wrap(np.diff(beta, axis=0))).sum(axis=0).max(axis=-1)
    return steer + 0.05 * np.hypot(*(goals - start).T)


class TargetChoice:
    """
    The equivalent target chosen for the command, and the choice kept with hysteresis.

    ``branch`` is the index (among ``equivalents``) of the form chosen last, None when
    there is none (zero twist, or forgotten); ``key`` the command it was chosen for.
    """

    def __init__(self) -> None:
        self.branch: Optional[int] = None
        self.key = None

    def forget(self) -> None:
        """Forget the last choice: the next command is chosen afresh, without hysteresis."""
        self.branch, self.key = None, None

    def choose(self, cfg: Config, icm: IcmController, twist: Sequence[float],
               x: np.ndarray, rho: float, current: np.ndarray) -> np.ndarray:
        """
        Return (phi_d, theta_d, rho_d): the cheapest equivalent form of the command.

        Zero twist keeps the current (phi, theta) of the state x, and a command with no
        translation (a pure rotation; |v| below ``rho_epsilon``) the current phi: its phi
        would otherwise be atan2(0, 0), arbitrary (and pi for vx = -0.0). Among
        (phi + pi, -theta, -rho) and the 2 pi copies, the one whose path steers the
        wheels least (plus a small term for rho having to change) is taken; a new choice
        must save ``target_hysteresis`` rad of steering before it replaces the old one.
        The choice is made again only when the command changes (else ``current``).
        """
        key = tuple(map(float, twist))
        if key == self.key:
            return current
        self.key = key
        rho_d, phi, theta = to_sph(*twist, cfg.geometry.d_max)
        if rho_d < cfg.rho_epsilon:
            self.branch = None
            return np.array([x[0], x[1], 0.0])
        if math.hypot(key[0], key[1]) < cfg.rho_epsilon:
            # no translation: every phi is the same twist; the one that steers least is
            # the current one (over a pole, the route's extended theta keeps it too)
            phi = float(x[0])
        cands = np.array(equivalents(rho_d, phi, theta, x[0]))
        costs = path_costs(cfg, icm, x[:2], cands[:, 1:]) + np.abs(cands[:, 0] - rho)
        best = int(np.argmin(costs))
        if self.branch is not None and self.branch != best:
            if costs[best] > costs[self.branch] - cfg.target_hysteresis:
                best = self.branch
        self.branch = best
        return np.array([cands[best][1], cands[best][2], cands[best][0]])


__all__ = ['path_costs', 'TargetChoice']
