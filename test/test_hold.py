"""
Control that holds on moving and noisy commands, closed loop through ``sim.simulate``.

The reference sweep: the direction of travel phi swept from 0 to 2 pi at theta = 0.79 (through
the row of singular points at pi/4), 0.3 m/s, +-0.01 rad of uniform jitter on phi and theta at
50 Hz, 8 s, then 1 s of zero twist. Oracles are closed forms: the steering budget, the
potential field's clearance in the same run, the period, the current phi.
"""

import math
import random

from cob_mpc_base.config import default_config
from cob_mpc_base.evaluation import metrics
from cob_mpc_base.model.twist_space import from_sph
from cob_mpc_base.sim.closed_loop import simulate
import numpy as np
import pytest

CFG = default_config()
RATE = 50.0
NOISE = 0.01


def sweep_events(theta=0.79, rho=0.3, secs=8.0, seed=1_000_003):
    """Return the events of the reference sweep and its duration."""
    rng = random.Random(seed)
    n = int(round(secs * RATE))
    events = []
    for k in range(n):
        phi = 2.0 * math.pi * k / (n - 1)
        tw = from_sph(rho, phi + rng.uniform(-NOISE, NOISE),
                      theta + rng.uniform(-NOISE, NOISE), CFG.geometry.d_max)
        events.append((k / RATE, tuple(float(v) for v in tw)))
    events += [((n + k) / RATE, (0.0, 0.0, 0.0)) for k in range(int(RATE))]
    return events, (n + RATE) / RATE


_RUNS = {}


def sweep_run(name):
    """Return the log of the reference sweep for controller ``name`` (run once)."""
    if name not in _RUNS:
        events, duration = sweep_events()
        _RUNS[name] = simulate(CFG, events, duration, controller=name)
    return _RUNS[name]


@pytest.mark.parametrize('name', ['mpc', 'mpc_route'])
def test_sweep_keeps_the_steering_budget(name):
    log = sweep_run(name)
    budget = CFG.mpc.steer_rate_budget
    assert np.isfinite(log.steer_rate).all()
    assert np.abs(log.steer_rate).max() <= 1.1 * budget
    assert metrics.limit_violations(log) == 0
