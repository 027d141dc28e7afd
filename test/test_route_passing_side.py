"""
The side a passing target's route takes: the one that follows the target closer.

Oracles: the angle between two twist directions in closed form, and the exits of a row of
singular points (the regions' boundary straight above and below the target, computed here
from the ellipse) for a target moving along a row a little above or below its middle.
"""

import math

from cob_mpc_base.config import default_config
from cob_mpc_base.icm.route import passing
from cob_mpc_base.icm.route.planner import RoutePlanner
from cob_mpc_base.icm.route.regions import Regions
import numpy as np
import pytest

CFG = default_config()
REG = Regions.of(CFG.mpc)
ROW = math.pi / 4                     # Care-O-bot 3's singular row
PLANNER = RoutePlanner(CFG, 2.0, 3.0, regions=REG)
SPEED = np.array([0.05, 0.0])         # rad/s in phi: slow along the row (one point's region)


def _exit(theta_pt, side):
    """Return the theta of the region's boundary straight above / below a point of the row."""
    return theta_pt + side * REG.b * REG.radius


def test_direction_error_is_the_angle_between_the_twist_directions():
    assert passing.direction_error((0.3, 0.0), (0.3, 0.25)) == pytest.approx(0.25, abs=1e-12)
    assert passing.direction_error((0.0, 0.0), (math.pi / 2, 0.0)) == pytest.approx(
        math.pi / 2, abs=1e-12)
    # at theta the great circle in phi is shorter than the difference in phi
    want = math.acos(math.cos(0.6) ** 2 * math.cos(1.0) + math.sin(0.6) ** 2)
    assert passing.direction_error((0.0, 0.6), (1.0, 0.6)) == pytest.approx(want, abs=1e-12)
    # the other side of the pole is the same direction
    assert passing.direction_error((0.4, 1.2), (0.4 + math.pi, math.pi - 1.2)) == \
        pytest.approx(0.0, abs=1e-7)


@pytest.mark.parametrize('offset', [0.07, -0.07, 0.1, -0.1])
@pytest.mark.parametrize('state_theta', [0.0, 0.3, 1.3])
def test_a_target_off_the_middle_of_the_row_is_followed_on_its_own_side(offset, state_theta):
    """From above or below the row, the goal is the exit on the target's side, at its phi."""
    # a singular point of the row: the goal straight above/below it
    pts = PLANNER.metric.points_of(0.8, 1.0, ROW - 0.1, ROW + 0.1)
    k = int(np.argmin(np.hypot(pts[:, 0] - 0.9, pts[:, 1] - ROW)))
    phi, row = float(pts[k, 0]), float(pts[k, 1])
    target = np.array([phi, row + offset])
    x = np.array([phi - 0.4, state_theta, 0.0, 0.0])
    side = 1 if offset > 0 else -1
    for last in (0, side):
        goal, got = passing.passing_goal(x, target, SPEED, PLANNER, REG, last)
        assert got == side
        assert goal[0] == pytest.approx(phi, abs=1e-12)
        assert goal[1] == pytest.approx(_exit(row, side), abs=1e-5)


def test_the_last_side_gives_way_to_one_closer_by_the_margin():
    """Kept within the margin, left beyond it (the exits' errors differ by twice the offset)."""
    pts = PLANNER.metric.points_of(0.8, 1.0, ROW - 0.1, ROW + 0.1)
    k = int(np.argmin(np.hypot(pts[:, 0] - 0.9, pts[:, 1] - ROW)))
    phi, row = float(pts[k, 0]), float(pts[k, 1])
    x = np.array([phi, row - 0.5, 0.0, 0.0])
    # a theta offset o makes the two exits' errors differ by 2 o
    near = 0.5 * passing.SIDE_MARGIN
    assert passing.passing_goal(x, np.array([phi, row + 0.9 * near]), SPEED, PLANNER, REG,
                                -1)[1] == -1
    assert passing.passing_goal(x, np.array([phi, row + 1.1 * near]), SPEED, PLANNER, REG,
                                -1)[1] == 1
