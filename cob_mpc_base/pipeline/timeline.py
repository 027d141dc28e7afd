"""
The setpoint timeline: how many control periods a tick stands for.

A node's control timer runs on a fixed grid, but its process can be held up now and then (a
busy PC or a virtual machine stalls a process for 0.1-0.2 s): the timer then fires once,
late, and the grid points in between are skipped. Advancing the controller by one period on
such a tick makes the setpoint timeline fall behind the clock: the drivers have carried the
last setpoint on at its rates meanwhile, and the next setpoint, one period further only,
pulls the wheels back (a jump of the setpoints against their own rates).

``Timeline.tick`` counts the grid points that really elapsed since the last tick (at least
one, at most ``max_catch_up`` seconds' worth), and ``advance`` runs the controller that
many periods, so that the setpoint published stands for the time it is sent at. Ticks up
to a period late (ordinary jitter) stand for their own grid point; only a tick a whole
period or more behind its grid counts the skipped ones.

A tick that comes late also says nothing about the inputs: the node did not run, and a
stalled process holds up the middleware's receiving threads with it, so the messages sent
meanwhile have not all been received (and stamped) by the time the late tick takes its
queues. ``Tick.stall`` is how long the node was held up beyond its grid point;
``Tick.input_age`` does not count it in an input's age, so a stall is not taken for lost
feedback or a timed-out command. The next tick, with the messages received meanwhile,
judges the real ages.

A node held up beyond ``max_catch_up`` cannot make its setpoints stand for the time they are
sent at: the periods beyond the bound are dropped (``Tick.dropped``), and the controller's
plan lags the clock by them. Nor does its plan say where the wheels are: the drivers did
whatever they do with no new setpoint for that long (carried the last one on at its rates,
held it, or stopped on a watchdog). ``Resync`` says what to do then: publish nothing on
that tick, and restart the controller from the measured wheel state (angles and rates) as
soon as joint states received after it are in; until then publish nothing (the drivers
have had no setpoint for longer already). If the feedback is lost meanwhile, the node's
feedback-loss handling takes over.
"""

from dataclasses import dataclass
import math
from typing import Optional, Sequence

MAX_CATCH_UP = 0.3          # [s]: a tick stands for at most this much time (then resync)
RUN, WAIT, RESTART = 'run', 'wait', 'restart'     # what ``Resync.step`` says


@dataclass(frozen=True)
class Tick:
    """What one timer call stands for."""

    periods: int = 1          # control periods to advance (>= 1)
    stall: float = 0.0        # [s] behind the grid (0 unless at least one period)
    dropped: int = 0          # periods beyond the catch-up bound, not caught up

    @property
    def late(self) -> bool:
        """Tell whether at least one grid point was skipped."""
        return self.periods > 1 or self.dropped > 0

    def input_age(self, age: float) -> float:
        """Return an input's age [s] as judged on this tick: the stall not counted."""
        return age if not self.stall else max(0.0, age - self.stall)


class Timeline:
    """The grid of a periodic timer, estimated from the times its calls come at."""

    def __init__(self, period: float, max_catch_up: float = MAX_CATCH_UP):
        if not (period > 0.0 and math.isfinite(period)):
            raise ValueError(f'period must be a positive number, got {period!r}')
        self.period = float(period)
        self.max_periods = max(1, int(math.floor(max_catch_up / self.period + 1e-9)))
        self.grid: Optional[float] = None      # the grid time the last tick stood for

    def reset(self) -> None:
        """Forget the grid (the next tick starts it again)."""
        self.grid = None

    def tick(self, now: float) -> Tick:
        """
        Return what a timer call at ``now`` [s] stands for, and move the grid on.

        The grid is anchored at the earliest call seen: a call that comes before its
        expected grid time moves the anchor there (the timer's latency was smaller), so the
        grid never runs ahead of the calls. A clock that jumps back starts the grid again.
        """
        now = float(now)
        p = self.period
        if self.grid is None or not math.isfinite(now) or now < self.grid:
            self.grid = now
            return Tick()
        lateness = now - (self.grid + p)        # behind the next grid point
        if lateness < 0.0:                      # earlier than expected: re-anchor
            self.grid = now
            return Tick()
        skipped = int(math.floor(lateness / p + 1e-9))
        due = 1 + skipped
        self.grid += due * p
        periods = min(due, self.max_periods)
        return Tick(periods=periods, stall=lateness if skipped else 0.0,
                    dropped=due - periods)


class Resync:
    """After a tick beyond the catch-up bound: wait for fresh joint states, then restart."""

    def __init__(self):
        self.pending = False
        self.stall = 0.0        # [s] the hold-up that made it pending

    def held_up(self, tick: Tick) -> bool:
        """
        Tell whether ``tick`` came beyond the catch-up bound (then publish nothing on it).

        The restart is then pending (``step``); a later such tick keeps it pending.
        """
        if tick.dropped <= 0:
            return False
        self.pending, self.stall = True, tick.stall
        return True

    def step(self, fresh: bool, feedback_ok: bool) -> str:
        """
        Return what a period that may run the controller does: RUN, WAIT or RESTART.

        ``fresh``: good joint states were taken in this period (all received after the
        tick that was held up, whose own take came after it); ``feedback_ok``: the
        feedback is not stale. RESTART: restart the controller from those joint states,
        then run it; WAIT: publish nothing this period. Lost feedback ends the wait (RUN:
        the feedback-loss handling brings the base to rest, then restarts from the
        measured angles).
        """
        if not self.pending:
            return RUN
        if not feedback_ok:
            self.pending = False
            return RUN
        if not fresh:
            return WAIT
        self.pending = False
        return RESTART


def advance(ctrl, twist: Optional[Sequence[float]], feedback_ok: bool, periods: int):
    """
    Run ``ctrl.update(twist, feedback_ok)`` ``periods`` (>= 1) times; return the last output.

    The controller is a ``BaseController`` (or anything with its ``update``); every period
    keeps the limits on its own, so the last setpoint is what that many on-time periods
    with these inputs would have given.
    """
    out = ctrl.update(twist, feedback_ok)
    for _ in range(int(periods) - 1):
        out = ctrl.update(twist, feedback_ok)
    return out
