"""
The route MPC's per-cycle fast paths give exactly what their readable formulas give.

Oracles: np.interp itself, np.linalg.norm, the readable formulas kept beside the fast paths
(``speed.project``, ``speed.horizon_reference``, ``RouteMpc.window_points``) and the plain
numpy formulas recomputed here (the horizon reference, the singular points near the motion
and their faded radii, the broadcast velocity reference); equality is exact (the fast paths
do the same floating-point operations in the same order).
"""

import math

from cob_mpc_base.config import default_config
from cob_mpc_base.icm.route import follower as rt
from cob_mpc_base.icm.route.follower import RouteMpc
from cob_mpc_base.icm.route.metric import extended_points, path_length
from cob_mpc_base.icm.route.speed import (horizon_reference, interp1, ProfileData, project,
                                          speed_profile)
import numpy as np
import pytest

CFG = default_config()


def _profile(m: RouteMpc, rng, k: int):
    """Return a speed profile of a random polyline with k + 1 points."""
    pts = np.cumsum(rng.normal(scale=0.3, size=(k + 1, 2)), axis=0)
    rho_t = np.vstack([np.arange(50) * 0.02, np.linspace(0.2, 0.8, 50)])
    return speed_profile(m.planner.metric, pts, m.steer_rate, m.speed, m.accel,
                         float(rng.uniform(0, 1)), rho_t=rho_t, contact_acc=m.contact_acc)


@pytest.fixture(scope='module')
def mpc():
    return RouteMpc(CFG)


def test_interp1_is_np_interp():
    rng = np.random.default_rng(1)
    for _ in range(2000):
        n = int(rng.integers(1, 10))
        xp = np.cumsum(rng.random(n) * rng.choice([1e-3, 1.0, 10.0]))
        fp = rng.normal(size=n)
        xs = np.concatenate([rng.uniform(xp[0] - 1, xp[-1] + 1, 4), xp])
        for x in xs.tolist():
            assert interp1(x, xp.tolist(), fp.tolist()) == np.interp(x, xp, fp)
    assert math.isnan(interp1(math.nan, [0.0, 1.0], [0.0, 1.0]))


@pytest.mark.parametrize('k', [1, 3, 20])
def test_scalar_projection_is_the_vectorised_one(mpc, k):
    rng = np.random.default_rng(k)
    for _ in range(20):
        p = _profile(mpc, rng, k)
        pd = ProfileData(p)
        for _ in range(10):
            x = np.r_[p.pts[rng.integers(len(p.pts))] + rng.normal(scale=0.2, size=2), 0, 0]
            lo = int(rng.integers(0, len(p.s) - 1))
            assert pd.project(lo, float(x[0]), float(x[1])) == project(p, lo, x)


@pytest.mark.parametrize('scalar', [10 ** 6, -1])
def test_route_mpc_projects_with_either_path(mpc, monkeypatch, scalar):
    """``_project`` gives ``project``'s answer, from the last projection on, both ways."""
    monkeypatch.setattr(rt, 'SCALAR_SEGMENTS', scalar)
    rng = np.random.default_rng(7)
    for _ in range(20):
        mpc.profile = p = _profile(mpc, rng, 6)
        for _ in range(10):
            x = np.r_[p.pts[rng.integers(len(p.pts))] + rng.normal(scale=0.2, size=2), 0, 0]
            s0 = float(rng.uniform(0, p.s[-1]))
            mpc._s0 = s0
            lo = int(np.searchsorted(p.s, s0 - 0.1, side='left'))
            want = project(p, lo, x)
            assert mpc._project(x) == want[1] and mpc._s0 == want[0]


@pytest.mark.parametrize('k', [1, 4, 30])
def test_reference_is_np_interp_of_the_profile(mpc, k):
    rng = np.random.default_rng(10 + k)
    for _ in range(20):
        mpc.profile = p = _profile(mpc, rng, k)
        for s0 in [0.0, float(p.s[-1])] + rng.uniform(0, p.s[-1], 8).tolist():
            mpc._s0 = s0
            mpc._reference()
            tk = float(np.interp(s0, p.s, p.t)) + mpc.kdt
            sk = np.interp(tk, p.t, p.s)
            pref = np.column_stack([np.interp(sk, p.s, p.pts[:, 0]),
                                    np.interp(sk, p.s, p.pts[:, 1])])
            j = np.clip(np.searchsorted(p.s, sk, side='right') - 1, 0, len(p.s) - 1)
            vref = np.interp(sk, p.s, p.v)[:, None] * p.tangent[j]
            assert np.array_equal(mpc._ref.pos, pref)
            assert np.array_equal(mpc._ref.vel, vref)
            ref = horizon_reference(p, s0, mpc.kdt)
            assert np.array_equal(ref[0], pref) and np.array_equal(ref[1], vref)


def test_potential_points_cache_is_the_computation(mpc):
    rng = np.random.default_rng(3)
    m = mpc.settings
    x = np.array([0.2, 0.1, 0.0, 0.0])
    target = np.array([1.0, -0.3])
    for i in range(400):
        x[:2] += rng.normal(scale=0.05, size=2)
        if i % 37 == 0:
            target = target + rng.normal(scale=0.5, size=2)
        pts, r0 = mpc.potential_points(x, target)
        w = 1.2 + m.a * m.r0
        lo, hi = min(x[0], target[0]) - w, max(x[0], target[0]) + w
        tl = min(x[1], target[1]) - 1.2 - m.b * m.r0
        th = max(x[1], target[1]) + 1.2 + m.b * m.r0
        ref = extended_points(CFG.geometry, math.floor(lo), math.ceil(hi), math.floor(tl),
                              math.ceil(th))[:, :2]
        ref = ref[(ref[:, 0] > lo) & (ref[:, 0] < hi) & (ref[:, 1] > tl) & (ref[:, 1] < th)]
        rt_ = np.sqrt(((target[0] - ref[:, 0]) / m.a) ** 2
                      + ((target[1] - ref[:, 1]) / m.b) ** 2)
        ref_r0 = np.minimum(m.r0, rt_ / (1.0 + m.fade))
        keep = ref_r0 > 1e-9
        assert np.array_equal(pts, ref[keep]) and np.array_equal(r0, ref_r0[keep])
        plain = mpc.window_points(x, target)
        assert np.array_equal(pts, plain[0]) and np.array_equal(r0, plain[1])


def test_velocity_reference_is_the_broadcast_route_velocity(mpc):
    rng = np.random.default_rng(4)
    mpc.profile = _profile(mpc, rng, 5)
    mpc._s0 = 0.1
    mpc._reference()
    vref = mpc._ref.vel
    for shape in [(mpc.n, 2), (1, mpc.n, 2), (5, mpc.n, 2), (2, mpc.n, 2), (12, mpc.n, 2),
                  (3, 2, mpc.n, 2)]:
        v, jac = mpc.velocity_reference(np.zeros(shape), None)
        assert v.shape == shape and jac.shape == shape + (2,)
        assert np.array_equal(v, np.broadcast_to(vref, shape)) and not jac.any()
        assert not v.flags.writeable


def test_length_is_the_sum_of_norms():
    rng = np.random.default_rng(5)
    for _ in range(500):
        pts = rng.normal(size=(int(rng.integers(2, 30)), 2)) * rng.choice([1e-6, 1.0, 100.0])
        assert path_length(pts) == float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
