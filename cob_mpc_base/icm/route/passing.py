"""
A target that only passes through, and the goal a route to it steers to.

``Passing`` tells a target that keeps moving (a sweep of the command through a row of
singular points) from one that jumped once and stays (a step) or is held. For a passing
target the potentials keep every region (``potentials.faded_radii``), so a route to it is
planned with the regions' toll (``regions.Regions``) and to ``passing_goal``: the target
itself where it and its motion along the row stay outside every region, else its exit above
or below the regions, on the side nearer the target (where the ICM follows it closer), or
for a target along the middle of a row the side whose route is cheaper (doc/design.md,
section 7.7).
"""

import functools
import math
from typing import List, Optional, Tuple

import numpy as np

from .metric import nearest_rep
from .planner import RoutePlanner
from .regions import exits, exits_inside, inside, Regions
from .replan import keeps_old
from ..hold import HOLD_MOVE, HOLD_PERIODS

LOOK_AHEAD = 1.5         # s: a passing target's exits are chosen looking this far along its motion
LOOK_BEHIND = 0.5        # s: ... and this far back (the goal does not dip between two regions)
LOOK_SAMPLES = 6         # places along that look-ahead whose exits bound the goal's
PASSING_PERIODS = 12      # periods (0.24 s) a target must keep moving before it passes through
PASSING_SPEED_MAX = 20.0  # rad/s: a faster target velocity is a jump of representation, not motion
SIDE_MARGIN = 0.05       # rad: a side follows the target closer when its error is smaller by this
#                          (the command's jitter, +-0.01 rad, moves the difference by up to 0.04)


class Passing:
    """
    Whether the target only passes through: it keeps moving, not jumped once and stays.

    The target moves when it leaves HOLD_MOVE of the place it last stayed at (as for
    ``hold.TargetHold``); it keeps moving while it has moved at least twice within the last
    HOLD_PERIODS periods, and passes through once it has kept moving for PASSING_PERIODS
    periods. A step of the command (one jump, then held) does not pass through, nor does a
    short ramp of the stick to a new direction (it ends held, possibly near a singular
    point); a sweep of the direction does. ``velocity`` is its mean velocity
    over those periods (in the representation of the latest target).
    """

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        """Forget the history: not passing."""
        self.anchor = None
        self.k = 0
        self.moves: List[int] = []
        self.recent: List[Tuple[float, float]] = []
        self.since = 0

    def update(self, phi: float, theta: float) -> bool:
        """Take this period's target; return whether it passes through."""
        self.k += 1
        a = self.anchor
        if a is None or not math.hypot(phi - a[0], theta - a[1]) <= HOLD_MOVE:
            self.anchor = (float(phi), float(theta))
            self.moves.append(self.k)
        while self.moves and self.moves[0] <= self.k - HOLD_PERIODS:
            self.moves.pop(0)
        self.recent.append((float(phi), float(theta)))
        if len(self.recent) > HOLD_PERIODS + 1:
            self.recent.pop(0)
        self.since = self.since + 1 if len(self.moves) >= 2 else 0
        return self.since >= PASSING_PERIODS

    def velocity(self, dt: float) -> np.ndarray:
        """Return the target's mean velocity over the last periods [rad/s] (0 if unknown)."""
        if len(self.recent) < 2:
            return np.zeros(2)
        last = self.recent[-1]
        first = nearest_rep(self.recent[0], last)
        v = (np.array(last) - np.array(first)) / (dt * (len(self.recent) - 1))
        return v if np.isfinite(v).all() and np.hypot(*v) < PASSING_SPEED_MAX else np.zeros(2)


def passing_goal(x: np.ndarray, target: np.ndarray, v: np.ndarray, planner: RoutePlanner,
                 regions: Regions, last_side: int) -> Tuple[np.ndarray, int]:
    """
    Return the goal for a passing target and its side (1 above, -1 below, 0 the target).

    The target itself where it, and the places the next LOOK_AHEAD and the last LOOK_BEHIND
    of its motion in phi (velocity v) take it to at its own theta, lie outside every region;
    else its exit above or below (``exit_goal``). The side is the one that follows the
    target closer (the ICM will follow it there for as long as it passes): the one whose
    goal's direction error from the target (``direction_error``) is smaller by SIDE_MARGIN;
    ``last_side`` is kept unless the other's is. Where neither is (a target along the
    middle of a row) and no side was chosen yet, it is the side whose route from the state
    x plus the way along that side to the exit of the target LOOK_AHEAD on is cheaper
    (``planner``, with the regions' toll).
    """
    q = np.array([float(target[0]), float(target[1])])
    # the places along its motion in phi, at its own theta (along the row it passes), and
    # the target LOOK_AHEAD on
    tau = _tau(LOOK_AHEAD, LOOK_BEHIND, LOOK_SAMPLES)
    places = np.empty((len(tau) + 1, 2))
    places[:-1, 0] = q[0] + tau * v[0]
    places[:-1, 1] = q[1]
    places[-1] = q + LOOK_AHEAD * v
    ahead = places[:-1]
    phi = ahead[:, 0]
    pts = planner.metric.points_of(phi.min() - 1.0, phi.max() + 1.0, q[1] - 1.0, q[1] + 1.0)
    # the exits of every place at once, for both sides (``exits_many`` is ``exits`` of each
    # place, however many are asked), and whether each lies inside a region (``inside``)
    ex, within = exits_inside(places, pts, regions)
    if not within[:-1].any():
        return target, 0
    end_ex = ex.pop()
    goals, sides, ends = [], [], []
    for side in (1, -1):
        g = exit_goal(ahead, pts, regions, side, ex)
        if g is None:
            continue
        goals.append(g)
        sides.append(side)
        ends.append(end_ex[0] if len(end_ex) == 1 or side > 0 else end_ex[-1])
    if not goals:
        return target, 0
    # the side that follows the target closer (its goal's direction error): the last side
    # unless the other's is smaller by SIDE_MARGIN; a new choice, where it is
    follow = [direction_error(g, q) for g in goals]
    if len(goals) == 2:
        if last_side in sides:
            keep = sides.index(last_side)
            best = 1 - keep if follow[1 - keep] < follow[keep] - SIDE_MARGIN else keep
            return goals[best], sides[best]
        if abs(follow[0] - follow[1]) >= SIDE_MARGIN:
            best = int(np.argmin(follow))
            return goals[best], sides[best]
    # else (one side, or a new choice for a target along the middle of a row) the cheaper
    # side: the routes from the state to both goals and each goal's way on
    # along its side, in one batch (``route_costs_pairs`` is bit for bit ``route_cost`` of
    # each question)
    s = (float(x[0]), float(x[1]))
    c = planner.route_costs_pairs([(s, g) for g in goals] +
                                  [(g, e) for g, e in zip(goals, ends)]).tolist()
    costs = [a + b for a, b in zip(c[:len(goals)], c[len(goals):])]
    best = int(np.argmin(costs))
    if last_side in sides:
        keep = sides.index(last_side)
        if keeps_old(costs[best], costs[keep]):
            best = keep
    return goals[best], sides[best]


def direction_error(a, b) -> float:
    """
    Return the angle between the twist directions of two ICMs (phi, theta) [rad].

    The great-circle angle on the twist sphere: a twist of speed rho in direction a misses
    one in direction b by 2 rho sin(angle / 2), about rho * angle.
    """
    ca, cb = math.cos(float(a[1])), math.cos(float(b[1]))
    dot = ca * cb * math.cos(float(a[0]) - float(b[0])) + \
        math.sin(float(a[1])) * math.sin(float(b[1]))
    return math.acos(max(-1.0, min(1.0, dot)))


@functools.lru_cache(maxsize=8)
def _tau(ahead: float, behind: float, samples: int) -> np.ndarray:
    """Return the times of the places along the motion: ahead, then behind (read-only)."""
    tau = np.concatenate([np.linspace(0.0, ahead, samples),
                          -np.linspace(0.0, behind, samples)[1:]])
    tau.flags.writeable = False
    return tau


def exit_goal(ahead: np.ndarray, pts: np.ndarray, regions: Regions, side: int,
              ex: Optional[List[List[np.ndarray]]] = None) -> Optional[np.ndarray]:
    """
    Return the goal above (side 1) or below (-1) a passing target, outside every region.

    At the target's phi (``ahead[0]``), at the exit theta furthest out over the places
    ``ahead`` along its motion in phi (forwards and back, at its theta) that lie in a region
    (``regions.exits``), so the goal does not dip between neighbouring regions of a row
    (each dip was a reversal of the ICM); where that place lies in a region of its own,
    the target's own exit. None when no exit is found. ``ex``: the ``exits`` of each of
    ``ahead``, if already known.
    """
    q = ahead[0]
    if ex is None:
        ex = [exits(p, pts, regions) for p in ahead]
    far = None
    for p, e in zip(ahead, ex):
        if len(e) == 1:
            continue
        t = float(e[0][1] if side > 0 else e[-1][1])
        if side > 0 and e[0][1] <= p[1] or side < 0 and e[-1][1] >= p[1]:
            continue
        far = t if far is None else (max(far, t) if side > 0 else min(far, t))
    if far is None:
        return None
    g = np.array([float(q[0]), far])
    if inside(g[:1], g[1:], pts, regions)[0]:
        own = ex[0]                       # ahead[0] is the target itself
        if len(own) == 1:
            return None
        return own[0] if side > 0 else own[-1]
    return g
