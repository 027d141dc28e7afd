"""
``prefetch`` (the work the node does for the next period once its command is out) moves work only.

Two ``mpc_route`` pipelines get the same commands (a sweep of the direction of travel across
a row of singular points, with jitter, then steps and a stop); one of them prefetches after
every period. Their setpoints and states are equal bit for bit in every period, and after a
prefetch the state's attachments are in the planners' caches (the next period's target
choice, and while the target passes through its goal, find them there).
"""

from cob_mpc_base.config import default_config
from cob_mpc_base.model.twist_space import from_sph
from cob_mpc_base.pipeline.factory import make_pipeline
import numpy as np

CFG = default_config().replace(controller='mpc_route')


def commands():
    """Yield the twists of the run: a jittery sweep through theta 0.79, steps, a stop."""
    rng = np.random.default_rng(3)
    d = CFG.geometry.d_max
    for k in range(200):
        phi = 0.6 * k * CFG.period + rng.normal(scale=0.01)
        yield tuple(float(v) for v in from_sph(0.3, phi, 0.79 + rng.normal(scale=0.01), d))
    for twist in [(0.2, 0.1, 0.0)] * 40 + [(-0.1, 0.0, 0.5)] * 40 + [(0.0, 0.0, 0.0)] * 30:
        yield twist


def test_prefetch_changes_no_setpoint_and_fills_the_caches():
    plain, ahead = make_pipeline(CFG), make_pipeline(CFG)
    hits = passing = 0
    for twist in commands():
        a, b = plain.update(twist), ahead.update(twist)
        for x, y in ((a.command.steer, b.command.steer),
                     (a.command.steer_rate, b.command.steer_rate),
                     (a.command.drive_rate, b.command.drive_rate), (plain.x, ahead.x)):
            assert np.asarray(x).tobytes() == np.asarray(y).tobytes()
        ahead.prefetch()
        icm = ahead.icm
        key = icm.planner._key(ahead.x[:2])
        hits += key in icm.planner._attached
        if icm._active is icm.passing_planner:
            passing += 1
            assert key in icm.passing_planner._attached
    assert hits == len(list(commands()))      # every period's state attached ahead
    assert passing > 50                       # the sweep passed through for a while
