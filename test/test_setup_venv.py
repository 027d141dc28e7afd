"""
scripts/setup_venv.sh and its optional tf2_msgs step, on a stand-in venv (no pip, no build).

The stand-in ``python`` answers every import check and pip call with success, except the
import of tf2_msgs when told so; the build script then fails (its cmake is missing). Setup
must still succeed and say that the controller runs without TF, and skip the build when
tf2_msgs imports.
"""

import os
from pathlib import Path
import subprocess

ROOT = Path(__file__).resolve().parents[1]
SETUP = ROOT / 'scripts' / 'setup_venv.sh'
EXES = ('mpc_controller', 'mock_plant', 'cob_mpc_compare', 'cob_mpc_replay', 'cob_mpc_play',
        'cob_mpc_record', 'cob_mpc_demo')


def fake_venv(path: Path, tf2_imports: bool) -> Path:
    bin_dir = path / 'bin'
    bin_dir.mkdir(parents=True)
    fail = '' if tf2_imports else '  *tf2_msgs*) exit 1;;\n'
    python = bin_dir / 'python'
    python.write_text('#!/bin/sh\ncase "$*" in\n' + fail +
                      '  --version) echo "Python 3.12.0";;\nesac\nexit 0\n')
    python.chmod(0o755)
    for exe in EXES:
        (bin_dir / exe).write_text('#!/bin/sh\n')
        (bin_dir / exe).chmod(0o755)
    return path


def setup(venv: Path, tmp_path: Path):
    return subprocess.run(['bash', str(SETUP)], capture_output=True, text=True, timeout=60,
                          env=dict(os.environ, VENV=str(venv),
                                   CMAKE=str(tmp_path / 'no_cmake')))


def test_setup_succeeds_when_the_tf2_msgs_build_fails(tmp_path):
    done = setup(fake_venv(tmp_path / 'venv', tf2_imports=False), tmp_path)
    assert done.returncode == 0, done
    assert 'cannot build tf2_msgs' in done.stderr, done.stderr
    assert 'tf2_msgs could not be built; mpc_controller runs without TF' in done.stderr
    assert '[setup_venv] ok:' in done.stdout, done.stdout


def test_setup_skips_the_build_when_tf2_msgs_imports(tmp_path):
    done = setup(fake_venv(tmp_path / 'venv', tf2_imports=True), tmp_path)
    assert done.returncode == 0, done
    assert 'tf2_msgs' not in done.stdout + done.stderr, done
    assert '[setup_venv] ok:' in done.stdout, done.stdout
