"""
The route's window and grid look-ups give exactly what their readable formulas give.

Oracles: ``metric.extended_points_formula`` (the singular points of a window, copy by copy)
beside ``extended_points``; equality is exact (the same sums, in the same order), over
windows anywhere in the extended coordinates (a command that keeps turning takes the ICM's
phi far from 0).
"""

import dataclasses
import math

from cob_mpc_base.config import default_config
from cob_mpc_base.icm.route.metric import extended_points, extended_points_formula
import numpy as np

CFG = default_config()


def _windows(rng, count: int):
    """Yield random windows (phi_lo, phi_hi, theta_lo, theta_hi), a third in whole radians."""
    for i in range(count):
        a = float(rng.uniform(-80.0, 80.0))
        b = a + float(rng.uniform(0.0, 8.0))
        c = float(rng.uniform(-20.0, 20.0))
        d = c + float(rng.uniform(0.0, 6.0))
        if i % 3 == 0:
            a, b, c, d = math.floor(a), math.ceil(b), math.floor(c), math.ceil(d)
        yield a, b, c, d


def test_extended_points_is_the_formula():
    rng = np.random.default_rng(3)
    for win in _windows(rng, 1500):
        fast = extended_points(CFG.geometry, *win)
        ref = extended_points_formula(CFG.geometry, *win)
        assert fast.shape == ref.shape and fast.dtype == ref.dtype
        assert np.array_equal(fast, ref), win
        assert np.array_equal(np.signbit(fast), np.signbit(ref)), win


def test_extended_points_default_theta_and_a_one_point_window():
    assert np.array_equal(extended_points(CFG.geometry, -4.0, 10.0),
                          extended_points_formula(CFG.geometry, -4.0, 10.0))
    # a window round one point: that point, its 2 pi neighbours within pi, nothing more
    p = extended_points_formula(CFG.geometry, 0.0, 0.0, 0.0, 0.0)
    assert np.array_equal(extended_points(CFG.geometry, 0.0, 0.0, 0.0, 0.0), p)
    assert len(p) and (np.abs(p[:, 0]) <= math.pi).all() and \
        (np.abs(p[:, 1]) <= math.pi / 2).all()


def test_extended_points_of_another_geometry():
    # the points kept per geometry: a second base gets its own, and the first keeps its
    geom = CFG.geometry
    axes = geom.axes * np.array([1.3, 0.8])
    other = dataclasses.replace(geom, axes=axes, d_max=float(np.hypot(*axes.T).max()))
    for g in (geom, other, geom):
        assert np.array_equal(extended_points(g, -2.0, 3.0, -1.0, 1.0),
                              extended_points_formula(g, -2.0, 3.0, -1.0, 1.0))
    assert not np.array_equal(extended_points(geom, -2.0, 3.0, -1.0, 1.0),
                              extended_points(other, -2.0, 3.0, -1.0, 1.0))
