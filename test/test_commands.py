"""
Moving and recorded commands in the comparison: events files, bags, the built-in kinds.

The kinds are checked against what they promise, computed here from the events (phi swept
once round at the row's theta, noise within its bounds, ramps, releases and reversals in the
teleop); the CLI runs in-process on short commands.
"""

import json
import math

from cob_mpc_base.config import default_config
from cob_mpc_base.evaluation import commands as cm
from cob_mpc_base.evaluation import scenarios as sc
from cob_mpc_base.model.twist_space import singular_points, to_sph
from cob_mpc_base.tools import compare
import numpy as np
import pytest

CFG = default_config()
D = CFG.geometry.d_max
BAG = 'test/data/bags/straight'
EVENTS = {'name': 'wiggle', 'duration': 1.5,
          'events': [[0.0, 0.2, 0.0, 0.0], [0.4, 0.2, 0.05, 0.2], [0.8, 0.0, 0.0, 0.0]]}


def write(tmp_path, doc, name='e.json'):
    path = tmp_path / name
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return str(path)


def sph(run):
    """Return (t, rho, phi, theta) of a run's events."""
    t = np.array([e[0] for e in run.events])
    s = np.array([to_sph(*e[1], D) for e in run.events])
    return t, s[:, 0], s[:, 1], s[:, 2]


# ---------------------------------------------------------------------------- files
def test_an_events_file_is_read_as_written(tmp_path):
    run = cm.load_commands(write(tmp_path, EVENTS))
    assert run.kind == 'events' and run.name == 'wiggle' and run.duration == 1.5
    assert run.events == ((0.0, (0.2, 0.0, 0.0)), (0.4, (0.2, 0.05, 0.2)),
                          (0.8, (0.0, 0.0, 0.0)))
    assert run.targets == () and run.switches == ()
    again = cm.events_from_json(_events_part(json.loads(json.dumps(run.to_json()))))
    assert again.events == run.events and again.duration == run.duration
    # a targets file is still a scenario, its targets kept for time_to_targets
    steps = cm.load_commands(write(tmp_path, {'targets': [{'twist': [0.1, 0, 0],
                                                           'hold_s': 1.0}]}, 's.json'))
    assert steps.kind == 'steps' and steps.targets == ((0.1, 0.0, 0.0),)
    assert steps.switches == (0.0, 1.0) and steps.duration == 2.0


def _events_part(doc):
    return {k: v for k, v in doc.items() if k in cm.EVENT_KEYS}


@pytest.mark.parametrize('doc, words', [
    ({'events': [], 'duration': 1.0}, '"events"'),
    ({'events': [[0.0, 0.1, 0.0]], 'duration': 1.0}, 'events[0]'),
    ({'events': [[0.5, 0.1, 0.0, 0.0], [0.2, 0.0, 0.0, 0.0]], 'duration': 1.0},
     'must not decrease'),
    ({'events': [[0.0, 0.1, 0.0, 0.0]]}, '"duration"'),
    ({'events': [[2.0, 0.1, 0.0, 0.0]], 'duration': 1.0}, 'at least the last'),
    ({'events': [[0.0, 0.1, 'x', 0.0]], 'duration': 1.0}, 'events[0][2]'),
    ({'events': [[0.0, 1e9, 0.0, 0.0]], 'duration': 1.0}, 'events[0][1]'),
    ({'events': [[0.0, 0.1, 0.0, 0.0]], 'duration': 1.0, 'stop_s': 1}, "'stop_s'"),
])
def test_bad_events_files_are_refused_with_the_reason(tmp_path, capsys, doc, words):
    path = write(tmp_path, doc)
    with pytest.raises(sc.ScenarioError) as e:
        cm.load_commands(path)
    assert words in str(e.value) and path in str(e.value)
    assert compare.main(['--out', str(tmp_path / 'o'), '--scenario', path]) == 2
    assert words in capsys.readouterr().err


# ---------------------------------------------------------------------------- kinds
@pytest.mark.parametrize('kind', cm.KINDS)
def test_every_kind_is_deterministic_per_seed(kind):
    a, b, c = cm.make_kind(kind, 3), cm.make_kind(kind, 3), cm.make_kind(kind, 4)
    assert a.events == b.events and a.events != c.events
    t = [e[0] for e in a.events]
    assert t == sorted(t) and a.duration >= t[-1]
    assert all(math.isfinite(v) for e in a.events for v in e[1])
    assert a.events[-1][1] == (0.0, 0.0, 0.0)            # every kind ends at rest


def test_the_reference_sweep():
    run = cm.sweep(0)
    t, rho, phi, theta = sph(run)
    moving = rho > 0
    assert np.isclose(t[moving][-1] - t[0], 8.0, atol=0.03) and run.duration == 9.0
    turned = np.unwrap(phi[moving])
    assert abs(turned[-1] - turned[0] - 2 * math.pi) <= 2 * cm.SWEEP_NOISE + 1e-9
    assert np.all(np.abs(theta[moving] - 0.79) <= cm.SWEEP_NOISE + 1e-9)
    assert np.allclose(rho[moving], 0.3)
    assert np.allclose(np.diff(t), 1.0 / cm.RATE)          # 50 Hz, no gaps


@pytest.mark.parametrize('seed', [1, 2, 5])
def test_sweeps_pass_through_a_singular_row(seed):
    run = cm.sweep(seed)
    _, rho, phi, theta = sph(run)
    moving = rho > 0
    rows = np.abs(singular_points(CFG.geometry)[:, 1])
    th = float(np.median(theta[moving]))
    assert np.min(np.abs(abs(th) - rows)) <= 0.1 + cm.SWEEP_NOISE
    turned = np.unwrap(phi[moving])
    assert abs(abs(turned[-1] - turned[0]) - 2 * math.pi) <= 2 * cm.SWEEP_NOISE + 1e-9


def test_noisy_targets_are_held_with_bounded_noise():
    run = cm.noisy(2)
    assert len(run.targets) == 4 and len(run.switches) == 5
    pts = singular_points(CFG.geometry)
    for k, tw in enumerate(run.targets):
        a, b = run.switches[k], run.switches[k + 1]
        sent = np.array([e[1] for e in run.events if a <= e[0] < b])
        err = (sent - np.array(tw)) * np.array([1.0, 1.0, D])
        assert len(sent) == round((b - a) * cm.RATE)
        assert 0.002 < np.abs(err).mean() < 0.03 and np.abs(err).max() < 0.1
        if k % 2:                                          # held near a singular point
            _, p, t = to_sph(*tw, D)
            d = np.hypot((p - pts[:, 0] + math.pi) % (2 * math.pi) - math.pi,
                         t - pts[:, 1]).min()
            assert d <= 0.3 + 1e-9


def test_teleop_ramps_releases_and_reverses():
    reversed_ = False
    for seed in range(4):
        run = cm.teleop(seed)
        t = np.array([e[0] for e in run.events])
        v = np.array([e[1] for e in run.events])
        assert np.all(np.abs(v) <= np.array([0.4, 0.3, 0.8]) + 0.02)
        steps = np.abs(np.diff(v, axis=0)).max(axis=1)
        assert steps.max() < 0.35               # ramps: no jump of a whole stick range
        zero = ~v.any(axis=1)
        assert zero[len(zero) // 10:].any()     # released on the way, not only at the end
        assert 15.0 <= run.duration <= 30.0
        # a reversal: some axis from one side to the other within a second
        flips = [k for k in range(3) for i in np.flatnonzero(np.abs(v[:, k]) > 0.05)
                 if np.any((np.sign(v[:, k]) == -np.sign(v[i, k])) & (np.abs(v[:, k]) > 0.05)
                           & (t > t[i]) & (t <= t[i] + 1.0))]
        reversed_ = reversed_ or bool(flips)
    assert reversed_
    moves = [m for s in range(8) for m in cm.teleop(s).design['moves']]
    assert {'ramp', 'reversal', 'release', 'dead-man release'} <= set(moves)
    gaps = [np.diff([e[0] for e in cm.teleop(s).events]).max() for s in range(8)]
    assert max(gaps) > CFG.cmd_vel_timeout      # a dead-man release: the stream stops


# ---------------------------------------------------------------------------- the CLI
def test_compare_runs_an_events_file_with_every_controller(tmp_path):
    out = tmp_path / 'out'
    assert compare.main(['--out', str(out), '--scenario', write(tmp_path, EVENTS),
                         '--quiet', '--no-plot']) == 0
    doc = json.loads((out / 'compare.json').read_text())
    assert doc['kind'] == 'events'
    assert doc['scenario']['events'] == EVENTS['events']
    for c in ('pf', 'mpc', 'mpc_paper', 'mpc_route', 'per_wheel'):
        assert doc[c]['time_to_targets'] == []
        assert {'guarded', 'steer_jerk_rms', 'fighting_max'} <= set(doc[c])
        assert doc[c]['limit_violations'] == 0 and doc[c]['nonfinite'] == 0
    assert doc['steer_rate_budget'] == CFG.steer_rate_budget
    assert doc['settings']['mpc']['steer_rate_budget'] == CFG.steer_rate_budget
    assert doc['settings']['pf']['steer_rate_budget'] == CFG.steer_rate_budget
    assert doc['settings']['mpc_paper']['steer_rate_budget'] is None
    assert doc['settings']['per_wheel']['steer_rate_budget'] is None
    assert 'within_budget' in doc['checks']['mpc_route']


def test_compare_budget_and_bag(tmp_path):
    out = tmp_path / 'out'
    assert compare.main(['--out', str(out), '--bag', BAG, '--controllers', 'pf,per_wheel',
                         '--budget', 'none', '--quiet', '--no-plot']) == 0
    doc = json.loads((out / 'compare.json').read_text())
    assert doc['kind'] == 'bag' and doc['steer_rate_budget'] is None
    assert doc['settings']['pf']['steer_rate_budget'] is None
    assert compare.main(['--out', str(out), '--kind', 'sweep', '--seed', '1',
                         '--controllers', 'mpc', '--budget', '2.5', '--quiet',
                         '--no-plot']) == 0
    doc = json.loads((out / 'compare.json').read_text())
    assert doc['kind'] == 'sweep' and doc['settings']['mpc']['steer_rate_budget'] == 2.5
    assert doc['mpc']['max_steer_rate'] <= 2.5 * 1.1 + 0.5     # it is applied at all
    assert doc['scenario']['design']['theta'] == cm.sweep(1).design['theta']


def test_compare_budgets_write_the_tradeoff(tmp_path, capsys):
    out = tmp_path / 'out'
    short = {'targets': [{'twist': [0.0, 0.2, 0.3], 'hold_s': 1.0}], 'stop_s': 0.3}
    assert compare.main(['--out', str(out), '--scenario', write(tmp_path, short),
                         '--controllers', 'pf,mpc_paper,per_wheel', '--budgets', 'none,1.5',
                         '--quiet']) == 0
    doc = json.loads((out / 'tradeoff.json').read_text())
    pf = doc['controllers']['pf']
    assert [r['budget'] for r in pf] == [None, 1.5]
    assert pf[1]['max_steer_rate'] < pf[0]['max_steer_rate']
    assert len(doc['controllers']['per_wheel']) == 1 and doc['budgeted'] == ['pf']
    for r in pf:
        assert r['slowest_time_to_target'] == max(r['time_to_targets'])
    png = (out / 'tradeoff.png').read_bytes()
    assert png[:8] == b'\x89PNG\r\n\x1a\n'
    assert '| `pf` | 1.5 |' in capsys.readouterr().out


@pytest.mark.parametrize('argv', [
    ['--bag', BAG, '--seed', '1'],
    ['--topic', '/cmd_vel'],
    ['--kind', 'sweep', '--scenario', 'x.json'],
    ['--budget', '2', '--budgets', '1,2'],
])
def test_compare_refuses_mixed_sources(tmp_path, argv):
    with pytest.raises(SystemExit) as e:
        compare.main(['--out', str(tmp_path)] + argv)
    assert e.value.code == 2


def test_compare_refuses_bad_budgets_and_bags(tmp_path, capsys):
    assert compare.main(['--out', str(tmp_path), '--budget', '-1']) == 2
    assert compare.main(['--out', str(tmp_path), '--budgets', 'x']) == 2
    assert compare.main(['--out', str(tmp_path), '--bag', str(tmp_path / 'none')]) == 2
    err = capsys.readouterr().err
    assert 'budget' in err and 'none' in err
