"""
Signals of the node processes, from the first import on.

Started as one of the node executables, a SIGINT or SIGTERM that arrives while the modules are
still being imported (rclpy, numpy and the message packages take a moment) ends the process
at once with exit code 0: nothing exists yet that would need cleaning up (the package
``ros`` imports this module first, so this holds from its first line). ``common.run``
then replaces those handlers (``hand_signals_to_rclpy``) right before ``rclpy.init``, which
is told to install none of its own: the handlers only note the signal (``signal_received``,
``signal_count``) and the spin loop of ``common.run`` ends the node, after the node's own
exit sequence (the controller's braking and final hold) where it has one. Python's default
SIGINT handler would raise KeyboardInterrupt wherever the main thread happens to be,
even inside a finaliser, whose "Exception ignored ... KeyboardInterrupt" traceback then
litters the log of a clean shutdown.
"""

import os
import signal
import sys

EXECUTABLES = ('mpc_controller', 'mock_plant')


def _exit_now(signum, frame):
    os._exit(0)


_received = []


def _note_signal(signum, frame):
    _received.append(signum)


def hand_signals_to_rclpy() -> None:
    """Make SIGINT/SIGTERM only note themselves (call right before ``rclpy.init``)."""
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, _note_signal)


def signal_received() -> bool:
    """Return whether a SIGINT or SIGTERM arrived since ``hand_signals_to_rclpy``."""
    return bool(_received)


def signal_count() -> int:
    """Return how many SIGINTs and SIGTERMs arrived since ``hand_signals_to_rclpy``."""
    return len(_received)


if sys.argv and os.path.basename(sys.argv[0]) in EXECUTABLES:
    signal.signal(signal.SIGINT, _exit_now)
    signal.signal(signal.SIGTERM, _exit_now)
