"""Base-space speed and acceleration limits of the command (no ROS, and in the pipeline)."""

import math

from cob_mpc_base.config import default_config
from cob_mpc_base.model.kinematics import forward
from cob_mpc_base.model.twist_space import to_sph
from cob_mpc_base.pipeline.base_limits import (BaseLimits, limit_acceleration,
                                               limit_base_twist, limit_speed)
from cob_mpc_base.pipeline.factory import make_pipeline
import numpy as np
import pytest


def test_speed_limits_keep_the_direction():
    lim = BaseLimits(0.2, 0.5, 0.0, 0.0)
    v = limit_speed(lim, (0.4, 0.3, 1.0))           # |v| 0.5 -> x0.4, |w| 1.0 -> x0.5
    assert v == pytest.approx((0.16, 0.12, 0.4))
    assert limit_speed(lim, (0.1, 0.0, 0.2)) == (0.1, 0.0, 0.2)
    assert limit_speed(BaseLimits(0.0, 0.5), (3.0, 0.0, 1.0)) == pytest.approx((1.5, 0, 0.5))


def test_acceleration_limits_scale_the_change():
    lim = BaseLimits(0.0, 0.0, 0.5, 1.0, period=0.02)
    v = limit_acceleration(lim, (0.3, 0.4, 0.0), (0.0, 0.0, 0.0))
    assert math.hypot(v[0], v[1]) == pytest.approx(0.01)        # 0.5 m/s^2 x 20 ms
    assert v[0] / v[1] == pytest.approx(0.75)                   # direction kept from rest
    v = limit_acceleration(lim, (0.0, 0.0, 1.0), (0.0, 0.0, 0.5))
    assert v == pytest.approx((0.0, 0.0, 0.52))
    assert limit_acceleration(lim, (0.1, 0.0, 0.5), (0.1, 0.0, 0.49)) == (0.1, 0.0, 0.5)


def test_no_limit_passes_the_same_object():
    cmd = (5.0, 1.0, 3.0)
    assert limit_base_twist(BaseLimits(), cmd, (0.0, 0.0, 0.0)) is cmd


def run(cfg, cmd, seconds):
    ctrl = make_pipeline(cfg)
    out = []
    for _ in range(int(round(seconds / cfg.period))):
        c = ctrl.update(cmd).command
        out.append(forward(cfg.geometry, c.steer, c.steer_rate, c.drive_rate)[0])
    return np.array(out)


@pytest.mark.parametrize('controller', ['mpc', 'per_wheel'])
def test_in_the_pipeline_commanded_motion_keeps_the_limits_and_direction(controller):
    cfg = default_config().replace(max_linear_velocity=0.2, max_angular_velocity=0.5,
                                   controller=controller)
    cmd = (0.4, 0.3, 1.0)
    tw = run(cfg, cmd, 3.0)
    # per_wheel's wheels are not on one rigid motion while they turn (no coordination): the
    # least-squares twist of that transient is not the command; once they agree it is
    moving = tw[50:] if controller == 'per_wheel' else tw
    assert np.hypot(moving[:, 0], moving[:, 1]).max() <= 0.2 * (1 + 1e-6)
    assert np.abs(moving[:, 2]).max() <= 0.5 * (1 + 1e-6)
    end = tw[-10:].mean(axis=0)
    assert end == pytest.approx((0.16, 0.12, 0.4), abs=5e-3)
    d = cfg.geometry.d_max
    _, p0, t0 = to_sph(*cmd, d)
    _, p1, t1 = to_sph(*end, d)
    assert abs(p1 - p0) < 0.01 and abs(t1 - t0) < 0.01


@pytest.mark.parametrize('controller', ['pf', 'per_wheel'])
def test_in_the_pipeline_acceleration_limit(controller):
    base = default_config().replace(controller=controller)
    cfg = base.replace(max_linear_acceleration=0.25)
    tw = run(cfg, (0.5, 0.0, 0.0), 3.0)
    acc = np.abs(np.diff(tw[:, 0])) / cfg.period
    assert acc.max() <= 0.25 * 1.05
    assert tw[-1, 0] == pytest.approx(0.5, abs=0.03)            # 2 s ramp + filter lag
    free = run(base, (0.5, 0.0, 0.0), 3.0)
    assert (np.abs(np.diff(free[:, 0])) / cfg.period).max() > 0.6     # without: faster
