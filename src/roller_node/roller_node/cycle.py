"""A roller module's control cycle on the shared round machine (pure: no rclpy).

The synchronous round logic (round keys, buffering of future rounds, late/duplicate drop, abort
markers carrying the root-cause ids, verdict flooding) is :class:`admm_node.rounds.RoundMachine`,
the same machine admm_node's vertex agents run. This module is the roller-specific glue:

- :class:`ModuleCycle` adapts a :class:`~roller_node.agent.ModuleAgent` to the machine's agent
  protocol for one cycle: ``K_est`` estimation rounds (eq. 4.21) and the agreement rounds (the
  last estimation vector is not sent, control starts right away), then ``K_ctrl`` control rounds
  and the agreement rounds, whose final ``x_dot`` is exchanged for the agreement check of
  :meth:`ModuleAgent.finish` (this module's verdict: disagreement <= ``consensus_tol``; its safe
  scale joins the verdict flooding);
- :class:`CycleMachine` keeps roller_node's interface (``start(cycle, meas, ...)``, ``receive``,
  ``check_timeout``, ``abort`` returning ``(outs, fins)`` with :class:`Finished` tuples).

Cycle numbers come from the shared clock (``floor(t / period)``); ``verdict_rounds`` (at least
the module graph's diameter) make the collective move together or hold together.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from admm_node.rounds import (ABORT_ITERATION, PHASE_CONTROL, PHASE_ESTIMATION, PHASE_VERDICT,
                              Done, Out, PhaseSpec, RoundBuffer, RoundMachine, verdict_sync)

from .agent import CycleResult, Measurement, ModuleAgent
from .control_problem import VertexCommand

__all__ = ['PHASE_ESTIMATION', 'PHASE_CONTROL', 'PHASE_VERDICT', 'ABORT_ITERATION', 'Out',
           'RoundBuffer', 'CycleMachine', 'ModuleCycle', 'Finished', 'module_name']


def module_name(j: int) -> str:
    return f'module_{j}'


class Finished(NamedTuple):
    """A cycle ended: ``result`` is None when it was aborted (``reason`` says why); its motion
    is already scaled by the collective's common ``scale``. The iteration counts are the rounds
    of each phase, agreement rounds included."""

    cycle: int
    result: CycleResult | None
    reason: str
    est_iterations: int
    ctrl_iterations: int
    scale: float = 1.0
    sync: object = None


class ModuleCycle:
    """One control cycle of a module in the round-agent protocol of
    :class:`admm_node.rounds.RoundMachine`."""

    def __init__(self, agent: ModuleAgent, meas: Measurement,
                 commands: Sequence[VertexCommand] = (),
                 x_dot_ref: np.ndarray | None = None, consensus_tol: float = float('inf'),
                 t_target: float | None = None, sync=None, extra_est: int = 0,
                 t_start: float | None = None, clock=None) -> None:
        self.agent = agent
        self.extra_est = max(int(extra_est), 0)
        self.sync = sync
        self.t_start = t_start
        self.clock = clock
        self.meas = meas
        self.t_target = t_target
        self.commands = tuple(commands)
        self.x_dot_ref = x_dot_ref
        self.consensus_tol = float(consensus_tol)
        s = agent.settings
        K = agent.agreement_rounds
        if agent.flooded_estimate:
            self.extra_est = 0                # the flooded estimate is exact: nothing to catch up
        self.phases = (PhaseSpec(PHASE_ESTIMATION, agent.estimation_rounds + self.extra_est),
                       PhaseSpec(PHASE_CONTROL, s.ctrl_iterations + K, True))

    def begin_phase(self, phase: int) -> np.ndarray:
        if phase == PHASE_ESTIMATION:
            return self.agent.begin_estimation(self.meas, self.t_target, self.extra_est)
        return self.agent.begin_control(self.commands, self.x_dot_ref)

    def step(self, phase: int, X: np.ndarray) -> np.ndarray:
        if phase == PHASE_ESTIMATION:
            return self.agent.estimation_step(X)
        return self.agent.control_step(X)

    def finish(self, X_final: np.ndarray):
        res = self.agent.finish(X_final)
        ok = bool(math.isfinite(res.disagreement) and res.disagreement <= self.consensus_tol)
        reason = '' if ok else (f'consensus failed (disagreement {res.disagreement:.3g} > '
                                f'tolerance {self.consensus_tol:.3g})')
        # the cycle start and finish (the command time) and the node's gait clock ``sync``
        t_finish = self.clock() if self.clock is not None else None
        return res, ok, reason, res.scale, verdict_sync(self.t_start, t_finish, self.sync)



class CycleMachine:
    """Round-by-round driver of one module's control cycle (see the module docstring).

    Parameters
    ----------
    agent : ModuleAgent
    round_timeout : float
        Wall seconds a round may wait for the neighbours before the cycle is aborted.
    consensus_tol : float
        This module holds when its final disagreement with a neighbour exceeds this [m/s].
    verdict_rounds : int
        Rounds flooding the verdict (0: none).
    """

    def __init__(self, agent: ModuleAgent, round_timeout: float = 0.5,
                 consensus_tol: float = float('inf'), verdict_rounds: int = 0) -> None:
        self.agent = agent
        self.consensus_tol = float(consensus_tol)
        self.rounds = RoundMachine(agent.module_id, agent.neighbours, nv=agent.nv,
                                   lengths=agent.message_lengths(agent.nv),
                                   round_timeout=round_timeout, verdict_rounds=verdict_rounds,
                                   name=module_name, agent_word='module')

    # state of the shared machine
    buffer = property(lambda self: self.rounds.buffer)
    cycle = property(lambda self: self.rounds.cycle)
    phase = property(lambda self: self.rounds.phase)
    iteration = property(lambda self: self.rounds.iteration)
    active = property(lambda self: self.rounds.active)
    waiting_since = property(lambda self: self.rounds.waiting_since)
    key = property(lambda self: self.rounds.key)
    round_timeout = property(lambda self: self.rounds.round_timeout)
    verdict_rounds = property(lambda self: self.rounds.verdict_rounds)

    @property
    def K_est(self) -> int:
        return self.agent.settings.est_iterations

    @property
    def K_ctrl(self) -> int:
        return self.agent.settings.ctrl_iterations

    @staticmethod
    def finished(d: Done) -> Finished:
        """The machine's :class:`~admm_node.rounds.Done` as roller_node's :class:`Finished`."""
        it = tuple(d.iterations) + (0, 0)
        res = d.result.scaled(d.scale) if d.result is not None else None
        return Finished(d.cycle, res, d.reason, int(it[0]), int(it[1]), float(d.scale), d.sync)

    def _conv(self, res) -> tuple[list[Out], list[Finished]]:
        outs, dones = res
        return outs, [self.finished(d) for d in dones]

    def cycle_agent(self, meas: Measurement, commands: Sequence[VertexCommand] = (),
                    x_dot_ref: np.ndarray | None = None,
                    t_target: float | None = None, sync=None, extra_est: int = 0,
                    t_start: float | None = None, clock=None) -> ModuleCycle:
        return ModuleCycle(self.agent, meas, commands, x_dot_ref, self.consensus_tol, t_target,
                           sync, extra_est, t_start, clock)

    def start(self, cycle: int, meas: Measurement | None, now_wall: float,
              commands: Sequence[VertexCommand] = (), x_dot_ref: np.ndarray | None = None,
              hold_reason: str = '', t_target: float | None = None, sync=None,
              causes: Sequence[int] | None = None, extra_est: int = 0,
              t_start: float | None = None, clock=None) -> tuple[list[Out], list[Finished]]:
        """Begin ``cycle`` (must be later than the last one); ``t_target``: the node-clock time
        the estimate is for (:meth:`ModuleAgent.begin_estimation`); ``sync``: values flooded
        by their maximum with the verdict (:class:`admm_node.rounds.Done`); ``extra_est``:
        estimation rounds beyond ``est_iterations`` in this cycle, the same on every module (a
        catch-up cycle after an agreed stop); ``t_start`` and ``clock`` (``clock() -> float``,
        the node clock): the cycle start and the clock whose reading at the finish the verdict
        floods with it (:func:`admm_node.rounds.verdict_sync`).

        With a ``hold_reason`` (or no measurement) the cycle is started and aborted at once, and
        the abort marker (naming ``causes``, default this module, as the root cause) tells the
        neighbours.
        """
        if not hold_reason and meas is None:
            hold_reason = 'no measurement received yet'
        return self._conv(self.rounds.start(
            cycle, self.cycle_agent(meas, commands, x_dot_ref, t_target, sync, extra_est,
                                    t_start, clock),
            now_wall, hold_reason, causes))

    def receive(self, sender: int, cycle: int, phase: int, iteration: int, x: np.ndarray,
                now_wall: float) -> tuple[list[Out], list[Finished]]:
        """Handle one neighbour message; returns what to send and any finished cycle."""
        return self._conv(self.rounds.receive(sender, cycle, phase, iteration, x, now_wall))

    def check_timeout(self, now_wall: float,
                      silent: Sequence[int] = ()) -> tuple[list[Out], list[Finished]]:
        """Abort the running cycle if the current round waited too long or a neighbour it waits
        for is silent (``silent`` from :class:`~roller_node.safety.HoldMonitor`)."""
        return self._conv(self.rounds.check_timeout(now_wall, silent))

    def abort(self, reason: str, causes: Sequence[int] = ()) -> tuple[list[Out], list[Finished]]:
        """Abort the running cycle from outside (e.g. a stalled sensor) and tell the neighbours."""
        return self._conv(self.rounds.abort(reason, causes))
