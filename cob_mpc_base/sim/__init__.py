"""The closed loop without DDS: the controller pipeline driving the plant, and its run log."""

from .closed_loop import hold_schedule, simulate
from .runlog import command_at, RunLog, runlog_from_topics

__all__ = ['command_at', 'hold_schedule', 'RunLog', 'runlog_from_topics', 'simulate']
