"""
cob_mpc_compare and its scenarios; the bounds of the paper claim on the built-in scenario.

The CLI runs in-process (``main(argv)``) on a short scenario file. The scenario rules are
checked with geometry written out here (distance of a segment from a point, the PF ellipse),
and the bounds of the paper claim with plain arithmetic on ``metrics.figures`` of the closed loop.
"""

import json
import math

from cob_mpc_base.config import CONTROLLERS, default_config, MpcSettings, PARAMS, PfSettings
from cob_mpc_base.evaluation import scenarios as sc
from cob_mpc_base.evaluation.metrics import figures
from cob_mpc_base.evaluation.plots import CONTROLLER_STYLES
from cob_mpc_base.model.twist_space import singular_points, to_sph
from cob_mpc_base.sim.closed_loop import simulate
from cob_mpc_base.tools import compare
import numpy as np
import pytest

CFG = default_config()
D = CFG.geometry.d_max
FIGURE_KEYS = {'time_to_targets', 'max_steer_rate', 'p99_steer_rate', 'reversals',
               'min_clearance', 'fighting_max', 'fighting_rms', 'limit_violations',
               'nonfinite', 'tracking_rms'}
SHORT = {'targets': [{'twist': [0.2, 0.0, 0.0], 'hold_s': 1.0},
                     {'twist': [0.0, 0.1, 0.5], 'hold_s': 1.0}], 'stop_s': 0.5}


def write(tmp_path, doc, name='s.json'):
    path = tmp_path / name
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return str(path)


# ---------------------------------------------------------------------------- the CLI
def test_compare_cli_writes_json_and_png(tmp_path, capsys):
    out = tmp_path / 'out'
    rc = compare.main(['--out', str(out), '--scenario', write(tmp_path, SHORT), '--quiet'])
    assert rc == 0
    doc = json.loads((out / 'compare.json').read_text())
    ran = [c for c in ('pf', 'mpc', 'mpc_paper', 'mpc_route') if c in doc]
    assert 'pf' in ran and set(ran) | set(doc['unavailable']) == {'pf', 'mpc', 'mpc_paper',
                                                                  'mpc_route'}
    extras = set(figures(simulate(CFG.replace(controller='pf'), [], duration=0.1)))
    for c in ran:
        assert set(doc[c]) == extras and FIGURE_KEYS <= set(doc[c])
        assert len(doc[c]['time_to_targets']) == 2
        assert isinstance(doc[c]['limit_violations'], int)
    assert doc['scenario']['targets'] == SHORT['targets']
    assert {'cpu', 'cores', 'python', 'numpy'} <= set(doc['machine'])
    if 'mpc_paper' in ran:
        assert doc['settings']['mpc_paper']['pmp_step'] == 0.065
        assert doc['settings']['mpc_paper']['solver'] == 'pmp'
    # the settings are the controller's section of the parameter table (defaults here),
    # plus the steering budget in force (none for the paper's MPC, which never uses it)
    table_of = {p.name: p.default for p in PARAMS}
    budget = table_of['steer_rate_budget']
    assert doc['settings']['pf'] == dict({k[3:]: v for k, v in table_of.items()
                                          if k.startswith('pf.')}, steer_rate_budget=budget)
    for c in ran:
        if c != 'pf':
            want = {k[4:]: v for k, v in table_of.items() if k.startswith('mpc.')
                    and k[4:] not in ('steer_rate_budget', 'pmp_step', 'tolerance')}
            want['steer_rate_budget'] = budget
            if c == 'mpc_paper':
                want.update(solver='pmp', pmp_step=table_of['mpc.pmp_step'],
                            steer_rate_budget=None)
            assert doc['settings'][c] == want
    png = (out / 'compare.png').read_bytes()
    assert png[:8] == b'\x89PNG\r\n\x1a\n' and len(png) > 50_000
    md = (out / 'compare.md').read_text()
    assert md.startswith('| figure |') and all(f'`{c}`' in md for c in ran)
    table = capsys.readouterr().out
    for c in ran:
        assert c in table
    assert 'max_steer_rate' in table and 'xpf' in table


def test_every_controller_has_a_style_and_is_compared_by_default():
    assert set(CONTROLLER_STYLES) == set(CONTROLLERS)
    assert len({s.colour for s in CONTROLLER_STYLES.values()}) == len(CONTROLLERS)
    assert compare.DEFAULT_CONTROLLERS[0] == compare.BASELINE == 'pf'
    assert sorted(compare.DEFAULT_CONTROLLERS) == sorted(CONTROLLERS)
    assert set(compare.settings_of(CFG, 'pf')) == \
        set(PfSettings.__dataclass_fields__) | {'steer_rate_budget'}
    assert set(compare.settings_of(CFG, 'mpc')) < set(MpcSettings.__dataclass_fields__)


def test_compare_cli_help_and_bad_arguments(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        compare.main(['--help'])
    assert e.value.code == 0
    assert '--scenario' in capsys.readouterr().out
    assert compare.main(['--out', str(tmp_path), '--controllers', 'lqr']) == 2
    assert 'lqr' in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        compare.main(['--out', str(tmp_path), '--seed', '1', '--scenario', 'x.json'])
    assert e.value.code == 2


@pytest.mark.parametrize('doc, words', [
    ('{"targets": [', 'not valid JSON'),
    ([1, 2], 'top level'),
    ({}, '"targets"'),
    ({'targets': []}, '"targets"'),
    ({'targets': [{'twist': [0.1, 0.0], 'hold_s': 1.0}]}, 'targets[0].twist'),
    ({'targets': [{'twist': [0.1, 'x', 0.0], 'hold_s': 1.0}]}, 'targets[0].twist[1]'),
    ({'targets': [{'twist': [0.1, 0.0, 0.0]}]}, 'hold_s'),
    ({'targets': [{'twist': [0.1, 0.0, 0.0], 'hold_s': -1}]}, 'targets[0].hold_s'),
    ({'targets': [{'twist': [0.1, 0.0, 0.0], 'hold_s': 1.0}], 'stop': 1}, "'stop'"),
    ({'targets': [{'twist': [0.1, 0.0, 0.0], 'hold': 1.0}]}, "'hold'"),
    ({'targets': [{'twist': [1e9, 0.0, 0.0], 'hold_s': 1.0}]}, 'targets[0].twist[0]'),
    ('{"targets": [{"twist": [NaN, 0, 0], "hold_s": 1}]}', 'finite'),
])
def test_bad_scenario_files_are_refused_with_the_reason(tmp_path, capsys, doc, words):
    path = write(tmp_path, doc)
    with pytest.raises(sc.ScenarioError) as e:
        sc.load_scenario(path)
    assert words in str(e.value) and path in str(e.value)
    assert compare.main(['--out', str(tmp_path / 'o'), '--scenario', path]) == 2
    assert words in capsys.readouterr().err


def test_missing_scenario_file(tmp_path):
    with pytest.raises(sc.ScenarioError) as e:
        sc.load_scenario(str(tmp_path / 'nope.json'))
    assert 'cannot read' in str(e.value)


def test_check_bounds_arithmetic():
    pf = {'time_to_targets': [1.0, 2.0], 'max_steer_rate': 10.0, 'reversals': 10,
          'limit_violations': 0, 'nonfinite': 0, 'fighting_max': 0.001}
    good = dict(pf, time_to_targets=[1.2, 1.0], max_steer_rate=8.5, reversals=5)
    assert all(v['ok'] for v in compare.check_bounds(good, pf).values())
    for bad in (dict(good, time_to_targets=[1.21, 1.0]), dict(good, max_steer_rate=8.6),
                dict(good, reversals=6), dict(good, fighting_max=0.0051),
                dict(good, limit_violations=1), dict(good, time_to_targets=[None, 1.0])):
        assert not all(v['ok'] for v in compare.check_bounds(bad, pf).values())
    # a target PF did not reach cannot be compared: the check fails, it does not pass
    assert not compare.check_bounds(good, dict(pf, time_to_targets=[None, 2.0])
                                    )['time_to_targets']['ok']


# ---------------------------------------------------------------------------- scenarios
def segment_point_distance(p0, p1, q):
    d = np.subtract(p1, p0)
    s = np.clip(np.dot(np.subtract(q, p0), d) / np.dot(d, d), 0.0, 1.0)
    return float(np.hypot(*(np.add(p0, s * d) - q)))


def check_kind(s):
    """Check the rules of the built-in kind, computed here from the twists."""
    assert len(s.targets) == 4 and all(t.hold_s == 3.0 for t in s.targets)
    assert s.stop_s == 1.0 and s.duration == 13.0
    pts = []
    prev = 0.0
    for tw in s.twists:
        rho, phi, theta = to_sph(*tw, D)
        phi = prev + (phi - prev + math.pi) % (2 * math.pi) - math.pi
        prev = phi
        pts.append((phi, theta))
        assert rho == pytest.approx(s.design['rho'], abs=1e-5)
    assert pts[0][1] == 0.0                                   # T1 a pure translation
    assert any(t > 0 for _, t in pts) and any(t < 0 for _, t in pts)   # both rotations
    sing = singular_points(CFG.geometry)
    wheels = set()
    for k in range(1, 4):
        a, b = pts[k - 1], pts[k]
        best = None
        for p, t, w in sing:
            for m in (-1, 0, 1):
                d = segment_point_distance(a, b, (p + 2 * math.pi * m, t))
                if best is None or d < best[0]:
                    best = (d, int(w))
        assert 0.01 - 1e-6 <= best[0] <= 0.05 + 1e-6          # near, not through
        wheels.add(best[1])
        # the target lies outside the PF's repulsive ellipse of every singular point
        for p, t, _ in sing:
            for m in (-1, 0, 1):
                r = math.hypot((b[0] - p - 2 * math.pi * m) / 0.75, (b[1] - t) / 0.45)
                assert r >= 1.0
    assert len(wheels) == 3                                    # three different wheels


def test_builtin_scenario_is_of_its_kind():
    s = sc.builtin(CFG)
    check_kind(s)
    assert s.design['rho'] == 0.3
    assert sc.check_design(CFG, [tuple(p) for p in s.design['points']],
                           s.design['crossings'], 0.3) == []
    assert sc.pf_unreachable(CFG, s) == []
    events, switches, targets = sc.sim_inputs(s)
    assert switches == [0.0, 3.0, 6.0, 9.0, 12.0] and targets == s.twists
    assert len(events) == 650 and events[-1] == (12.98, (0.0, 0.0, 0.0))
    assert events[150] == (3.0, tuple(s.twists[1]))


@pytest.mark.parametrize('seed', [1, 2, 7])
def test_random_variants_are_of_the_same_kind_and_repeatable(seed):
    s = sc.random_scenario(seed, CFG)
    check_kind(s)
    assert sc.random_scenario(seed, CFG).twists == s.twists
    assert sc.random_scenario(seed + 100, CFG).twists != s.twists


def test_scenario_file_round_trip(tmp_path):
    s = sc.random_scenario(3, CFG)
    path = str(tmp_path / 'r.json')
    sc.save_scenario(s, path)
    back = sc.load_scenario(path)
    assert back.twists == s.twists and back.switches == s.switches
    assert back.name == s.name
    inside = sc.scenario_from_json({'targets': [{'twist': [0.06, 0.145, 0.855],
                                                 'hold_s': 3}]})
    assert sc.pf_unreachable(CFG, inside) == [0]       # the contract's T2: inside bl+'s


# ---------------------------------------------------------------------------- paper claim
@pytest.fixture(scope='module')
def runs():
    cache = {}

    def get(seed, name, budget=None):
        if (seed, name, budget) not in cache:
            s = sc.builtin(CFG) if seed is None else sc.random_scenario(seed, CFG)
            events, switches, targets = sc.sim_inputs(s)
            cfg = CFG if budget is None else CFG.replace(steer_rate_budget=budget)
            log = simulate(cfg, events, duration=s.duration, controller=name)
            cache[seed, name, budget] = figures(log, switches, targets)
        return cache[seed, name, budget]
    return get


@pytest.mark.parametrize('seed', [None, 1, 2])
def test_issue2_bounds_mpc_against_pf_at_the_same_budget(runs, seed):
    pf, mpc = runs(seed, 'pf'), runs(seed, 'mpc')
    budget = CFG.steer_rate_budget
    # the scenario is fair: PF reaches every target
    assert None not in pf['time_to_targets'], pf['time_to_targets']
    assert mpc['limit_violations'] == 0 and pf['limit_violations'] == 0
    assert mpc['nonfinite'] == 0
    assert mpc['fighting_max'] <= 0.005
    for t_mpc, t_pf in zip(mpc['time_to_targets'], pf['time_to_targets']):
        assert t_mpc is not None and t_mpc <= 1.2 * t_pf, (mpc['time_to_targets'],
                                                           pf['time_to_targets'])
    # one budget for both: neither steers faster than it (plus 10 %)
    assert max(mpc['max_steer_rate'], pf['max_steer_rate']) <= 1.1 * budget
    assert mpc['reversals'] <= 0.5 * pf['reversals']


def test_route_against_pf_at_an_equal_budget_of_2(runs):
    slow, rms = [], []
    for seed in (None, 1, 2):
        pf, route = runs(seed, 'pf', 2.0), runs(seed, 'mpc_route', 2.0)
        assert None not in pf['time_to_targets'] and None not in route['time_to_targets']
        slow.append(max(route['time_to_targets']) / max(pf['time_to_targets']))
        rms.append(route['tracking_rms'] / pf['tracking_rms'])
        assert max(pf['max_steer_rate'], route['max_steer_rate']) <= 1.1 * 2.0
    assert float(np.median(slow)) <= 0.8, slow
    assert float(np.median(rms)) <= 1.0, rms
