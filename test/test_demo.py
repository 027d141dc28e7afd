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
    assert fig['time_to_targets'] and all(t is not None for t in fig['time_to_targets']), fig
    assert fig['fighting_max'] < 0.02, fig          # m/s; a clamped wheel fights ~0.1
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
