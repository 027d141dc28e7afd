"""
Wheel kinematics against closed-form oracles.

Inverse kinematics is checked against the plain rigid-body velocity of the base at the
steering axis, v_i = (vx - w y_i, vy + w x_i), and at the offset contact point; drive rates
against v_c / R + f steer_rate with f = -coupling + e / R written out; steer rates against
finite differences of the steer angles; the rigid fit against numpy's generic least squares.
"""

import math

from cob_mpc_base.config import default_config
from cob_mpc_base.model import kinematics as kin
from cob_mpc_base.model.twist_space import from_sph, to_sph, wrap
from hypothesis import assume, given, settings, strategies as st
import numpy as np
import pytest

CFG = default_config()
G = CFG.geometry
D = G.d_max
R, E = 0.075, 0.022
F = -0.5 + 0.022 / 0.075              # coupling factor of Care-O-bot 3, written out
twists = st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-3.0, 3.0))
rates = st.floats(-3.0, 3.0)


def axis_velocity(twist, p):
    vx, vy, w = twist
    return np.array([vx - w * p[1], vy + w * p[0]])


def away_from_singular(twist, margin=1e-3):
    """All steering axes move (a wheel exactly on the ICM has no heading)."""
    return min(np.hypot(*axis_velocity(twist, p)) for p in G.axes) > margin


@settings(max_examples=200, deadline=None)
@given(twists)
def test_inverse_headings_and_speeds_match_the_point_velocity(twist):
    assume(away_from_singular(twist))
    cmd = kin.inverse_twist(G, *twist)
    vx, vy, w = twist
    for i, p in enumerate(G.axes):
        v = axis_velocity(twist, p)
        beta = cmd.steer[i]
        h = np.array([math.cos(beta), math.sin(beta)])
        # heading along the steering axis' velocity (rho > 0: forwards), nothing sideways
        assert abs(float(wrap(beta - math.atan2(v[1], v[0])))) < 1e-9
        # the contact point c = p + e (sin b, -cos b) moves with the base; along the heading
        c = p + E * np.array([math.sin(beta), -math.cos(beta)])
        vc_vec = np.array([vx - w * c[1], vy + w * c[0]])
        assert abs(vc_vec @ np.array([-h[1], h[0]])) < 1e-12        # no side slip
        v_c = vc_vec @ h
        assert v_c == pytest.approx(np.hypot(*v) + w * E, abs=1e-12)  # |v_i| + w e
        # no ICM motion: steer rates 0, drive rate v_c / R
        assert cmd.steer_rate[i] == 0.0
        assert cmd.drive_rate[i] == pytest.approx(v_c / R, abs=1e-10)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.01, 1.0), st.floats(-3.0, 3.0), st.floats(-1.5, 1.5), rates, rates)
def test_drive_rates_include_the_coupling(rho, phi, theta, dphi, dtheta):
    tw = [float(v) for v in from_sph(rho, phi, theta, D)]
    assume(away_from_singular(tw, 1e-2))
    for r, p, t in ((rho, phi, theta), (-rho, phi + math.pi, -theta)):
        dp, dt = (dphi, dtheta) if r > 0 else (dphi, -dtheta)
        cmd = kin.inverse(G, p, t, r, dp, dt)
        beta = cmd.steer
        for i, pos in enumerate(G.axes):
            h = np.array([math.cos(beta[i]), math.sin(beta[i])])
            c = pos + E * np.array([math.sin(beta[i]), -math.cos(beta[i])])
            v_c = np.array([tw[0] - tw[2] * c[1], tw[1] + tw[2] * c[0]]) @ h
            # drive = v_c / R + f * steer_rate, f = -coupling + e / R
            assert cmd.drive_rate[i] == pytest.approx(v_c / R + F * cmd.steer_rate[i],
                                                      abs=1e-9)
        assert np.allclose(kin.forward(G, cmd.steer, cmd.steer_rate, cmd.drive_rate)[0], tw,
                           atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.01, 1.0), st.floats(-6.0, 6.0), st.floats(-1.55, 1.55), rates, rates)
def test_forward_of_inverse_is_the_twist_with_zero_residual(rho, phi, theta, dphi, dtheta):
    tw = np.array(from_sph(rho, phi, theta, D))
    assume(away_from_singular(tw, 1e-3))
    cmd = kin.inverse(G, phi, theta, rho, dphi, dtheta)
    got, res = kin.forward(G, cmd.steer, cmd.steer_rate, cmd.drive_rate)
    assert np.allclose(got, tw, atol=1e-10)
    assert res < 1e-10


@settings(max_examples=200, deadline=None)
@given(st.floats(-3.0, 3.0), st.floats(-1.5, 1.5), rates, rates)
def test_analytic_steer_rates_match_finite_differences(phi, theta, dphi, dtheta):
    h = 1e-6
    a, b = kin.wheel_ab(G, phi, theta)
    assume(np.min(a * a + b * b) > 1e-2)          # finite differences need a smooth heading
    ana = kin.steer_rates(G, phi, theta, dphi, dtheta)
    up = kin.steer_angles(G, phi + h * dphi, theta + h * dtheta)
    dn = kin.steer_angles(G, phi - h * dphi, theta - h * dtheta)
    fd = wrap(up - dn) / (2 * h)
    assert np.allclose(ana, fd, rtol=1e-5, atol=1e-5)
    # the one-pass hot-path version agrees, and so does the heading Jacobian
    assert np.allclose(kin.ab_and_rates(G, phi, theta, dphi, dtheta)[2], ana, atol=1e-12)
    gp, gt = kin.steer_rate_gradient(G, phi, theta)
    assert np.allclose(gp * dphi + gt * dtheta, ana, atol=1e-12)


def test_steer_angles_are_unwrapped_towards_the_previous_ones():
    prev = np.array([10.0, -7.0, 3.5, 0.0])
    beta = kin.steer_angles(G, 0.4, 0.2, prev)
    assert np.all(np.abs(beta - prev) <= math.pi + 1e-12)
    assert np.allclose(wrap(beta - kin.steer_angles(G, 0.4, 0.2)), 0.0, atol=1e-12)
    # a wheel exactly at its singular point keeps its previous angle
    phi_s, th_s = math.atan2(-0.235, 0.185), math.pi / 4          # fl's singular point
    beta = kin.steer_angles(G, phi_s, th_s, prev)
    assert beta[0] == prev[0]


@settings(max_examples=100, deadline=None)
@given(st.floats(0.01, 1.0), st.floats(-3.0, 3.0), st.floats(-1.5, 1.5), rates, rates)
def test_equivalent_targets_give_identical_contact_velocities(rho, phi, theta, dphi, dtheta):
    tw = np.array(from_sph(rho, phi, theta, D))
    assume(away_from_singular(tw, 1e-2))
    forms = [(rho, phi, theta, dphi, dtheta), (-rho, phi + math.pi, -theta, dphi, -dtheta),
             (rho, phi + 2 * math.pi, theta, dphi, dtheta),
             (-rho, phi - math.pi, -theta, dphi, -dtheta)]
    ref = None
    for r, p, t, dp, dt in forms:
        cmd = kin.inverse(G, p, t, r, dp, dt)
        v_c = R * (cmd.drive_rate - F * cmd.steer_rate)
        h = np.stack([np.cos(cmd.steer), np.sin(cmd.steer)], axis=1)
        c = G.axes + E * np.stack([np.sin(cmd.steer), -np.cos(cmd.steer)], axis=1)
        # the velocity each wheel rolls with is the base's velocity at its contact point
        base_at_c = np.stack([tw[0] - tw[2] * c[:, 1], tw[1] + tw[2] * c[:, 0]], axis=1)
        assert np.allclose(v_c[:, None] * h, base_at_c, atol=1e-10)
        # and the steering axes move identically in every form
        v_axis = v_c[:, None] * h - tw[2] * E * h
        if ref is None:
            ref = v_axis
        assert np.allclose(v_axis, ref, atol=1e-10)
        assert np.allclose(kin.forward(G, cmd.steer, cmd.steer_rate, cmd.drive_rate)[0], tw,
                           atol=1e-9)


def lstsq_fit(beta, v_c):
    """Return the generic least-squares fit of the contact velocities (oracle of rigid_fit)."""
    c = G.axes + E * np.stack([np.sin(beta), -np.cos(beta)], axis=1)
    rows, rhs = [], []
    for i in range(len(beta)):
        rows += [[1.0, 0.0, -c[i, 1]], [0.0, 1.0, c[i, 0]]]
        rhs += [v_c[i] * math.cos(beta[i]), v_c[i] * math.sin(beta[i])]
    A, b = np.array(rows), np.array(rhs)
    tw = np.linalg.lstsq(A, b, rcond=None)[0]
    return tw, math.sqrt(((A @ tw - b) ** 2).sum() / len(beta))


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-7.0, 7.0), min_size=4, max_size=4),
       st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4))
def test_rigid_fit_is_the_least_squares_twist(beta, v_c):
    beta, v_c = np.array(beta), np.array(v_c)
    tw, res = kin.rigid_fit(G, beta, v_c)
    tw_o, res_o = lstsq_fit(beta, v_c)
    assert np.allclose(tw, tw_o, atol=1e-9)
    assert float(res) == pytest.approx(res_o, abs=1e-9)


def test_one_wheel_out_of_step_shows_as_residual():
    tw = (0.2, 0.1, 0.5)
    cmd = kin.inverse_twist(G, *tw)
    v_c = R * (cmd.drive_rate - F * cmd.steer_rate)
    bad = v_c.copy()
    bad[2] += 0.1                      # one wheel rolls 0.1 m/s faster than the others
    _, res = kin.rigid_fit(G, cmd.steer, bad)
    assert res == pytest.approx(lstsq_fit(cmd.steer, bad)[1], abs=1e-12)
    assert 0.02 < res < 0.1


def test_icm_from_steer_recovers_the_icm():
    for phi, theta in ((0.0, 0.0), (1.0, 0.4), (-2.5, -1.1), (2.9, 1.3)):
        beta = kin.steer_angles(G, phi, theta)
        p, t, mis = kin.icm_from_steer(G, beta)
        assert mis < 1e-3
        assert np.allclose(wrap(kin.steer_angles(G, p, t) - beta), 0.0, atol=2e-3)


def test_to_sph_of_inverse_twist_round_trip():
    for tw in ((0.3, 0.0, 0.0), (0.0, 0.0, 1.0), (-0.1, 0.2, -0.4)):
        rho, phi, theta = to_sph(*tw, D)
        cmd = kin.inverse(G, phi, theta, rho, 0.0, 0.0)
        assert np.allclose(kin.forward(G, cmd.steer, cmd.steer_rate, cmd.drive_rate)[0], tw,
                           atol=1e-12)
