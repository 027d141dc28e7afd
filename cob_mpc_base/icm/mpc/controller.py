"""
The MPC of the ICM state: a double integrator steered around the singular points.

The ICM (phi, theta) is a point mass whose accelerations the MPC chooses over a horizon of
N steps (``problem.py``); it minimises one cost (``costs.py``): the deviation of the rates
from a velocity reference that points to the target, the size of the inputs and a
repulsive potential around every singular point. The first input is applied and the next
cycle starts from the shifted solution.

Design choices:

* **Velocity reference at the predicted states, differentiated.** The saturated reference
  of the paper (eq. 18-22), v_d(p) = min(1, rdot_max / |v_eq|) v_eq with
  v_eq = -(q11/q33, q22/q44) (p - p_d), is evaluated at every predicted position p_k, and
  its Jacobian dv_d/dp is part of the residual Jacobian (and of the costates). A reference
  frozen at x0 would ask for the same velocity for the whole horizon wherever the
  prediction went: a predicted path bent around a potential would be pulled back along the
  old direction instead of re-aiming at the target from where it is, and near the target it
  would predict an overshoot. Because the reference is part of the cost, "the cost never
  increases" is a statement about the one function that is minimised. The reference is a
  hook (``velocity_reference``).
* **Potentials faded at the target.** Each singular point i gets its own radius
  r0_i = min(r0, r_t,i / (1 + fade)) (``potentials.faded_radii``), r_t,i the normalised
  distance of the target from point i: the target always lies outside every repulsive
  region (with the margin ``fade``), so at the target the potentials and their gradients
  vanish and the target is the exact fixed point of the closed loop even when it lies
  inside a region of radius r0. The default a * r0 = 0.65 rad stays below ~0.67 rad (the
  bl and br points are 1.33 rad apart in phi), so neighbouring regions do not overlap into
  a trap.
* **Warm start**: the previous solution shifted by one step (last input repeated); the
  solver starts from whichever of the warm start and U = 0 is cheaper.
* **Tuning** (the ``mpc.*`` parameters): a stiff theta gain (q22/q44 = 64 1/s against
  q11/q33 = 10 1/s) makes the ICM settle theta first and cross phi away from the equator,
  where the wheels turn less; rdot_max = 2 rad/s. The pipeline's steering budget
  (``mpc.steer_rate_budget``) slows the whole motion in time where a wheel would steer
  faster. The overall scale of the weights (q33 = 5, r = 0.01, k_rep = 40) changes nothing
  for Gauss-Newton; it is chosen for the paper's step (``paper.py``).

Solvers (``mpc.solver``; ``paper=True`` forces ``pmp``): ``gauss_newton`` (default,
``gauss_newton.py``: cannot diverge, no step size to tune; at most ``mpc.max_iterations``)
and ``pmp``, the paper's gradient descent (``paper.py``, controller ``mpc_paper``; always
``mpc.paper_iterations`` steps). ``convergence.py`` measures how close a solver's answers
come to the minimum of each cycle's problem (``record_solves``, ``solve_log``).

Override hooks for subclasses (e.g. the route-following MPC):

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

The attributes and methods the route-following MPC relies on: ``settings``, ``n``,
``kdt``, ``dt``, ``cfg``, ``_x0`` (the state of the cycle), ``last_costs``, ``reset``,
``warm_start``, ``step`` and the hooks above.
"""

import math
from typing import Optional, Tuple

import numpy as np

from . import convergence as _convergence
from . import costs as _costs
from .costs import CostModel
from .gauss_newton import GaussNewton, Solution
from .paper import solve_pmp
from .problem import horizon
from ..base import IcmController, IcmStep
from ..hold import TargetHold
from ..potentials import faded_radii
from ...config import Config

POINT_WINDOW = 1.2        # rad: points further than this (+ a r0) from the phi range are left out
WINDOW_STEP = 0.5         # rad: the phi range is rounded out to this grid (point set cached)


class Mpc(IcmController):
    """ICM-space MPC: Gauss-Newton with line search (default) or the paper's PMP descent."""

    name = 'mpc'

    def __init__(self, cfg: Config, paper: bool = False):
        super().__init__(cfg)
        m = cfg.mpc
        self.settings = m
        self.paper = bool(paper or m.solver == 'pmp')
        self.name = 'mpc_paper' if self.paper else 'mpc'
        self.n = int(m.horizon)
        self.horizon = horizon(self.n, float(self.dt))
        self.kdt = self.horizon.kdt
        # the own reference is inlined in the cost (``costs.py``); a subclass's is called
        own = (type(self).velocity_reference is Mpc.velocity_reference
               and type(self).state_velocity_reference is Mpc.state_velocity_reference)
        self._own_vref = own
        self.costs = CostModel(m, self.horizon, None if own else self.velocity_reference)
        self.solver = GaussNewton(self.costs, m.max_iterations, m.tolerance)
        self._points_of = (None, None)     # (key, (points, r0)) of ``potential_points``
        self._window_of = (None, None, None)        # ((lo, hi), points_near's, the window's)
        self.hold = TargetHold()
        self._protected_of = (None, None, None)     # (points, r0 in, r0 out) of ``protect``
        self._protected_full = False                # that r0 out is r0 everywhere
        self._pts_floats = (None, [])               # (points, as float pairs) of ``protect``
        self.solution: Optional[Solution] = None      # the last solve's
        self.last_costs = []          # cost after each iteration of the last solve
        self._recorder = None         # ``convergence.Recorder`` while recording
        self.reset()

    # ------------------------------------------------------------------ hooks
    def velocity_reference(self, pos: np.ndarray, target: np.ndarray
                           ) -> Tuple[np.ndarray, np.ndarray]:
        """
        Return the saturated velocity reference of eq. 18-22 at ``pos`` and its Jacobian.

        pos (..., N, 2) predicted (phi, theta); returns v_d (..., N, 2) and dv_d/dp
        (..., N, 2, 2) (``costs.velocity_reference``).
        """
        return _costs.velocity_reference(pos, target, self.costs.gain, self.costs.rdot_max)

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

        r0_i = ``faded_radii``(r0, r_t,i, fade) with r_t,i the normalised distance of the
        target from point i, so the target is outside every region (a point the target
        sits on is left out).
        """
        m = self.settings
        lo = math.floor(min(x0[0], target[0]) / WINDOW_STEP) * WINDOW_STEP
        hi = math.ceil(max(x0[0], target[0]) / WINDOW_STEP) * WINDOW_STEP
        key = (lo, hi, float(target[0]), float(target[1]))
        if self._points_of[0] == key:
            return self._points_of[1]
        src = self.points_near(lo, hi)
        wkey, wsrc, pts = self._window_of
        if wkey != (lo, hi) or wsrc is not src:     # the window's points, kept per window
            w = POINT_WINDOW + m.a * m.r0
            pts = src[:, :2]
            pts = pts[(pts[:, 0] > lo - w) & (pts[:, 0] < hi + w)]
            self._window_of = ((lo, hi), src, pts)
        rt = np.sqrt(((target[0] - pts[:, 0]) / m.a) ** 2 + ((target[1] - pts[:, 1]) / m.b) ** 2)
        r0 = faded_radii(m.r0, rt, m.fade)
        keep = r0 > 1e-9           # a target on a singular point: that point's region is gone
        if not keep.all():
            pts, r0 = pts[keep], r0[keep]
        last = self._points_of[1]
        if last is not None and last[0] is pts and np.array_equal(last[1], r0):
            r0 = last[1]            # the same answer: the same objects (the solver keeps them)
        self._points_of = (key, (pts, r0))
        return self._points_of[1]

    def warm_start(self) -> np.ndarray:
        """Return the previous solution shifted by one step (zeros at the first cycle)."""
        if self._U is None:
            return np.zeros(2 * self.n)
        return self.horizon.shifted(self._U)

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the warm start and the target's history."""
        self._U = None
        self.last_costs = []
        self.hold.reset()

    def protect(self, x: np.ndarray, target: np.ndarray, pts: np.ndarray, r0: np.ndarray
                ) -> np.ndarray:
        """
        Return the radii the potentials use this cycle: faded only for a held target.

        ``potential_points`` fades every region at the target; while the target moves
        (``hold``), each point keeps its protection instead, never below what the state
        needs (``potentials.faded_radii`` with the state's distances). The same array
        object comes back while the answer is the same for the same points (it does not
        depend on the faded radii r0 handed in).
        """
        if self.hold.held or not len(pts):
            return r0
        m = self.settings
        last_pts, _, last_out = self._protected_of
        if self._beyond_every_fade(x, target, pts):
            # fast path: every radius is r0 (below), without the dozen numpy calls
            if last_pts is pts and self._protected_full:
                return last_out
            out = np.full(len(pts), float(m.r0))
            self._protected_of, self._protected_full = (pts, r0, out), True
            return out
        ia, ib = 1.0 / m.a, 1.0 / m.b
        rt = np.hypot((target[0] - pts[:, 0]) * ia, (target[1] - pts[:, 1]) * ib)
        rx = np.hypot((x[0] - pts[:, 0]) * ia, (x[1] - pts[:, 1]) * ib)
        out = faded_radii(m.r0, rt, m.fade, rx)
        if last_pts is pts and np.array_equal(out, last_out):
            return last_out
        self._protected_of = (pts, r0, out)
        self._protected_full = bool((out == m.r0).all())
        return out

    def _beyond_every_fade(self, x: np.ndarray, target: np.ndarray, pts: np.ndarray) -> bool:
        """
        Tell whether ``protect``'s radii are all r0: the target beyond every point's fade.

        With the target's normalised distance r_t,i / (1 + fade) above r0 for every point,
        ``faded_radii`` gives min(r0, max(r0, (1 + fade) r_x,i)) = r0 whatever the (finite)
        state. Scalar math on the same operands; a relative margin of 1e-9 covers any last
        bit by which math's and numpy's hypot may differ, so the test only errs towards
        the full formula. The points as floats are kept while the same array comes back.
        """
        x0, x1 = float(x[0]), float(x[1])
        if not (math.isfinite(x0) and math.isfinite(x1)) or not 1.0 + self.settings.fade > 0.0:
            return False
        key, fl = self._pts_floats
        if key is not pts:
            fl = [tuple(p) for p in pts[:, :2].tolist()]
            self._pts_floats = (pts, fl)
        m = self.settings
        t0, t1 = float(target[0]), float(target[1])
        ia, ib = 1.0 / m.a, 1.0 / m.b
        bound = m.r0 * (1.0 + m.fade) * (1.0 + 1e-9)
        for p, t in fl:
            if not math.hypot((t0 - p) * ia, (t1 - t) * ib) > bound:
                return False
        return True

    def prepare(self, x: np.ndarray, target: np.ndarray) -> None:
        """Set up the problem of one cycle: free response, points, references."""
        x = np.asarray(x, dtype=float)
        target = np.asarray(target, dtype=float)
        self._x0 = x
        pts, r0 = self.potential_points(x, target)
        r0 = self.protect(x, target, pts, r0)
        pref = self.position_reference(x, target)
        vs = None if self._own_vref else self.state_velocity_reference(x, target)
        self.costs.prepare(x, target, pts, r0, vs, pref)

    # ------------------------------------------------------------------ cost
    def cost(self, x: np.ndarray, target: np.ndarray, U: np.ndarray) -> np.ndarray:
        """
        Return J of input sequence(s) U (2N,) or (B, 2N) from state x towards target.

        U = (u_phi,0..N-1, u_theta,0..N-1). The one cost function both solvers minimise.
        """
        self.prepare(x, target)
        U = np.asarray(U, dtype=float)
        c = self.costs.evaluate(np.atleast_2d(U))
        return c if U.ndim == 2 else float(c[0])

    def gradient(self, U: np.ndarray, i: int = 0) -> np.ndarray:
        """
        Return dJ/dU at the row i of the last evaluation (condensed chain rule).

        The readable gradient, dJ/dz of every term mapped through M'; the Gauss-Newton
        step forms it as one product A X where its system is constant.
        """
        return self.costs.gradient(U, i)

    # ------------------------------------------------------------------ solvers
    def solve(self, x: np.ndarray, target: np.ndarray,
              U0: Optional[np.ndarray] = None) -> Tuple[np.ndarray, float, int]:
        """Return (U, cost, iterations) from the warm start (or U0); the warm start stays."""
        self.prepare(x, target)
        start = self.warm_start() if U0 is None else np.asarray(U0, dtype=float)
        if self.paper:
            m = self.settings
            sol = solve_pmp(self.costs, start, m.pmp_step, m.paper_iterations)
        else:
            sol = self.solver.solve(start)
        if self._recorder is not None and (self._own_vref
                                           or self.costs.refs.vd_state is not None):
            self._recorder.add(self.costs, sol.U)
        self.solution = sol
        self.last_costs = sol.costs
        return sol.U, sol.cost, sol.iterations

    # ------------------------------------------------------------------ convergence
    def record_solves(self, keep: int = _convergence.KEEP) -> None:
        """
        Start keeping solves' problems and answers (``solve_log``; off by default).

        ``keep`` to 2 ``keep`` of them, evenly spread over the run (``convergence.Recorder``;
        all of them while there are fewer). A record holds the arrays the cost model was
        prepared with. Problems whose reference depends on the prediction in a subclass's
        own way are not recorded (they cannot be rebuilt later).
        """
        self._recorder = _convergence.Recorder(keep)

    def solve_log(self) -> Optional[_convergence.SolveLog]:
        """Return the recorded solves (``convergence.ratios`` rates them), None if not kept."""
        if self._recorder is None:
            return None
        return _convergence.SolveLog(settings=self.settings, horizon=self.horizon,
                                     records=self._recorder.records)

    # ------------------------------------------------------------------ interface
    def predict(self, x: np.ndarray, U: np.ndarray) -> np.ndarray:
        """
        Return the predicted states (N+1, 4) of U from x; row 0 is x.

        The readable prediction: ``step`` takes its horizon from the solver's last
        evaluation instead (the same numbers, no second product).
        """
        return self.horizon.predict(np.asarray(x, dtype=float), U)

    def step(self, x: np.ndarray, target: np.ndarray, context=None) -> IcmStep:
        """Solve one cycle; x_next is the state after the first input (context: unused)."""
        x = np.asarray(x, dtype=float)
        self.hold.update(float(target[0]), float(target[1]))
        if self.paper:                      # may diverge: overflows are expected there
            with np.errstate(over='ignore', invalid='ignore'):
                U, J, it = self.solve(x, target)
        else:                               # bounded by construction (gauss_newton.py)
            U, J, it = self.solve(x, target)
        hor = self.horizon.states(x, self.solution.Z)   # the prediction of U
        self._U = U
        return IcmStep(hor[1].copy(), hor, J, it)
