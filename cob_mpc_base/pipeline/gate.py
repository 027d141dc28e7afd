"""
The command gate: what the controller is allowed to do this period.

Between the inputs (``cmd_vel``, the measured joint states, the e-stop, a request to exit)
and ``BaseController`` sits one policy, kept free of ROS so that it can be tested without
DDS. The node feeds it what arrives, with the time it arrived (any clock in seconds: the
node's, so simulated time works), and asks it once per period what to do:

- ``WAIT``: no valid joint states yet: publish nothing (no steer angle is known, and any
  position target would turn the wheels of a position-controlled driver).
- ``RUN``: run the controller with ``twist`` (None: no valid command, stop) and
  ``feedback_ok`` (False: joint states stale, bring the base to rest and hold the
  steering); ``reset`` first: restart the controller from the measured angles.
- ``HOLD``: the e-stop is on: drive rates 0, steering held where it was when the e-stop
  came, whatever ``cmd_vel`` says. After the release the controller restarts from the
  measured wheel state (the wheels may have been moved by hand) as soon as the joint
  states are fresh, and only then follows ``cmd_vel`` again.
- ``BRAKE``: the node is asked to exit: the last setpoints are slowed down in time, all
  wheels by one factor (they stay on one ICM), as fast as the acceleration limits allow;
  ``steer_rate`` and ``drive_rate`` are the rates to send.
- ``FINAL``: the last message: a hold (drive rates 0, steering at the measured angles);
  then the node ends. Reached when the braking is done, at once on a second request or
  when the e-stop already holds the base, or after ``exit_timeout`` in any case.

Commands: a non-finite twist is refused (the last good one ages out after
``cmd_vel_timeout``); a huge one is scaled down first, keeping its direction, so that no
later arithmetic overflows. A stamped command (``command(..., stamp=...)``) stamped no later
than the last one taken is out of date (delayed, or a duplicate) and refused, unless the
last one has timed out meanwhile (a source restarted with another clock is followed again).
"""

from dataclasses import dataclass, field
import math
from typing import List, Optional, Sequence, Tuple

import numpy as np

from .limits import ACC_MARGIN    # the braking uses this share of each acceleration limit

WAIT, RUN, HOLD, BRAKE, FINAL = 'wait', 'run', 'hold', 'brake', 'final'
HUGE_TWIST = 1e3          # components beyond this are scaled down first (no float overflow)

Twist = Tuple[float, float, float]


@dataclass(frozen=True)
class GateSettings:
    """Timeouts [s], the control period [s] and the joint acceleration limits [rad/s^2]."""

    cmd_vel_timeout: float = 0.2
    joint_state_timeout: float = 0.1
    period: float = 0.02
    steer_acc: float = 120.0
    drive_acc: float = 25.0
    exit_timeout: float = 2.0


@dataclass
class Decision:
    """What to do this period (see the module docstring for the actions)."""

    action: str
    twist: Optional[Twist] = None
    feedback_ok: bool = False
    reset: bool = False
    steer_rate: Optional[np.ndarray] = None       # BRAKE: the rates to send
    drive_rate: Optional[np.ndarray] = None
    events: List[Tuple[str, str]] = field(default_factory=list)   # (level, text) to log


def brake_step(lim: GateSettings, steer_rate0: np.ndarray, drive_rate0: np.ndarray) -> float:
    """
    Return how much the time scale of a stop from these rates may drop per period.

    All rates are scaled by one factor s (1 -> 0), so the wheels stay on one ICM; s drops
    as fast as the steer and drive acceleration limits allow for the largest rate.
    """
    sr, dr = float(np.abs(steer_rate0).max(initial=0.0)), float(np.abs(drive_rate0).max(
        initial=0.0))
    steps = [1.0]
    if sr > 0.0:
        steps.append(ACC_MARGIN * lim.steer_acc * lim.period / sr)
    if dr > 0.0:
        steps.append(ACC_MARGIN * lim.drive_acc * lim.period / dr)
    return min(steps)


def scale_twist(twist: Sequence[float]) -> Optional[Twist]:
    """Return a finite twist as floats (huge ones scaled down, direction kept); else None."""
    v = tuple(float(x) for x in twist)
    if not all(math.isfinite(x) for x in v):
        return None
    big = max(abs(x) for x in v)
    if big > HUGE_TWIST:
        v = tuple(x * (HUGE_TWIST / big) for x in v)
    return v


def _age(now: float, then: Optional[float]) -> float:
    return math.inf if then is None else now - then


def _graced(age: float, grace: float) -> float:
    """Return an age with a stall of ``grace`` [s] not counted (never below 0)."""
    return max(0.0, age - grace) if grace > 0.0 else age


class CommandGate:
    """Timeouts, feedback loss, e-stop and exit: one decision per control period."""

    def __init__(self, settings: GateSettings):
        self.settings = settings
        self.cmd: Twist = (0.0, 0.0, 0.0)
        self.cmd_time: Optional[float] = None
        self.cmd_stamp: Optional[float] = None   # header stamp of the last stamped command
        self.fb_time: Optional[float] = None
        self.estop = False               # the e-stop input
        self.holding = False             # held since an e-stop, until the restart
        self._fb_lost = False
        self._need_reset = True
        self._cmd_fresh = False
        self._exit_time: Optional[float] = None
        self._exit_now = False
        self._brake = None               # (steer_rate0, drive_rate0, step, scale)

    # ------------------------------------------------------------ inputs
    def command(self, twist: Sequence[float], now: float,
                stamp: Optional[float] = None) -> bool:
        """
        Take a cmd_vel; return False (and keep the last one) if it is not finite.

        ``stamp`` [s]: the header stamp of a stamped command (None or <= 0: unstamped);
        check ``in_order`` first, a stamp taken here is what later ones are judged by.
        """
        v = scale_twist(twist)
        if v is None:
            return False
        self.cmd, self.cmd_time = v, now
        if stamp is not None and stamp > 0.0:
            self.cmd_stamp = float(stamp)
        return True

    def in_order(self, stamp: float, now: float) -> bool:
        """
        Tell whether a stamped command is newer than the last one taken.

        An unstamped one (stamp <= 0) always is; one stamped at or before the last taken
        stamp is not (out of order, or a duplicate), unless that command has timed out.
        """
        if not stamp > 0.0 or self.cmd_stamp is None:
            return True
        if stamp > self.cmd_stamp:
            return True
        return not -self.settings.period <= self.cmd_age(now) <= self.settings.cmd_vel_timeout

    def feedback(self, now: float) -> None:
        """Note that valid joint states arrived."""
        self.fb_time = now

    def set_estop(self, active: bool, now: float) -> List[Tuple[str, str]]:
        """Take the e-stop state; return what to log."""
        active = bool(active)
        if active == self.estop:
            return []
        self.estop = active
        if active:
            self.holding = True
            return [('warning', 'emergency stop: drive rates 0, steering held')]
        return [('info', 'emergency stop released: restarting from the measured wheel '
                         'state')]

    def request_exit(self, now: float, immediate: bool = False) -> None:
        """Ask to end: brake and hold (``immediate``: hold at once, e.g. a second signal)."""
        if self._exit_time is None:
            self._exit_time = now
        self._exit_now = self._exit_now or immediate

    @property
    def exiting(self) -> bool:
        """Tell whether an exit was requested."""
        return self._exit_time is not None

    def cmd_age(self, now: float) -> float:
        """Return the age of the last good command [s] (inf if none)."""
        return _age(now, self.cmd_time)

    def feedback_age(self, now: float) -> float:
        """Return the age of the last valid joint states [s] (inf if none)."""
        return _age(now, self.fb_time)

    def feedback_ok(self, now: float, grace: float = 0.0) -> bool:
        """
        Tell whether the joint states are fresh (a little from the future is fine).

        ``grace`` [s]: a stall of the node not to count in the age (see ``step``).
        """
        age = _graced(self.feedback_age(now), grace)
        return -self.settings.period <= age <= self.settings.joint_state_timeout

    # ------------------------------------------------------------ one period
    def step(self, now: float, at_rest: bool, steer_rate: Optional[Sequence[float]] = None,
             drive_rate: Optional[Sequence[float]] = None, grace: float = 0.0) -> Decision:
        """
        Decide this period's action.

        ``at_rest``: the controller's setpoints are all zero rates; ``steer_rate`` and
        ``drive_rate``: the rates sent last period (where a braking starts from).
        ``grace`` [s]: how long the node itself was held up before this call (a late tick);
        the inputs sent meanwhile may not have been received yet (a stalled process holds
        up its middleware too), so that much of their age is not counted (the next call
        judges the real ages).
        """
        if self.fb_time is None:
            return Decision(FINAL if self.exiting else WAIT)
        grace = float(grace) if grace > 0.0 and math.isfinite(grace) else 0.0
        events: List[Tuple[str, str]] = []
        fb_ok = self.feedback_ok(now, grace)
        if not fb_ok:
            if not self._fb_lost:
                events.append(('warning', f'joint_states lost (last valid one '
                                          f'{self.feedback_age(now):.3f} s ago): stopping '
                                          f'the base, steering held'))
            self._fb_lost, self._need_reset = True, True
        elif self._fb_lost:
            self._fb_lost = False
            events.append(('info', 'joint_states are back'))
        if self.exiting:
            return self._exit_step(now, steer_rate, drive_rate, fb_ok, events)
        if self.holding:
            if self.estop or not fb_ok:
                return Decision(HOLD, feedback_ok=fb_ok, events=events)
            self.holding, self._need_reset = False, False
            return Decision(RUN, self._command(now, grace, events), True, reset=True,
                            events=events)
        reset = False
        if fb_ok and self._need_reset:
            self._need_reset = False
            reset = at_rest
        return Decision(RUN, self._command(now, grace, events), fb_ok, reset=reset,
                        events=events)

    def _command(self, now: float, grace: float, events) -> Optional[Twist]:
        s = self.settings
        fresh = -s.period <= _graced(self.cmd_age(now), grace) <= s.cmd_vel_timeout
        if self._cmd_fresh and not fresh:
            events.append(('info', f'cmd_vel timed out ({s.cmd_vel_timeout} s): stopping'))
        self._cmd_fresh = fresh
        return self.cmd if fresh else None

    def _exit_step(self, now, steer_rate, drive_rate, fb_ok, events) -> Decision:
        s = self.settings
        if self._exit_now or self.holding or now - self._exit_time >= s.exit_timeout:
            return Decision(FINAL, feedback_ok=fb_ok, events=events)
        if self._brake is None:
            sr0 = np.zeros(0) if steer_rate is None else np.asarray(steer_rate, float).copy()
            dr0 = np.zeros(0) if drive_rate is None else np.asarray(drive_rate, float).copy()
            self._brake = [sr0, dr0, brake_step(s, sr0, dr0), 1.0]
        sr0, dr0, step, scale = self._brake
        scale = max(0.0, scale - step)
        self._brake[3] = scale
        if scale == 0.0 or not (len(sr0) or len(dr0)):
            return Decision(FINAL, feedback_ok=fb_ok, events=events)
        return Decision(BRAKE, feedback_ok=fb_ok, steer_rate=scale * sr0,
                        drive_rate=scale * dr0, events=events)
