"""Recorded control cycles replayed with roller_node's own logic, in-process (pure: no rclpy).

Used by the per-cycle convergence analysis (:mod:`truss_bringup.analysis.convergence`) and the
convergence benchmark (``bench/bench_convergence.py``) on a
:class:`truss_bringup.analysis.cycle_log.CycleLog`:

- **settings** -- :func:`parameter_defaults` reads the defaults of the node's parameters from its
  installed parameter file, and :func:`agent_settings` (:mod:`roller_node.settings`, the node's
  own) / :func:`control_settings` build the :class:`AgentSettings` and the
  :class:`ControlSettings` of a cycle from a parameter dict (``w_edge_tracking`` replaces
  ``w_edge`` while a gait reference is active);
- **commands** -- :func:`replay_commands` feeds each module's recorded inputs (planner task, gait
  schedule, teleop) into a :class:`~roller_node.commands.CommandState`, in arrival order, and
  evaluates it at each of the module's recorded cycle starts, advancing the gait clock as
  ``RollerNode._maybe_start`` does (the schedule waits while the collective holds, and runs at
  the applied common scale);
- **rounds** -- :func:`synchronous_phase` steps N agents round by round with their neighbours'
  vectors of the previous round (the synchronous semantics of :mod:`admm_node.rounds`) and counts
  the rounds until every copy is within a tolerance of every other.

Notation
--------
N agents (modules); nv = n * dim; Y (N, nv) the agents' copies after a round
spread(Y) = max over coordinates of (max_i Y_i - min_i Y_i): the largest difference between any
two agents' copies (inf-norm), not only neighbours'
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from collections.abc import Callable, Mapping, Sequence

import numpy as np


from .agent import ModuleAgent
from .command_intake import CommandIntake
from .commands import ActiveCommands, CommandState
from .control_problem import ControlSettings
from .settings import agent_settings, base_control
from .safety import CommandRejected

__all__ = ['parameter_defaults', 'node_parameters', 'control_settings', 'agent_settings',
           'lead_time', 'replay_commands', 'seed_agent', 'copies_spread', 'PhaseRun',
           'synchronous_phase']

def parameter_defaults(path: Path | None = None) -> dict:
    """Defaults of roller_node's parameters (name -> value): its installed default parameter file
    ``share/roller_node/config/roller_node.yaml`` (equal to the declared defaults, a tested
    invariant), or ``path``.

    Raises
    ------
    ValueError
        The file has no ``/**: ros__parameters`` table.
    """
    import yaml
    if path is None:
        from truss_util.data import params_file
        path = params_file('roller_node', 'roller_node')
    doc = yaml.safe_load(Path(path).read_text()) or {}
    try:
        return dict(doc['/**']['ros__parameters'])
    except (KeyError, TypeError):
        raise ValueError(f'{path}: no /**: ros__parameters table') from None


def node_parameters(overrides: Mapping[str, object] | None = None, strict: bool = True) -> dict:
    """roller_node's parameters with ``overrides`` (e.g. a run's ``--module-param``) applied
    (``use_sim_time``, a ROS-wide parameter, is ignored).

    Raises
    ------
    ValueError
        With ``strict``, an override names no roller_node parameter (else it is ignored).
    """
    p = parameter_defaults()
    for k, v in (overrides or {}).items():
        if k == 'use_sim_time':
            continue
        if k not in p:
            if strict:
                raise ValueError(f'module parameter {k!r}: roller_node has no such parameter')
            continue
        p[k] = type(p[k])(v) if isinstance(p[k], float) and isinstance(v, int) else v
    return p


def control_settings(p: Mapping[str, object], tracking: bool) -> ControlSettings:
    """The control settings a replay solves a cycle with: the node's
    (:func:`roller_node.settings.base_control`), with ``w_edge_tracking`` while a gait reference is
    active. Without the support-polygon rows of :class:`roller_node.settings.ControlModes` (module
    0's, which follow the feet and the reference) and at the parameter's barrier rate (the node
    lowers it for cycles held longer than 0.25 s, :func:`admm_node.safe_scale.hold_gamma`)."""
    c = base_control(p)
    return replace(c, w_edge=float(p['w_edge_tracking'])) if tracking else c


def lead_time(p: Mapping[str, object]) -> float:
    """How far past its start a cycle's estimate looks (``estimate_lead`` periods) [s]."""
    return float(p['estimate_lead']) / float(p['cycle_rate'])


# ---------------------------------------------------------------------------------------------
# commands

def _inputs(log, module_id: int) -> list:
    """The module's inputs in arrival order: (arrival, kind, payload)."""
    ev = [(t, 0, 'gait', f) for t, f in log.gaits]
    ev += [(t, 1, 'task', f) for t, f in log.tasks]
    ev += [(t, 2, 'teleop', (lin, ang)) for t, lin, ang in log.teleop.get(module_id, [])]
    ev.sort(key=lambda e: (e[0], e[1]))
    return [(t, k, f) for t, _, k, f in ev]


def replay_commands(robot, log, p: Mapping[str, object], starts: Mapping[tuple, float],
                    estimates: Mapping[int, np.ndarray], moved: Mapping[tuple, float]
                    ) -> dict[tuple, ActiveCommands]:
    """What every module held in every recorded cycle: ``(module, cycle) -> ActiveCommands``.

    Parameters
    ----------
    robot : Robot
    log : truss_bringup.analysis.cycle_log.CycleLog
    p : mapping
        Node parameters (:func:`node_parameters`).
    starts : mapping
        ``(module, cycle) -> start`` [s, node clock] of every cycle the module started.
    estimates : mapping
        ``cycle -> x_hat`` (n, dim): the agreed estimate of each cycle that reached its control
        phase (the ``x_hat`` the next cycle's gait reference and node-position tasks use).
    moved : mapping
        ``(module, cycle) -> scale`` for the cycles the module moved in (absent: it held).
    """
    out: dict[tuple, ActiveCommands] = {}
    v_max = float(p['max_vertex_speed'])
    for mid in range(robot.n_modules):
        vertex = robot.modules[mid].vertex
        cs = CommandState(vertex=vertex, teleop_timeout=float(p['teleop_timeout']), v_max=v_max,
                          gait_gain=float(p['gait_gain']), accel=float(p['command_accel']))
        inputs = _inputs(log, mid)
        meas = log.measurements.get(mid, [])
        mt = np.array([m.stamp for m in meas])
        intake = CommandIntake(robot, cs, v_max, float(p['command_max_age']))
        k_in = 0
        x_hat = np.array(robot.x0, dtype=float)
        prev_start, prev_cycle = None, None

        def contact_at(t: float) -> bool:
            if len(mt):
                k = int(np.searchsorted(mt, t, side='right')) - 1
                return bool(meas[k].contact) if k >= 0 else False
            st = log.state_at(t)
            return st is not None and vertex in st[1]

        for cycle in sorted(c for (m, c) in starts if m == mid):
            now = starts[(mid, cycle)]
            while k_in < len(inputs) and inputs[k_in][0] <= now:
                t_in, kind, f = inputs[k_in]
                k_in += 1
                try:                             # as the node's topic callbacks
                    if kind == 'gait':
                        intake.take_gait(f)
                    elif kind == 'task':
                        intake.take_task(f, t_in)
                    else:
                        intake.take_teleop(f[0], f[1], t_in, contact_at(t_in))
                except CommandRejected:
                    pass                         # the node logs it and ignores the input
            if prev_start is not None:
                dt = now - prev_start
                scale = moved.get((mid, prev_cycle))
                if dt > 0.0 and scale is not None:
                    if scale < 1.0:
                        cs.pause_gait((1.0 - scale) * dt)
                elif dt > 0.0:
                    cs.pause_gait(dt)
            out[(mid, cycle)] = cs.active(now, x_hat, contact_at(now))
            prev_start, prev_cycle = now, cycle
            if cycle in estimates:
                x_hat = np.asarray(estimates[cycle], dtype=float).reshape(robot.n, robot.dim)
    return out


def seed_agent(agent: ModuleAgent, x_hat: np.ndarray, x_dot: np.ndarray | None = None) -> None:
    """Put a fresh agent where a module is after running up to a cycle: estimate and warm start
    ``x_hat`` (n, dim), control warm start and last applied motion ``x_dot`` (n, dim; None: it
    held), past its first cycle (touch-downs anchor at the estimate, not the robot file).
    The ADMM multipliers stay zero."""
    x = np.asarray(x_hat, dtype=float).reshape(agent.robot.n, agent.robot.dim)
    agent.x_hat = x.copy()
    agent.est.x = x.reshape(-1).copy()
    agent._first_cycle = False
    if x_dot is None:
        agent.forget_motion()
    else:
        xd = np.asarray(x_dot, dtype=float).reshape(x.shape)
        agent.ctrl.x = xd.reshape(-1).copy()
        agent._x_dot_last = xd.copy()


# ---------------------------------------------------------------------------------------------
# synchronous rounds

def copies_spread(Y: np.ndarray) -> float:
    """``max_k (max_i Y[i, k] - min_i Y[i, k])``: the largest inf-norm difference between any two
    agents' copies; Y has shape (N, nv)."""
    Y = np.asarray(Y, dtype=float)
    if Y.ndim != 2 or Y.shape[0] == 0:
        raise ValueError(f'copies must have shape (N, nv) with N >= 1, got {Y.shape}')
    return float(np.max(Y.max(axis=0) - Y.min(axis=0))) if Y.shape[1] else 0.0


@dataclass
class PhaseRun:
    """Outcome of :func:`synchronous_phase`.

    Attributes
    ----------
    rounds : int or None
        Rounds until the copies agreed within the tolerance (None: not within ``max_rounds``).
    rounds_run : int
    spreads : list of float
        :func:`copies_spread` after each round (index 0: the initial copies).
    Y : ndarray, shape (N, nv)
        The copies after the last round run.
    wall_per_round : float
        Wall seconds of one round (all N agent steps, in one process), mean over the rounds run.
    """

    rounds: int | None
    rounds_run: int
    spreads: list
    Y: np.ndarray
    wall_per_round: float


def synchronous_phase(step: Callable[[int, np.ndarray], np.ndarray], Y0: np.ndarray,
                      neighbours: Sequence[Sequence[int]], tol: float, max_rounds: int,
                      budget: int | None = None) -> PhaseRun:
    """Run one phase round by round: agent ``i`` computes ``step(i, Y[neighbours[i]])`` from its
    neighbours' copies of the previous round, all agents at once.

    Parameters
    ----------
    step : callable
        ``step(i, X_nbrs (d_i, nv)) -> new copy (nv,)`` of agent ``i`` (in a flooding agreement
        round every agent returns the round's wider vector instead; the spreads of such rounds
        compare those vectors, not copies).
    Y0 : ndarray, shape (N, nv)
        The copies every agent starts the phase with (``x^0``).
    neighbours : sequence of sequence of int
        Row order of ``X_nbrs`` for each agent.
    tol : float
        Agreement: :func:`copies_spread` <= ``tol``.
    max_rounds : int
        Cap when ``budget`` is None.
    budget : int, optional
        Run exactly this many rounds (a fixed-budget scheme, such as ADMM rounds followed by the
        finite-time averaging rounds); ``rounds`` is then ``budget`` when the copies agree at the
        end, else None. Without a budget the phase runs until, in a round ``r >= 1``, the copies
        agree and no copy moved by more than ``tol`` (the iteration has settled, not only passed
        close by), and ``rounds = r``.
    """
    Y = np.array(Y0, dtype=float)
    if Y.ndim != 2 or Y.shape[0] != len(neighbours):
        raise ValueError(f'Y0 must have one row per agent ({len(neighbours)}), got {Y.shape}')
    if not (tol > 0.0):
        raise ValueError(f'tol must be positive, got {tol}')
    limit = int(budget) if budget is not None else int(max_rounds)
    if limit < 0:
        raise ValueError(f'rounds must be >= 0, got {limit}')
    nbrs = [np.asarray(nb, dtype=int) for nb in neighbours]
    spreads = [copies_spread(Y)]
    wall = 0.0
    rounds = None
    r = 0
    while r < limit:
        t0 = time.perf_counter()
        Y_new = np.stack([np.asarray(step(i, Y[nbrs[i]]), dtype=float).reshape(-1)
                          for i in range(len(nbrs))])
        wall += time.perf_counter() - t0
        # a flooding agreement round sends wider vectors than a copy (admm_node.flooding): the
        # vectors are then not copies, nothing has settled
        moved = (float(np.max(np.abs(Y_new - Y))) if Y.size else 0.0) \
            if Y_new.shape == Y.shape else math.inf
        Y = Y_new
        r += 1
        spreads.append(copies_spread(Y))
        if budget is None and spreads[-1] <= tol and moved <= tol:
            rounds = r
            break
    if budget is not None and spreads[-1] <= tol:
        rounds = int(budget)
    return PhaseRun(rounds=rounds, rounds_run=r, spreads=spreads, Y=Y,
                    wall_per_round=wall / r if r else math.nan)
