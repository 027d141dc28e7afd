"""
Package metadata: every runtime import declared in package.xml, one maintainer and license.

A ROS package is recognised by its ``share/<name>/package.xml`` in the environment the tests
run in (the ROS wheels install one, as apt does), so a new message package imported by the
code and missing from package.xml fails here, before rosdep on a robot would miss it.
"""

import ast
from pathlib import Path
import sys
import xml.etree.ElementTree as ET

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / 'cob_mpc_base'
# third-party Python modules and their rosdep keys
ROSDEP = {'numpy': 'python3-numpy', 'yaml': 'python3-yaml', 'scipy': 'python3-scipy',
          'matplotlib': 'python3-matplotlib'}
# without a rosdep key: installed with pip (setup.py install_requires)
PIP_ONLY = {'rosbags', 'casadi', 'mujoco'}


def imported_modules():
    """Return the top-level names of every module the package imports (absolute imports)."""
    names = set()
    for path in PKG.rglob('*.py'):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names |= {a.name.split('.')[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names.add(node.module.split('.')[0])
    return names - set(sys.stdlib_module_names) - {'cob_mpc_base'}


def package_xml():
    return ET.parse(ROOT / 'package.xml').getroot()


def is_ros_package(name: str) -> bool:
    return (Path(sys.prefix) / 'share' / name / 'package.xml').is_file()


def test_every_runtime_import_is_declared():
    root = package_xml()
    exec_deps = {e.text for e in root.iter('exec_depend')} | \
        {e.text for e in root.iter('depend')}
    setup_text = (ROOT / 'setup.py').read_text()
    missing = []
    for name in sorted(imported_modules()):
        if name in exec_deps:
            continue
        if is_ros_package(name):
            missing.append(f'{name} (exec_depend)')
        elif name in ROSDEP:
            if ROSDEP[name] not in exec_deps:
                missing.append(f'{ROSDEP[name]} (exec_depend, for {name})')
        elif name in PIP_ONLY:
            if f"'{name}'" not in setup_text:
                missing.append(f'{name} (setup.py install_requires)')
        else:
            missing.append(f'{name}: not known to be a ROS package or a Python dependency')
    assert not missing, 'package.xml / setup.py miss: ' + ', '.join(missing)
    # the message packages the nodes use (the TF broadcast, services, e-stop, forward
    # controllers) are declared even where this environment imports them lazily
    assert {'rclpy', 'rcl_interfaces', 'std_msgs', 'std_srvs', 'tf2_msgs'} <= exec_deps


def test_the_checker_sees_ros_packages():
    assert is_ros_package('sensor_msgs') and is_ros_package('rclpy')
    assert not is_ros_package('numpy')
    assert {'rclpy', 'sensor_msgs', 'numpy'} <= imported_modules()


def test_maintainer_and_license():
    root = package_xml()
    (maintainer,) = root.findall('maintainer')
    email = maintainer.get('email')
    assert maintainer.text.strip() and '@' in email and 'todo' not in email.lower()
    assert [e.text for e in root.findall('license')] == ['Apache-2.0']
    setup_text = (ROOT / 'setup.py').read_text()
    assert f"MAINTAINER = '{maintainer.text.strip()}'" in setup_text
    assert f"MAINTAINER_EMAIL = '{email}'" in setup_text
    assert "license='Apache-2.0'" in setup_text
    text = (ROOT / 'LICENSE').read_text()
    assert text.split()[:4] == ['Apache', 'License', 'Version', '2.0,']
    assert 'END OF TERMS AND CONDITIONS' in text and len(text.splitlines()) == 202
