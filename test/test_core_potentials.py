"""Repulsive potentials: closed-form values, gradients against finite differences."""

import math

from cob_mpc_base.config import default_config
from cob_mpc_base.icm.potentials import (clearance, distances, faded_radii, potential,
                                         potential_value, R_FLOOR, residuals)
from cob_mpc_base.model.twist_space import singular_copies
from hypothesis import assume, given, settings, strategies as st
import numpy as np
import pytest

CFG = default_config()
PTS = singular_copies(CFG.geometry, -math.pi, math.pi)[:, :2]
K, R0, A, B = 8.0, 1.0, 0.75, 0.45


def closed_form(phi, theta, pts, k, r0, a, b):
    total = 0.0
    for p, t in pts:
        r = math.hypot((phi - p) / a, (theta - t) / b)
        if r <= r0:
            total += k * (1.0 / max(r, R_FLOOR) - 1.0 / r0) ** 2
    return total


@settings(max_examples=200, deadline=None)
@given(st.floats(-4.0, 4.0), st.floats(-1.6, 1.6))
def test_value_is_the_closed_form(phi, theta):
    for k, r0, a, b in ((K, R0, A, B), (0.05, 1.2, 0.5, 0.15)):
        assert float(potential_value(phi, theta, PTS, k, r0, a, b)) == \
            pytest.approx(closed_form(phi, theta, PTS, k, r0, a, b), rel=1e-12, abs=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.floats(-4.0, 4.0), st.floats(-1.6, 1.6))
def test_gradient_matches_finite_differences(phi, theta):
    r, _, _ = distances(phi, theta, PTS, A, B)
    # away from the kink at r = r0 (the potential is C1 there but not C2) and the floor
    assume(np.all(np.abs(r - R0) > 1e-3) and np.all(r > 0.05))
    j, gp, gt = potential(phi, theta, PTS, K, R0, A, B)
    h = 1e-6
    fp = (potential_value(phi + h, theta, PTS, K, R0, A, B)
          - potential_value(phi - h, theta, PTS, K, R0, A, B)) / (2 * h)
    ft = (potential_value(phi, theta + h, PTS, K, R0, A, B)
          - potential_value(phi, theta - h, PTS, K, R0, A, B)) / (2 * h)
    scale = 1.0 + abs(float(gp)) + abs(float(gt))
    assert float(gp) == pytest.approx(float(fp), abs=1e-5 * scale)
    assert float(gt) == pytest.approx(float(ft), abs=1e-5 * scale)
    assert float(j) == pytest.approx(float(potential_value(phi, theta, PTS, K, R0, A, B)))


@settings(max_examples=100, deadline=None)
@given(st.floats(-4.0, 4.0), st.floats(-1.6, 1.6))
def test_residual_jacobian_matches_finite_differences(phi, theta):
    r, _, _ = distances(phi, theta, PTS, A, B)
    assume(np.all(np.abs(r - R0) > 1e-3) and np.all(r > 0.05))
    e, ep, et = residuals(phi, theta, PTS, K, R0, A, B)
    assert float((e * e).sum()) == pytest.approx(float(potential_value(phi, theta, PTS, K, R0,
                                                                       A, B)))
    h = 1e-7
    fp = (residuals(phi + h, theta, PTS, K, R0, A, B)[0]
          - residuals(phi - h, theta, PTS, K, R0, A, B)[0]) / (2 * h)
    ft = (residuals(phi, theta + h, PTS, K, R0, A, B)[0]
          - residuals(phi, theta - h, PTS, K, R0, A, B)[0]) / (2 * h)
    assert np.allclose(ep, fp, rtol=1e-5, atol=1e-5)
    assert np.allclose(et, ft, rtol=1e-5, atol=1e-5)


def test_per_point_radius_and_gain():
    pts = np.array([[0.0, 0.0], [1.0, 0.0]])
    k = np.array([2.0, 0.0])
    r0 = np.array([1.0, 5.0])
    # at (0.25, 0): r = 0.5 from the first point (k = 2), the second has no gain
    v = float(potential_value(0.25, 0.0, pts, k, r0, 0.5, 0.5))
    assert v == pytest.approx(2.0 * (1 / 0.5 - 1.0) ** 2)


def test_zero_outside_and_finite_at_the_point():
    p, t = PTS[0]
    assert float(potential_value(p + 1.01 * A * R0, t, PTS[:1], K, R0, A, B)) == 0.0
    j, gp, gt = potential(p, t, PTS[:1], K, R0, A, B)
    assert math.isfinite(float(j)) and float(gp) == 0.0 and float(gt) == 0.0
    assert float(j) == pytest.approx(K * (1 / R_FLOOR - 1 / R0) ** 2)


def test_vectorised_over_a_horizon():
    phi = np.linspace(-2, 2, 17)
    theta = np.linspace(-1, 1, 17)
    j, gp, gt = potential(phi, theta, PTS, K, R0, A, B)
    assert j.shape == gp.shape == gt.shape == (17,)
    for i in range(17):
        assert j[i] == pytest.approx(closed_form(phi[i], theta[i], PTS, K, R0, A, B))
    grid = potential_value(phi[:, None], theta[None, :], PTS, K, R0, A, B)
    assert grid.shape == (17, 17)
    c = clearance(phi, theta, PTS, A, B)
    assert np.allclose(c, [min(math.hypot((x - p) / A, (y - q) / B) for p, q in PTS)
                           for x, y in zip(phi, theta)])


def test_faded_radii_keep_the_target_outside():
    """r0_i = min(r0, r_t,i / (1 + fade)): unchanged far from the target, faded near it."""
    r_t = np.array([0.0, 0.3, 1.25, 2.0, 9.0])
    r = faded_radii(1.0, r_t, 0.25)
    np.testing.assert_allclose(r, [0.0, 0.24, 1.0, 1.0, 1.0], rtol=0, atol=1e-15)
    inside = r_t > 0.0
    assert np.all(r_t[inside] >= (1.0 + 0.25) * r[inside] * (1 - 1e-15))
    assert faded_radii(0.5, 0.3, 0.0) == 0.3            # no margin: the target on the rim
