"""
A controller reset from the joints of a moving base goes on from that motion (no ROS).

The oracle is the motion itself: a controller that has driven the base for a while hands
its setpoints (angles and rates, as a driver reports them) to a fresh controller of the same
kind; the fresh one's first setpoints must stay within one period's acceleration of them
and keep all wheels on one ICM, and it must then follow the same command or brake within
the limits. At rest the reset is the old one (start-up alignment, zero rates).
"""

from cob_mpc_base.config import CONTROLLERS, default_config
from cob_mpc_base.model.kinematics import forward
from cob_mpc_base.model.twist_space import to_sph
from cob_mpc_base.pipeline.alignment import measured_motion
from cob_mpc_base.pipeline.factory import make_pipeline
import numpy as np
import pytest

CMD = (0.15, 0.1, 0.2)
CFG = default_config()
G, LIM = CFG.geometry, CFG.limits


def driving(name, cmd=CMD, periods=150):
    cfg = CFG.replace(controller=name)
    ctrl = make_pipeline(cfg)
    for _ in range(periods):
        out = ctrl.update(cmd)
    return cfg, out.command


def within_one_period(prev, cmd, dt=CFG.period, slack=1.001):
    assert np.abs(cmd.steer_rate - prev.steer_rate).max() <= slack * LIM.steer_acc * dt
    assert np.abs(cmd.drive_rate - prev.drive_rate).max() <= slack * LIM.drive_acc * dt
    assert np.abs(cmd.steer_rate).max() <= LIM.steer_rate
    assert np.abs(cmd.drive_rate).max() <= LIM.drive_rate


@pytest.mark.parametrize('name', CONTROLLERS)
def test_reset_from_a_moving_base_goes_on_from_the_motion(name):
    cfg, meas = driving(name)
    assert np.abs(meas.drive_rate).max() > 1.0                 # it really moves
    new = make_pipeline(cfg)
    new.reset(meas.steer, meas.steer_rate, meas.drive_rate)
    assert not new.at_rest
    tw, _ = forward(G, meas.steer, meas.steer_rate, meas.drive_rate)
    assert new.rho == pytest.approx(to_sph(*tw, G.d_max)[0])
    prev = meas
    for _ in range(50):                                       # the same command: no stop
        out = new.update(CMD)
        within_one_period(prev, out.command)
        assert np.abs(out.command.steer - prev.steer).max() <= LIM.steer_rate * cfg.period
        if name != 'per_wheel':
            assert forward(G, out.command.steer, out.command.steer_rate,
                           out.command.drive_rate)[1] < 1e-6
        prev = out.command
    assert np.abs(prev.drive_rate - meas.drive_rate).max() < 0.05
    for _ in range(200):                                      # and a stop within the limits
        out = new.update(None)
        within_one_period(prev, out.command)
        prev = out.command
    assert new.at_rest


@pytest.mark.parametrize('name', CONTROLLERS)
def test_reset_at_rest_or_without_rates_starts_at_rest(name):
    cfg = CFG.replace(controller=name)
    steer = np.array([0.3, -0.2, 0.1, 0.5])
    for rates in ((None, None), (np.zeros(4), np.zeros(4)),
                  (np.zeros(4), np.full(4, np.nan))):
        ctrl = make_pipeline(cfg)
        ctrl.reset(steer, *rates)
        assert ctrl.at_rest and ctrl.rho == 0.0
        assert np.array_equal(ctrl.last.steer, steer)


def test_measured_motion_keeps_the_rates_within_the_limits():
    steer = np.zeros(4)
    m = measured_motion(CFG, steer, np.zeros(4), np.full(4, 10.0 * LIM.drive_rate))
    assert m is not None and m.rho > 0.0 and m.phi == pytest.approx(0.0)
    assert np.abs(m.command.drive_rate).max() == LIM.drive_rate
    assert measured_motion(CFG, steer, np.zeros(4), np.full(4, 1e-9)) is None   # rest
