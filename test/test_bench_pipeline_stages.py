"""bench/pipeline_stages.py, ab_trees.py, ab_cycles.py: figures add up, timing changes nothing."""

import importlib.util
import json
from pathlib import Path
import subprocess
import sys

ROOT = Path(__file__).resolve().parents[1]
_SPEC = importlib.util.spec_from_file_location('pipeline_stages',
                                               ROOT / 'bench' / 'pipeline_stages.py')
pipeline_stages = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(pipeline_stages)


def test_stages_add_up_to_the_cycle(tmp_path):
    out = tmp_path / 'stages.json'
    done = subprocess.run([sys.executable, str(ROOT / 'bench' / 'pipeline_stages.py'),
                           '--repeat', '1', '--controllers', 'pf', '--json', str(out)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    f = json.loads(out.read_text())['controllers']['pf']
    assert f['cycles'] == 1475                     # 27.5 s of commands + 2 s tail at 50 Hz
    inside = [f[k] for k in pipeline_stages.INSIDE]
    assert all(v > 0.0 for v in inside)
    assert 0.0 < f['  of it lookahead'] <= f['desaturation']
    assert sum(inside) <= f['update'] <= f['wrapped']
    assert f['rest of update'] >= 0.0 and f['plant steps + log'] > 0.0
    assert 'lookahead' in done.stdout and 'pf' in done.stdout


def test_timing_the_stages_leaves_the_setpoints():
    from cob_mpc_base.config import default_config
    from cob_mpc_base.interface.bags import read_velocity
    cfg = default_config()
    events = read_velocity(pipeline_stages.DEFAULT_BAG).events[:200]
    plain, _, _ = pipeline_stages.run(cfg, events, 5.0, 'pf', False)
    timed, acc, _ = pipeline_stages.run(cfg, events, 5.0, 'pf', True)
    for k in ('steer', 'steer_rate', 'drive_rate', 'icm', 'pose'):
        assert (getattr(plain, k) == getattr(timed, k)).all(), k
    assert set(acc) == {label for label, _ in pipeline_stages.STAGES} | {'update'}


def test_ab_trees_compares_a_tree_with_itself(tmp_path):
    """bench/ab_trees.py against this very tree: the same setpoints, a ratio near 1."""
    out = tmp_path / 'ab.json'
    done = subprocess.run([sys.executable, str(ROOT / 'bench' / 'ab_trees.py'), str(ROOT),
                           '--rounds', '2', '--controllers', 'pf', '--json', str(out)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    f = json.loads(out.read_text())['controllers']['pf']
    assert f['same_setpoints'] is True
    assert 0.5 < f['ratio_this_to_other_median'] < 2.0
    for k in ('this', 'other'):
        assert 0.0 < f['us_per_cycle_min'][k] <= f['us_per_cycle_median'][k]
        assert abs(f['cpu_rtf_at_min'][k] - 0.02e6 / f['us_per_cycle_min'][k]) < 0.2


def test_ab_cycles_compares_a_tree_with_itself(tmp_path):
    """bench/ab_cycles.py against this very tree: the same setpoints, ordered figures."""
    out = tmp_path / 'ab.json'
    done = subprocess.run([sys.executable, str(ROOT / 'bench' / 'ab_cycles.py'), str(ROOT),
                           '--rounds', '2', '--runs', 'turn:2', '--json', str(out)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    f = json.loads(out.read_text())['kinds']['turn']
    assert f['same_setpoints'] is True
    assert f['cycles_per_round'] == 100                     # 2 s at 50 Hz
    for k in ('this', 'other'):
        assert 0.0 < f[k]['median'] <= f[k]['p99'] <= f[k]['max']
    assert 0.2 < f['ratio_median_of_rounds']['median'] < 5.0
