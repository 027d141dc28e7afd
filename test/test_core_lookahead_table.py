"""
``lookahead.lookahead_table`` and the common-case test of the lookahead cap, exactly.

The table's contact speeds are the formula it replaced, bit for bit; the lookahead cap's
one-comparison test for "nothing binds" gives the cap of the full formulas also right at
the limits (horizons scaled so that a rate or an acceleration sits on its bound).
"""

from cob_mpc_base.config import default_config
from cob_mpc_base.model import kinematics as kin
from cob_mpc_base.model.lookahead import lookahead_rates, lookahead_table
from cob_mpc_base.pipeline.desaturation import Desaturation
import numpy as np
from test_core_lookahead import plain_caps, random_horizon

CFG = default_config()
G, LIM = CFG.geometry, CFG.limits


def test_table_is_the_plain_formula_bit_for_bit():
    rng = np.random.default_rng(5)
    for _ in range(300):
        h = random_horizon(rng, int(rng.integers(1, 30)))
        rho = float(rng.normal(0.0, 1.0))
        rate, vc = lookahead_table(G, h, rho)
        a, b, ref = kin.ab_and_rates(G, h[:, 0], h[:, 1], h[:, 2], h[:, 3])
        s = np.sin(h[:, 1])[:, None]
        ref_vc = rho * np.sqrt(a * a + b * b) + rho * s / G.d_max * G.offset
        assert np.array_equal(rate, ref.ravel())
        assert np.array_equal(vc, ref_vc.ravel())
        r2, v2 = lookahead_rates(G, h, rho)
        assert np.array_equal(r2, ref) and np.array_equal(v2, ref_vc)


def test_no_states_no_rates():
    rate, vc = lookahead_table(G, np.zeros((0, 4)), 1.0)
    assert rate.shape == vc.shape == (0,)
    r2, v2 = lookahead_rates(G, np.zeros((0, 4)), 1.0)
    assert r2.shape == v2.shape == (0, G.n)


def test_singular_wheels_get_rate_zero():
    x, y = G.axes[0]
    # (a, b) = 0 at wheel 0: theta with tan = d / r, phi pointing away from the axis
    r = float(np.hypot(x, y))
    th = float(np.arctan2(G.d_max, r))
    phi = float(np.arctan2(-x, y))
    h = np.array([[phi, th, 0.3, 0.2], [phi + 0.1, th, 0.3, 0.2]])
    rate, _ = lookahead_table(G, h, 1.0)
    _, _, ref = kin.ab_and_rates(G, h[:, 0], h[:, 1], h[:, 2], h[:, 3])
    assert np.array_equal(rate, ref.ravel()) and np.isfinite(rate).all()


def test_cap_at_the_bounds_matches_the_plain_formulas():
    rng = np.random.default_rng(6)
    desat = Desaturation(CFG)
    for _ in range(300):
        h = random_horizon(rng, 17)
        rho = float(rng.normal(0.0, 1.0))
        budget = float(rng.choice([LIM.steer_rate, 8.0, 2.0]))
        rate, acc = plain_caps(h[1:], rho, budget)
        cap = min(rate, acc)
        if 0.0 < cap < 1.0:
            # slow the horizon down to just about its cap: the caps sit at 1 (within an
            # ulp or so either side), where the fast test must agree with the full one
            for f in (cap, np.nextafter(cap, 0.0), np.nextafter(cap, 1.0)):
                hs = h.copy()
                hs[:, 2:] *= f
                want = min(*plain_caps(hs[1:], rho * f, budget))
                assert desat.lookahead_cap(hs, rho * f, budget) == want
        assert desat.lookahead_cap(h, rho, budget) == cap


def test_tiny_budget_takes_the_full_formula():
    desat = Desaturation(CFG)
    rng = np.random.default_rng(7)
    h = random_horizon(rng, 17)
    h[:, 2:] = 0.0
    rate, acc = plain_caps(h[1:], 0.0, 1e-12)
    assert desat.lookahead_cap(h, 0.0, 1e-12) == min(rate, acc)
