"""Synchronous ADMM rounds of one module within a control cycle (pure: no rclpy).

:class:`CycleMachine` drives a :class:`~roller_node.agent.ModuleAgent` through one control cycle
as messages from the neighbours arrive. Rounds are tagged ``(cycle, phase, iteration)``:

- estimation: send ``x^0``; for ``k < K_est``: on every neighbour's ``x^k`` step and send
  ``x^{k+1}`` (the last estimation vector is not sent: control starts right away);
- control: send ``x_dot^0``; for ``k < K_ctrl``: on every neighbour's ``x_dot^k`` step and send
  ``x_dot^{k+1}``; when every neighbour's ``x_dot^{K_ctrl}`` is in, the agreement check of
  :meth:`ModuleAgent.finish` gives this module's verdict (disagreement <= ``consensus_tol``);
- verdict: ``verdict_rounds`` rounds (at least the diameter of the module graph) flood the AND of
  the verdicts, so every module learns whether *any* module failed: the collective then moves
  together or holds together (a partial hold would move the robot along a motion nobody planned).

Messages of past cycles or rounds are dropped (late or duplicate); messages of future rounds and
cycles are buffered. Cycle numbers come from the shared clock (``floor(t / period)``), so every
module starting at the same tick uses the same number. A cycle is **aborted** (the module holds)
when a neighbour is silent, a round does not complete in time, a neighbour aborts the same cycle
(it sends an abort marker, so the whole collective holds within a few message latencies; the
marker carries the ids of the modules that caused the abort -- e.g. the silent one -- and every
module that aborts because of it passes them on, so each hold reason names the root cause), a
neighbour we wait for is already in a later cycle, or the module itself must hold (stale measurement, planner
hold) -- then it starts the cycle only to abort it, so the neighbours hold too.

Outgoing items are :class:`Out` tuples; the node turns them into AdmmExchange messages
(``iteration = ABORT_ITERATION`` marks an abort; its ``x`` holds the cause module ids).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple, Sequence

import numpy as np

from .agent import CycleResult, Measurement, ModuleAgent
from .control_problem import VertexCommand

__all__ = ['PHASE_ESTIMATION', 'PHASE_CONTROL', 'PHASE_VERDICT', 'ABORT_ITERATION', 'Out', 'RoundBuffer',
           'CycleMachine', 'Finished']

PHASE_ESTIMATION = 0   # truss_msgs/AdmmExchange.PHASE_ESTIMATION
PHASE_CONTROL = 1      # truss_msgs/AdmmExchange.PHASE_CONTROL
PHASE_VERDICT = 2      # roller_node: flooding of the agreement verdict (x = [1.0] ok / [0.0] failed)
ABORT_ITERATION = 2 ** 32 - 1   # iteration value of an abort marker (uint32 max)


class Out(NamedTuple):
    """One outgoing ADMM message; for an abort marker ``x`` holds the cause module ids."""

    cycle: int
    phase: int
    iteration: int
    x: np.ndarray


class Finished(NamedTuple):
    """A cycle ended: ``result`` is None when it was aborted (``reason`` says why)."""

    cycle: int
    result: CycleResult | None
    reason: str
    est_iterations: int
    ctrl_iterations: int


class RoundBuffer:
    """Received neighbour vectors keyed by ``(cycle, phase, iteration)``.

    Parameters
    ----------
    neighbours : sequence of int
        Neighbour module ids; :meth:`take` returns rows in this order.
    """

    def __init__(self, neighbours: Sequence[int]) -> None:
        self.neighbours = tuple(int(j) for j in neighbours)
        self._index = {j: r for r, j in enumerate(self.neighbours)}
        self._store: dict[tuple[int, int, int], dict[int, np.ndarray]] = {}
        self.aborts: dict[int, tuple] = {}     # cycle -> (first neighbour that aborted it, causes)
        self.dropped = 0
        self.latest_cycle: dict[int, int] = {}   # sender -> latest cycle it sent anything for

    def add(self, sender: int, cycle: int, phase: int, iteration: int, x: np.ndarray,
            current: tuple[int, int, int]) -> bool:
        """Store a message unless it is for a round before ``current`` or from a stranger.

        Returns
        -------
        bool
            False when the message was dropped (stale, duplicate or unknown sender).
        """
        if sender not in self._index:
            self.dropped += 1
            return False
        self.latest_cycle[sender] = max(self.latest_cycle.get(sender, -1), cycle)
        if iteration == ABORT_ITERATION:
            if cycle >= current[0]:
                xs = np.asarray(x, dtype=float).reshape(-1)
                causes = tuple(sorted({int(v) for v in xs if np.isfinite(v) and 0 <= v < 2 ** 31}))
                self.aborts.setdefault(cycle, (sender, causes))
                return True
            self.dropped += 1
            return False
        if (cycle, phase, iteration) < current:
            self.dropped += 1
            return False
        slot = self._store.setdefault((cycle, phase, iteration), {})
        if sender in slot:
            self.dropped += 1
            return False
        slot[sender] = np.asarray(x, dtype=float)
        return True

    def missing(self, key: tuple[int, int, int]) -> list[int]:
        """Neighbours whose vector for ``key`` has not arrived."""
        slot = self._store.get(key, {})
        return [j for j in self.neighbours if j not in slot]

    def ready(self, key: tuple[int, int, int]) -> bool:
        return not self.missing(key)

    def take(self, key: tuple[int, int, int]) -> np.ndarray:
        """The neighbours' vectors for ``key`` as rows (neighbour order); removes them."""
        slot = self._store.pop(key)
        return np.vstack([slot[j] for j in self.neighbours])

    def prune(self, before: tuple[int, int, int]) -> None:
        """Forget every round before ``before`` (and aborts of earlier cycles)."""
        for key in [k for k in self._store if k < before]:
            del self._store[key]
        for c in [c for c in self.aborts if c < before[0]]:
            del self.aborts[c]


@dataclass
class CycleMachine:
    """Round-by-round driver of one module's control cycle (see the module docstring).

    Attributes
    ----------
    agent : ModuleAgent
    round_timeout : float
        Wall seconds a round may wait for the neighbours before the cycle is aborted.
    """

    agent: ModuleAgent
    round_timeout: float = 0.5
    consensus_tol: float = float('inf')
    verdict_rounds: int = 0
    buffer: RoundBuffer = field(init=False)
    cycle: int = -1
    phase: int = PHASE_ESTIMATION
    iteration: int = 0
    active: bool = False
    waiting_since: float = 0.0
    _commands: tuple = ()
    _x_dot_ref: np.ndarray | None = None
    _last_est_iter: int = 0
    _result: CycleResult | None = None
    _verdict: bool = True
    _own_reason: str = ''

    def __post_init__(self) -> None:
        if not (math.isfinite(self.round_timeout) and self.round_timeout > 0):
            raise ValueError(f'round_timeout must be positive, got {self.round_timeout!r}')
        self.buffer = RoundBuffer(self.agent.neighbours)

    @property
    def key(self) -> tuple[int, int, int]:
        return (self.cycle, self.phase, self.iteration)

    @property
    def K_est(self) -> int:
        return self.agent.settings.est_iterations

    @property
    def K_ctrl(self) -> int:
        return self.agent.settings.ctrl_iterations

    # ------------------------------------------------------------------------------------------
    def start(self, cycle: int, meas: Measurement | None, now_wall: float,
              commands: Sequence[VertexCommand] = (), x_dot_ref: np.ndarray | None = None,
              hold_reason: str = '') -> tuple[list[Out], list[Finished]]:
        """Begin ``cycle`` (must be later than the last one).

        With a ``hold_reason`` (or no measurement) the cycle is started and aborted at once, and
        the abort marker tells the neighbours.
        """
        if cycle <= self.cycle:
            raise ValueError(f'cycle {cycle} is not after the current cycle {self.cycle}')
        if self.active:
            raise RuntimeError(f'cycle {self.cycle} still running')
        self.cycle, self.phase, self.iteration = cycle, PHASE_ESTIMATION, 0
        self.buffer.prune(self.key)
        self.active = True
        self.waiting_since = now_wall
        self._commands = tuple(commands)
        self._x_dot_ref = x_dot_ref
        self._last_est_iter = 0
        self._result, self._verdict, self._own_reason = None, True, ''
        if not hold_reason and meas is None:
            hold_reason = 'no measurement received yet'
        if hold_reason:
            return self._abort(hold_reason, announce=True)
        out = [Out(cycle, PHASE_ESTIMATION, 0, self.agent.begin_estimation(meas))]
        if self.K_est == 0:
            out += self._begin_control()
        o2, fin = self._advance(now_wall)
        return out + o2, fin

    def receive(self, sender: int, cycle: int, phase: int, iteration: int, x: np.ndarray,
                now_wall: float) -> tuple[list[Out], list[Finished]]:
        """Handle one neighbour message; returns what to send and any finished cycle."""
        cur = self.key if self.active else (self.cycle + 1, PHASE_ESTIMATION, 0)
        self.buffer.add(sender, cycle, phase, iteration, x, cur)
        if not self.active:
            return [], []
        return self._advance(now_wall)

    def check_timeout(self, now_wall: float, silent: Sequence[int] = ()) -> tuple[list[Out], list[Finished]]:
        """Abort the running cycle if the current round waited too long or a neighbour is
        silent (``silent`` from :class:`~roller_node.safety.HoldMonitor`)."""
        if not self.active:
            return [], []
        missing = self.buffer.missing(self.key)
        dead = [j for j in missing if j in set(silent)]
        if dead:
            return self._abort('silent neighbour ' + ', '.join(f'module_{j}' for j in dead), True,
                               dead)
        if now_wall - self.waiting_since > self.round_timeout:
            ph = 'estimation' if self.phase == PHASE_ESTIMATION else 'control'
            return self._abort(f'consensus incomplete: no {ph} round {self.iteration} of cycle '
                               f'{self.cycle} from ' + ', '.join(f'module_{j}' for j in missing)
                               + f' within {self.round_timeout:.2f} s', True, missing)
        return [], []

    def abort(self, reason: str, causes: Sequence[int] = ()) -> tuple[list[Out], list[Finished]]:
        """Abort the running cycle from outside (e.g. a stalled sensor) and tell the neighbours."""
        if not self.active:
            return [], []
        return self._abort(reason, True, causes)

    # ------------------------------------------------------------------------------------------
    def _abort(self, reason: str, announce: bool, causes: Sequence[int] = ()) -> tuple[list[Out], list[Finished]]:
        self.active = False
        out = [Out(self.cycle, self.phase, ABORT_ITERATION,
                   np.array(sorted(set(int(c) for c in causes)), dtype=float))] if announce else []
        est_it = self._last_est_iter
        ctrl_it = self.iteration if self.phase == PHASE_CONTROL else 0
        return out, [Finished(self.cycle, None, reason, est_it, ctrl_it)]

    def _begin_control(self) -> list[Out]:
        self._last_est_iter = self.K_est
        self.phase, self.iteration = PHASE_CONTROL, 0
        return [Out(self.cycle, PHASE_CONTROL, 0, self.agent.begin_control(self._commands, self._x_dot_ref))]

    def _advance(self, now_wall: float) -> tuple[list[Out], list[Finished]]:
        out: list[Out] = []
        while self.active:
            if self.cycle in self.buffer.aborts:
                j, causes = self.buffer.aborts[self.cycle]
                why = (' (cause: ' + ', '.join(f'module_{c}' for c in causes) + ')') if causes else ''
                o, f = self._abort(f'neighbour module_{j} aborted cycle {self.cycle}{why}', True,
                                   causes)
                return out + o, f
            missing = self.buffer.missing(self.key)
            gone = [j for j in missing if self.buffer.latest_cycle.get(j, -1) > self.cycle]
            if gone:
                # messages of one sender arrive in order: it will never send this round
                j = gone[0]
                o, f = self._abort(f'neighbour module_{j} is already in cycle '
                                   f'{self.buffer.latest_cycle[j]} (this module is late in cycle '
                                   f'{self.cycle})', False)
                return out + o, f
            if missing:
                return out, []
            X = self.buffer.take(self.key)
            self.waiting_since = now_wall
            if self.phase == PHASE_ESTIMATION:
                self.agent.estimation_step(X)
                self.iteration += 1
                self._last_est_iter = self.iteration
                if self.iteration >= self.K_est:
                    out += self._begin_control()
                else:
                    out.append(Out(self.cycle, PHASE_ESTIMATION, self.iteration, self.agent.est.x.copy()))
            elif self.phase == PHASE_CONTROL and self.iteration < self.K_ctrl:
                x = self.agent.control_step(X)
                self.iteration += 1
                out.append(Out(self.cycle, PHASE_CONTROL, self.iteration, x))
            elif self.phase == PHASE_CONTROL:
                res = self.agent.finish(X)
                self._result = res
                self._verdict = bool(np.isfinite(res.disagreement) and res.disagreement <= self.consensus_tol)
                if not self._verdict:
                    self._own_reason = (f'consensus failed (disagreement {res.disagreement:.3g} > '
                                        f'tolerance {self.consensus_tol:.3g})')
                if self.verdict_rounds <= 0:
                    return out + [], [self._end()]
                self.phase, self.iteration = PHASE_VERDICT, 0
                out.append(Out(self.cycle, PHASE_VERDICT, 0, np.array([1.0 if self._verdict else 0.0])))
            else:
                self._verdict = self._verdict and bool(np.all(X > 0.5))
                self.iteration += 1
                if self.iteration >= self.verdict_rounds:
                    return out, [self._end()]
                out.append(Out(self.cycle, PHASE_VERDICT, self.iteration,
                               np.array([1.0 if self._verdict else 0.0])))
        return out, []

    def _end(self) -> Finished:
        self.active = False
        reason = self._own_reason
        if not reason and not self._verdict:
            reason = 'consensus failed at another module (flooded verdict)'
        return Finished(self.cycle, self._result, reason, self.K_est, self.K_ctrl)
