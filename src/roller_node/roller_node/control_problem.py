"""One roller module's share of the distributed control problem on ``x_dot`` (sec. 4.5, pure).

Thin adapter in roller_node: it builds an :class:`admm_node.consensus.LocalProblem` for one
module from what that module knows (its own edges and vertex, its contact flag, the commands it
received, the shared shape estimate ``x_hat``). Summed over all modules the local problems give
the centralised problem (eqs. 4.28-4.30)::

    min   w_L ||R x_dot||^2 + w_track ||x_dot - x_dot_ref||^2_S + eps ||x_dot||^2        (4.23)
    s.t.  x_dot_v = 0                   for every foot v (contact)                      (4.26)
          T x_dot = 0                   tube lengths are invariant (DESIGN.md)
          A_cmd x_dot = b_cmd           teleop / node / centre-of-mass velocity         (4.27)
          J_g x_dot <= max(-gamma (g(x_hat) + b), 0)  feasibility rows near their limit (sec. 4.5)

Who holds what (local knowledge only):

- edge cost ``||R_e x_dot||^2``: half each to the two modules at the ends of tube edge ``e``;
- tracking ``||x_dot_v - x_dot_ref_v||^2`` (gait schedules, S = non-foot vertices): split among the
  modules at vertex ``v``; ``eps`` regularisation split over all modules;
- foot rows: the modules at that vertex whose contact sensor is on;
- tube rows ``T_t``: the passive module of tube ``t`` only (one holder: copies built at slightly
  different ``x_hat`` would be inconsistent equalities whose multipliers grow without bound);
- command rows: only the module(s) that received the command (teleop: one module);
- inequality rows (length of its own edges, collisions of its ahead edge, angles and ground at its
  vertex, the rigidity index at passive modules) only while within a margin of the limit, as a rate
  constraint ``dg/dt <= max(-gamma (g + b), 0)`` (a control barrier: a level ``b`` inside the
  limit is approached no faster than exponentially and not crossed to first order; the bound is
  never negative, so standing still always satisfies it).

Notation
--------
x_hat    (n, dim) estimated shape; R = R(x_hat) (m, n*dim) scaled rigidity matrix (eq. 2.3)
T        (n_tubes, n*dim) tube-length rows, ``T_t = sum_{e in tube t} R_e``
M_com    (dim, n*dim) mass matrix, ``com_dot = M_com x_dot`` (eq. 2.22)
g, J_g   feasibility constraints ``g(x) <= 0`` and their Jacobian (truss_kinematics.constraints)
s_dot    module rates; module at stop k of a tube: ``s_dot_k = sum_{j<k} (R x_dot)_{e_j}``
         (the least-squares solution of ``B_a^T s_dot = R x_dot`` when ``T x_dot = 0``)
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from admm_node.consensus import LocalProblem
from truss_kinematics.constraints import constraints as feasibility_constraints
from truss_kinematics.mass import mass_matrix
from truss_kinematics.model import Robot
from truss_kinematics.rigidity import rigidity_matrix

__all__ = ['ControlSettings', 'VertexCommand', 'control_problem', 'module_rate', 'active_rows',
           'held_constraint_rows', 'barrier_buffer']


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
        Barrier rate [1/s]: rows ``J_g x_dot <= -gamma g``.
    margin_* : float
        Distance to the limit (physical units) below which a constraint row becomes active:
        length [m], collision [m], angle [deg], rigidity [index], ground [m].
    buffer_* : float
        The barrier aims this far (same units) inside the limit: rows are
        ``J_g x_dot <= -gamma (g + b)`` with ``b`` the buffer expressed in the units of ``g``, so
        estimation noise and the first-order prediction do not carry the true shape over the limit.
    """

    w_edge: float = 1.0
    w_track: float = 1.0
    eps: float = 1e-6
    gamma: float = 2.0
    margin_length: float = 0.1
    margin_collision: float = 0.1
    margin_angle: float = 5.0
    margin_rigidity: float = 0.005
    margin_ground: float = 0.05
    buffer_length: float = 0.005
    buffer_collision: float = 0.005
    buffer_angle: float = 0.5
    buffer_rigidity: float = 5e-4
    buffer_ground: float = 0.005


@dataclass(frozen=True)
class VertexCommand:
    """A velocity equality held by this module: ``S x_dot = value``.

    Attributes
    ----------
    kind : str
        'teleop', 'node', 'com' (for labels).
    vertex : int
        Target vertex (-1 for the centre of mass).
    value : ndarray, shape (dim,)
        Velocity [m/s].
    """

    kind: str
    vertex: int
    value: np.ndarray


def active_rows(kind: np.ndarray, value: np.ndarray, limit: np.ndarray, s: ControlSettings) -> np.ndarray:
    """Boolean mask of the constraint rows within their margin of the limit."""
    mask = np.zeros(len(kind), dtype=bool)
    dist = np.full(len(kind), np.inf)
    k = np.asarray(kind)
    lo = np.isin(k, ('length_min', 'collision', 'angle', 'rigidity'))
    dist[lo] = value[lo] - limit[lo]
    hi = k == 'length_max'
    dist[hi] = limit[hi] - value[hi]
    gr = k == 'ground'
    dist[gr] = value[gr] - limit[gr]
    margin = np.select([np.isin(k, ('length_min', 'length_max')), k == 'collision', k == 'angle',
                        k == 'rigidity', k == 'ground'],
                       [s.margin_length, s.margin_collision, s.margin_angle, s.margin_rigidity,
                        s.margin_ground], default=-np.inf)
    mask[:] = dist < margin
    return mask


def barrier_buffer(kind: np.ndarray, value: np.ndarray, limit: np.ndarray,
                   s: ControlSettings) -> np.ndarray:
    """The buffers of :class:`ControlSettings` in the units of each row's ``g``.

    length (``g = L^2 - L_lim^2`` up to sign): ``2 L b``; angle (``g = cos theta - cos theta_min``):
    ``sin(theta_min) b``; collision, rigidity, ground (``g`` linear in the value): ``b``.
    """
    k = np.asarray(kind)
    out = np.zeros(len(k))
    ln = np.isin(k, ('length_min', 'length_max'))
    out[ln] = 2.0 * value[ln] * s.buffer_length
    an = k == 'angle'
    out[an] = np.sin(np.radians(limit[an])) * np.radians(s.buffer_angle)
    out[k == 'collision'] = s.buffer_collision
    out[k == 'rigidity'] = s.buffer_rigidity
    out[k == 'ground'] = s.buffer_ground
    return out


def held_constraint_rows(robot: Robot, module_id: int, kind: np.ndarray, where: Sequence[tuple],
                         contact: bool) -> np.ndarray:
    """Boolean mask of the feasibility rows this module holds (see the module docstring)."""
    mod = robot.modules[module_id]
    own_edges = set(robot.module_edge_ids(module_id))
    ahead = robot.module_edge_ids(module_id)[1]
    v = mod.vertex
    out = np.zeros(len(kind), dtype=bool)
    for r, (k, w) in enumerate(zip(kind, where)):
        if k in ('length_min', 'length_max'):
            out[r] = w[0] in own_edges
        elif k == 'collision':
            out[r] = w[0] == ahead
        elif k == 'angle':
            out[r] = w[0] == v
        elif k == 'ground':
            out[r] = (w[0] == v) and not contact
        elif k == 'rigidity':
            out[r] = mod.passive
    return out


def control_problem(robot: Robot, module_id: int, x_hat: np.ndarray, contact: bool,
                    commands: Sequence[VertexCommand] = (), x_dot_ref: np.ndarray | None = None,
                    settings: ControlSettings = ControlSettings(),
                    feet: Sequence[int] | None = None) -> LocalProblem:
    """Local control problem of one module at the shape estimate ``x_hat``.

    Parameters
    ----------
    robot : Robot
    module_id : int
    x_hat : ndarray, shape (n, dim)
        Agreed shape estimate [m].
    contact : bool
        This module's contact sensor (its vertex is a foot).
    commands : sequence of VertexCommand
        Velocity equalities this module holds.
    x_dot_ref : ndarray, shape (n, dim), optional
        Reference velocity to track (gait schedule); None: no tracking term.
    settings : ControlSettings
    feet : sequence of int, optional
        Vertices this module treats as feet for the tracking term's support mask (default: its
        own vertex when ``contact``).

    Returns
    -------
    LocalProblem
        ``labels`` name every equality row then every inequality row.
    """
    n, dim = robot.n, robot.dim
    nv = n * dim
    x_hat = np.asarray(x_hat, dtype=float).reshape(n, dim)
    mod = robot.modules[module_id]
    v = mod.vertex
    R = rigidity_matrix(x_hat, robot.edges)
    n_here = len(robot.modules_at_vertex(v))
    # cost rows ------------------------------------------------------------------------------
    D_rows, f_rows = [], []
    for e in robot.module_edge_ids(module_id):
        D_rows.append(np.sqrt(0.5 * settings.w_edge) * R[e])       # half of ||R_e x_dot||^2
        f_rows.append(0.0)
    if x_dot_ref is not None and not contact:
        ref = np.asarray(x_dot_ref, dtype=float).reshape(n, dim)
        w = np.sqrt(settings.w_track / n_here)
        for a in range(dim):
            row = np.zeros(nv)
            row[v * dim + a] = w
            D_rows.append(row)
            f_rows.append(-w * ref[v, a])
    if settings.eps > 0.0:
        w = np.sqrt(settings.eps / robot.n_modules)
        D_rows.extend(w * np.eye(nv))
        f_rows.extend([0.0] * nv)
    D = np.array(D_rows)
    f = np.array(f_rows)
    # equalities -----------------------------------------------------------------------------
    A_rows, b_rows, labels = [], [], []
    if contact:
        for a in range(dim):
            row = np.zeros(nv)
            row[v * dim + a] = 1.0
            A_rows.append(row)
            b_rows.append(0.0)
            labels.append(f'foot {v} axis {a}')
    if mod.passive:
        # one holder per tube: copies built at slightly different x_hat would be inconsistent
        # equalities, and their multipliers (eq. 4.16) would wind up without bound
        tube = robot.tubes[mod.tube]
        A_rows.append(R[list(tube.edge_ids)].sum(axis=0))
        b_rows.append(0.0)
        labels.append(f'tube {mod.tube} length')
    M_com = None
    for cmd in commands:
        val = np.asarray(cmd.value, dtype=float).reshape(dim)
        if cmd.vertex < 0:
            if M_com is None:
                M_com = mass_matrix(robot)
            for a in range(dim):
                A_rows.append(M_com[a])
                b_rows.append(val[a])
                labels.append(f'{cmd.kind} com axis {a}')
        else:
            for a in range(dim):
                row = np.zeros(nv)
                row[cmd.vertex * dim + a] = 1.0
                A_rows.append(row)
                b_rows.append(val[a])
                labels.append(f'{cmd.kind} vertex {cmd.vertex} axis {a}')
    A = np.array(A_rows).reshape(-1, nv)
    b = np.array(b_rows)
    # inequalities near their limit ----------------------------------------------------------
    cs = feasibility_constraints(robot, x_hat)
    J = np.asarray(cs.J.toarray() if hasattr(cs.J, 'toarray') else cs.J)
    keep = held_constraint_rows(robot, module_id, cs.kind, cs.where, contact) & active_rows(
        cs.kind, cs.value, cs.limit, settings)
    G = J[keep]
    # never demand a recovery (h >= 0): x_dot = 0 always satisfies every barrier row, so a barrier
    # alone can never make the local problems infeasible
    h = np.maximum(-settings.gamma * (cs.g[keep] + barrier_buffer(
        cs.kind[keep], cs.value[keep], cs.limit[keep], settings)), 0.0)
    labels += [f'{k} {tuple(int(i) for i in w)}' for k, w, kp in zip(cs.kind, cs.where, keep) if kp]
    return LocalProblem(nv=nv, D=D, f=f, A=A, b=b, G=G if len(G) else None,
                        h=h if len(G) else None, labels=labels)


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
