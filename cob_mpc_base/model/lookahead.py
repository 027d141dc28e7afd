"""
Steer rates and contact speeds along a predicted horizon, in few numpy calls (a speed path).

The desaturation's lookahead needs, every control period, the steer rate and the contact
speed of every wheel at every predicted state. The readable formulas are
``kinematics.ab_and_rates`` (steer rates) and ``kinematics.contact_speed`` at the heading
atan2(b, a) (contact speeds); ``lookahead_table`` computes the same numbers, bit for bit,
laid out for few numpy calls on tiny arrays (test_core_lookahead*.py compares them).
"""

import numpy as np

from .kinematics import SINGULAR_EPS
from ..config import Geometry

_LOOKAHEAD_CONSTANTS: dict = {}
# Rows of the small per-state table ``lookahead_table`` gathers from, and the rows it
# gathers: (c, c, s, s) and (sp, cp, cp, sp) (c, s of theta, cp, sp of phi) so that one
# product makes c sp, c cp, s cp, s sp; then (dphi, dphi) and (dtheta, -dtheta).
_COS_PHI, _COS_TH, _SIN_PHI, _SIN_TH, _DPHI, _DTH, _NEG_DTH = range(7)
_GATHER = (_COS_TH, _COS_TH, _SIN_TH, _SIN_TH, _SIN_PHI, _COS_PHI, _COS_PHI, _SIN_PHI,
           _DPHI, _DPHI, _DTH, _NEG_DTH)


def _lookahead_constants(geom: Geometry, k: int):
    """
    Return the gather index, the axis rows and d_max, offset as 0-d arrays.

    For k states: the index (12, k n) picks, for wheel i of state j at column j n + i,
    the rows of ``_GATHER`` from the flat (7, k) per-state table; the axis rows are
    (y, -x, x, -y) tiled, shape (4, k n). Cached per geometry object and k: numpy
    operations on equal-sized contiguous arrays (and on 0-d arrays rather than Python
    floats) have the least overhead.
    """
    key = (id(geom), k)
    hit = _LOOKAHEAD_CONSTANTS.get(key)
    if hit is None or hit[0] is not geom:
        if len(_LOOKAHEAD_CONSTANTS) > 64:
            _LOOKAHEAD_CONSTANTS.clear()
        x, y = np.tile(geom.axes[:, 0], k), np.tile(geom.axes[:, 1], k)
        state = np.repeat(np.arange(k), geom.n)
        index = np.array([row * k + state for row in _GATHER])
        hit = (geom, index, np.array([y, -x, x, -y]), np.array(float(geom.d_max)),
               np.array(float(geom.offset)))
        _LOOKAHEAD_CONSTANTS[key] = hit
    return hit[1:]


def lookahead_table(geom: Geometry, states, rho: float):
    """
    Return the steer rates and contact speeds along predicted states (K, 4) at one rho.

    Two flat arrays (K n,): wheel i of state j at j n + i. For the pipeline's lookahead,
    every control period, so written for few and cheap numpy calls (the arrays are tiny:
    each call's overhead is what counts): the trigonometry is taken per state, one gather
    lays out everything per (state, wheel) in rows such that quantities that go through
    the same operation sit in one contiguous block, so one call does them all (the four
    products c cp, c sp, s cp, s sp, ...; broadcasting, strided views and ``out=`` cost
    more per call than this). The steer rates are those of ``kinematics.ab_and_rates``,
    bit for bit: each element sees the same operations on the same operands, up to exact
    sign flips and swapped addends. The contact speed is that of
    ``kinematics.contact_speed`` at the heading beta = atan2(b, a): the steering axis
    moves with rho (a, b), along its own heading that is rho |(a, b)|, plus w e for the
    offset.
    """
    st = np.asarray(states, dtype=float).T.copy()          # phi, theta, dphi, dtheta rows
    index, axes, d, offset = _lookahead_constants(geom, st.shape[1])
    per_state = np.concatenate((np.cos(st[:2]), np.sin(st[:2]), st[2:], -st[3:]))
    g = per_state.take(index)                      # (12, K n), rows as in _GATHER
    m = g[:4] * g[4:8]                             # c sp, c cp, s cp, s sp
    q = g[:4] * axes / d                           # c y / d, -c x / d, s x / d, -s y / d
    ba = m[:2] + q[2:]                             # b = c sp + s x / d, a = c cp - s y / d
    # (-da, db) of ab_and_rates: c sp dphi + (s cp + c y / d) dtheta and
    # c cp dphi + (s sp - c x / d) (-dtheta); then a db - b da == b (-da) + a db exactly
    nd = m[:2] * g[8:10] + (m[2:] + q[:2]) * g[10:]
    sq, cross = ba * ba, ba * nd
    n2, num = sq[0] + sq[1], cross[0] + cross[1]
    if n2.size and n2.min() < SINGULAR_EPS:        # a wheel at a singular point (rare)
        sing = n2 < SINGULAR_EPS
        rate = np.where(sing, 0.0, num / np.where(sing, 1.0, n2))
    else:
        rate = num / n2
    return rate, rho * np.sqrt(n2) + rho * g[2] / d * offset


def lookahead_rates(geom: Geometry, states, rho: float):
    """
    Return the steer rates and contact speeds along predicted states (K, 4) at one rho.

    Both (K, n): those of ``lookahead_table``, one row per state.
    """
    rate, vc = lookahead_table(geom, states, rho)
    return rate.reshape(-1, geom.n), vc.reshape(-1, geom.n)


__all__ = ['lookahead_rates', 'lookahead_table']
