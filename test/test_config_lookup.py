"""
Where the tools find config/cob3.yaml, and which sections of a parameter file a node reads.

The lookup order (source tree, ament index, the install prefix of the module, sys.prefix) on
directory trees built here; the sections on a file written here: ``/**`` first, then every
section named after the node in any namespace, later ones winning, as rcl applies them.
Over DDS: nodes started in a namespace get the values of the ``/**/<node>`` sections.
"""

import os
from pathlib import Path

from cob_mpc_base.config import default_config_path, find_config, read_param_file
import pytest
from ros_helpers import executable, PARAMS_FILE, Proc, RosTest, START_TIMEOUT, wait_until
import yaml

ROOT = Path(__file__).resolve().parents[1]
REL = Path('share') / 'cob_mpc_base' / 'config' / 'cob3.yaml'


def touch(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('/**: {}\n')
    return path


def install_prefix(base: Path, indexed: bool = True) -> Path:
    """Lay out <base>/share/cob_mpc_base/config/cob3.yaml (and its ament index entry)."""
    touch(base / REL)
    if indexed:
        touch(base / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'cob_mpc_base')
    return base


def test_the_source_tree_comes_first():
    assert Path(default_config_path()) == ROOT / 'config' / 'cob3.yaml'


def test_lookup_order(tmp_path):
    module = tmp_path / 'inst' / 'lib' / 'python3.12' / 'site-packages' / 'cob_mpc_base'
    module.mkdir(parents=True)
    index_a = install_prefix(tmp_path / 'a')
    index_b = install_prefix(tmp_path / 'b')
    not_indexed = install_prefix(tmp_path / 'c', indexed=False)
    sys_prefix = install_prefix(tmp_path / 'venv', indexed=False)
    path = os.pathsep.join(map(str, (not_indexed, index_a, index_b)))
    # the ament index: the first prefix that has the package in its index
    assert find_config(str(module), path, str(sys_prefix)) == str(index_a / REL)
    # no ament index: the prefix the module is installed in, then sys.prefix
    own = install_prefix(tmp_path / 'inst', indexed=False)
    assert find_config(str(module), '', str(sys_prefix)) == str(own / REL)
    (own / REL).unlink()
    assert find_config(str(module), '', str(sys_prefix)) == str(sys_prefix / REL)
    # a source tree (package.xml beside the config directory) wins over all of them
    src = tmp_path / 'src' / 'cob_mpc_base'
    touch(src / 'package.xml')
    touch(src / 'config' / 'cob3.yaml')
    assert find_config(str(src / 'cob_mpc_base'), path, str(sys_prefix)) == \
        str(src / 'config' / 'cob3.yaml')
    (sys_prefix / REL).unlink()
    with pytest.raises(FileNotFoundError, match='cob3.yaml not found in .*venv'):
        find_config(str(module), '', str(sys_prefix))


def test_sections_in_any_namespace(tmp_path):
    doc = {
        '/**': {'ros__parameters': {'a': 1, 'b': 1, 'c': 1, 'mpc': {'horizon': 8}}},
        '/**/mpc_controller': {'ros__parameters': {'b': 2, 'c': 2}},
        '/base/mpc_controller': {'ros__parameters': {'c': 3}},
        '/**/mock_plant': {'ros__parameters': {'a': 9, 'rate': 50.0}},
        '/**/mpc_controller_2': {'ros__parameters': {'a': 7}},
        'mpc': {'ros__parameters': {'a': 8}},
    }
    path = tmp_path / 'p.yaml'
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    assert read_param_file(str(path)) == {'a': 1, 'b': 2, 'c': 3, 'mpc.horizon': 8}
    assert read_param_file(str(path), 'mock_plant') == {'a': 9, 'b': 1, 'c': 1,
                                                        'mpc.horizon': 8, 'rate': 50.0}
    path.write_text('mpc_controller:\n  ros__parameters: {b: 5}\n/**:\n  ros__parameters: '
                    '{b: 4}\n')
    assert read_param_file(str(path)) == {'b': 5}         # /** first, whatever the file order


def test_the_package_file_names_its_nodes_in_any_namespace():
    doc = yaml.safe_load(PARAMS_FILE.read_text())
    assert list(doc) == ['/**', '/**/mpc_controller', '/**/mock_plant']


@pytest.fixture
def ros(tmp_path):
    with RosTest(tmp_path) as r:
        yield r


@pytest.mark.timeout(60)
def test_namespaced_nodes_get_their_sections(ros, tmp_path):
    doc = yaml.safe_load(PARAMS_FILE.read_text())
    doc['/**/mpc_controller']['ros__parameters'].update(controller='pf', cmd_vel_timeout=0.5)
    doc['/**/mock_plant']['ros__parameters'].update(rate=50.0, steer_rate_bias=[0.1] * 4)
    params = tmp_path / 'params.yaml'
    params.write_text(yaml.safe_dump(doc))
    # the same section without /**/: rcl applies it to /mock_plant only
    doc['mock_plant'] = doc.pop('/**/mock_plant')
    bare = tmp_path / 'bare.yaml'
    bare.write_text(yaml.safe_dump(doc))
    for exe, ns, path in (('mpc_controller', '/base', params), ('mock_plant', '/base', params),
                          ('mock_plant', '/a/b', params), ('mock_plant', '/c', bare)):
        name = exe + ns.replace('/', '_')
        cmd = [executable(exe), '--ros-args', '--params-file', str(path), '-r', f'__ns:={ns}']
        ros.procs.append(Proc(name, cmd, ros.env, tmp_path / f'{name}.log'))
    wait_until(lambda: all(ros.others(ns + '/joint_states') for ns in ('/base', '/a/b', '/c')),
               START_TIMEOUT, 'the plants')
    assert ros.get_parameters('/base/mpc_controller', 'controller', 'cmd_vel_timeout') == \
        ['pf', 0.5]
    for ns in ('/base', '/a/b'):
        assert ros.get_parameters(ns + '/mock_plant', 'rate', 'steer_rate_bias') == \
            [50.0, [0.1] * 4]
    assert ros.get_parameters('/c/mock_plant', 'rate', 'steer_rate_bias') == [100.0, [0.0] * 4]
