"""Which cycle an agent starts next (pure: no rclpy).

Every agent of a collective (``roller_node``, ``admm_node``) numbers its control cycles from the
node clock, ``c_clock = floor(t / period)`` (:func:`admm_node.sender_faults.clock_cycle`), and a
cycle's rounds meet only rounds of the same number. :func:`next_cycle` is the rule all agents
apply, so that they run the same sequence of numbers without talking about it:

========================  ======================================================================
first cycle               the clock's, ``c_clock``
after a completed cycle   ``last + 1``, never before its time (``(last + 1) * period``): a
                          collective slower than its rate runs back to back and its numbers lag
                          the clock, but every agent still runs every number
after an aborted cycle    at least the clock's: ``max(last + 1, c_clock)``. The agents of an
                          aborted cycle ended it at different times (they learn of the abort one
                          hop at a time); counting on from ``last + 1`` would let an agent that
                          holds (a faulty neighbour: it starts each cycle only to abort it) run
                          through the lag, hundreds of numbers, back to back and at its own
                          pace, and its neighbours' checks then reject it as far behind the
                          clock. Back on the clock, the holding agents start one cycle per period
                          and meet again on the next tick
a neighbour ahead         its cycle, ``ahead``, if that is later and at most ``c_clock +
                          CYCLES_AHEAD`` (start-up, or this agent aborted late; once the own
                          next cycle is due): the exchange rejects anything further
========================  ======================================================================
"""
from __future__ import annotations

from typing import Optional

from .sender_faults import CYCLES_AHEAD, clock_cycle

__all__ = ['next_cycle']


def next_cycle(last: int, now: float, period: float, ahead: int = -1,
               aborted: bool = False) -> Optional[int]:
    """The number of the cycle to start at clock time ``now``; None: not yet (wait for the clock).

    Parameters
    ----------
    last : int
        The agent's last cycle (-1: none yet).
    now : float
        Node clock, s.
    period : float
        Cycle period, s.
    ahead : int
        The latest cycle a neighbour sent anything for (-1: none).
    aborted : bool
        The last cycle was aborted (no agreed result).
    """
    c_clock = clock_cycle(now, period)
    if last < 0:
        cycle = c_clock
    else:
        cycle = last + 1
        if aborted:
            cycle = max(cycle, c_clock)
        if now + 1e-6 < cycle * period:
            return None             # early: wait for the clock
    if cycle < ahead <= c_clock + CYCLES_AHEAD:
        return ahead
    return cycle
