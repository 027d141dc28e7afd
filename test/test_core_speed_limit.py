"""``pipeline.limits.speed_limit_at`` (scalar, for one direction) is ``speed_limit`` exactly."""

from cob_mpc_base.config import default_config
from cob_mpc_base.pipeline.limits import limit_twist, speed_limit, speed_limit_at
import numpy as np

CFG = default_config()


def test_scalar_speed_limit_is_the_vectorised_one():
    rng = np.random.default_rng(8)
    phi = np.concatenate([rng.uniform(-7.0, 7.0, 3000), np.linspace(-np.pi, np.pi, 91)])
    theta = np.concatenate([rng.uniform(-1.6, 1.6, 3000), np.zeros(91)])
    want = speed_limit(CFG, phi, theta)
    got = np.array([speed_limit_at(CFG, p, t) for p, t in zip(phi.tolist(), theta.tolist())])
    assert np.array_equal(got, want)


def test_limit_twist_keeps_direction_and_limits():
    (vx, vy, w), limited = limit_twist(CFG, (50.0, 0.0, 0.0))
    assert limited and 0.0 < vx < 50.0 and vy == 0.0 and w == 0.0
    assert limit_twist(CFG, (0.1, 0.0, 0.0)) == ((0.1, 0.0, 0.0), False)
