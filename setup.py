"""Packaging for cob_mpc_base (ament_python; also installable with plain pip)."""

from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'cob_mpc_base'
# the same as in package.xml (a test checks)
MAINTAINER = 'Cobmpcbase maintainers'
MAINTAINER_EMAIL = 'maintainers@users.noreply.cobmpcbase.example'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'config'), sorted(glob('config/*.yaml'))),
        (os.path.join('share', package_name, 'launch'), sorted(glob('launch/*.launch.xml'))),
    ],
    install_requires=['numpy', 'scipy', 'pyyaml', 'rosbags', 'matplotlib', 'mujoco'],
    zip_safe=True,
    maintainer=MAINTAINER,
    maintainer_email=MAINTAINER_EMAIL,
    description='MPC base controller for the Care-O-bot omnidirectional base.',
    license='Apache-2.0',
    # `colcon test` runs pytest when it finds pytest here (setuptools >= 72 no longer knows
    # `tests_require` and only warns about it).
    extras_require={'test': ['pytest', 'pytest-timeout', 'hypothesis']},
    entry_points={
        'console_scripts': [
            'mpc_controller = cob_mpc_base.ros.controller_node:main',
            'mock_plant = cob_mpc_base.ros.plant_node:main',
            'cob_mpc_compare = cob_mpc_base.tools.compare:main',
            'cob_mpc_replay = cob_mpc_base.tools.replay:main',
            'cob_mpc_play = cob_mpc_base.tools.bag_live:play_main',
            'cob_mpc_record = cob_mpc_base.tools.bag_live:record_main',
            'cob_mpc_demo = cob_mpc_base.tools.demo:main',
        ],
    },
)
