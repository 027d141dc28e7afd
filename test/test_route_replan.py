"""
Route replans: the reference starts at the ICM's own velocity, and no flip-flop at a tie.

Oracles: the ICM velocity handed to the controller (the reference at the first horizon step
may differ from it by at most the route's acceleration times that step, whatever the new
route's direction); the side of a singular point a route passes on, read from its points
(its theta where it crosses the point's phi, above or below the point's theta); the tie
between the two sides found here by bisection on that side, with the planner alone.
"""

import math
import random

from cob_mpc_base.config import default_config
from cob_mpc_base.icm.base import StepContext
from cob_mpc_base.icm.route import follower
from cob_mpc_base.icm.route.follower import RouteMpc
from cob_mpc_base.model.rho_filter import RhoDynamics
from cob_mpc_base.model.twist_space import singular_points
import numpy as np

CFG = default_config()
SP = singular_points(CFG.geometry)
POINT = SP[1][:2]                      # (0.904, pi/4): wheel 1's singular point


def _side(points: np.ndarray, p) -> int:
    """Return +1 (-1) when the polyline crosses p's phi above (below) p, 0 if it does not."""
    for a, b in zip(points[:-1], points[1:]):
        if (a[0] - p[0]) * (b[0] - p[0]) <= 0.0 and a[0] != b[0]:
            th = a[1] + (p[0] - a[0]) / (b[0] - a[0]) * (b[1] - a[1])
            return 1 if th > p[1] else -1
    return 0


def _reference_start(ctrl: RouteMpc) -> np.ndarray:
    """Return the route's reference velocity at the first horizon step."""
    return np.asarray(ctrl._ref.vel[0], dtype=float)


def _check_continuous(ctrl: RouteMpc, v: np.ndarray) -> None:
    v_ref = _reference_start(ctrl)
    tol = ctrl.accel * float(ctrl.kdt[0]) + 1e-6
    assert np.hypot(*(v_ref - v)) <= tol, (v_ref, v)
    cos = float(v_ref @ v) / (np.hypot(*v_ref) * np.hypot(*v))
    assert math.degrees(math.acos(min(1.0, cos))) < 5.0, (v_ref, v)


def test_first_plan_reference_starts_at_icm_velocity():
    """A route that leaves at right angles: the reference still starts along the motion."""
    ctrl = RouteMpc(CFG)
    v = np.array([1.0, 0.0])               # phi increasing; the target straight up in theta
    x = np.array([0.0, 0.0, *v])
    ctrl.step(x, np.array([0.0, 0.6]))
    _check_continuous(ctrl, v)
    assert ctrl.route.points[-1][1] == 0.6       # and the route still ends at the target


def test_replan_reference_starts_at_icm_velocity():
    """A full replan (the target jumps) starts from the ICM velocity, not its projection."""
    ctrl = RouteMpc(CFG)
    ctrl.step(np.array([0.0, 0.0, 0.0, 0.0]), np.array([0.5, 0.0]))
    replans = ctrl.replans
    v = np.array([0.8, 0.9])                      # moving, at 48 deg to +phi
    x = np.array([0.05, 0.0, *v])
    ctrl.step(x, np.array([-0.5, -0.4]))          # the new target lies behind the motion
    assert ctrl.replans == replans + 1
    _check_continuous(ctrl, v)


def _tie(ctrl: RouteMpc, x: np.ndarray, phi_t: float) -> float:
    """Return the target theta where the route from x flips sides of POINT (bisection)."""
    lo, hi = 0.55, 0.75
    s_lo = _side(ctrl.planner.plan(x, np.array([phi_t, lo])).points, POINT)
    assert s_lo != _side(ctrl.planner.plan(x, np.array([phi_t, hi])).points, POINT)
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if _side(ctrl.planner.plan(x, np.array([phi_t, mid])).points, POINT) == s_lo:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def test_noisy_target_at_the_tie_does_not_flip_sides(monkeypatch):
    """
    A target held at the tie between passing over and under a singular point, with noise.

    The ICM moves towards the point; the target jitters by +-0.01 rad round the tie for
    4 s, so the cheaper side changes all the time: the route keeps its side. (The dead
    band for small target moves is off here, so that every move is planned for.)
    """
    monkeypatch.setattr(follower, 'DEADBAND', 0.0)
    ctrl = RouteMpc(CFG)
    phi_t = POINT[0] + 0.45
    x = np.array([POINT[0] - 0.45, POINT[1] + 0.015, 0.6, 0.0])
    # the tie from the state and from a little ahead along its motion (where a route that
    # starts along the motion leaves from): the noise spans both
    ahead = x[:2] + np.array([x[2] ** 2 / (2.0 * ctrl.accel), 0.0])
    t0, t1 = _tie(ctrl, x[:2], phi_t), _tie(ctrl, ahead, phi_t)
    assert abs(t0 - t1) < 0.005
    theta_t = 0.5 * (t0 + t1)
    rng = random.Random(7)
    sides = []
    for _ in range(200):
        target = np.array([phi_t + rng.uniform(-0.01, 0.01),
                           theta_t + rng.uniform(-0.01, 0.01)])
        ctrl.step(x, target)
        sides.append(_side(ctrl.route.points, POINT))
    assert 0 not in sides
    assert ctrl.replans >= 6                      # full plans did happen all along
    flips = sum(a != b for a, b in zip(sides[:-1], sides[1:]))
    assert flips == 0, sides


def _context(rho_goal):
    """Return a step context of a base moving at rho_goal towards rho_goal."""
    return StepContext(rho=rho_goal, rho_dot=0.0, rho_goal=rho_goal,
                       rho_filter=RhoDynamics.of(CFG))


def test_jitter_below_the_dead_band_keeps_the_route():
    """A held target jittering by less than the dead band: the route's goal stays put."""
    ctrl = RouteMpc(CFG)
    x = np.array([0.3, 0.2, 0.0, 0.0])
    target = np.array([0.8, 0.1])
    ctrl.step(x, target, _context(0.3))
    goal = ctrl.route.goal.copy()
    rng = random.Random(3)
    half = 0.45 * follower.DEADBAND / math.sqrt(2.0)
    for _ in range(60):
        ctrl.step(x, target + np.array([rng.uniform(-half, half), rng.uniform(-half, half)]),
                  _context(0.3))
        assert np.array_equal(ctrl.route.goal, goal)
    far = target + np.array([1.5 * follower.DEADBAND, 0.0])
    ctrl.step(x, far, _context(0.3))                 # beyond the band: followed at once
    assert np.allclose(ctrl.route.goal, far)


def test_clean_small_step_is_taken_at_once():
    """A target held still, then moved by less than the dead band: the route goes there."""
    ctrl = RouteMpc(CFG)
    x = np.array([0.3, 0.2, 0.0, 0.0])
    target = np.array([0.8, 0.1])
    for _ in range(follower.QUIET + 1):
        ctrl.step(x, target, _context(0.3))
    step = target + np.array([0.0, 0.5 * follower.DEADBAND])
    ctrl.step(x, step, _context(0.3))
    assert np.allclose(ctrl.route.goal, step)


def test_slow_command_keeps_the_route():
    """
    A command slower than SLOW_RHO does not move the route while it changes.

    A zero command never does; a slow one held unchanged for QUIET cycles is followed, and
    a faster one at once.
    """
    ctrl = RouteMpc(CFG)
    x = np.array([0.3, 0.2, 0.0, 0.0])
    target = np.array([0.8, 0.1])
    ctrl.step(x, target, _context(0.3))
    goal = ctrl.route.goal.copy()
    for k in range(2 * follower.QUIET):
        ctrl.step(x, np.array([-1.2, 0.6]), _context(0.0))
        assert np.array_equal(ctrl.route.goal, goal)
    for k in range(follower.QUIET):
        wander = np.array([-1.1 + 0.01 * (k % 2), 0.6])         # a slow, changing command
        ctrl.step(x, wander, _context(0.5 * (-1) ** k * follower.SLOW_RHO))
        assert np.array_equal(ctrl.route.goal, goal)
    for _ in range(follower.QUIET + 1):                          # slow and unchanged
        ctrl.step(x, np.array([-0.9, 0.5]), _context(0.5 * follower.SLOW_RHO))
    assert np.allclose(ctrl.route.goal, [-0.9, 0.5])
    ctrl.step(x, np.array([-1.2, 0.6]), _context(2.0 * follower.SLOW_RHO))
    assert np.allclose(ctrl.route.goal, [-1.2, 0.6])
