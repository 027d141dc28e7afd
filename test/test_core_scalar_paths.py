"""
The per-cycle scalar paths of the pipeline and the plant against the code they replaced.

``BaseController._clearance`` is ``potentials.clearance`` over the points near phi;
``Desaturation.evaluate_scale`` gives the setpoints of ``evaluate_scales`` and accepts a
scale exactly when its overload is within the limits; ``Plant.command_lists`` queues what
``Plant.command`` queues for the same setpoint.
"""

import math

from cob_mpc_base.config import default_config
from cob_mpc_base.icm.potentials import clearance
from cob_mpc_base.model import kinematics as kin
from cob_mpc_base.model.plant import Plant
from cob_mpc_base.pipeline.controller import BaseController
from cob_mpc_base.pipeline.desaturation import Desaturation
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


def test_scalar_scale_is_the_vectorised_one():
    desat = Desaturation(CFG)
    rng = np.random.default_rng(9)
    accepted = rejected = 0
    for _ in range(1500):
        x0 = rng.uniform([-4.0, -1.5, -1.0, -1.0], [4.0, 1.5, 1.0, 1.0])
        x1 = x0 + rng.normal(0.0, rng.choice([0.003, 0.03, 0.3]), 4)
        rho0 = float(rng.normal(0.0, 0.5))
        r1 = rho0 + float(rng.normal(0.0, 0.02))
        last = kin.inverse(CFG.geometry, *x0[:2], rho0, *x0[2:])    # the setpoints at x0
        s = float(rng.uniform(0.0, 1.0))
        over, beta, srs, drs = desat.evaluate_scales(np.array([s]), x0, rho0, last, x1, r1)
        fast = desat.evaluate_scale(s, x0, rho0, last, x1, r1)
        if abs(over[0] - 1.0) < 1e-9:
            continue                              # on a limit: rounding may go either way
        assert (fast is not None) == (over[0] <= 1.0)
        if fast is None:
            rejected += 1
            continue
        accepted += 1
        np.testing.assert_allclose(fast.steer, beta[0], rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(fast.steer_rate, srs[0], rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(fast.drive_rate, drs[0], rtol=0.0, atol=1e-12)
    assert accepted > 50 and rejected > 50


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


def _command_streams(rng):
    """Yield command sequences: held with jitter, sweeps, steps, stops, pure rotations."""
    for _ in range(40):
        n = int(rng.integers(20, 120))
        base = rng.normal(0.0, 0.4, 3)
        sweep = rng.normal(0.0, 0.02, 3) * rng.choice([0.0, 1.0])
        noise = rng.choice([0.0, 1e-3, 0.01, 0.05])
        k = np.arange(n)[:, None]
        cmds = base + sweep * k + rng.normal(0.0, noise, (n, 3))
        steps = rng.random(n) < 0.05
        cmds[steps] += rng.normal(0.0, 0.5, (int(steps.sum()), 3))
        cmds[rng.random(n) < 0.03] = 0.0                  # stops
        rot = rng.random(n) < 0.03
        cmds[rot, :2] = 0.0                               # pure rotations
        repeat = np.repeat(np.arange(n), rng.integers(1, 4, n))[:n]
        yield [tuple(c) for c in cmds[repeat].tolist()]


def test_conditioner_call_is_its_reference():
    from cob_mpc_base.pipeline.conditioning import CommandConditioner
    d = CFG.geometry.d_max
    fast, slow = CommandConditioner(d, CFG.rho_epsilon), CommandConditioner(d, CFG.rho_epsilon)
    rng = np.random.default_rng(11)
    changed = held = 0
    for stream in _command_streams(rng):
        for twist in stream:
            a, b = fast(twist), slow.reference(twist)
            assert a == b and all(type(v) is float for v in a)
            assert (fast.held, fast.source, fast.prev, fast.prev2) == \
                (slow.held, slow.source, slow.prev, slow.prev2)
            assert list(fast.jitter) == list(slow.jitter)
            assert list(fast.recent) == list(slow.recent)
            changed += a != tuple(twist)
            held += fast.held is not None
    assert changed > 100 and held > 1000
    # bad input: NaN and infinite commands pass as they are and forget the held direction
    for bad in [(math.nan, 0.0, 0.0), (math.inf, 1.0, 0.0)]:
        a, b = fast(bad), slow.reference(bad)
        assert str(a) == str(b) and fast.held is None and slow.held is None


def test_protect_fast_path_is_the_faded_radii():
    from cob_mpc_base.icm.mpc.controller import Mpc
    from cob_mpc_base.icm.potentials import faded_radii
    mpc = Mpc(CFG)
    m = mpc.settings
    rng = np.random.default_rng(5)
    far = near = 0
    pts = None
    for i in range(3000):
        if pts is None or i % 7 == 0:              # the same point array for a while
            pts = rng.uniform([-4.0, -1.6], [4.0, 1.6], (int(rng.integers(1, 9)), 2))
            r0 = np.full(len(pts), m.r0)
        x = rng.uniform(-4.0, 4.0, 4)
        target = x[:2] + rng.normal(0.0, rng.choice([0.05, 0.5, 2.0]), 2)
        if i % 3 == 0:                             # the target close to a point
            target = pts[i % len(pts)] + rng.normal(0.0, rng.choice([0.02, 0.2, 0.7]), 2)
        mpc.hold.update(100.0 + i, 0.0)            # a target that keeps moving: not held
        mpc.hold.update(200.0 + i, 0.0)
        assert not mpc.hold.held
        ia, ib = 1.0 / m.a, 1.0 / m.b                # the readable formula of ``protect``
        rt = np.hypot((target[0] - pts[:, 0]) * ia, (target[1] - pts[:, 1]) * ib)
        rx = np.hypot((x[0] - pts[:, 0]) * ia, (x[1] - pts[:, 1]) * ib)
        want = faded_radii(m.r0, rt, m.fade, rx)
        before_pts, _, before = mpc._protected_of
        got = mpc.protect(x, target, pts, r0)
        assert got.dtype == want.dtype and got.shape == want.shape
        assert np.array_equal(got, want)
        # the same object comes back exactly when the answer is the last one's
        same = before is not None and len(before) == len(want) and np.array_equal(before, want)
        assert (got is before) == bool(same and before_pts is pts)
        if mpc._beyond_every_fade(x, target, pts):
            far += 1
            assert (rt / (1.0 + m.fade) >= m.r0).all()
        else:
            near += 1
    assert far > 300 and near > 300
    # a non-finite state never takes the fast path
    assert not mpc._beyond_every_fade(np.array([math.nan, 0.0, 0.0, 0.0]),
                                      np.array([50.0, 0.0]), pts)


def _near_singular_streams(rng):
    """Yield noisy commands held near a wheel's singular direction, and clean ones there."""
    g = CFG.geometry
    for i in range(g.n):
        x, y = g.axes[i] / g.d_max
        null = np.array([y, -x, 1.0]) / math.sqrt(x * x + y * y + 1.0)
        for noise in (0.0, 0.01, 0.03):
            off = rng.normal(0.0, 0.08, 3)
            base = (null + off) * rng.uniform(0.1, 0.4) * rng.choice([-1.0, 1.0])
            n = 150
            cmds = base + rng.normal(0.0, noise, (n, 3))
            cmds[:, 2] /= g.d_max
            yield [tuple(c) for c in cmds.tolist()]


def test_conditioner_with_the_geometry_call_is_its_reference():
    """With the wheels known (the band widens, a held direction moves off a point): same."""
    from cob_mpc_base.pipeline.conditioning import CommandConditioner
    g = CFG.geometry
    fast = CommandConditioner(g.d_max, CFG.rho_epsilon, g.axes)
    slow = CommandConditioner(g.d_max, CFG.rho_epsilon, g.axes)
    rng = np.random.default_rng(12)
    moved = 0
    streams = list(_command_streams(rng)) + list(_near_singular_streams(rng))
    for j, stream in enumerate(streams):
        for twist in stream:
            toward = None
            if j % 3:                             # the ICM's direction, as the pipeline gives it
                t = rng.normal(0.0, 1.0, 3)
                toward = tuple(float(v) for v in t / np.linalg.norm(t))
            a, b = fast(twist, toward), slow.reference(twist, toward)
            assert a == b and all(type(v) is float for v in a)
            assert (fast.held, fast.source, fast.trend) == (slow.held, slow.source, slow.trend)
            assert list(fast.jitter) == list(slow.jitter)
            if fast.held is not None and fast.keep_away(fast.held, 0.1) is not fast.held:
                moved += 1
    assert moved > 100


def test_when_nothing_keeps_the_limits_each_joint_is_clamped_to_them():
    # the last setpoints drive at full speed the other way from the ICM the state is at
    # (as after a fault): no time scale and no blend of the step can reach them within one
    # period's acceleration, so the last resort clamps each joint to what it may do now
    g, lim, dt = CFG.geometry, CFG.limits, CFG.period
    desat = Desaturation(CFG)
    last = kin.WheelCommand(np.full(g.n, 0.3), np.full(g.n, 1.0),
                            np.full(g.n, -0.9 * lim.drive_rate))
    x0 = np.array([0.0, 0.0, 0.0, 0.0])
    x1 = np.array([0.05, 0.0, 0.0, 0.0])
    s, cmd = desat.desaturate(x0, 0.4, last, x1, 0.4, None, None)
    assert desat.guarded
    d_s, d_d = cmd.steer_rate - last.steer_rate, cmd.drive_rate - last.drive_rate
    assert np.abs(d_s).max() <= lim.steer_acc * dt * (1 + 1e-9)
    assert np.abs(d_d).max() <= lim.drive_acc * dt * (1 + 1e-9)
    assert np.abs(cmd.steer_rate).max() <= lim.steer_rate
    assert np.abs(cmd.drive_rate).max() <= lim.drive_rate
    # the angles move as the rates say (a position servo interpolating them follows that)
    np.testing.assert_allclose(cmd.steer, last.steer + dt * cmd.steer_rate, atol=1e-12)
    assert np.all(np.isfinite(cmd.steer))
