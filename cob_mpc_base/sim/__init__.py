"""The closed loop without DDS: the controller pipeline driving the plant, and its run log."""

from .closed_loop import command_at, hold_schedule, RunLog, runlog_from_topics, simulate

__all__ = ['command_at', 'hold_schedule', 'RunLog', 'runlog_from_topics', 'simulate']
