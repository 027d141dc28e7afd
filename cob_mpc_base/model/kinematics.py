"""
Wheel kinematics in the (rho, phi, theta) representation (doc/design.md, sections 1-2).

Inverse: ICM state -> steer angles, analytic steer rates and coupling-compensated drive
rates. Forward: steer angles and drive rates -> least-squares twist and its residual.
Everything is vectorised over leading dimensions where it says so.
"""

from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

from .twist_space import from_sph, TWO_PI, wrap
from ..config import Geometry

SINGULAR_EPS = 1e-9     # a^2 + b^2 below this: the wheel's heading is undefined


def wheel_ab(geom: Geometry, phi, theta):
    """a_i, b_i (doc/design.md, 1): velocity of steering axis i per unit rho; shape (..., n)."""
    phi = np.asarray(phi, dtype=float)[..., None]
    theta = np.asarray(theta, dtype=float)[..., None]
    x, y, d = geom.axes[:, 0], geom.axes[:, 1], geom.d_max
    c, s = np.cos(theta), np.sin(theta)
    return c * np.cos(phi) - s * y / d, c * np.sin(phi) + s * x / d


def wheel_ab_jacobian(geom: Geometry, phi, theta):
    """Partial derivatives (da/dphi, da/dtheta, db/dphi, db/dtheta), each (..., n)."""
    phi = np.asarray(phi, dtype=float)[..., None]
    theta = np.asarray(theta, dtype=float)[..., None]
    x, y, d = geom.axes[:, 0], geom.axes[:, 1], geom.d_max
    c, s = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(phi), np.sin(phi)
    ones = np.ones_like(x)
    return (-c * sp * ones, -s * cp - c * y / d, c * cp * ones, -s * sp + c * x / d)


def steer_angles(geom: Geometry, phi, theta, prev: Optional[np.ndarray] = None):
    """
    Headings beta_i = atan2(b_i, a_i), unwrapped to the 2 pi copy nearest ``prev``.

    Where a wheel is singular (a = b = 0) its heading is undefined and ``prev`` is kept.
    """
    a, b = wheel_ab(geom, phi, theta)
    beta = np.arctan2(b, a)
    if prev is not None:
        prev = np.asarray(prev, dtype=float)
        beta = prev + wrap(beta - prev)
        beta = np.where(a * a + b * b < SINGULAR_EPS, prev, beta)
    return beta


def steer_rates(geom: Geometry, phi, theta, dphi, dtheta):
    """Analytic steer rates (a*db - b*da) / (a^2 + b^2); 0 where a wheel is singular."""
    a, b = wheel_ab(geom, phi, theta)
    dadp, dadt, dbdp, dbdt = wheel_ab_jacobian(geom, phi, theta)
    dphi = np.asarray(dphi, dtype=float)[..., None]
    dtheta = np.asarray(dtheta, dtype=float)[..., None]
    da = dadp * dphi + dadt * dtheta
    db = dbdp * dphi + dbdt * dtheta
    n2 = a * a + b * b
    safe = np.where(n2 < SINGULAR_EPS, 1.0, n2)
    return np.where(n2 < SINGULAR_EPS, 0.0, (a * db - b * da) / safe)


def ab_and_rates(geom: Geometry, phi, theta, dphi, dtheta):
    """
    Compute a_i, b_i and the steer rates in one pass (the hot path of the pipeline).

    Same results as ``wheel_ab`` and ``steer_rates`` together, with the trigonometry
    evaluated once; all inputs broadcast, outputs (..., n).
    """
    phi = np.asarray(phi, dtype=float)[..., None]
    theta = np.asarray(theta, dtype=float)[..., None]
    dphi = np.asarray(dphi, dtype=float)[..., None]
    dtheta = np.asarray(dtheta, dtype=float)[..., None]
    x, y, d = geom.axes[:, 0], geom.axes[:, 1], geom.d_max
    c, s = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(phi), np.sin(phi)
    a = c * cp - s * y / d
    b = c * sp + s * x / d
    da = -c * sp * dphi - (s * cp + c * y / d) * dtheta
    db = c * cp * dphi + (c * x / d - s * sp) * dtheta
    n2 = a * a + b * b
    sing = n2 < SINGULAR_EPS
    rate = np.where(sing, 0.0, (a * db - b * da) / np.where(sing, 1.0, n2))
    return a, b, rate


def steer_rate_gradient(geom: Geometry, phi, theta):
    """Return d beta_i / d(phi, theta): two arrays (..., n), the heading Jacobian."""
    a, b = wheel_ab(geom, phi, theta)
    dadp, dadt, dbdp, dbdt = wheel_ab_jacobian(geom, phi, theta)
    n2 = a * a + b * b
    safe = np.where(n2 < SINGULAR_EPS, 1.0, n2)
    gp = np.where(n2 < SINGULAR_EPS, 0.0, (a * dbdp - b * dadp) / safe)
    gt = np.where(n2 < SINGULAR_EPS, 0.0, (a * dbdt - b * dadt) / safe)
    return gp, gt


@dataclass
class WheelCommand:
    """Setpoints of all wheel modules (arrays of length n)."""

    steer: np.ndarray        # steer angle targets [rad], continuous (unwrapped)
    steer_rate: np.ndarray   # [rad/s]
    drive_rate: np.ndarray   # drive joint rates, coupling compensated [rad/s]

    def rates(self) -> np.ndarray:
        """All joint rates, steer joints first."""
        return np.concatenate((self.steer_rate, self.drive_rate))


def contact_speed(geom: Geometry, phi, theta, rho, beta):
    """Return the base velocity at each contact point along its heading (v_c) [m/s]."""
    vx, vy, w = from_sph(rho, phi, theta, geom.d_max)
    vx, vy, w = (np.asarray(q)[..., None] for q in (vx, vy, w))
    x, y = geom.axes[:, 0], geom.axes[:, 1]
    # velocity of the steering axis along the heading, plus w*e (the offset moves sideways)
    return (vx - w * y) * np.cos(beta) + (vy + w * x) * np.sin(beta) + w * geom.offset


def drive_rates(geom: Geometry, v_c, steer_rate):
    """Drive joint rates from contact speeds and steer rates: v_c / R + f * steer_rate."""
    return np.asarray(v_c) / geom.radius + geom.f * np.asarray(steer_rate)


def inverse(geom: Geometry, phi: float, theta: float, rho: float, dphi: float, dtheta: float,
            prev_steer: Optional[np.ndarray] = None) -> WheelCommand:
    """(rho, phi, theta, phi_dot, theta_dot) -> steer angles, steer rates, drive rates."""
    beta = steer_angles(geom, phi, theta, prev_steer)
    sr = steer_rates(geom, phi, theta, dphi, dtheta)
    vc = contact_speed(geom, phi, theta, rho, beta)
    return WheelCommand(np.asarray(beta, float), np.asarray(sr, float),
                        np.asarray(drive_rates(geom, vc, sr), float))


def inverse_twist(geom: Geometry, vx: float, vy: float, w: float,
                  prev_steer: Optional[np.ndarray] = None) -> WheelCommand:
    """Plain swerve inverse kinematics of a twist (no ICM dynamics: steer rates 0)."""
    from .twist_space import to_sph
    rho, phi, theta = to_sph(vx, vy, w, geom.d_max)
    return inverse(geom, phi, theta, rho, 0.0, 0.0, prev_steer)


def rigid_fit(geom: Geometry, beta, v_c) -> Tuple[np.ndarray, np.ndarray]:
    """
    Fit the least-squares twist of the contact velocities v_c,i along the headings.

    beta, v_c: (..., n). Returns (twist (..., 3), residual (...,)) with the residual the
    RMS over the wheels of the velocity mismatch [m/s]: the slip the wheels fight with,
    zero when all wheels agree on one ICM. The 3x3 normal equations are formed in closed
    form (rows (1, 0, -c_y) and (0, 1, c_x) per wheel), which keeps this cheap enough for
    the 100 Hz plant.
    """
    beta = np.asarray(beta, dtype=float)
    v_c = np.asarray(v_c, dtype=float)
    n = beta.shape[-1]
    cb, sb = np.cos(beta), np.sin(beta)
    cx = geom.axes[:, 0] + geom.offset * sb
    cy = geom.axes[:, 1] - geom.offset * cb
    bx, by = v_c * cb, v_c * sb
    scx, scy = cx.sum(axis=-1), cy.sum(axis=-1)
    srr = (cx * cx + cy * cy).sum(axis=-1)
    sbx, sby = bx.sum(axis=-1), by.sum(axis=-1)
    sm = (cx * by - cy * bx).sum(axis=-1)
    # [[n, 0, -scy], [0, n, scx], [-scy, scx, srr]] t = [sbx, sby, sm]; eliminate vx, vy
    det = srr - (scx * scx + scy * scy) / n
    w = (sm - (scx * sby - scy * sbx) / n) / det
    vx = (sbx + scy * w) / n
    vy = (sby - scx * w) / n
    ex = vx[..., None] - w[..., None] * cy - bx
    ey = vy[..., None] + w[..., None] * cx - by
    res = np.sqrt((ex * ex + ey * ey).sum(axis=-1) / n)
    return np.stack([vx, vy, w], axis=-1), res


def forward(geom: Geometry, steer, steer_rate, drive_rate) -> Tuple[np.ndarray, float]:
    """Measured joints -> (least-squares twist (vx, vy, w), residual [m/s])."""
    steer = np.asarray(steer, dtype=float)
    v_c = geom.radius * (np.asarray(drive_rate, float) - geom.f * np.asarray(steer_rate, float))
    tw, res = rigid_fit(geom, steer, v_c)
    return tw, float(res)


def icm_from_steer(geom: Geometry, steer) -> Tuple[float, float, float]:
    """
    Find the (phi, theta) whose headings best match measured steer angles.

    Returns (phi, theta, misalignment) with misalignment the largest heading error [rad]
    of any wheel (mod 2 pi: all wheels share one rho, so a wheel turned by pi against the
    others is misaligned). Used at start-up: the state begins at the ICM the wheels show.
    """
    steer = np.asarray(steer, dtype=float)
    # coarse grid, then local refinement; the cost is the sum of sin^2 of heading errors
    phis = np.linspace(-np.pi, np.pi, 73)
    ths = np.linspace(-np.pi / 2, np.pi / 2, 37)
    P, T = np.meshgrid(phis, ths, indexing='ij')

    def cost(p, t):
        beta = steer_angles(geom, p, t)
        return (1.0 - np.cos(beta - steer)).sum(axis=-1)
    C = cost(P, T)
    i, j = np.unravel_index(np.argmin(C), C.shape)
    p, t, step = phis[i], ths[j], np.pi / 36
    offs = np.array([-1.0, 0.0, 1.0])
    dp, dt = (v.ravel() for v in np.meshgrid(offs, offs))
    for _ in range(30):
        cp = p + step * dp
        ct = np.clip(t + step * dt, -np.pi / 2, np.pi / 2)
        k = int(np.argmin(cost(cp, ct)))
        p, t = float(cp[k]), float(ct[k])
        step *= 0.6
    beta = steer_angles(geom, p, t)
    err = np.abs(wrap(beta - steer))
    return float(wrap(p)), float(t), float(err.max())


__all__ = ['wheel_ab', 'wheel_ab_jacobian', 'steer_angles', 'steer_rates',
           'ab_and_rates', 'steer_rate_gradient', 'WheelCommand',
           'contact_speed', 'drive_rates', 'inverse', 'inverse_twist',
           'rigid_fit', 'forward', 'icm_from_steer', 'TWO_PI']
