"""
The garbage collector's work after the publish (``ros/collector.py``).

Oracles: ``gc.get_count`` and weak references to cyclic garbage (freed only by a
collection). Each test sets a threshold high enough that the automatic collector does not
run while it allocates, and restores the interpreter's settings.
"""

import gc
import weakref

from cob_mpc_base.ros.collector import Collector
import pytest

THRESHOLD = 20000


class _Cycle:
    """An object in a reference cycle with itself: only the cyclic collector frees it."""

    def __init__(self):
        self.me = self


@pytest.fixture
def quiet_gc():
    old, was = gc.get_threshold(), gc.isenabled()
    gc.enable()
    gc.set_threshold(THRESHOLD, 10, 10)
    gc.collect()
    yield
    gc.set_threshold(*old)
    if not was:
        gc.disable()


def _garbage(count: int):
    """Make ``count`` cyclic garbage objects; return weak references to them."""
    refs = []
    for _ in range(count):
        refs.append(weakref.ref(_Cycle()))
    return refs


def test_nothing_before_half_the_threshold(quiet_gc):
    c = Collector()
    refs = _garbage(THRESHOLD // 8)
    assert gc.get_count()[0] < THRESHOLD // 2
    assert c.after_tick() == -1
    assert all(r() is not None for r in refs)          # still there: nothing collected
    assert c.collections == [0, 0, 0]


def test_collects_generation_0_past_half_the_threshold(quiet_gc):
    c = Collector()
    refs = _garbage(THRESHOLD // 4 + 100)               # (each: the object and its dict)
    assert gc.get_count()[0] >= THRESHOLD // 2
    assert c.after_tick() == 0
    assert all(r() is None for r in refs)              # the cycles are freed
    assert gc.get_count()[0] < 100
    assert c.collections == [1, 0, 0]


def test_older_generations_when_their_counts_are_due(quiet_gc):
    c = Collector()
    gens = []
    for _ in range(140):
        for _ in range(THRESHOLD // 2 + 100):
            _Cycle()                            # garbage at once, counted until collected
        _, c1, c2 = gc.get_count()
        # CPython's choice: the oldest generation whose count is past its threshold
        want = 2 if c2 > 10 else 1 if c1 > 10 else 0
        gens.append(c.after_tick())
        assert gens[-1] == want
        after = gc.get_count()                  # that generation and the younger ones reset
        assert after[0] < 50 and all(after[g] == 0 for g in range(1, want + 1))
    assert gens[:11] == [0] * 11 and gens[11] == 1 and 2 in gens
    assert c.collections == [gens.count(0), gens.count(1), gens.count(2)]


def test_off_when_the_collector_is_off(quiet_gc):
    c = Collector()
    gc.disable()
    try:
        refs = _garbage(THRESHOLD // 4 + 100)
        assert c.after_tick() == -1
        assert all(r() is not None for r in refs)
    finally:
        gc.enable()


def test_freeze_keeps_what_survives_out_of_later_collections(quiet_gc):
    keep = [_Cycle() for _ in range(10)]
    before = gc.get_freeze_count()
    Collector.freeze()
    try:
        assert gc.get_freeze_count() >= before + len(keep)
        assert all(not any(o is k for o in gc.get_objects()) for k in keep[:2])
    finally:
        gc.unfreeze()
