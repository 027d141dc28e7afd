"""
The MPC's default solver: Gauss-Newton on the condensed problem, with a line search.

Every term of J is half a squared residual, so the Gauss-Newton matrix
H = J_r' J_r + r I is symmetric positive definite (r > 0) and d = -H^-1 g is a descent
direction. The step lengths alpha in ``LINE_SEARCH`` are tried in one vectorised
evaluation of the true cost and the cheapest one is taken only if it lowers J; otherwise
the iterate stays where it is and the iterations end (at most ``max_iterations``, or when
J falls by less than ``tolerance`` relative).

**Why it cannot diverge:** the cost of the iterates is non-increasing by construction and
J >= 1/2 r |U|^2 >= 0; the start is the cheaper of the warm start and U = 0, so
J(U) <= J(0; x0), which depends on the state only and is finite (the potentials are
floored at r = 1e-3). Hence |U|^2 <= 2 J(0; x0) / r every cycle, whatever the history,
the step sizes or the weights: U, x_next and the horizon stay finite and bounded. There
is no step size to tune.

**Speed** (plain numpy, so the count of numpy calls is what costs). The readable step
builds H from the residual Jacobians and solves it by Cholesky (LAPACK dposv). Where the
reference's Jacobian does not depend on the iterate (the own reference unsaturated along
the horizon, or a reference of the state only such as the route's) and no potential is
active, J is one fixed quadratic there: H is a constant whose inverse is cached
(``ConstantSystem``), the step is a matrix-vector product, and when its full step lands
where J is still that quadratic, the minimum is reached and the iterations end without
another convergence test (``GaussNewton.same_quadratic``); with a reference of the state
only and no region in reach, that step is exact and ends the solve at once.
"""

import math
from typing import List, NamedTuple, Optional, Tuple

import numpy as np
from scipy.linalg.lapack import dposv as _dposv

from .costs import CostModel

LINE_SEARCH = np.array([1.0, 0.5, 0.25, 0.1, 0.02])   # step lengths tried together


class Solution(NamedTuple):
    """A solve's result."""

    U: np.ndarray            # (2N,) the inputs
    cost: float              # J(U)
    iterations: int
    Z: np.ndarray            # (4N,) the prediction of U
    costs: List[float]       # J after each iteration (the start first)


class ConstantSystem(NamedTuple):
    """
    A Gauss-Newton system whose matrix does not depend on the iterate.

    With the residual vector X of ``CostModel.evaluate`` ([p - p_ref,] v - v_d, u) and its
    constant Jacobian J_X, the gradient is g = A X with A = 2 J_X' diag(wvec) and the
    Gauss-Newton matrix H = A J_X (= J_t' J_t + r I + the position term).
    """

    A: np.ndarray
    H: np.ndarray
    Hinv: np.ndarray


class GaussNewton:
    """Gauss-Newton with a line search on the cost of a ``CostModel``."""

    def __init__(self, costs: CostModel, max_iterations: int, tolerance: float):
        self.costs = costs
        self.max_iterations = max_iterations
        self.tolerance = tolerance
        self.alphas = LINE_SEARCH.copy()
        self.rI = costs.r * np.eye(2 * costs.n)
        self._const = {}              # ``ConstantSystem`` per (kind, position weight)

    def solve(self, start: np.ndarray) -> Solution:
        """Return the solution from the cheaper of ``start`` and U = 0 (cycle prepared)."""
        c = self.costs
        n, tol = c.n, self.tolerance
        cands = np.zeros((2, start.size))
        cands[0] = start
        costs = c.evaluate(cands).tolist()
        i = _cheapest(costs)
        if i is None:
            i = 1
        U, J = cands[i], costs[i]
        Z = c.last.Z[i]
        hist = [J]
        c.skip_pot = bool(c.points.boxes) and c.out_of_reach(J)
        it = 0
        while it < self.max_iterations:
            d, g, exact = self.step(U, i, tol * J)
            if d is None:
                break
            if exact == 'zero' and c.refs.vd_state is not None:
                # Without the potentials J is the quadratic Q = 1/2 X' W X, X affine in U (a
                # reference of the state only), and J >= Q; the step is Newton's on Q and
                # lands on its minimum U*, with Q(U*) = J + g'd + d'Hd/2 = J + g'd/2. If no
                # region is in reach of inputs as cheap as J, or U*'s prediction is outside
                # every region, J(U*) = Q(U*) = min Q <= min J: U* is the minimum of J.
                Z1 = Z + d @ c.hor.MT
                if c.skip_pot or not c.points.boxes or not c.points.near(Z1[None, :2 * n], n):
                    it += 1
                    U, J = U + d, J + 0.5 * float(g @ d)
                    Z = Z1
                    hist.append(J)
                    break
            trial = U + self.alphas[:, None] * d
            tc = c.evaluate(trial).tolist()
            i = _cheapest(tc)
            it += 1
            if i is None or not tc[i] < J:
                break                       # no decrease: keep the iterate
            U, J_old, J = trial[i], J, tc[i]
            Z = c.last.Z[i]
            hist.append(J)
            if J_old - J <= tol * max(J_old, 1e-12):
                break
            if i == 0 and exact is not None and self.same_quadratic(i, exact):
                break                       # the full step reached the quadratic's minimum
        return Solution(U.copy(), J, it, Z, hist)

    def step(self, U: np.ndarray, i: int, stop: Optional[float] = None
             ) -> Tuple[Optional[np.ndarray], np.ndarray, Optional[str]]:
        """
        Return (direction, gradient, exact) of the Gauss-Newton step at row i.

        H = J_t' J_t + J_p' J_p (+ position term) + r I with the residual Jacobians
        J_t = sqrt(Q) (M_v - (dv_d/dp) M_p) of the rate tracking and J_p = sqrt(2) de/dU
        of the potentials (only the active residuals' rows); the gradient is J' r + r U.
        Where dv_d/dp does not depend on the iterate (``reference_jacobian`` 'lin' or
        'zero') and no potential is active, H is the ``ConstantSystem``'s and the step is
        one matrix-vector product, and ``exact`` names that system (J is its quadratic
        here), else None. The direction is None when |g|^2 / (2 r), a bound on the
        decrease the Gauss-Newton model predicts, is at most ``stop``: the iterate is
        converged. Row i of the last evaluation of the cost model.
        """
        c = self.costs
        n = c.n
        kind, D = c.reference_jacobian(i)
        if kind == 'full':
            Jt = c.tracking_jacobian(D)
            JtT, H, Hinv = Jt.T, None, None
            g = JtT @ (c.sq_rep * c.last.ev[i]) + c.r * U
            if c.pref is not None:
                g += c.hor.MpT @ (c.refs.w_rep * (c.last.Z[i, :2 * n] - c.refs.pref_flat))
        else:
            A, H, Hinv = self.constant_system(kind)
            g = A @ c.last.X[i]             # tracking, position and input terms at once
        act = c.potential_active(i)
        if act is not None:
            k, _, e, ep, et = act
            # J_p rows (active k, point), columns (u_phi, u_theta): (ep Tp[k], et Tp[k])
            Tk = c.hor.Tp[k]
            Jp = np.concatenate([ep[:, None] * Tk, et[:, None] * Tk], axis=1)
            g += 2.0 * (e @ Jp)
        if stop is not None and 0.5 * float(g @ g) / c.r <= stop:
            return None, g, None        # no step can lower J by more than ``stop`` (H >= r I)
        if act is None and Hinv is not None:
            return -(Hinv @ g), g, kind     # the cost is this quadratic here: exact
        if H is None:
            H = JtT @ Jt + self.rI
            if c.pref is not None:
                H += c.position_hessian(c.pref[1])
        if act is not None:
            H = H + 2.0 * (Jp.T @ Jp)
        return _spd_solve(H, -g), g, None

    def constant_system(self, kind: str) -> ConstantSystem:
        """Return the ``ConstantSystem`` of reference Jacobian ``kind`` ('lin' or 'zero')."""
        c = self.costs
        key = (kind, c.refs.wkey)
        hit = self._const.get(key)
        if hit is None:
            n = c.n
            D = c.jac_lin_n if kind == 'lin' else np.zeros((n, 2, 2))
            rows = [c.tracking_jacobian(D) / c.sq_rows, np.eye(2 * n)]
            if c.pref is not None:
                rows.insert(0, c.hor.MpT.T)
            JX = np.vstack(rows)
            A = np.ascontiguousarray(2.0 * JX.T * c.refs.wvec)
            H = A @ JX
            H = 0.5 * (H + H.T)
            hit = self._const[key] = ConstantSystem(A, H, np.linalg.inv(H))
        return hit

    def same_quadratic(self, i: int, kind: str) -> bool:
        """
        Tell whether the cost around row i is the quadratic of the constant system ``kind``.

        So it is where the reference's Jacobian is of the same constant kind and no
        potential is active: a full Gauss-Newton step of that system then lands on the
        minimum of the very function (gradient zero), and the next step's convergence test
        is known to pass.
        """
        last = self.costs.last
        if last.rr is not None and last.e[i].any():
            return False
        return self.costs.reference_jacobian(i)[0] == kind


def _spd_solve(H: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve H x = b for a symmetric positive definite H (LAPACK dposv; LU if it fails)."""
    _, x, info = _dposv(H, b)
    return x if info == 0 else np.linalg.solve(H, b)


def _cheapest(costs) -> Optional[int]:
    """Return the index of the smallest finite cost (the first of equals), None if none."""
    best, i = math.inf, None
    for j, c in enumerate(costs):
        if c < best:                # False for NaN and inf
            best, i = c, j
    return i
