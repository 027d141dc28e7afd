"""
Twist space: spherical round trip, ICM, singular points, equivalent representations.

Oracles are the closed forms of doc/design.md section 1 and the plain point-velocity formula
v_i = (vx - w y_i, vy + w x_i), not the code's own helpers.
"""

import math

from cob_mpc_base.config import config_from_dict, default_config
from cob_mpc_base.model import kinematics as kin
from cob_mpc_base.model.twist_space import (equivalents, fold_poles, from_sph, icm,
                                            singular_copies, singular_points, to_sph, TWO_PI,
                                            wrap)
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

CFG = default_config()
G = CFG.geometry
D = G.d_max
speed = st.floats(-2.0, 2.0, allow_nan=False)
angle = st.floats(-math.pi + 1e-6, math.pi - 1e-6)


def point_velocity(twist, p):
    vx, vy, w = twist
    return np.array([vx - w * p[1], vy + w * p[0]])


@settings(max_examples=200, deadline=None)
@given(speed, speed, st.floats(-5.0, 5.0))
def test_twist_to_sphere_and_back(vx, vy, w):
    rho, phi, theta = to_sph(vx, vy, w, D)
    assert rho >= 0 and -math.pi <= phi <= math.pi and -math.pi / 2 <= theta <= math.pi / 2
    assert rho == pytest.approx(math.sqrt(vx * vx + vy * vy + (w * D) ** 2), abs=1e-12)
    back = from_sph(rho, phi, theta, D)
    assert np.allclose(back, (vx, vy, w), atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.floats(1e-3, 2.0), angle, st.floats(-math.pi / 2 + 1e-6, math.pi / 2 - 1e-6))
def test_sphere_to_twist_and_back(rho, phi, theta):
    tw = from_sph(rho, phi, theta, D)
    assert float(tw[0]) == pytest.approx(rho * math.cos(theta) * math.cos(phi), abs=1e-12)
    assert float(tw[2]) == pytest.approx(rho * math.sin(theta) / D, abs=1e-12)
    r2, p2, t2 = to_sph(*(float(v) for v in tw), D)
    assert r2 == pytest.approx(rho, abs=1e-12)
    assert t2 == pytest.approx(theta, abs=1e-9)
    if abs(math.cos(theta)) > 1e-6:             # phi is undefined for pure rotation
        assert abs(float(wrap(p2 - phi))) < 1e-7


@settings(max_examples=100, deadline=None)
@given(st.floats(0.05, 2.0), angle, st.floats(0.05, math.pi / 2 - 0.05))
def test_the_icm_does_not_move(rho, phi, theta):
    for th in (theta, -theta):
        tw = [float(v) for v in from_sph(rho, phi, th, D)]
        c = icm(phi, th, D)
        assert np.allclose(point_velocity(tw, c), 0.0, atol=1e-12)


def test_pure_translation_has_the_icm_at_infinity():
    c = icm(0.3, 0.0, D)
    assert np.all(np.isinf(c[np.abs([math.sin(0.3), math.cos(0.3)]) > 0]))


def singular_closed_form(x, y, d):
    """(phi_i, theta_i) of doc/design.md section 2: the ICM on the steering axis p_i."""
    return math.atan2(-x, y), math.atan(d / math.hypot(x, y))


def test_singular_points_of_cob3_in_closed_form():
    pts = singular_points(G)
    assert pts.shape == (8, 3)
    for i, (x, y) in enumerate(G.axes):
        phi, th = singular_closed_form(x, y, D)
        assert [phi, th, i] in pts.tolist()
        anti = [float(wrap(phi + math.pi)), -th, i]
        assert np.any(np.all(np.isclose(pts, anti, atol=1e-12), axis=1))
    # Care-O-bot 3: |p_i| = d_max, so theta_i = pi/4 for every wheel
    assert np.allclose(np.abs(pts[:, 1]), math.pi / 4)


def check_singular(geom):
    pts = singular_copies(geom, -3 * math.pi, 3 * math.pi)
    a, b = kin.wheel_ab(geom, pts[:, 0], pts[:, 1])
    own = pts[:, 2].astype(int)
    rows = np.arange(len(pts))
    # exactly zero up to rounding: a_i = b_i = 0 at wheel i's own points
    assert np.abs(a[rows, own]).max() < 1e-14
    assert np.abs(b[rows, own]).max() < 1e-14
    # and the ICM there is the steering axis itself (antipodes included)
    for (phi, th, w) in pts:
        assert np.allclose(icm(phi, th, geom.d_max), geom.axes[int(w)], atol=1e-12)
    # copies are 2 pi apart and cover the range asked for
    base = singular_points(geom)
    for p in base:
        for m in (-2, -1, 0, 1, 2):
            q = p + [TWO_PI * m, 0.0, 0.0]
            if -3 * math.pi <= q[0] <= 3 * math.pi:
                assert np.any(np.all(np.isclose(pts, q, atol=1e-12), axis=1))


def test_a_and_b_vanish_exactly_at_the_singular_points():
    check_singular(G)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.6, 0.6), st.floats(-0.6, 0.6)), min_size=3,
                max_size=6, unique=True))
def test_singular_points_of_other_geometries(axes):
    axes = [(x, y) for x, y in axes if math.hypot(x, y) > 0.05]
    keys = {(round(x, 3), round(y, 3)) for x, y in axes}
    if len(axes) < 3 or len(keys) < len(axes):
        return
    n = len(axes)
    geom = config_from_dict({
        'wheel_names': [f'w{i}' for i in range(n)],
        'steer_joints': [f's{i}' for i in range(n)], 'drive_joints': [f'd{i}' for i in range(n)],
        'wheel_x': [x for x, _ in axes], 'wheel_y': [y for _, y in axes],
        'steer_lower': [-1e9] * n, 'steer_upper': [1e9] * n}).geometry
    check_singular(geom)


@settings(max_examples=100, deadline=None)
@given(st.floats(0.01, 1.0), angle, st.floats(-1.5, 1.5), st.floats(-10.0, 10.0))
def test_equivalent_forms_are_the_same_twist(rho, phi, theta, ref):
    tw = np.array(from_sph(rho, phi, theta, D))
    cands = equivalents(rho, phi, theta, ref)
    assert len(cands) == 6
    for r, p, t in cands:
        assert np.allclose(from_sph(r, p, t, D), tw, atol=1e-12)
    # the direct form and the flipped one, each near the reference
    direct = [p for r, p, t in cands if r > 0]
    flipped = [p for r, p, t in cands if r < 0]
    assert min(abs(p - ref) for p in direct) <= math.pi + 1e-9
    assert min(abs(p - ref) for p in flipped) <= math.pi + 1e-9


def test_fold_poles_keeps_the_direction_and_lands_within_the_poles():
    # (phi, theta) beyond a pole and its fold are the same twist direction (rho > 0)
    rng = np.random.default_rng(3)
    phi = rng.uniform(-math.pi, math.pi, 400)
    theta = rng.uniform(-math.pi, math.pi, 400)
    fp, ft = fold_poles(phi, theta)
    assert np.all(np.abs(ft) <= math.pi / 2)
    np.testing.assert_allclose(np.array(from_sph(1.0, fp, ft, D)),
                               np.array(from_sph(1.0, phi, theta, D)), atol=1e-12)
    inside = np.abs(theta) <= math.pi / 2
    assert np.array_equal(fp[inside], phi[inside]) and np.array_equal(ft[inside], theta[inside])
    p, t = fold_poles(0.3, 2.0)                          # by hand: (0.3 + pi, pi - 2)
    assert (float(p), float(t)) == (0.3 + math.pi, math.pi - 2.0)
    p, t = fold_poles(-1.0, -2.5)                        # (-1 + pi, -pi + 2.5)
    assert (float(p), float(t)) == (-1.0 + math.pi, -math.pi + 2.5)
