#!/usr/bin/env python3
"""
The route's planning rate against the steering budget: ``cob_mpc_compare`` with a rule.

Runs ``cob_mpc_compare`` (all its arguments) with the route planned at one of:
``min`` (the default: min(2.0 rad/s, budget)), ``budget`` (at the budget itself) or
``share:F`` (F x budget). With ``--budgets`` it gives the trade-off of each rule. The
route is still held to its steering limit (``registry.ROUTE_STEER_LIMIT``, or the budget
where that is lower) whatever it plans at; ``bench/commands.py --route-limit L`` varies that.

    python bench/route_rate.py min --budgets 1,2,3,3.6 --controllers pf,mpc_route --out DIR
    python bench/route_rate.py budget --budgets 1,2,3,3.6 --controllers pf,mpc_route --out DIR
"""

import sys

from cob_mpc_base.icm import registry
from cob_mpc_base.tools.compare import main


def rule(name: str):
    """Return the route steer rate rule of ``name`` (cfg -> rad/s)."""
    own = registry.ROUTE_STEER_RATE
    if name == 'min':
        return registry.route_steer_rate
    if name == 'budget':
        return lambda cfg: cfg.steer_rate_budget if cfg.steer_rate_budget > 0 else own
    if name.startswith('share:'):
        f = float(name.split(':', 1)[1])
        return lambda cfg: f * cfg.steer_rate_budget if cfg.steer_rate_budget > 0 else own
    raise SystemExit(f'unknown rule {name!r}: min, budget or share:F')


if __name__ == '__main__':
    if len(sys.argv) < 2:
        raise SystemExit(__doc__)
    registry.route_steer_rate = rule(sys.argv[1])
    sys.exit(main(sys.argv[2:]))
