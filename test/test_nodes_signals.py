"""A signal ends a node executable cleanly wherever its main thread happens to be."""

import signal
import sys

from ros_helpers import Proc, RosTest, wait_until

# A node whose timer spends its time in finalisers: Python's default SIGINT handler would
# raise KeyboardInterrupt inside one, which Python reports as "Exception ignored in ...
# Traceback ... KeyboardInterrupt" and goes on.
BUSY_NODE = """
import sys
import rclpy.node
from cob_mpc_base.ros import common

class Slow:
    def __del__(self):
        sum(range(2000))

def make_node(parameter_overrides):
    node = rclpy.node.Node('busy', parameter_overrides=parameter_overrides)
    def busy():
        print('BUSY', flush=True)
        for _ in range(20000):
            Slow()
    node.create_timer(0.01, busy)
    return node

sys.exit(common.run(make_node, 'busy', 'usage'))
"""


def test_sigint_and_sigterm_in_finalisers_end_cleanly(tmp_path):
    with RosTest(tmp_path) as ros:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGINT):
            p = Proc('busy', [sys.executable, '-c', BUSY_NODE], ros.env,
                     tmp_path / f'busy{int(sig)}.log')
            try:
                wait_until(lambda: p.output().count('BUSY') >= 2, 15.0, 'the busy timer')
                rc = p.stop(sig)
            finally:
                p.stop(signal.SIGKILL)
            out = p.output()
            assert rc == 0, out[-2000:]
            assert 'Traceback' not in out and 'KeyboardInterrupt' not in out, out[-2000:]
