"""
Test the pipeline (BaseController) against its guarantees.

Whatever it is sent, its setpoints are finite, within the rate and acceleration limits and
rigid (all wheels on one ICM); zero twist keeps the ICM; a timed-out command stops the base
with the steering held; start-up alignment comes first.
"""

import math

from cob_mpc_base.config import default_config
from cob_mpc_base.model import kinematics as kin
from cob_mpc_base.model.twist_space import to_sph
from cob_mpc_base.pipeline.controller import BaseController
from cob_mpc_base.sim.closed_loop import simulate
from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
import pytest

CFG = default_config().replace(controller='pf')
G, LIM = CFG.geometry, CFG.limits
DT = CFG.period
R, F = G.radius, G.f

plain = st.floats(-1.2, 1.2)
huge = st.floats(-1e6, 1e6)
twist = st.one_of(
    st.tuples(plain, plain, st.floats(-4.0, 4.0)),
    st.tuples(huge, huge, huge),
    st.just((0.0, 0.0, 0.0)),
    st.just((math.nan, 0.1, 0.0)),
    st.just((0.0, math.inf, 0.0)),
    st.none())                                             # no command (timed out)
sequence = st.lists(st.tuples(twist, st.integers(1, 50)), min_size=1, max_size=5)


def command_residual(cmd):
    """Rigid-fit residual of the commanded wheels [m/s] (0: one ICM)."""
    v_c = R * (cmd.drive_rate - F * cmd.steer_rate)
    return float(kin.rigid_fit(G, cmd.steer, v_c)[1])


def check_setpoints(prev, cmd):
    rates, last = cmd.rates(), prev.rates()
    assert np.all(np.isfinite(cmd.steer)) and np.all(np.isfinite(rates))
    assert np.all(np.abs(rates) <= LIM.rate_vector(G.n) * (1 + 1e-9)), rates
    assert np.all(np.abs(rates - last) <= LIM.acc_vector(G.n) * DT * (1 + 1e-6)), \
        (rates - last) / DT
    assert command_residual(cmd) < 1e-9


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sequence, st.lists(st.floats(-math.pi, math.pi), min_size=4, max_size=4))
def test_random_commands_keep_every_limit(seq, steer0):
    bc = BaseController(CFG, steer0)
    prev = bc.last
    for tw, n in seq:
        for _ in range(n):
            out = bc.update(tw)
            check_setpoints(prev, out.command)
            prev = out.command
    for _ in range(300):                # and it comes to rest (a PF may creep for a while)
        out = bc.update(None)
        check_setpoints(prev, out.command)
        prev = out.command
        if bc.at_rest:
            break
    assert np.all(out.command.drive_rate == 0.0) and np.all(out.command.steer_rate == 0.0)


def run_to(bc, twist, ticks):
    for _ in range(ticks):
        out = bc.update(twist)
    return out


# targets outside the PF's repulsive regions, so the PF settles there (doc/design.md, section 6)
SETTLING = [(0.3, 0.0, 0.2), (-0.2, 0.1, -0.3), (0.0, 0.25, 0.0)]


@pytest.mark.parametrize('tw', SETTLING)
def test_zero_twist_keeps_phi_and_theta(tw):
    bc = BaseController(CFG)
    run_to(bc, tw, 250)
    phi, theta = bc.x[0], bc.x[1]
    rho_c, phi_c, theta_c = to_sph(*tw, G.d_max)
    assert abs(bc.rho) == pytest.approx(rho_c, rel=1e-3)
    steer = bc.last.steer.copy()
    outs = [bc.update((0.0, 0.0, 0.0)) for _ in range(150)]
    for out in outs:
        assert abs(out.phi - phi) < 1e-6 and abs(out.theta - theta) < 1e-6
        assert np.allclose(out.command.steer, steer, atol=1e-6)
    # once at rest the ICM and the steering are held exactly, the setpoints are zeros
    assert outs[-1].rho == 0.0 and bc.at_rest
    assert all((o.phi, o.theta) == (outs[-1].phi, outs[-1].theta) for o in outs[-30:])
    assert np.all(outs[-1].command.rates() == 0.0)


@pytest.mark.parametrize('tw', SETTLING[:2])
def test_a_timed_out_command_decelerates_with_the_steering_held(tw):
    events = [(k * DT, tw) for k in range(150)]               # 3 s of commands, then silence
    log = simulate(CFG, events, duration=5.0)
    last = events[-1][0]
    k_stop = int(np.searchsorted(log.t, last + CFG.cmd_vel_timeout + 1e-9))
    assert np.isnan(log.cmd[k_stop]).all() and not np.isnan(log.cmd[k_stop - 2]).any()
    held = log.steer[k_stop - 1]
    assert np.abs(log.steer[k_stop:] - held).max() < 1e-6    # steering held where it was
    rho = log.icm[k_stop:, 4]
    assert np.all(np.diff(np.abs(rho)) <= 1e-12)              # speed only falls
    assert rho[-1] == 0.0 and np.all(log.rates[-1] == 0.0)
    assert np.abs(log.twist[-1]).max() < 1e-6                 # the base has stopped
    stop_time = log.t[k_stop + int(np.argmax(np.abs(rho) < 1e-6))] - log.t[k_stop]
    assert stop_time < 2.5                                     # the rho filter: ~1.6 s


def test_startup_alignment_comes_before_any_drive_motion():
    steer0 = [0.0, 1.2, -0.7, 2.5]                            # not on any common ICM
    assert kin.icm_from_steer(G, steer0)[2] > 0.05
    events = [(k * DT, (0.3, 0.0, 0.2)) for k in range(200)]
    log = simulate(CFG, events, duration=4.0, plant_steer=steer0)
    aligning = log.aligning
    assert aligning[0] and not aligning[-1]
    k_end = int(np.argmin(aligning))                          # first tick after alignment
    assert np.all(aligning[:k_end])
    v_c = R * (log.drive_rate - F * log.steer_rate)
    assert np.abs(v_c[:k_end]).max() < 1e-12                  # wheels do not roll
    assert np.all(log.icm[:k_end, 4] == 0.0)                  # rho stays 0
    # the plant's base has hardly moved while the wheels were aligning (the plant's steer
    # position loop and delay make its wheels scrub a little: mm and mrad, not motion)
    p_end = int(np.searchsorted(log.plant_t, log.t[k_end]))
    assert np.abs(log.pose[:p_end, :2]).max() < 2e-3 and np.abs(log.pose[:p_end, 2]).max() < 5e-3
    # aligned: the steer setpoints are on one ICM, and then the base drives
    assert kin.icm_from_steer(G, log.steer[k_end - 1])[2] < 0.01
    assert np.abs(log.twist[-1] - (0.3, 0.0, 0.2)).max() < 0.02


def test_nan_command_means_no_motion():
    bc = BaseController(CFG)
    for tw in ((math.nan, 0.0, 0.0), (0.1, math.inf, 0.0), None):
        out = run_to(bc, tw, 20)
        assert out.rho == 0.0 and np.all(out.command.rates() == 0.0)
