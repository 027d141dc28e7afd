"""
The kinematic plant's residual on consistent setpoints: no sawtooth between samples.

A setpoint's angle is where the wheel is one setpoint period after it takes effect, and its
drive rate belongs to that angle. Fed a setpoint stream along a smooth ICM motion (every
setpoint exact), the plant's wheels then agree on one rigid motion at every sample, to
second order in the period: the residual must stay well below the first-order mismatch
(the change of the wheels' rolling speeds over half a period) that pairing the new drive
rates with the old angles for a period would show, and be alike at mid-period and
end-of-period samples.
"""

from cob_mpc_base.config import default_config
from cob_mpc_base.model.kinematics import contact_speed, inverse
from cob_mpc_base.model.plant import Plant
import numpy as np

CFG = default_config()
G = CFG.geometry
T = 0.02


def run(dphi, theta, rho=0.3, ticks=200):
    """Return (residuals at mid-period, at end-of-period, half-period speed change)."""
    steer0 = inverse(G, 0.0, theta, rho, dphi, 0.0).steer
    p = Plant(G, CFG.limits, dt=T / 2, delay=T / 2, steer=steer0)
    res, vcs, prev = [], [], steer0
    for k in range(ticks):
        phi = dphi * (k + 1) * T
        wc = inverse(G, phi, theta, rho, dphi, 0.0, prev)
        prev = wc.steer
        vcs.append(contact_speed(G, phi, theta, rho, wc.steer))
        assert p.command(wc.steer, wc.steer_rate, wc.drive_rate)
        p.advance()
        res.append(p.residual)         # the previous setpoint at its period's end
        p.advance()
        res.append(p.residual)         # this setpoint half-way
    res = np.array(res[ticks // 2:])
    vcs = np.array(vcs[ticks // 4:])
    half_step = np.sqrt(np.mean(((vcs[1:] - vcs[:-1]) / 2) ** 2))
    return res[1::2], res[0::2], half_step


def test_consistent_setpoints_leave_no_sawtooth():
    for dphi, theta in ((0.8, 0.3), (-1.5, -0.5), (0.5, 1.0)):
        mid, end, half_step = run(dphi, theta)
        assert half_step > 1e-4                  # the case moves the wheels
        # holding the new drive rates from the start gives mid ~ half_step (first order)
        assert mid.max() < 0.15 * half_step, (dphi, theta, mid.max(), half_step)
        assert end.max() < 0.15 * half_step
        assert mid.mean() < 1.5 * end.mean() + 1e-6
