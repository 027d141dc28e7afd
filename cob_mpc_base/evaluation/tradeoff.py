"""
The steering budget's trade-off: what each controller buys with the steering it may use.

Every controller that plans with a budget (``pf``, ``mpc``, ``mpc_route``) is run on the same
commands at each budget; those that do not (``mpc_paper``, ``per_wheel``) once, as
reference points. Per controller and budget: the max steer rate it reached, its slowest
time to target (held targets only) and its tracking RMS. ``tradeoff.json`` holds the
numbers, ``tradeoff.png`` draws max steer rate against the slowest time to target and
against the tracking RMS, one line per controller through its budgets.
"""

import math
from typing import Callable, Dict, List, Optional, Sequence

from .commands import CommandRun
from .metrics import figures
from ..config import Config

BUDGETED = ('pf', 'mpc', 'mpc_route')         # the controllers the budget applies to
KEYS = ('max_steer_rate', 'p99_steer_rate', 'reversals', 'min_clearance', 'fighting_max',
        'tracking_rms', 'limit_violations', 'nonfinite', 'guarded', 'steer_jerk_rms')


def parse_budget(text: str) -> float:
    """Return a budget [rad/s] from ``B`` or ``none`` (0: off); ValueError if neither."""
    t = str(text).strip().lower()
    if t in ('none', 'off', '0', '0.0'):
        return 0.0
    v = float(t)
    if not math.isfinite(v) or v < 0.0 or v > 1000.0:
        raise ValueError(f'a budget must be none or a number in [0, 1000] rad/s (got {text!r})')
    return v


def slowest(times: Sequence[Optional[float]]) -> Optional[float]:
    """Return the slowest time to target, None when there are none or one is not reached."""
    if not times or any(t is None for t in times):
        return None
    return max(float(t) for t in times)


def point(fig: Dict, budget: Optional[float]) -> Dict[str, object]:
    """Return one trade-off point: the budget and the figures it is drawn with."""
    out: Dict[str, object] = {'budget': budget,
                              'slowest_time_to_target': slowest(fig['time_to_targets']),
                              'time_to_targets': fig['time_to_targets']}
    out.update({k: fig[k] for k in KEYS})
    return out


def sweep_budgets(cfg: Config, run: CommandRun, names: Sequence[str],
                  budgets: Sequence[float],
                  say: Callable[[str], None] = lambda s: None,
                  plant_model: str = 'kinematic') -> Dict[str, object]:
    """Run ``names`` on ``run`` at every budget on ``plant_model``; return the document."""
    from ..sim.closed_loop import simulate
    events, switches, targets = run.sim_inputs()
    out: Dict[str, List[Dict[str, object]]] = {}
    for name in names:
        plans = budgets if name in BUDGETED else [None]
        rows = []
        for b in plans:
            c = cfg if b is None else cfg.replace(steer_rate_budget=float(b))
            log = simulate(c, events, duration=run.duration, controller=name,
                           plant_model=plant_model)
            rows.append(point(figures(log, switches, targets), None if not b else float(b)))
            say(f'  {name} at budget {"-" if b is None else (b or "none")}: max steer rate '
                f'{rows[-1]["max_steer_rate"]:.3f} rad/s')
        out[name] = rows
    return {'run': run.to_json(), 'plant': plant_model,
            'budgets': [float(b) or None for b in budgets],
            'budgeted': [n for n in names if n in BUDGETED], 'controllers': out}


def table(doc: Dict[str, object]) -> str:
    """Return the trade-off in Markdown: one row per controller and budget."""
    lines = ['| controller | budget [rad/s] | max steer rate [rad/s] | slowest target [s] | '
             'tracking rms [m/s] | reversals | fighting max [mm/s] |',
             '|---|---|---|---|---|---|---|']
    for name, rows in doc['controllers'].items():
        for r in rows:
            b = 'none' if r['budget'] is None else f"{r['budget']:g}"
            if name not in doc['budgeted']:
                b = '(not used)'
            t = '-' if r['slowest_time_to_target'] is None else \
                f"{r['slowest_time_to_target']:.2f}"
            lines.append(f"| `{name}` | {b} | {r['max_steer_rate']:.3f} | {t} | "
                         f"{r['tracking_rms']:.4f} | {r['reversals']} | "
                         f"{1e3 * r['fighting_max']:.1f} |")
    return '\n'.join(lines) + '\n'


def plot_tradeoff(doc: Dict[str, object], path: str, title: str = '') -> str:
    """Draw max steer rate against slowest time to target and tracking RMS into a PNG."""
    from .plots import _figure, _style
    fig = _figure(13, 5.2)
    axes = [fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)]
    panels = (('slowest_time_to_target', 'slowest time to target [s]'),
              ('tracking_rms', 'tracking RMS [m/s]'))
    for i, (name, rows) in enumerate(doc['controllers'].items()):
        colour, style, label = _style(name, i)
        for ax, (key, _) in zip(axes, panels):
            pts = sorted(((r['max_steer_rate'], r[key], r['budget']) for r in rows
                          if r[key] is not None),
                         key=lambda q: math.inf if q[2] is None else q[2])
            if not pts:
                continue
            x, y = [p[0] for p in pts], [p[1] for p in pts]
            if name in doc['budgeted']:
                ax.plot(x, y, style, marker='o', color=colour, lw=1.6, label=label)
                for xx, yy, b in pts:
                    ax.annotate('none' if b is None else f'{b:g}', (xx, yy), fontsize=7,
                                color=colour, xytext=(3, 3), textcoords='offset points')
            else:
                ax.plot(x, y, marker='s', ls='none', color=colour, ms=7,
                        label=label + ' (no budget)')
    for ax, (key, lab) in zip(axes, panels):
        ax.set_xlabel('max steer rate reached [rad/s]')
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    axes[0].set_title('(a) speed bought with steering (labels: budget [rad/s]; a target not '
                      'reached leaves its point out)', fontsize=10)
    axes[1].set_title('(b) tracking bought with steering', fontsize=10)
    axes[1].legend(loc='best', fontsize=8)
    fig.suptitle(title or 'steering budget trade-off', fontsize=12, fontweight='bold')
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    fig.savefig(path)
    return path
