"""
Repulsive potentials around the singular points, with gradients.

J_i = k * (1/r_i - 1/r0)^2 for r_i <= r0, else 0, with the normalised elliptic distance
r_i = sqrt(((phi - phi_i)/a)^2 + ((theta - theta_i)/b)^2). Written as the square of a
residual e_i = sqrt(k) * (1/r_i - 1/r0) so a Gauss-Newton solver can use it directly.
Every function is vectorised: states (..., ) against points (M,), giving (..., M).
"""

from typing import Tuple

import numpy as np

R_FLOOR = 1e-3     # r is floored here so the potential stays finite at a singular point


def distances(phi, theta, points: np.ndarray, a: float, b: float):
    """Normalised distances r (..., M) and the offsets (dphi/a^2, dtheta/b^2) / r."""
    phi = np.asarray(phi, dtype=float)[..., None]
    theta = np.asarray(theta, dtype=float)[..., None]
    dp = phi - points[:, 0]
    dt = theta - points[:, 1]
    r = np.sqrt((dp / a) ** 2 + (dt / b) ** 2)
    return r, dp, dt


def clearance(phi, theta, points: np.ndarray, a: float, b: float):
    """Smallest normalised distance to any of ``points``: shape of phi."""
    r, _, _ = distances(phi, theta, points, a, b)
    return r.min(axis=-1)


def residuals(phi, theta, points: np.ndarray, k, r0, a: float, b: float
              ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Residuals e (..., M) with J = sum e^2, and their partials de/dphi, de/dtheta.

    ``k`` and ``r0`` may be scalars or per-point arrays (M,).
    """
    r, dp, dt = distances(phi, theta, points, a, b)
    rr = np.maximum(r, R_FLOOR)
    sk = np.sqrt(np.asarray(k, dtype=float))
    r0 = np.asarray(r0, dtype=float)
    active = r <= r0
    e = np.where(active, sk * (1.0 / rr - 1.0 / r0), 0.0)
    # de/dr = -sqrt(k)/r^2 ; dr/dphi = dp / (a^2 r), dr/dtheta = dt / (b^2 r)
    g = np.where(active & (r > R_FLOOR), -sk / rr ** 3, 0.0)
    return e, g * dp / a ** 2, g * dt / b ** 2


def potential(phi, theta, points: np.ndarray, k, r0, a: float, b: float):
    """Total potential sum_i J_i (shape of phi) and its gradient (dJ/dphi, dJ/dtheta)."""
    e, ep, et = residuals(phi, theta, points, k, r0, a, b)
    return (e * e).sum(axis=-1), 2.0 * (e * ep).sum(axis=-1), 2.0 * (e * et).sum(axis=-1)


def potential_value(phi, theta, points: np.ndarray, k, r0, a: float, b: float):
    """Total potential only (for maps and line searches)."""
    e, _, _ = residuals(phi, theta, points, k, r0, a, b)
    return (e * e).sum(axis=-1)


def faded_radii(r0: float, r_target, fade: float, r_state=None):
    """
    Return the radii r0_i of the regions around the singular points for a target.

    A held target (``r_state`` None) may need to get close to a point: r0_i =
    min(r0, r_t,i / (1 + fade)), r_t,i the normalised distances of the target from the
    points, so the target lies outside every region, by the margin ``fade``. A moving
    target (``r_state``: the normalised distances of the current state) only passes
    through: each point keeps its protection, never below what the state needs, r0_i =
    min(r0, max(r_t,i / (1 + fade), (1 + fade) r_x,i)): the state stays inside (and is
    pushed out of) the region of every point it is within r0 of.
    """
    held = np.minimum(r0, np.asarray(r_target, dtype=float) / (1.0 + fade))
    if r_state is None:
        return held
    return np.minimum(r0, np.maximum(held, (1.0 + fade) * np.asarray(r_state, dtype=float)))
