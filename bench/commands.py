#!/usr/bin/env python3
"""
Moving-command benchmark: every controller on sweeps, noisy targets and teleop, one budget.

Runs the controllers through the closed loop (``sim.simulate``, as ``cob_mpc_compare``)
on ``--files`` command files of each kind (seeds 0.., plus ``--held-out`` files from seed
100 on that no tuning looked at), all at the same steering budget, and prints per kind the
median over files of each figure and of its ratio against PF in the same run, the files
each bound holds on, and (with ``--steps-budget``) the held targets at an equal budget.

    python bench/commands.py [--kinds sweep,noisy,teleop] [--files 5] [--held-out 2]
                             [--budget B|none] [--steps-budget 2.0] [--json FILE]

``--seeds`` runs the given seeds instead (e.g. files kept for checking only);
``--per-file`` also prints each file's ratios against PF (which files a median rests on);
``--route-limit L`` and ``--route-rate R`` run ``mpc_route`` held to L rad/s (its steering
limit within the budget) or planned at R rad/s, for the route's trade-off between steering
and tracking (``--controllers pf,mpc_route --steps-budget 0`` for that alone).
"""

import argparse
import json
import statistics
import sys
import time

from cob_mpc_base.config import default_config
from cob_mpc_base.evaluation import commands as cm
from cob_mpc_base.evaluation.metrics import figures
from cob_mpc_base.evaluation.tradeoff import parse_budget, slowest
from cob_mpc_base.icm import registry
from cob_mpc_base.sim.closed_loop import simulate
from cob_mpc_base.tools.compare import check_moving, machine

CONTROLLERS = ('pf', 'mpc', 'mpc_route', 'per_wheel')
HELD_OUT_SEED = 100
FIGS = ('max_steer_rate', 'reversals', 'min_clearance', 'fighting_max', 'tracking_rms',
        'limit_violations', 'nonfinite', 'guarded', 'steer_jerk_rms')
RATIOS = ('max_steer_rate', 'reversals', 'min_clearance', 'fighting_max', 'tracking_rms')


def run_kind(cfg, kind, seeds, controllers, say):
    """Return {seed: {controller: figures}} for one kind."""
    out = {}
    for seed in seeds:
        run = cm.make_kind(kind, seed, cfg)
        events, switches, targets = run.sim_inputs()
        out[seed] = {}
        for c in controllers:
            log = simulate(cfg, events, duration=run.duration, controller=c)
            out[seed][c] = figures(log, switches, targets)
        say(f'  {kind} seed {seed}: ' + ', '.join(
            f'{c} {out[seed][c]["max_steer_rate"]:.2f}' for c in controllers))
    return out


def _ratio(a, b):
    return None if not b else a / b


def summarise(res, controllers, budget, kind):
    """Return per controller: medians of the figures and ratios, and the bounds per file."""
    out = {}
    for c in controllers:
        figs = [res[s][c] for s in res]
        row = {k: round(statistics.median(f[k] for f in figs), 4) for k in FIGS}
        row['max'] = {k: max(f[k] for f in figs) for k in
                      ('max_steer_rate', 'fighting_max', 'limit_violations', 'nonfinite')}
        if c != 'pf':
            for k in RATIOS:
                rs = [_ratio(res[s][c][k], res[s]['pf'][k]) for s in res]
                rs = [r for r in rs if r is not None]
                row[k + '_ratio'] = round(statistics.median(rs), 3) if rs else None
            checks = [check_moving(res[s][c], res[s]['pf'],
                                   budget if c in ('pf', 'mpc', 'mpc_route') else None,
                                   kind == 'sweep') for s in res]
            row['bounds_met'] = {k: sum(ch[k]['ok'] for ch in checks) for k in checks[0]}
            row['files'] = len(checks)
        out[c] = row
    return out


def per_file(doc, controller='mpc_route') -> str:
    """Return one line per kind and file: ``controller``'s figures and their ratios to PF."""
    lines = [f'{controller} against pf, per file: max steer rate, tracking rms, reversals, '
             'closest approach']
    for kind, k in doc['kinds'].items():
        for seed, f in k['files'].items():
            if controller not in f or 'pf' not in f:
                continue
            c, p = f[controller], f['pf']
            cols = []
            for key, fmt in (('max_steer_rate', '.3f'), ('tracking_rms', '.4f'),
                             ('reversals', 'g'), ('min_clearance', '.2f')):
                r = _ratio(c[key], p[key])
                cols.append(f'{format(c[key], fmt)}/{format(p[key], fmt)}' +
                            ('' if r is None else f' = {r:.3f}x'))
            lines.append(f'  {kind} seed {seed}: ' + ', '.join(cols))
    return '\n'.join(lines) + '\n'


def steps_at(cfg, budget, seeds, say):
    """Return pf and mpc_route on held targets at ``budget``: slowest time, tracking."""
    cfg = cfg.replace(steer_rate_budget=budget)
    rows = []
    for seed in seeds:
        run = cm.steps(seed, cfg)
        events, switches, targets = run.sim_inputs()
        f = {c: figures(simulate(cfg, events, duration=run.duration, controller=c), switches,
                        targets) for c in ('pf', 'mpc', 'mpc_route', 'per_wheel')}
        rows.append({'seed': seed, **{c: {'slowest': slowest(f[c]['time_to_targets']),
                                          'tracking_rms': f[c]['tracking_rms'],
                                          'max_steer_rate': f[c]['max_steer_rate'],
                                          'fighting_max': f[c]['fighting_max']}
                                      for c in f}})
        say(f'  steps seed {seed}: slowest pf {rows[-1]["pf"]["slowest"]} mpc_route '
            f'{rows[-1]["mpc_route"]["slowest"]}')
    return rows


def markdown(doc) -> str:
    """Return the moving-command table: per kind and controller, medians over the files."""
    lines = ['| kind | controller | max steer rate [rad/s] (x PF) | worst file [rad/s] | '
             'reversals (x PF) | closest approach [r] (x PF, worst file) | fighting max, '
             'worst file [mm/s] | tracking rms [m/s] (x PF) | violations / non-finite / '
             'guarded |', '|---' * 9 + '|']
    for kind, k in doc['kinds'].items():
        files = k['files']
        for c, row in k['summary'].items():
            def rel(f):
                r = row.get(f + '_ratio')
                return f' ({r:.2f}x)' if r is not None else ''
            clr = [files[s][c]['min_clearance'] / files[s]['pf']['min_clearance']
                   for s in files if files[s]['pf']['min_clearance']]
            approach = f"{row['min_clearance']:.2f}"
            if c != 'pf' and clr:
                approach += f" ({row['min_clearance_ratio']:.2f}x, {min(clr):.2f}x)"
            viol = sum(files[s][c]['limit_violations'] for s in files)
            nonf = sum(files[s][c]['nonfinite'] for s in files)
            guard = sum(files[s][c]['guarded'] for s in files)
            lines.append(
                f"| {kind} | `{c}` | {row['max_steer_rate']:.2f}{rel('max_steer_rate')} | "
                f"{row['max']['max_steer_rate']:.2f} | {row['reversals']:g}{rel('reversals')} | "
                f"{approach} | {1e3 * row['max']['fighting_max']:.1f} | "
                f"{row['tracking_rms']:.4f}{rel('tracking_rms')} | {viol} / {nonf} / {guard} |")
    return '\n'.join(lines) + '\n'


def steps_markdown(steps) -> str:
    """Return the held targets at an equal budget: one row per scenario."""
    names = ('pf', 'mpc', 'mpc_route', 'per_wheel')
    lines = [f"| scenario (budget {steps['budget']:g} rad/s) | slowest target [s] "
             '(pf / mpc / mpc_route / per_wheel) | mpc_route x PF | tracking rms [m/s] '
             '(same order) | mpc_route x PF | max steer rate [rad/s] (same order) | '
             'fighting max [mm/s] (same order) |', '|---' * 7 + '|']
    for r in steps['rows']:
        seed = r['seed']
        name = 'built-in' if seed is None else f'seed {seed}' + \
            (' (held out)' if seed >= HELD_OUT_SEED else '')

        def col(key, fmt, scale=1.0):
            return ' / '.join('-' if r[c][key] is None else format(scale * r[c][key], fmt)
                              for c in names)
        slow = _ratio(r['mpc_route']['slowest'] or 0.0, r['pf']['slowest'])
        rms = _ratio(r['mpc_route']['tracking_rms'], r['pf']['tracking_rms'])
        lines.append(f"| {name} | {col('slowest', 'g')} | "
                     f"{'-' if slow is None else format(slow, '.2f')} | "
                     f"{col('tracking_rms', '.3f')} | {rms:.2f} | "
                     f"{col('max_steer_rate', '.2f')} | {col('fighting_max', '.1f', 1e3)} |")
    lines.append(f"| median | | {steps['slowest_ratio_median']:.2f} | | "
                 f"{steps['tracking_ratio_median']:.2f} | | |")
    return '\n'.join(lines) + '\n'


def main(argv=None) -> int:
    """Run the benchmark; see the module docstring."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--kinds', default='sweep,noisy,teleop')
    ap.add_argument('--files', type=int, default=5, help='files per kind (seeds 0..)')
    ap.add_argument('--held-out', type=int, default=2, help=f'more from seed {HELD_OUT_SEED}')
    ap.add_argument('--budget', default=None, help='B or none (default: the configured one)')
    ap.add_argument('--steps-budget', type=float, default=2.0)
    ap.add_argument('--controllers', default=','.join(CONTROLLERS))
    ap.add_argument('--seeds', help='comma-separated seeds instead of --files/--held-out')
    ap.add_argument('--route-limit', type=float, metavar='L',
                    help='mpc_route steering limit [rad/s] '
                    f'(default {registry.ROUTE_STEER_LIMIT})')
    ap.add_argument('--route-rate', type=float, metavar='R',
                    help='rate mpc_route plans at [rad/s] (default: min(own, budget))')
    ap.add_argument('--per-file', action='store_true',
                    help="also print each file's mpc_route figures against PF")
    ap.add_argument('--json', help='write the results here')
    ap.add_argument('--from-json', metavar='FILE',
                    help='print the tables of an earlier --json run, run nothing')
    a = ap.parse_args(argv)
    if a.from_json:
        with open(a.from_json, encoding='utf-8') as fh:
            doc = json.load(fh)
        print(markdown(doc), end='')
        if 'steps' in doc:
            print('\n' + steps_markdown(doc['steps']), end='')
        if a.per_file:
            print('\n' + per_file(doc), end='')
        return 0
    if a.route_limit is not None:
        registry.ROUTE_STEER_LIMIT = a.route_limit
    if a.route_rate is not None:
        registry.route_steer_rate = lambda cfg: a.route_rate
    cfg = default_config()
    if a.budget is not None:
        cfg = cfg.replace(steer_rate_budget=parse_budget(a.budget))
    budget = cfg.steer_rate_budget or None
    controllers = [c for c in a.controllers.split(',') if c]
    seeds = list(range(a.files)) + list(range(HELD_OUT_SEED, HELD_OUT_SEED + a.held_out))
    if a.seeds:
        seeds = [int(s) for s in a.seeds.split(',') if s]

    def say(s):
        print(s, file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    doc = {'budget': budget, 'seeds': seeds, 'kinds': {}, 'machine': machine(),
           'route_limit': registry.route_steer_limit(cfg) if budget else None,
           'route_rate': registry.route_steer_rate(cfg)}
    for kind in [k for k in a.kinds.split(',') if k]:
        res = run_kind(cfg, kind, seeds, controllers, say)
        doc['kinds'][kind] = {'summary': summarise(res, controllers, budget, kind),
                              'files': {str(s): res[s] for s in res}}
    if a.steps_budget:
        steps_seeds = [None] + list(range(1, a.files)) + \
            list(range(HELD_OUT_SEED, HELD_OUT_SEED + a.held_out))
        rows = steps_at(cfg, a.steps_budget, steps_seeds, say)
        slow = [r['mpc_route']['slowest'] / r['pf']['slowest'] for r in rows
                if r['mpc_route']['slowest'] and r['pf']['slowest']]
        rms = [r['mpc_route']['tracking_rms'] / r['pf']['tracking_rms'] for r in rows]
        doc['steps'] = {'budget': a.steps_budget, 'rows': rows,
                        'slowest_ratio_median': round(statistics.median(slow), 3),
                        'tracking_ratio_median': round(statistics.median(rms), 3)}
    doc['wall_s'] = round(time.perf_counter() - t0, 1)
    for kind, k in doc['kinds'].items():
        print(f'\n{kind} (budget {budget}, {len(seeds)} files, medians; ratios vs pf)')
        for c, row in k['summary'].items():
            print(f'  {c:10s} ' + ', '.join(f'{f} {row[f]}' for f in FIGS))
            if c != 'pf':
                print(f'  {"":10s} ratios ' + ', '.join(
                    f'{f} {row[f + "_ratio"]}' for f in RATIOS))
                print(f'  {"":10s} bounds met in files: {row["bounds_met"]} of {row["files"]}')
            print(f'  {"":10s} worst file: {row["max"]}')
    if 'steps' in doc:
        s = doc['steps']
        print(f'\nsteps at budget {s["budget"]}: mpc_route slowest / pf median '
              f'{s["slowest_ratio_median"]}, tracking / pf median {s["tracking_ratio_median"]}')
        for r in s['rows']:
            print('  seed', r['seed'], ' '.join(
                f'{c}: slowest {r[c]["slowest"]} rms {r[c]["tracking_rms"]} max '
                f'{r[c]["max_steer_rate"]} fight {r[c]["fighting_max"]}'
                for c in ('pf', 'mpc', 'mpc_route', 'per_wheel')))
    print()
    print(markdown(doc), end='')
    if 'steps' in doc:
        print('\n' + steps_markdown(doc['steps']), end='')
    if a.per_file:
        print('\n' + per_file(doc), end='')
    if a.json:
        with open(a.json, 'w', encoding='utf-8') as fh:
            json.dump(doc, fh, indent=1)
            fh.write('\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
