"""
The paper solver's iteration count and the convergence figure: closed-form oracles.

On a cycle whose cost is quadratic (reference unsaturated, no potential in reach),
J(U) = J(0) + g'U + 1/2 U'HU, the paper's step U <- U - K (H U + g) from U = 0 gives after
k steps U_k = -(I - (I - K H)^k) H^-1 g, and with H = V diag(lambda) V' and
c_i = (v_i'g)^2 / lambda_i the share of the possible decrease is
1 - sum_i c_i (1 - K lambda_i)^(2k) / sum_i c_i. H and g come from central differences of
the cost (exact for a quadratic up to rounding), not from the solver.
"""

import math

from cob_mpc_base.config import default_config
from cob_mpc_base.evaluation import metrics
from cob_mpc_base.icm.mpc import convergence as cv
from cob_mpc_base.icm.mpc.controller import Mpc
from cob_mpc_base.icm.mpc.costs import CostModel
from cob_mpc_base.model.twist_space import singular_points
from cob_mpc_base.sim.closed_loop import hold_schedule, simulate
import numpy as np
import pytest
from scipy.optimize import minimize

CFG = default_config()
N2 = 2 * CFG.mpc.horizon
X_QUAD = np.array([0.0, 0.0, 0.05, -0.02])      # near the target: J is quadratic there
T_QUAD = np.array([0.05, 0.02])


def quadratic_model(mpc, x, target):
    """Return (J(0), g, H) of the cost around U = 0 by central differences."""
    h = 1e-3
    eye = np.eye(N2)
    j0 = mpc.cost(x, target, np.zeros(N2))
    g = np.array([(mpc.cost(x, target, h * e) - mpc.cost(x, target, -h * e)) / (2 * h)
                  for e in eye])
    H = np.empty((N2, N2))
    for i in range(N2):
        for j in range(N2):
            H[i, j] = (mpc.cost(x, target, h * (eye[i] + eye[j]))
                       - mpc.cost(x, target, h * (eye[i] - eye[j]))
                       - mpc.cost(x, target, h * (eye[j] - eye[i]))
                       + mpc.cost(x, target, -h * (eye[i] + eye[j]))) / (4 * h * h)
    return j0, g, 0.5 * (H + H.T)


def rate(mpc, rec):
    """Return the convergence ratio of one record on a cost model of its own."""
    return cv.ratio(CostModel(mpc.settings, mpc.horizon), rec)


def cold_solve(cfg, x, target, paper=True):
    """Solve one cycle from U = 0 with recording on; return (Mpc, its record)."""
    mpc = Mpc(cfg, paper=paper)
    mpc.record_solves()
    mpc.solve(x, target, np.zeros(N2))
    return mpc, mpc.solve_log().records[-1]


@pytest.fixture(scope='module')
def quad():
    """Return (J(0), g, H, eigenvalues, eigenvectors) of the quadratic cycle."""
    mpc = Mpc(CFG)
    mpc.cost(X_QUAD, T_QUAD, np.zeros(N2))
    assert not mpc.costs.last.e.any()          # no potential: the cost is a quadratic
    j0, g, H = quadratic_model(mpc, X_QUAD, T_QUAD)
    lam, V = np.linalg.eigh(H)
    return j0, g, H, lam, V


def test_the_hessian_spread_of_the_default_weights(quad):
    """The input weight r is the smallest curvature; K = 0.065 is below 2 / lambda_max."""
    lam = quad[3]
    assert CFG.mpc.r_input <= lam.min() < 1.1 * CFG.mpc.r_input       # H = J'J + r I
    assert 15.0 < lam.max() < 30.0 and CFG.mpc.pmp_step < 2.0 / lam.max()


@pytest.mark.parametrize('k', [1, 3, 30, 300])
def test_paper_steps_give_the_closed_form_share(quad, k):
    """Take k paper steps from U = 0: the ratio and the iterate are the closed form's."""
    j0, g, H, lam, V = quad
    K = CFG.mpc.pmp_step
    cfg = CFG.replace(**{'mpc.paper_iterations': k})
    mpc, rec = cold_solve(cfg, X_QUAD, T_QUAD)
    assert len(mpc.last_costs) == k + 1               # exactly k steps, J of each
    Uk = -(np.eye(N2) - np.linalg.matrix_power(np.eye(N2) - K * H, k)) @ np.linalg.solve(H, g)
    np.testing.assert_allclose(rec.U, Uk, rtol=1e-5, atol=1e-9 * np.abs(Uk).max())
    c = (V.T @ g) ** 2 / lam
    share = 1.0 - float(c @ (1.0 - K * lam) ** (2 * k)) / float(c.sum())
    assert rate(mpc, rec) == pytest.approx(share, rel=1e-5, abs=1e-7)


def test_paper_iterations_apart_from_gauss_newton():
    """mpc.paper_iterations sets the paper's steps, mpc.max_iterations the Gauss-Newton's."""
    assert CFG.mpc.paper_iterations == 3 and CFG.mpc.max_iterations == 3
    cfg = CFG.replace(**{'mpc.paper_iterations': 7, 'mpc.max_iterations': 1})
    x, target = np.zeros(4), np.array([1.0, 0.5])
    paper, _ = cold_solve(cfg, x, target)
    assert len(paper.last_costs) == 8
    gn, _ = cold_solve(cfg, x, target, paper=False)
    assert len(gn.last_costs) <= 2
    same, _ = cold_solve(CFG.replace(**{'mpc.paper_iterations': 7}), x, target, paper=False)
    assert same.last_costs == cold_solve(CFG, x, target, paper=False)[0].last_costs


def test_ratio_ends_zero_one_negative_and_diverged(quad):
    """Zero input rates 0, the minimiser 1, dearer than zero input < 0, non-finite the floor."""
    j0, g, H, lam, V = quad
    mpc, rec = cold_solve(CFG, X_QUAD, T_QUAD)
    ustar = -np.linalg.solve(H, g)
    assert rate(mpc, rec._replace(U=np.zeros(N2))) == pytest.approx(0.0, abs=1e-9)
    assert rate(mpc, rec._replace(U=ustar)) == pytest.approx(1.0, abs=1e-6)
    # -t U*: J(-t U*) - J(0) = (t + t^2 / 2) g'H^-1 g = (2 t + t^2) (J(0) - J*)
    # (small t: the reference stays unsaturated, the cost quadratic)
    assert rate(mpc, rec._replace(U=-0.05 * ustar)) == pytest.approx(-0.1025, rel=1e-5)
    assert rate(mpc, rec._replace(U=np.full(N2, np.nan))) == cv.RATIO_FLOOR
    at_rest = rec._replace(x=np.array([0.05, 0.02, 0.0, 0.0]), U=np.zeros(N2))
    assert math.isnan(rate(mpc, at_rest))        # at the target nothing can be gained
    assert cv.median(np.array([np.nan, 0.2, 0.6, 1.0])) == pytest.approx(0.6)
    assert cv.median(np.array([np.nan])) is None


def test_minimiser_matches_scipy_with_a_potential_active():
    """Near a singular point the minimiser's cost is that of a full BFGS minimisation."""
    bl = singular_points(CFG.geometry)[1, :2]
    x = np.array([bl[0] - 0.55, bl[1] - 0.05, 1.5, 0.0])     # outside, heading into it
    target = np.array([bl[0] + 0.6, bl[1]])
    mpc, rec = cold_solve(CFG, x, target)
    ref = Mpc(CFG)
    ref.cost(x, target, rec.U)
    assert ref.costs.last.e.any()                # a potential is active on the way
    costs = CostModel(mpc.settings, mpc.horizon)
    costs.prepare(rec.x, rec.target, rec.pts, rec.r0, rec.vs, rec.pref)
    jstar = cv.minimum(costs, rec.U)
    opt = minimize(lambda u: ref.cost(x, target, u), np.zeros(N2), method='BFGS',
                   options={'gtol': 1e-10, 'maxiter': 5000})
    assert jstar <= opt.fun * (1 + 1e-6) + 1e-9
    assert 0.0 < rate(mpc, rec) < 1.0


def test_figure_per_run():
    """In a closed-loop run: Gauss-Newton about 1, 3 paper steps less, PF no figure."""
    events = hold_schedule([((0.0, 0.25, 0.4), 1.0)])
    fig = {c: metrics.figures(simulate(CFG, events, controller=c))['convergence']
           for c in ('mpc', 'mpc_paper', 'pf')}
    assert fig['pf'] is None
    assert fig['mpc'] > 0.98 and fig['mpc_paper'] < 0.9
    cfg = CFG.replace(**{'mpc.paper_iterations': 300})
    log = simulate(cfg, events, controller='mpc_paper')
    assert log.solves is not None and len(log.solves.records) == len(log.t) - \
        int(np.sum(log.iterations == 0))
    assert metrics.convergence(log, samples=20) > fig['mpc_paper']


def test_recorder_keeps_an_even_bounded_spread():
    """Of 1000 solves with keep 10: every stride-th from the first, 10 to 19 of them."""
    mpc = Mpc(CFG)
    mpc.cost(X_QUAD, T_QUAD, np.zeros(N2))           # a prepared cost model to record from
    rec = cv.Recorder(keep=10)
    for i in range(1000):
        rec.add(mpc.costs, np.full(N2, float(i)))    # U tells which solve a record is
    seen = [int(r.U[0]) for r in rec.records]
    assert rec.count == 1000 and 10 <= len(seen) < 20
    assert rec.stride & (rec.stride - 1) == 0       # a power of two
    assert seen == list(range(0, 1000, rec.stride))
    few = cv.Recorder(keep=10)
    for i in range(7):
        few.add(mpc.costs, np.full(N2, float(i)))
    assert [int(r.U[0]) for r in few.records] == list(range(7))
