"""Figures of merit (doc/design.md, 16) on signals whose answers are known in closed form."""

from cob_mpc_base.evaluation.metrics import REVERSAL_THRESHOLD, reversals
import numpy as np


def test_a_sine_reverses_once_per_half_period_after_the_first():
    t = np.linspace(0.0, 5.0, 5001)                  # 5 periods of a 1 Hz sine
    assert reversals(np.sin(2 * np.pi * t)) == 9     # 10 half waves, 9 sign changes
    assert reversals(-np.sin(2 * np.pi * t)) == 9
    assert reversals(0.3 * np.sin(2 * np.pi * 0.5 * t)) == 4


def test_the_dead_band_hides_noise_and_small_wiggles():
    rng = np.random.default_rng(1)
    noise = rng.uniform(-0.9, 0.9, 2000) * REVERSAL_THRESHOLD
    assert reversals(noise) == 0
    assert reversals(1.0 + noise) == 0
    # wiggles of +-0.04 around zero between two real swings count for nothing
    sig = np.r_[np.ones(10), 0.04 * np.sin(np.linspace(0, 20, 200)), np.ones(10)]
    assert reversals(sig) == 0
    assert reversals(np.r_[sig, -np.ones(10)]) == 1


def test_touching_zero_is_not_a_reversal():
    t = np.linspace(0.0, 3.0, 3001)
    assert reversals(np.abs(np.sin(2 * np.pi * t))) == 0       # |sin| never goes negative
    assert reversals(np.r_[np.ones(5), np.zeros(50), np.ones(5)]) == 0


def test_square_wave_and_threshold():
    sq = np.tile(np.r_[np.full(7, 2.0), np.full(7, -2.0)], 6)   # 12 plateaus
    assert reversals(sq) == 11
    assert reversals(sq, threshold=2.5) == 0
    assert reversals(np.array([])) == 0
    assert reversals(np.array([0.06, -0.06, 0.06])) == 2
