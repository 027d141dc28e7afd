"""
Signals of the node processes, from the first import on.

Started as one of the node executables, a SIGINT or SIGTERM that arrives while the modules are
still being imported (rclpy, numpy and the message packages take a moment) ends the process
at once with exit code 0: nothing exists yet that would need cleaning up (the package
``ros`` imports this module first, so this holds from its first line). ``common.run``
then replaces those handlers (``hand_signals_to_rclpy``) right before ``rclpy.init`` installs
its own, which shut the context down and end the spin cleanly from then on. rclpy chains to
the Python handler it found; that one only notes the signal (``signal_received``). Python's
default SIGINT handler would raise KeyboardInterrupt wherever the main thread happens to be,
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


if sys.argv and os.path.basename(sys.argv[0]) in EXECUTABLES:
    signal.signal(signal.SIGINT, _exit_now)
    signal.signal(signal.SIGTERM, _exit_now)
