"""
Build the package with colcon in a scratch workspace and check what it installs.

This is what a robot with ROS 2 and colcon does (`colcon build`, then `ros2 run cob_mpc_base
<exe>`, which looks in `install/cob_mpc_base/lib/cob_mpc_base/`, and `ros2 launch
cob_mpc_base cob_mpc_base.launch.xml`, which looks in `share/cob_mpc_base/launch`). The colcon
found beside the running interpreter is used (the venv's, from `make test`), so the build
runs with the same Python and finds rclpy etc. there; otherwise the colcon on PATH.

The installed executables are run three ways: after sourcing the workspace, without sourcing
anything (started by their path), and with only the installed Python code on the path (no
ament index in the environment): the tools must find their parameter file in each case.
"""

import os
from pathlib import Path
import random
import shutil
import subprocess
import sys

import pytest

PKG = 'cob_mpc_base'
PKG_ROOT = Path(__file__).resolve().parents[1]
EXECUTABLES = (
    'mpc_controller',
    'mock_plant',
    'cob_mpc_compare',
    'cob_mpc_replay',
    'cob_mpc_play',
    'cob_mpc_record',
    'cob_mpc_demo',
)
HELP_CHECKED = ('mock_plant', 'cob_mpc_compare')
# what sourcing a workspace sets; left out of the environment of the runs without sourcing
SOURCED = ('AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH', 'PYTHONPATH', 'CMAKE_PREFIX_PATH')
# Not copied into the workspace: at the top level only ...
TOP_LEVEL_SKIP = {'build', 'install', 'log', 'demo_out', 'compare_out', 'bench_out'}
# ... and at any depth.
ANY_LEVEL_SKIP = shutil.ignore_patterns(
    '.git', '.venv*', '__pycache__', '*.egg-info', '.pytest_cache', '.hypothesis', '*.pyc')


def _ignore(directory, names):
    skipped = set(ANY_LEVEL_SKIP(directory, names))
    if Path(directory).resolve() == PKG_ROOT:
        skipped |= TOP_LEVEL_SKIP & set(names)
    return skipped


def _colcon():
    beside = Path(sys.executable).with_name('colcon')
    if beside.exists():
        return str(beside)
    found = shutil.which('colcon')
    assert found, 'colcon not found (run scripts/setup_venv.sh, or install colcon)'
    return found


def _env(tmp_path):
    env = dict(os.environ)
    env['COLCON_HOME'] = str(tmp_path / 'colcon_home')  # no user defaults/mixins
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(random.randint(1, 100))
    env.pop('COLCON_DEFAULTS_FILE', None)
    return env


def _run(cmd, **kwargs):
    proc = subprocess.run(cmd, capture_output=True, text=True, **kwargs)
    assert proc.returncode == 0, (
        f'{cmd} exited {proc.returncode}\n--- stdout\n{proc.stdout}\n--- stderr\n{proc.stderr}')
    return proc


@pytest.mark.timeout(240)
@pytest.mark.parametrize('symlink_install', [False, True], ids=['install', 'symlink-install'])
def test_colcon_build(tmp_path, symlink_install):
    ws = tmp_path / 'ws'
    shutil.copytree(PKG_ROOT, ws / 'src' / PKG, ignore=_ignore, symlinks=True)
    env = _env(tmp_path)

    cmd = [_colcon(), 'build', '--base-paths', 'src', '--event-handlers', 'console_direct+']
    if symlink_install:
        cmd.append('--symlink-install')
    _run(cmd, cwd=ws, env=env, timeout=180)

    prefix = ws / 'install' / PKG
    for exe in EXECUTABLES:
        path = prefix / 'lib' / PKG / exe
        assert path.is_file(), f'{path} missing (ros2 run would not find {exe})'
        assert os.access(path, os.X_OK), f'{path} not executable'
        shebang = path.read_text().splitlines()[0]
        assert Path(shebang[2:].split()[0]).parent == Path(sys.executable).parent, \
            f'{exe}: {shebang!r} is not the interpreter of this test ({sys.executable})'
    for rel in ('config/cob3.yaml', 'package.xml', 'launch/cob_mpc_base.launch.xml'):
        assert (prefix / 'share' / PKG / rel).is_file(), f'share/{PKG}/{rel} missing'
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PKG).is_file()

    # Use the install the way a user does: source it, then start the executables.
    def in_ws(command):
        script = f'source "{ws}/install/local_setup.bash" && {command}'
        return _run(['bash', '-c', script], cwd=tmp_path, env=env, timeout=60)

    where = in_ws(f'"{sys.executable}" -c "import {PKG}; print({PKG}.__file__)"').stdout
    assert Path(where.strip()).resolve().is_relative_to(ws.resolve()), \
        f'{PKG} imported from {where.strip()}, not from the colcon workspace'
    for exe in HELP_CHECKED:
        in_ws(f'"{prefix}/lib/{PKG}/{exe}" --help')

    # Without sourcing anything: the installed executables started by their path, elsewhere.
    bare = {k: v for k, v in env.items() if k not in SOURCED}
    compare = [str(prefix / 'lib' / PKG / 'cob_mpc_compare'), '--controllers', 'pf',
               '--no-plot', '--quiet']
    _run(compare + ['--out', str(tmp_path / 'cmp_bare')], cwd=tmp_path, env=bare, timeout=60)
    _run([str(prefix / 'lib' / PKG / 'mock_plant'), '--help'], cwd=tmp_path, env=bare,
         timeout=60)

    # Only the installed code on the Python path, no ament index in the environment: the
    # parameter file is found in the install the module lies in; with the ament index
    # (AMENT_PREFIX_PATH, as sourcing sets it) through the index.
    code = ws / 'build' / PKG if symlink_install else \
        prefix / 'lib' / f'python{sys.version_info[0]}.{sys.version_info[1]}' / 'site-packages'
    share = (ws / 'build' / PKG / 'config' if symlink_install
             else prefix / 'share' / PKG / 'config') / 'cob3.yaml'
    where = (f'import {PKG}, {PKG}.config as c; print({PKG}.__file__); '
             'print(c.default_config_path())')
    for extra in ({}, {'AMENT_PREFIX_PATH': str(prefix)}):
        run_env = dict(bare, PYTHONPATH=str(code), **extra)
        module, config = _run([sys.executable, '-c', where], cwd=tmp_path, env=run_env,
                              timeout=60).stdout.split()
        assert Path(module).is_relative_to(code), module
        assert Path(config) == share, config
        _run(compare + ['--out', str(tmp_path / f'cmp_{len(extra)}')], cwd=tmp_path,
             env=run_env, timeout=60)
