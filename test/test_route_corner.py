"""
The route follower passes a sharp corner of its route once: no reference flipping there.

Oracles: a constructed route with a turn of more than a right angle, where the state's
place on the route (its arc length) must never go back behind a corner it came within
``CORNER_PASS`` of, and the reference's first velocity must point along the segment after
the corner (positive dot product with it) while the ICM moves along that segment; away from
corners the projection is still ``speed.project``'s. In closed loop, a held noisy command
whose route once ran into such a corner (the ICM stuck short of it, the reference flipping
every cycle): the ICM's rates reverse at most a few times in the last 2 s, and it comes to
rest (its speed only falls over the last 0.5 s, to below 0.06 rad/s).
"""

import math

from cob_mpc_base.config import default_config
from cob_mpc_base.evaluation import commands as cm
from cob_mpc_base.evaluation.metrics import reversals
from cob_mpc_base.icm.route import follower
from cob_mpc_base.icm.route.follower import RouteMpc
from cob_mpc_base.icm.route.metric import path_length
from cob_mpc_base.icm.route.planner import Route
from cob_mpc_base.icm.route.speed import project, speed_profile
from cob_mpc_base.sim.closed_loop import simulate
import numpy as np

CFG = default_config()
# a left turn of about 117 degrees at (1, 0): at the corner, the segment after it points back
PTS = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 1.0]])
CORNER_S = 1.0


def _follow(m: RouteMpc, pts: np.ndarray) -> None:
    """Give the controller the route pts, from its start (as a plan does)."""
    m.route = Route(points=pts, cost=0.0, steer=0.0, length=path_length(pts),
                    straight_cost=0.0)
    m.profile = speed_profile(m.planner.metric, pts, m.steer_rate, m.speed, m.accel, 0.5)
    d = pts[1:] - pts[:-1]
    m._way_s = np.concatenate([[0.0], np.cumsum(np.hypot(d[:, 0], d[:, 1]))])
    m._s0 = 0.0
    m._passed = 0.0


def test_a_corner_passed_stays_passed():
    m = RouteMpc(CFG)
    _follow(m, PTS)
    u = (PTS[2] - PTS[1]) / np.linalg.norm(PTS[2] - PTS[1])
    # on the first segment, short of the corner: projected as before
    x = np.array([0.9, -0.02, 0.3, 0.0, 0.0])
    m._project(x)
    assert abs(m._s0 - 0.9) < 1e-9
    # just short of the corner and outside it, then moving along the segment after it
    # (its projection on the first segment alone would go back: the turn is > 90 degrees)
    p = np.array([1.0 - 0.012, -0.015])
    s_last = -math.inf
    for k in range(12):
        x = np.r_[p + 0.004 * k * u, 0.3 * u, 0.0]
        m._project(x)
        assert m._s0 >= CORNER_S - 1e-9, (k, m._s0)
        assert m._s0 >= s_last
        s_last = m._s0
        m._reference()
        assert float(m._ref.vel[0] @ u) > 0.0, (k, m._ref.vel[0])
    # the old projection (nearest point alone) goes back behind the corner here
    assert project(m.profile, 0, np.r_[p + 0.02 * u, 0.0])[0] < CORNER_S - 0.005


def test_projection_away_from_corners_is_unchanged():
    m = RouteMpc(CFG)
    _follow(m, PTS)
    rng = np.random.default_rng(3)
    for _ in range(50):
        x = np.r_[rng.uniform(-0.2, 1.2), rng.uniform(-0.3, 1.1), 0.0, 0.0, 0.0]
        if min(np.hypot(*(x[:2] - c)) for c in PTS[1:-1]) < 2 * follower.CORNER_PASS:
            continue
        m._s0, m._passed = 0.0, 0.0
        want = project(m.profile, 0, x)
        assert m._project(x) == want[1] and m._s0 == want[0]


def test_held_noisy_command_does_not_wobble_at_a_corner():
    run = cm.make_kind('noisy', 0, CFG)
    events, _, _ = run.sim_inputs()
    log = simulate(CFG, events, duration=run.duration, controller='mpc_route')
    tail = log.icm[-int(round(2.0 / CFG.period)):]
    assert np.isfinite(log.icm).all()
    assert reversals(tail[:, 2]) + reversals(tail[:, 3]) <= 4
    # it comes to rest: over the last 0.5 s its speed only falls (a wobble would make it rise
    # again), to below 0.06 rad/s (it may still finish a slow approach near a singular point)
    speed = np.hypot(tail[-25:, 2], tail[-25:, 3])
    assert np.diff(speed).max() < 1e-3, np.diff(speed).max()
    assert speed[-1] < 0.06, speed[-1]
