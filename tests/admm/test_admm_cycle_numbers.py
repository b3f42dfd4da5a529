"""The cycle-numbering rule every agent applies (admm_node.cycle_numbers.next_cycle)."""
import numpy as np
import pytest

from admm_node.cycle_numbers import next_cycle
from admm_node.sender_faults import CYCLES_AHEAD

PERIOD = 0.1


def test_first_cycle_is_the_clocks():
    assert next_cycle(-1, 4.25, PERIOD) == 42


def test_after_a_completed_cycle_every_number_runs_even_behind_the_clock():
    # a collective slower than its rate: the numbers lag the clock, none is skipped
    assert next_cycle(571, 172.7, PERIOD) == 572
    assert next_cycle(571, 172.7, PERIOD, ahead=571) == 572


def test_never_before_its_time():
    assert next_cycle(42, 4.29, PERIOD) is None
    assert next_cycle(42, 4.30, PERIOD) == 43
    # an aborted cycle waits for the next tick too (no start-abort loop within one period)
    assert next_cycle(42, 4.29, PERIOD, aborted=True) is None


def test_after_an_aborted_cycle_the_agent_is_back_on_the_clock():
    assert next_cycle(571, 172.75, PERIOD, aborted=True) == 1727
    assert next_cycle(571, 172.75, PERIOD, ahead=600, aborted=True) == 1727


@pytest.mark.parametrize('aborted', [False, True])
def test_a_neighbour_ahead_is_followed_up_to_the_window(aborted):
    assert next_cycle(100, 17.35, PERIOD, ahead=160, aborted=aborted) == (
        173 if aborted else 160)
    assert next_cycle(100, 17.35, PERIOD, ahead=173 + CYCLES_AHEAD, aborted=aborted) == \
        173 + CYCLES_AHEAD
    # further ahead than a correct agent can be: not followed
    assert next_cycle(100, 17.35, PERIOD, ahead=174 + CYCLES_AHEAD, aborted=aborted) == (
        173 if aborted else 101)


def _starts_in(duration, last, t0, aborted, seed):
    """Cycles a holding agent starts (each aborted at once, as for a faulty neighbour) in
    ``duration`` s of clock from ``t0``, woken at jittered times (timers, message arrivals)."""
    rng = np.random.default_rng(seed)
    started = []
    t = t0
    while t < t0 + duration:
        while True:                     # _finish -> _maybe_start: back to back while due
            c = next_cycle(last, t, PERIOD, aborted=aborted)
            if c is None:
                break
            started.append(c)
            last = c
        t += rng.uniform(0.001, 0.02)
    return started


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_a_holding_agent_does_not_run_through_the_lag(seed):
    """The defect this rule mends: 1156 cycles behind the clock, an agent holding for a faulty
    neighbour started and aborted every number back to back, at its own pace, and left its
    neighbours hundreds of cycles apart. Back on the clock it starts one cycle per period."""
    held = _starts_in(2.0, 571, 172.7, True, seed)
    assert held[0] == 1727
    assert np.all(np.diff(held) == 1)
    assert len(held) <= 2.0 / PERIOD + 1
    # without the rule (counting on from the last number): the whole lag in no time
    raced = _starts_in(2.0, 571, 172.7, False, seed)
    assert len(raced) > 1000
