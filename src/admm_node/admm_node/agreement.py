"""What every agent kind shares around its ADMM phases (pure: no rclpy): the agreement rounds
that end each phase, and the motion memory that warm-starts the next estimate.

Used by the roller modules (``roller_node.agent.ModuleAgent``) and the vertex agents of a
linear-actuator truss (:class:`admm_node.vertex_agent.VertexAgent`), which differ in their
measurements and actuators but run the same cycle (see the roller module's docstring for the
method and ``docs/distributed.md`` for why):

- a phase is ``K`` ADMM rounds (:meth:`admm_node.consensus.Agent.fast_step`), then the agreement
  rounds: finite-time exact averaging (:mod:`admm_node.finite_time`, one round per distinct
  non-zero Laplacian eigenvalue) or flooding of every copy (:mod:`admm_node.flooding`, one round
  per hop of the graph's diameter, wider messages), whichever needs fewer rounds unless the
  method is named (:meth:`AgreedPhases.init_agreement`); at the last one the ADMM copy is set to
  the mean, the next cycle's warm start;
- :meth:`AgreedPhases.predict` moves the estimate along the agreed (applied) motion and keeps
  that motion to carry measurements forward with; :meth:`AgreedPhases.forget_motion` after a hold.

Notation
--------
x_i    (nv,) this agent's ADMM copy;  X (d, nv) the neighbours' vectors of the same round
y      the averaging iterate; K the phase's ADMM rounds
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .consensus import Agent
from .finite_time import average_step, steps_for_neighbours
from .flooding import Flood, choose, flood_plan
from .rounds import CycleAbort
from .sender_faults import MAX_POSITION, MAX_VELOCITY

__all__ = ['spread', 'check_round', 'AgreedPhases']


def spread(x: np.ndarray, X: np.ndarray | None) -> float:
    """``max_j ||x - X_j||_inf`` (0 without neighbours' vectors).

    Raises
    ------
    CycleAbort
        The neighbours' vectors are not as long as ``x`` (see :func:`check_round`).
    """
    if X is None or X.size == 0:
        return 0.0
    check_round(X, x.size, 'this round')
    return float(np.max(np.abs(X - x[None, :])))


def check_round(X: np.ndarray, n: int, what: str) -> None:
    """Abort the cycle (announced) when the neighbours' vectors ``X`` (d, k) of a round are not
    ``n`` long: the agents disagree on the cycle's rounds (one runs an ADMM round where another
    already floods, e.g. after different catch-up rounds), and the round cannot be computed."""
    if X.ndim != 2 or X.shape[1] != n:
        raise CycleAbort(f'{what}: neighbours sent {X.shape[-1]} values, this agent expects {n} '
                         '(the agents disagree on the rounds of this cycle)')


class AgreedPhases:
    """Mixin of the agent kinds: needs ``avg_steps`` (the averaging step sizes, empty when the
    agreement is off), ``est`` (the estimation :class:`~admm_node.consensus.Agent`), ``robot``,
    and ``ctrl`` (the control one), and initialises nothing itself (``_y``, ``_x_dot_last`` are set
    by the agent's ``__init__``).
    """

    avg_steps: np.ndarray
    est: Agent
    ctrl: Agent
    _flood: Flood | None = None
    agreement_method: str = 'laplacian'

    def init_agreement(self, graph: Sequence[Sequence[int]], own_id: int,
                       neighbours: Sequence[int], nv: int, enabled: bool = True,
                       method: str = 'auto') -> None:
        """Set up the agreement rounds (call once from the agent's ``__init__``).

        Parameters
        ----------
        graph : sequence of sequence of int
            ``graph[j]``: the neighbours of agent ``j`` (the whole communication graph, known
            from the robot file: every agent derives the same rounds).
        own_id : int
        neighbours : sequence of int
            This agent's neighbours in the row order of the round matrices.
        nv : int
            Length of the ADMM vectors.
        enabled : bool
            False: no agreement rounds (the copies stay as ADMM leaves them).
        method : {'auto', 'laplacian', 'flooding'}
            'auto': flooding when the graph's diameter is below its number of distinct non-zero
            Laplacian eigenvalues (fewer rounds), else the finite-time average.

        Raises
        ------
        ValueError
            An unknown ``method``.
        """
        self._flood = None
        self.avg_steps = np.zeros(0)
        if not enabled:
            choose(method, 0, flood_plan(graph))      # still rejects an unknown method
            self.agreement_method = 'off'
            return
        steps = steps_for_neighbours(tuple(tuple(nb) for nb in graph))
        plan = flood_plan(graph)
        self.agreement_method = choose(method, len(steps), plan)
        if self.agreement_method == 'flooding':
            self._flood = Flood(plan, own_id, neighbours, nv)
        else:
            self.avg_steps = steps

    @property
    def agreement_rounds(self) -> int:
        """Rounds of agreement ending each phase (0: agreement off)."""
        if self._flood is not None:
            return self._flood.plan.rounds
        return len(self.avg_steps)

    def message_lengths(self, nv: int) -> frozenset:
        """Every length an ADMM-phase message of this agent kind may have (flooding rounds send
        wider vectors, :mod:`admm_node.flooding`)."""
        if self._flood is not None:
            return self._flood.plan.lengths(nv)
        return frozenset([int(nv)])

    def _phase_step(self, admm: Agent, k: int, K: int, X: np.ndarray) -> tuple[np.ndarray, float]:
        """Round ``k`` of a phase: ADMM while ``k < K``, then the averaging rounds; at the last
        averaging round the ADMM copy becomes the mean (the next warm start). Returns the new
        vector and, at the first averaging round, the ADMM copies' spread (else -1). Rounds past
        the averaging ones (callers stepping the agent by hand) are plain ADMM again."""
        if k < K or k >= K + self.agreement_rounds:
            check_round(X, admm.x.size, f'ADMM round {k + 1}')
            x = admm.fast_step(X).copy()
            self._check_copy(admm, k, x)
            return x, -1.0
        j = k - K
        s = -1.0
        if self._flood is not None:
            fl = self._flood
            if j == 0:
                s = spread(admm.x, X)
                fl.begin(admm.x)
            try:
                fl.merge(j, X)
            except ValueError as exc:
                raise CycleAbort(str(exc)) from None
            if j == fl.plan.rounds - 1:
                admm.x = fl.mean()
                return admm.x.copy(), s
            return fl.message(), s
        check_round(X, admm.x.size, f'averaging round {j + 1}')
        if j == 0:
            s = spread(admm.x, X)
            self._y = admm.x.copy()
        self._y = average_step(self._y, X, float(self.avg_steps[j]))
        if j == len(self.avg_steps) - 1:
            admm.x = self._y.copy()
        return self._y.copy(), s

    def _check_copy(self, admm: Agent, k: int, x: np.ndarray) -> None:
        """Abort the cycle (announced, this agent the cause) when an ADMM round left a copy that
        is not finite or beyond what a neighbour accepts from a correct agent
        (:class:`admm_node.sender_faults.MessageCheck`: 1e3 m, 1e2 m/s). A local problem that
        drives the iterates apart (commands a barrier row forbids, say) then ends as one aborted
        cycle on every agent and a cold start, instead of a message its neighbours take for a
        faulty agent and hold for, ``hold_time`` long."""
        control = admm is self.ctrl
        bound = MAX_VELOCITY if control else MAX_POSITION
        m = float(np.max(np.abs(x))) if x.size else 0.0
        if not m <= bound:                          # also NaN
            what, unit = ('control', 'm/s') if control else ('estimation', 'm')
            raise CycleAbort(f'{what} ADMM copy diverged: {m:.3g} {unit} after round {k + 1} '
                             f'(at most {bound:g})')

    def predict(self, x_dot: np.ndarray, dt: float) -> None:
        """Warm start of the next estimation: move the estimate along the agreed (applied)
        ``x_dot`` for ``dt`` seconds (call only when the collective actually moved); ``x_dot`` is
        also the motion measurements are carried forward with (``begin_estimation``)."""
        xd = np.asarray(x_dot, dtype=float)
        self.est.x = self.est.x + dt * xd.reshape(-1)
        self._x_dot_last = xd.reshape(self.robot.n, self.robot.dim).copy()

    def forget_motion(self) -> None:
        """The collective held: no motion to carry measurements forward with."""
        self._x_dot_last = None

    def reset(self) -> None:
        """Cold start of both ADMM agents after an aborted cycle; the estimate is kept as the
        next starting point.

        An aborted cycle's rounds end at different iterations on different agents, so the
        multipliers no longer sum to zero; the symmetric rounds that follow conserve that sum,
        and a non-zero sum biases the consensus solution for good (on the octahedron after a tip:
        a shape estimate 3-7 cm off that no later cycle corrects, its measurement residual
        stopping the collective). Every agent aborts the same cycle, so every agent resets.
        """
        self.est.reset(self.est.x.copy())
        self.ctrl.reset()
