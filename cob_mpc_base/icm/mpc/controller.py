"""
The MPC of spec §3: the ICM as a double integrator, steered around the singular points.

State x = (phi, theta, phi_dot, theta_dot), input u = (phi_ddot, theta_ddot), period dt:
x_{k+1} = A x_k + B u_k, A = [[I, dt I], [0, I]], B = [[dt^2/2 I], [dt I]], horizon N.

Cost (one function, ``Mpc.cost``, shared by both solvers, the tests and the benchmark):

    J(U) = sum_{k=1..N} [ 1/2 q33 (phi_dot_k - phi_dot_d(p_k))^2
                        + 1/2 q44 (theta_dot_k - theta_dot_d(p_k))^2
                        + sum_i k_rep (1/r_ik - 1/r0_i)^2  (r_ik <= r0_i) ]
         + sum_{k=0..N-1} 1/2 r u_k' u_k

The k = 0 stage terms depend on x0 only (constant) and are left out; the terminal cost
Phi(x_N) is the stage cost at k = N without the input term. Position weights are 0.

Design choices (spec §3 and the lessons of §7):

* **Velocity reference at the predicted states, differentiated.** The saturated reference
  of eq. 18-22, v_d(p) = min(1, rdot_max / |v_eq|) v_eq with v_eq = -(q11/q33, q22/q44)
  (p - p_d), is evaluated at every predicted position p_k, and its Jacobian dv_d/dp is part
  of the residual Jacobian (and of the costates). A reference frozen at x0 would ask for the
  same velocity for the whole horizon wherever the prediction went: a predicted path bent
  around a potential would be pulled back along the old direction instead of re-aiming at
  the target from where it is, and near the target it would predict an overshoot. Because
  the reference is part of the cost, "the cost never increases" is a statement about the
  one function that is minimised. The reference is a hook (``velocity_reference``).
* **Potentials faded at the target.** Each singular point i gets its own radius
  r0_i = min(r0, r_t,i / (1 + fade)), r_t,i the normalised distance of the target from
  point i: the target always lies outside every repulsive region (with the margin
  ``fade``), so at the target the potentials and their gradients vanish and the target is
  the exact fixed point of the closed loop even when it lies inside a region of radius r0.
  The default a * r0 = 0.65 rad stays below ~0.67 rad (the bl and br points are 1.33 rad
  apart in phi), so neighbouring regions do not overlap into a trap.
* **Warm start**: the previous solution shifted by one step (last input repeated); the
  solver starts from whichever of the warm start and U = 0 is cheaper.
* **Tuning** (params.py, mpc.*): a stiff theta gain (q22/q44 = 64 1/s against
  q11/q33 = 10 1/s) makes the ICM settle theta first and cross phi away from the equator,
  where the wheels turn less; rdot_max = 2 rad/s. The pipeline's steering budget
  (mpc.steer_rate_budget) slows the whole motion in time where a wheel would steer faster.
  The overall scale of the weights (q33 = 5, r = 0.01, k_rep = 40) changes nothing for
  Gauss-Newton; it is chosen so that the paper's step K = 0.065 is stable and makes progress
  in the paper mode (K < 2 / lambda_max of the Hessian near a target).

Solvers (``cfg.mpc.solver``; ``paper=True`` forces ``pmp``):

* ``gauss_newton`` (default). The dynamics are linear, so the predicted positions and
  rates are z = z_free(x0) + M U (condensed problem, 2N variables; M, its blocks, the input
  Hessian r I and the row weights are built once in ``__init__``). Every term of J is half
  a squared residual, so the Gauss-Newton matrix H = J_r' J_r + r I is symmetric positive
  definite (r > 0) and d = -H^-1 g is a descent direction. The step lengths alpha in
  ``LINE_SEARCH`` are tried in one vectorised evaluation of the true cost and the cheapest
  one is taken only if it lowers J; otherwise the iterate stays where it is and the
  iterations end (at most ``max_iterations``, or when J falls by less than ``tolerance``
  relative). **Why it cannot diverge:** the cost of the iterates is non-increasing by
  construction and J >= 1/2 r |U|^2 >= 0; the start is the cheaper of the warm start and
  U = 0, so J(U) <= J(0; x0), which depends on the state only and is finite (the
  potentials are floored at r = 1e-3). Hence |U|^2 <= 2 J(0; x0) / r every cycle, whatever
  the history, the step sizes or the weights: U, x_next and the horizon stay finite and
  bounded. There is no step size to tune.

  Cost per cycle (plain numpy, so the count of numpy calls is what costs): where the
  reference's Jacobian does not depend on the iterate (the own reference unsaturated
  along the horizon, or a reference of the state only such as the route's) and no
  potential is active, J is one fixed quadratic there, H is a constant and its inverse is
  cached (``_constant_system``): the step is a matrix-vector product, and when its full
  step lands where J is still that quadratic, the minimum is reached and the iterations
  end without another convergence test (``_same_quadratic``). The (B, N, M) distances to
  the singular points are only formed when the predicted positions' bounding box meets a
  region's (``_near``), and not at all for the rest of a solve once no input as cheap
  as the current J can reach a region (``_out_of_reach``); the active potential residuals
  alone enter J_p. Otherwise H is built and solved by Cholesky (LAPACK dposv).
* ``pmp`` (paper mode). The paper's gradient descent from the discrete Pontryagin
  principle: costates backwards, lambda_N = dPhi/dx_N, lambda_k = dL/dx_k + A' lambda_{k+1},
  then u_k <- u_k - K (r u_k + B' lambda_{k+1}) with K = ``pmp_step``, exactly
  ``max_iterations`` iterations per cycle, warm start. There is no safeguard: for a step K
  above 2 / (largest eigenvalue of the Hessian) it diverges (``test/test_mpc.py``,
  ``test_paper_mode_diverges_above_the_step_bound``, computes that bound and shows both
  sides of it); close to a singular point the potentials' curvature lowers the bound.

Override hooks for subclasses (e.g. the route-following MPC in route.py):

* ``velocity_reference(pos, target) -> (v_d, dv_d/dp)``: pos (..., N, 2) predicted
  positions at k = 1..N; returns the reference rates (..., N, 2) and their Jacobian
  (..., N, 2, 2) (zeros if the reference does not depend on the prediction).
* ``state_velocity_reference(x0, target) -> None | v_d (N, 2)``: a reference of the state
  only (zero Jacobian), set once per cycle instead of ``velocity_reference``.
* ``position_reference(x0, target) -> None | (p_ref (N, 2), w (2,))``: an optional
  position tracking term 1/2 sum_k w (p_k - p_ref,k)^2 (default None: position weights 0).
  With ``state_velocity_reference``, what the solver derives from these arrays is kept
  while the same objects come back: return new arrays when they change, never change
  them in place.
* ``potential_points(x0, target) -> (points (M, 2), r0 (M,))``: the singular points and
  their faded radii. Return the same array objects while the answer is the same (both
  implementations cache it) and never change them in place: what the solver derives
  from them is kept while the same objects come back.
* ``warm_start() -> U (2N,)``: the first guess (default: the shifted last solution).
"""

import math
from typing import Optional, Tuple

import numpy as np
from scipy.linalg.lapack import dposv as _dposv

from ..base import IcmController, IcmStep
from ..potentials import R_FLOOR
from ...config import Config

LINE_SEARCH = np.array([1.0, 0.5, 0.25, 0.1, 0.02])   # step lengths tried together
POINT_WINDOW = 1.2        # rad: points further than this (+ a r0) from the phi range are left out
WINDOW_STEP = 0.5         # rad: the phi range is rounded out to this grid (point set cached)
DIVERGED = 1e12           # paper mode: an input this large has diverged (warm start dropped)


class Mpc(IcmController):
    """ICM-space MPC: Gauss-Newton with line search (default) or the paper's PMP descent."""

    name = 'mpc'

    def __init__(self, cfg: Config, paper: bool = False):
        super().__init__(cfg)
        m = cfg.mpc
        self.settings = m
        self.paper = bool(paper or m.solver == 'pmp')
        self.name = 'mpc_paper' if self.paper else 'mpc'
        n, dt = int(m.horizon), float(self.dt)
        self.n = n
        k = np.arange(1, n + 1)[:, None]
        j = np.arange(n)[None, :]
        # rows k = 1..N, columns j = 0..N-1: p_k and v_k as functions of u_j
        self.Tp = np.where(j < k, (k - j - 0.5) * dt * dt, 0.0)
        self.Tv = np.where(j < k, dt, 0.0)
        z = np.zeros((n, n))
        # z = (P_phi, P_theta, V_phi, V_theta) (4N) = z_free + M U, U = (u_phi, u_theta) (2N)
        self.M = np.block([[self.Tp, z], [z, self.Tp], [self.Tv, z], [z, self.Tv]])
        self.MT = self.M.T.copy()
        self.kdt = k[:, 0] * dt
        self.qv = np.array([m.q_dphi, m.q_dtheta])
        self.gain = np.array([m.q_phi / m.q_dphi, m.q_theta / m.q_dtheta])
        self.rdot_max = float(m.rdot_max)
        self._rdot2 = self.rdot_max ** 2
        self._diag_g = np.diag(self.gain)
        self._jac_lin = -self._diag_g
        self._jac_lin_n = np.broadcast_to(self._jac_lin, (int(m.horizon), 2, 2))
        self.r = float(m.r_input)
        self.sk = float(np.sqrt(m.k_rep))
        self.ia, self.ib = 1.0 / m.a, 1.0 / m.b
        self.hqv, self.hr = 0.5 * self.qv, 0.5 * self.r
        self.Mv = np.block([[self.Tv, z], [z, self.Tv]])      # rates (axis, k) of U
        self.MpT = np.block([[self.Tp, z], [z, self.Tp]]).T
        self.sq_rows = np.repeat(np.sqrt(self.qv), n)[:, None]
        self.rI = self.r * np.eye(2 * n)
        self._mpw = {}
        self._exact = None
        self._boxes, self._boxes_of, self._r0 = [], None, None
        self._skip_pot = False
        self._tp_reach = float(np.linalg.norm(self.Tp, axis=1).max())
        self._weights = {}            # (position weights, cost weights) per position weight
        self._refs_of = (None, None, None)   # the reference arrays the derived ones were made of
        self._const = {}              # constant Gauss-Newton systems (``_constant_system``)
        self._g_rep = np.repeat(self.gain, n)
        self._q_rep = np.repeat(self.qv, n)
        self._hq_rep = 0.5 * self._q_rep
        self._sq_rep = np.sqrt(self._q_rep)
        self._no_e = np.zeros((1, n, 0))
        # free response z_free = Kx x0 (positions and rates over the horizon, no input)
        one, zero = np.ones(n), np.zeros(n)
        self.Kx = np.vstack([np.column_stack([one, zero, self.kdt, zero]),
                             np.column_stack([zero, one, zero, self.kdt]),
                             np.column_stack([zero, zero, one, zero]),
                             np.column_stack([zero, zero, zero, one])])
        # the own reference's Jacobian is only needed for the accepted iterate (lazily)
        self._own_vref = (type(self).velocity_reference is Mpc.velocity_reference
                          and type(self).state_velocity_reference
                          is Mpc.state_velocity_reference)
        self._pp_key, self._pp_val = None, None
        self.alphas = LINE_SEARCH.copy()
        self.last_costs = []          # cost after each iteration of the last solve
        self.reset()

    # ------------------------------------------------------------------ hooks
    def velocity_reference(self, pos: np.ndarray, target: np.ndarray
                           ) -> Tuple[np.ndarray, np.ndarray]:
        """
        Return the saturated velocity reference of eq. 18-22 at ``pos`` and its Jacobian.

        pos (..., N, 2) predicted (phi, theta); returns v_d (..., N, 2) with
        v_eq = -gain * (p - p_d), v_d = min(1, rdot_max / |v_eq|) v_eq, and dv_d/dp
        (..., N, 2, 2). Saturated: dv_d/dp = -(rdot_max / |v_eq|) (I - n n') diag(gain).
        """
        g = self.gain
        veq = (target - pos) * g
        n2 = np.einsum('...i,...i->...', veq, veq)
        if n2.max(initial=0.0) <= self._rdot2:
            return veq, np.broadcast_to(self._jac_lin, veq.shape + (2,))
        inv = self.rdot_max / np.sqrt(n2 + 1e-300)
        s = np.minimum(inv, 1.0)
        vd = veq * s[..., None]
        # saturated: u u' with u = veq / |veq|, times s g; unsaturated: 0
        k = np.where(inv < 1.0, s ** 3 / self._rdot2, 0.0)
        jac = (veq[..., :, None] * veq[..., None, :]) * (k[..., None, None] * g) \
            - s[..., None, None] * self._diag_g
        return vd, jac

    def state_velocity_reference(self, x0: np.ndarray, target: np.ndarray
                                 ) -> Optional[np.ndarray]:
        """
        Return None, or v_d (N, 2) when the reference depends on the state only.

        A subclass whose reference does not depend on the predicted positions (its
        Jacobian is zero) returns it here once per cycle; ``velocity_reference`` is then
        not called by the solver. The default reference depends on the prediction: None.
        """
        return None

    def position_reference(self, x0: np.ndarray, target: np.ndarray
                           ) -> Optional[Tuple[np.ndarray, np.ndarray]]:
        """Return None (no position term) or (p_ref (N, 2), weights (2,)) for subclasses."""
        return None

    def potential_points(self, x0: np.ndarray, target: np.ndarray
                         ) -> Tuple[np.ndarray, np.ndarray]:
        """
        Return the singular points (M, 2) near the motion and their faded radii r0_i (M,).

        r0_i = min(r0, r_t,i / (1 + fade)) with r_t,i the normalised distance of the target
        from point i, so the target is outside every region (a point the target sits on is
        left out).
        """
        m = self.settings
        lo = math.floor(min(x0[0], target[0]) / WINDOW_STEP) * WINDOW_STEP
        hi = math.ceil(max(x0[0], target[0]) / WINDOW_STEP) * WINDOW_STEP
        key = (lo, hi, float(target[0]), float(target[1]))
        if self._pp_key == key:
            return self._pp_val
        pts = self.points_near(lo, hi)[:, :2]
        w = POINT_WINDOW + m.a * m.r0
        pts = pts[(pts[:, 0] > lo - w) & (pts[:, 0] < hi + w)]
        rt = np.sqrt(((target[0] - pts[:, 0]) / m.a) ** 2 + ((target[1] - pts[:, 1]) / m.b) ** 2)
        r0 = np.minimum(m.r0, rt / (1.0 + m.fade))
        keep = r0 > 1e-9           # a target on a singular point: that point's region is gone
        self._pp_key, self._pp_val = key, (pts[keep], r0[keep])
        return self._pp_val

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the warm start."""
        self._U = None
        self.last_costs = []

    def prepare(self, x: np.ndarray, target: np.ndarray) -> None:
        """Set up the problem of one cycle: free response, points, references."""
        x = np.asarray(x, dtype=float)
        target = np.asarray(target, dtype=float)
        n = self.n
        self._x0, self._target = x, target
        self._skip_pot = False
        self._zfree = self.Kx @ x
        self._tgt_rep = target.repeat(n)
        pts, r0 = self.potential_points(x, target)
        if self._boxes_of is not pts or self._r0 is not r0:   # per point set, not per cycle
            self._pphi, self._pth = pts[:, 0], pts[:, 1]
            self._pphi_a, self._pth_b = pts[:, 0] * self.ia, pts[:, 1] * self.ib
            self._r0 = r0
            self._ir0 = 1.0 / r0
            self._r0sq = r0 * r0
            m = self.settings
            self._boxes = [(p - m.a * r, p + m.a * r, t - m.b * r, t + m.b * r)
                           for p, t, r in zip(pts[:, 0].tolist(), pts[:, 1].tolist(),
                                              r0.tolist())]
            self._boxes_of = pts
        self._pref = self.position_reference(x, target)
        vs = None if self._own_vref else self.state_velocity_reference(x, target)
        refs = (vs, None, None) if self._pref is None else (vs,) + tuple(self._pref)
        if vs is not None and all(a is b for a, b in zip(refs, self._refs_of)):
            return              # the same reference arrays as last cycle: all derived stays
        self._refs_of = refs
        self._vd_state = None if vs is None else \
            np.ascontiguousarray(np.asarray(vs, dtype=float).T).ravel()
        if self._pref is None:
            self._pref_flat = self._w_rep = None
            self._wkey = None
        else:
            pref, w = self._pref
            self._pref_flat = np.ascontiguousarray(np.asarray(pref, dtype=float).T).ravel()
            self._wkey = (float(w[0]), float(w[1]))
        weights = self._weights.get(self._wkey)
        if weights is None:                     # per position weight, not per cycle
            w_rep = None if self._wkey is None else np.repeat(self._wkey, n)
            parts = ([] if w_rep is None else [0.5 * w_rep]) + [self._hq_rep,
                                                                np.full(2 * n, self.hr)]
            weights = self._weights[self._wkey] = (w_rep, np.concatenate(parts))
        self._w_rep, self._wvec = weights
        # the residuals of a reference of the state only are z - z_ref: one subtraction
        self._zref = None
        if self._vd_state is not None:
            self._zref = self._vd_state if self._pref is None else \
                np.concatenate((self._pref_flat, self._vd_state))

    def warm_start(self) -> np.ndarray:
        """Return the previous solution shifted by one step (zeros at the first cycle)."""
        n = self.n
        if self._U is None:
            return np.zeros(2 * n)
        U = self._U
        out = np.empty(2 * n)
        out[:n - 1], out[n - 1] = U[1:n], U[n - 1]
        out[n:2 * n - 1], out[2 * n - 1] = U[n + 1:], U[2 * n - 1]
        return out

    # ------------------------------------------------------------------ cost
    def _evaluate(self, U: np.ndarray):
        """
        Return the cost of each row of U (B, 2N), caching what the derivatives need.

        Flat layout, as z = z_free + M U: columns (p_phi,1..N, p_theta,1..N) of the
        positions and (v_phi, v_theta) of the rates. The potentials' residuals are only
        formed when some predicted point lies inside a region (the squared distance test
        needs no square root); otherwise the cache holds an empty array for them.
        """
        n, n2 = self.n, 2 * self.n
        Z = self._zfree + U @ self.MT                       # (B, 4N)
        P = Z[:, :n2]
        jac = parts = None
        # residuals X = ([p - p_ref,] v - v_d, u), cost 1/2 X' diag(2 wvec) X per row
        if self._zref is not None:                          # a reference of the state only
            if self._pref is None:
                X = np.concatenate((Z[:, n2:] - self._zref, U), axis=1)
            else:
                X = np.concatenate((Z - self._zref, U), axis=1)
        else:
            if self._own_vref:
                veq = (self._tgt_rep - P) * self._g_rep
                sq = veq[:, :n] * veq[:, :n] + veq[:, n:] * veq[:, n:]
                if sq.max() <= self._rdot2:
                    vd = veq
                    parts = (veq, None)
                else:
                    inv = self.rdot_max / np.sqrt(sq + 1e-300)
                    parts = (veq, inv)
                    s = np.minimum(inv, 1.0)
                    vd = (veq.reshape(-1, 2, n) * s[:, None, :]).reshape(-1, n2)
            else:
                P3 = P.reshape(-1, 2, n).transpose(0, 2, 1)
                vd3, jac = self.velocity_reference(P3, self._target)
                vd = np.asarray(vd3).transpose(0, 2, 1).reshape(-1, n2)
            if self._pref is None:
                X = np.concatenate((Z[:, n2:] - vd, U), axis=1)
            else:
                X = np.concatenate((P - self._pref_flat, Z[:, n2:] - vd, U), axis=1)
        ev = X[:, n2:2 * n2] if self._pref is not None else X[:, :n2]
        cost = (X * X) @ self._wvec
        e = self._no_e
        dpa = dqb = rr = None
        if self._boxes and not self._skip_pot and self._near(P):
            dpa = Z[:, :n, None] * self.ia - self._pphi_a       # (B, N, M), in units of a
            dqb = Z[:, n:n2, None] * self.ib - self._pth_b
            d2 = dpa * dpa + dqb * dqb
            if (d2 < self._r0sq).any():
                rr = np.sqrt(np.maximum(d2, R_FLOOR * R_FLOOR))
                e = np.maximum(1.0 / rr - self._ir0, 0.0) * self.sk   # > 0 inside r0_i
                cost = cost + (e * e).sum(axis=(1, 2))
        self._cache = (Z, jac, parts, ev, dpa, dqb, rr, e)
        self._X = X
        return cost

    def _out_of_reach(self, J: float) -> bool:
        """
        Tell whether no input sequence as cheap as J can reach a repulsive region.

        J >= 1/2 r |U|^2 without the potentials, and p_k = p_free,k + Tp[k] u per axis, so
        a row whose cost (computed without the potentials) is at most J stays within
        |Tp[N-1]| sqrt(2 J / r) of the free trajectory, a straight segment from x0. When
        that box misses every region's box, the potentials are exactly zero on every such
        row and the rest of the solve leaves them out: a row computed cheaper than J
        then has its true cost, and a dearer one is rejected whatever its potentials.
        """
        x = self._x0.tolist()
        reach = self._tp_reach * math.sqrt(2.0 * max(J, 0.0) / self.r)
        t1, tn = self.dt, self.n * self.dt
        alo, ahi = sorted((x[0] + t1 * x[2], x[0] + tn * x[2]))
        blo, bhi = sorted((x[1] + t1 * x[3], x[1] + tn * x[3]))
        return not self._meets_a_box(alo - reach, ahi + reach, blo - reach, bhi + reach)

    def _near(self, P: np.ndarray) -> bool:
        """
        Tell whether the predicted positions' bounding box meets a region's bounding box.

        A cheap, conservative test (two reductions and a few float comparisons per point)
        that skips the (B, N, M) distance arrays when every region is out of reach.
        """
        n = self.n
        P2 = P.reshape(-1, 2, n)
        (alo, blo), (ahi, bhi) = P2.min(axis=(0, 2)).tolist(), P2.max(axis=(0, 2)).tolist()
        return self._meets_a_box(alo, ahi, blo, bhi)

    def _meets_a_box(self, alo: float, ahi: float, blo: float, bhi: float) -> bool:
        """Tell whether the box [alo, ahi] x [blo, bhi] in (phi, theta) meets a region's box."""
        for plo, phi, tlo, thi in self._boxes:
            if plo < ahi and phi > alo and tlo < bhi and thi > blo:
                return True
        return False

    def cost(self, x: np.ndarray, target: np.ndarray, U: np.ndarray) -> np.ndarray:
        """
        Return J of input sequence(s) U (2N,) or (B, 2N) from state x towards target.

        U = (u_phi,0..N-1, u_theta,0..N-1). The one cost function of this module.
        """
        self.prepare(x, target)
        U = np.asarray(U, dtype=float)
        c = self._evaluate(np.atleast_2d(U))
        return c if U.ndim == 2 else float(c[0])

    # ------------------------------------------------------------------ derivatives
    def _ref_jacobian(self, i: int):
        """
        Return (kind, dv_d/dp (N, 2, 2) or None) at row i of the last evaluation.

        kind 'lin': the own reference unsaturated all along the horizon (dv_d/dp = -diag
        gain); 'zero': a reference independent of the prediction (all zeros); 'full': any
        other (the array). The first two make the Gauss-Newton matrix a constant.
        """
        _, jac, parts, *_ = self._cache
        if jac is not None:
            ji = jac[i]
            return ('full', ji) if ji.any() else ('zero', None)
        if parts is None:                   # ``state_velocity_reference``
            return 'zero', None
        veq, inv = parts
        if inv is None:
            return 'lin', None
        inv = inv[i]
        if inv.min() >= 1.0:
            return 'lin', None
        n = self.n
        vp, vt = veq[i, :n], veq[i, n:]
        s = np.minimum(inv, 1.0)
        k = np.where(inv < 1.0, s ** 3 / self._rdot2, 0.0)
        g0, g1 = self.gain
        D = np.empty((n, 2, 2))
        D[:, 0, 0] = (k * vp * vp - s) * g0
        D[:, 0, 1] = k * vp * vt * g1
        D[:, 1, 0] = k * vt * vp * g0
        D[:, 1, 1] = (k * vt * vt - s) * g1
        return 'full', D

    def _jacobian(self, i: int) -> np.ndarray:
        """Return dv_d/dp (N, 2, 2) at row i of the last evaluation."""
        kind, D = self._ref_jacobian(i)
        if kind == 'lin':
            return self._jac_lin_n
        return np.zeros((self.n, 2, 2)) if D is None else D

    def _potential_active(self, i: int):
        """Return (k, m, e, de/dphi, de/dtheta) of the active potential residuals at row i."""
        _, _, _, _, dpa, dqb, rr, e = self._cache
        if rr is None:
            return None
        ei = e[i]
        k, m = np.nonzero(ei)
        if not k.size:
            return None
        r = rr[i, k, m]
        gg = np.where(r > R_FLOOR, -self.sk / (r * r * r), 0.0)
        return k, m, ei[k, m], gg * dpa[i, k, m] * self.ia, gg * dqb[i, k, m] * self.ib

    def _gradient_z(self, i: int):
        """Return dJ/dp (N, 2) and dJ/dv (N, 2) at row i of the last evaluation."""
        n = self.n
        Z, ev = self._cache[0], self._cache[3]
        qev = self._q_rep * ev[i]                            # flat (2N,)
        kind, D = self._ref_jacobian(i)
        if kind == 'lin':
            gp = self._g_rep * qev                           # -(-G)' q ev
        elif kind == 'zero':
            gp = np.zeros(2 * n)
        else:
            qp, qt = qev[:n], qev[n:]
            gp = -np.concatenate([D[:, 0, 0] * qp + D[:, 1, 0] * qt,
                                  D[:, 0, 1] * qp + D[:, 1, 1] * qt])
        act = self._potential_active(i)
        if act is not None:
            k, _, e, ep, et = act
            gp = gp + np.concatenate([np.bincount(k, 2.0 * e * ep, minlength=n),
                                      np.bincount(k, 2.0 * e * et, minlength=n)])
        if self._pref is not None:
            gp = gp + self._w_rep * (Z[i, :2 * n] - self._pref_flat)
        return gp.reshape(2, n).T, qev.reshape(2, n).T

    def gradient(self, U: np.ndarray, i: int = 0) -> np.ndarray:
        """Return dJ/dU at the row i of the last evaluation (condensed chain rule)."""
        gp, gv = self._gradient_z(i)
        gz = np.concatenate([gp[:, 0], gp[:, 1], gv[:, 0], gv[:, 1]])
        return self.MT @ gz + self.r * U

    def _constant_system(self, kind: str):
        """
        Return (A, H, H^-1) of a constant reference Jacobian (cached per position weight).

        With the residual vector X of ``_evaluate`` ([p - p_ref,] v - v_d, u) and its
        constant Jacobian J_X, the gradient is g = A X with A = 2 J_X' diag(wvec) and
        the Gauss-Newton matrix H = A J_X (= J_t' J_t + r I + the position term).
        """
        key = (kind, self._wkey)
        hit = self._const.get(key)
        if hit is None:
            n = self.n
            D = self._jac_lin_n if kind == 'lin' else np.zeros((n, 2, 2))
            rows = [self._tracking_jacobian(D) / self.sq_rows, np.eye(2 * n)]
            if self._pref is not None:
                rows.insert(0, self.MpT.T)
            JX = np.vstack(rows)
            A = np.ascontiguousarray(2.0 * JX.T * self._wvec)
            H = A @ JX
            H = 0.5 * (H + H.T)
            hit = self._const[key] = (A, H, np.linalg.inv(H))
        return hit

    def _tracking_jacobian(self, D: np.ndarray) -> np.ndarray:
        """Return J_t = sqrt(Q) (M_v - (dv_d/dp) M_p) for dv_d/dp = D (N, 2, 2)."""
        n = self.n
        # (dv_d/dp) M_p: block (a, b) = diag(D_ab) Tp, rows (axis a, k), columns (axis b, j)
        dtp = (D.transpose(1, 2, 0)[:, :, :, None] * self.Tp).transpose(0, 2, 1, 3)
        return self.sq_rows * (self.Mv - dtp.reshape(2 * n, 2 * n))

    def _gn_step(self, U: np.ndarray, i: int, stop: Optional[float] = None
                 ) -> Tuple[Optional[np.ndarray], np.ndarray]:
        """
        Return the Gauss-Newton direction and the gradient at row i of the cache.

        H = J_t' J_t + J_p' J_p (+ position term) + r I with the residual Jacobians
        J_t = sqrt(Q) (M_v - (dv_d/dp) M_p) of the rate tracking and J_p = sqrt(2) de/dU
        of the potentials (only the active residuals' rows); the gradient is J' r + r U.
        Where dv_d/dp does not depend on the iterate (``_ref_jacobian`` 'lin' or 'zero')
        and no potential is active, H is a constant whose inverse is cached: the step is
        one matrix-vector product. The direction is None when |g|^2 / (2 r), a bound on
        the decrease the Gauss-Newton model predicts, is at most ``stop``: the iterate is
        converged.
        """
        n = self.n
        Z, ev = self._cache[0], self._cache[3]
        kind, D = self._ref_jacobian(i)
        if kind == 'full':
            Jt = self._tracking_jacobian(D)
            JtT, H, Hinv = Jt.T, None, None
            g = JtT @ (self._sq_rep * ev[i]) + self.r * U
            if self._pref is not None:
                g += self.MpT @ (self._w_rep * (Z[i, :2 * n] - self._pref_flat))
        else:
            A, H, Hinv = self._constant_system(kind)
            g = A @ self._X[i]              # tracking, position and input terms at once
        act = self._potential_active(i)
        if act is not None:
            k, _, e, ep, et = act
            # J_p rows (active k, point), columns (u_phi, u_theta): (ep Tp[k], et Tp[k])
            Tk = self.Tp[k]
            Jp = np.concatenate([ep[:, None] * Tk, et[:, None] * Tk], axis=1)
            g += 2.0 * (e @ Jp)
        if stop is not None and 0.5 * float(g @ g) / self.r <= stop:
            return None, g          # no step can lower J by more than ``stop`` (H >= r I)
        if act is None and Hinv is not None:
            self._exact = kind      # the cost is this quadratic here: the step is exact
            return -(Hinv @ g), g
        self._exact = None
        if H is None:
            H = JtT @ Jt + self.rI
            if self._pref is not None:
                H += self._position_hessian(self._pref[1])
        if act is not None:
            H = H + 2.0 * (Jp.T @ Jp)
        return _spd_solve(H, -g), g

    def _position_hessian(self, w: np.ndarray) -> np.ndarray:
        """Return M_p' diag(w) M_p (position tracking Hessian), cached per weight."""
        key = (float(w[0]), float(w[1]))
        hit = self._mpw.get(key)
        if hit is None:
            hit = self._mpw[key] = self.MpT @ (np.repeat(w, self.n)[:, None] * self.MpT.T)
        return hit

    # ------------------------------------------------------------------ solvers
    def solve(self, x: np.ndarray, target: np.ndarray,
              U0: Optional[np.ndarray] = None) -> Tuple[np.ndarray, float, int]:
        """Return (U, cost, iterations) from the warm start (or U0); no state is kept."""
        self.prepare(x, target)
        start = self.warm_start() if U0 is None else np.asarray(U0, dtype=float)
        if self.paper:
            return self._solve_pmp(start)
        return self._solve_gn(start)

    def _solve_gn(self, start: np.ndarray) -> Tuple[np.ndarray, float, int]:
        m, n = self.settings, self.n
        cands = np.zeros((2, start.size))
        cands[0] = start
        costs = self._evaluate(cands).tolist()
        i = _cheapest(costs)
        if i is None:
            i = 1
        U, J = cands[i], costs[i]
        self._Z = self._cache[0][i]
        self.last_costs = [J]
        self._skip_pot = bool(self._boxes) and self._out_of_reach(J)
        it = 0
        while it < m.max_iterations:
            d, g = self._gn_step(U, i, m.tolerance * J)
            if d is None:
                break
            if self._exact == 'zero' and self._vd_state is not None:
                # Without the potentials J is the quadratic Q = 1/2 X' W X, X affine in U (a
                # reference of the state only), and J >= Q; the step is Newton's on Q and
                # lands on its minimum U*, with Q(U*) = J + g'd + d'Hd/2 = J + g'd/2. If no
                # region is in reach of inputs as cheap as J, or U*'s prediction is outside
                # every region, J(U*) = Q(U*) = min Q <= min J: U* is the minimum of J.
                Z1 = self._Z + d @ self.MT
                if self._skip_pot or not self._boxes or not self._near(Z1[None, :2 * n]):
                    it += 1
                    U, J = U + d, J + 0.5 * float(g @ d)
                    self._Z = Z1
                    self.last_costs.append(J)
                    break
            trial = U + self.alphas[:, None] * d
            tc = self._evaluate(trial).tolist()
            i = _cheapest(tc)
            it += 1
            if i is None or not tc[i] < J:
                break                       # no decrease: keep the iterate
            U, J_old, J = trial[i], J, tc[i]
            self._Z = self._cache[0][i]
            self.last_costs.append(J)
            if J_old - J <= m.tolerance * max(J_old, 1e-12):
                break
            if i == 0 and self._exact is not None and self._same_quadratic(i, self._exact):
                break                       # the full step reached the quadratic's minimum
        return U.copy(), J, it

    def _same_quadratic(self, i: int, kind: str) -> bool:
        """
        Tell whether the cost around row i is the quadratic of the constant system ``kind``.

        So it is where the reference's Jacobian is of the same constant kind and no
        potential is active: a full Gauss-Newton step of that system then lands on the
        minimum of the very function (gradient zero), and the next step's convergence test
        is known to pass.
        """
        rr, e = self._cache[6], self._cache[7]
        if rr is not None and e[i].any():
            return False
        return self._ref_jacobian(i)[0] == kind

    def costates(self, i: int = 0) -> Tuple[np.ndarray, np.ndarray]:
        """
        Return the costates lambda_1..lambda_N (N, 4) of row i of the last evaluation.

        Backwards: lambda_N = dPhi/dx_N, lambda_k = dL/dx_k + A' lambda_{k+1}; with
        A' = [[I, 0], [dt I, I]]. Also returns dH/du_k - r u_k = B' lambda_{k+1} (N, 2).
        """
        gp, gv = self._gradient_z(i)
        n, dt = self.n, self.dt
        lam = np.empty((n, 4))
        nxt = np.zeros(4)
        for k in range(n - 1, -1, -1):          # index k holds lambda_{k+1}
            nxt = np.r_[gp[k] + nxt[:2], gv[k] + dt * nxt[:2] + nxt[2:]]
            lam[k] = nxt
        bl = 0.5 * dt * dt * lam[:, :2] + dt * lam[:, 2:]
        return lam, bl

    def _solve_pmp(self, start: np.ndarray) -> Tuple[np.ndarray, float, int]:
        m = self.settings
        U = start.copy()
        if not np.all(np.isfinite(U)) or np.abs(U).max(initial=0.0) > DIVERGED:
            U = np.zeros_like(U)            # a diverged warm start is not carried on
        J = float(self._evaluate(U[None])[0])
        self.last_costs = [J]
        for _ in range(m.max_iterations):
            _, bl = self.costates(0)
            dH = self.r * U + np.concatenate([bl[:, 0], bl[:, 1]])
            U = U - m.pmp_step * dH
            J = float(self._evaluate(U[None])[0])
            self.last_costs.append(J)
        self._Z = self._cache[0][0]
        return U, J, int(m.max_iterations)

    # ------------------------------------------------------------------ interface
    def predict(self, x: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Return the predicted states (N+1, 4) of U from x; row 0 is x."""
        x = np.asarray(x, dtype=float)
        hor = np.empty((self.n + 1, 4))
        hor[0] = x
        hor[1:] = (self.Kx @ x + self.M @ U).reshape(4, self.n).T
        return hor

    def step(self, x: np.ndarray, target: np.ndarray, context=None) -> IcmStep:
        """Solve one cycle; x_next is the state after the first input (context: unused)."""
        x = np.asarray(x, dtype=float)
        if self.paper:                      # may diverge: overflows are expected there
            with np.errstate(over='ignore', invalid='ignore'):
                U, J, it = self.solve(x, target)
        else:                               # bounded by construction (module docstring)
            U, J, it = self.solve(x, target)
        hor = np.empty((self.n + 1, 4))
        hor[0] = x
        hor[1:] = self._Z.reshape(4, self.n).T   # the prediction of U, last evaluation
        self._U = U
        return IcmStep(hor[1].copy(), hor, J, it)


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
