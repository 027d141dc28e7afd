"""
The MuJoCo plant against closed-form cases: straight, pure rotation, a steady circle.

Oracles: a base commanded along a rigid-body twist moves with that twist (the wheel
kinematics in closed form); wheels that all agree on one ICM do not slip beyond a bound;
a steady turn needs a centripetal force m v w, which soft friction carries with a small
lateral creep (a band, not zero); halving the physics step changes the figures little.
"""

import math
import sys

from cob_mpc_base.config import config_from_dict, default_config
from cob_mpc_base.model.kinematics import inverse_twist
from cob_mpc_base.model.mujoco import build_mjcf, MujocoPlant, PhysicsParams
from cob_mpc_base.model.mujoco.plant import MujocoUnavailable
import numpy as np
import pytest

CFG = default_config()
G = CFG.geometry


def drive(twist, seconds=2.5, settle=1.5, **kw):
    """Hold the wheel setpoint of ``twist``; return (plant, selection after ``settle``)."""
    wc = inverse_twist(G, *twist)
    p = MujocoPlant(G, CFG.limits, dt=0.01, steer=wc.steer, **kw)
    for _ in range(int(round(seconds / 0.01))):
        assert p.command(wc.steer, wc.steer_rate, wc.drive_rate)
        p.advance()
    log = p.physics_log()
    return p, log, log['t'] > settle


def rms(a):
    """Return the RMS of an array."""
    return float(np.sqrt(np.mean(np.asarray(a) ** 2)))


def test_straight_line_rolls_without_slip():
    p, log, sel = drive((0.3, 0.0, 0.0))
    assert p.twist == pytest.approx([0.3, 0.0, 0.0], abs=2e-3)
    assert rms(log['slip_lat_rms'][sel]) < 2e-4          # m/s: 0.2 mm/s
    assert rms(log['slip_long_rms'][sel]) < 2e-4
    # rolling at the nominal radius under load: the measured joints give the true speed
    assert p.residual < 1e-3
    assert log['energy'][sel].sum() < 1e-2                # J over a second


def test_without_recording_the_same_motion_and_nothing_kept():
    wc = inverse_twist(G, 0.2, 0.1, 0.3)
    plants = [MujocoPlant(G, CFG.limits, dt=0.01, steer=wc.steer, record=r) for r in (True, False)]
    for _ in range(150):            # past the hundred periods buffered before a flush
        for p in plants:
            assert p.command(wc.steer, wc.steer_rate, wc.drive_rate)
            p.advance()
    kept, lean = plants
    assert np.array_equal(lean.pose, kept.pose) and np.array_equal(lean.steer, kept.steer)
    assert len(kept.physics_log()['t']) == 150
    log = lean.physics_log()
    assert len(log['t']) == 0 and len(log['energy']) == 0 and lean._row == 0


def test_pure_rotation_does_not_slip():
    p, log, sel = drive((0.0, 0.0, 0.5))
    assert p.twist == pytest.approx([0.0, 0.0, 0.5], abs=3e-3)
    assert rms(log['slip_lat_rms'][sel]) < 1e-4
    assert rms(log['slip_long_rms'][sel]) < 1e-4


def test_steady_circle_creeps_within_a_band():
    v, w = 0.3, 0.3
    p, log, sel = drive((v, 0.0, w))
    assert p.twist == pytest.approx([v, 0.0, w], abs=5e-3)
    creep = rms(log['slip_lat_rms'][sel])
    # centripetal force m v w must come from friction: some lateral creep, but small
    assert 1e-4 < creep < 5e-3, creep
    # the lateral forces add up (no fighting needed), so the internal force stays small
    # against the centripetal force m v w
    m = p.params.total_mass(G.n)
    assert rms(log['internal_rms'][sel]) < 0.5 * m * v * w


def test_figures_stable_when_the_step_is_halved():
    a = drive((0.3, 0.0, 0.3), timestep=0.001)
    b = drive((0.3, 0.0, 0.3), timestep=0.0005)
    for key in ('slip_lat_rms', 'slip_long_rms'):
        fa, fb = rms(a[1][key][a[2]]), rms(b[1][key][b[2]])
        assert fb == pytest.approx(fa, rel=0.1, abs=2e-5), key
    assert np.asarray(b[0].pose) == pytest.approx(np.asarray(a[0].pose), abs=2e-3)


def test_drivers_respect_rate_and_acceleration_limits():
    # a step to a drive rate beyond the limit: the drive follows the ramp of the
    # acceleration limit (within the contact's wind-up at the start) up to the rate limit
    n = G.n
    p = MujocoPlant(G, CFG.limits, dt=0.01, delay=0.01)
    rates, times = [], []
    for _ in range(80):
        p.command([0.0] * n, [0.0] * n, [50.0] * n)
        p.advance()
        rates.append(p.sample()[4])
        times.append(p.t)
    rates, times = np.array(rates), np.array(times)
    lim = CFG.limits
    ramp = lim.drive_acc * np.maximum(times - 0.01, 0.0)
    assert rates.max() < lim.drive_rate * 1.02
    assert np.all(rates <= ramp[:, None] + 0.3)
    assert np.all(rates[times < 0.3] >= ramp[times < 0.3, None] - 0.3)
    assert rates[-1] == pytest.approx([lim.drive_rate] * n, rel=0.02)


def test_transport_delay_and_velocity_interface():
    n = G.n
    for iface in ('joint_state', 'velocity'):
        p = MujocoPlant(G, CFG.limits, dt=0.01, delay=0.05, command_interface=iface)
        p.command([1.0] * n, [0.0] * n, [0.0] * n)
        for _ in range(4):
            p.advance()
        assert np.abs(p.sample()[2]).max() < 1e-3       # nothing yet within the delay
        for _ in range(60):
            p.advance()
        st = np.array(p.sample()[1])
        if iface == 'joint_state':                       # the servo goes to the angle
            assert st == pytest.approx([1.0] * n, abs=0.02)
        else:                                            # rates only: stays
            assert np.abs(st).max() < 0.02
    with pytest.raises(ValueError):
        MujocoPlant(G, CFG.limits, command_interface='torque')
    # an uncalibrated velocity loop: the steer turns at the bias with a zero command
    bias = [0.2, 0.0, 0.0, -0.1]
    p = MujocoPlant(G, CFG.limits, dt=0.01, command_interface='velocity', steer_rate_bias=bias)
    for _ in range(50):
        p.command([0.0] * n, [0.0] * n, [0.0] * n)
        p.advance()
    assert np.array(p.sample()[2]) == pytest.approx(bias, abs=0.01)


def test_bad_setpoints_are_refused():
    p = MujocoPlant(G, CFG.limits, dt=0.01)
    assert not p.command([0.0] * 3, [0.0] * 3, [0.0] * 3)
    assert not p.command([0.0] * 4, [math.nan] * 4, [0.0] * 4)
    assert p.command([math.nan] * 4, [0.0] * 4, [1.0] * 4)    # NaN angle: follow the rate
    p.advance()
    assert all(math.isfinite(v) for v in p.sample()[1])


def test_mjcf_follows_the_geometry():
    # three wheels, another radius and offset: the model builds and rolls straight
    cfg = config_from_dict({
        'wheel_names': ['a', 'b', 'c'], 'steer_joints': ['sa', 'sb', 'sc'],
        'drive_joints': ['da', 'db', 'dc'], 'wheel_x': [0.3, -0.15, -0.15],
        'wheel_y': [0.0, 0.26, -0.26], 'wheel_radius': 0.1, 'caster_offset': 0.03,
        'coupling': 0.0, 'steer_lower': [-4.0] * 3, 'steer_upper': [4.0] * 3})
    g = cfg.geometry
    xml = build_mjcf(g, PhysicsParams())
    assert xml.count('type="sphere"') == 3 and 'range="-4.0 4.0"' in xml
    p = MujocoPlant(g, cfg.limits, dt=0.01)
    wc = inverse_twist(g, 0.2, 0.0, 0.0)
    for _ in range(150):
        p.command(wc.steer, wc.steer_rate, wc.drive_rate)
        p.advance()
    assert p.twist == pytest.approx([0.2, 0.0, 0.0], abs=3e-3)


def test_without_mujoco_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, 'mujoco', None)
    with pytest.raises(MujocoUnavailable, match='pip install mujoco'):
        MujocoPlant(G, CFG.limits)
