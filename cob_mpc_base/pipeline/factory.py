"""
The pipeline of a controller name: the one place that says what ``controller`` builds.

The ICM controllers (``pf``, ``mpc``, ``mpc_paper``, ``mpc_route``) run inside
``BaseController`` (limiter, equivalent target, ICM controller, rho filter, coordinated
desaturation, inverse kinematics); ``per_wheel`` is a pipeline of its own
(``PerWheelController``). Both have the same interface.
"""

from typing import Optional, Sequence, Union

from .controller import BaseController
from .per_wheel import PerWheelController
from ..config import Config

Pipeline = Union[BaseController, PerWheelController]
PER_WHEEL = 'per_wheel'


def make_pipeline(cfg: Config, steer: Optional[Sequence[float]] = None,
                  name: Optional[str] = None) -> Pipeline:
    """Return the pipeline of controller ``name`` (default cfg.controller), at rest."""
    if name is not None and name != cfg.controller:
        cfg = cfg.replace(controller=name)
    if cfg.controller == PER_WHEEL:
        return PerWheelController(cfg, steer)
    return BaseController(cfg, steer)


def check_controller(cfg: Config, name: Optional[str] = None) -> None:
    """
    Build what controller ``name`` (default cfg.controller) needs once; raise if it cannot.

    For the ICM controllers this builds the controller itself (and what it keeps per
    process, e.g. the route planner's table); ``per_wheel`` needs nothing.
    """
    name = name or cfg.controller
    if name == PER_WHEEL:
        return
    from ..icm.registry import make_icm_controller
    make_icm_controller(cfg, name)


def same_kind(ctrl: Pipeline, cfg: Config) -> bool:
    """Tell whether ``ctrl`` can take ``cfg`` by ``set_config`` (no new pipeline needed)."""
    return isinstance(ctrl, PerWheelController) == (cfg.controller == PER_WHEEL)


def reconfigure(ctrl: Pipeline, cfg: Config) -> Pipeline:
    """
    Apply a new configuration; return the pipeline to use from now on.

    Within one kind the state is kept (``set_config``). Between ``per_wheel`` and an ICM
    controller a new pipeline is built, at rest, from the last steer setpoints: callers
    switch kinds only while the base is at rest (the node refuses it otherwise).
    """
    if same_kind(ctrl, cfg):
        ctrl.set_config(cfg)
        return ctrl
    return make_pipeline(cfg, ctrl.last.steer)
