"""
Control that holds on moving and noisy commands, closed loop through ``sim.simulate``.

The reference sweep: the direction of travel phi swept from 0 to 2 pi at theta = 0.79 (through
the row of singular points at pi/4), 0.3 m/s, +-0.01 rad of uniform jitter on phi and theta at
50 Hz, 8 s, then 1 s of zero twist. Oracles are closed forms: the steering budget, the
potential field's clearance in the same run, the period, the current phi.
"""

import math
import random

from cob_mpc_base.config import default_config
from cob_mpc_base.evaluation import metrics
from cob_mpc_base.model.twist_space import from_sph
from cob_mpc_base.sim.closed_loop import simulate
import numpy as np
import pytest

CFG = default_config()
RATE = 50.0
NOISE = 0.01


def sweep_events(theta=0.79, rho=0.3, secs=8.0, seed=1_000_003):
    """Return the events of the reference sweep and its duration."""
    rng = random.Random(seed)
    n = int(round(secs * RATE))
    events = []
    for k in range(n):
        phi = 2.0 * math.pi * k / (n - 1)
        tw = from_sph(rho, phi + rng.uniform(-NOISE, NOISE),
                      theta + rng.uniform(-NOISE, NOISE), CFG.geometry.d_max)
        events.append((k / RATE, tuple(float(v) for v in tw)))
    events += [((n + k) / RATE, (0.0, 0.0, 0.0)) for k in range(int(RATE))]
    return events, (n + RATE) / RATE


_RUNS = {}


def sweep_run(name):
    """Return the log of the reference sweep for controller ``name`` (run once)."""
    if name not in _RUNS:
        events, duration = sweep_events()
        _RUNS[name] = simulate(CFG, events, duration, controller=name)
    return _RUNS[name]


@pytest.mark.parametrize('name', ['mpc', 'mpc_route'])
def test_sweep_keeps_the_steering_budget(name):
    log = sweep_run(name)
    budget = CFG.mpc.steer_rate_budget
    assert np.isfinite(log.steer_rate).all()
    assert np.abs(log.steer_rate).max() <= 1.1 * budget
    assert metrics.limit_violations(log) == 0


def test_sweep_keeps_the_protection_of_the_points_it_passes():
    """The command only passes through the row: the route keeps 0.9 x PF's clearance."""
    pf = metrics.min_clearance(sweep_run('pf'))
    assert metrics.min_clearance(sweep_run('mpc_route')) >= 0.9 * pf
    assert metrics.min_clearance(sweep_run('mpc')) >= 0.5 * pf


def held_events(phi, theta, secs, noise, rho=0.3, seed=5):
    """Return one target held for secs with +-noise rad of uniform jitter on phi and theta."""
    rng = random.Random(seed)
    n = int(round(secs * RATE))
    return [(k / RATE, tuple(float(v) for v in from_sph(
        rho, phi + rng.uniform(-noise, noise), theta + rng.uniform(-noise, noise),
        CFG.geometry.d_max))) for k in range(n)]


@pytest.mark.parametrize('name', ['pf', 'mpc', 'mpc_route'])
def test_noisy_held_target_reverses_no_more_than_the_clean_one(name):
    """Jitter of +-0.01 rad on a held target adds no reversal of the ICM rates."""
    counts = []
    for noise in (0.0, NOISE):
        log = simulate(CFG, held_events(0.3, 0.4, 3.0, noise), 3.5, controller=name)
        counts.append(metrics.reversals(log.icm[:, 2]) + metrics.reversals(log.icm[:, 3]))
    assert counts[1] <= counts[0], counts


def test_a_clean_step_reaches_the_target_within_one_period():
    """The target of every period is the command's direction from the period it arrives."""
    d = CFG.geometry.d_max
    steps = [(0.3, 0.2), (1.4, 0.6), (-2.0, -0.3), (2.9, 1.2), (2.95, 1.18)]
    events, t = [], 0.0
    for phi, theta in steps:
        tw = tuple(float(v) for v in from_sph(0.3, phi, theta, d))
        events += [(t + k / RATE, tw) for k in range(int(1.5 * RATE))]
        t += 1.5
    log = simulate(CFG, events, t, controller='mpc')
    for i, (phi, theta) in enumerate(steps):
        k0 = int(round(i * 1.5 * RATE))
        u = np.array(from_sph(1.0, phi, theta, d)) * [1.0, 1.0, d]
        lag = None
        for k in range(k0, k0 + 10):
            got = np.array(from_sph(log.target[k, 2], log.target[k, 0], log.target[k, 1], d))
            if np.abs(got * [1.0, 1.0, d] / 0.3 - u).max() < 1e-9:
                lag = k - k0
                break
        assert lag is not None and lag <= 1, (i, lag)


def rotation_after_translation(vx_zero):
    """Return (log, k) of a translation at phi = 0.5, then a pure rotation from period k."""
    tw = tuple(float(v) for v in from_sph(0.3, 0.5, 0.0, CFG.geometry.d_max))
    k = int(2.0 * RATE)
    events = [(i / RATE, tw) for i in range(k)]
    events += [(i / RATE, (vx_zero, 0.0, 0.6)) for i in range(k, k + int(1.5 * RATE))]
    return simulate(CFG, events, 3.5, controller='mpc'), k


@pytest.mark.parametrize('vx_zero', [0.0, -0.0])
def test_pure_rotation_keeps_the_current_phi(vx_zero):
    """A command with no translation leaves phi where it is (every phi is the same twist)."""
    log, k = rotation_after_translation(vx_zero)
    phi_before = log.icm[k - 1, 0]
    assert abs(phi_before - 0.5) < 1e-3
    # the target: the current phi (or the same point of the pole in the flipped form)
    assert abs(math.remainder(log.target[k, 0] - phi_before, math.pi)) < 1e-12
    # the ICM may swerve round the singular points on its way up, and comes back
    end = k + int(1.5 * RATE) - 1
    assert abs(math.remainder(log.icm[end, 0] - phi_before, math.pi)) < 0.01


def test_conditioner_closed_forms():
    """Steps pass at once, a steady ramp without lag, jitter within the band is held."""
    from cob_mpc_base.pipeline.conditioning import CommandConditioner
    d = CFG.geometry.d_max
    cond = CommandConditioner(d, CFG.rho_epsilon)

    def tw(phi, theta, rho=0.3):
        return tuple(float(v) for v in from_sph(rho, phi, theta, d))

    for k in range(20):                                   # a clean hold, then a clean step
        assert cond(tw(0.3, 0.2)) == tw(0.3, 0.2)
    assert cond(tw(0.31, 0.2)) == tw(0.31, 0.2)          # 0.01 rad: above the clean band
    rng = random.Random(2)
    first = tw(1.0 + rng.uniform(-NOISE, NOISE), 0.5 + rng.uniform(-NOISE, NOISE))
    cond(first)
    outs = []
    for k in range(200):                                  # jitter: the direction is held
        c = tw(1.0 + rng.uniform(-NOISE, NOISE), 0.5 + rng.uniform(-NOISE, NOISE),
               0.3 + 0.001 * k)
        out = np.array(cond(c))
        assert abs(np.linalg.norm(out * [1, 1, d]) - np.linalg.norm(np.array(c) * [1, 1, d])
                   ) < 1e-12                              # the speed passes
        outs.append(out / np.linalg.norm(out * [1, 1, d]))
    outs = np.array(outs[30:])
    assert np.abs(outs - outs[0]).max() < 1e-12
    ramp = [tw(2.0 + 0.02 * k, 0.1) for k in range(40)]   # a steady ramp: no lag
    for k, c in enumerate(ramp):
        out = cond(c)
        if k >= 15:
            assert np.abs(np.array(out) - c).max() < 1e-9, k
    assert cond((0.0, 0.0, 0.0)) == (0.0, 0.0, 0.0)
    assert cond(tw(-1.0, 0.0)) == tw(-1.0, 0.0)          # after a stop: at once


def test_faded_radii_of_a_moving_target_keep_the_state_inside():
    """Held: min(r0, r_t / (1 + f)); moving: min(r0, max(r_t / (1 + f), (1 + f) r_x))."""
    from cob_mpc_base.icm.potentials import faded_radii
    r_t = np.array([0.0, 0.3, 0.3, 2.0, 0.05])
    r_x = np.array([0.5, 0.1, 2.0, 0.2, 0.0])
    np.testing.assert_allclose(faded_radii(1.0, r_t, 0.25), [0.0, 0.24, 0.24, 1.0, 0.04],
                               rtol=0, atol=1e-15)
    moving = faded_radii(1.0, r_t, 0.25, r_x)
    np.testing.assert_allclose(moving, [0.625, 0.24, 1.0, 1.0, 0.04], rtol=0, atol=1e-15)
    inside = r_x < 1.0 / 1.25
    assert np.all(moving[inside] >= np.minimum(1.0, 1.25 * r_x[inside]))


def test_target_hold_closed_form():
    """Held before any update, moving after a jump, held again after HOLD_PERIODS still."""
    from cob_mpc_base.icm.hold import HOLD_MOVE, HOLD_PERIODS, TargetHold
    h = TargetHold()
    assert h.held
    assert not h.update(0.0, 0.0)
    for k in range(HOLD_PERIODS - 1):
        assert not h.update(0.3 * HOLD_MOVE, -0.3 * HOLD_MOVE)
    assert h.update(0.0, 0.5 * HOLD_MOVE)
    assert not h.update(1.1 * HOLD_MOVE, 0.0)            # moved: a new place
    for k in range(3 * HOLD_PERIODS):                     # a sweep is never held
        assert not h.update(0.02 * k * HOLD_MOVE * 30, 0.0)


def test_keep_away_closed_form():
    """Near a singular direction: moved by at most allow, to SENS_REF, on the ICM's side."""
    from cob_mpc_base.pipeline import conditioning as cn
    g = CFG.geometry
    cond = cn.CommandConditioner(g.d_max, CFG.rho_epsilon, g.axes)
    x, y = g.axes[0] / g.d_max
    s = np.array([y, -x, 1.0]) / math.sqrt(x * x + y * y + 1.0)
    e1 = np.cross(s, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(s, e1)

    def speed(u):
        return math.hypot(u[0] - u[2] * y, u[1] + u[2] * x)

    def on(alpha, a, b, sign=1.0):
        t = a * e1 + b * e2
        return tuple(float(v) for v in sign * (math.cos(alpha) * s
                                               + math.sin(alpha) * t / np.linalg.norm(t)))

    reached = kept = 0
    for sign in (1.0, -1.0):                          # the point and its antipode
        toward = on(0.3, 0.0, 1.0, sign)              # the ICM: on the e2 side
        for alpha in (0.0005, 0.01, 0.05, 0.1):
            for a, b in ((1.0, 0.0), (0.0, 1.0), (0.3, -1.0)):
                u = on(alpha, a, b, sign)
                assert cond.keep_away(u, 0.0, toward) is u    # a clean command: as it is
                for allow in (0.005, 0.05, 0.2, 0.6):
                    k = cond.keep_away(u, allow, toward)
                    assert abs(np.linalg.norm(k) - 1.0) < 1e-12
                    moved = math.acos(min(1.0, float(np.dot(k, u))))
                    assert moved <= allow + 1e-12
                    assert speed(k) >= speed(u) - 1e-12      # never nearer the point
                    if k is u:                        # only on the other side, too far across
                        assert b < 0.0
                        continue
                    if moved < allow - 1e-9:          # stopped short: the wheel is at SENS_REF
                        assert abs(speed(k) - cn.SENS_REF) < 1e-9
                        reached += 1
                    assert float(np.dot(k, e2) * sign) > float(np.dot(u, e2) * sign)
                    kept += 1
    assert reached > 5 and kept > 40
    # no jump when the command crosses the point: the side is the ICM's, not the command's
    toward = on(0.3, 0.0, 1.0)
    a = cond.keep_away(on(1e-7, 0.0, 1.0), 0.05, toward)
    b = cond.keep_away(on(1e-7, 0.0, -1.0), 0.05, toward)
    assert np.abs(np.subtract(a, b)).max() < 1e-6
    far = tuple(float(v) for v in from_sph(1.0, 0.3, 0.0, g.d_max) * np.array([1, 1, g.d_max]))
    assert cond.keep_away(far, 0.2, toward) is far   # far from every point: unchanged
    assert cond.widening(far) == 1.0
    assert cond.widening(on(0.01, 1.0, 0.0)) == cn.SENS_MAX


def test_a_clean_step_near_a_singular_point_gets_no_lag():
    """Clean steps to targets 0.02-0.05 rad from singular points: the target in <= 1 period."""
    from cob_mpc_base.model.twist_space import singular_points
    d = CFG.geometry.d_max
    pts = singular_points(CFG.geometry)
    steps = [(pts[0, 0] + 0.03, pts[0, 1] - 0.02), (pts[5, 0] - 0.02, pts[5, 1] + 0.01),
             (pts[2, 0] + 0.05, pts[2, 1])]
    events, t = [], 0.0
    for phi, theta in steps:
        tw = tuple(float(v) for v in from_sph(0.3, phi, theta, d))
        events += [(t + k / RATE, tw) for k in range(int(1.5 * RATE))]
        t += 1.5
    log = simulate(CFG, events, t, controller='mpc_route')
    for i, (phi, theta) in enumerate(steps):
        k0 = int(round(i * 1.5 * RATE))
        u = np.array(from_sph(1.0, phi, theta, d)) * [1.0, 1.0, d]
        lags = [k - k0 for k in range(k0, k0 + int(1.5 * RATE)) if np.abs(np.array(from_sph(
            log.target[k, 2], log.target[k, 0], log.target[k, 1], d)) * [1.0, 1.0, d] / 0.3
            - u).max() < 1e-9]
        assert lags and lags[0] <= 1, (i, lags[:1])
        assert len(lags) == int(1.5 * RATE) - lags[0]     # and kept: never moved off the point
