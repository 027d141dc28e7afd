"""
The controllers by name: the one place that maps a ``controller`` parameter to its class.

The names themselves are the ``controller`` parameter's choices (``config.CONTROLLERS``);
this module adds what each name builds.
"""

from typing import Optional

from .base import IcmController
from .mpc.controller import Mpc
from .pf import PotentialField
from .route.follower import RouteMpc
from ..config import Config


def make_icm_controller(cfg: Config, name: Optional[str] = None) -> IcmController:
    """Return the ICM controller named by ``name`` (default cfg.controller)."""
    name = name or cfg.controller
    if name == 'pf':
        return PotentialField(cfg)
    if name in ('mpc', 'mpc_paper'):
        ctrl = Mpc(cfg, paper=(name == 'mpc_paper'))
    elif name == 'mpc_route':
        ctrl = RouteMpc(cfg)
    else:
        raise ValueError(f'unknown controller {name!r}')
    if name != 'mpc_paper' and cfg.mpc.steer_rate_budget > 0:
        # the paper's method stays as published; ours knows how fast the wheels may steer
        ctrl.steer_rate_budget = cfg.mpc.steer_rate_budget
    return ctrl
