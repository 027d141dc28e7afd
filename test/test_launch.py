"""
The launch file, read the way ros2 launch reads it (the launch package is not on PyPI).

launch/cob_mpc_base.launch.xml: its arguments, every executable, parameter file and argument
it names, and the nodes it starts, started here as the same command lines and checked over
DDS.

The evaluator below knows the few XML launch elements the file may use (arg, node, param,
remap; the substitutions $(var) and $(find-pkg-share cob_mpc_base); if / unless): anything
else fails the test, so the file cannot use what this check does not understand.
"""

import ast
from pathlib import Path
import re
import xml.etree.ElementTree as ET

from cob_mpc_base.config import CONTROLLERS, PARAMS
from cob_mpc_base.ros import controller_node, plant_node
import pytest
from ros_helpers import executable, Proc, RosTest, START_TIMEOUT, wait_until
from sensor_msgs.msg import JointState

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / 'launch' / 'cob_mpc_base.launch.xml'
ARGS = {'params_file', 'namespace', 'controller', 'use_mock_plant', 'cmd_vel_topic',
        'joint_states_topic', 'joint_command_topic', 'odom_topic', 'emergency_stop_topic'}
# the topics of each node a remap may rename (names of the nodes' interface)
TOPICS = {'mpc_controller': {'cmd_vel', 'joint_states', 'joint_command', 'odom',
                             'emergency_stop'},
          'mock_plant': {'joint_states', 'joint_command'}}
NODE_NAMES = {'mpc_controller': controller_node.NODE_NAME, 'mock_plant': plant_node.NODE_NAME}
NODE_PARAMS = {'mpc_controller': {p.name for p in PARAMS + controller_node.OWN_PARAMS},
               'mock_plant': {p.name for p in plant_node.CORE_PARAMS + plant_node.OWN_PARAMS}}


def setup_py():
    """Return (console scripts, data_files) of setup.py, read from its syntax tree."""
    tree = ast.parse((ROOT / 'setup.py').read_text())
    call = next(n for n in ast.walk(tree) if isinstance(n, ast.Call)
                and getattr(n.func, 'id', '') == 'setup')
    kw = {k.arg: k.value for k in call.keywords}
    scripts = {}
    for item in ast.literal_eval(kw['entry_points'])['console_scripts']:
        name, target = (s.strip() for s in item.split('='))
        scripts[name] = target
    return scripts, ast.unparse(kw['data_files'])


def share_dir() -> Path:
    """Return the tree $(find-pkg-share cob_mpc_base) stands for: the installed layout."""
    _, data_files = setup_py()
    # config/*.yaml -> share/cob_mpc_base/config, launch/*.launch.xml -> share/.../launch
    assert "'config'), sorted(glob('config/*.yaml'))" in data_files, data_files
    assert "'launch'), sorted(glob('launch/*.launch.xml'))" in data_files, data_files
    return ROOT


def substitute(text: str, args: dict) -> str:
    """Resolve $(var NAME) and $(find-pkg-share cob_mpc_base); fail on anything else."""
    def one(m):
        kind, _, value = m.group(1).partition(' ')
        if kind == 'var':
            assert value in args, f'$(var {value}) names no declared argument'
            return args[value]
        if kind == 'find-pkg-share':
            assert value == 'cob_mpc_base', f'$(find-pkg-share {value}): another package'
            return str(share_dir())
        raise AssertionError(f'substitution $({m.group(1)}) not understood by this test')
    out = re.sub(r'\$\(([^()]*)\)', one, text)
    assert '$(' not in out, out
    return out


def truth(text: str) -> bool:
    assert text.lower() in ('true', 'false', '1', '0'), f'condition {text!r}'
    return text.lower() in ('true', '1')


def evaluate(overrides=None):
    """Return (declared argument defaults, the nodes started with these launch arguments)."""
    root = ET.parse(LAUNCH).getroot()
    assert root.tag == 'launch'
    args, declared = {}, {}
    for el in root:
        assert el.tag in ('arg', 'node'), f'element <{el.tag}> not understood by this test'
        if el.tag == 'arg':
            assert el.get('description'), f'argument {el.get("name")} without description'
            declared[el.get('name')] = el.get('default')
            args[el.get('name')] = substitute(el.get('default', ''), args)
    unknown = set(overrides or {}) - set(args)
    assert not unknown, f'no such launch arguments: {unknown}'
    args.update(overrides or {})
    nodes = []
    for el in root.iter('node'):
        if 'if' in el.attrib and not truth(substitute(el.get('if'), args)):
            continue
        if 'unless' in el.attrib and truth(substitute(el.get('unless'), args)):
            continue
        node = {k: substitute(v, args) for k, v in el.attrib.items()
                if k not in ('if', 'unless')}
        node['param_files'], node['params'], node['remaps'] = [], {}, []
        for child in el:
            a = {k: substitute(v, args) for k, v in child.attrib.items()}
            if child.tag == 'param' and 'from' in a:
                node['param_files'].append(a['from'])
            elif child.tag == 'param':
                node['params'][a['name']] = a['value']
            elif child.tag == 'remap':
                node['remaps'].append((a['from'], a['to']))
            else:
                raise AssertionError(f'<{child.tag}> in a node not understood by this test')
        nodes.append(node)
    return declared, nodes


def command_line(node):
    """Return the command line ros2 launch runs for a node (launch_ros's arguments)."""
    cmd = [executable(node['exec']), '--ros-args', '-r', f'__node:={node["name"]}']
    if node.get('namespace'):
        ns = node['namespace']
        cmd += ['-r', '__ns:=' + (ns if ns.startswith('/') else '/' + ns)]
    for path in node['param_files']:
        cmd += ['--params-file', path]
    for k, v in node['params'].items():
        cmd += ['-p', f'{k}:={v}']
    for a, b in node['remaps']:
        cmd += ['-r', f'{a}:={b}']
    return cmd


def test_arguments_and_defaults():
    declared, nodes = evaluate()
    assert set(declared) == ARGS
    assert declared['use_mock_plant'] == 'false' and declared['namespace'] == ''
    assert declared['controller'] in CONTROLLERS
    assert [n['exec'] for n in nodes] == ['mpc_controller']      # no plant by default
    _, nodes = evaluate({'use_mock_plant': 'true'})
    assert [n['exec'] for n in nodes] == ['mpc_controller', 'mock_plant']


def test_everything_it_names_exists():
    scripts, _ = setup_py()
    _, nodes = evaluate({'use_mock_plant': 'true'})
    for node in nodes:
        assert node['pkg'] == 'cob_mpc_base'
        assert node['exec'] in scripts, f'{node["exec"]} is no console script of setup.py'
        assert node['name'] == NODE_NAMES[node['exec']]
        for path in node['param_files']:
            assert Path(path).is_file(), path
            assert Path(path).resolve() == (ROOT / 'config' / 'cob3.yaml').resolve()
        for name, value in node['params'].items():
            assert name in NODE_PARAMS[node['exec']], f'{name}: no parameter of {node["exec"]}'
        assert node['params'].get('controller', CONTROLLERS[0]) in CONTROLLERS
        for a, b in node['remaps']:
            assert a in TOPICS[node['exec']], f'{node["exec"]} has no topic {a}'
            assert b, f'remap of {a} to nothing'


@pytest.fixture
def ros(tmp_path):
    with RosTest(tmp_path) as r:
        yield r


@pytest.mark.timeout(60)
def test_the_nodes_it_starts_come_up_as_named(ros, tmp_path):
    _, nodes = evaluate({'use_mock_plant': 'true', 'namespace': 'base', 'controller': 'pf',
                         'cmd_vel_topic': '/nav/cmd_vel'})
    for node in nodes:
        ros.procs.append(Proc(node['name'], command_line(node), ros.env,
                              tmp_path / f'{node["name"]}.log'))
    jc = ros.record('/base/joint_command', JointState)
    ros.wait_flowing(jc)                     # the controller drives the plant: both are up
    wait_until(lambda: {('mpc_controller', '/base'), ('mock_plant', '/base')}
               <= set(ros.node.get_node_names_and_namespaces()), START_TIMEOUT, 'the nodes')
    assert ros.others('/nav/cmd_vel', 'sub') and not ros.others('/base/cmd_vel', 'sub')
    assert [i.node_name for i in ros.others('/base/joint_states')] == ['mock_plant']
    assert ros.get_parameters('/base/mpc_controller', 'controller') == ['pf']
