"""
The rho filter and the step context the pipeline hands the ICM controllers.

Oracles: the filter's ODE m rho'' = k (goal - rho) - c rho' stepped by semi-implicit Euler,
written out here; its prediction against the step run again and again; the context read
back against the pipeline's own state before the step; the potential field and the plain
MPC run side by side with and without a context; the faded radius in closed form.
"""

from cob_mpc_base.config import default_config
from cob_mpc_base.icm.base import StepContext
from cob_mpc_base.icm.mpc.controller import Mpc
from cob_mpc_base.icm.pf import PotentialField
from cob_mpc_base.icm.potentials import faded_radii
from cob_mpc_base.icm.route import follower
from cob_mpc_base.icm.route.follower import RouteMpc
from cob_mpc_base.model.rho_filter import RhoDynamics
from cob_mpc_base.pipeline.controller import BaseController
import numpy as np
import pytest

CFG = default_config()


def test_step_is_semi_implicit_euler():
    f = CFG.rho_filter
    dyn = RhoDynamics(f, 0.02)
    rng = np.random.default_rng(1)
    for rho, rho_dot, goal in rng.normal(size=(200, 3)).tolist():
        acc = (f.stiffness * (goal - rho) - f.damping * rho_dot) / f.mass
        rd = rho_dot + 0.02 * acc
        assert dyn.step(rho, rho_dot, goal) == (rho + 0.02 * rd, rd)


def test_filter_brings_rho_to_its_goal():
    dyn = RhoDynamics.of(CFG)
    rho, rho_dot = 0.0, 0.0
    for _ in range(250):                                 # 5 s
        rho, rho_dot = dyn.step(rho, rho_dot, 0.7)
    assert abs(rho - 0.7) < 1e-6 and abs(rho_dot) < 1e-5


def test_prediction_is_the_step_run_towards_the_goal():
    dyn = RhoDynamics.of(CFG)
    rng = np.random.default_rng(2)
    for _ in range(20):
        rho, rho_dot, goal = rng.normal(size=3).tolist()
        pred = dyn.prediction(rho, rho_dot, goal, 100)
        assert pred.shape == (2, 101)
        assert np.allclose(pred[0], np.arange(101) * CFG.period, rtol=0, atol=1e-15)
        r, rd, want = rho, rho_dot, [abs(rho)]
        for _ in range(100):
            r, rd = dyn.step(r, rd, goal)
            want.append(abs(r))
        assert np.allclose(pred[1], want, rtol=0, atol=1e-12)


def test_filter_is_one_object_per_setting():
    assert RhoDynamics.of(CFG) is RhoDynamics.of(CFG.replace(controller='pf'))
    other = RhoDynamics.of(CFG.replace(period=0.01))
    assert other is not RhoDynamics.of(CFG) and other.dt == 0.01


class _Recording(RouteMpc):
    """The route MPC, keeping the context of every step."""

    def __init__(self, cfg):
        super().__init__(cfg)
        self.seen = []

    def step(self, x, target, context=None):
        self.seen.append(context)
        return super().step(x, target, context)


def test_pipeline_hands_its_rho_to_the_controller():
    bc = BaseController(CFG)
    bc.icm = _Recording(CFG)
    bc.align_goal = None
    for k in range(60):
        before = (bc.rho, bc.rho_dot)
        out = bc.update((0.3, 0.1, 0.2 if k < 30 else -0.4))
        ctx = bc.icm.seen[-1]
        assert isinstance(ctx, StepContext)
        assert (ctx.rho, ctx.rho_dot) == before and ctx.rho_goal == float(out.target[2])
        assert ctx.rho_filter is RhoDynamics.of(CFG)
    assert len(bc.icm.seen) == 60 and bc.icm.seen[-1].rho != 0.0


def test_route_predicts_rho_with_the_pipelines_filter():
    ctx = StepContext(rho=0.1, rho_dot=0.5, rho_goal=0.6, rho_filter=RhoDynamics.of(CFG))
    want = ctx.rho_filter.prediction(0.1, 0.5, 0.6, follower.RHO_STEPS)
    assert np.array_equal(RouteMpc._rho_prediction(ctx), want)
    assert RouteMpc._rho_prediction(None) is None


@pytest.mark.parametrize('make', [PotentialField, Mpc])
def test_other_controllers_ignore_the_context(make):
    ctx = StepContext(rho=0.4, rho_dot=-1.0, rho_goal=0.0, rho_filter=RhoDynamics.of(CFG))
    a, b = make(CFG), make(CFG)
    x = np.array([0.1, 0.2, 0.0, 0.0])
    y = x.copy()
    for _ in range(20):
        ra, rb = a.step(x, np.array([1.0, 0.5]), context=ctx), b.step(y, np.array([1.0, 0.5]))
        assert np.array_equal(ra.x_next, rb.x_next) and ra.cost == rb.cost
        x, y = ra.x_next, rb.x_next


def test_faded_radii():
    r = faded_radii(0.5, np.array([0.0, 0.3, 1.0, 3.0]), 1.0)
    assert r.tolist() == [0.0, 0.15, 0.5, 0.5]
