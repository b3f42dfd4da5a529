"""Synchronous consensus-ADMM rounds of one agent within a control cycle (pure: no rclpy).

Shared by ``admm_node`` (one agent per vertex) and ``roller_node`` (one agent per module); the
ROS transport is :mod:`admm_node.exchange`. A :class:`RoundMachine` drives one agent through a
control cycle as the neighbours' vectors arrive. Rounds are tagged ``(cycle, phase, iteration)``
(:class:`RoundKey`, ordered lexicographically) and run phase after phase:

- every phase ``p`` with ``K`` iterations (:class:`PhaseSpec`): send ``x^0`` (from
  ``agent.begin_phase(p)``); for ``k < K``: when every neighbour's ``x^k`` is in, step
  (``agent.step(p, X)``, rows of ``X`` in neighbour order) and send ``x^{k+1}`` -- except the last
  ``x^K`` of a phase without ``exchange_final``: the next phase starts right away;
- after the last phase: ``agent.finish(X)`` with the neighbours' final ``x^K`` (``None`` when the
  last phase does not exchange it) returns ``(result, ok, reason)``: this agent's verdict;
- verdict (``PHASE_VERDICT``): ``verdict_rounds`` rounds (at least the diameter of the
  communication graph) flood the AND of the verdicts and the minimum of the agents' motion scales
  (``x = [ok, t, sync...]``, ok 1.0 / 0.0, ``t`` in [0, 1]; an agent's ``finish`` may return a
  fourth value, its largest safe scale of the agreed motion, default 1, and a fifth, up to
  ``SYNC_LEN`` values flooded by their maximum, e.g. a schedule clock), so every agent learns
  whether
  *any* agent failed and the smallest scale: the collective moves together (each agent applying
  the same ``t``) or holds together.

Every round needs every neighbour's vector of *that* round (synchronous semantics). Messages of
rounds already passed are dropped (*late*), a second copy of a round from the same sender is
dropped (*duplicate*), messages of future rounds and cycles are buffered (:class:`RoundBuffer`).
A cycle is **aborted** (the agent holds) when

- a neighbour is *silent* (the transport says so: liveliness lost, not heard for a while) while
  this agent waits for it, or a round does not complete within ``round_timeout``;
- a neighbour aborted the same cycle: it sent an *abort marker* (``iteration = ABORT_ITERATION``,
  ``x`` = the ids of the agents that caused the abort). Every agent that aborts because of a marker
  passes the cause ids on, so the whole collective holds within a few message latencies and every
  hold reason names the root cause;
- a neighbour this agent waits for is already in a later cycle (messages of one sender arrive in
  order: it will never send this round) -- aborted without a marker, the agent joins next cycle;
- the agent must hold itself (``hold_reason`` at :meth:`RoundMachine.start`, :meth:`abort`, or a
  :class:`CycleAbort` raised by the agent): the cycle is started only to be aborted, so the
  neighbours hold too.

Outgoing messages are :class:`Out` tuples, finished cycles :class:`Done` tuples; the methods
return ``(outs, dones)``. Cycle numbers come from the caller: the node clock's ``floor(t / period)``
(:func:`admm_node.sender_faults.clock_cycle`); the transport hands over only messages whose cycle
is near the caller's clock cycle, so :attr:`RoundMachine.max_cycle_seen` (a neighbour already in
a later cycle) can move an agent ahead by a cycle or two, never far from its clock.

Agent protocol (duck-typed, :class:`RoundAgent`)::

    phases: sequence of PhaseSpec
    begin_phase(phase) -> x^0                     (may raise CycleAbort)
    step(phase, X) -> x^{k+1} or (x^{k+1}, primal, dual, converged)
    finish(X_final or None) -> (result, ok, reason[, scale[, sync]])
"""
from __future__ import annotations

import math
from collections.abc import Callable, Collection, Sequence
from typing import Any, NamedTuple, Optional, Protocol

import numpy as np

__all__ = ['PHASE_ESTIMATION', 'PHASE_CONTROL', 'PHASE_VERDICT', 'ABORT_ITERATION', 'PHASE_NAMES',
           'VERDICT_LEN', 'APPLY_MIN_AHEAD', 'SYNC_LEN', 'SYNC_NONE', 'SYNC_T_START',
           'SYNC_T_FINISH', 'SYNC_USER',
           'apply_time', 'verdict_sync', 'RoundKey', 'Out', 'PhaseSpec', 'Done',
           'CycleAbort', 'RoundAgent',
           'RoundBuffer', 'RoundMachine']

PHASE_ESTIMATION = 0    # truss_msgs/AdmmExchange.PHASE_ESTIMATION
PHASE_CONTROL = 1       # truss_msgs/AdmmExchange.PHASE_CONTROL
PHASE_VERDICT = 2       # flooding of the verdict and common scale (x = [ok, t])
SYNC_LEN = 5            # max-flooded values an agent may add to its verdict
SYNC_T_START = 0        # slot of the agents' cycle start (node clock): command timing
SYNC_T_FINISH = 1       # slot of the agents' finish (node clock): command timing
SYNC_USER = 2           # first slot of an agent kind's own values (the roller gait clock)
SYNC_NONE = -1e100      # neutral element of the max (no value; its square stays finite: the
                        # transport drops vectors whose x.x is not)
VERDICT_LEN = 2 + SYNC_LEN   # length of a verdict vector [ok, t, sync...]
APPLY_MIN_AHEAD = 1e-4  # s: an apply_at closer than this to the sender's clock has passed
ABORT_ITERATION = 2 ** 32 - 1   # iteration value of an abort marker (uint32 max)
PHASE_NAMES = {PHASE_ESTIMATION: 'estimation', PHASE_CONTROL: 'control', PHASE_VERDICT: 'verdict'}


class RoundKey(NamedTuple):
    """Identifies a synchronous round; ordered lexicographically."""

    cycle: int
    phase: int
    iteration: int


class Out(NamedTuple):
    """One outgoing message; for an abort marker ``x`` holds the cause agent ids."""

    cycle: int
    phase: int
    iteration: int
    x: np.ndarray
    primal: float = 0.0
    dual: float = 0.0
    converged: bool = False


class PhaseSpec(NamedTuple):
    """One phase of a cycle: ``iterations`` ADMM steps; with ``exchange_final`` the last vector
    ``x^K`` is exchanged too (only meaningful for the last phase: it feeds ``agent.finish``)."""

    phase: int
    iterations: int
    exchange_final: bool = False


class Done(NamedTuple):
    """A cycle ended. ``result`` is ``agent.finish``'s result (None when the cycle was aborted);
    ``reason`` is empty when the collective agreed, else why this agent holds; ``iterations``
    the steps done per phase (in the order of ``agent.phases``); ``causes`` the root-cause ids;
    ``scale`` the collective's common motion scale (the flooded minimum, 1.0 without one)."""

    cycle: int
    result: Any
    reason: str
    iterations: tuple
    causes: tuple = ()
    scale: float = 1.0
    sync: Any = None


class CycleAbort(Exception):
    """Raised by an agent's ``begin_phase`` / ``step`` to abort the cycle (the agent holds and
    tells its neighbours); ``causes`` are the ids named as root cause."""

    def __init__(self, reason: str, causes: Sequence[int] = ()) -> None:
        super().__init__(reason)
        self.reason = reason
        self.causes = tuple(int(c) for c in causes)


class RoundAgent(Protocol):
    phases: Sequence[PhaseSpec]

    def begin_phase(self, phase: int) -> np.ndarray: ...

    def step(self, phase: int, X: np.ndarray): ...

    def finish(self, X_final: Optional[np.ndarray]) -> tuple: ...


class RoundBuffer:
    """Received neighbour vectors keyed by ``(cycle, phase, iteration)``.

    The vectors of one round are written straight into the rows of one ``(d, n)`` array (no
    per-round ``np.stack``); :meth:`take` hands that array out.

    Parameters
    ----------
    neighbours : sequence of int
        Neighbour ids; :meth:`take` returns rows in this order.
    """

    def __init__(self, neighbours: Sequence[int]) -> None:
        self.neighbours = tuple(int(j) for j in neighbours)
        self._row = {j: r for r, j in enumerate(self.neighbours)}
        self._d = len(self.neighbours)
        self._store: dict[tuple, list] = {}        # key -> [X (d, n), filled flags, count]
        self.aborts: dict[int, tuple] = {}  # cycle -> (first neighbour that aborted it, causes)
        self.latest_cycle: dict[int, int] = {}     # sender -> latest cycle it sent anything for
        self.max_cycle = -1                        # max of latest_cycle (-1: nothing yet)
        self.late = 0
        self.duplicate = 0
        self.stranger = 0
        self.malformed = 0
        self.received = 0

    @property
    def dropped(self) -> int:
        """Messages dropped for any reason (late, duplicate, stranger, malformed)."""
        return self.late + self.duplicate + self.stranger + self.malformed

    def add(self, sender: int, cycle: int, phase: int, iteration: int, x: np.ndarray,
            current: tuple) -> bool:
        """Store a message unless it is for a round before ``current``, a duplicate, from a
        stranger, or of another length than the round's other vectors.

        Returns
        -------
        bool
            False when the message was dropped.
        """
        r = self._row.get(sender)
        if r is None:
            self.stranger += 1
            return False
        if self.latest_cycle.get(sender, -1) < cycle:
            self.latest_cycle[sender] = cycle
            if cycle > self.max_cycle:
                self.max_cycle = cycle
        if iteration == ABORT_ITERATION:
            if cycle >= current[0]:
                xs = np.asarray(x, dtype=float).reshape(-1)
                causes = tuple(sorted({int(v) for v in xs
                                       if math.isfinite(v) and 0 <= v < 2 ** 31}))
                self.aborts.setdefault(cycle, (sender, causes))
                self.received += 1
                return True
            self.late += 1
            return False
        key = (cycle, phase, iteration)
        if key < current:
            self.late += 1
            return False
        slot = self._store.get(key)
        if slot is None:
            slot = self._store[key] = [np.empty((self._d, len(x))), [False] * self._d, 0]
        elif slot[1][r]:
            self.duplicate += 1
            return False
        elif slot[0].shape[1] != len(x):
            self.malformed += 1
            return False
        slot[0][r] = x
        slot[1][r] = True
        slot[2] += 1
        self.received += 1
        return True

    def missing(self, key: tuple) -> list:
        """Neighbours whose vector for ``key`` has not arrived."""
        slot = self._store.get(tuple(key))
        if slot is None:
            return list(self.neighbours)
        return [j for j, f in zip(self.neighbours, slot[1]) if not f]

    def ready(self, key: tuple) -> bool:
        slot = self._store.get(key)
        return slot is not None and slot[2] == self._d

    def take(self, key: tuple) -> np.ndarray:
        """The neighbours' vectors for ``key`` as rows (neighbour order), shape (d, n); removes
        them (a later copy of this round counts as late once the caller moved past it)."""
        return self._store.pop(key)[0]

    def prune(self, before: tuple) -> None:
        """Forget every round before ``before`` (counted as late) and aborts of earlier cycles."""
        for key in [k for k in self._store if k < tuple(before)]:
            self.late += self._store.pop(key)[2]
        for c in [c for c in self.aborts if c < before[0]]:
            del self.aborts[c]


def _ids(xs) -> tuple:
    return tuple(sorted({int(c) for c in xs}))


class RoundMachine:
    """Round-by-round driver of one agent's control cycle (see the module docstring).

    Parameters
    ----------
    own_id : int
        This agent's id (named as the cause when it holds by itself).
    neighbours : sequence of int
        Neighbour ids (rows of the round matrices in this order).
    nv : int, optional
        Length of the ADMM vectors; messages of another length are dropped as malformed
        (verdict vectors have ``2 + sync_len`` values).
    lengths : collection of int, optional
        Every length an estimation or control message may have (default ``{nv}``; flooding
        agreement rounds send wider vectors, :mod:`admm_node.flooding`). The agent checks that a
        round's vectors have that round's length.
    round_timeout : float
        Seconds (of the caller's ``now``) a round may wait before the cycle is aborted.
    verdict_rounds : int
        Rounds of verdict flooding after the last phase (0: none, each agent decides alone).
    name : callable, optional
        ``name(j)`` for hold reasons (default ``agent_<j>``).
    agent_word : str
        What an agent is called in hold reasons ('module', 'vertex', ...).
    clock : callable, optional
        ``clock()`` in seconds, read only when a round completes if :meth:`receive` gets
        ``now=None`` (saves a clock read per message; the transport passes its clock here).
    sync_len : int
        Values flooded by their maximum with the verdict (``SYNC_LEN`` by default; an agent kind
        that floods more, e.g. one value per member, passes ``SYNC_USER`` plus their number).
        Every agent of a collective must use the same: verdict vectors of another length
        (``2 + sync_len``) are dropped as malformed.
    """

    def __init__(self, own_id: int, neighbours: Sequence[int], *, nv: Optional[int] = None,
                 lengths: Optional[Collection[int]] = None, round_timeout: float = 0.5,
                 verdict_rounds: int = 0,
                 name: Optional[Callable[[int], str]] = None, agent_word: str = 'agent',
                 clock: Optional[Callable[[], float]] = None,
                 sync_len: int = SYNC_LEN) -> None:
        if not (isinstance(round_timeout, (int, float)) and math.isfinite(round_timeout)
                and round_timeout > 0):
            raise ValueError(f'round_timeout must be positive, got {round_timeout!r}')
        if not neighbours:
            raise ValueError(f'{agent_word} {own_id}: an ADMM agent needs at least one neighbour')
        if int(verdict_rounds) < 0:
            raise ValueError(f'verdict_rounds must be >= 0, got {verdict_rounds}')
        if int(sync_len) < SYNC_USER:
            raise ValueError(f'sync_len must be >= {SYNC_USER} (the command timing slots), '
                             f'got {sync_len}')
        self.sync_len = int(sync_len)
        self.own_id = int(own_id)
        self.neighbours = tuple(int(j) for j in neighbours)
        self.nv = None if nv is None else int(nv)
        if lengths is not None:
            self.lengths: Optional[frozenset] = frozenset(int(v) for v in lengths)
        else:
            self.lengths = None if nv is None else frozenset([self.nv])
        self.round_timeout = float(round_timeout)
        self.verdict_rounds = int(verdict_rounds)
        self.name = name or (lambda j: f'agent_{j}')
        self.agent_word = agent_word
        self.clock = clock
        self.buffer = RoundBuffer(self.neighbours)
        self.cycle = -1
        self.phase = PHASE_ESTIMATION
        self.iteration = 0
        self.active = False
        self.waiting_since = 0.0
        self.agent = None
        self._phases: tuple = ()
        self._pi = 0                 # index of the running phase in _phases
        self._steps: list = []       # steps done per phase
        self._final = False          # waiting for the neighbours' final x^K of the last phase
        self._result = None
        self._verdict = True
        self._scale = 1.0
        self._sync = np.full(self.sync_len, SYNC_NONE)
        self._own_reason = ''

    # -- state ---------------------------------------------------------------------------------
    @property
    def key(self) -> RoundKey:
        return RoundKey(self.cycle, self.phase, self.iteration)

    @property
    def max_cycle_seen(self) -> int:
        """The latest cycle any neighbour sent anything for (-1: none yet)."""
        return self.buffer.max_cycle

    def _names(self, ids) -> str:
        return ', '.join(self.name(j) for j in ids)

    # -- inputs --------------------------------------------------------------------------------
    def start(self, cycle: int, agent, now: float, hold_reason: str = '',
              causes: Optional[Sequence[int]] = None) -> tuple[list, list]:
        """Begin ``cycle`` (must be later than the last one) with ``agent``.

        With a ``hold_reason`` the cycle is started and aborted at once, and the abort marker
        tells the neighbours (``causes`` default: this agent).
        """
        cycle = int(cycle)
        if cycle <= self.cycle:
            raise ValueError(f'cycle {cycle} is not after the current cycle {self.cycle}')
        if self.active:
            raise RuntimeError(f'cycle {self.cycle} still running')
        phases = tuple(PhaseSpec(*p) for p in agent.phases)
        if not phases:
            raise ValueError('agent.phases is empty')
        self.agent = agent
        self._phases = phases
        self._pi = 0
        self._steps = [0] * len(phases)
        self._final = False
        self.cycle, self.phase, self.iteration = cycle, phases[0].phase, 0
        self.buffer.prune(self.key)
        self.active = True
        self.waiting_since = now
        self._result, self._verdict, self._own_reason = None, True, ''
        self._scale = 1.0
        self._sync = np.full(self.sync_len, SYNC_NONE)
        if hold_reason:
            return self._abort(hold_reason, True, (self.own_id,) if causes is None else causes)
        try:
            out = self._begin_phase()
        except CycleAbort as exc:
            return self._abort(exc.reason, True, exc.causes or (self.own_id,))
        o2, fin = self._advance(now)
        return out + o2, fin

    def receive(self, sender: int, cycle: int, phase: int, iteration: int, x: np.ndarray,
                now: Optional[float] = None) -> tuple[list, list]:
        """Handle one neighbour message; returns what to send and any finished cycle
        (``now=None``: read ``clock`` only if a round completes)."""
        if iteration != ABORT_ITERATION:
            if phase == PHASE_VERDICT:
                bad = len(x) != 2 + self.sync_len
            else:
                bad = self.lengths is not None and len(x) not in self.lengths
            if bad:
                self.buffer.malformed += 1
                return [], []
        if self.active:
            buf = self.buffer
            key = (self.cycle, self.phase, self.iteration)
            if not buf.add(sender, cycle, phase, iteration, x, key):
                return [], []
            if cycle == self.cycle and iteration != ABORT_ITERATION:
                if phase != self.phase or iteration != self.iteration:
                    return [], []      # a future round of this cycle: nothing changes yet
                if buf.max_cycle <= cycle and not buf.ready(key):
                    return [], []      # this round still waits for other neighbours
            return self._advance(now)
        self.buffer.add(sender, cycle, phase, iteration, x, (self.cycle + 1, -1, 0))
        return [], []

    def check_timeout(self, now: float, silent: Sequence[int] = ()) -> tuple[list, list]:
        """Abort the running cycle if a neighbour it waits for is ``silent`` (the transport's
        verdict: liveliness lost, not heard for a while) or the round waited longer than
        ``round_timeout``."""
        if not self.active:
            return [], []
        missing = self.buffer.missing(self.key)
        silent = set(silent)
        dead = [j for j in missing if j in silent]
        if dead:
            # the reason names every silent neighbour, also one whose message of this round
            # arrived before it fell silent (it is as lost); the causes are the ones waited for
            named = sorted(set(dead) | (silent & set(self.neighbours)))
            return self._abort(f'silent neighbour {self._names(named)}', True, dead)
        if now - self.waiting_since > self.round_timeout:
            ph = PHASE_NAMES.get(self.phase, str(self.phase))
            return self._abort(f'consensus incomplete: no {ph} round {self.iteration} of cycle '
                               f'{self.cycle} from {self._names(missing)} within '
                               f'{self.round_timeout:.2f} s', True, missing)
        return [], []

    def abort(self, reason: str, causes: Sequence[int] = ()) -> tuple[list, list]:
        """Abort the running cycle from outside (e.g. a stalled sensor) and tell the neighbours."""
        if not self.active:
            return [], []
        return self._abort(reason, True, causes)

    # -- internals -----------------------------------------------------------------------------
    def _abort(self, reason: str, announce: bool, causes: Sequence[int] = ()) -> tuple[list, list]:
        self.active = False
        causes = _ids(causes)
        out = [Out(self.cycle, self.phase, ABORT_ITERATION,
                   np.array(causes, dtype=float))] if announce else []
        return out, [Done(self.cycle, None, reason, tuple(self._steps), causes)]

    def _begin_phase(self) -> list:
        """Begin phases from ``_pi`` on (skipping phases without iterations); returns outs."""
        out = []
        while True:
            spec = self._phases[self._pi]
            self.phase, self.iteration = spec.phase, 0
            x0 = self.agent.begin_phase(spec.phase)
            if spec.iterations > 0 or spec.exchange_final:
                out.append(Out(self.cycle, spec.phase, 0, x0))
                if spec.iterations == 0:
                    self._final = True
                return out
            if self._pi + 1 >= len(self._phases):
                raise RuntimeError('the last phase needs iterations or exchange_final')
            self._pi += 1

    def _advance(self, now: float) -> tuple[list, list]:
        out: list = []
        buf = self.buffer
        while self.active:
            if self.cycle in buf.aborts:
                j, causes = buf.aborts[self.cycle]
                why = f' (cause: {self._names(causes)})' if causes else ''
                o, f = self._abort(f'neighbour {self.name(j)} aborted cycle {self.cycle}{why}',
                                   True, causes)
                return out + o, f
            key = (self.cycle, self.phase, self.iteration)
            if not buf.ready(key):
                if buf.max_cycle <= self.cycle:
                    return out, []          # wait for the rest of this round
                missing = buf.missing(key)
                gone = [j for j in missing if buf.latest_cycle.get(j, -1) > self.cycle]
                if gone:
                    j = gone[0]
                    o, f = self._abort(f'neighbour {self.name(j)} is already in cycle '
                                       f'{buf.latest_cycle[j]} (this {self.agent_word} is late in '
                                       f'cycle {self.cycle})', False)
                    return out + o, f
                return out, []
            X = buf.take(key)
            if now is None:
                now = self.clock()
            self.waiting_since = now
            try:
                if self.phase == PHASE_VERDICT:
                    self._verdict = self._verdict and bool(np.all(X[:, 0] > 0.5))
                    t = float(np.min(X[:, 1]))
                    if not (t >= 0.0):          # NaN or negative: the safe scale is 0
                        t = 0.0
                    self._scale = min(self._scale, t)
                    self._sync = np.maximum(self._sync, np.max(X[:, 2:], axis=0))
                    self.iteration += 1
                    if self.iteration >= self.verdict_rounds:
                        return out, [self._end()]
                    out.append(Out(self.cycle, PHASE_VERDICT, self.iteration, self._verdict_x()))
                    continue
                spec = self._phases[self._pi]
                if self._final:
                    out += self._finish(X)
                    if not self.active:
                        return out, [self._end()]
                    continue
                r = self.agent.step(self.phase, X)
                self.iteration += 1
                self._steps[self._pi] = self.iteration
                if isinstance(r, tuple):
                    x, primal, dual, conv = r
                else:
                    x, primal, dual, conv = r, 0.0, 0.0, False
                if self.iteration < spec.iterations:
                    out.append(Out(self.cycle, self.phase, self.iteration, x, primal, dual, conv))
                elif self._pi + 1 < len(self._phases):
                    self._pi += 1
                    out += self._begin_phase()
                elif spec.exchange_final:
                    out.append(Out(self.cycle, self.phase, self.iteration, x, primal, dual, conv))
                    self._final = True
                else:
                    out += self._finish(None)
                    if not self.active:
                        return out, [self._end()]
            except CycleAbort as exc:
                o, f = self._abort(exc.reason, True, exc.causes or (self.own_id,))
                return out + o, f
        return out, []

    def _finish(self, X: Optional[np.ndarray]) -> list:
        """The agent's verdict after the last phase; starts the verdict flooding if any."""
        self._final = False
        res = self.agent.finish(X)
        result, ok, reason = res[:3]
        t = float(res[3]) if len(res) > 3 else 1.0
        self._scale = min(1.0, t) if t >= 0.0 else 0.0
        sync = np.full(self.sync_len, SYNC_NONE)
        if len(res) > 4 and res[4] is not None:
            v = np.asarray(res[4], dtype=float).reshape(-1)[:self.sync_len]
            sync[:len(v)] = np.where(np.isfinite(v), v, SYNC_NONE)
        self._sync = sync
        self._result = result
        self._verdict = bool(ok)
        self._own_reason = '' if ok else (reason or 'consensus failed')
        if self.verdict_rounds <= 0:
            self.active = False
            return []
        self.phase, self.iteration = PHASE_VERDICT, 0
        return [Out(self.cycle, PHASE_VERDICT, 0, self._verdict_x())]

    def _verdict_x(self) -> np.ndarray:
        return np.concatenate(([1.0 if self._verdict else 0.0, self._scale], self._sync))

    def _end(self) -> Done:
        self.active = False
        reason = self._own_reason
        if not reason and not self._verdict:
            reason = f'consensus failed at another {self.agent_word} (flooded verdict)'
        return Done(self.cycle, self._result, reason, tuple(self._steps),
                    (self.own_id,) if self._own_reason else (), self._scale, self._sync.copy())


def verdict_sync(t_start: Optional[float], t_finish: Optional[float],
                 user=None, sync_len: int = SYNC_LEN) -> Optional[np.ndarray]:
    """The values an agent floods with its verdict (``finish``'s fifth value), shape
    (sync_len,): its cycle start and finish on the node clock (slots ``SYNC_T_START``,
    ``SYNC_T_FINISH``; :func:`apply_time`) and, from slot ``SYNC_USER``, up to ``sync_len -
    SYNC_USER`` values of its own kind (``user``; non-finite ones become ``SYNC_NONE``);
    ``SYNC_NONE`` where there is nothing; None when there is nothing at all."""
    has_times = t_start is not None and t_finish is not None
    if not has_times and user is None:
        return None
    out = np.full(int(sync_len), SYNC_NONE)
    if has_times:
        out[SYNC_T_START], out[SYNC_T_FINISH] = float(t_start), float(t_finish)
    if user is not None:
        v = np.asarray(user, dtype=float).reshape(-1)[:int(sync_len) - SYNC_USER]
        out[SYNC_USER:SYNC_USER + len(v)] = np.where(np.isfinite(v), v, SYNC_NONE)
    return out


def apply_time(sync, period: float, lead: float,
               now: Optional[float] = None) -> Optional[float]:
    """When the commands of a cycle take effect, the same on every agent (``sync_commands``).

    ``max(t_s + period, t_f + lead)`` with ``t_s`` and ``t_f`` the latest cycle start and finish
    of the collective, which the verdict flooded (slots ``SYNC_T_START``, ``SYNC_T_FINISH`` of
    ``Done.sync``): the time the estimate targets (one period after the start), or, for a cycle
    that ran late, ``lead`` after the last agent finished (the verdict rounds and the delivery
    of the commands). None when the times were not flooded, and, given the agent's clock
    ``now``, when that time has passed (is less than ``APPLY_MIN_AHEAD`` ahead: no command
    arrives that fast, and a time a nanosecond ahead would round onto ``now`` in a message) or
    lies beyond ``now + 2 period + lead`` (only a faulty clock or message gives it): the
    commands then apply on arrival.
    """
    if sync is None or len(sync) <= SYNC_T_FINISH:
        return None
    t_s, t_f = float(sync[SYNC_T_START]), float(sync[SYNC_T_FINISH])
    if not (t_s > SYNC_NONE and t_f > SYNC_NONE and math.isfinite(t_s) and math.isfinite(t_f)):
        return None
    t = max(t_s + float(period), t_f + float(lead))
    if now is not None and not now + APPLY_MIN_AHEAD < t <= now + 2.0 * float(period) + float(lead):
        return None
    return t
