"""Tests of the MPC (cob_mpc_base/icm/mpc/): closed-form oracles, no snapshots."""

import math

from cob_mpc_base.config import default_config
from cob_mpc_base.evaluation.metrics import reversals
from cob_mpc_base.evaluation.scenarios import design_points
from cob_mpc_base.icm.mpc.controller import Mpc
from cob_mpc_base.icm.mpc.paper import costates, input_costates
from cob_mpc_base.icm.pf import PotentialField
from cob_mpc_base.icm.potentials import faded_radii, potential, potential_value, residuals
from cob_mpc_base.model.twist_space import singular_copies, singular_points
from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
import pytest
from scipy.optimize import minimize

CFG = default_config()
SING = singular_points(CFG.geometry)[:, :2]
BL_PLUS = SING[1]                       # wheel bl, (0.904, pi/4)


def closed_loop(ctrl, x, target, steps):
    """Run an ICM controller alone (no pipeline) and return the states visited."""
    xs = [np.asarray(x, dtype=float)]
    for _ in range(steps):
        xs.append(np.asarray(ctrl.step(xs[-1], target).x_next, dtype=float))
    return np.array(xs)


def numeric_gradient(mpc, x, target, U, h=1e-6):
    """Central differences of Mpc.cost."""
    eye = np.eye(len(U))
    return np.array([(mpc.cost(x, target, U + h * e) - mpc.cost(x, target, U - h * e)) / (2 * h)
                     for e in eye])


# ---------------------------------------------------------------------- model
def test_dynamics_and_horizon():
    """x_next is A x + B u_0; the horizon is the rollout of A, B from x."""
    mpc = Mpc(CFG)
    dt = CFG.period
    x = np.array([0.3, -0.2, 0.5, -0.4])
    res = mpc.step(x, np.array([1.0, 0.5]))
    U = mpc._U.reshape(2, -1)
    assert res.horizon.shape == (CFG.mpc.horizon + 1, 4)
    np.testing.assert_array_equal(res.horizon[0], x)
    A = np.block([[np.eye(2), dt * np.eye(2)], [np.zeros((2, 2)), np.eye(2)]])
    B = np.vstack([0.5 * dt * dt * np.eye(2), dt * np.eye(2)])
    xk = x.copy()
    for k in range(CFG.mpc.horizon):
        xk = A @ xk + B @ U[:, k]
        np.testing.assert_allclose(res.horizon[k + 1], xk, atol=1e-12)
    np.testing.assert_allclose(res.x_next, A @ x + B @ U[:, 0], atol=1e-12)
    np.testing.assert_allclose(mpc.predict(x, mpc._U), res.horizon, atol=1e-12)


def test_warm_start_is_shifted_solution():
    """The warm start is the previous solution shifted by one step, last input repeated."""
    mpc = Mpc(CFG)
    mpc.step(np.array([0.0, 0.0, 0.0, 0.0]), np.array([1.0, 0.3]))
    U = mpc._U.reshape(2, -1)
    W = mpc.warm_start().reshape(2, -1)
    np.testing.assert_array_equal(W[:, :-1], U[:, 1:])
    np.testing.assert_array_equal(W[:, -1], U[:, -1])
    mpc.reset()
    assert not mpc.warm_start().any()


def test_gradient_and_costates_match_finite_differences():
    """Condensed gradient and the PMP costates both give dJ/dU (potentials active)."""
    mpc = Mpc(CFG)
    rng = np.random.default_rng(3)
    x = np.r_[BL_PLUS + [0.25, -0.1], 1.0, 0.5]     # inside the bl+ region, moving
    target = np.array([2.0, 1.1])
    U = rng.normal(0.0, 3.0, 2 * CFG.mpc.horizon)
    fd = numeric_gradient(mpc, x, target, U)
    mpc.cost(x, target, U)
    assert mpc.costs.last.e.any(), 'the test point should have active potentials'
    np.testing.assert_allclose(mpc.gradient(U), fd, rtol=1e-5, atol=1e-7)
    _, bl = costates(mpc.costs, 0)
    dH = mpc.costs.r * U + np.concatenate([bl[:, 0], bl[:, 1]])
    np.testing.assert_allclose(dH, fd, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize('seed', range(6))
def test_input_costates_are_the_costate_loop_bit_for_bit(seed):
    """The loop-free costates of the paper's step equal the readable backward loop exactly."""
    mpc = Mpc(CFG, paper=True)
    rng = np.random.default_rng(seed)
    x = np.r_[BL_PLUS + rng.normal(0.0, 0.3, 2), rng.normal(0.0, 2.0, 2)]
    target = BL_PLUS + rng.normal(0.0, 1.5, 2)          # far targets saturate the reference
    U = rng.normal(0.0, 4.0, 2 * CFG.mpc.horizon)
    mpc.cost(x, target, U)
    _, bl = costates(mpc.costs, 0)
    fast = input_costates(mpc.costs, 0)
    np.testing.assert_array_equal(fast, np.concatenate([bl[:, 0], bl[:, 1]]))
    assert fast.shape == (2 * CFG.mpc.horizon,) and np.abs(fast).max() > 0.0


@pytest.mark.parametrize('seed', range(8))
def test_flat_gradient_is_the_readable_gradient_bit_for_bit(seed):
    """``gradient_flat`` equals ``gradient_z`` exactly: saturated, linear, potentials, route."""
    rng = np.random.default_rng(seed)
    x = np.r_[BL_PLUS + rng.normal(0.0, 0.3, 2), rng.normal(0.0, 2.0, 2)]
    target = BL_PLUS + rng.normal(0.0, 1.5 if seed % 2 else 0.05, 2)
    U = rng.normal(0.0, 4.0, 2 * CFG.mpc.horizon)
    for mpc in (Mpc(CFG, paper=True), PositionTracking(CFG), StatePositionTracking(CFG)):
        mpc.cost(x, target, np.stack([rng.normal(0.0, 4.0, U.size), U]))
        for i in (0, 1):
            gp, gv = mpc.costs.gradient_z(i)
            fp, fv = mpc.costs.gradient_flat(i)
            np.testing.assert_array_equal(fp, np.concatenate([gp[:, 0], gp[:, 1]]))
            np.testing.assert_array_equal(fv, np.concatenate([gv[:, 0], gv[:, 1]]))


@pytest.mark.parametrize('seed', range(6))
def test_saturated_jacobian_is_the_entry_by_entry_formula_bit_for_bit(seed):
    """dv_d/dp as one (2, 2, N) array equals the four entries written out, exactly."""
    rng = np.random.default_rng(seed)
    mpc = Mpc(CFG)
    x = np.r_[rng.normal(0.0, 1.0, 2), rng.normal(0.0, 2.0, 2)]
    mpc.cost(x, x[:2] + rng.normal(0.0, 2.0, 2), rng.normal(0.0, 4.0, (3, 2 * mpc.n)))
    for i in range(3):
        kind, D = mpc.costs.reference_jacobian(i)
        assert kind == 'full'
        np.testing.assert_array_equal(D, mpc.costs.reference_jacobian_entries(i))
        np.testing.assert_array_equal(mpc.costs.saturated_jacobian(i).transpose(2, 0, 1), D)


def test_flat_gradient_cases_are_reached():
    """The bit-for-bit test above meets a saturated reference with active potentials."""
    mpc = Mpc(CFG, paper=True)
    x = np.r_[BL_PLUS + [0.25, -0.1], 1.0, 0.5]
    mpc.cost(x, np.array([3.0, -1.0]), np.zeros(2 * CFG.mpc.horizon))
    assert mpc.costs.last.inv is not None and mpc.costs.last.inv[0].min() < 1.0
    assert mpc.costs.potential_active(0) is not None


class PositionTracking(Mpc):
    """A reference independent of the prediction plus a position term (as the route's)."""

    def velocity_reference(self, pos, target):
        shape = pos.shape[:-2] + (self.n, 2)
        return np.broadcast_to(np.array([0.8, -0.3]), shape), np.zeros(shape + (2,))

    def position_reference(self, x0, target):
        k = np.arange(1, self.n + 1)[:, None] * self.dt
        return x0[:2] + k * np.array([0.8, -0.3]), np.array([40.0, 25.0])


class StatePositionTracking(PositionTracking):
    """The same reference declared as a function of the state (``state_velocity_reference``)."""

    def velocity_reference(self, pos, target):
        raise AssertionError('not called when state_velocity_reference gives the reference')

    def state_velocity_reference(self, x0, target):
        return np.tile([0.8, -0.3], (self.n, 1))


class KeptReference(Mpc):
    """A reference of the state kept as the same array objects for three cycles at a time."""

    def __init__(self, cfg):
        super().__init__(cfg)
        self.cycle, self.kept = 0, None

    def refs(self, x0):
        if self.cycle % 3 == 0 or self.kept is None:      # new arrays every third cycle
            k = np.arange(1, self.n + 1)[:, None] * self.dt
            v = np.array([0.8, -0.3]) + 0.01 * self.cycle
            self.kept = (np.tile(v, (self.n, 1)), x0[:2] + k * v, np.array([40.0, 25.0]))
        return self.kept

    def state_velocity_reference(self, x0, target):
        return self.refs(x0)[0]

    def position_reference(self, x0, target):
        _, pref, w = self.refs(x0)
        return pref, w

    def step(self, x, target):
        res = super().step(x, target)
        self.cycle += 1
        return res


class CopiedReference(KeptReference):
    """The same values as new array objects every cycle."""

    def state_velocity_reference(self, x0, target):
        return self.refs(x0)[0].copy()

    def position_reference(self, x0, target):
        _, pref, w = self.refs(x0)
        return pref.copy(), w.copy()


def test_kept_reference_arrays_are_reused_exactly():
    """Reference arrays that come back as the same objects give exactly the solve of copies."""
    a, b = KeptReference(CFG), CopiedReference(CFG)
    x = np.array([0.3, -0.4, 0.2, 0.1])
    for _ in range(30):
        ra, rb = a.step(x, np.array([1.0, 0.0])), b.step(x, np.array([1.0, 0.0]))
        np.testing.assert_array_equal(ra.horizon, rb.horizon)
        x = ra.x_next
    assert a.costs.refs.of[0] is a.kept[0]


def test_state_velocity_reference_is_the_same_problem():
    """Declaring the reference a function of the state changes nothing but the cost of it."""
    a, b = PositionTracking(CFG), StatePositionTracking(CFG)
    xa = xb = np.array([0.3, -0.4, 0.2, 0.1])
    for _ in range(40):
        ra, rb = a.step(xa, np.array([1.0, 0.0])), b.step(xb, np.array([1.0, 0.0]))
        np.testing.assert_allclose(rb.horizon, ra.horizon, rtol=1e-9, atol=1e-12)
        assert rb.iterations == ra.iterations
        xa, xb = ra.x_next, rb.x_next


def test_exact_newton_step_of_a_state_reference():
    """A reference of the state only, no potential in reach: one step to the minimum."""
    mpc = StatePositionTracking(CFG)
    x, target = np.array([0.3, 0.3, 0.75, -0.25]), np.array([1.0, 0.0])
    U0 = np.random.default_rng(5).normal(0.0, 0.3, 2 * mpc.n)
    U, J, it = mpc.solve(x, target, U0)
    assert it == 1 and mpc.costs.points.boxes and mpc.costs.skip_pot   # near, not in reach
    assert J == pytest.approx(mpc.cost(x, target, U), rel=1e-12)     # the analytic cost
    assert np.abs(mpc.gradient(U)).max() < 1e-9                      # at the minimum
    np.testing.assert_allclose(mpc.predict(x, U)[1:], mpc.solution.Z.reshape(4, mpc.n).T,
                               atol=1e-12)
    assert J <= mpc.cost(x, target, U0) and J <= mpc.cost(x, target, np.zeros_like(U))


GN_CASES = {    # (controller class, state, target, kind of dv_d/dp, potentials active)
    'unsaturated': (Mpc, [0.2, 0.1, 0.0, 0.0], [0.25, 0.12], 'lin', False),
    'saturated': (Mpc, [0.2, 0.1, 0.5, 0.0], [2.5, 1.2], 'full', False),
    'saturated near bl+': (Mpc, list(BL_PLUS + [0.25, -0.1]) + [1.0, 0.5], [2.0, 1.1],
                           'full', True),
    'unsaturated near bl+': (Mpc, list(BL_PLUS + [0.2, -0.08]) + [0.0, 0.0],
                             list(BL_PLUS + [0.3, -0.1]), 'lin', True),
    'position reference': (PositionTracking, [0.3, -0.4, 0.2, 0.1], [1.0, 0.0], 'zero',
                           False),
    'state reference': (StatePositionTracking, [0.3, -0.4, 0.2, 0.1], [1.0, 0.0], 'zero',
                        False),
    'position reference near bl+': (PositionTracking, list(BL_PLUS + [0.2, -0.08]) + [0.0, 0.0],
                                    [2.0, 1.1], 'zero', True),
}


@pytest.mark.parametrize('case', sorted(GN_CASES))
def test_gauss_newton_step_of_every_kind(case):
    """
    The step's gradient is dJ/dU, its matrix the Gauss-Newton one, whichever path it takes.

    The constant systems (reference Jacobian 'lin' or 'zero', no potential active) use a
    cached inverse; the others build and solve H. Both are checked against finite
    differences and against H = J' J + r I formed here from the readable formulas of
    the residuals' Jacobians (the step must solve H d = -g).
    """
    cls, x, target, kind, active = GN_CASES[case]
    mpc = cls(CFG)
    x, target = np.asarray(x, dtype=float), np.asarray(target, dtype=float)
    rng = np.random.default_rng(7)
    U = rng.normal(0.0, 0.1, 2 * CFG.mpc.horizon)
    fd = numeric_gradient(mpc, x, target, U)
    mpc.cost(x, target, U)
    assert mpc.costs.reference_jacobian(0)[0] == kind
    assert bool(mpc.costs.last.e.any()) is active
    d, g, _ = mpc.solver.step(U, 0)
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(mpc.gradient(U), fd, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(g, mpc.gradient(U), rtol=1e-10, atol=1e-12)
    # H = J' J + r I from the readable formulas at the predicted positions P (N, 2):
    # dv_d/dp of ``velocity_reference`` (the flat fast path must give the same), the rate
    # residuals' Jacobian sqrt(Q) (M_v - D M_p), the potentials' of ``potentials.residuals``
    n, hor, m = mpc.n, mpc.horizon, CFG.mpc
    P = mpc.predict(x, U)[1:, :2]
    D = np.zeros((n, 2, 2)) if kind == 'zero' else mpc.velocity_reference(P, target)[1]
    if kind == 'full':
        np.testing.assert_allclose(mpc.costs.reference_jacobian(0)[1], D, rtol=1e-12,
                                   atol=1e-12)
    Mp, Mv = hor.M[:2 * n], hor.M[2 * n:]
    Dblock = np.block([[np.diag(D[:, 0, 0]), np.diag(D[:, 0, 1])],
                       [np.diag(D[:, 1, 0]), np.diag(D[:, 1, 1])]])
    Jt = np.diag(np.repeat(np.sqrt([m.q_dphi, m.q_dtheta]), n)) @ (Mv - Dblock @ Mp)
    H = Jt.T @ Jt + m.r_input * np.eye(2 * n)
    if mpc.costs.pref is not None:
        H += Mp.T @ np.diag(np.repeat(mpc.costs.pref[1], n)) @ Mp
    pts = mpc.costs.points
    _, ep, et = residuals(P[:, 0], P[:, 1], pts.pts, m.k_rep, pts.r0, m.a, m.b)   # (N, M)
    Jp = np.concatenate([(ep.T[:, :, None] * hor.Tp).reshape(-1, n),
                         (et.T[:, :, None] * hor.Tp).reshape(-1, n)], axis=1)
    assert bool(np.abs(Jp).max(initial=0.0) > 0.0) is active
    H += 2.0 * Jp.T @ Jp
    np.testing.assert_allclose(H @ d, -g, rtol=1e-8, atol=1e-9 * np.abs(g).max())
    # a descent direction; and the same point solved again gives the same step
    assert g @ d < 0.0
    d2 = mpc.solver.step(U, 0)[0]
    np.testing.assert_array_equal(d, d2)


@pytest.mark.parametrize('case', sorted(GN_CASES))
def test_cost_is_the_readable_formula(case):
    """
    J of a batch is the cost written out from the prediction, the hooks and potentials.py.

    The flat evaluation (the own reference inlined, the potentials' residuals formed only
    near a region) against J = sum_k [1/2 q (v_k - v_d(p_k))^2 + potentials] + 1/2 r |U|^2
    (+ the position term) computed from ``predict``, ``velocity_reference`` and
    ``potentials.potential_value`` with the faded radii.
    """
    cls, x, target, _, _ = GN_CASES[case]
    m = CFG.mpc
    mpc = cls(CFG)
    x, target = np.asarray(x, dtype=float), np.asarray(target, dtype=float)
    U = np.random.default_rng(3).normal(0.0, 2.0, (6, 2 * mpc.n))
    U[0] = 0.0
    J = mpc.cost(x, target, U)
    pts, r0 = mpc.potential_points(x, target)
    rt = np.hypot((target[0] - pts[:, 0]) / m.a, (target[1] - pts[:, 1]) / m.b)
    np.testing.assert_array_equal(r0, faded_radii(m.r0, rt, m.fade))
    assert np.all(rt > r0)                          # the target is outside every region
    for row, u in zip(J, U):
        hor = mpc.predict(x, u)[1:]
        vs = mpc.state_velocity_reference(x, target)
        vd = mpc.velocity_reference(hor[:, :2], target)[0] if vs is None else vs
        expect = 0.5 * (m.q_dphi * ((hor[:, 2] - vd[:, 0]) ** 2).sum()
                        + m.q_dtheta * ((hor[:, 3] - vd[:, 1]) ** 2).sum())
        expect += 0.5 * m.r_input * float(u @ u)
        expect += potential_value(hor[:, 0], hor[:, 1], pts, m.k_rep, r0, m.a, m.b).sum()
        ref = mpc.position_reference(x, target)
        if ref is not None:
            expect += 0.5 * float((ref[1] * (hor[:, :2] - ref[0]) ** 2).sum())
        assert row == pytest.approx(expect, rel=1e-11, abs=1e-12)


def test_potential_points_are_the_window_and_stay_the_same_objects():
    """
    The points near the motion and their radii are the readable selection, kept as objects.

    Along a sweep of the target (and targets on a singular point, whose region is left
    out), each answer equals the window of ``points_near`` with ``faded_radii`` recomputed
    here; the points come back as the same object while the window stays, and the radii
    too while their values stay (the solver keeps what it derives from them).
    """
    from cob_mpc_base.icm.mpc.controller import POINT_WINDOW, WINDOW_STEP
    m = CFG.mpc
    mpc = Mpc(CFG)
    rng = np.random.default_rng(11)
    last, same_pts, same_r0 = None, 0, 0
    last_x, last_t = np.zeros(2), np.zeros(2)
    for i in range(600):
        x = np.r_[rng.uniform(-4.0, 4.0, 2), 0.0, 0.0]
        if i % 3:
            x[:2] = last_x + rng.normal(0.0, 0.02, 2)
        target = x[:2] + rng.normal(0.0, 0.3 if i % 2 else 0.0, 2)
        if i % 50 == 0:
            target = mpc.points_near(x[0], x[0])[0, :2].copy()      # on a singular point
        if i % 5 == 0 and last is not None:
            target = last_t                                         # the same answer again
        last_x, last_t = x[:2].copy(), target
        pts, r0 = mpc.potential_points(x, target)
        lo = math.floor(min(x[0], target[0]) / WINDOW_STEP) * WINDOW_STEP
        hi = math.ceil(max(x[0], target[0]) / WINDOW_STEP) * WINDOW_STEP
        w = POINT_WINDOW + m.a * m.r0
        ref = mpc.points_near(lo, hi)[:, :2]
        ref = ref[(ref[:, 0] > lo - w) & (ref[:, 0] < hi + w)]
        rt = np.sqrt(((target[0] - ref[:, 0]) / m.a) ** 2 + ((target[1] - ref[:, 1]) / m.b) ** 2)
        ref_r0 = faded_radii(m.r0, rt, m.fade)
        keep = ref_r0 > 1e-9
        assert np.array_equal(pts, ref[keep]) and np.array_equal(r0, ref_r0[keep])
        if last is not None and last[2] == (lo, hi, True) and keep.all():
            assert pts is last[0]
            same_pts += 1
            if np.array_equal(r0, last[1]):
                assert r0 is last[1]
                same_r0 += 1
        last = (pts, r0, (lo, hi, bool(keep.all())))
    assert same_pts > 100 and same_r0 > 50


@pytest.mark.parametrize('seed', range(4))
def test_potential_residuals_of_the_evaluation_are_the_per_axis_formula(seed):
    """The residuals ``evaluate`` forms for both axes at once equal the per-axis ones exactly."""
    from cob_mpc_base.icm.potentials import R_FLOOR
    rng = np.random.default_rng(seed)
    mpc = Mpc(CFG)
    x = np.r_[BL_PLUS + rng.normal(0.0, 0.1, 2), rng.normal(0.0, 1.0, 2)]
    U = rng.normal(0.0, 3.0, (5, 2 * mpc.n))
    J = mpc.cost(x, BL_PLUS + [1.5, -0.3] + rng.normal(0.0, 0.2, 2), U)
    c, n = mpc.costs, mpc.n
    last, pts = c.last, c.points
    assert last.rr is not None, 'the case should reach a region'
    Z = last.Z
    dpa = Z[:, :n, None] * c.ia - pts.phi_a
    dqb = Z[:, n:2 * n, None] * c.ib - pts.theta_b
    d2 = dpa * dpa + dqb * dqb
    rr = np.sqrt(np.maximum(d2, R_FLOOR * R_FLOOR))
    e = np.maximum(1.0 / rr - pts.ir0, 0.0) * c.sk
    for got, want in ((last.dpa, dpa), (last.dqb, dqb), (last.rr, rr), (last.e, e)):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(J, (last.X * last.X) @ c.refs.wvec + (e * e).sum(axis=(1, 2)))
    for i in range(len(U)):                 # the active residuals' partials, axis by axis
        k, m = np.nonzero(e[i])
        r = rr[i, k, m]
        gg = np.where(r > R_FLOOR, -c.sk / (r * r * r), 0.0)
        got = c.potential_active(i)
        assert got is not None or not k.size
        if got is not None:
            for a, b in zip(got, (k, m, e[i, k, m], gg * dpa[i, k, m] * c.ia,
                                  gg * dqb[i, k, m] * c.ib)):
                np.testing.assert_array_equal(a, b)


def inside_a_region(mpc, Z):
    """Tell whether a predicted position of rows Z (B, 4N) lies inside a prepared region."""
    n = mpc.n
    pts = mpc.costs.points
    d2 = ((Z[:, :n, None] - pts.pts[:, 0]) / CFG.mpc.a) ** 2 + \
        ((Z[:, n:2 * n, None] - pts.pts[:, 1]) / CFG.mpc.b) ** 2
    return bool((d2 < pts.r0 ** 2).any())


@settings(max_examples=150, deadline=None)
@given(st.floats(-3.0, 3.0), st.floats(-1.5, 1.5), st.floats(-2.0, 2.0), st.floats(-2.0, 2.0),
       st.floats(-3.0, 3.0), st.floats(-1.5, 1.5), st.floats(0.0, 8.0), st.integers(1, 5))
def test_potential_skip_is_conservative(phi, theta, dphi, dtheta, tphi, ttheta, scale, rows):
    """Whenever a predicted point lies inside a region, the bounding-box test lets it in."""
    mpc = Mpc(CFG)
    x, target = np.array([phi, theta, dphi, dtheta]), np.array([tphi, ttheta])
    mpc.prepare(x, target)
    U = np.random.default_rng(rows).normal(0.0, scale, (rows, 2 * mpc.n))
    Z = mpc.costs.zfree + U @ mpc.horizon.MT
    if not len(mpc.costs.points.pts):
        return
    if inside_a_region(mpc, Z):
        assert mpc.costs.points.near(Z[:, :2 * mpc.n], mpc.n)


@settings(max_examples=150, deadline=None)
@given(st.floats(-3.0, 3.0), st.floats(-1.5, 1.5), st.floats(-3.0, 3.0), st.floats(-3.0, 3.0),
       st.floats(-3.0, 3.0), st.floats(-1.5, 1.5), st.floats(0.0, 3.0), st.integers(0, 99))
def test_out_of_reach_is_conservative(phi, theta, dphi, dtheta, tphi, ttheta, cost, seed):
    """When the solver leaves the potentials out, no input as cheap as J reaches a region."""
    mpc = Mpc(CFG)
    x, target = np.array([phi, theta, dphi, dtheta]), np.array([tphi, ttheta])
    mpc.prepare(x, target)
    if not mpc.costs.points.boxes or not mpc.costs.out_of_reach(cost):
        return
    n, bound = mpc.n, np.sqrt(2.0 * cost / CFG.mpc.r_input)
    rng = np.random.default_rng(seed)
    U = rng.normal(size=(20, 2 * n))
    worst = np.zeros((4, 2 * n))                     # the directions that reach furthest
    for j, (axis, sign) in enumerate(((0, 1), (0, -1), (1, 1), (1, -1))):
        worst[j, axis * n:(axis + 1) * n] = sign * mpc.horizon.Tp[-1]
    U = np.vstack([U, worst])
    U *= bound / np.linalg.norm(U, axis=1, keepdims=True)    # 1/2 r |U|^2 = J exactly
    Z = mpc.costs.zfree + U @ mpc.horizon.MT
    assert not inside_a_region(mpc, Z)


# ---------------------------------------------------------------------- reference
def test_velocity_reference_is_eq_18_to_22():
    """v_eq = -(q11/q33, q22/q44)(p - p_d), scaled to at most rdot_max, with its Jacobian."""
    m = CFG.mpc
    mpc = Mpc(CFG)
    rng = np.random.default_rng(1)
    target = np.array([0.4, -0.3])
    pos = target + rng.normal(0.0, 0.6, (40, 2)) * rng.uniform(0.01, 2.0, (40, 1))
    vd, jac = mpc.velocity_reference(pos, target)
    veq = np.column_stack([-(m.q_phi / m.q_dphi) * (pos[:, 0] - target[0]),
                           -(m.q_theta / m.q_dtheta) * (pos[:, 1] - target[1])])
    n = np.hypot(veq[:, 0], veq[:, 1])
    expect = veq * np.minimum(1.0, m.rdot_max / n)[:, None]
    np.testing.assert_allclose(vd, expect, rtol=1e-12, atol=1e-14)
    speed = np.hypot(vd[:, 0], vd[:, 1])
    assert np.all(speed <= m.rdot_max * (1 + 1e-12))
    sat = n > m.rdot_max
    assert sat.any() and (~sat).any()
    np.testing.assert_allclose(speed[sat], m.rdot_max, rtol=1e-12)
    h = 1e-7
    for j in range(2):
        dp = np.zeros(2)
        dp[j] = h
        fd = (mpc.velocity_reference(pos + dp, target)[0]
              - mpc.velocity_reference(pos - dp, target)[0]) / (2 * h)
        np.testing.assert_allclose(jac[:, :, j], fd, rtol=1e-5, atol=1e-6)


# ---------------------------------------------------------------------- solvers
@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(phi=st.floats(-4.0, 4.0), theta=st.floats(-1.5, 1.5),
       dphi=st.floats(-3.0, 3.0), dtheta=st.floats(-3.0, 3.0),
       tphi=st.floats(-4.0, 4.0), ttheta=st.floats(-1.5, 1.5),
       r_input=st.floats(1e-4, 10.0), k_rep=st.floats(0.0, 1e3),
       q_dphi=st.floats(0.01, 100.0), rdot_max=st.floats(0.1, 10.0),
       iterations=st.integers(1, 12), fade=st.floats(0.0, 2.0))
def test_gauss_newton_never_diverges(phi, theta, dphi, dtheta, tphi, ttheta, r_input, k_rep,
                                     q_dphi, rdot_max, iterations, fade):
    """Default solver: the cost is finite and never increases, the states stay finite."""
    cfg = CFG.replace(**{'mpc.r_input': r_input, 'mpc.k_rep': k_rep, 'mpc.q_dphi': q_dphi,
                         'mpc.rdot_max': rdot_max, 'mpc.max_iterations': iterations,
                         'mpc.fade': fade})
    mpc = Mpc(cfg)
    x = np.array([phi, theta, dphi, dtheta])
    target = np.array([tphi, ttheta])
    for _ in range(3):                  # three cycles: warm starts included
        res = mpc.step(x, target)
        costs = np.array(mpc.last_costs)
        assert np.all(np.isfinite(costs))
        assert np.all(np.diff(costs) <= 0.0)
        assert math.isfinite(res.cost) and res.cost == costs[-1]
        assert np.all(np.isfinite(res.x_next)) and np.all(np.isfinite(res.horizon))
        # the bound of gauss_newton.py: J(U) <= J(0), so |U|^2 <= 2 J(0) / r
        j0 = mpc.cost(x, target, np.zeros_like(mpc._U))
        assert res.cost <= j0 * (1 + 1e-12)
        assert 0.5 * r_input * float(mpc._U @ mpc._U) <= j0 * (1 + 1e-9) + 1e-12
        x = res.x_next


def quadratic_case():
    """Return a state whose cost is quadratic: reference unsaturated, no potential active."""
    x = np.array([0.0, 0.0, 0.05, -0.02])
    target = np.array([0.05, 0.02])
    return x, target


def pmp_run(x, target, step, iterations):
    """Paper mode from U = 0 with step K; return the costs of its iterations."""
    cfg = CFG.replace(**{'mpc.pmp_step': step, 'mpc.paper_iterations': iterations})
    pmp = Mpc(cfg, paper=True)
    with np.errstate(over='ignore', invalid='ignore'):
        pmp.solve(x, target, np.zeros(2 * CFG.mpc.horizon))
    return np.array(pmp.last_costs)


def test_paper_mode_diverges_above_the_step_bound():
    """
    PMP gradient descent converges for K < K* = 2/lambda_max and diverges above it.

    On a quadratic cost the PMP iteration is U <- U - K (H U + g): it decreases the cost
    monotonically exactly when K < K* = 2 / lambda_max(H). For the default weights, near a
    target, K* is about 0.085 (computed below from a finite-difference Hessian), so the
    paper's K = 0.065 is 0.76 K*. Just above K* the iteration oscillates and stops
    converging (the cost stays several times above the optimum; the saturation of the
    reference bounds the oscillation); from K of a few units the cost grows geometrically
    (K = 10: more than 1e6 times the initial cost within 50 iterations, ~1e16 measured).
    """
    x, target = quadratic_case()
    base = Mpc(CFG)
    n2 = 2 * CFG.mpc.horizon
    U0 = np.zeros(n2)
    base.cost(x, target, U0)
    assert not base.costs.last.e.any()

    def grad(U):
        base.cost(x, target, U)
        return base.gradient(U)
    h = 1e-4
    H = np.array([(grad(U0 + h * e) - grad(U0 - h * e)) / (2 * h) for e in np.eye(n2)])
    k_star = 2.0 / np.linalg.eigvalsh(0.5 * (H + H.T)).max()
    assert 0.05 < k_star < 0.15 and CFG.mpc.pmp_step < k_star
    optimum = Mpc(CFG.replace(**{'mpc.max_iterations': 50})).solve(x, target, U0)[1]

    below = pmp_run(x, target, 0.9 * k_star, 400)
    assert np.all(np.diff(below) <= 1e-12) and below[-1] < 1.2 * optimum
    above = pmp_run(x, target, 1.1 * k_star, 400)
    assert np.any(np.diff(above) > 0) and above[-1] > 3.0 * optimum
    blown = pmp_run(x, target, 10.0, 50)
    assert not blown[-1] < 1e6 * blown[0]
    paper = pmp_run(x, target, CFG.mpc.pmp_step, 400)     # the paper step: slow, monotone
    assert np.all(np.diff(paper) <= 1e-12) and paper[-1] < 0.1 * paper[0]


def test_gauss_newton_matches_scipy_on_visited_states():
    """Per cycle, the default solver's cost is within 1 % of a full scipy minimisation."""
    mpc = Mpc(CFG)
    ref = Mpc(CFG)
    target = np.array([1.2, 1.05])      # straight path passes close to bl+
    x = np.zeros(4)
    worst = 0.0
    for k in range(60):
        start = mpc.warm_start()
        res = mpc.step(x, target)
        if k % 12 == 5:
            opt = minimize(lambda u: ref.cost(x, target, u), start, method='BFGS',
                           options={'gtol': 1e-9, 'maxiter': 2000})
            best = min(opt.fun, ref.cost(x, target, start))
            worst = max(worst, res.cost / max(best, 1e-12))
        x = res.x_next
    assert worst <= 1.01, worst


def test_target_inside_a_repulsive_region_is_reached():
    """The potentials fade at the target: a target inside the region of radius r0 is reached."""
    m = CFG.mpc
    target = BL_PLUS + np.array([0.12, -0.04])
    r_t = math.hypot(0.12 / m.a, 0.04 / m.b)
    assert r_t < m.r0                                   # inside the unfaded region
    mpc = Mpc(CFG)
    xs = closed_loop(mpc, np.zeros(4), target, 400)
    assert np.abs(xs[-1, :2] - target).max() < 1e-3
    assert np.abs(xs[-1, 2:]).max() < 1e-2
    assert mpc.cost(np.r_[target, 0.0, 0.0], target, np.zeros(2 * m.horizon)) == 0.0


def segment_distance(p0, p1, q):
    """Distance of point q from the segment p0-p1 (Euclidean in (phi, theta))."""
    d = p1 - p0
    s = np.clip(np.dot(q - p0, d) / np.dot(d, d), 0.0, 1.0)
    return float(np.hypot(*(p0 + s * d - q)))


def test_pf_scalar_horizon_is_the_numpy_formula():
    """PotentialField.step's float integration is ``advance`` (potentials.py) to rounding."""
    pf = PotentialField(CFG)
    rng = np.random.default_rng(11)
    active = 0
    for j in range(300):
        near = SING[j % len(SING)] + rng.normal(0.0, 0.15, 2)     # often inside a region
        x = np.r_[near, rng.normal(0.0, 1.5, 2)]
        target = np.r_[rng.uniform(-3.0, 3.0), rng.uniform(-1.5, 1.5)]
        pts = pf.points_near(min(x[0], target[0]), max(x[0], target[0]))
        p = CFG.pf
        active += bool(potential(x[0], x[1], pts[:, :2], p.eta, p.d0, p.a, p.b)[0] > 0.0)
        res = pf.step(x, target)
        hor = [x]
        for _ in range(CFG.mpc.horizon):
            hor.append(pf.advance(hor[-1], target, pts))
        np.testing.assert_allclose(res.horizon, np.array(hor), rtol=1e-12, atol=1e-12)
    assert active > 100


def test_pf_oscillates_near_a_potential_and_mpc_does_not():
    """
    Segments passing 0.02-0.04 rad from a singular point: the PF zig-zags, the MPC does not.

    The three ICM segments of the built-in comparison scenario (each passes close to the
    singular point of another wheel), each controller alone for 3 s per segment; direction
    reversals of phi_dot and theta_dot counted as metrics.reversals does.
    """
    pts = np.array(design_points(CFG, 0.0, ('bl+', 'br+', 'fl-'), (0.03, -0.02, 0.04),
                                 (1.1, 1.1, 1.1)))
    sing = singular_copies(CFG.geometry, -7.0, 7.0)[:, :2]
    rev = {'pf': 0, 'mpc': 0}
    for p0, p1 in zip(pts[:-1], pts[1:]):
        assert min(segment_distance(p0, p1, q) for q in sing) < 0.05
        for name, ctrl in (('pf', PotentialField(CFG)), ('mpc', Mpc(CFG))):
            xs = closed_loop(ctrl, np.r_[p0, 0.0, 0.0], p1, 150)
            rev[name] += reversals(xs[:, 2]) + reversals(xs[:, 3])
            assert np.abs(xs[-1, :2] - p1).max() < 0.01, name     # both got there
    assert rev['pf'] >= 6 and rev['mpc'] <= rev['pf'] // 4, rev


class ConstantReference(Mpc):
    """A subclass replacing the velocity reference by a constant one (the route hook)."""

    VREF = np.array([0.8, -0.3])

    def velocity_reference(self, pos, target):
        """Return VREF everywhere, independent of the prediction (zero Jacobian)."""
        shape = pos.shape[:-1] + (2,)
        return np.broadcast_to(self.VREF, shape), np.zeros(shape + (2,))


def test_velocity_reference_hook():
    """A subclass's reference is what the solver tracks, with the same guarantees."""
    cfg = CFG.replace(**{'mpc.k_rep': 0.0})
    mpc = ConstantReference(cfg)
    x = np.zeros(4)
    for _ in range(100):
        res = mpc.step(x, np.zeros(2))
        assert np.all(np.diff(mpc.last_costs) <= 0.0)
        x = res.x_next
    np.testing.assert_allclose(x[2:], ConstantReference.VREF, atol=1e-3)


@pytest.mark.parametrize('paper', [False, True])
def test_selected_by_name(paper):
    """'mpc' is Gauss-Newton, 'mpc_paper' the PMP solver."""
    from cob_mpc_base.icm.registry import make_icm_controller
    ctrl = make_icm_controller(CFG, 'mpc_paper' if paper else 'mpc')
    assert isinstance(ctrl, Mpc) and ctrl.paper is paper
    assert Mpc(CFG.replace(**{'mpc.solver': 'pmp'})).paper
