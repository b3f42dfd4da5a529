"""admm_node.safe_scale: the residual and tip stop both agent kinds share (StaleEstimateStop),
its resume threshold for a collective of many measurements, and the barrier rate for motions
held longer than a period."""
import math

import numpy as np
import pytest

from admm_node.safe_scale import (HOLD_FRACTION, NOISE_SIGMAS, RESUME_FALSE_HOLD,
                                  StaleEstimateStop, hold_gamma, resume_fraction)


def test_residual_above_the_threshold_stops_and_hysteresis_holds_until_half():
    gate = StaleEstimateStop(0.06, resume_fraction=0.5)
    assert gate.check(0.05, False) == ''
    assert 'measurement residual 0.070 m > 0.060 m' in gate.check(0.07, False)
    # stopped: 0.05 is below the threshold but above half of it, so it still stops
    assert 'measurement residual 0.050 m > 0.030 m' in gate.check(0.05, False)
    assert gate.check(0.029, False) == ''
    assert gate.check(0.05, False) == ''          # moving again: the full threshold applies


def test_without_hysteresis_the_threshold_is_the_same_both_ways():
    gate = StaleEstimateStop(0.06)
    assert gate.check(0.07, False) != ''
    assert gate.check(0.059, False) == ''


def test_a_contact_change_stops_that_cycle_only():
    gate = StaleEstimateStop(math.inf)
    assert gate.check(0.0, False) == ''           # the first cycle has nothing to compare with
    assert gate.check(0.0, True) == 'contact changed (a tip): the estimate has not caught up'
    assert gate.check(0.0, True) == ''
    assert gate.check(0.0, False) != ''           # a lift-off as well


def test_a_bad_resume_fraction_is_rejected():
    with pytest.raises(ValueError, match=r'resume_fraction must be in \(0, 1\], got 0.0'):
        StaleEstimateStop(0.06, resume_fraction=0.0)
    with pytest.raises(ValueError, match=r'resume_fraction must be in \(0, 1\], got 1.5'):
        StaleEstimateStop(0.06, resume_fraction=1.5)


def test_the_resume_fraction_holds_a_collective_at_rest_on_noise_alone_one_cycle_in_a_hundred():
    # Monte Carlo against the closed form: with an exact estimate and residual_stop = 6 sigma,
    # the largest of n Gaussian residuals is above the resume threshold in 1 % of the cycles
    rng = np.random.default_rng(3)
    for n in (72, 216):
        f = resume_fraction(n)
        sigma = 1.0 / NOISE_SIGMAS
        worst = np.abs(rng.normal(0.0, sigma, size=(20000, n))).max(axis=1)
        held = float(np.mean(worst > f))
        assert abs(held - RESUME_FALSE_HOLD) < 0.004, (n, held)
        # the fixed half (3 sigma) held far more often: 1 - (1 - 2 Phi(-3))^n
        assert float(np.mean(worst > 0.5)) > 0.15
    assert resume_fraction(72) < resume_fraction(216) < resume_fraction(432)
    assert resume_fraction(1, false_hold=0.5) == 0.5             # floor
    assert resume_fraction(10 ** 9, false_hold=1e-6) == 0.9      # ceiling


def test_resume_fraction_rejects_bad_counts_and_probabilities():
    with pytest.raises(ValueError, match='n_values must be >= 1, got 0'):
        resume_fraction(0)
    with pytest.raises(ValueError, match=r'false_hold must be in \(0, 1\), got 1.0'):
        resume_fraction(10, false_hold=1.0)


def test_hold_gamma_keeps_a_held_motion_to_half_the_distance_to_the_buffered_level():
    # at the nominal 10 Hz nothing changes; slower cycles get gamma dT = HOLD_FRACTION
    assert hold_gamma(2.0, [0.1, 0.12, 0.09]) == 2.0
    assert hold_gamma(2.0, []) == 2.0
    assert hold_gamma(2.0, [0.5, 0.2]) == pytest.approx(HOLD_FRACTION / 0.5)
    assert hold_gamma(2.0, [0.26]) == pytest.approx(HOLD_FRACTION / 0.30)   # rounded up
    assert hold_gamma(2.0, [30.0]) == pytest.approx(HOLD_FRACTION / 1.0)    # capped
    assert hold_gamma(2.0, [math.nan, -1.0]) == 2.0
    # first order: a motion at the bound, held for the longest interval, covers at most
    # HOLD_FRACTION of the distance d to the buffered level (g moves at gamma d per second)
    for dT in (0.1, 0.3, 0.55, 0.9):
        g = hold_gamma(2.0, [dT])
        assert g * dT <= HOLD_FRACTION + 1e-12 or g == 2.0 and 2.0 * dT <= HOLD_FRACTION


def test_hold_gamma_rejects_bad_settings():
    with pytest.raises(ValueError, match=r'fraction must be in \(0, 1\], got 0.0'):
        hold_gamma(2.0, [0.5], fraction=0.0)
    with pytest.raises(ValueError, match='cap and quantum must be positive, got 0.0 and 0.05'):
        hold_gamma(2.0, [0.5], cap=0.0)
