"""
The potential-field controller of spec §4: the ICM as a damped virtual mass.

m * x'' = -k_p (x - x_d) - k_v x' - grad U_rep(x), |x'| <= v_max, U_rep = eta (1/r - 1/d0)^2
for r <= d0 in the PF's own ellipse. Integrated with the control period (semi-implicit
Euler). It oscillates near the potentials; the MPC is measured against it.
"""

import numpy as np

from .icm import IcmController, IcmStep
from .potentials import potential


class PotentialField(IcmController):
    """Care-O-bot 3's potential-field ICM controller."""

    name = 'pf'

    def accel(self, x: np.ndarray, target: np.ndarray, pts: np.ndarray) -> np.ndarray:
        """Acceleration of the virtual mass at state x."""
        p = self.cfg.pf
        _, gp, gt = potential(x[0], x[1], pts[:, :2], p.eta, p.d0, p.a, p.b)
        force = -p.kp * (x[:2] - target) - p.kv * x[2:] - np.array([gp, gt])
        return force / p.mass

    def advance(self, x: np.ndarray, target: np.ndarray, pts: np.ndarray) -> np.ndarray:
        """One integration step."""
        p = self.cfg.pf
        v = x[2:] + self.dt * self.accel(x, target, pts)
        sp = float(np.hypot(v[0], v[1]))
        if sp > p.v_max:
            v = v * (p.v_max / sp)
        pos = x[:2] + self.dt * v
        pos[1] = np.clip(pos[1], -np.pi / 2, np.pi / 2)
        return np.r_[pos, v]

    def step(self, x: np.ndarray, target: np.ndarray) -> IcmStep:
        """Advance one period; the horizon is the PF's own forward simulation."""
        x = np.asarray(x, dtype=float)
        target = np.asarray(target, dtype=float)
        pts = self.points_near(min(x[0], target[0]), max(x[0], target[0]))
        n = self.cfg.mpc.horizon
        hor = np.empty((n + 1, 4))
        hor[0] = x
        for k in range(n):
            hor[k + 1] = self.advance(hor[k], target, pts)
        return IcmStep(hor[1].copy(), hor, 0.0, 1)
