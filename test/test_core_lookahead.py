"""
The desaturation's lookahead against the straightforward formulas it was written from.

``lookahead.lookahead_rates`` and the desaturation's rate and acceleration caps are written
for few numpy calls per period; here they meet the plain versions (``ab_and_rates``,
``contact_speed`` at atan2(b, a), row maxima, ``np.diff``) on random horizons, many of
them fast enough for the caps to bind.
"""

from cob_mpc_base.config import default_config
from cob_mpc_base.model import kinematics as kin
from cob_mpc_base.model.lookahead import lookahead_rates, lookahead_table
from cob_mpc_base.pipeline.desaturation import ACC_MARGIN, Desaturation, RATE_MARGIN, SCALE_STEPS
import numpy as np

CFG = default_config()
G, LIM, DT = CFG.geometry, CFG.limits, CFG.period


def plain_caps(h, rho, budget):
    """Return (rate cap, acceleration cap) with the plain formulas."""
    a, b, srs = kin.ab_and_rates(G, h[:, 0], h[:, 1], h[:, 2], h[:, 3])
    sr = np.maximum(np.abs(srs).max(axis=1), 1e-9)
    k = np.arange(len(h), dtype=float)
    s_k = (RATE_MARGIN * budget + k * ACC_MARGIN * LIM.steer_acc * DT) / sr
    rate_cap = min(1.0, float(s_k.min()))
    vc = kin.contact_speed(G, h[:, 0], h[:, 1], rho, np.arctan2(b, a)) / G.radius
    d_s, d_v = np.diff(srs, axis=0), np.diff(vc, axis=0)
    a_s, a_d = ACC_MARGIN * LIM.steer_acc * DT, ACC_MARGIN * LIM.drive_acc * DT
    S = np.linspace(1.0, 0.0, SCALE_STEPS)[:, None, None]
    steer_ok = (S * S * np.abs(d_s) <= a_s).all(axis=(1, 2))
    drive_ok = (np.abs(S * d_v + S * S * G.f * d_s) <= a_d).all(axis=(1, 2))
    ok = np.flatnonzero(steer_ok & drive_ok)
    return rate_cap, float(S[ok[0], 0, 0]) if len(ok) else 0.0


def random_horizon(rng, k):
    """Return a smooth random ICM trajectory (k, 4), sometimes through a singular point."""
    x0 = rng.uniform([-np.pi, -1.2, -4.0, -2.0], [np.pi, 1.2, 4.0, 2.0])
    acc = rng.normal(0.0, rng.choice([0.5, 5.0, 50.0]), (k, 2))
    vel = x0[2:] + np.cumsum(acc, axis=0) * DT
    pos = x0[:2] + np.cumsum(vel, axis=0) * DT
    return np.column_stack([pos, vel])


def test_steer_rates_are_those_of_ab_and_rates_and_contact_speeds_agree():
    rng = np.random.default_rng(1)
    for _ in range(300):
        h = random_horizon(rng, int(rng.integers(1, 30)))
        rho = float(rng.normal(0.0, 1.0))
        srs, vc = lookahead_rates(G, h, rho)
        a, b, ref = kin.ab_and_rates(G, h[:, 0], h[:, 1], h[:, 2], h[:, 3])
        assert np.array_equal(srs, ref)
        ref_vc = kin.contact_speed(G, h[:, 0], h[:, 1], rho, np.arctan2(b, a))
        assert np.allclose(vc, ref_vc, rtol=0.0, atol=1e-12)


def test_the_caps_match_the_plain_formulas():
    rng = np.random.default_rng(2)
    desat = Desaturation(CFG)
    n = G.n
    bound = {'rate': 0, 'acc': 0}
    for _ in range(400):
        h = random_horizon(rng, 17)
        rho = float(rng.normal(0.0, 1.0))
        budget = float(rng.choice([LIM.steer_rate, 8.0, 2.0]))
        rate, acc = plain_caps(h[1:], rho, budget)
        assert desat.lookahead_cap(h, rho, budget) == min(rate, acc)
        srs, vc = lookahead_table(G, h[1:], rho)
        vc = vc / G.radius
        assert desat.acc_scale(srs[n:] - srs[:-n], vc[n:] - vc[:-n]) == acc
        bound['rate'] += rate < 1.0
        bound['acc'] += acc < 1.0
    assert min(bound.values()) > 40              # both caps bound in many of the cases
    assert desat.lookahead_cap(None, 1.0, None) == desat.lookahead_cap(h[:1], 1.0, 2.0) == 1.0
