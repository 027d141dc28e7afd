"""
The paper's solver (controller ``mpc_paper``): gradient descent from the discrete PMP.

Costates backwards, lambda_N = dPhi/dx_N, lambda_k = dL/dx_k + A' lambda_{k+1}, then
u_k <- u_k - K (r u_k + B' lambda_{k+1}) with K = ``pmp_step``, exactly
``paper_iterations`` iterations per cycle, from the warm start. There is no safeguard: for a
step K above 2 / (largest eigenvalue of the Hessian) it diverges (the MPC's tests compute
that bound and show both sides of it); close to a singular point the potentials'
curvature lowers the bound. The overall scale of the default weights is chosen so that
the paper's K = 0.065 is stable and makes progress.
"""

from typing import Tuple

import numpy as np

from .costs import CostModel
from .gauss_newton import Solution

DIVERGED = 1e12           # an input this large has diverged (the warm start is dropped)


def costates(costs: CostModel, i: int = 0) -> Tuple[np.ndarray, np.ndarray]:
    """
    Return the costates lambda_1..lambda_N (N, 4) of row i of the last evaluation.

    Backwards: lambda_N = dPhi/dx_N, lambda_k = dL/dx_k + A' lambda_{k+1}; with
    A' = [[I, 0], [dt I, I]]. Also returns dH/du_k - r u_k = B' lambda_{k+1} (N, 2).
    """
    gp, gv = costs.gradient_z(i)
    n, dt = costs.n, costs.hor.dt
    lam = np.empty((n, 4))
    nxt = np.zeros(4)
    for k in range(n - 1, -1, -1):          # index k holds lambda_{k+1}
        nxt = np.r_[gp[k] + nxt[:2], gv[k] + dt * nxt[:2] + nxt[2:]]
        lam[k] = nxt
    bl = 0.5 * dt * dt * lam[:, :2] + dt * lam[:, 2:]
    return lam, bl


def input_costates(costs: CostModel, i: int = 0) -> np.ndarray:
    """
    Return B' lambda_{k+1} of ``costates`` in the flat layout (2N,), without its loop.

    The same sums in the same order: the position costates are the reversed running sums
    of dL/dp, the rate costates those of dL/dv + dt lambda_p,k+1 (add.accumulate adds
    one term at a time, as the loop does), so the result is ``costates``' bl bit for bit,
    columns (phi 0..N-1, theta 0..N-1), in about a tenth of the numpy calls.
    """
    gp, gv = costs.gradient_flat(i)
    n, dt = costs.n, costs.hor.dt
    lp = gp.reshape(2, n)[:, ::-1].cumsum(axis=1)[:, ::-1]      # (2, N) lambda_p,k+1
    w = gv.reshape(2, n).copy()
    w[:, :-1] += dt * lp[:, 1:]                                 # dL/dv_k + dt lambda_p,k+2
    lv = w[:, ::-1].cumsum(axis=1)[:, ::-1]
    return (0.5 * dt * dt * lp + dt * lv).ravel()


def solve_pmp(costs: CostModel, start: np.ndarray, step: float, iterations: int
              ) -> Solution:
    """Return the solution after ``iterations`` PMP gradient steps K = step from start."""
    U = start.copy()
    if not np.all(np.isfinite(U)) or np.abs(U).max(initial=0.0) > DIVERGED:
        U = np.zeros_like(U)            # a diverged warm start is not carried on
    J = float(costs.evaluate(U[None])[0])
    hist = [J]
    for _ in range(iterations):
        dH = costs.r * U + input_costates(costs, 0)
        U = U - step * dH
        J = float(costs.evaluate(U[None])[0])
        hist.append(J)
    return Solution(U, J, int(iterations), costs.last.Z[0], hist)
