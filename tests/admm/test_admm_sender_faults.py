"""admm_node.sender_faults: every class of garbage an owner can send is named, and the fault
monitor holds a sender faulty for exactly hold_time after its last bad message (that every
message of correct cycles passes: tests/roller/test_roller_sender_checks.py)."""
import numpy as np
import pytest

from admm_node.rounds import (ABORT_ITERATION, PHASE_CONTROL, PHASE_ESTIMATION, PHASE_VERDICT,
                              SYNC_LEN, SYNC_NONE, VERDICT_LEN)
from admm_node.sender_faults import (CYCLES_AHEAD, FaultMonitor, MessageCheck, clock_cycle)

NV = 18


def _check():
    return MessageCheck(NV, 12, behind=5)


@pytest.mark.parametrize('msg, why', [
    ((100, PHASE_ESTIMATION, 0, np.ones(NV)), 'cycle 100 is 50 cycles ahead of the clock'),
    ((44, PHASE_ESTIMATION, 0, np.ones(NV)), 'cycle 44 is 6 cycles behind the clock'),
    ((50, PHASE_ESTIMATION, 0, np.full(NV, np.nan)), 'non-finite values in a estimation vector'),
    ((50, PHASE_CONTROL, 3, np.r_[np.zeros(NV - 1), np.inf]), 'non-finite values in a control'),
    ((50, PHASE_ESTIMATION, 0, np.full(NV, 1e6)), r'absurd estimation value 1e\+06 m'),
    ((50, PHASE_CONTROL, 0, np.full(NV, -500.0)), 'absurd control value 500 m/s'),
    ((50, PHASE_CONTROL, 0, np.zeros(NV + 1)), f'{NV + 1} values in a control vector'),
    ((50, PHASE_VERDICT, 0, np.ones(NV)), f'{NV} values in a verdict vector'),
    ((50, PHASE_VERDICT, 0, np.r_[0.5, 1.0, [SYNC_NONE] * SYNC_LEN]),
     r'absurd verdict 0.5 \(neither'),
    ((50, PHASE_VERDICT, 0, np.r_[1.0, 2.0, [SYNC_NONE] * SYNC_LEN]),
     r'absurd motion scale 2 \(outside \[0, 1\]'),
    ((50, PHASE_VERDICT, 0, np.r_[1.0, 1.0, 1e30, [SYNC_NONE] * (SYNC_LEN - 2), 0.0]),
     r'absurd sync value 1e\+30 \(beyond'),
    ((50, 7, 0, np.ones(NV)), 'unknown phase 7'),
    ((50, PHASE_ESTIMATION, 10 ** 6, np.ones(NV)), 'iteration 1000000'),
    ((50, PHASE_CONTROL, ABORT_ITERATION, np.arange(13.0)), 'abort marker with 13 causes'),
    ((50, PHASE_CONTROL, ABORT_ITERATION, np.array([2.5])), 'that are no agent ids'),
    ((50, PHASE_CONTROL, ABORT_ITERATION, np.array([12.0])), 'that are no agent ids'),
    ((50, PHASE_CONTROL, ABORT_ITERATION, np.array([np.nan])), 'non-finite causes'),
])
def test_each_class_of_garbage_is_named(msg, why):
    import re
    out = _check().check(*msg, c_clock=50)
    assert re.search(why, out), out


def test_the_cycle_window_is_relative_to_the_clock_cycle():
    c = _check()
    x = np.zeros(NV)
    ok = [cy for cy in range(30, 70) if c.check(cy, PHASE_ESTIMATION, 0, x, c_clock=50) == '']
    assert ok == list(range(45, 50 + CYCLES_AHEAD + 1))
    assert c.check(10 ** 9, PHASE_ESTIMATION, 0, x, c_clock=None) == ''   # no clock yet
    # a collective lagging the clock (or a cycle running for many periods): behind is measured
    # from the receiver's own cycle then
    assert c.check(30, PHASE_ESTIMATION, 0, x, c_clock=50, own_cycle=30) == ''
    assert c.check(31, PHASE_ESTIMATION, 0, x, c_clock=50, own_cycle=30) == ''
    assert c.check(25, PHASE_ESTIMATION, 0, x, c_clock=50, own_cycle=30) == ''     # late
    assert 'behind the clock' in c.check(24, PHASE_ESTIMATION, 0, x, c_clock=50, own_cycle=30)
    assert clock_cycle(4.99999995, 0.1) == 50 and clock_cycle(4.9999, 0.1) == 49


def test_fault_monitor_holds_for_hold_time_after_the_last_fault():
    m = FaultMonitor(hold_time=0.5)
    assert m.faulty(0.0) == {}
    assert m.fault(4, 'non-finite', 1.0) is True
    assert m.fault(4, 'absurd', 1.2) is False            # already faulty
    assert m.faulty(1.7) == {4: 'absurd'} and m.is_faulty(4, 1.7)
    assert m.faulty(1.71) == {} and not m.is_faulty(4, 1.71)
    m.fault(7, 'replay', 2.0)
    m.fault(4, 'length', 2.1)
    assert m.faulty(2.2) == {4: 'length', 7: 'replay'}
    assert m.describe(2.2, lambda j: f'module_{j}') == \
        'faulty neighbour module_4 (length); faulty neighbour module_7 (replay)'
    assert m.total == 4 and m.counts == {4: 3, 7: 1}


def test_bad_configuration_rejected():
    with pytest.raises(ValueError, match='nv must be >= 1'):
        MessageCheck(0, 3)
    with pytest.raises(ValueError, match='behind must be >= 0 cycles'):
        MessageCheck(3, 3, behind=-1)
    with pytest.raises(ValueError, match='max_velocity must be a positive number'):
        MessageCheck(3, 3, max_velocity=0.0)
    with pytest.raises(ValueError, match='sync_len must be >= 0'):
        MessageCheck(3, 3, sync_len=-1)
    # a collective that floods more values with its verdict: its verdicts pass, short ones not
    long = MessageCheck(3, 3, sync_len=12)
    assert long.check(0, 2, 0, np.r_[1.0, 1.0, np.full(12, -1e100)]) == ''
    assert 'values in a verdict vector (14 expected)' in long.check(0, 2, 0, np.r_[1.0, 1.0,
                                                                                  np.zeros(5)])
    with pytest.raises(ValueError, match='hold_time must be a number >= 0 s'):
        FaultMonitor(float('inf'))
    assert VERDICT_LEN == 7
