"""
Setpoint angles and rates describe one motion, also where the desaturation slows it.

A setpoint's steer angle is where the wheel is at the end of the period, its rate the rate
it has there; the limit checks take the rate as ramping from the last setpoint's to the new
one's over the period. So one motion means: the angle step is the trapezoid of the two
rates, (sr_prev + sr) / 2 * period. Closed-form oracles: the scaled ICM step against the
constant-acceleration motion it stands for, and closed-loop sweeps through a row of
singular points (where the time scale s falls below 1) against the trapezoid rule.
"""

import math

from cob_mpc_base.config import default_config
from cob_mpc_base.evaluation import commands as cm
from cob_mpc_base.evaluation.metrics import figures
from cob_mpc_base.pipeline.desaturation import ACC_MARGIN, RATE_MARGIN, scaled_icm
from cob_mpc_base.sim.closed_loop import simulate
import numpy as np
import pytest

CFG = default_config()
DT = CFG.period
# rad/s: trapezoid mismatch allowed in any slowed period; the rule's own error on the curved
# map from the ICM to the wheel angles is up to 0.02 rad/s at full speed on these sweeps (the
# slowed periods were 0.3-0.45 rad/s off when the scale shortened the position step by s)
TRAPEZOID_BOUND = 0.03
MIN_SLOWED = 10             # periods with s < 1 a sweep must have (else the test is empty)


def test_scaled_icm_is_the_constant_acceleration_motion():
    """The step slowed by s ends where its start velocity and the new end velocity say."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        p0, v0, u = rng.uniform(-2, 2, 2), rng.uniform(-4, 4, 2), rng.uniform(-60, 60, 2)
        v1 = v0 + DT * u
        x1 = np.concatenate([p0 + DT * v0 + 0.5 * DT * DT * u, v1])   # the MPC's step
        for s in (0.0, 0.3, 0.75, 1.0):
            phi, theta, dphi, dtheta = scaled_icm(x1.tolist(), s, DT)
            assert (dphi, dtheta) == pytest.approx(tuple(s * v1), abs=1e-12)
            want = p0 + 0.5 * DT * (v0 + s * v1)         # trapezoid of start and end
            assert (phi, theta) == pytest.approx(tuple(want), abs=1e-12)
    assert scaled_icm([0.1, 0.2, 3.0, -4.0], 1.0, DT) == (0.1, 0.2, 3.0, -4.0)


def _trapezoid_mismatch(log):
    """Per period: max over wheels of |(sr_prev + sr) / 2 - angle step / period| [rad/s]."""
    step = np.diff(log.steer, axis=0)
    step = (step + math.pi) % (2 * math.pi) - math.pi        # steer folds are 2 pi shifts
    mean_rate = 0.5 * (log.steer_rate[1:] + log.steer_rate[:-1])
    return np.abs(mean_rate - step / DT).max(axis=1)


@pytest.mark.parametrize('seed', [1, 3])
def test_slowed_sweep_setpoints_are_one_motion(seed):
    """On sweeps through a singular row, wherever s < 1 the angles follow the rates."""
    run = cm.sweep(seed, CFG)
    events, switches, targets = run.sim_inputs()
    log = simulate(CFG, events, duration=run.duration, controller='mpc')
    mis = _trapezoid_mismatch(log)
    moving = ~(log.aligning[1:] | log.aligning[:-1])
    slowed = (log.scale[1:] < 1.0) & moving
    assert slowed.sum() >= MIN_SLOWED, 'the sweep no longer slows the motion: pick another'
    worst = float(mis[slowed].max())
    assert worst < TRAPEZOID_BOUND, \
        f'slowed periods: angle step and rates disagree by up to {worst:.3f} rad/s'
    # and every limit is still kept, as the desaturation promised
    fig = figures(log, switches, targets)
    assert fig['limit_violations'] == 0 and fig['nonfinite'] == 0
    lim = CFG.limits
    sr, dr = log.steer_rate, log.drive_rate
    assert np.abs(sr).max() <= RATE_MARGIN * lim.steer_rate + 1e-9
    assert np.abs(dr).max() <= RATE_MARGIN * lim.drive_rate + 1e-9
    assert np.abs(np.diff(sr, axis=0)).max() <= ACC_MARGIN * lim.steer_acc * DT + 1e-9
    assert np.abs(np.diff(dr, axis=0)).max() <= ACC_MARGIN * lim.drive_acc * DT + 1e-9
    budget = CFG.mpc.steer_rate_budget
    if budget:
        assert np.abs(sr).max() <= 1.1 * budget
