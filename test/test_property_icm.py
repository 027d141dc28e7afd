"""
Property: random command sequences through the core; the wheels agree with one ICM always.

Every cycle of every sequence, for every ICM controller: the rigid-body fit of the commanded
wheel velocities has a residual of at most 1e-9 m/s (the steer range is not reached with
the default joint limits, so nothing is saturated there), and that fitted twist is the one
the controller reports, (rho, phi, theta) on the twist sphere. The one exception is the
desaturation's very last resort (``Output.clamped``: no time scale and no blend keeps the
hardware limits, so each joint is clamped to what it may do, and the limits win over one
ICM): there the residual stays below CLAMP_TOL. Commands of every kind:
steps, sweeps, noise (teleop), huge, non-finite, none (timed out), feedback lost, restarts
from measured angles. The suite runs a few examples per controller; set
COB_MPC_PROPERTY_EXAMPLES (bench/property.py does: 10 000) for the long version.
"""

import math
import os

from cob_mpc_base.config import CONTROLLERS, default_config
from cob_mpc_base.model import kinematics as kin
from cob_mpc_base.pipeline.controller import BaseController
from cob_mpc_base.pipeline.factory import PER_WHEEL
from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
import pytest

EXAMPLES = int(os.environ.get('COB_MPC_PROPERTY_EXAMPLES', '25'))
BASE = default_config()
G = BASE.geometry
TOL = 1e-9                     # m/s
CLAMP_TOL = 1e-3               # m/s: the last resort's residual (joints clamped one by one)
SETTLE = 1e-4                  # m/s: rho below this snaps to rest (BaseController._settle)
_CTRL = {}

plain = st.floats(-1.0, 1.0)
step = st.tuples(st.just('step'), st.tuples(plain, plain, st.floats(-3.0, 3.0)))
sweep = st.tuples(st.just('sweep'), st.tuples(st.floats(0.05, 0.4), st.floats(-3.0, 3.0),
                                              st.floats(-1.0, 1.0)))
noise = st.tuples(st.just('noise'), st.tuples(plain, plain, st.floats(0.0, 0.3)))
odd = st.tuples(st.just('step'), st.sampled_from([
    (1e6, -1e6, 1e6), (math.nan, 0.1, 0.0), (0.0, math.inf, 0.0), (0.0, 0.0, 0.0)]))
none = st.tuples(st.sampled_from(['none', 'lost', 'reset']), st.just((0.0, 0.0, 0.0)))
segment = st.tuples(st.one_of(step, sweep, noise, odd, none), st.integers(1, 60))
sequences = st.lists(segment, min_size=1, max_size=6)


def controller(name):
    """One BaseController per controller name (building mpc_route plans once)."""
    if name not in _CTRL:
        _CTRL[name] = BaseController(BASE.replace(controller=name))
    return _CTRL[name]


def commands(seq, rng):
    """Yield (twist or None, feedback_ok, reset angles or None) per cycle of a sequence."""
    for (kind, p), n in seq:
        for k in range(n):
            if kind == 'step':
                yield p, True, None
            elif kind == 'sweep':                   # direction turning at p[1] rad/s
                a = p[1] * 0.02 * k
                yield (p[0] * math.cos(a), p[0] * math.sin(a), p[2]), True, None
            elif kind == 'noise':                   # a jittery teleop stick
                yield tuple(np.asarray(p[:2] + (0.0,)) + rng.normal(0.0, p[2] + 1e-3, 3)), \
                    True, None
            elif kind == 'none':
                yield None, True, None
            elif kind == 'lost':
                yield (0.3, 0.0, 0.0), False, None
            else:
                yield None, True, (rng.uniform(-3, 3, G.n) if k == 0 else None)


def check_cycle(out):
    """Assert the one-ICM property of one output; return the residual."""
    c = out.command
    v_c = G.radius * (c.drive_rate - G.f * c.steer_rate)
    tw, res = kin.rigid_fit(G, c.steer, v_c)
    res = float(res)
    if out.clamped:
        assert res <= CLAMP_TOL, f'residual {res:.3g} m/s (clamped)'
        return 0.0
    assert res <= TOL, f'residual {res:.3g} m/s'
    vx, vy, w = (float(x) for x in tw)
    rho = math.sqrt(vx * vx + vy * vy + (w * G.d_max) ** 2)
    # (a speed below 1e-4 m/s is reported as 0 once the base settles: the command still
    # carries the last step of it)
    assert math.isclose(rho, abs(out.rho), abs_tol=SETTLE + 1e-6), (rho, out.rho)
    if rho > 1e-3 and not out.aligning:
        # the fitted twist is rho (cos th cos ph, cos th sin ph, sin th / d) of the state
        want = out.rho * np.array([math.cos(out.theta) * math.cos(out.phi),
                                   math.cos(out.theta) * math.sin(out.phi),
                                   math.sin(out.theta) / G.d_max])
        assert np.allclose((vx, vy, w), want, atol=1e-6), ((vx, vy, w), want)
    return res


def run_sequence(name, seq, seed=0):
    """Run one sequence from rest through controller ``name``; return the worst residual."""
    ctrl = controller(name)
    ctrl.reset(None)
    rng = np.random.default_rng(seed)
    worst = 0.0
    for tw, fb, angles in commands(seq, rng):
        if angles is not None:
            ctrl.reset(angles)
            continue
        worst = max(worst, check_cycle(ctrl.update(tw, fb)))
    return worst


# per_wheel has no ICM: its wheels fight when one is clamped, by design (the baseline)
ICM_CONTROLLERS = tuple(c for c in CONTROLLERS if c != PER_WHEEL)


@pytest.mark.parametrize('name', ICM_CONTROLLERS)
def test_commanded_wheels_agree_with_one_icm(name):
    @given(sequences, st.integers(0, 2 ** 16))
    @settings(max_examples=EXAMPLES, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    def prop(seq, seed):
        assert run_sequence(name, seq, seed) <= TOL
    prop()


def test_the_property_can_fail():
    """A command with one wheel turned (a per-wheel clamp would do that) is caught."""
    ctrl = controller('pf')
    ctrl.reset(None)
    for _ in range(40):
        out = ctrl.update((0.3, 0.1, 0.4))
    out.command.steer = out.command.steer + np.array([0.05, 0.0, 0.0, 0.0])
    with pytest.raises(AssertionError, match='residual'):
        check_cycle(out)


def test_the_last_resort_clamp_stays_near_one_icm():
    """
    A sequence hypothesis found: a huge step, then joystick noise, through ``mpc``.

    The desaturation had to take its last resort (each joint clamped to its limits) in at
    least one cycle; the commands stay within the limits and within CLAMP_TOL of one ICM,
    and every other cycle is on one ICM within TOL.
    """
    seq = [(('step', (1e6, -1e6, 1e6)), 8), (('noise', (-0.1875, 0.5, 0.078125)), 9)]
    ctrl = controller('mpc')
    ctrl.reset(None)
    rng = np.random.default_rng(44)
    lim = BASE.limits
    rate_max = lim.rate_vector(G.n) * (1 + 1e-9)
    step_max = lim.acc_vector(G.n) * BASE.period * (1 + 1e-9)
    clamped, last = 0, np.zeros(2 * G.n)
    for tw, fb, _ in commands(seq, rng):
        out = ctrl.update(tw, fb)
        clamped += out.clamped
        assert check_cycle(out) <= TOL
        rates = out.command.rates()
        assert np.all(np.abs(rates) <= rate_max) and np.all(np.abs(rates - last) <= step_max)
        last = rates
    assert clamped >= 1
