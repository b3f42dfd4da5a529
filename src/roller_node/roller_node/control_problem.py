"""One roller module's share of the distributed control problem on ``x_dot`` (sec. 4.5, pure).

Thin adapter: the control problem itself -- cost split, equalities, barrier rows and the rule
that every shared row (tube length, feet, length/collision/angle/ground/rigidity rows) has exactly
one holder -- is :func:`admm_node.control.agent_control_problem` on the module graph. This module
only maps roller_node's settings and commands onto it. Summed over all modules the local problems
give the centralised problem (eqs. 4.28-4.30)::

    min   w_edge ||R x_dot||^2 + w_track ||x_dot - x_dot_ref||^2_S + eps ||x_dot||^2        (4.23)
    s.t.  x_dot_v = 0                   for every foot v (contact, pinned feet)             (4.26)
          T x_dot = 0                   tube lengths are invariant (docs/errata.md)
          A_cmd x_dot = b_cmd           teleop / node / centre-of-mass velocity         (4.27)
          J_g x_dot <= max(-gamma (g + b), 0)  feasibility rows near their limit (barrier)

Holders (admm_node.control, "Ownership rule"): edge rows by the module at the edge's first stop,
vertex rows (feet, angles, ground) by the lowest-id module at the vertex, tube rows by the tube's
passive module, the rigidity index (eq. 2.17) by module 0, commands by the module that received
them. Cost rows are split (edge: half to each end module; tracking: among the modules at the
vertex; eps over all modules).

Notation
--------
x_hat    (n, dim) estimated shape; R = R(x_hat) (m, n*dim) scaled rigidity matrix (eq. 2.3)
T        (n_tubes, n*dim) tube-length rows, ``T_t = sum_{e in tube t} R_e``
g, J_g   feasibility constraints ``g(x) <= 0`` and their Jacobian (truss_kinematics.constraints)
s_dot    module rates; module at stop k of a tube: ``s_dot_k = sum_{j<k} (R x_dot)_{e_j}``
         (the least-squares solution of ``B_a^T s_dot = R x_dot`` when ``T x_dot = 0``)
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from admm_node import control as ctl
from admm_node.consensus import LocalProblem
from admm_node.graphs import AgentGraph, module_graph
from truss_kinematics.model import Robot
from truss_kinematics.rigidity import rigidity_matrix

from .stability import support_rows

__all__ = ['ControlSettings', 'VertexCommand', 'control_problem', 'module_rate', 'control_spec',
           'to_admm_commands']


@dataclass(frozen=True)
class ControlSettings:
    """Weights and constraint-handling constants of the control problem.

    Attributes
    ----------
    w_edge : float
        Weight of ``||R x_dot||^2`` (eq. 4.23).
    w_track : float
        Weight of the reference-tracking term (gait schedules).
    eps : float
        Regularisation ``eps ||x_dot||^2`` (keeps the centralised problem strictly convex).
    gamma : float
        Barrier rate [1/s]: rows ``J_g x_dot <= max(-gamma (g + b), 0)``. With the control
        period ``T``, ``gamma T <= 1`` keeps one period's first-order step at or before the
        buffered level.
    margin_* : float
        Distance to the limit (physical units) below which a constraint row becomes active:
        length [m], collision [m], angle [deg], rigidity [index], ground [m].
    buffer_* : float
        The barrier aims this far (same units) inside the limit, so estimation noise, the
        not-quite-converged consensus and the first-order prediction do not carry the true shape
        over the limit. The angle and rigidity buffers are the largest: the demo crossed those
        limits (by 0.15 deg and 0.0011) with buffers of 0.5 deg and 5e-4, and with 2 deg / 0.002
        a run still came within 0.0009 of the rigidity limit: while the shape moves towards a
        limit the estimate (relative-position noise 0.01 m) lags it and over-estimates the
        margin by up to about 1 deg and 0.002. The gait's tipping shape keeps 4.7 deg and 0.0042.
    support : bool
        Keep the centre of mass over the feet (:mod:`roller_node.stability`; 3D robots), with
        ``margin_support`` / ``buffer_support`` [m]. The node turns it on without a gait, with a
        finished one, and while tracking a gait with ``support_follows_reference``.
    support_follows_reference : bool
        With a reference velocity, no row for the support edges the reference moves the centre
        of mass towards (a planned roll; :mod:`admm_node.support_polygon`).
    """

    w_edge: float = 1.0
    w_track: float = 1.0
    eps: float = 1e-6
    gamma: float = 2.0
    margin_length: float = 0.1
    margin_collision: float = 0.1
    margin_angle: float = 8.0
    margin_rigidity: float = 0.008
    margin_ground: float = 0.05
    buffer_length: float = 0.005
    buffer_collision: float = 0.01
    buffer_angle: float = 2.5
    buffer_rigidity: float = 0.0035
    buffer_ground: float = 0.005
    support: bool = False
    margin_support: float = 0.15
    buffer_support: float = 0.05
    support_follows_reference: bool = False


@dataclass(frozen=True)
class VertexCommand:
    """A velocity equality held by this module: ``S x_dot = value``.

    Attributes
    ----------
    kind : str
        'teleop', 'node', 'com' (for logs).
    vertex : int
        Target vertex (-1 for the centre of mass).
    value : ndarray, shape (dim,)
        Velocity [m/s].
    """

    kind: str
    vertex: int
    value: np.ndarray


_SPECS: dict = {}
_GRAPHS: dict = {}


def cached_per_robot(cache: dict, robot: Robot, key, build: Callable[[], object],
                     size: int = 64):
    """``build()`` once per robot object and ``key`` (hashable), kept in ``cache``: the modules
    of one process share what is derived from the robot file. An entry holds its robot, so a
    reused ``id`` of a freed robot is not taken for it; the cache is emptied past ``size``."""
    k = (id(robot), key)
    hit = cache.get(k)
    if hit is not None and hit[0] is robot:
        return hit[1]
    value = build()
    if len(cache) >= size:
        cache.clear()
    cache[k] = (robot, value)
    return value


def control_spec(robot: Robot, settings: ControlSettings) -> tuple[ctl.ControlSpec, AgentGraph]:
    """The admm_node :class:`~admm_node.control.ControlSpec` (pinned feet, the robot's limits)
    and the module graph of ``robot`` for ``settings`` (cached per robot and settings; the graph
    per robot alone, since the settings change with the barrier rate,
    ``admm_node.safe_scale.hold_gamma``)."""
    return cached_per_robot(_SPECS, robot, settings, lambda: (
        _control_spec(robot, settings),
        cached_per_robot(_GRAPHS, robot, None, lambda: module_graph(robot))))


def _control_spec(robot: Robot, settings: ControlSettings) -> ctl.ControlSpec:
    s = settings
    return ctl.control_spec(
        robot, cost='rate', feet='pinned', w_edge=s.w_edge, w_track=s.w_track, eps=s.eps,
        gamma=s.gamma, margin_length=s.margin_length, margin_collision=s.margin_collision,
        margin_angle=s.margin_angle, margin_rigidity=s.margin_rigidity,
        margin_ground=s.margin_ground, buffer_length=s.buffer_length,
        buffer_collision=s.buffer_collision, buffer_angle=s.buffer_angle,
        buffer_rigidity=s.buffer_rigidity, buffer_ground=s.buffer_ground)


def to_admm_commands(commands: Sequence[VertexCommand], dim: int) -> list:
    """:class:`VertexCommand` -> admm_node NodeVelocity / ComVelocity."""
    out = []
    for cmd in commands:
        val = tuple(float(v) for v in np.asarray(cmd.value, dtype=float).reshape(dim))
        out.append(ctl.ComVelocity(val) if cmd.vertex < 0
                   else ctl.NodeVelocity(int(cmd.vertex), val))
    return out


def control_problem(robot: Robot, module_id: int, x_hat: np.ndarray, contact: bool,
                    commands: Sequence[VertexCommand] = (), x_dot_ref: np.ndarray | None = None,
                    settings: ControlSettings = ControlSettings(),
                    feet: Sequence[int] | None = None) -> LocalProblem:
    """Local control problem of one module at its shape estimate ``x_hat``.

    Parameters
    ----------
    robot : Robot
    module_id : int
    x_hat : ndarray, shape (n, dim)
        This module's shape estimate [m].
    contact : bool
        This module's contact sensor (its vertex is a foot).
    commands : sequence of VertexCommand
        Velocity equalities this module holds.
    x_dot_ref : ndarray, shape (n, dim), optional
        Reference velocity to track (gait schedule); None: no tracking term.
    settings : ControlSettings
    feet : sequence of int, optional
        Other vertices known to be feet (only used to skip their ground rows; default none).

    Returns
    -------
    LocalProblem
        ``labels`` name every equality row then every inequality row.
    """
    spec, graph = control_spec(robot, settings)
    prob = ctl.agent_control_problem(
        spec, graph, int(module_id), np.asarray(x_hat, dtype=float).reshape(robot.n, robot.dim),
        support=tuple(feet) if feet is not None else (), contact=bool(contact),
        commands=to_admm_commands(commands, robot.dim),
        x_dot_ref=None if x_dot_ref is None else np.asarray(x_dot_ref, dtype=float).reshape(-1))
    if settings.support and robot.dim == 3 and int(module_id) == 0:
        ref = x_dot_ref if settings.support_follows_reference else None
        G, h, labels = support_rows(np.asarray(x_hat, dtype=float).reshape(robot.n, 3),
                                    robot.mass, settings.gamma, settings.margin_support,
                                    settings.buffer_support, x_dot_ref=ref)
        if len(h):
            prob = LocalProblem(prob.nv, prob.D, prob.f, prob.A, prob.b,
                                np.vstack([prob.G, G]), np.concatenate([prob.h, h]),
                                list(prob.labels) + labels,
                                h_safe=np.concatenate([prob.h_safe, h]))
    return prob


def module_rate(robot: Robot, module_id: int, x_hat: np.ndarray, x_dot: np.ndarray) -> float:
    """Velocity ``s_dot`` of one module along its tube for the agreed ``x_dot`` [m/s].

    Module at stop k: ``s_dot_k = sum_{j<k} L_dot_{e_j}`` with ``L_dot = R(x_hat) x_dot`` (eq.
    3.14 solved along the tube from the passive module, ``s_dot_0 = 0``). Equal to the
    least-squares solution of ``B_a^T s_dot = R x_dot`` when every tube length is kept.
    """
    mod = robot.modules[module_id]
    if mod.passive:
        return 0.0
    tube = robot.tubes[mod.tube]
    R = rigidity_matrix(np.asarray(x_hat, dtype=float).reshape(robot.n, robot.dim), robot.edges)
    L_dot = R[list(tube.edge_ids[:mod.stop])] @ np.asarray(x_dot, dtype=float).reshape(-1)
    return float(L_dot.sum())
