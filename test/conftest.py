"""
Settings of the whole suite, made before any test creates a ROS participant.

Fast DDS reads its default profile once per process, from ``FASTRTPS_DEFAULT_PROFILES_FILE``;
set here, it holds for this process's client nodes and, through the environment, for every
process a test starts. The profile (``fastdds_discovery.xml``) only makes a starting
participant announce itself for 2 s instead of 0.5 s, so that a test's processes find each
other when they start instead of up to 3 s later. A profile file set by the user is kept.
"""

import os
from pathlib import Path

os.environ.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE',
                      str(Path(__file__).with_name('fastdds_discovery.xml')))
