"""What an owner may say on its ADMM topic, and the faulty owners a collective holds for (pure:
no rclpy).

:mod:`admm_node.owner_filter` drops everything a topic's owner did not publish. What the owner
publishes can still be garbage: a faulty module (or a participant posing as it, see
docs/security.md). :class:`MessageCheck` judges one decoded message against what a correct agent
sends; :class:`FaultMonitor` remembers, per sender, the last fault and names the senders whose
last fault is more recent than ``hold_time``. While a neighbour is faulty an agent holds (it
starts each cycle only to abort it, naming that neighbour as the root cause), so the whole
collective holds within a few message latencies and resumes by itself ``hold_time`` after the
last bad message.

A correct agent's message (``x`` of phase ``p``, round ``(cycle, p, iteration)``):

=========================  ====================================================================
cycle                      at most ``c_clock + ahead``, ``c_clock = floor(t / period)`` on the
                           receiver's node clock (cycle numbers derive from the clock; a sender
                           far ahead of it is faulty, whatever it claims), and at least
                           ``min(c_clock, c_own) - behind`` with ``c_own`` the receiver's own
                           cycle (a collective slower than its rate lags the clock; a cycle
                           that runs for many periods is the same cycle on every agent)
phase                      estimation, control or verdict (:mod:`admm_node.rounds`)
iteration                  at most ``max_iteration``, or the abort marker
length                     ``nv`` (estimation, control), ``2 + sync_len`` (verdict); an abort
                           marker holds at most ``n_agents`` distinct agent ids
values                     finite; ``|x| <= max_position`` (estimation, m), ``<= max_velocity``
                           (control, m/s); a verdict ``[ok, t, sync...]`` has ``ok`` in {0, 1},
                           ``t`` in [0, 1], each sync value ``SYNC_NONE`` or ``|v| <= max_sync``
=========================  ====================================================================

A correct agent's rounds only increase (phase after phase, cycle after cycle; one DDS writer
delivers its samples in order), so a message whose round is not after the last one the owner
sent is a *replay* (or comes from a second publisher posing as the owner): the exchange
(:class:`admm_node.exchange.AdmmExchange`) names it a fault. Rounds the receiver has already
passed but the sender had not sent before (a neighbour that has not heard of an abort yet) are
dropped by the round machine as late and are no fault.
"""
from __future__ import annotations

import math
from collections.abc import Collection
from typing import Optional

import numpy as np

from .rounds import (ABORT_ITERATION, PHASE_CONTROL, PHASE_ESTIMATION, PHASE_NAMES,
                     PHASE_VERDICT, SYNC_NONE, VERDICT_LEN)

__all__ = ['MessageCheck', 'FaultMonitor', 'CYCLES_AHEAD', 'MAX_ITERATION', 'MAX_POSITION',
           'MAX_VELOCITY', 'clock_cycle']

CYCLES_AHEAD = 2          # a correct sender is at most this many cycles ahead of the clock
MAX_POSITION = 1e3        # m: the largest estimation value a correct agent sends
MAX_VELOCITY = 1e2        # m/s: the largest control value a correct agent sends
MAX_ITERATION = 100_000   # rounds per phase a correct agent never exceeds


def clock_cycle(t: float, period: float) -> int:
    """The cycle the node clock is in: ``floor(t / period)`` (1e-6 periods of slack)."""
    return int(math.floor(t / period + 1e-6))


class MessageCheck:
    """Judge one decoded ADMM message of a topic's owner (see the module docstring).

    Parameters
    ----------
    nv : int
        Length of the estimation and control vectors.
    lengths : collection of int, optional
        Every length an estimation or control vector may have (default ``{nv}``; the flooding
        agreement rounds of :mod:`admm_node.flooding` send wider ones).
    n_agents : int
        Agents in the collective (ids of abort-marker causes are below it).
    behind, ahead : int
        Cycles a sender may be behind / ahead of the receiver's clock cycle.
    max_position, max_velocity : float
        Largest plausible ``|x|`` of estimation [m] and control [m/s] vectors.
    max_sync : float
        Largest plausible ``|v|`` of a flooded sync value other than ``SYNC_NONE``.
    sync_len : int
        Flooded values of a verdict (:class:`admm_node.rounds.RoundMachine`): verdict vectors
        have ``2 + sync_len`` values.
    """

    def __init__(self, nv: int, n_agents: int, *, behind: int = 5, ahead: int = CYCLES_AHEAD,
                 max_position: float = MAX_POSITION, max_velocity: float = MAX_VELOCITY,
                 max_sync: float = 1e12, sync_len: int = VERDICT_LEN - 2,
                 lengths: Optional[Collection[int]] = None) -> None:
        for name, v in (('nv', nv), ('n_agents', n_agents)):
            if int(v) < 1:
                raise ValueError(f'{name} must be >= 1, got {v}')
        for name, v in (('behind', behind), ('ahead', ahead)):
            if int(v) < 0:
                raise ValueError(f'{name} must be >= 0 cycles, got {v}')
        for name, v in (('max_position', max_position), ('max_velocity', max_velocity),
                        ('max_sync', max_sync)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f'{name} must be a positive number, got {v!r}')
        self.nv, self.n_agents = int(nv), int(n_agents)
        self.behind, self.ahead = int(behind), int(ahead)
        self.max_position, self.max_velocity = float(max_position), float(max_velocity)
        self.max_sync = float(max_sync)
        if int(sync_len) < 0:
            raise ValueError(f'sync_len must be >= 0, got {sync_len}')
        self.verdict_len = 2 + int(sync_len)
        self.lengths = frozenset([self.nv] if lengths is None else [int(v) for v in lengths])
        if not self.lengths or min(self.lengths) < 1:
            raise ValueError(f'lengths must be >= 1, got {sorted(self.lengths)}')

    def check(self, cycle: int, phase: int, iteration: int, x: np.ndarray,
              c_clock: Optional[int] = None, own_cycle: Optional[int] = None) -> str:
        """'' for a plausible message, else what is wrong with it.

        Parameters
        ----------
        cycle, phase, iteration : int
            The round the message claims.
        x : ndarray, shape (k,)
        c_clock : int, optional
            The receiver's clock cycle (None: the clock is not running yet, no cycle check).
        own_cycle : int, optional
            The receiver's running (or last) cycle.
        """
        if c_clock is not None:
            ref = c_clock if own_cycle is None else min(c_clock, own_cycle)
            if cycle < ref - self.behind:
                return (f'cycle {cycle} is {c_clock - cycle} cycles behind the clock (cycle '
                        f'{c_clock}, this agent in {own_cycle}, at most {self.behind})')
            if cycle > c_clock + self.ahead:
                return (f'cycle {cycle} is {cycle - c_clock} cycles ahead of the clock (cycle '
                        f'{c_clock}, at most {self.ahead})')
        if type(x) is not np.ndarray or x.dtype != np.float64 or x.ndim != 1:
            x = np.asarray(x, dtype=float).reshape(-1)
        if iteration == ABORT_ITERATION:
            if len(x) > self.n_agents:
                return f'abort marker with {len(x)} causes (at most {self.n_agents} agents)'
            if not np.all(np.isfinite(x)):
                return 'abort marker with non-finite causes'
            if len(x) and (np.any(x != np.round(x)) or x.min() < 0 or x.max() >= self.n_agents):
                return f'abort marker with causes {x.tolist()} that are no agent ids'
            return ''
        if phase not in PHASE_NAMES:
            return f'unknown phase {phase}'
        if iteration > MAX_ITERATION:
            return f'iteration {iteration} (at most {MAX_ITERATION})'
        if phase == PHASE_VERDICT:
            if len(x) != self.verdict_len:
                return (f'{len(x)} values in a {PHASE_NAMES[phase]} vector ({self.verdict_len} '
                        'expected)')
        elif len(x) not in self.lengths:
            want = (str(self.nv) if len(self.lengths) == 1
                    else 'one of ' + ', '.join(str(v) for v in sorted(self.lengths)))
            return f'{len(x)} values in a {PHASE_NAMES[phase]} vector ({want} expected)'
        # one reduction for both checks (per message): the max of |x| is nan or inf exactly when
        # a value is not finite
        m = float(np.abs(x).max()) if len(x) else 0.0
        if not math.isfinite(m):
            return f'non-finite values in a {PHASE_NAMES[phase]} vector'
        if phase == PHASE_VERDICT:
            ok, t, sync = x[0], x[1], x[2:]
            if ok not in (0.0, 1.0):
                return f'absurd verdict {ok:g} (neither 0 nor 1)'
            if not 0.0 <= t <= 1.0:
                return f'absurd motion scale {t:g} (outside [0, 1])'
            bad = (sync != SYNC_NONE) & (np.abs(sync) > self.max_sync)
            if np.any(bad):
                return f'absurd sync value {sync[bad][0]:g} (beyond {self.max_sync:g})'
            return ''
        bound = self.max_position if phase == PHASE_ESTIMATION else self.max_velocity
        if m > bound:
            unit = 'm' if phase == PHASE_ESTIMATION else 'm/s'
            return (f'absurd {PHASE_NAMES[phase]} value {m:.3g} {unit} (at most {bound:g})')
        assert phase in (PHASE_ESTIMATION, PHASE_CONTROL)
        return ''


class FaultMonitor:
    """The senders whose last bad message is recent (see the module docstring).

    Parameters
    ----------
    hold_time : float
        A sender counts as faulty this long [s of the caller's clock] after its last fault.
    """

    def __init__(self, hold_time: float = 0.5) -> None:
        if not (math.isfinite(hold_time) and hold_time >= 0.0):
            raise ValueError(f'hold_time must be a number >= 0 s, got {hold_time!r}')
        self.hold_time = float(hold_time)
        self._last: dict[int, tuple[float, str]] = {}   # sender -> (time, reason) of last fault
        self.counts: dict[int, int] = {}

    def fault(self, sender: int, reason: str, now: float) -> bool:
        """Record a bad message; True when ``sender`` was not faulty before it."""
        was = self.is_faulty(sender, now)
        self._last[int(sender)] = (float(now), reason)
        self.counts[int(sender)] = self.counts.get(int(sender), 0) + 1
        return not was

    def is_faulty(self, sender: int, now: float) -> bool:
        last = self._last.get(int(sender))
        return last is not None and now - last[0] <= self.hold_time

    def faulty(self, now: float) -> dict:
        """``{sender: reason of its last fault}`` of the senders faulty at ``now``."""
        return {j: r for j, (t, r) in sorted(self._last.items()) if now - t <= self.hold_time}

    def describe(self, now: float, name) -> str:
        """Hold reason naming every sender faulty at ``now`` (``name(j)``: its agent name)."""
        return '; '.join(f'faulty neighbour {name(j)} ({r})' for j, r in self.faulty(now).items())

    @property
    def total(self) -> int:
        """Bad messages recorded so far."""
        return sum(self.counts.values())
