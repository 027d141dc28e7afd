"""
Whether the target an ICM controller is given is held or moving.

A target that has stayed within ``HOLD_MOVE`` rad of one place for ``HOLD_PERIODS`` control
periods is held: the controller may take the state as close to a singular point as the
target needs (``potentials.faded_radii``). A target that keeps moving (a sweep of the
command through a row of singular points) only passes through, and every point keeps its
protection.
"""

import math

HOLD_MOVE = 0.05          # rad in (phi, theta): a target that stays this close is held
HOLD_PERIODS = 10         # control periods it must stay (0.2 s at 50 Hz)


class TargetHold:
    """
    The hold state of the target, updated once per control period.

    Before its first update it reports held (a controller asked about one target, with no
    history of commands, treats it as held).
    """

    def __init__(self, move: float = HOLD_MOVE, periods: int = HOLD_PERIODS):
        self.move, self.periods = float(move), int(periods)
        self.reset()

    def reset(self) -> None:
        """Forget the history: held until the next update."""
        self.anchor = None
        self.since = 0

    @property
    def held(self) -> bool:
        """Tell whether the target has stayed in one place long enough."""
        return self.anchor is None or self.since >= self.periods

    def update(self, phi: float, theta: float) -> bool:
        """Take this period's target; return ``held``."""
        a = self.anchor
        if a is None or not math.hypot(phi - a[0], theta - a[1]) <= self.move:
            self.anchor = (float(phi), float(theta))
            self.since = 0
        else:
            self.since += 1
        return self.held
