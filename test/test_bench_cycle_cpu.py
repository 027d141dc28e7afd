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


def test_the_node_benchmarks_commands_offline(capsys):
    bench = _bench()
    turn = bench.turn_run(2.0)                   # bench/tick_cpu.py's command, 50 Hz
    assert len(turn.events) == 100 and turn.duration == 2.0
    for k in (0, 1, 57, 99):
        t, (vx, vy, w) = turn.events[k]
        a = 0.5 * k / 50.0                       # its direction turns at 0.5 rad/s
        assert t == k / 50.0
        assert np.allclose([vx, vy, w], [0.25 * np.cos(a), 0.25 * np.sin(a), 0.1], atol=1e-15)
    rest = bench.rest_run(3)                     # bench/latency.py's steps from rest
    assert [round(t, 9) for t, _ in rest.events] == [0.0, 0.1, 1.0, 1.1, 2.0, 2.1]
    assert [tw for _, tw in rest.events] == [(0.2, 0.0, 0.0), (0.0, 0.0, 0.0)] * 3
    assert rest.duration == 3.0
    assert bench.main(['--controller', 'pf', '--runs', 'rest:3', '--cold']) == 0
    rows = {r.split()[0]: r.split() for r in capsys.readouterr().out.splitlines()}
    assert rows['rest-step'][-1] == '3'          # the three cycles that take a step
    assert int(rows['rest'][-1]) == 150
