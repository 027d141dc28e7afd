"""The demo of `make demo` runs end to end: three processes over DDS, figures, picture, bag."""

import json
import os
from pathlib import Path
import re
import subprocess
import sys

import pytest

EXE = Path(sys.executable).with_name('cob_mpc_demo')


@pytest.mark.timeout(120)
def test_demo_drives_the_script_and_reports(tmp_path):
    out = tmp_path / 'demo'
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.run([str(EXE), '--out', str(out)], env=env, capture_output=True,
                          text=True, timeout=110)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert '[demo] nodes up' in proc.stdout and 'limit violations' in proc.stdout
    fig = json.loads((out / 'figures.json').read_text())
    assert fig['nonfinite'] == 0 and fig['limit_violations'] == 0, fig
    assert 45.0 <= fig['joint_command_rate_hz'] <= 55.0, fig
    log = (out / 'logs' / 'mpc_controller.log').read_text()
    # every target reached; a loaded machine that held the plant up past the feedback
    # timeout makes the controller stop the base (rightly), and may cost one target
    missed = [i for i, t in enumerate(fig['time_to_targets']) if t is None]
    assert fig['time_to_targets'] and (not missed or (
        len(missed) == 1 and fig['machine_stalls'] > 0 and 'joint_states lost' in log)), fig
    # m/s; a clamped wheel fights ~0.1. A loaded machine that held the plant up makes it
    # step the missed periods at once, on the setpoints there then: not the controller's
    assert fig['fighting_max'] < 0.02 or (
        fig['machine_stalls'] > 0 and fig['fighting_max_outside_stalls'] < 0.02), fig
    assert fig['exit_codes'] == {'mock_plant': 0, 'mpc_controller': 0, 'cmd_vel_script': 0}
    assert (out / 'demo.png').stat().st_size > 10_000
    assert (out / 'bag' / 'metadata.yaml').exists()
    # stopped in reverse order: the controller ends while the plant still sends feedback
    # (stopping the plant first made it warn "joint_states lost" just before its exit)
    times = {}
    for line in (out / 'logs' / 'mpc_controller.log').read_text().splitlines():
        m = re.match(r'\[\w+\] \[([0-9.]+)\] \[mpc_controller\]: (.*)', line)
        if m and m.group(2).startswith(('joint_states lost', 'exiting')):
            times.setdefault(m.group(2).split()[0], []).append(float(m.group(1)))
    assert 'exiting:' in times, times
    exiting = times['exiting:'][-1]
    assert not [t for t in times.get('joint_states', []) if exiting - 0.5 < t <= exiting], times


def test_stall_figures_leave_out_the_samples_after_a_stall_of_the_plant():
    from types import SimpleNamespace

    from cob_mpc_base.config import default_config
    from cob_mpc_base.tools.demo import stall_figures
    import numpy as np
    cfg = default_config()
    t = np.r_[np.arange(0.0, 1.0, 0.01), np.arange(1.5, 2.5, 0.01)]      # 0.5 s held up
    n = len(t)
    drive = np.full((n, 4), 2.0)
    after = (t >= 1.5) & (t < 1.6)
    drive[after, 0] = 4.0                       # one wheel off for 0.1 s after the stall
    setpoints = np.arange(0.0, 2.5, 0.02)
    log = SimpleNamespace(cfg=cfg, t=setpoints, plant_t=t, plant_steer=np.zeros((n, 4)),
                          plant_drive_rate=drive, plant_steer_rate=np.zeros((n, 4)))
    fig = stall_figures(log)
    assert fig == {'machine_stalls': 1, 'fighting_max_outside_stalls': 0.0}
    drive[10, 0] = 4.0                          # and once in the steady part: counted
    assert stall_figures(log)['fighting_max_outside_stalls'] > 0.05
    # a stall of the controller (a gap in the setpoints' stamps) likewise
    log.t = np.r_[np.arange(0.0, 0.1, 0.02), np.arange(0.5, 2.5, 0.02)]
    drive[10, 0], drive[55, 0] = 2.0, 4.0       # t = 0.55: after the controller's stall
    assert stall_figures(log) == {'machine_stalls': 2, 'fighting_max_outside_stalls': 0.0}
