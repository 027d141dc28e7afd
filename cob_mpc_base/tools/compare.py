"""
cob_mpc_compare: the controllers side by side on the same commands, in the simulated plant.

Runs each controller (``pf``, ``mpc``, ``mpc_paper``, ``mpc_route`` and the per-wheel
baseline ``per_wheel``) through the deterministic closed loop (``sim.simulate``:
controller at 50 Hz, plant at 100 Hz with limits, 10 ms delay and coupling) on the same
commands, at the same steering budget, prints the figures side by side with the ratios
against PF, checks the bounds and writes ``DIR/compare.json``, ``DIR/compare.png`` and
``DIR/compare.md`` (the table for a README). The commands: held targets (the built-in
scenario, a random variant, a scenario file), moving ones (``--kind sweep|noisy|teleop``,
an events file) or a bag's. ``--budgets`` sweeps the steering budget instead and writes
``DIR/tradeoff.json``, ``DIR/tradeoff.md`` and ``DIR/tradeoff.png``.

    cob_mpc_compare --out DIR [--scenario FILE | --bag DIR [--topic T] |
                               --kind steps|sweep|noisy|teleop] [--seed N]
                    [--controllers pf,mpc,...] [--budget B|none | --budgets B1,B2,...]

Exit status: 0 when it ran (whatever the figures; ``--check`` makes failed bounds exit 1),
2 for bad arguments, a bad scenario file or an unavailable controller that was asked for.
"""

import argparse
import dataclasses
import json
import math
import os
import platform
import sys
import time
from typing import Dict, List, Optional, Sequence

from ..config import CONTROLLERS, load_config, ParamError
from ..evaluation import commands as cm
from ..evaluation import scenarios as sc
from ..evaluation.metrics import figures
from ..evaluation.physics import PHYSICS_KEYS
from ..model.mujoco.plant import PLANT_MODELS

BASELINE = 'pf'        # the controller the others are measured against
# the baseline first, then the others by name
DEFAULT_CONTROLLERS = (BASELINE,) + tuple(sorted(c for c in CONTROLLERS if c != BASELINE))
# MPC settings left out of compare.json (pmp_step only for the paper's solver)
MPC_UNLISTED = ('steer_rate_budget', 'pmp_step', 'tolerance')
FIGURE_KEYS = ('time_to_targets', 'max_steer_rate', 'p99_steer_rate', 'reversals',
               'min_clearance', 'fighting_max', 'fighting_rms', 'limit_violations',
               'nonfinite', 'tracking_rms', 'guarded', 'steer_jerk_rms')
RATIO_KEYS = ('max_steer_rate', 'p99_steer_rate', 'reversals', 'fighting_max', 'fighting_rms',
              'tracking_rms')
# the paper's claim: what the default MPC must reach against PF on the same scenario
BOUNDS = {'time_ratio': 1.2, 'steer_ratio': 0.85, 'reversal_ratio': 0.5,
          'fighting_max': 0.005}


def available(cfg, name: str) -> Optional[str]:
    """Return None when controller ``name`` can be built, else why not."""
    from ..pipeline.factory import check_controller
    try:
        check_controller(cfg.replace(controller=name), name)
    except (ImportError, AttributeError, NotImplementedError) as e:
        return f'{type(e).__name__}: {e}'
    return None


def settings_of(cfg, name: str) -> Dict[str, object]:
    """Return the settings that make controller ``name`` what it is (for compare.json)."""
    budget = cfg.steer_rate_budget if cfg.steer_rate_budget > 0 else None
    if name == 'per_wheel':
        lim = cfg.limits
        return {'steer_rate_budget': None, 'max_steer_rate': lim.steer_rate,
                'max_steer_acc': lim.steer_acc, 'max_drive_rate': lim.drive_rate,
                'max_drive_acc': lim.drive_acc}
    if name == BASELINE:
        return dict(dataclasses.asdict(cfg.pf), steer_rate_budget=budget)
    out = {k: v for k, v in dataclasses.asdict(cfg.mpc).items() if k not in MPC_UNLISTED}
    out['steer_rate_budget'] = budget
    if name == 'mpc_paper':
        out.update(solver='pmp', pmp_step=cfg.mpc.pmp_step, steer_rate_budget=None,
                   paper_iterations=cfg.mpc.paper_iterations)
    return out


def ratio(a, b) -> Optional[float]:
    """Return a / b rounded, None when either is missing or b is 0."""
    if a is None or b is None or not b or not math.isfinite(b):
        return None
    return round(float(a) / float(b), 3)


def ratios(fig: Dict, base: Dict) -> Dict[str, object]:
    """Return the ratios of a controller's figures against PF's."""
    out: Dict[str, object] = {k: ratio(fig[k], base[k]) for k in RATIO_KEYS}
    out['time_to_targets'] = [ratio(a, b) for a, b in zip(fig['time_to_targets'],
                                                          base['time_to_targets'])]
    return out


def check_bounds(fig: Dict, base: Optional[Dict]) -> Dict[str, object]:
    """
    Return the paper-claim bounds for one controller: each as {'ok': bool, 'value': ...}.

    Absolute: limit_violations = 0, nonfinite = 0, fighting_max <= 0.005 m/s. Against PF
    (when it ran): every target reached, each in <= 1.2 x PF's time (a target PF did not
    reach cannot be compared and fails the check: the scenario is then unfit),
    max_steer_rate <= 0.85 x PF's, reversals <= 0.5 x PF's.
    """
    out: Dict[str, object] = {
        'limit_violations': {'ok': fig['limit_violations'] == 0,
                             'value': fig['limit_violations'], 'bound': 0},
        'nonfinite': {'ok': fig['nonfinite'] == 0, 'value': fig['nonfinite'], 'bound': 0},
        'fighting_max': {'ok': fig['fighting_max'] <= BOUNDS['fighting_max'],
                         'value': fig['fighting_max'], 'bound': BOUNDS['fighting_max']},
    }
    if base is None:
        return out
    times = [ratio(a, b) for a, b in zip(fig['time_to_targets'], base['time_to_targets'])]
    out['time_to_targets'] = {
        'ok': bool(times) and all(r is not None and r <= BOUNDS['time_ratio'] for r in times),
        'value': times, 'bound': BOUNDS['time_ratio']}
    sr = ratio(fig['max_steer_rate'], base['max_steer_rate'])
    out['max_steer_rate'] = {'ok': sr is not None and sr <= BOUNDS['steer_ratio'],
                             'value': sr, 'bound': BOUNDS['steer_ratio']}
    rv = ratio(fig['reversals'], base['reversals'])
    if base['reversals'] == 0:
        rv = 0.0 if fig['reversals'] == 0 else None
    out['reversals'] = {'ok': rv is not None and rv <= BOUNDS['reversal_ratio'],
                        'value': rv, 'bound': BOUNDS['reversal_ratio']}
    return out


def machine() -> Dict[str, object]:
    """Return what the figures were measured on (solve times depend on it)."""
    import numpy
    cpu = platform.processor() or ''
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as fh:
            for line in fh:
                if line.startswith('model name'):
                    cpu = line.split(':', 1)[1].strip()
                    break
    except OSError:
        pass
    return {'cpu': cpu, 'cores': os.cpu_count(), 'system': platform.platform(),
            'python': platform.python_version(), 'numpy': numpy.__version__}


def run_one(cfg, scenario, name: str, plant: str = 'kinematic'):
    """
    Simulate one controller on a scenario or command run; return (RunLog, figures, wall s).

    ``scenario``: a held-targets ``Scenario`` or a ``commands.CommandRun``. On the MuJoCo
    plant (``plant='mujoco'``) the figures include the floor figures.
    """
    from ..evaluation.physics import physical_figures
    from ..sim.closed_loop import simulate
    run = cm.from_scenario(scenario) if isinstance(scenario, sc.Scenario) else scenario
    events, switches, targets = run.sim_inputs()
    t0 = time.perf_counter()
    log = simulate(cfg, events, duration=run.duration, controller=name, plant_model=plant)
    wall = time.perf_counter() - t0
    fig = figures(log, switches, targets)
    fig.update(physical_figures(log))
    return log, fig, wall


def _fmt(v) -> str:
    if v is None:
        return '-'
    if isinstance(v, bool):
        return 'yes' if v else 'NO'
    if isinstance(v, float):
        if v == 0:
            return '0'
        return f'{v:.4g}' if abs(v) >= 1e-3 else f'{v:.2e}'
    return str(v)


def table(figs: Dict[str, Dict], base_name: str = BASELINE) -> str:
    """Return the figures side by side, each non-PF controller with its ratio to PF."""
    names = list(figs)
    base = figs.get(base_name)
    cols = []
    for n in names:
        cols.append(n)
        if base is not None and n != base_name:
            cols.append('x' + base_name)
    rows = []
    n_t = max(len(f['time_to_targets']) for f in figs.values())
    keys: List[tuple] = [(f'time_to_target {i + 1} [s]', 'time_to_targets', i)
                         for i in range(n_t)]
    units = {'max_steer_rate': 'rad/s', 'p99_steer_rate': 'rad/s', 'fighting_max': 'm/s',
             'fighting_rms': 'm/s', 'tracking_rms': 'm/s', 'min_clearance': 'r',
             'max_drive_rate': 'rad/s', 'solve_ms_median': 'ms', 'solve_ms_p99': 'ms'}
    units.update({'slip_long_max': 'm/s', 'slip_long_rms': 'm/s', 'slip_lat_max': 'm/s',
                  'slip_lat_rms': 'm/s', 'internal_force_max': 'N', 'internal_force_rms': 'N',
                  'slip_energy': 'J', 'odom_drift': 'm'})
    extra = tuple(k for k in PHYSICS_KEYS if all(k in f for f in figs.values()))
    for k in FIGURE_KEYS[1:] + ('max_drive_rate', 'solve_ms_median', 'solve_ms_p99') + extra:
        keys.append((f'{k} [{units[k]}]' if k in units else k, k, None))
    for label, k, i in keys:
        row = [label]
        for n in names:
            f = figs[n]
            v = f[k] if i is None else (f[k][i] if i < len(f[k]) else None)
            row.append(_fmt(v))
            if base is not None and n != base_name:
                b = base[k] if i is None else (base[k][i] if i < len(base[k]) else None)
                row.append(_fmt(ratio(v, b)) if k in RATIO_KEYS + extra or i is not None
                           else '')
        rows.append(row)
    head = ['figure'] + cols
    widths = [max(len(str(r[c])) for r in rows + [head]) for c in range(len(head))]
    lines = ['  '.join(str(h).ljust(widths[0]) if c == 0 else str(h).rjust(widths[c])
                       for c, h in enumerate(r)) for r in [head] + rows]
    lines.insert(1, '-' * len(lines[0]))
    return '\n'.join(lines)


def markdown_table(figs: Dict[str, Dict], base_name: str = BASELINE) -> str:
    """Return the main figures as a Markdown table, ratios against PF in brackets."""
    names = list(figs)
    base = figs.get(base_name)
    rows = [('time to each target [s]', 'time_to_targets'),
            ('max steer rate [rad/s]', 'max_steer_rate'),
            ('p99 steer rate [rad/s]', 'p99_steer_rate'),
            ('reversals of phi_dot, theta_dot', 'reversals'),
            ('closest approach to a singular point [r]', 'min_clearance'),
            ('fighting max / rms [mm/s]', 'fighting'),
            ('limit violations', 'limit_violations'), ('non-finite setpoints', 'nonfinite'),
            ('periods with a replaced output (guarded)', 'guarded'),
            ('steer acceleration rms [rad/s^2]', 'steer_jerk_rms'),
            ('tracking rms [m/s]', 'tracking_rms')]
    if all('slip_energy' in f for f in figs.values()):
        rows += [('slip long max / rms [mm/s]', 'slip_long'),
                 ('slip lat max / rms [mm/s]', 'slip_lat'),
                 ('internal force max / rms [N]', 'internal_force'),
                 ('slip energy [J]', 'slip_energy'), ('odometry drift [m]', 'odom_drift')]

    def cell(n, key):
        f = figs[n]
        if key == 'time_to_targets':
            return ', '.join('not reached' if v is None else _fmt(v) for v in f[key])
        if key == 'fighting':
            return f"{1e3 * f['fighting_max']:.1f} / {1e3 * f['fighting_rms']:.1f}"
        if key in ('slip_long', 'slip_lat'):
            return f"{1e3 * f[key + '_max']:.2f} / {1e3 * f[key + '_rms']:.2f}"
        if key == 'internal_force':
            return f"{f[key + '_max']:.0f} / {f[key + '_rms']:.0f}"
        if key == 'slip_energy':
            r = ratio(f[key], base[key]) if base is not None and n != base_name else None
            return f'{f[key]:.3g}' + (f' ({_fmt(r)}x)' if r is not None else '')
        text = _fmt(f[key])
        if base is not None and n != base_name and key in RATIO_KEYS:
            r = ratio(f[key], base[key])
            text += f' ({_fmt(r)}x)' if r is not None else ''
        return text
    lines = ['| figure | ' + ' | '.join(f'`{n}`' for n in names) + ' |',
             '|---' * (len(names) + 1) + '|']
    for label, key in rows:
        lines.append(f'| {label} | ' + ' | '.join(cell(n, key) for n in names) + ' |')
    return '\n'.join(lines) + '\n'


# what mpc_route must reach against PF on moving commands, at the same budget
MOVING_BOUNDS = {'steer_ratio': 0.6, 'budget_excess': 1.1, 'reversal_ratio': 1.0,
                 'clearance_ratio': 0.9, 'fighting_max': 0.005, 'tracking_ratio': 1.05}


def check_moving(fig: Dict, base: Optional[Dict], budget: Optional[float],
                 passes_only: bool = False) -> Dict[str, object]:
    """
    Return the moving-command bounds for one controller: each as {'ok', 'value', 'bound'}.

    Absolute: no limit violation, no non-finite setpoint, fighting_max <= 5 mm/s, max
    steer rate <= budget + 10 % (with a budget). Against PF in the same run: max steer
    rate <= 0.6 x, reversals <= 1.0 x, tracking RMS <= 1.05 x and, where the command only
    passes the singular points (``passes_only``: the sweeps), closest approach >= 0.9 x.
    """
    out: Dict[str, object] = {
        'limit_violations': {'ok': fig['limit_violations'] == 0,
                             'value': fig['limit_violations'], 'bound': 0},
        'nonfinite': {'ok': fig['nonfinite'] == 0, 'value': fig['nonfinite'], 'bound': 0},
        'fighting_max': {'ok': fig['fighting_max'] <= MOVING_BOUNDS['fighting_max'],
                         'value': fig['fighting_max'], 'bound': MOVING_BOUNDS['fighting_max']},
    }
    if budget:
        cap = round(MOVING_BOUNDS['budget_excess'] * budget, 4)
        out['within_budget'] = {'ok': fig['max_steer_rate'] <= cap,
                                'value': fig['max_steer_rate'], 'bound': cap}
    if base is None:
        return out
    for key, fkey, bound, up in (('max_steer_rate', 'max_steer_rate', 'steer_ratio', True),
                                 ('reversals', 'reversals', 'reversal_ratio', True),
                                 ('tracking_rms', 'tracking_rms', 'tracking_ratio', True),
                                 ('min_clearance', 'min_clearance', 'clearance_ratio', False)):
        if key == 'min_clearance' and not passes_only:
            continue
        r = ratio(fig[fkey], base[fkey])
        if r is None and not base[fkey]:
            r = 0.0 if not fig[fkey] else None
        ok = r is not None and (r <= MOVING_BOUNDS[bound] if up else r >= MOVING_BOUNDS[bound])
        out[key] = {'ok': ok, 'value': r, 'bound': MOVING_BOUNDS[bound]}
    return out


def parse_args(argv: Optional[Sequence[str]]):
    """Parse the command line."""
    p = argparse.ArgumentParser(
        prog='cob_mpc_compare',
        description='Run the controllers (pf, mpc, mpc_paper, mpc_route, per_wheel) through '
                    'the simulated plant on the same commands; print the figures side by side '
                    'with ratios against PF; write DIR/compare.json and DIR/compare.png (with '
                    '--budgets: DIR/tradeoff.json and DIR/tradeoff.png).',
        epilog='Scenario file: {"targets": [{"twist": [vx, vy, w], "hold_s": 3.0}, ...]} '
               '(m/s, rad/s, base_link; starts at rest; optional "stop_s", default 1.0), or '
               '{"events": [[t, vx, vy, w], ...], "duration": T} (each twist held until the '
               'next, from rest; optional "name"). Without a source: the built-in scenario '
               '(held targets passing close to singular points).')
    p.add_argument('--out', required=True, metavar='DIR', help='output directory')
    src = p.add_mutually_exclusive_group()
    src.add_argument('--scenario', metavar='FILE', help='scenario or events JSON file')
    src.add_argument('--bag', metavar='DIR', help="a bag's velocity commands (rosbag2 or ROS 1)")
    src.add_argument('--kind', choices=cm.KINDS,
                     help='built-in commands: steps (held targets), sweep (phi swept once '
                          'round through a row of singular points), noisy (held targets with '
                          'joystick noise), teleop (synthetic teleoperation); with --seed')
    p.add_argument('--seed', type=int, metavar='N',
                   help='variant N of the kind (same N, same commands; default: the built-in '
                        'scenario for steps, 0 otherwise)')
    p.add_argument('--topic', metavar='T', help='velocity topic of --bag (when it has several)')
    p.add_argument('--controllers', metavar='LIST',
                   help='comma-separated controllers (default: ' + ','.join(DEFAULT_CONTROLLERS)
                        + ', those available); known: ' + ', '.join(CONTROLLERS))
    budget = p.add_mutually_exclusive_group()
    budget.add_argument('--budget', metavar='B|none',
                        help='steering budget [rad/s] of pf, mpc and mpc_route alike (none: '
                             'off; default: the configured steer_rate_budget)')
    budget.add_argument('--budgets', metavar='B1,B2,...',
                        help='sweep the budget: write tradeoff.json and tradeoff.png (max '
                             'steer rate against slowest time to target and tracking RMS)')
    p.add_argument('--config', metavar='YAML',
                   help='parameter file (default: the package config/cob3.yaml)')
    p.add_argument('--plant', choices=PLANT_MODELS, default='kinematic',
                   help='plant model: kinematic (default) or mujoco (physics; adds slip, '
                        'internal force, slip energy and odometry drift to the figures and '
                        'writes DIR/compare_physics.png)')
    p.add_argument('--check', action='store_true',
                   help='exit 1 when a bound is missed (held targets: the default MPC against '
                        'PF; moving commands: mpc_route against PF)')
    p.add_argument('--no-plot', action='store_true', help='skip the PNG')
    p.add_argument('--quiet', action='store_true', help='print the table only')
    args = p.parse_args(argv)
    if args.seed is not None and (args.scenario or args.bag):
        p.error('--seed goes with --kind (or alone: a random variant of the built-in scenario)')
    if args.topic and not args.bag:
        p.error('--topic goes with --bag')
    return args


def commands_of(args, cfg) -> cm.CommandRun:
    """Return the command run the arguments ask for (ScenarioError, BagError if bad)."""
    if args.scenario:
        return cm.load_commands(args.scenario)
    if args.bag:
        return cm.from_bag(args.bag, args.topic)
    return cm.make_kind(args.kind or 'steps', args.seed, cfg)


def _unreachable(cfg, run: cm.CommandRun) -> List[int]:
    """Return the indices of held targets inside the PF's repulsive regions."""
    if not run.targets:
        return []
    return sc.pf_unreachable(cfg, sc.Scenario(run.name, tuple(sc.Target(t)
                                                              for t in run.targets)))


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the comparison; see the module docstring."""
    from ..evaluation import tradeoff as to
    from ..interface.bags import BagError
    args = parse_args(argv)
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, file=sys.stderr,
                                                                 flush=True))
    try:
        cfg = load_config(args.config)
        budgets = None
        if args.budget is not None:
            cfg = cfg.replace(steer_rate_budget=to.parse_budget(args.budget))
        if args.budgets is not None:
            budgets = [to.parse_budget(b) for b in args.budgets.split(',') if b.strip()]
            if not budgets:
                raise ValueError('--budgets needs at least one budget')
    except (ParamError, OSError) as e:
        print(f'cob_mpc_compare: bad parameter file: {e}', file=sys.stderr)
        return 2
    except ValueError as e:
        print(f'cob_mpc_compare: {e}', file=sys.stderr)
        return 2
    try:
        run = commands_of(args, cfg)
    except (sc.ScenarioError, BagError) as e:
        print(f'cob_mpc_compare: {e}', file=sys.stderr)
        return 2
    if args.controllers:
        wanted = [c.strip() for c in args.controllers.split(',') if c.strip()]
        bad = [c for c in wanted if c not in CONTROLLERS]
        if bad or not wanted:
            print(f'cob_mpc_compare: unknown controller(s) {", ".join(bad) or "(none)"}; '
                  f'known: {", ".join(CONTROLLERS)}', file=sys.stderr)
            return 2
        explicit = True
    else:
        wanted, explicit = list(DEFAULT_CONTROLLERS), False
    names, unavailable = [], {}
    for c in dict.fromkeys(wanted):
        why = available(cfg, c)
        if why is None:
            names.append(c)
        elif explicit:
            print(f'cob_mpc_compare: controller {c!r} is not available ({why})',
                  file=sys.stderr)
            return 2
        else:
            unavailable[c] = why
            say(f'note: {c} is not available ({why}); left out')
    if args.plant == 'mujoco':
        from ..model.mujoco import MujocoUnavailable, require_mujoco
        try:
            require_mujoco()
        except MujocoUnavailable as e:
            print(f'cob_mpc_compare: --plant mujoco: {e}', file=sys.stderr)
            return 2
    os.makedirs(args.out, exist_ok=True)
    what = f'{len(run.targets)} targets' if run.targets else f'{len(run.events)} commands'
    say(f'{run.kind} {run.name!r}: {what}, {run.duration:.1f} s; controllers: '
        f'{", ".join(names)}')
    if budgets is not None:
        return _tradeoff(args, cfg, run, names, budgets, say)
    unreachable = _unreachable(cfg, run)
    if unreachable:
        say('note: target(s) ' + ', '.join(str(i + 1) for i in unreachable)
            + ' lie inside the PF repulsive regions: PF cannot reach them (time None)')
    runs, figs, walls = {}, {}, {}
    for c in names:
        log, fig, wall = run_one(cfg, run, c, args.plant)
        runs[c], figs[c], walls[c] = log, fig, round(wall, 2)
        say(f'  {c}: simulated in {wall:.1f} s')
    base = figs.get(BASELINE)
    budget = cfg.steer_rate_budget or None
    held = run.kind == 'steps'
    doc: Dict[str, object] = {'scenario': run.to_json(), 'kind': run.kind,
                              'steer_rate_budget': budget, 'plant': args.plant}
    for c in names:
        doc[c] = figs[c]
    doc['ratios_vs_pf'] = {c: ratios(figs[c], base) for c in names if c != BASELINE and base}
    if held:
        doc['checks'] = {c: check_bounds(figs[c], base) for c in names if c != BASELINE}
    else:
        doc['checks'] = {c: check_moving(figs[c], base, budget if c in to.BUDGETED else None,
                                         run.kind == 'sweep')
                         for c in names if c != BASELINE}
    doc['settings'] = {c: settings_of(cfg, c) for c in names}
    doc['pf_unreachable_targets'] = [i + 1 for i in unreachable]
    doc['unavailable'] = unavailable
    doc['wall_s'] = walls
    doc['config'] = args.config or 'config/cob3.yaml (package default)'
    doc['machine'] = machine()
    path_json = os.path.join(args.out, 'compare.json')
    with open(path_json, 'w', encoding='utf-8') as fh:
        json.dump(doc, fh, indent=2)
        fh.write('\n')
    with open(os.path.join(args.out, 'compare.md'), 'w', encoding='utf-8') as fh:
        fh.write(markdown_table(figs))
    print(table(figs))
    label = 'held-target bounds' if held else 'moving-command bounds'
    for c, chk in doc['checks'].items():
        failed = [k for k, v in chk.items() if not v['ok']]
        verdict = 'all met' if not failed else 'MISSED: ' + ', '.join(failed)
        print(f'{c}: {label} {verdict}')
    if not args.no_plot:
        from ..evaluation.plots import plot_compare
        path_png = os.path.join(args.out, 'compare.png')
        sub = f'{len(run.targets)} targets from rest' if held else run.description
        plot_compare(runs, list(run.targets), path_png, list(run.switches) or None,
                     f'cob_mpc_compare: {run.kind} {run.name!r} ({sub}); steering budget '
                     f'{budget or "none"}', figs)
        say(f'wrote {path_json} and {path_png}')
        if args.plant == 'mujoco':
            from ..evaluation.physics import plot_physics
            path_ph = os.path.join(args.out, 'compare_physics.png')
            plot_physics(runs, path_ph, f'cob_mpc_compare on the MuJoCo plant: {run.kind} '
                         f'{run.name!r}', list(run.switches) or None)
            say(f'wrote {path_ph}')
    else:
        say(f'wrote {path_json}')
    checked = 'mpc' if held else 'mpc_route'
    if args.check and checked in doc['checks']:
        if not all(v['ok'] for v in doc['checks'][checked].values()):
            return 1
    return 0


def _tradeoff(args, cfg, run: cm.CommandRun, names: Sequence[str], budgets: Sequence[float],
              say) -> int:
    """Sweep the budget: write tradeoff.json, tradeoff.md and tradeoff.png."""
    from ..evaluation import tradeoff as to
    doc = to.sweep_budgets(cfg, run, names, budgets, say, plant_model=args.plant)
    doc['machine'] = machine()
    doc['config'] = args.config or 'config/cob3.yaml (package default)'
    path_json = os.path.join(args.out, 'tradeoff.json')
    with open(path_json, 'w', encoding='utf-8') as fh:
        json.dump(doc, fh, indent=2)
        fh.write('\n')
    md = to.table(doc)
    with open(os.path.join(args.out, 'tradeoff.md'), 'w', encoding='utf-8') as fh:
        fh.write(md)
    print(md, end='')
    if not args.no_plot:
        path_png = os.path.join(args.out, 'tradeoff.png')
        to.plot_tradeoff(doc, path_png, f'cob_mpc_compare: steering budget trade-off on '
                                        f'{run.kind} {run.name!r}')
        say(f'wrote {path_json} and {path_png}')
    else:
        say(f'wrote {path_json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
