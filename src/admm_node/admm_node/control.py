"""Distributed motion agreement on node velocities x_dot (dissertation sec. 4.5, eqs. 4.23-4.30).

After estimation every agent holds the same shape estimate ``x_hat``; the control phase agrees on
one global ``x_dot`` (stacked node velocities, row-major ``n*dim``). Each agent holds:

- its share of the cost (the per-agent split sums exactly to the centralised cost):

  * ``'rate'`` (eq. 4.23): ``||R x_dot||^2``; agent holds the rows of the edges it senses, each
    weighted ``1/(number of agents sensing that edge)``;
  * ``'nominal'`` (eq. 4.25): ``||x_dot - x_dot_ref||^2`` with
    ``x_dot_ref = -k R^T (L - L_nom)`` (moves *against* the gradient of ``|L - L_nom|^2``,
    DESIGN.md); agent holds the block of the vertex it sits at, weighted
    ``1/(agents at that vertex)``;

- equalities ``A_i x_dot = b_i`` (4.27, 4.29), only where the agent knows them:

  * feet ``C x_dot = 0`` (4.26): the contact coordinates of its own vertex when it is in contact;
  * a node-velocity command ``[0 .. I .. 0] x_dot = v`` or a centre-of-mass command
    ``M_mass x_dot = v`` (mass matrix, eq. 2.21): only the agent that received it;
  * isoperimetric robots: per tube, ``sum_{k in tube} R_k x_dot = 0`` (tube length invariant),
    held by the modules of that tube;

- active inequalities ``G_i x_dot <= h_i`` (solved by the OSQP local step), for its own edges and
  vertex: collision (eq. 2.12, pairs whose first edge it senses) and angle (eq. 2.14, angles at
  its vertex) rows as velocity dampers ``J x_dot <= -gain g(x)`` (:func:`active_pair_rows`),
  length limits ``R_k x_dot <= gain (L_max - L_k)`` when ``L_k > L_max - margin`` (and the
  mirror image at ``L_min``), ground ``-z_dot_v <= gain z_v`` when a non-foot vertex is within
  ``ground_margin`` of the ground (vertical axis: z in 3D, y in 2D).

The agreed ``x_dot`` is turned into each agent's own command: a LAR vertex commands
``L_dot_k = R_k x_dot`` of the edges it owns (``edges[k][0]``); a roller module takes its entry of
the least-squares solution of ``B_a^T s_dot = R x_dot`` (eq. 3.14).

Notation
--------
x_hat       (n, dim) agreed shape estimate;  x_dot (n*dim,) node velocities
R           (m, n*dim) scaled rigidity matrix at x_hat (eq. 2.3)
L, L_nom    (m,) current and nominal edge lengths
k           gain of eq. 4.25 [1/s]
M_mass      (dim, n*dim) mass matrix (eq. 2.21)
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Optional, Sequence

import numpy as np

from .consensus import AdmmError, AdmmParams, LocalProblem
from .graphs import AgentGraph

__all__ = [
    'CONTROL_PARAMS', 'NodeVelocity', 'ComVelocity', 'HoldCommand', 'ControlSpec',
    'control_spec', 'x_dot_reference', 'agent_feet', 'agent_control_problem',
    'control_problems', 'active_pair_rows', 'actuator_rates', 'module_rates', 'module_rate', 'rigidity_rows',
]

#: Hyperparameters tuned on the fig. 4.5 truss and the octahedron module graph.
CONTROL_PARAMS = AdmmParams(alpha_p=0.25, alpha_r=10.0, iterations=300)


# ---------------------------------------------------------------------------------------------
# commands (each known to one agent only, sec. 4.5)

@dataclass(frozen=True)
class NodeVelocity:
    """Vertex ``vertex`` moves with ``velocity`` (shape (dim,)) [m/s]."""

    vertex: int
    velocity: tuple


@dataclass(frozen=True)
class ComVelocity:
    """The centre of mass moves with ``velocity`` (shape (dim,)) [m/s] (eqs. 2.21-2.22)."""

    velocity: tuple


@dataclass(frozen=True)
class HoldCommand:
    """Every node stands still (``x_dot = 0``)."""


# ---------------------------------------------------------------------------------------------
# what every agent knows from the robot description

@dataclass(frozen=True)
class ControlSpec:
    """Structure shared by all agents (from the robot file) and the control settings.

    Attributes
    ----------
    n, dim : int
    edges : ndarray of int, shape (m, 2)
    mass : ndarray, shape (n,)
    tubes : tuple of tuple of int
        Edge ids of each tube (empty for a LAR).
    L_nom : ndarray, shape (m,)
        Nominal edge lengths of eq. 4.24/4.25 [m].
    cost : str
        ``'rate'`` (eq. 4.23) or ``'nominal'`` (eq. 4.25).
    k : float
        Gain of eq. 4.25 [1/s].
    length_min, length_max : float
        Edge length limits [m]; ``inequality_margin`` [m] and ``inequality_gain`` [1/s] make
        them active (see module docstring). ``inequalities=False`` disables all inequalities.
    ground_margin : float
        Height [m] below which a non-foot vertex gets the ground inequality.
    collision_distance : float
        ``d_min`` of eq. 2.12 [m] (0 disables); a pair of non-adjacent edges closer than
        ``d_min + inequality_margin`` gets ``J_d x_dot >= -gain (d - d_min)``.
    feet : str
        ``'minimal'``: the minimal contact rows of sec. 2.4.3 (dissertation); ``'pinned'``: every
        coordinate of every foot (feet that do not slide, as truss_sim's default support mode).
    angle_min_deg : float
        ``theta_min`` of eq. 2.14 [deg] (0 disables); an angle below
        ``theta_min + angle_margin_deg`` gets ``J_cos x_dot <= -gain (cos theta - cos theta_min)``.
    """

    n: int
    dim: int
    edges: np.ndarray
    mass: np.ndarray
    tubes: tuple = ()
    L_nom: Optional[np.ndarray] = None
    cost: str = 'rate'
    k: float = 1.0
    length_min: float = 0.0
    length_max: float = np.inf
    inequality_margin: float = 0.05
    inequality_gain: float = 1.0
    ground_margin: float = 0.02
    inequalities: bool = True
    collision_distance: float = 0.0
    angle_min_deg: float = 0.0
    angle_margin_deg: float = 5.0
    feet: str = 'minimal'

    def __post_init__(self) -> None:
        if self.cost not in ('rate', 'nominal'):
            raise AdmmError(f"cost must be 'rate' (eq. 4.23) or 'nominal' (eq. 4.25), "
                            f'got {self.cost!r}')
        if self.cost == 'nominal' and self.L_nom is None:
            raise AdmmError("cost 'nominal' (eq. 4.25) needs L_nom")
        if self.feet not in ('minimal', 'pinned'):
            raise AdmmError(f"feet must be 'minimal' or 'pinned', got {self.feet!r}")
        if not (np.isfinite(self.k) and self.k >= 0):
            raise AdmmError(f'k must be finite and >= 0, got {self.k}')

    @property
    def nv(self) -> int:
        return self.n * self.dim


def control_spec(robot, cost: str = 'rate', k: float = 1.0, L_nom: Optional[np.ndarray] = None,
                 inequalities: bool = True, **kwargs) -> ControlSpec:
    """:class:`ControlSpec` of a robot; ``L_nom`` defaults to the lengths of ``robot.x0``."""
    from truss_kinematics.rigidity import edge_lengths
    if L_nom is None:
        L_nom = edge_lengths(robot.x0, robot.edges)
    kwargs.setdefault('length_min', float(robot.limits.length_min))
    kwargs.setdefault('length_max', float(robot.limits.length_max))
    kwargs.setdefault('collision_distance', float(robot.limits.collision_distance))
    kwargs.setdefault('angle_min_deg', float(robot.limits.angle_min_deg))
    return ControlSpec(
        n=robot.n, dim=robot.dim, edges=np.asarray(robot.edges, dtype=int),
        mass=np.asarray(robot.mass, dtype=float),
        tubes=tuple(tuple(t.edge_ids) for t in robot.tubes),
        L_nom=np.asarray(L_nom, dtype=float), cost=cost, k=float(k),
        inequalities=inequalities, **kwargs)


def rigidity_rows(x_hat: np.ndarray, edges: np.ndarray, edge_ids: Sequence[int],
                  n: int, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``R_k`` of the scaled rigidity matrix (eq. 2.3) for ``edge_ids`` and their lengths.

    Returns
    -------
    R_rows : ndarray, shape (len(edge_ids), n*dim)
    L : ndarray, shape (len(edge_ids),)
    """
    x = np.asarray(x_hat, dtype=float).reshape(n, dim)
    ids = np.asarray(edge_ids, dtype=int)
    e = edges[ids]
    d = x[e[:, 0]] - x[e[:, 1]]
    L = np.linalg.norm(d, axis=1)
    u = d / np.maximum(L, 1e-12)[:, None]
    out = np.zeros((len(ids), n, dim))
    rows = np.arange(len(ids))
    out[rows, e[:, 0]] = u
    out[rows, e[:, 1]] -= u
    return out.reshape(len(ids), n * dim), L


def x_dot_reference(spec: ControlSpec, x_hat: np.ndarray) -> np.ndarray:
    """``x_dot_ref = -k R^T (L - L_nom)`` (eq. 4.25 with the sign of DESIGN.md), shape (n*dim,)."""
    R, L = rigidity_rows(x_hat, spec.edges, range(len(spec.edges)), spec.n, spec.dim)
    return -spec.k * R.T @ (L - spec.L_nom)


def active_pair_rows(spec: ControlSpec, x_hat: np.ndarray):
    """Active collision (eq. 2.12) and angle (eq. 2.14) rows at ``x_hat`` as velocity dampers.

    Returns a list of ``(kind, where, J_row (n*dim,), h)`` with ``J_row x_dot <= h``:
    ``g(x) <= 0`` of :func:`truss_kinematics.constraints.constraints` gives
    ``dg/dt = J x_dot <= -gain g``. Collision rows: ``where = (k1, k2)`` edge pair; angle rows:
    ``where = (i, j, k)`` with ``i`` the shared vertex.
    """
    from types import SimpleNamespace

    from truss_kinematics.constraints import constraints
    from truss_kinematics.model import Limits
    include = []
    if spec.collision_distance > 0:
        include.append('collision')
    if spec.angle_min_deg > 0:
        include.append('angle')
    if not include:
        return []
    x = np.asarray(x_hat, dtype=float).reshape(spec.n, spec.dim)
    lim = Limits(length_min=0.0, length_max=np.inf,
                 collision_distance=max(spec.collision_distance, 1e-9),
                 angle_min_deg=max(spec.angle_min_deg, 1e-9), rigidity_index_min=0.0)
    cs = constraints(SimpleNamespace(edges=spec.edges, limits=lim), x, rigidity=False,
                     ground=False, include=tuple(include))
    out = []
    g_gain = spec.inequality_gain
    for r in range(len(cs)):
        kind = str(cs.kind[r])
        if kind == 'collision':
            active = cs.value[r] < spec.collision_distance + spec.inequality_margin
        else:
            active = cs.value[r] < spec.angle_min_deg + spec.angle_margin_deg
        if active:
            out.append((kind, tuple(cs.where[r]), cs.J[r].copy(), -g_gain * float(cs.g[r])))
    return out


def agent_feet(support: Sequence[int], x_hat: np.ndarray, dim: int, vertex: int,
               contact: bool, pinned: bool = False) -> list[tuple[int, int]]:
    """The foot coordinates (vertex, axis) of ``C`` (sec. 2.4.3) an agent at ``vertex`` holds:
    those of its own vertex, if it is in contact (``pinned``: all its coordinates)."""
    if not contact or vertex not in set(int(v) for v in support):
        return []
    from truss_kinematics.rigidity import contact_coordinates
    coords = contact_coordinates(list(support), dim, minimal=not pinned,
                                 x=np.asarray(x_hat, dtype=float).reshape(-1, dim))
    return [(v, j) for v, j in coords if v == vertex]


def _command_rows(cmd, spec: ControlSpec) -> tuple[np.ndarray, np.ndarray, list]:
    n, dim = spec.n, spec.dim
    if isinstance(cmd, NodeVelocity):
        v = np.asarray(cmd.velocity, dtype=float).reshape(-1)
        if v.shape != (dim,) or not np.all(np.isfinite(v)):
            raise AdmmError(f'node velocity command needs {dim} finite values, got {cmd.velocity}')
        if not 0 <= cmd.vertex < n:
            raise AdmmError(f'node velocity command for vertex {cmd.vertex}, robot has {n}')
        A = np.zeros((dim, n * dim))
        A[:, cmd.vertex * dim:(cmd.vertex + 1) * dim] = np.eye(dim)
        return A, v, [f'node_velocity[{cmd.vertex}].{j}' for j in range(dim)]
    if isinstance(cmd, ComVelocity):
        v = np.asarray(cmd.velocity, dtype=float).reshape(-1)
        if v.shape != (dim,) or not np.all(np.isfinite(v)):
            raise AdmmError(f'COM velocity command needs {dim} finite values, got {cmd.velocity}')
        w = spec.mass / spec.mass.sum()
        return np.kron(w[None, :], np.eye(dim)), v, [f'com_velocity.{j}' for j in range(dim)]
    if isinstance(cmd, HoldCommand):
        return np.eye(n * dim), np.zeros(n * dim), ['hold'] * (n * dim)
    raise AdmmError(f'unknown command {cmd!r}')


def agent_control_problem(spec: ControlSpec, graph: AgentGraph, agent: int, x_hat: np.ndarray, *,
                          support: Sequence[int] = (), contact: bool = False,
                          commands: Iterable = (),
                          x_dot_ref: Optional[np.ndarray] = None) -> LocalProblem:
    """The control problem (4.28)-(4.29) one agent holds; works for vertex and module agents.

    Parameters
    ----------
    spec : ControlSpec
        Shared structure and settings.
    graph : AgentGraph
        Gives the agent's vertex, the edges it senses, its tube and the holder counts.
    agent : int
        Agent index in ``graph``.
    x_hat : ndarray, shape (n, dim) or (n*dim,)
        The agreed shape estimate (this agent's copy after the estimation phase).
    support : sequence of int
        Foot vertices in role order (a, b, c) (normally the robot file's ``support``).
    contact : bool
        This agent's contact flag; it holds its vertex's foot rows only when true.
    commands : iterable of NodeVelocity / ComVelocity / HoldCommand
        Commands *this agent* received (no other agent needs to know them).
    x_dot_ref : ndarray, shape (n*dim,), optional
        Precomputed :func:`x_dot_reference` (cost ``'nominal'``), to share it between agents.

    Returns
    -------
    LocalProblem
        With ``labels`` naming each equality and inequality row.
    """
    n, dim, nv = spec.n, spec.dim, spec.nv
    x = np.asarray(x_hat, dtype=float).reshape(n, dim)
    if not np.all(np.isfinite(x)):
        raise AdmmError('shape estimate contains NaN or inf')
    v = graph.vertex_of[agent]
    my_edges = np.asarray(graph.edges_of[agent], dtype=int)
    # cost
    if spec.cost == 'rate':                                                        # (4.23)
        w = 1.0 / graph.edge_holders()[my_edges]
        R_rows, _ = rigidity_rows(x, spec.edges, my_edges, n, dim)
        D = np.sqrt(w)[:, None] * R_rows
        f = np.zeros(len(my_edges))
    else:                                                                          # (4.25)
        ref = x_dot_reference(spec, x) if x_dot_ref is None else np.asarray(x_dot_ref)
        wv = 1.0 / graph.vertex_holders()[v]
        D = np.zeros((dim, nv))
        D[:, v * dim:(v + 1) * dim] = np.sqrt(wv) * np.eye(dim)
        f = -np.sqrt(wv) * ref[v * dim:(v + 1) * dim]
    # equalities
    A_rows, b_rows, labels = [], [], []
    for (fv, axis) in agent_feet(support, x, dim, v, contact,
                                 pinned=spec.feet == 'pinned'):                    # (4.26)
        row = np.zeros(nv)
        row[fv * dim + axis] = 1.0
        A_rows.append(row[None, :])
        b_rows.append(np.zeros(1))
        labels.append(f'foot[{fv}].{axis}')
    for cmd in commands:                                                           # (4.27)
        A, b, lab = _command_rows(cmd, spec)
        A_rows.append(A)
        b_rows.append(b)
        labels += lab
    tube = graph.tube_of[agent] if graph.tube_of else -1
    if tube >= 0 and spec.tubes:                                                   # tube length
        R_t, _ = rigidity_rows(x, spec.edges, spec.tubes[tube], n, dim)
        A_rows.append(R_t.sum(axis=0)[None, :])
        b_rows.append(np.zeros(1))
        labels.append(f'tube_length[{tube}]')
    A = np.vstack(A_rows) if A_rows else np.zeros((0, nv))
    b = np.concatenate(b_rows) if b_rows else np.zeros(0)
    # active inequalities on the agent's own edges and vertex
    G_rows, h_rows, g_labels = [], [], []
    if spec.inequalities:
        R_rows, L = rigidity_rows(x, spec.edges, my_edges, n, dim)
        g, mg = spec.inequality_gain, spec.inequality_margin
        for r, e in enumerate(my_edges):
            if L[r] > spec.length_max - mg:
                G_rows.append(R_rows[r])
                h_rows.append(g * (spec.length_max - L[r]))
                g_labels.append(f'length_max[{e}]')
            if L[r] < spec.length_min + mg:
                G_rows.append(-R_rows[r])
                h_rows.append(g * (L[r] - spec.length_min))
                g_labels.append(f'length_min[{e}]')
        up = dim - 1                                       # vertical axis (z in 3D, y in 2D)
        if v not in set(int(s) for s in support) and x[v, up] < spec.ground_margin:
            row = np.zeros(nv)
            row[v * dim + up] = -1.0
            G_rows.append(row)
            h_rows.append(g * x[v, up])
            g_labels.append(f'ground[{v}]')
        mine = set(int(e) for e in my_edges)
        for kind, where, row, hv in active_pair_rows(spec, x):
            # collision: held by the agents sensing the first edge of the pair;
            # angle: held by the agents at the shared vertex
            held = (where[0] in mine) if kind == 'collision' else (where[0] == v)
            if held:
                G_rows.append(row)
                h_rows.append(hv)
                g_labels.append(f'{kind}{list(where)}')
    # a degenerate estimate (coincident vertices, crossing segments) gives non-finite or zero
    # constraint gradients: such rows carry no direction to respect and are dropped
    keep = [r for r, (row, hv) in enumerate(zip(G_rows, h_rows))
            if np.all(np.isfinite(row)) and np.isfinite(hv) and np.any(row != 0.0)]
    G = np.vstack([G_rows[r] for r in keep]) if keep else np.zeros((0, nv))
    h = np.array([h_rows[r] for r in keep]) if keep else np.zeros(0)
    return LocalProblem(nv, D, f, A, b, G, h, labels=labels + [g_labels[r] for r in keep])


def control_problems(spec: ControlSpec, graph: AgentGraph, x_hat: np.ndarray,
                     support: Sequence[int], contacts: Optional[Sequence[bool]] = None,
                     commands: Optional[dict] = None) -> list[LocalProblem]:
    """Every agent's control problem (harness use). ``contacts[a]`` defaults to "agent's vertex
    is in ``support``"; ``commands`` maps agent index -> list of commands it received."""
    commands = commands or {}
    sup = set(int(s) for s in support)
    if contacts is None:
        contacts = [graph.vertex_of[a] in sup for a in range(graph.N)]
    ref = x_dot_reference(spec, x_hat) if spec.cost == 'nominal' else None
    return [agent_control_problem(spec, graph, a, x_hat, support=support, contact=contacts[a],
                                  commands=commands.get(a, ()), x_dot_ref=ref)
            for a in range(graph.N)]


# ---------------------------------------------------------------------------------------------
# from the agreed x_dot to each agent's own actuator

def actuator_rates(x_hat: np.ndarray, edges: np.ndarray, x_dot: np.ndarray,
                   edge_ids: Sequence[int]) -> np.ndarray:
    """LAR: ``L_dot_k = R_k(x_hat) x_dot`` (eq. 4.2) for the edges an agent owns; shape (k,).

    ``x_hat`` has shape (n, dim); ``x_dot`` shape (n*dim,).
    """
    x = np.asarray(x_hat, dtype=float)
    if x.ndim != 2:
        raise AdmmError(f'x_hat must have shape (n, dim), got {x.shape}')
    R_rows, _ = rigidity_rows(x, np.asarray(edges, dtype=int), edge_ids, x.shape[0], x.shape[1])
    return R_rows @ np.asarray(x_dot, dtype=float).reshape(-1)


def module_rates(robot, x_hat: np.ndarray, x_dot: np.ndarray) -> np.ndarray:
    """Isoperimetric robot: ``s_dot`` of every module (passive modules 0), the least-squares
    solution of ``B_a^T s_dot = R x_dot`` (eq. 3.14 / DESIGN.md); shape (n_modules,)."""
    from truss_kinematics.isoperimetric import module_rates as _active_rates
    out = np.zeros(robot.n_modules)
    out[list(robot.active_modules)] = _active_rates(
        robot, np.asarray(x_hat, dtype=float).reshape(robot.n, robot.dim), x_dot)
    return out


def module_rate(robot, x_hat: np.ndarray, x_dot: np.ndarray, module_id: int) -> float:
    """This module's own ``s_dot`` [m/s] (0 for a passive module)."""
    if robot.modules[module_id].passive:
        return 0.0
    return float(module_rates(robot, x_hat, x_dot)[module_id])
