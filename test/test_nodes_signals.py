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


# A node with an exit sequence whose timer fails once: the error is logged, the sequence
# runs (here: three more periods, then "finished") and the exit code is 1.
FAILING_NODE = """
import sys
import rclpy.node
from cob_mpc_base.ros import common

class Failing(rclpy.node.Node):
    def __init__(self, parameter_overrides):
        super().__init__('failing', parameter_overrides=parameter_overrides)
        self.ticks, self.exiting, self.finished = 0, False, False
        self.create_timer(0.01, self.tick)

    def tick(self):
        self.ticks += 1
        if self.exiting:
            print('EXIT TICK', flush=True)
            self.left -= 1
            self.finished = self.left == 0
        elif self.ticks == 5:
            raise RuntimeError('boom')

    def request_exit(self, immediate=False):
        print('EXIT REQUESTED', flush=True)
        self.exiting, self.left = True, 3
        return True

    def finish_now(self):
        print('FINISH NOW', flush=True)
        self.finished = True

sys.exit(common.run(Failing, 'failing', 'usage'))
"""


def test_an_unhandled_error_runs_the_exit_sequence_and_exits_1(tmp_path):
    with RosTest(tmp_path) as ros:
        p = Proc('failing', [sys.executable, '-c', FAILING_NODE], ros.env,
                 tmp_path / 'failing.log')
        try:
            wait_until(lambda: not p.alive(), 15.0, 'the failing node to end')
        finally:
            rc = p.stop(signal.SIGKILL)
        out = p.output().split(FAILING_NODE.strip()[-40:], 1)[1]     # after the command
        assert rc == 1, out[-2000:]
        assert 'unhandled error' in out and 'boom' in out, out[-2000:]
        assert out.count('EXIT REQUESTED') == 1 and out.count('EXIT TICK') == 3, out[-2000:]
        assert 'FINISH NOW' not in out, out[-2000:]
