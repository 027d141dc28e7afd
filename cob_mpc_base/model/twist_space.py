"""
Twist space in spherical coordinates (doc/design.md, section 1): (vx, vy, w) <-> (rho, phi, theta).

(phi, theta) fix the instantaneous centre of motion (ICM), rho scales the speed. The
singular points of wheel i are the (phi, theta) where the ICM lies on its steering axis.
(phi + pi, -theta, -rho) and (phi + 2 pi m, theta, rho) are the same twist: the choice
among them is made for all wheels together (``choose_target``).
"""

from typing import Tuple

import numpy as np

from ..config import Geometry

TWO_PI = 2.0 * np.pi


def wrap(a):
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(a, dtype=float) + np.pi) % TWO_PI - np.pi


def to_sph(vx: float, vy: float, w: float, d_max: float) -> Tuple[float, float, float]:
    """Twist -> (rho, phi, theta), theta in [-pi/2, pi/2], phi in (-pi, pi]."""
    lin = np.hypot(vx, vy)
    rho = float(np.sqrt(vx * vx + vy * vy + (w * d_max) ** 2))
    return rho, float(np.arctan2(vy, vx)), float(np.arctan2(w * d_max, lin))


def from_sph(rho, phi, theta, d_max: float):
    """(rho, phi, theta) -> twist (vx, vy, w); works elementwise and for rho < 0."""
    rho, phi, theta = (np.asarray(x, dtype=float) for x in (rho, phi, theta))
    c = np.cos(theta)
    return rho * c * np.cos(phi), rho * c * np.sin(phi), rho * np.sin(theta) / d_max


def fold_poles(phi, theta):
    """
    Fold points beyond a pole back into |theta| <= pi/2, elementwise.

    (phi + pi, +-pi - theta) is the same ICM as (phi, theta): where |theta| > pi/2 that
    form is returned (with the sign of theta), elsewhere the point is unchanged. theta is
    expected in [-pi, pi) (wrap it first).
    """
    phi, theta = np.asarray(phi, dtype=float), np.asarray(theta, dtype=float)
    far = np.abs(theta) > np.pi / 2
    return np.where(far, phi + np.pi, phi), np.where(far, np.sign(theta) * np.pi - theta, theta)


def icm(phi: float, theta: float, d_max: float) -> np.ndarray:
    """ICM position in base_link [m]; infinite (inf * direction) for pure translation."""
    s = np.sin(theta)
    if abs(s) < 1e-12:
        return np.array([-np.sin(phi), np.cos(phi)]) * np.inf
    return d_max * np.cos(theta) / s * np.array([-np.sin(phi), np.cos(phi)])


def singular_points(geom: Geometry) -> np.ndarray:
    """
    (2n, 3) rows (phi_i, theta_i, wheel index): each wheel's point and its antipode.

    Wheel i is singular where a_i = b_i = 0: phi_i = atan2(-x_i, y_i),
    theta_i = atan(d_max / |p_i|), and at (phi_i + pi, -theta_i). phi is periodic, so
    every 2 pi copy is singular too (see ``singular_copies``).
    """
    x, y = geom.axes[:, 0], geom.axes[:, 1]
    phi = np.arctan2(-x, y)
    th = np.arctan(geom.d_max / np.hypot(x, y))
    idx = np.arange(geom.n, dtype=float)
    pos = np.column_stack([phi, th, idx])
    neg = np.column_stack([wrap(phi + np.pi), -th, idx])
    return np.vstack([pos, neg])


def singular_copies(geom: Geometry, phi_lo: float, phi_hi: float) -> np.ndarray:
    """Every 2 pi copy of the singular points with phi in [phi_lo - pi, phi_hi + pi]."""
    base = singular_points(geom)
    m_lo = int(np.floor((phi_lo - np.pi - np.pi) / TWO_PI))
    m_hi = int(np.ceil((phi_hi + np.pi + np.pi) / TWO_PI))
    rows = [base + np.array([TWO_PI * m, 0.0, 0.0]) for m in range(m_lo, m_hi + 1)]
    pts = np.vstack(rows)
    keep = (pts[:, 0] >= phi_lo - np.pi) & (pts[:, 0] <= phi_hi + np.pi)
    return pts[keep]


def equivalents(rho: float, phi: float, theta: float, phi_ref: float):
    """
    List the equivalent representations of a twist near ``phi_ref``.

    Returns a list of (rho, phi, theta): the direct form and the flipped form
    (phi + pi, -theta, -rho), each at the 2 pi copies of phi within pi of ``phi_ref``
    (plus one either side, so the cheapest is always among them).
    """
    out = []
    for r, p, t in ((rho, phi, theta), (-rho, phi + np.pi, -theta)):
        base = phi_ref + float(wrap(p - phi_ref))
        for m in (-1, 0, 1):
            out.append((r, base + TWO_PI * m, t))
    return out
