"""The benchmark scripts run and report what they promise (figures where a closed form says)."""

import json
from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_replay_benchmark_reports_each_controller(tmp_path):
    """bench/replay.py: the figures per controller, ratios to the first, the machine."""
    out = tmp_path / 'replay.json'
    done = subprocess.run([sys.executable, str(ROOT / 'bench' / 'replay.py'), '--repeat', '1',
                           '--controllers', 'mpc_route,mpc', '--json', str(out)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    doc = json.loads(out.read_text())
    assert list(doc['controllers']) == ['mpc_route', 'mpc']
    for c, f in doc['controllers'].items():
        assert f['realtime_factor_min'] <= f['realtime_factor_median'] \
            <= f['realtime_factor_max'], c
        assert f['realtime_factor_median'] > 1.0 and f['us_per_cycle_median'] > 0.0
        assert f['realtime_factor_cpu_median'] > 1.0     # CPU time <= wall time, roughly
        assert f['limit_violations'] == 0 and f['nonfinite'] == 0
        assert f['ticks'] == 1475                  # 27.5 s of commands + 2 s tail at 50 Hz
    assert doc['controllers']['mpc_route']['time_vs_first'] == 1.0
    assert doc['machine']['cores'] >= 1
    assert 'mpc_route' in done.stdout and 'rtf median' in done.stdout


def test_physics_benchmark_reports_the_realtime_factor_against_its_mark(tmp_path):
    """bench/physics.py: each controller's lowest CPU realtime factor against --target."""
    out = tmp_path / 'physics.json'
    done = subprocess.run([sys.executable, str(ROOT / 'bench' / 'physics.py'),
                           '--controllers', 'pf', '--seeds', '', '--thetas', '',
                           '--sweep-seeds', '', '--target', '1000', '--json', str(out)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    doc = json.loads(out.read_text())
    rtf = doc['scenarios']['builtin']['pf']['realtime_factor_cpu']
    assert doc['realtime_cpu_min'] == {'pf': {'all': rtf, 'sweeps': None}}
    assert 1.0 < rtf < 1000.0
    assert 'realtime factor (CPU), lowest per controller, against 1000x' in done.stdout
    assert 'below 1000x' in done.stdout


def test_physics_split_adds_up_and_finds_the_creep_floor(tmp_path):
    """bench/physics_split.py: the parts add up; ideal plant and closed form agree on the floor."""
    out = tmp_path / 'split.json'
    done = subprocess.run([sys.executable, str(ROOT / 'bench' / 'physics_split.py'),
                           '--controllers', 'pf', '--json', str(out)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    doc = json.loads(out.read_text())
    assert len(doc['windows']) == 4                 # theta 0.79 passes four singular points
    assert 4000.0 < doc['creep_coefficient'] < 5500.0
    floor = doc['floor_command']
    # the closed form m v (w + phi') spread over four wheels, against the ideal plant
    assert floor['closed_form_W'] == pytest.approx(floor['ideal_plant_W'], rel=0.2)
    assert 0.1 < floor['closed_form_W'] < 0.25
    pf = doc['runs']['pf']
    assert pf['external_work'] + pf['internal_work'] == pytest.approx(pf['total'], rel=1e-6)
    assert pf['steady'] + pf['near_singular'] == pytest.approx(pf['total'], rel=1e-6)
    assert sum(pf['per_wheel']) == pytest.approx(pf['total'], abs=1e-3)
    assert pf['long'] + pf['lat'] == pytest.approx(pf['total'], rel=0.02)   # tilt aside
    assert pf['cruise_W'] == pytest.approx(pf['floor_motion_W'], rel=0.2)


def test_commands_benchmark_runs_the_route_at_a_given_limit(tmp_path):
    """bench/commands.py: --seeds and --route-limit, the limit held and recorded."""
    out = tmp_path / 'commands.json'
    done = subprocess.run([sys.executable, str(ROOT / 'bench' / 'commands.py'), '--kinds',
                           'sweep', '--seeds', '0', '--controllers', 'pf,mpc_route',
                           '--steps-budget', '0', '--route-limit', '1.5', '--per-file',
                           '--json', str(out)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    doc = json.loads(out.read_text())
    assert doc['seeds'] == [0] and doc['route_limit'] == 1.5 and doc['route_rate'] == 2.0
    files = doc['kinds']['sweep']['files']['0']
    assert set(files) == {'pf', 'mpc_route'}
    # the route held to 1.5 rad/s by the desaturation; PF at the budget's 3.6 is not
    assert files['mpc_route']['max_steer_rate'] <= 1.5 * 1.01
    assert files['pf']['max_steer_rate'] > 2.0
    assert files['mpc_route']['limit_violations'] == 0
    # --per-file: the file's ratio against PF, from the figures in the json
    ratio = files['mpc_route']['max_steer_rate'] / files['pf']['max_steer_rate']
    line = [ln for ln in done.stdout.splitlines() if ln.startswith('  sweep seed 0: ')]
    assert len(line) == 1 and f'= {ratio:.3f}x' in line[0].split(',')[0], line
