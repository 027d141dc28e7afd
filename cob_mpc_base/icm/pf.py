"""
The potential-field controller (Care-O-bot 3's baseline): the ICM as a damped virtual mass.

m * x'' = -k_p (x - x_d) - k_v x' - grad U_rep(x), |x'| <= v_max, U_rep = eta (1/r - 1/d0)^2
for r <= d0 in the PF's own ellipse. Integrated with the control period (semi-implicit
Euler). It oscillates near the potentials; the MPC is measured against it.

``step`` runs the PF's own 16-step forward simulation every cycle (the horizon the
pipeline's desaturation looks at), so it integrates with plain floats over the few
points near the motion (``_advance_scalar``); ``accel`` and ``advance`` keep the numpy
formulas of potentials.py, which the tests hold the scalar path to.
"""

import math

import numpy as np

from .base import IcmController, IcmStep
from .potentials import potential, R_FLOOR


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

    def _advance_scalar(self, x, target, pts):
        """``advance`` in plain floats: x (4 floats), target (2), pts [(phi_i, theta_i)]."""
        p = self.cfg.pf
        sk = math.sqrt(p.eta)
        ia2, ib2, d0 = 1.0 / (p.a * p.a), 1.0 / (p.b * p.b), p.d0
        x0, x1, v0, v1 = x
        gp = gt = 0.0
        for q0, q1 in pts:
            dp, dt = x0 - q0, x1 - q1
            r = math.sqrt((dp / p.a) ** 2 + (dt / p.b) ** 2)
            if r <= d0:
                rr = max(r, R_FLOOR)
                e = sk * (1.0 / rr - 1.0 / d0)
                if r > R_FLOOR:
                    g = -sk / rr ** 3
                    gp += 2.0 * e * (g * dp * ia2)
                    gt += 2.0 * e * (g * dt * ib2)
        h = self.dt / p.mass
        v0 = v0 + h * (-p.kp * (x0 - target[0]) - p.kv * v0 - gp)
        v1 = v1 + h * (-p.kp * (x1 - target[1]) - p.kv * v1 - gt)
        sp = math.hypot(v0, v1)
        if sp > p.v_max:
            v0, v1 = v0 * (p.v_max / sp), v1 * (p.v_max / sp)
        x0 = x0 + self.dt * v0
        x1 = min(max(x1 + self.dt * v1, -math.pi / 2), math.pi / 2)
        return x0, x1, v0, v1

    def step(self, x: np.ndarray, target: np.ndarray, context=None) -> IcmStep:
        """Advance one period; the horizon is the PF's own forward simulation (no context)."""
        x = np.asarray(x, dtype=float)
        target = np.asarray(target, dtype=float)
        pts = self.points_near(min(x[0], target[0]), max(x[0], target[0]))
        n = self.cfg.mpc.horizon
        if not (np.isfinite(x).all() and np.isfinite(target).all()):
            hor = np.empty((n + 1, 4))
            hor[0] = x
            for k in range(n):
                hor[k + 1] = self.advance(hor[k], target, pts)
            return IcmStep(hor[1].copy(), hor, 0.0, 1)
        pl, tg = [tuple(q) for q in pts[:, :2].tolist()], target.tolist()
        rows = [tuple(x.tolist())]
        for _ in range(n):
            rows.append(self._advance_scalar(rows[-1], tg, pl))
        hor = np.array(rows)
        return IcmStep(hor[1].copy(), hor, 0.0, 1)
