"""
The controllers by name: the one place that maps a ``controller`` parameter to its class.

The names themselves are the ``controller`` parameter's choices (``config.CONTROLLERS``);
this module adds what each name builds.
"""

from typing import Optional

from .base import IcmController
from .mpc.controller import Mpc
from .pf import PotentialField
from .route.follower import ROUTE_STEER_RATE, RouteMpc
from ..config import Config

ROUTE_STEER_LIMIT = 1.8   # rad/s: the route's own steering limit, within the budget


def make_icm_controller(cfg: Config, name: Optional[str] = None) -> IcmController:
    """Return the ICM controller named by ``name`` (default cfg.controller)."""
    name = name or cfg.controller
    if name == 'pf':
        return with_budget(cfg, name, PotentialField(cfg))
    if name in ('mpc', 'mpc_paper'):
        ctrl = Mpc(cfg, paper=(name == 'mpc_paper'))
    elif name == 'mpc_route':
        ctrl = RouteMpc(cfg, steer_rate=route_steer_rate(cfg))
    elif name == 'per_wheel':
        raise ValueError('per_wheel is not an ICM controller: build it with '
                         'pipeline.factory.make_pipeline')
    else:
        raise ValueError(f'unknown controller {name!r}')
    return with_budget(cfg, name, ctrl)


def route_steer_rate(cfg: Config) -> float:
    """
    Return the steering rate the route is planned at [rad/s].

    Its own rate (``ROUTE_STEER_RATE``), or the steering budget where that is lower: the
    route never plans a steering the budget would then have to slow down.
    """
    if cfg.steer_rate_budget > 0:
        return min(ROUTE_STEER_RATE, cfg.steer_rate_budget)
    return ROUTE_STEER_RATE


def route_steer_limit(cfg: Config) -> float:
    """
    Return the steering rate the route is held to by the desaturation [rad/s].

    ``ROUTE_STEER_LIMIT`` or the budget, whichever is lower (only with a budget: 0 = off
    stays off). It lies a little below the rate the route is planned at
    (``route_steer_rate``): the desaturation slows the motion only where a wheel would
    steer faster (the catch-up of a moving target, a held target's approach past a
    singular point), while the plan keeps its pace everywhere else; planning at the
    limit itself costs more tracking for the same peaks.
    """
    return min(ROUTE_STEER_LIMIT, cfg.steer_rate_budget)


def with_budget(cfg: Config, name: str, ctrl: IcmController) -> IcmController:
    """
    Give ``ctrl`` the configured steering budget (``steer_rate_budget``, 0 = none).

    The same budget for pf, mpc and mpc_route, so that they are compared at the same
    steering rate (``mpc_route`` within it to its own ``route_steer_limit``); the
    paper's method stays as published, without it.
    """
    if name != 'mpc_paper' and cfg.steer_rate_budget > 0:
        ctrl.steer_rate_budget = cfg.steer_rate_budget
        if name == 'mpc_route':
            ctrl.steer_rate_budget = route_steer_limit(cfg)
    return ctrl
