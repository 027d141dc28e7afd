"""
The garbage collector's work moved after the command's publish.

CPython's cyclic garbage collector runs at whichever allocation takes the count of new
objects past its threshold (700 by default): in the controller node mostly inside the
controller's work, before the command is published (0.1-0.3 ms, in 1-2 % of the periods).
A full collection walks every object of the process (about 10 ms for the controller's),
wherever it falls.

``Collector`` does that work at the end of the period instead: ``after_tick`` runs the
collection that is due soon once half the threshold is pending (the automatic collector
stays on, for a period that allocates more than the other half), of the generation
CPython's counts call for. ``freeze`` (at start-up) collects once and moves the objects
that survive (modules, the controllers built, the route tables) out of every later
collection (``gc.freeze``), so a full collection walks only what the loop made since. The
collector frees the same objects either way, at another moment; what the controller
computes is untouched.
"""

import gc
from typing import List

EARLY = 0.5              # share of generation 0's threshold pending: collect after the publish


class Collector:
    """Run the garbage collector's due work where the node chooses (after the publish)."""

    def __init__(self, early: float = EARLY):
        self.early = float(early)
        self.collections: List[int] = [0, 0, 0]    # per generation, run by after_tick

    @staticmethod
    def freeze() -> None:
        """Collect once, then keep the objects that survive out of every later collection."""
        gc.collect()
        gc.freeze()

    def after_tick(self) -> int:
        """
        Run the collection due soon, now; return its generation (-1: none was due).

        Due: generation 0 holds at least ``early`` of its threshold of new objects. The
        generation is the oldest whose count is past its threshold, as CPython picks it
        (without its rule that defers a full collection while few objects would be
        examined for the first time: after ``freeze`` a full collection is cheap).
        Nothing when the collector is off (``gc.disable``) or its threshold is 0.
        """
        if not gc.isenabled():
            return -1
        t0, t1, t2 = gc.get_threshold()
        c0, c1, c2 = gc.get_count()
        if t0 <= 0 or c0 < self.early * t0:
            return -1
        gen = 2 if c2 > t2 else 1 if c1 > t1 else 0
        gc.collect(gen)
        self.collections[gen] += 1
        return gen
