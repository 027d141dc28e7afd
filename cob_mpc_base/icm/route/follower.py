"""
The MPC that follows the least-steering route: ``RouteMpc`` (controller ``mpc_route``).

Why a route: distances in (phi, theta) are not what the wheels feel. Near theta = +-pi/2
(almost pure rotation) phi moves no wheel, and each singular point can be passed on the side
where its wheel turns less. A local MPC or the potential field takes the straight way round
the potentials and steers about as much as the other; the route is a global decision.
The route is planned by ``planner.RoutePlanner``, timed by ``speed.speed_profile`` and
followed here by the core MPC (``mpc.controller.Mpc``) with the route as its reference.
"""

import bisect
import dataclasses
import math
import time
from typing import List, NamedTuple, Optional, Tuple

import numpy as np

from .metric import extended_points, nearest_rep, path_length
from .passing import Passing, passing_goal
from .planner import Route, ROUTE_STEER_RATE, RoutePlanner
from .regions import Regions
from .replan import follows, keeps_old, lead, LEAD_SPEED, other_side, STALL_CYCLES, \
    STALL_SPEED, tangent
from .speed import CORNER_DV, horizon_reference, Profile, ProfileData, project, speed_profile
from ..base import IcmStep, StepContext
from ..mpc.controller import Mpc
from ..potentials import faded_radii
from ...config import Config

ROUTE_ACCEL = 20.0       # rad/s^2: ICM acceleration along the route in the speed profile
ROUTE_MPC_SPEED = 3.0    # rad/s: ICM speed along the route (None: the MPC's rdot_max)
POSITION_WEIGHT = 10.0   # weight of the distance to the route's time-parametrised point
RHO_STEPS = 250          # periods of the rho filter predicted for the speed profile
CONTACT_ACC = 0.45       # m/s^2: turning rate of a wheel's contact velocity (see speed_profile)
REPLAN_DEVIATION = 0.3   # rad: the ICM further than this from its route -> plan again
REPLAN_PERIOD = 25       # cycles: while the target moves, a full plan at least this often
SMALL_MOVE = 0.1         # rad: a target moving less than this only moves the route's end
SCALAR_SEGMENTS = 64     # projection: up to this many segments in plain floats (numpy above)
POINT_CACHE = 64         # windows whose singular points are kept
POINT_WINDOW = 1.2       # rad: points further than this (+ their region) from the motion: left out
DEADBAND = 0.06          # rad: a target move below this keeps the route (the stick's jitter) ...
QUIET = 25               # ... unless the target had not changed for this many cycles (clean step)
SLOW_RHO = 0.03          # m/s: a command slower than this keeps the route (its direction is noise)
CORNER_PASS = 0.03       # rad: the ICM this close to a corner of its route has passed it


class PointWindow(NamedTuple):
    """The singular points of a window (extended coordinates), and their coordinates sorted."""

    points: np.ndarray       # (M, 3) phi, theta, wheel
    phi: List[float]         # sorted
    theta: List[float]       # sorted


class RouteMpc(Mpc):
    """
    The MPC following the least-steering route; controller name ``mpc_route``.

    On a new target the route is planned from the state (``RoutePlanner``) and given its
    speed profile (``speed_profile``: steering rate <= ROUTE_STEER_RATE, ICM speed <=
    rdot_max, accelerations bounded, at rest at the goal). Every cycle the state is
    projected onto the route, and the time-parametrised route from that point on is the
    MPC's reference over the horizon: position p_ref,k (``position_reference``, weight
    POSITION_WEIGHT) and velocity v_ref,k (``velocity_reference``), both functions of
    the state x0 only, so the cost is one fixed function of the inputs within a solve and
    the Gauss-Newton line search of ``Mpc`` keeps it non-increasing and bounded. The goal
    handed to the core MPC is the route's end, in the representation the route arrives at
    (it may have crossed a pole: theta beyond pi/2 is the same twist direction as
    (phi + pi, pi - theta)). The potentials still guard every singular point, with the
    copies mirrored over the poles (``extended_points``), faded at the goal as in ``Mpc``.
    The pipeline's guarantees (desaturation keeps every limit, one ICM for all wheels) are
    untouched: this class only chooses the ICM motion. ``route_cost`` serves the pipeline's
    choice among the equivalent targets. The speed profile also keeps the wheels' contact
    velocities from turning too fast, with rho as the pipeline's filter will move it (from
    the step context; without one that cap is left out).

    Replans: a route planned while the ICM moves starts along its motion (a lead of its
    stopping distance), so the reference starts at the ICM's velocity; when the target
    moves, a new route round the other side of a singular point replaces the old one only
    when it is cheaper than the old route's rest, recomputed from the state, by
    ``replan.REPLAN_MARGIN`` + ``REPLAN_SHARE`` of that rest, while the ICM moves along it.

    Jitter: a target move of less than DEADBAND from the target the route was planned for
    keeps the route (the stick's jitter, which the stiff references would turn into
    reversals of the ICM), unless the target had stayed unchanged for QUIET cycles before
    it (a clean small step is taken at once); a command slower than SLOW_RHO (a release, a
    stick passing through zero, where its direction is mostly noise) keeps the route too,
    until its target has stayed unchanged for QUIET cycles (a zero command: always).

    Moving targets: a target that keeps moving (``Passing``: a sweep of the command through
    a row of singular points) is planned for with the potentials' regions in the metric
    (``passing_planner``, ``regions.Regions``), to a goal outside them (``_goal``): the
    route goes round the regions the potentials keep while the target moves, on one side
    of a row, instead of running through them and being pushed off at the last moment. A
    held target, or one that jumped once, is planned for as before, to the target itself.
    """

    name = 'mpc_route'

    def __init__(self, cfg: Config, steer_rate: Optional[float] = None,
                 speed: Optional[float] = None, accel: Optional[float] = None):
        super().__init__(cfg)
        self.name = 'mpc_route'
        speed = speed if speed is not None else ROUTE_MPC_SPEED
        self.speed = float(speed if speed is not None else cfg.mpc.rdot_max)
        self.steer_rate = float(steer_rate if steer_rate is not None else ROUTE_STEER_RATE)
        self.accel = float(accel if accel is not None else ROUTE_ACCEL)
        self.planner = RoutePlanner(cfg, self.steer_rate, self.speed)
        self.regions = Regions.of(cfg.mpc)
        self.passing_planner = RoutePlanner(cfg, self.steer_rate, self.speed,
                                            regions=self.regions)
        self.passing = Passing()
        self.w_pos = np.full(2, POSITION_WEIGHT)
        self.corner_dv = CORNER_DV
        self.contact_acc = CONTACT_ACC
        self._pts_cache = {}
        self._zero_jac = {}
        self._pp_sel, self._pp_set, self._pp_val = None, None, None
        self._pd = None
        self._fresh = False
        self.reset()

    # ------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the route and the warm start."""
        super().reset()
        self.route: Optional[Route] = None
        self.profile: Optional[Profile] = None
        self._plan_target = None
        self._last_goal = None
        self._steady = 0
        self._raw_last = None
        self._raw_steady = 0
        self._way_s = np.zeros(1)
        self._since_plan = 0
        self._s0 = 0.0
        self._passed = 0.0
        self._ref = None
        self._ref_key = None
        self._vview = None
        self._theta = 0.0
        self.plan_ms = 0.0
        self.replans = 0
        self.kept = 0
        self._stalled = 0
        self._held = False
        self._active = getattr(self, 'planner', None)
        self._side = 0
        if hasattr(self, 'passing'):
            self.passing.reset()

    def route_cost(self, x_from, x_to) -> float:
        """Cost of the least-steering route between two ICMs (for the equivalent targets)."""
        return self.planner.route_cost(x_from, x_to)

    def route_costs(self, x_from, goals) -> np.ndarray:
        """``route_cost`` from one ICM to each of goals (G, 2), in one batch."""
        return self.planner.route_costs(x_from, goals)

    # ------------------------------------------------------------ planning
    def _plan(self, x: np.ndarray, target: np.ndarray, full: bool,
              context: Optional[StepContext], hold: bool = False) -> None:
        """
        Plan a route from x to target (full) or only move its end (small target moves).

        A small move keeps the waypoints still ahead of the state and replaces the end; the
        speed profile always starts at the state with its current speed along the route.
        A full plan starts along the state's motion (``_fresh_route``), so the reference
        velocity at the plan is the ICM's own, not its projection; with ``hold`` (the target
        moved) a new route round the other side of a singular point (``replan.other_side``)
        replaces the old one only when it is cheaper than the old route's rest by the
        margin (``replan.keeps_old``), or when the ICM does not move along the old one
        (``replan.follows``), so a target near the tie between two sides does not flip the
        route from one side to the other; a new route on the same side is taken as before.
        """
        t0 = time.perf_counter()
        if full or self.route is None:
            route = self._fresh_route(x, target)
            self._held = False
            if hold and self.route is not None:
                rest = self._old_rest(x, target, route)
                if rest is not None:
                    route = rest
                    self.kept += 1
                    self._held = True
            self.replans += 1
            self.route = route
            self._since_plan = 0
        else:
            ahead = self._ahead(x)
            pts = np.concatenate([x[None, :2], ahead,
                                  [nearest_rep(target, self.route.points[-1])]])
            length = path_length(pts)
            # cost and steering stay those of the last full plan (an estimate: not needed
            # to follow the route, and a full plan follows within REPLAN_PERIOD cycles)
            self.route = dataclasses.replace(self.route, points=pts, length=length)
        self._plan_target = np.array(target, dtype=float)
        pts = self.route.points
        d = pts[1] - pts[0] if len(pts) > 1 else np.zeros(2)
        nrm = float(np.hypot(*d))
        v0 = float(x[2:] @ d / nrm) if nrm > 1e-12 else 0.0
        self.profile = speed_profile(self.planner.metric, pts, self.steer_rate,
                                     self.speed, self.accel, v0, corner_dv=self.corner_dv,
                                     rho_t=self._rho_prediction(context),
                                     contact_acc=self.contact_acc)
        d = pts[1:] - pts[:-1]
        self._way_s = np.zeros(len(pts))
        np.cumsum(np.hypot(d[:, 0], d[:, 1]), out=self._way_s[1:])
        self._s0 = 0.0
        self._passed = 0.0
        self._fresh = True
        self.plan_ms = 1e3 * (time.perf_counter() - t0)

    def _fresh_route(self, x: np.ndarray, target: np.ndarray) -> Route:
        """
        Return the least-cost route from the state, starting along its motion.

        The planner's route from x when its first segment leaves x along the ICM velocity
        (or the ICM is nearly still); else the lead along the motion (``replan.lead``) and the
        planner's route from the lead's end, costed together.
        """
        route = self._active.plan(x[:2], target)
        if tangent(x, route.points):
            return route
        p1 = lead(x, self.accel)
        if p1 is None:
            return route
        # the lead's own segment in the batch of the plan from its end (as if costed alone)
        rest, (c, s) = self._active.plan_with(p1, target, [(x[:2], p1)])
        pts = np.concatenate([x[None, :2], rest.points])
        return Route(points=pts, cost=float(c[0]) + rest.cost, steer=float(s[0]) + rest.steer,
                     length=path_length(pts), straight_cost=route.straight_cost)

    def _ahead(self, x: np.ndarray) -> np.ndarray:
        """
        Return the route's waypoints still ahead of the state (past its projection).

        A first one the moving ICM has already turned away from (behind its motion, e.g. a
        lead's corner it cut) is left out, so the route never leads back to it.
        """
        ahead = self.route.points[1:-1][self._way_s[1:-1] > self._s0 + 1e-9]
        v0, v1 = float(x[2]), float(x[3])
        if len(ahead) and math.hypot(v0, v1) > LEAD_SPEED and \
                (ahead[0][0] - x[0]) * v0 + (ahead[0][1] - x[1]) * v1 < 0.0:
            ahead = ahead[1:]
        return ahead

    def _old_rest(self, x: np.ndarray, target: np.ndarray, new: Route) -> Optional[Route]:
        """
        Return the old route's rest where it stays instead of the new route, else None.

        It stays where the ICM moves along it (``replan.follows``), it passes a singular
        point on the other side (``replan.other_side``) and the new route is not cheaper by
        the margin (``replan.keeps_old``). ``_old_rest_formula`` is the same with the rest
        costed first; this costs it only where the cost decides (the same answer, and the
        same projection of the state).
        """
        pts = self._rest_points(x, target)
        if not (follows(x, pts) and other_side(new.points, pts, self._singular_points)):
            return None
        rest = self._costed(pts)
        return rest if keeps_old(new.cost, rest.cost) else None

    def _old_rest_formula(self, x: np.ndarray, target: np.ndarray,
                          new: Route) -> Optional[Route]:
        """Return ``_old_rest``, the rest costed first (the readable formula)."""
        rest = self._rest(x, target)
        if follows(x, rest.points) and \
                other_side(new.points, rest.points, self._singular_points) and \
                keeps_old(new.cost, rest.cost):
            return rest
        return None

    def _rest(self, x: np.ndarray, target: np.ndarray) -> Route:
        """
        Return the old route's rest from the state to the moved target, costed afresh.

        The state, the waypoints still ahead of it and the target (in the representation
        nearest the old end): costed by the same metric and from the same state as a new
        route, so the two compare fairly.
        """
        return self._costed(self._rest_points(x, target))

    def _rest_points(self, x: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Return the points of ``_rest`` (the state projected onto the route, as there)."""
        self._project(x)
        ahead = self._ahead(x)
        return np.concatenate([x[None, :2], ahead,
                               [nearest_rep(target, self.route.points[-1])]])

    def _costed(self, pts: np.ndarray) -> Route:
        """Return the old route's rest through pts, costed by the active metric."""
        c, s = self._active.metric.segments(pts[:-1], pts[1:])
        return Route(points=pts, cost=float(c.sum()), steer=float(s.sum()),
                     length=path_length(pts), straight_cost=self.route.straight_cost)

    @staticmethod
    def _rho_prediction(context: Optional[StepContext]) -> Optional[np.ndarray]:
        """Return (times, |rho|) of the pipeline's rho filter run towards its goal, or None."""
        if context is None:
            return None
        return context.rho_filter.prediction(float(context.rho), float(context.rho_dot),
                                             float(context.rho_goal), RHO_STEPS)

    def _update_route(self, x: np.ndarray, target: np.ndarray,
                      context: Optional[StepContext]) -> None:
        """Plan when the target changed (or the ICM left its route), else keep the route."""
        self.plan_ms = 0.0
        self._since_plan += 1
        last, self._last_goal = self._last_goal, (float(target[0]), float(target[1]))
        quiet = self._steady >= QUIET
        self._steady = self._steady + 1 if last == self._last_goal else 0
        if self.route is None or self._plan_target is None:
            self._plan(x, target, True, context)
            return
        pt = self._plan_target
        if self._stall(x):
            self._plan(x, target, True, context)
            return
        if target[0] == pt[0] and target[1] == pt[1]:
            # the same target: nearest_rep gives pt itself, moved = 0
            if self._project(x) > REPLAN_DEVIATION:
                self._plan(x, target, True, context)
            return
        q = nearest_rep(target, pt)
        moved = np.hypot(q[0] - float(pt[0]), q[1] - float(pt[1]))
        if moved > DEADBAND or (moved > 1e-9 and quiet):
            small = moved < SMALL_MOVE and self._since_plan < REPLAN_PERIOD
            if not small:
                self._plan(x, target, True, context, hold=True)
                return
            self._project(x)                    # the waypoints still ahead are kept
            self._plan(x, target, False, context)
            return
        if self._project(x) > REPLAN_DEVIATION:
            self._plan(x, target, True, context)

    def _stall(self, x: np.ndarray) -> bool:
        """
        Tell whether the ICM has stalled on its route (then it is planned again, unheld).

        Stalled: on a route kept by the hysteresis, slower than STALL_SPEED for
        STALL_CYCLES cycles while its goal is still further than SMALL_MOVE (e.g. held at a
        potential's region the kept route runs through).
        """
        if not self._held:
            self._stalled = 0
            return False
        g = self.route.points[-1]
        far = math.hypot(float(g[0] - x[0]), float(g[1] - x[1])) > SMALL_MOVE
        if far and math.hypot(float(x[2]), float(x[3])) < STALL_SPEED:
            self._stalled += 1
        else:
            self._stalled = 0
        if self._stalled >= STALL_CYCLES:
            self._stalled = 0
            return True
        return False

    def _project(self, x: np.ndarray) -> float:
        """
        Set the arc length of the route point nearest the state; return the distance.

        The search starts a little behind the last projection, so the state never jumps to
        a later part of the route that happens to pass close by. Up to SCALAR_SEGMENTS
        segments in plain floats (``ProfileData.project``), beyond with numpy (``project``).

        Corners: the ICM within CORNER_PASS of the next corner of its route has passed it,
        and the projection never goes back behind a corner passed. At a sharp corner (a turn
        of more than a right angle) the nearest point of the route is otherwise still on the
        segment before it while the ICM already moves along the one after it (it cuts the
        corner, or a potential keeps it just short of it): its projection then moves back,
        the reference returns to the segment before, and the ICM wobbles at the corner with
        the reference flipping every cycle.
        """
        p = self.profile
        if len(p.s) < 2:
            self._s0 = 0.0
            return float(np.hypot(*(p.pts[0] - x[:2])))
        pd = self._profile_data()
        lo = bisect.bisect_left(pd.s, self._s0 - 0.1)
        hit = None
        if len(p.s) - 1 - lo <= SCALAR_SEGMENTS and lo < len(p.s) - 1:
            hit = pd.project(lo, float(x[0]), float(x[1]))
        s0, dist = hit if hit is not None else project(p, lo, x)
        self._s0 = s0 if s0 > self._passed else self._passed
        ws = self._way_s
        k = bisect.bisect_right(ws, self._s0 + 1e-9)        # the next waypoint ahead
        if 0 < k < len(ws) - 1:
            c = self.route.points[k]
            if math.hypot(float(c[0]) - float(x[0]), float(c[1]) - float(x[1])) < CORNER_PASS:
                self._s0 = self._passed = float(ws[k])
        return dist

    def _profile_data(self) -> ProfileData:
        """Return the profile's ``ProfileData``, made once per profile."""
        if self._pd is None or self._pd.profile is not self.profile:
            self._pd = ProfileData(self.profile)
        return self._pd

    def _reference(self) -> None:
        """
        Set the time-parametrised route over the horizon, from the state's projection on.

        It depends on the profile and the projection s0 only: kept while both stay (at the
        end of a route, or holding). ``horizon_reference``, by ``ProfileData.reference``.
        """
        p = self.profile
        if self._ref_key is not None and self._ref_key[0] is p and self._ref_key[1] == self._s0:
            return
        self._ref_key = (p, self._s0)
        self._vview = None
        if len(p.s) < 2:
            self._ref = horizon_reference(p, self._s0, self.kdt)
        else:
            self._ref = self._profile_data().reference(self._s0, self.kdt)

    def _goal(self, x: np.ndarray, target: np.ndarray) -> np.ndarray:
        """
        Return the goal of the route this cycle, and choose the planner that routes to it.

        A target that only passes through (``passing.Passing``) is routed to with the
        regions' toll (``passing_planner``), to ``passing.passing_goal``: the target, or its
        exit above or below the regions it passes. Any other target (held, or one that
        jumped once) is routed to as it is, without the toll, so the state may come as close
        to a singular point as it needs. A change of planner plans afresh.
        """
        passing = self.passing.update(float(target[0]), float(target[1]))
        active = self.passing_planner if passing else self.planner
        if active is not self._active:
            self._active = active
            self._plan_target = None             # plan afresh with the other metric
        if not passing:
            self._side = 0
            return target
        goal, self._side = passing_goal(x, target, self.passing.velocity(float(self.dt)),
                                        self.passing_planner, self.regions, self._side)
        return goal

    # ------------------------------------------------------------ MPC hooks
    def state_velocity_reference(self, x0: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Return the route's velocity over the horizon: a function of the state only."""
        return self._ref.vel

    def velocity_reference(self, pos: np.ndarray, target: np.ndarray
                           ) -> Tuple[np.ndarray, np.ndarray]:
        """
        Return the route's velocity over the horizon (independent of the prediction).

        A batch (B, N, 2) gets a slice of one read-only broadcast view made once per
        reference (the solver asks at every evaluation of a batch).
        """
        vref = self._ref.vel
        shape = pos.shape[:-2] + vref.shape
        jac = self._zero_jac.get(shape)
        if jac is None:
            jac = self._zero_jac[shape] = np.zeros(shape + (2,))
        if len(shape) != 3:
            return np.broadcast_to(vref, shape), jac
        view = self._vview
        if view is None or len(view) < shape[0]:
            if vref.flags.c_contiguous:       # the view by hand: 0.7 us (broadcast_to: 2.5)
                view = np.ndarray((max(8, shape[0]),) + vref.shape, vref.dtype, vref, 0,
                                  (0,) + vref.strides)
                view.flags.writeable = False
            else:
                view = np.broadcast_to(vref, (max(8, shape[0]),) + vref.shape)
            self._vview = view
        return view[:shape[0]], jac

    def position_reference(self, x0: np.ndarray, target: np.ndarray):
        """Return the route's time-parametrised positions over the horizon and weights."""
        return self._ref.pos, self.w_pos

    def _window(self, phi_lo, phi_hi, theta_lo, theta_hi) -> PointWindow:
        """Return the singular points of the window (rounded out to whole radians), kept."""
        key = (math.floor(phi_lo), math.ceil(phi_hi), math.floor(theta_lo),
               math.ceil(theta_hi))
        hit = self._pts_cache.get(key)
        if hit is None:
            if len(self._pts_cache) > POINT_CACHE:
                self._pts_cache.clear()
            pts = extended_points(self.cfg.geometry, key[0], key[1], key[2], key[3])
            hit = self._pts_cache[key] = PointWindow(pts, sorted(pts[:, 0].tolist()),
                                                     sorted(pts[:, 1].tolist()))
        return hit

    def _singular_points(self, phi_lo: float, phi_hi: float, theta_lo: float,
                         theta_hi: float) -> np.ndarray:
        """Return the singular points (M, 3) of a window (``_window``'s, kept)."""
        return self._window(phi_lo, phi_hi, theta_lo, theta_hi).points

    def points_near(self, phi_lo: float, phi_hi: float) -> np.ndarray:
        """Singular points in extended coordinates near phi and the last state's theta."""
        return self._window(phi_lo, phi_hi, self._theta, self._theta).points

    def _bounds(self, x_0: float, x_1: float, g_0: float, g_1: float):
        """Return the window (phi lo, hi, theta lo, hi) of the motion from x to the goal g."""
        m = self.settings
        w = POINT_WINDOW + m.a * m.r0
        return (min(x_0, g_0) - w, max(x_0, g_0) + w,
                min(x_1, g_1) - POINT_WINDOW - m.b * m.r0,
                max(x_1, g_1) + POINT_WINDOW + m.b * m.r0)

    def window_points(self, x0: np.ndarray, target: np.ndarray
                      ) -> Tuple[np.ndarray, np.ndarray]:
        """
        Return the singular points (M, 2) inside the window of the motion, and faded radii.

        The window reaches ``POINT_WINDOW`` beyond the regions around the state and the
        target; each point's radius is faded at the target (``faded_radii``), and a point
        whose region is gone (the target on it) is left out.
        """
        m = self.settings
        lo, hi, tl, th = self._bounds(float(x0[0]), float(x0[1]), float(target[0]),
                                      float(target[1]))
        pts = self._window(lo, hi, tl, th).points[:, :2]
        pts = pts[(pts[:, 0] > lo) & (pts[:, 0] < hi) & (pts[:, 1] > tl) & (pts[:, 1] < th)]
        rt = np.sqrt(((target[0] - pts[:, 0]) / m.a) ** 2 + ((target[1] - pts[:, 1]) / m.b) ** 2)
        r0 = faded_radii(m.r0, rt, m.fade)
        keep = r0 > 1e-9           # a target on a singular point: that point's region is gone
        return pts[keep], r0[keep]

    def potential_points(self, x0: np.ndarray, target: np.ndarray
                         ) -> Tuple[np.ndarray, np.ndarray]:
        """
        Return ``window_points``: the singular points near the motion, faded radii.

        The same arrays are returned while the answer stays (as ``Mpc`` asks). It depends on
        the state only through which points fall inside the window: with the point set's
        coordinates sorted, four bisections tell that, so the last answer is kept while they
        and the target stay the same.
        """
        x_0, x_1 = float(x0[0]), float(x0[1])
        g_0, g_1 = float(target[0]), float(target[1])
        lo, hi, tl, th = self._bounds(x_0, x_1, g_0, g_1)
        win = self._window(lo, hi, tl, th)
        sel = (g_0, g_1, bisect.bisect_right(win.phi, lo), bisect.bisect_left(win.phi, hi),
               bisect.bisect_right(win.theta, tl), bisect.bisect_left(win.theta, th))
        if sel == self._pp_sel and win is self._pp_set and x_0 == x_0 and x_1 == x_1:
            return self._pp_val
        self._pp_sel, self._pp_set, self._pp_val = sel, win, self.window_points(x0, target)
        return self._pp_val

    def warm_start(self) -> np.ndarray:
        """
        Return the shifted last solution, or right after a (re)plan the route's own inputs.

        The route's inputs are the accelerations of its velocity reference; the core solver
        still starts from whichever of this and U = 0 is cheaper.
        """
        if not self._fresh:
            return super().warm_start()
        vref = self._ref.vel
        acc = np.diff(np.vstack([self._x0[None, 2:], vref]), axis=0) / self.dt    # (N, 2)
        return np.concatenate([acc[:, 0], acc[:, 1]])

    def _slow(self, target: np.ndarray, context: Optional[StepContext]) -> bool:
        """
        Tell whether the command is too slow for its direction to move the route.

        A zero command always is; a slow one (below SLOW_RHO) until its target has stayed
        unchanged for QUIET cycles (a slow command that is meant is followed then).
        """
        key = (float(target[0]), float(target[1]))
        self._raw_steady = self._raw_steady + 1 if key == self._raw_last else 0
        self._raw_last = key
        if context is None or self.route is None or self._plan_target is None:
            return False
        rho = abs(float(context.rho_goal))
        return rho == 0.0 or (rho < SLOW_RHO and self._raw_steady < QUIET)

    # ------------------------------------------------------------ one cycle
    def step(self, x: np.ndarray, target: np.ndarray,
             context: Optional[StepContext] = None) -> IcmStep:
        """
        Plan if needed, set the route reference, solve the MPC towards the route's end.

        ``context``: rho as the pipeline knows it, for the speed profile's contact cap.
        """
        x = np.asarray(x, dtype=float)
        target = np.asarray(target, dtype=float)
        self._theta = float(x[1])
        self._fresh = False
        if self._slow(target, context):
            self._update_route(x, self._plan_target, context)
        else:
            goal = self._goal(x, target)
            self._update_route(x, goal, context)
        self._reference()
        return super().step(x, self.route.goal, context)
