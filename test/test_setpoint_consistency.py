"""
Setpoint angles and rates describe one motion, also where the desaturation slows it.

A setpoint's steer angle is where the wheel is to be at the end of the period, its rate the
slope of the line that ends there (how both plant drivers, like a servo interpolating its
position setpoints, read it); the limits are checked on those rates. So one motion means:
the rate is the angle step over the period. Closed-loop sweeps through a row of singular
points (where the time scale s falls below 1) against that rule, with every limit kept.
"""

import math

from cob_mpc_base.config import default_config
from cob_mpc_base.evaluation import commands as cm
from cob_mpc_base.evaluation.metrics import figures
from cob_mpc_base.pipeline.desaturation import ACC_MARGIN, RATE_MARGIN
from cob_mpc_base.sim.closed_loop import simulate
import numpy as np
import pytest

CFG = default_config()
DT = CFG.period
# rad/s: rounding only (the end-of-step rates scaled by s were 0.3-0.45 rad/s off the angle
# steps in the slowed periods of these sweeps, and up to 0.6 rad/s where the ICM accelerates)
MISMATCH_BOUND = 1e-6
MIN_SLOWED = 10             # periods with s < 1 a sweep must have (else the test is empty)


def _mismatch(log):
    """Per period: max over wheels of |steer rate - angle step / period| [rad/s]."""
    step = np.diff(log.steer, axis=0)
    step = (step + math.pi) % (2 * math.pi) - math.pi        # steer folds are 2 pi shifts
    return np.abs(log.steer_rate[1:] - step / DT).max(axis=1)


@pytest.mark.parametrize('controller, seed', [('mpc', 1), ('mpc', 3), ('pf', 2)])
def test_slowed_sweep_setpoints_are_one_motion(controller, seed):
    """On sweeps through a singular row, wherever s < 1 (and elsewhere) rates match angles."""
    run = cm.sweep(seed, CFG)
    events, switches, targets = run.sim_inputs()
    log = simulate(CFG, events, duration=run.duration, controller=controller)
    mis = _mismatch(log)
    moving = ~(log.aligning[1:] | log.aligning[:-1])
    slowed = (log.scale[1:] < 1.0) & moving
    assert slowed.sum() >= (MIN_SLOWED if controller == 'mpc' else 5), \
        'the sweep no longer slows the motion: pick another'
    worst = float(mis[slowed].max())
    assert worst < MISMATCH_BOUND, \
        f'slowed periods: rates and angle steps disagree by up to {worst:.3f} rad/s'
    worst = float(mis[moving & ~slowed].max())
    assert worst < MISMATCH_BOUND, \
        f'full-speed periods: rates and angle steps disagree by up to {worst:.3f} rad/s'
    # and every limit is still kept, as the desaturation promised
    fig = figures(log, switches, targets)
    assert fig['limit_violations'] == 0 and fig['nonfinite'] == 0
    lim = CFG.limits
    sr, dr = log.steer_rate, log.drive_rate
    assert np.abs(sr).max() <= RATE_MARGIN * lim.steer_rate + 1e-9
    assert np.abs(dr).max() <= RATE_MARGIN * lim.drive_rate + 1e-9
    assert np.abs(np.diff(sr, axis=0)).max() <= ACC_MARGIN * lim.steer_acc * DT + 1e-9
    assert np.abs(np.diff(dr, axis=0)).max() <= ACC_MARGIN * lim.drive_acc * DT + 1e-9
    budget = CFG.steer_rate_budget
    if budget:
        assert np.abs(sr).max() <= 1.1 * budget
