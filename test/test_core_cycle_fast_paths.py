"""
Fast paths of the control cycle and the plant step against the formulas they stand for.

``Plant.advance`` takes the least-squares fit of the new state and the drive rates' rolling
part in its own loop: its twist and residual are ``fit_twist`` of that state, its rolling
part that of ``_take_setpoints`` and ``_rolling``, bit for bit. ``Plant.sample_into`` appends
exactly what ``Plant.sample`` returns. ``CommandConditioner`` keeps the slowest wheel of
the last direction it was asked about: ``widening`` and ``keep_away`` still give the numbers
of their formulas, whichever direction was asked about before.
"""

from array import array
import copy
import math

from cob_mpc_base.config import default_config
from cob_mpc_base.model.plant import fit_twist, Plant
from cob_mpc_base.pipeline.conditioning import CommandConditioner, SENS_MAX, SENS_REF
import numpy as np

CFG = default_config()


def _random_plant(seed: int, **kwargs):
    """Yield a plant after each of 300 steps under random setpoints (some refused)."""
    g, lim = CFG.geometry, CFG.limits
    plant = Plant(g, lim, steer=np.random.default_rng(seed).uniform(-3, 3, g.n), **kwargs)
    rng = np.random.default_rng(seed + 1)
    for k in range(300):
        s, sr, dr = rng.normal(0.0, 2.0, (3, g.n)) * (1.0 if k % 5 else 20.0)
        if k % 7 == 0:
            s[1] = math.nan
        plant.command_lists(s.tolist(), sr.tolist(), dr.tolist())
        plant.advance()
        yield plant


def test_advance_twist_and_residual_are_fit_twist():
    g = CFG.geometry
    ax, ay = g.axes[:, 0].tolist(), g.axes[:, 1].tolist()
    seen = 0
    for seed in range(3):
        for plant in _random_plant(seed):
            want = fit_twist(plant._steer, plant._steer_rate, plant._drive_rate, ax, ay,
                             g.f, g.radius, g.offset)
            assert (*plant._twist, plant.residual) == want
            seen += plant.residual > 1e-6               # slipping states are among them
    assert seen > 100


def test_advance_rolling_part_is_rolling():
    g, lim = CFG.geometry, CFG.limits
    for interface in ('joint_state', 'velocity'):
        plant = Plant(g, lim, command_interface=interface, steer_rate_bias=[0.1, -0.2, 0, 0.3])
        rng = np.random.default_rng(3)
        partial = 0
        for k in range(400):
            if k % 3:                                  # setpoints 2 of 3 plant steps
                s, sr, dr = rng.normal(0.0, 2.0, (3, g.n))
                plant.command_lists(s.tolist(), sr.tolist(), dr.tolist())
            ref = copy.deepcopy(plant)
            ref._take_setpoints(ref.t)
            want = ref._rolling(ref.t + ref.dt)
            partial += (plant.t + plant.dt - ref._since) / ref._period < 1.0
            plant.advance()
            assert plant._roll == want
            assert plant._active == ref._active and plant._roll_from == ref._roll_from
        assert 50 < partial < 350                      # both branches of the interpolation


def test_sample_into_appends_sample():
    for kwargs in ({}, {'noise_steer': 0.01, 'noise_rate': 0.02}):
        a = _random_plant(7, **kwargs)
        b = _random_plant(7, **kwargs)
        for pa, pb in zip(a, b):
            buf = array('d')
            pa.sample_into(buf)
            t, st, sr, dpos, dr, pose, twist, res = pb.sample()
            assert buf.tolist() == [t, *st, *sr, *dpos, *dr, *pose, *twist, res]


def test_conditioner_slowest_wheel_is_its_formula():
    g = CFG.geometry
    cond = CommandConditioner(g.d_max, CFG.rho_epsilon, g.axes)
    fresh = CommandConditioner(g.d_max, CFG.rho_epsilon, g.axes)
    rng = np.random.default_rng(11)
    dirs = rng.normal(0.0, 1.0, (400, 3))
    dirs[::3] = cond.nulls[0] + 0.05 * dirs[::3]        # many near a singular direction
    near = 0
    for k, v in enumerate(dirs):
        u = tuple((v / np.linalg.norm(v)).tolist())
        m, i = min((math.hypot(u[0] - u[2] * y, u[1] + u[2] * x), i)
                   for i, (x, y) in enumerate(cond.axes))
        want = min(SENS_MAX, max(1.0, SENS_REF / m)) if m > 0.0 else SENS_MAX
        near += m < SENS_REF
        toward = tuple(dirs[k - 1] / np.linalg.norm(dirs[k - 1]))
        assert cond.widening(u) == want
        assert cond.keep_away(u, 0.05, toward) == fresh.keep_away(tuple(u), 0.05, toward)
        assert cond.widening((u[0], u[1], u[2])) == want     # an equal tuple, not the same
        fresh = CommandConditioner(g.d_max, CFG.rho_epsilon, g.axes)
    assert near > 50
