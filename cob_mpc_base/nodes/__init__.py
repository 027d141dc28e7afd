"""
The rclpy nodes: thin adapters between ROS messages and the numpy control core.

``controller_node`` (executable ``mpc_controller``) and ``plant_node`` (``mock_plant``); the
helpers they share (parameters, joint states, odometry, process entry) are in ``common``.

Started as one of these executables, a SIGINT or SIGTERM that arrives while the modules are
still being imported (rclpy, numpy and the message packages take a moment) ends the process
at once with exit code 0: nothing exists yet that would need cleaning up. ``common.run``
hands the signals back (``hand_signals_to_rclpy``) right before ``rclpy.init`` installs its
own handlers, which end the node cleanly from then on.
"""

import os
import signal
import sys

EXECUTABLES = ('mpc_controller', 'mock_plant')


def _exit_now(signum, frame):
    os._exit(0)


def hand_signals_to_rclpy() -> None:
    """Restore the default SIGINT/SIGTERM handling if the import-time handlers are in place."""
    if signal.getsignal(signal.SIGINT) is _exit_now:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if signal.getsignal(signal.SIGTERM) is _exit_now:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


if sys.argv and os.path.basename(sys.argv[0]) in EXECUTABLES:
    signal.signal(signal.SIGINT, _exit_now)
    signal.signal(signal.SIGTERM, _exit_now)
