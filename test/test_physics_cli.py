"""
The --plant flag of cob_mpc_compare and cob_mpc_replay: physical figures only for MuJoCo.

Oracles: the floor figures are in compare.json / metrics.json exactly when the MuJoCo plant
ran, they are finite and non-negative, and a straight drive scrubs almost nothing (its
slip energy is a small fraction of the kinetic energy the base was given).
"""

import json
import math
from pathlib import Path

from cob_mpc_base.evaluation.physics import PHYSICS_KEYS
from cob_mpc_base.tools import compare, replay
import pytest

STRAIGHT = {'targets': [{'twist': [0.3, 0.0, 0.0], 'hold_s': 1.5}], 'stop_s': 0.5}


def run_compare(tmp_path, plant):
    """Run cob_mpc_compare on the straight scenario; return compare.json."""
    scen = tmp_path / 'straight.json'
    scen.write_text(json.dumps(STRAIGHT))
    out = tmp_path / plant
    rc = compare.main(['--out', str(out), '--scenario', str(scen), '--controllers', 'pf',
                       '--plant', plant, '--quiet'])
    assert rc == 0
    return json.loads((out / 'compare.json').read_text()), out


def test_compare_physical_figures_only_on_mujoco(tmp_path):
    doc, out = run_compare(tmp_path, 'mujoco')
    fig = doc['pf']
    assert doc['plant'] == 'mujoco'
    for k in PHYSICS_KEYS:
        assert math.isfinite(fig[k]) and fig[k] >= 0, k
    kinetic = 0.5 * 170.0 * 0.3 ** 2
    assert fig['slip_energy'] < 0.05 * kinetic
    assert fig['slip_lat_rms'] < 1e-3
    assert (out / 'compare_physics.png').stat().st_size > 0
    doc, out = run_compare(tmp_path, 'kinematic')
    assert not any(k in doc['pf'] for k in PHYSICS_KEYS)
    assert not (out / 'compare_physics.png').exists()


def test_replay_plant_flag():
    bag = Path(__file__).parent / 'data' / 'bags' / 'neato_person_follower'
    with pytest.raises(replay.ReplayError, match='unknown plant'):
        replay.replay(bag, plant='rigid')
    assert replay.build_parser().parse_args(['b', '--plant', 'mujoco']).plant == 'mujoco'
