"""
The per-cycle scalar paths of the pipeline and the plant against the code they replaced.

``BaseController._clearance`` is ``potentials.clearance`` over the points near phi, and
``Plant.command_lists`` queues what ``Plant.command`` queues for the same setpoint.
"""

import math

from cob_mpc_base.config import default_config
from cob_mpc_base.icm.potentials import clearance
from cob_mpc_base.model.plant import Plant
from cob_mpc_base.pipeline.controller import BaseController
import numpy as np

CFG = default_config()


def test_clearance_is_potentials_clearance():
    bc = BaseController(CFG)
    rng = np.random.default_rng(3)
    m = CFG.mpc
    for phi, theta in zip(rng.uniform(-12.0, 12.0, 2000), rng.uniform(-1.6, 1.6, 2000)):
        phi, theta = float(phi), float(theta)
        pts = bc.icm.points_near(phi, phi)[:, :2]
        want = float(np.sqrt((((phi - pts[:, 0]) / m.a) ** 2
                              + ((theta - pts[:, 1]) / m.b) ** 2).min()))
        assert bc._clearance(phi, theta) == want
        assert bc._clearance(phi, theta) == float(clearance(phi, theta, pts, m.a, m.b))
    assert math.isnan(bc._clearance(0.5, math.nan))


def test_command_lists_queues_what_command_queues():
    g, lim = CFG.geometry, CFG.limits
    a, b = Plant(g, lim), Plant(g, lim)
    rng = np.random.default_rng(4)
    for k in range(200):
        s, sr, dr = rng.normal(0.0, 2.0, (3, g.n))
        if k % 7 == 0:
            s[1] = math.nan
        if k % 11 == 0:
            dr[2] = math.inf                    # refused by both
        assert a.command(s, sr, dr) == b.command_lists(s.tolist(), sr.tolist(), dr.tolist())
        a.advance()
        b.advance()
        assert a.sample() == b.sample()
    qa, qb = list(a._queue), list(b._queue)
    assert len(qa) == len(qb)
    for x, y in zip(qa, qb):
        assert x[0] == y[0] and x[2:] == y[2:]
        assert np.array_equal(x[1], y[1], equal_nan=True)
