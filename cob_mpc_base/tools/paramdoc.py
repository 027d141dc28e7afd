"""
Print the parameter tables of the README from the one parameter table in config.py.

    python -m cob_mpc_base.tools.paramdoc

The README's tables are this output; a test checks they still agree.
"""

import math
import sys
from typing import List

from cob_mpc_base.config import PARAMS, ParamSpec


def _fmt(v) -> str:
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        return str(int(v)) if v.is_integer() and abs(v) < 1e10 else f'{v:g}'
    if isinstance(v, (list, tuple)):
        return '[' + ', '.join(_fmt(x) for x in v) + ']'
    return str(v)


def _range(p: ParamSpec) -> str:
    if p.choices:
        return ' / '.join(p.choices)
    if p.lo is None and p.hi is None:
        return ''
    lo = '-inf' if p.lo is None or math.isinf(p.lo) else _fmt(float(p.lo))
    hi = 'inf' if p.hi is None or math.isinf(p.hi) else _fmt(float(p.hi))
    return ('(' if p.lo_open else '[') + f'{lo}, {hi}]'


def table(specs) -> str:
    """Return a markdown table of parameter specs."""
    lines: List[str] = ['| parameter | default | range | description |',
                        '|---|---|---|---|']
    for p in specs:
        ro = ' (read-only)' if p.read_only else ''
        lines.append(f'| `{p.name}` | `{_fmt(p.default)}` | {_range(p)} | '
                     f'{p.description}{ro} |')
    return '\n'.join(lines) + '\n'


def markdown() -> str:
    """Return the README's tables: core parameters, then each node's own."""
    from cob_mpc_base.ros import controller_node, plant_node
    return ('Core parameters (both nodes; geometry read-only):\n\n' + table(PARAMS) +
            '\n`mpc_controller` only:\n\n' + table(controller_node.OWN_PARAMS) +
            '\n`mock_plant` only:\n\n' + table(plant_node.OWN_PARAMS))


def main() -> int:
    """Print the tables."""
    sys.stdout.write(markdown())
    return 0


if __name__ == '__main__':
    sys.exit(main())
