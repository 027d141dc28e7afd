"""bench/cycle_cpu.py: the same run twice has the same setpoints; a changed one is found."""

import importlib.util
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _bench():
    spec = importlib.util.spec_from_file_location('cycle_cpu', ROOT / 'bench' / 'cycle_cpu.py')
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_cycle_cpu_records_checks_and_finds_a_difference(tmp_path, capsys):
    bench = _bench()
    args = ['--controller', 'pf', '--runs', 'steps:-1']
    assert bench.main(args + ['--record', str(tmp_path)]) == 0
    assert bench.main(args + ['--check', str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert 'worst 0' in out and 'steps' in out and 'median ms' in out
    path = tmp_path / 'pf.steps-1.npz'
    data = dict(np.load(path))
    data['steer'][300, 2] += 1e-9                    # one setpoint, one wheel, one cycle
    np.savez(path, **data)
    assert bench.main(args + ['--check', str(tmp_path)]) == 1
    assert 'worst 1e-09' in capsys.readouterr().out


def test_largest_difference_counts_equal_inf_and_nan_as_equal():
    bench = _bench()
    a = np.array([1.0, np.inf, np.nan, 2.0])
    assert bench.largest_difference(a, a.copy()) == 0.0
    assert bench.largest_difference(a, np.array([1.0, np.inf, np.nan, 2.5])) == 0.5
    assert bench.largest_difference(a, np.array([1.0, 3.0, np.nan, 2.0])) == np.inf
    assert bench.largest_difference(a, a[:3]) == np.inf
