"""admm_node.safe_scale.StaleEstimateStop: the residual and tip stop both agent kinds share."""
import math

import pytest

from admm_node.safe_scale import StaleEstimateStop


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
