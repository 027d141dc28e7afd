"""
The MPC's cost terms: rate tracking of a velocity reference, inputs, positions, potentials.

    J(U) = sum_{k=1..N} [ 1/2 q33 (phi_dot_k - phi_dot_d(p_k))^2
                        + 1/2 q44 (theta_dot_k - theta_dot_d(p_k))^2
                        + sum_i k_rep (1/r_ik - 1/r0_i)^2  (r_ik <= r0_i) ]
         + sum_{k=0..N-1} 1/2 r u_k' u_k  [+ 1/2 sum_k w (p_k - p_ref,k)^2]

The k = 0 stage terms depend on x0 only (constant) and are left out; the terminal cost
Phi(x_N) is the stage cost at k = N without the input term. Every term is half a squared
residual: X = ([p - p_ref,] v - v_d, u) with weights ``wvec`` and the potentials'
residuals e = sqrt(k_rep) (1/r - 1/r0_i) inside the regions (``potentials.residuals``).

The velocity reference of the paper (eq. 18-22), ``velocity_reference``, saturates
v_eq = -gain (p - p_d) at rdot_max. ``CostModel.evaluate`` computes J of a batch of input
sequences in the flat layout of the condensed prediction (``problem.py``); where it
writes a formula again for speed, the readable one it stands for is named beside it:

* the own reference and its Jacobian in the flat layout (``CostModel.evaluate``,
  ``CostModel.reference_jacobian``) stand for ``velocity_reference``;
* the potentials' residuals for ``potentials.residuals``, formed only when the predicted
  positions' bounding box meets a region's (``PointSet.near``) and left out for the rest of
  a solve once no input as cheap as the current J can reach a region (``out_of_reach``).
"""

import math
from typing import NamedTuple, Optional, Tuple

import numpy as np

from .problem import Horizon
from ..potentials import R_FLOOR


def velocity_reference(pos: np.ndarray, target: np.ndarray, gain: np.ndarray,
                       rdot_max: float) -> Tuple[np.ndarray, np.ndarray]:
    """
    Return the saturated velocity reference of eq. 18-22 at ``pos`` and its Jacobian.

    pos (..., N, 2) predicted (phi, theta); returns v_d (..., N, 2) with
    v_eq = -gain * (p - p_d), v_d = min(1, rdot_max / |v_eq|) v_eq, and dv_d/dp
    (..., N, 2, 2). Saturated: dv_d/dp = -(rdot_max / |v_eq|) (I - n n') diag(gain).
    """
    rdot2 = rdot_max ** 2
    veq = (target - pos) * gain
    n2 = np.einsum('...i,...i->...', veq, veq)
    if n2.max(initial=0.0) <= rdot2:
        return veq, np.broadcast_to(-np.diag(gain), veq.shape + (2,))
    inv = rdot_max / np.sqrt(n2 + 1e-300)
    s = np.minimum(inv, 1.0)
    vd = veq * s[..., None]
    # saturated: u u' with u = veq / |veq|, times s g; unsaturated: 0
    k = np.where(inv < 1.0, s ** 3 / rdot2, 0.0)
    jac = (veq[..., :, None] * veq[..., None, :]) * (k[..., None, None] * gain) \
        - s[..., None, None] * np.diag(gain)
    return vd, jac


class PointSet(NamedTuple):
    """The singular points of a problem, their faded radii and what the cost derives."""

    pts: np.ndarray          # (M, 2) the points as the hook returned them
    r0: np.ndarray           # (M,) faded radii (the array the hook returned)
    phi_a: np.ndarray        # (M,) phi / a
    theta_b: np.ndarray      # (M,) theta / b
    ir0: np.ndarray          # (M,) 1 / r0
    r0sq: np.ndarray         # (M,) r0^2
    boxes: list              # [(phi_lo, phi_hi, theta_lo, theta_hi)] of each region
    scaled: np.ndarray       # (1, 2, 1, M) (phi / a, theta / b): both axes in one array

    def meets_a_box(self, alo: float, ahi: float, blo: float, bhi: float) -> bool:
        """Tell whether the box [alo, ahi] x [blo, bhi] in (phi, theta) meets a region's box."""
        for plo, phi, tlo, thi in self.boxes:
            if plo < ahi and phi > alo and tlo < bhi and thi > blo:
                return True
        return False

    def near(self, P: np.ndarray, n: int) -> bool:
        """
        Tell whether the predicted positions' bounding box meets a region's bounding box.

        P (B, 2N) the positions of a batch. A cheap, conservative test (two reductions and
        a few float comparisons per point) that skips the (B, N, M) distance arrays when
        every region is out of reach.
        """
        P2 = P.reshape(-1, 2, n)
        (alo, blo), (ahi, bhi) = P2.min(axis=(0, 2)).tolist(), P2.max(axis=(0, 2)).tolist()
        return self.meets_a_box(alo, ahi, blo, bhi)


def point_set(pts: np.ndarray, r0: np.ndarray, a: float, b: float) -> PointSet:
    """Return the ``PointSet`` of points (M, 2) with radii r0 (M,) in the ellipse (a, b)."""
    phi_a, theta_b = pts[:, 0] * (1.0 / a), pts[:, 1] * (1.0 / b)
    return PointSet(pts=pts, r0=r0, phi_a=phi_a, theta_b=theta_b,
                    ir0=1.0 / r0, r0sq=r0 * r0,
                    boxes=[(p - a * r, p + a * r, t - b * r, t + b * r)
                           for p, t, r in zip(pts[:, 0].tolist(), pts[:, 1].tolist(),
                                              r0.tolist())],
                    scaled=np.stack([phi_a, theta_b])[None, :, None, :])


class References(NamedTuple):
    """What the cost derives from one cycle's reference arrays (kept while they stay)."""

    of: tuple                          # the arrays (v_d of the state, p_ref, w) made of
    vd_state: Optional[np.ndarray]     # flat (2N,) reference of the state only, or None
    pref_flat: Optional[np.ndarray]    # flat (2N,) position reference, or None
    w_rep: Optional[np.ndarray]        # flat (2N,) position weights, or None
    wvec: np.ndarray                   # the weights of the residuals X ([p,] v, u)
    wkey: Optional[tuple]              # the position weights as floats (cache key)
    zref: Optional[np.ndarray]         # ([p_ref,] v_d) when the reference is of the state


class Evaluation:
    """
    What the last ``CostModel.evaluate`` of a batch (B rows) keeps for the derivatives.

    One record per ``CostModel``, overwritten by every evaluation (a new record per
    evaluation would cost more than some evaluations): read it before the next one.
    """

    __slots__ = ('Z', 'X', 'ev', 'jac', 'veq', 'inv', 'd', 'dpa', 'dqb', 'rr', 'e')

    def __init__(self):
        self.Z = None          # (B, 4N) the predictions
        self.X = None          # (B, .) the residuals ([p - p_ref,] v - v_d, u)
        self.ev = None         # (B, 2N) the rate residuals v - v_d
        self.jac = None        # (B, N, 2, 2) a subclass reference's dv_d/dp, or None
        self.veq = None        # (B, 2N) the own reference's v_eq, or None
        self.inv = None        # (B, N) rdot_max / |v_eq| if it saturates somewhere, or None
        self.d = None          # (B, 2, N, M) dpa and dqb in one array, or None
        self.dpa = None        # (B, N, M) (phi - phi_i) / a if a region is near, or None
        self.dqb = None        # (B, N, M) (theta - theta_i) / b, or None
        self.rr = None         # (B, N, M) floored distances if a point is inside, or None
        self.e = None          # (B, N, M) potential residuals (or an empty array)


class CostModel:
    """
    The cost J of one cycle's problem, its gradient and the Jacobians of its residuals.

    ``prepare`` sets the cycle (state, target, points, references); ``evaluate`` computes
    J of a batch and keeps an ``Evaluation`` (``last``) that the derivatives read by row.
    """

    def __init__(self, settings, hor: Horizon, reference=None):
        m, n = settings, hor.n
        self.n, self.hor = n, hor
        self.a, self.b = float(m.a), float(m.b)
        qv = np.array([m.q_dphi, m.q_dtheta])
        self.gain = np.array([m.q_phi / m.q_dphi, m.q_theta / m.q_dtheta])
        self.rdot_max = float(m.rdot_max)
        self.rdot2 = self.rdot_max ** 2
        self.jac_lin_n = np.broadcast_to(-np.diag(self.gain), (n, 2, 2))
        self.r = float(m.r_input)
        self.sk = float(np.sqrt(m.k_rep))
        self.ia, self.ib = 1.0 / m.a, 1.0 / m.b
        self._iab = np.array([self.ia, self.ib])[None, :, None, None]
        self._iab2 = self._iab[0, :, :, 0]                      # (2, 1)
        self.sq_rows = np.repeat(np.sqrt(qv), n)[:, None]
        self.g_rep = np.repeat(self.gain, n)
        self.q_rep = np.repeat(qv, n)
        self.sq_rep = np.sqrt(self.q_rep)
        self._hq_rep, self._hr = 0.5 * self.q_rep, 0.5 * self.r
        self._MT = hor.MT
        self._no_e = np.zeros((1, n, 0))
        self._weights = {}            # (position weights, cost weights) per position weight
        self._mpw = {}                # position Hessians per position weight
        # the ``References`` of no reference arrays (the own reference), made once
        self._plain = References(of=(None, None, None), vd_state=None, pref_flat=None,
                                 w_rep=None, wvec=np.concatenate(
                                     [self._hq_rep, np.full(2 * n, self._hr)]),
                                 wkey=None, zref=None)
        # None: the own reference, inlined in ``evaluate``; else the hook (pos, target)
        self.reference = reference
        self.points = None            # ``PointSet``
        self.refs = self._plain
        self.pref = None              # (p_ref (N, 2), w (2,)) of this cycle, or None
        self.skip_pot = False         # no input as cheap as the current J reaches a region
        self.last = Evaluation()      # of the last ``evaluate``

    # ------------------------------------------------------------------ the cycle
    def prepare(self, x: np.ndarray, target: np.ndarray, pts: np.ndarray, r0: np.ndarray,
                vs: Optional[np.ndarray], pref) -> None:
        """
        Set the problem of one cycle: free response, points, references.

        pts, r0 the points and their radii; vs a reference of the state only (N, 2) or
        None; pref None or (p_ref (N, 2), w (2,)). What is derived from pts and r0 is kept
        while the same array objects come back, and so is what is derived from vs and
        pref (vs not None).
        """
        n = self.n
        self.x0, self.target = x, target
        self.skip_pot = False
        self.zfree = self.hor.Kx @ x
        self.tgt_rep = target.repeat(n)
        p = self.points
        if p is None or p.pts is not pts or p.r0 is not r0:   # per point set, not per cycle
            self.points = point_set(pts, r0, self.a, self.b)
        self.pref = pref
        if vs is None and pref is None:         # the own reference: nothing to derive
            self.refs = self._plain
            return
        refs = (vs, None, None) if pref is None else (vs,) + tuple(pref)
        if vs is not None and all(a is b for a, b in zip(refs, self.refs.of)):
            return              # the same reference arrays as last cycle: all derived stays
        vd_state = None if vs is None else \
            np.ascontiguousarray(np.asarray(vs, dtype=float).T).ravel()
        if pref is None:
            pref_flat = wkey = None
        else:
            pr, w = pref
            pref_flat = np.ascontiguousarray(np.asarray(pr, dtype=float).T).ravel()
            wkey = (float(w[0]), float(w[1]))
        weights = self._weights.get(wkey)
        if weights is None:                     # per position weight, not per cycle
            w_rep = None if wkey is None else np.repeat(wkey, n)
            parts = ([] if w_rep is None else [0.5 * w_rep]) + [self._hq_rep,
                                                                np.full(2 * n, self._hr)]
            weights = self._weights[wkey] = (w_rep, np.concatenate(parts))
        # the residuals of a reference of the state only are z - z_ref: one subtraction
        zref = None
        if vd_state is not None:
            zref = vd_state if pref is None else np.concatenate((pref_flat, vd_state))
        self.refs = References(of=refs, vd_state=vd_state, pref_flat=pref_flat,
                               w_rep=weights[0], wvec=weights[1], wkey=wkey, zref=zref)

    # ------------------------------------------------------------------ cost
    def evaluate(self, U: np.ndarray) -> np.ndarray:
        """
        Return the cost of each row of U (B, 2N), keeping what the derivatives need.

        Flat layout, as z = z_free + M U: columns (p_phi,1..N, p_theta,1..N) of the
        positions and (v_phi, v_theta) of the rates. The potentials' residuals are only
        formed when some predicted point lies inside a region (the squared distance test
        needs no square root); otherwise ``last.e`` is an empty array.
        """
        n, n2 = self.n, 2 * self.n
        refs = self.refs
        Z = self.zfree + U @ self._MT                       # (B, 4N)
        P = Z[:, :n2]
        jac = veq = inv = None
        # residuals X = ([p - p_ref,] v - v_d, u), cost 1/2 X' diag(2 wvec) X per row
        if refs.zref is not None:                           # a reference of the state only
            if self.pref is None:
                X = np.concatenate((Z[:, n2:] - refs.zref, U), axis=1)
            else:
                X = np.concatenate((Z - refs.zref, U), axis=1)
        else:
            if self.reference is None:
                # the own reference (``velocity_reference``) in the flat layout
                veq = (self.tgt_rep - P) * self.g_rep
                vv = veq * veq
                sq = vv[:, :n] + vv[:, n:]
                if sq.max() <= self.rdot2:
                    vd = veq
                else:
                    inv = self.rdot_max / np.sqrt(sq + 1e-300)
                    s = np.minimum(inv, 1.0)
                    vd = (veq.reshape(-1, 2, n) * s[:, None, :]).reshape(-1, n2)
            else:
                P3 = P.reshape(-1, 2, n).transpose(0, 2, 1)
                vd3, jac = self.reference(P3, self.target)
                vd = np.asarray(vd3).transpose(0, 2, 1).reshape(-1, n2)
            if self.pref is None:
                X = np.concatenate((Z[:, n2:] - vd, U), axis=1)
            else:
                X = np.concatenate((P - refs.pref_flat, Z[:, n2:] - vd, U), axis=1)
        ev = X[:, n2:2 * n2] if self.pref is not None else X[:, :n2]
        cost = (X * X) @ refs.wvec
        e = self._no_e
        d = dpa = dqb = rr = None
        pts = self.points
        if pts.boxes and not self.skip_pot and pts.near(P, n):
            # the residuals of ``potentials.residuals``, in units of a and b: both axes
            # at once, d[:, 0] = phi / a - phi_i / a and d[:, 1] the same of theta
            d = P.reshape(-1, 2, n, 1) * self._iab - pts.scaled      # (B, 2, N, M)
            dpa, dqb = d[:, 0], d[:, 1]                              # (B, N, M) each
            d2 = (d * d).sum(axis=1)                # dpa^2 + dqb^2 (a sum of two terms)
            if (d2 < pts.r0sq).any():
                rr = np.sqrt(np.maximum(d2, R_FLOOR * R_FLOOR))
                e = np.maximum(1.0 / rr - pts.ir0, 0.0) * self.sk   # > 0 inside r0_i
                cost = cost + (e * e).sum(axis=(1, 2))
        last = self.last
        last.Z, last.X, last.ev, last.jac, last.veq, last.inv = Z, X, ev, jac, veq, inv
        last.d, last.dpa, last.dqb, last.rr, last.e = d, dpa, dqb, rr, e
        return cost

    def out_of_reach(self, J: float) -> bool:
        """
        Tell whether no input sequence as cheap as J can reach a repulsive region.

        J >= 1/2 r |U|^2 without the potentials, and p_k = p_free,k + Tp[k] u per axis, so
        a row whose cost (computed without the potentials) is at most J stays within
        |Tp[N-1]| sqrt(2 J / r) of the free trajectory, a straight segment from x0. When
        that box misses every region's box, the potentials are exactly zero on every such
        row and the rest of the solve leaves them out: a row computed cheaper than J
        then has its true cost, and a dearer one is rejected whatever its potentials.
        """
        x = self.x0.tolist()
        reach = self.hor.tp_reach * math.sqrt(2.0 * max(J, 0.0) / self.r)
        t1, tn = self.hor.dt, self.n * self.hor.dt
        alo, ahi = sorted((x[0] + t1 * x[2], x[0] + tn * x[2]))
        blo, bhi = sorted((x[1] + t1 * x[3], x[1] + tn * x[3]))
        return not self.points.meets_a_box(alo - reach, ahi + reach, blo - reach, bhi + reach)

    # ------------------------------------------------------------------ derivatives
    def reference_jacobian(self, i: int):
        """
        Return (kind, dv_d/dp (N, 2, 2) or None) at row i of the last evaluation.

        kind 'lin': the own reference unsaturated all along the horizon (dv_d/dp = -diag
        gain); 'zero': a reference independent of the prediction (all zeros); 'full': any
        other (the array; for the own reference the Jacobian of ``velocity_reference``,
        written out from the kept v_eq: ``saturated_jacobian``, as a view). The first two
        make the Gauss-Newton matrix a constant.
        """
        last = self.last
        if last.jac is not None:
            ji = last.jac[i]
            return ('full', ji) if ji.any() else ('zero', None)
        if last.veq is None:                # ``state_velocity_reference``
            return 'zero', None
        if last.inv is None:
            return 'lin', None
        W = self.saturated_jacobian(i)
        if W is None:
            return 'lin', None
        return 'full', W.transpose(2, 0, 1)

    def saturated_jacobian(self, i: int) -> Optional[np.ndarray]:
        """
        Return dv_d/dp of the own saturated reference at row i as W (2, 2, N), or None.

        W[a, b] = dv_d,a/dp_b = ((k v_a) v_b - [a = b] s) gain_b, k = s^3 / rdot_max^2
        where it saturates (else 0), s = min(1, rdot_max / |v_eq|); None where the
        reference is unsaturated along the whole horizon (then it is -diag gain). One
        array for all four entries, each by the same products in the same order as the
        entry-by-entry ``reference_jacobian_entries`` (a test holds them equal bit for
        bit). The own reference only (``last.veq`` and ``last.inv`` kept).
        """
        last = self.last
        inv = last.inv[i]
        if inv.min() >= 1.0:
            return None
        v2 = last.veq[i].reshape(2, self.n)
        s = np.minimum(inv, 1.0)
        k = np.where(inv < 1.0, s ** 3 / self.rdot2, 0.0)
        W = (k * v2)[:, None, :] * v2[None, :, :]
        W[0, 0] -= s
        W[1, 1] -= s
        W *= self.gain[None, :, None]
        return W

    def reference_jacobian_entries(self, i: int) -> np.ndarray:
        """Return ``saturated_jacobian``'s dv_d/dp (N, 2, 2) entry by entry (readable)."""
        last = self.last
        inv = last.inv[i]
        n = self.n
        vp, vt = last.veq[i, :n], last.veq[i, n:]
        s = np.minimum(inv, 1.0)
        k = np.where(inv < 1.0, s ** 3 / self.rdot2, 0.0)
        g0, g1 = self.gain
        D = np.empty((n, 2, 2))
        D[:, 0, 0] = (k * vp * vp - s) * g0
        D[:, 0, 1] = k * vp * vt * g1
        D[:, 1, 0] = k * vt * vp * g0
        D[:, 1, 1] = (k * vt * vt - s) * g1
        return D

    def potential_active(self, i: int):
        """Return (k, m, e, de/dphi, de/dtheta) of the active potential residuals at row i."""
        last = self.last
        if last.rr is None:
            return None
        ei = last.e[i]
        k, m = np.nonzero(ei)
        if not k.size:
            return None
        r = last.rr[i, k, m]
        gg = np.where(r > R_FLOOR, -self.sk / (r * r * r), 0.0)
        # (gg dpa / a, gg dqb / b) of the active residuals, both axes in one product
        g2 = gg * last.d[i][:, k, m] * self._iab2
        return k, m, ei[k, m], g2[0], g2[1]

    def gradient_z(self, i: int):
        """Return dJ/dp (N, 2) and dJ/dv (N, 2) at row i of the last evaluation."""
        n = self.n
        last = self.last
        qev = self.q_rep * last.ev[i]                        # flat (2N,)
        kind, D = self.reference_jacobian(i)
        if kind == 'lin':
            gp = self.g_rep * qev                            # -(-G)' q ev
        elif kind == 'zero':
            gp = np.zeros(2 * n)
        else:
            qp, qt = qev[:n], qev[n:]
            gp = -np.concatenate([D[:, 0, 0] * qp + D[:, 1, 0] * qt,
                                  D[:, 0, 1] * qp + D[:, 1, 1] * qt])
        gp = self._potential_and_pref_terms(gp, i)
        return gp.reshape(2, n).T, qev.reshape(2, n).T

    def _potential_and_pref_terms(self, gp: np.ndarray, i: int) -> np.ndarray:
        """Return ``gp`` (dJ/dp, flat (2N,)) plus the active potentials' and pref's terms."""
        n, last = self.n, self.last
        act = self.potential_active(i)
        if act is not None:
            k, _, e, ep, et = act
            gp = gp + np.concatenate([np.bincount(k, 2.0 * e * ep, minlength=n),
                                      np.bincount(k, 2.0 * e * et, minlength=n)])
        if self.pref is not None:
            gp = gp + self.refs.w_rep * (last.Z[i, :2 * n] - self.refs.pref_flat)
        return gp

    def gradient_flat(self, i: int):
        """
        Return dJ/dp and dJ/dv of ``gradient_z`` in the flat layout (2N,) each, row i.

        The same numbers as ``gradient_z`` bit for bit (a test holds it to it), in fewer
        numpy calls: a saturated own reference's term is formed from
        ``saturated_jacobian``'s (2, 2, N) array in one product instead of from four
        slices of dv_d/dp (N, 2, 2); the rest is ``gradient_z``'s.
        """
        last = self.last
        W = None
        if last.jac is None and last.veq is not None and last.inv is not None:
            W = self.saturated_jacobian(i)
        if W is None:
            gp, gv = self.gradient_z(i)
            return gp.T.ravel(), gv.T.ravel()
        n = self.n
        qev = self.q_rep * last.ev[i]
        P = W * qev.reshape(2, 1, n)            # P[a, b] = dv_d,a/dp_b q_a ev_a
        gp = -(P[0] + P[1]).ravel()
        gp = self._potential_and_pref_terms(gp, i)
        return gp, qev

    def gradient(self, U: np.ndarray, i: int = 0) -> np.ndarray:
        """Return dJ/dU at the row i of the last evaluation (condensed chain rule)."""
        gp, gv = self.gradient_z(i)
        gz = np.concatenate([gp[:, 0], gp[:, 1], gv[:, 0], gv[:, 1]])
        return self._MT @ gz + self.r * U

    def tracking_jacobian(self, D: np.ndarray) -> np.ndarray:
        """Return J_t = sqrt(Q) (M_v - (dv_d/dp) M_p) for dv_d/dp = D (N, 2, 2)."""
        n = self.n
        # (dv_d/dp) M_p: block (a, b) = diag(D_ab) Tp, rows (axis a, k), columns (axis b, j)
        dtp = (D.transpose(1, 2, 0)[:, :, :, None] * self.hor.Tp).transpose(0, 2, 1, 3)
        return self.sq_rows * (self.hor.Mv - dtp.reshape(2 * n, 2 * n))

    def position_hessian(self, w: np.ndarray) -> np.ndarray:
        """Return M_p' diag(w) M_p (position tracking Hessian), cached per weight."""
        key = (float(w[0]), float(w[1]))
        hit = self._mpw.get(key)
        if hit is None:
            MpT = self.hor.MpT
            hit = self._mpw[key] = MpT @ (np.repeat(w, self.n)[:, None] * MpT.T)
        return hit
