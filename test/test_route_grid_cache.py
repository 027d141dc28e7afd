"""The route grid's cell cache is bounded: a long run that winds round does not grow it."""

import math

from cob_mpc_base.config import default_config
from cob_mpc_base.icm.route.grid import CELL_CACHE, grid_for
import numpy as np


def test_cell_cache_stays_bounded_and_answers_stay_right():
    g = default_config().geometry
    grid = grid_for(g, 1.0)
    first = grid.around((0.1, 0.2))
    # an ICM winding round the extended space many times visits ever new phi cells
    for j in range(CELL_CACHE + 500):
        grid.around((0.5 * grid.h + j * grid.h, 0.2))
    assert grid.cells_cached() <= CELL_CACHE
    # an evicted cell is built again, the same as before
    again = grid.around((0.1, 0.2))
    assert np.array_equal(again.nodes, first.nodes)
    assert np.array_equal(again.pos, first.pos)
    # the positions lie round q, in q's own representation (phi not folded)
    far = grid.around((0.1 + 40 * math.pi, 0.2))
    assert far.pos[:, 0].min() <= 0.1 + 40 * math.pi <= far.pos[:, 0].max()
    assert np.array_equal(far.nodes, first.nodes)
