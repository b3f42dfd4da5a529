"""Distributed motion agreement on node velocities x_dot (dissertation sec. 4.5, eqs. 4.23-4.30).

One implementation for both agent kinds (vertex agents of a linear-actuator truss, roller-module
agents of an isoperimetric robot; :mod:`admm_node.graphs`). After estimation every agent holds a
shape estimate ``x_hat`` (each its own copy, so copies differ slightly); the control phase agrees
on one global ``x_dot`` (stacked node velocities, row-major ``n*dim``). Summed over the agents the
local problems give the centralised problem (4.28)-(4.30)::

    min   w_edge ||R x_dot||^2                                    ('rate', eq. 4.23)
          + w_track ||x_dot - x_dot_ref||^2_S                       (tracking; 'nominal': eq. 4.25)
          + eps ||x_dot||^2                                         (strict convexity)
    s.t.  C x_dot = 0                          feet (4.26)
          A_cmd x_dot = b_cmd                  node / centre-of-mass / hold commands (4.27, 4.29)
          T_t x_dot = 0                        isoperimetric: tube lengths (docs/errata.md)
          J_g x_dot <= max(-gamma (g + b), 0)  feasibility rows near their limit (barrier)
    + w_restore sum_(g + b > 0) ((J_g x_dot - r_g) / ||J_g||)^2,
      r_g = max(-gamma (g + b), -v_restore ||J_g||)
                                               restoring term inside the buffer band

Ownership rule (every row that depends on the shape is held by exactly ONE agent)
-------------------------------------------------------------------------------
Copies of one row built by several agents from slightly different estimates are contradicting
equalities (their multipliers, eq. 4.16, wind up without bound: roller_node measured a 0.07 m/s
drift) or slightly different inequalities, so each shared row has one holder:

* **edge rows** (length limits of edge ``e``, eq. 2.11; collision pairs ``(e, e')``, eq. 2.12,
  by their first edge): the lowest-id agent that senses ``e``. Vertex agents: ``min(i, j)`` of
  edge ``(i, j)``; module agents: the module at the edge's first stop (stop k of tube edge k; the
  passive module for the closing edge);
* **vertex rows** (feet, eq. 4.26; angles at the vertex, eq. 2.14; ground): the lowest-id agent
  sitting at the vertex (feet and ground use *its* contact flag);
* **tube row** ``T_t``: the lowest-id module of tube ``t`` = stop 0 = the passive module;
* **global rows** (worst-case rigidity index, eq. 2.17, one row per eigenvalue near the limit,
  :func:`rigidity_index_rows`): agent 0;
* **command rows**: only the agent that received the command (sec. 4.5).

Replicated barrier rows (``replicate_barriers``, off by default). The barrier rows are
inequalities built from the shape estimate, and the estimation phase ends with every agent
holding the *same* estimate (finite-time exact averaging: copies equal to rounding). So every
agent could hold every barrier row without contradiction (ground rows excepted: whether a vertex
is a foot, without a ground row, is its own agents' contact flag). Each ADMM copy then meets
every row, and the agreed ``x_dot`` -- the mean of the copies -- meets them too, because a set
of linear inequalities is convex; with owner-only rows the mean crosses a row by ADMM's
optimality gap, which inside a buffer band (bound 0) gives a zero common scale. It stays off:
with it, agent processes stalled for 1-3 s in 3 of 16 runs of the killed-agent test (0 of 20
without), and on K5 in greedy mode the collective moved through the collision band instead of
stopping. (The support-polygon rows always stay with one agent: replicated next to a
centre-of-mass command held by every agent they make every local problem infeasible at the
edge.)

Cost rows are split, not owned (any split sums to the same centralised cost): edge ``e``'s
``||R_e x_dot||^2`` with weight ``w_edge / (agents sensing e)``, vertex ``v``'s tracking term with
``w_track / (agents at v)``, ``eps`` with ``1/N``. The tracking term is left out at a pinned foot
in contact (its velocity is fixed by the foot rows anyway).

Barrier rows (active inequalities, solved by the OSQP local step of :mod:`admm_node.consensus`)
-----------------------------------------------------------------------------------------------
Every feasibility constraint ``g(x) <= 0`` of :func:`truss_kinematics.constraints.constraints`
(lengths ``L^2`` form, segment distance, angle cosine, rigidity index, and the ground ``-z``)
whose physical distance to its limit at ``x_hat`` is below ``margin_<kind>`` becomes the
linearised control-barrier row ``J_g x_dot <= max(-gamma (g + b), 0)``: the level ``b`` inside
the limit (``buffer_<kind>`` in physical units, converted to ``g``'s units) is approached no faster
than exponentially with rate ``gamma`` and not crossed to first order; the bound is never negative,
so ``x_dot = 0`` satisfies every row and the rows can never make a local problem infeasible. With
``gamma * T <= 1`` (``T`` the control period) one period of the agreed ``x_dot`` moves ``g`` at most
to the buffered level, to first order; the buffers cover the estimation error and the second
order. Rows with a non-finite or zero gradient (degenerate estimates) are dropped.

Inside the buffer band (``g + b > 0``) the hard bound is 0 ("do not approach") and the row's owner
adds the **restoring term** ``w_restore ((J_g x_dot + gamma (g + b)) / ||J_g||)^2`` to its cost: a
soft pull towards the control-barrier rate ``J_g x_dot = -gamma (g + b)`` that leads back out of
the band, in m/s along the constraint gradient (so ``w_restore`` compares with ``w_track``). Its
target speed along the gradient is capped at ``restore_speed`` (``v_restore``, m/s): a row whose
gradient is small in its own units asks for ``gamma (g + b) / ||J_g||`` m/s, and the rigidity
index of the 36-module robot (about 1e-4 per metre) asked for 136 m/s, a control copy its
neighbours refuse as absurd; a restoring motion faster than the hardware means nothing. It
is a cost, not a row, so ``x_dot = 0`` stays feasible and no local problem can become
infeasible (a hold command, feet and several rows pushing different ways). Without it, a band
with a zero bound is a ratchet under estimation noise: a cycle whose estimate errs outwards lets
the shape approach, a cycle that errs inwards only stops it, and the true shape creeps across the
limit (a K5 in greedy mode crossed its collision limit by 1.4 mm that way, its estimate of the
distance scattering by about 4 mm from cycle to cycle). With the restoring term the errors
average out: the shape is pulled back to the buffered level from both sides.

The agreed ``x_dot`` is turned into each agent's own command: a LAR vertex commands
``L_dot_k = R_k x_dot`` of the edges it owns (``edges[k][0]``); a roller module takes its entry of
the least-squares solution of ``B_a^T s_dot = R x_dot`` (eq. 3.14).

Notation
--------
x_hat       (n, dim) shape estimate;  x_dot (n*dim,) node velocities
R           (m, n*dim) scaled rigidity matrix at x_hat (eq. 2.3)
L, L_nom    (m,) current and nominal edge lengths
k           gain of eq. 4.25 [1/s]
M_mass      (dim, n*dim) mass matrix (eq. 2.21)
T_t         (n*dim,) tube-length row ``sum_{e in tube t} R_e``
g, J_g      feasibility constraints and their Jacobian (truss_kinematics.constraints, sec. 2.5)
gamma, b    barrier rate [1/s] and buffer (in the units of g)
w_restore   weight of the restoring term inside the buffer band
rho_k, v_k  rigidity-index eigenvalues ``lambda_k(R_u^T R_u) / S`` and unit eigenvectors
q_u         Rayleigh quotient ``u^T R_u^T R_u u / S`` of a mixed direction
            ``u = (v_k +- v_l) / sqrt(2)`` of a nearly double pair (eq. RQ)
"""
from __future__ import annotations

import functools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import NamedTuple, Optional

import numpy as np

from .consensus import AdmmError, AdmmParams, LocalProblem
from .graphs import AgentGraph

__all__ = [
    'CONTROL_PARAMS', 'NodeVelocity', 'ComVelocity', 'HoldCommand', 'ControlSpec',
    'control_spec', 'x_dot_reference', 'agent_feet', 'agent_control_problem', 'BarrierRow',
    'control_problems', 'barrier_rows', 'row_owners', 'actuator_rates', 'module_rates',
    'module_rate', 'rigidity_rows', 'rigidity_index_rows', 'BARRIER_KINDS',
]

#: Hyperparameters tuned on the fig. 4.5 truss and the octahedron module graph.
CONTROL_PARAMS = AdmmParams(alpha_p=0.25, alpha_r=10.0, iterations=300)

#: Feasibility kinds that become barrier rows (truss_kinematics.constraints.KINDS without 'move').
BARRIER_KINDS = ('length_min', 'length_max', 'collision', 'angle', 'rigidity', 'ground')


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
        ``'rate'`` (eq. 4.23, plus tracking when a reference is passed) or ``'nominal'``
        (eq. 4.25: tracking of ``x_dot_ref = -k R^T (L - L_nom)``).
    k : float
        Gain of eq. 4.25 [1/s].
    w_edge, w_track, eps : float
        Weights of ``||R x_dot||^2`` ('rate' only), of the tracking term and of ``||x_dot||^2``.
    length_min, length_max, collision_distance, angle_min_deg, rigidity_index_min : float
        Limits of eqs. 2.11, 2.12, 2.14, 2.17 [m, m, deg, 1]; 0 (inf for length_max) disables
        collision / angle / rigidity.
    inequalities : bool
        False disables every barrier row.
    ground : bool
        Ground rows ``z_v >= 0`` on the vertical axis (z in 3D, y in 2D) for non-foot vertices.
    feet : str
        ``'minimal'``: the minimal contact rows of sec. 2.4.3 (dissertation); ``'pinned'``: every
        coordinate of every foot (feet that do not slide, as truss_sim's default support mode).
    gamma : float
        Barrier rate [1/s].
    margin_length, margin_collision, margin_angle, margin_rigidity, margin_ground : float
        A row is active when its value is within this distance of its limit [m, m, deg, 1, m].
    buffer_length, buffer_collision, buffer_angle, buffer_rigidity, buffer_ground : float
        The barrier aims this far inside the limit (same units).
    w_restore : float
        Weight of the restoring term inside the buffer band (module docstring); 0 disables it.
    restore_speed : float
        Largest speed [m/s] along a row's gradient the restoring term aims at (module
        docstring); default 0.05, half the roller modules' ``max_speed``.
    replicate_barriers : bool
        Every agent holds every barrier row (module docstring, "Replicated barrier rows";
        experimental); False: only the row's owner.
    """

    n: int
    dim: int
    edges: np.ndarray
    mass: np.ndarray
    tubes: tuple = ()
    L_nom: Optional[np.ndarray] = None
    cost: str = 'rate'
    k: float = 1.0
    w_edge: float = 1.0
    w_track: float = 1.0
    eps: float = 0.0
    length_min: float = 0.0
    length_max: float = np.inf
    collision_distance: float = 0.0
    angle_min_deg: float = 0.0
    rigidity_index_min: float = 0.0
    inequalities: bool = True
    ground: bool = True
    feet: str = 'minimal'
    gamma: float = 1.0
    margin_length: float = 0.05
    margin_collision: float = 0.05
    margin_angle: float = 5.0
    margin_rigidity: float = 0.005
    margin_ground: float = 0.02
    buffer_length: float = 0.0
    buffer_collision: float = 0.0
    buffer_angle: float = 0.0
    buffer_rigidity: float = 0.0
    buffer_ground: float = 0.0
    w_restore: float = 10.0
    restore_speed: float = 0.05
    replicate_barriers: bool = False

    def __post_init__(self) -> None:
        if self.cost not in ('rate', 'nominal'):
            raise AdmmError(f"cost must be 'rate' (eq. 4.23) or 'nominal' (eq. 4.25), "
                            f'got {self.cost!r}')
        if self.cost == 'nominal' and self.L_nom is None:
            raise AdmmError("cost 'nominal' (eq. 4.25) needs L_nom")
        if self.feet not in ('minimal', 'pinned'):
            raise AdmmError(f"feet must be 'minimal' or 'pinned', got {self.feet!r}")
        for name in ('k', 'w_edge', 'w_track', 'eps', 'gamma', 'w_restore'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise AdmmError(f'{name} must be finite and >= 0, got {v}')
        if not (np.isfinite(self.restore_speed) and self.restore_speed > 0):
            raise AdmmError(f'restore_speed must be finite and > 0 m/s, got {self.restore_speed}')
        for kind in ('length', 'collision', 'angle', 'rigidity', 'ground'):
            for what in ('margin', 'buffer'):
                v = getattr(self, f'{what}_{kind}')
                if not (np.isfinite(v) and v >= 0):
                    raise AdmmError(f'{what}_{kind} must be finite and >= 0, got {v}')

    @property
    def nv(self) -> int:
        return self.n * self.dim


def control_spec(robot, cost: str = 'rate', k: float = 1.0, L_nom: Optional[np.ndarray] = None,
                 inequalities: bool = True, **kwargs) -> ControlSpec:
    """:class:`ControlSpec` of a robot; ``L_nom`` defaults to the lengths of ``robot.x0``.

    Limits default to the robot file's; ``ground`` defaults to ``robot.has_ground``: True for 3D
    robots and 2D ``plane: vertical`` ones (fig. 4.5), False for 2D ``plane: floor`` ones (sec.
    3.5.1). Other keyword arguments are :class:`ControlSpec` fields.
    """
    from truss_kinematics.rigidity import edge_lengths
    if L_nom is None:
        L_nom = edge_lengths(robot.x0, robot.edges)
    lim = robot.limits
    kwargs.setdefault('length_min', float(lim.length_min))
    kwargs.setdefault('length_max', float(lim.length_max))
    kwargs.setdefault('collision_distance', float(lim.collision_distance))
    kwargs.setdefault('angle_min_deg', float(lim.angle_min_deg))
    kwargs.setdefault('rigidity_index_min', float(lim.rigidity_index_min))
    kwargs.setdefault('ground', bool(robot.has_ground))
    return ControlSpec(
        n=robot.n, dim=robot.dim, edges=np.asarray(robot.edges, dtype=int),
        mass=np.asarray(robot.mass, dtype=float),
        tubes=tuple(tuple(int(e) for e in t.edge_ids) for t in robot.tubes),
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
    """``x_dot_ref = -k R^T (L - L_nom)`` (eq. 4.25, sign of docs/errata.md), shape (n*dim,)."""
    R, L = rigidity_rows(x_hat, spec.edges, range(len(spec.edges)), spec.n, spec.dim)
    return -spec.k * R.T @ (L - spec.L_nom)


#: Two rigidity-index eigenvalues closer than this (index units) are treated as a nearly double
#: pair (:func:`rigidity_index_rows`): a few times what the agents' centimetre-level estimate
#: error moves an eigenvalue of the 36-module robot near its limit (gradients about 0.1 per m).
CLUSTER_GAP = 0.003


def rigidity_index_rows(x_hat: np.ndarray, edges: np.ndarray, rho_min: float,
                        margin: float) -> list[tuple[int, float, np.ndarray]]:
    """Eigenvalue rows of the worst-case rigidity index (eq. 2.17) within ``margin`` of ``rho_min``.

    ``rho = lambda_{t+1}(R_u^T R_u) / S`` (``t = d(d+1)/2`` trivial motions, ``S = sum L^2``) is
    the smallest of ``rho_k = lambda_k / S`` for ``k > t``. Near a repeated eigenvalue (symmetric
    shapes; the octahedron's tipping shapes come close) the gradient of the smallest one alone is
    not enough: a linearised row on it lets the next eigenvalue of the cluster drop below the
    limit. So every ``rho_k`` with ``rho_k - rho_min < margin`` gets its own row; ``rho >= rho_min``
    iff all of them hold. Gradient of a simple eigenvalue with unit eigenvector ``v``:
    ``d lambda/d p_i = sum_{k=(i,j)} 2 (R_u v)_k (v_i - v_j)``, ``dS/dp_i = sum 2 (p_i - p_j)``,
    ``d rho_k = (d lambda_k S - lambda_k dS) / S^2`` (as truss_kinematics.rigidity).

    Two eigenvalues of the window closer than ``CLUSTER_GAP`` are nearly one double eigenvalue,
    and their eigenvectors at the agents' estimate are only known up to a rotation in their
    plane (a few centimetres of estimate error move them there): a row per eigenvector then
    guards two directions of the plane while the true shape loses stiffness in a third. The
    36-module robot's second eigenvalue, 0.002-0.005 above the limit and inside the buffer band
    where its row allowed no decrease, fell at 0.011-0.015 per second, met the smallest and went
    0.002 through the limit. So such a pair ``(k, l)`` also gets the rows of the Rayleigh
    quotients ``q_u = u^T R_u^T R_u u / S`` of ``u = (v_k +- v_l) / sqrt(2)`` (eq. RQ), whose
    value is ``(rho_k + rho_l) / 2``, with the gradient of the same form for the fixed ``u``.
    ``q_u >= rho_min`` follows from ``rho >= rho_min``, so the rows never exclude a feasible
    shape; the four rows of the plane bound the smallest eigenvalue of its 2x2 derivative.

    Returns
    -------
    list of (k, rho_k, grad_k)
        ``k`` the 0-based eigenvalue index (``t`` is the worst-case index), or ``'k+l'`` /
        ``'k-l'`` for a pair's mixed directions; ``grad_k`` of shape (n*dim,) =
        ``d rho_k / d x``.
    """
    from truss_kinematics.rigidity import unscaled_rigidity_matrix
    x = np.asarray(x_hat, dtype=float)
    n, dim = x.shape
    edges = np.asarray(edges, dtype=int)
    t = dim * (dim + 1) // 2
    Ru = unscaled_rigidity_matrix(x, edges)
    lam, V = np.linalg.eigh(Ru.T @ Ru)
    d = x[edges[:, 0]] - x[edges[:, 1]]
    S = float(np.sum(d * d))
    if lam.size <= t or not S > 0:
        return []
    dS = np.zeros((n, dim))
    np.add.at(dS, edges[:, 0], 2.0 * d)
    np.add.at(dS, edges[:, 1], -2.0 * d)
    def row(u: np.ndarray, q: float) -> np.ndarray:
        """d(u^T R_u^T R_u u / S)/dx for the fixed unit vector u (quotient value q * S)."""
        v = u.reshape(n, dim)
        dv = v[edges[:, 0]] - v[edges[:, 1]]
        w = np.sum(d * dv, axis=1)                        # (R_u u)_e
        g_edge = 2.0 * w[:, None] * dv
        dlam = np.zeros((n, dim))
        np.add.at(dlam, edges[:, 0], g_edge)
        np.add.at(dlam, edges[:, 1], -g_edge)
        return ((dlam * S - q * S * dS) / (S * S)).reshape(-1)

    out = []
    window = []
    for k in range(t, lam.size):
        rho_k = float(lam[k]) / S
        if rho_k - rho_min >= margin:
            break                                         # ascending: the rest are further
        window.append(k)
        out.append((k, rho_k, row(V[:, k], rho_k)))
    for k, m in zip(window, window[1:]):                  # eq. RQ: a nearly double pair
        if (lam[m] - lam[k]) / S < CLUSTER_GAP:
            q = 0.5 * float(lam[k] + lam[m]) / S
            for sign, tag in ((1.0, '+'), (-1.0, '-')):
                u = (V[:, k] + sign * V[:, m]) / np.sqrt(2.0)
                out.append((f'{k}{tag}{m}', q, row(u, q)))
    return out


# ---------------------------------------------------------------------------------------------
# who holds which shared row

@dataclass(frozen=True)
class RowOwners:
    """The single holder of every shared row (module docstring, "Ownership rule").

    Attributes
    ----------
    edge : ndarray of int, shape (m,)
        Agent holding edge e's rows (-1: no agent senses e).
    vertex : ndarray of int, shape (n,)
        Agent holding vertex v's rows (-1: no agent at v).
    tube : ndarray of int, shape (n_tubes,)
        Agent holding tube t's length row.
    global_ : int
        Agent holding the global rows (rigidity index).
    """

    edge: np.ndarray
    vertex: np.ndarray
    tube: np.ndarray
    global_: int = 0


@functools.lru_cache(maxsize=32)
def _owners_cached(key, edges_of, vertex_of, tube_of, m, n):
    edge = np.full(m, -1, dtype=int)
    for a in range(len(edges_of) - 1, -1, -1):          # lowest id wins
        for e in edges_of[a]:
            edge[e] = a
    vertex = np.full(n, -1, dtype=int)
    for a in range(len(vertex_of) - 1, -1, -1):
        vertex[vertex_of[a]] = a
    nt = max(tube_of, default=-1) + 1
    tube = np.full(nt, -1, dtype=int)
    for a in range(len(tube_of) - 1, -1, -1):
        if tube_of[a] >= 0:
            tube[tube_of[a]] = a
    for arr in (edge, vertex, tube):
        arr.setflags(write=False)
    return RowOwners(edge, vertex, tube, 0)


def row_owners(graph: AgentGraph) -> RowOwners:
    """:class:`RowOwners` of a graph (lowest agent id among the candidates; cached)."""
    return _owners_cached(graph.kind, graph.edges_of, graph.vertex_of, graph.tube_of or (),
                          len(graph.edges), graph.n)


# ---------------------------------------------------------------------------------------------
# barrier rows

def _limits_namespace(spec: ControlSpec):
    from types import SimpleNamespace

    from truss_kinematics.model import Limits
    lim = Limits(length_min=spec.length_min, length_max=spec.length_max,
                 collision_distance=max(spec.collision_distance, 1e-9),
                 angle_min_deg=max(spec.angle_min_deg, 1e-9),
                 rigidity_index_min=spec.rigidity_index_min)
    return SimpleNamespace(edges=spec.edges, limits=lim)


class BarrierRow(NamedTuple):
    """One active barrier row ``J x_dot <= h`` (:func:`barrier_rows`)."""

    kind: str
    where: tuple
    J: np.ndarray           # (n*dim,) gradient of g
    h: float                # max(-gamma (g + b), 0)
    label: str
    h_safe: float           # the bound an applied motion must keep (at half the buffer)
    rate: float             # -gamma (g + b): the control-barrier rate, < 0 inside the band


def barrier_rows(spec: ControlSpec, x_hat: np.ndarray, support: Sequence[int] = (),
                 contact_of=None) -> list[BarrierRow]:
    """All active barrier rows at ``x_hat`` (global, before ownership), as a list of
    :class:`BarrierRow` ``(kind, where, J, h, label, h_safe, rate)`` with ``J x_dot <= h``;
    ``rate = -gamma (g + b)`` is negative inside the buffer band (the restoring term's target).

    ``h_safe = max(h, -gamma / 2 * (g + b / 2))`` is the bound of the same row at half the
    buffer: a motion within it approaches that level only exponentially (rate gamma / 2), never
    across it, so half the buffer stays for the estimate's error. ADMM aims at ``h``; the
    collective's safe scale (:mod:`admm_node.safe_scale`) enforces ``h_safe``, so an agreed
    motion a hair outside ``h`` (ADMM's optimality gap) is not stopped as soon as the shape
    enters the buffer zone, where ``h = 0``.

    ``g(x) <= 0`` from :func:`truss_kinematics.constraints.constraints` (lengths eq. 2.11 in
    ``L^2`` form, collision eq. 2.12, angle eq. 2.14), the rigidity index eq. 2.17 (one row per
    eigenvalue within the margin, :func:`rigidity_index_rows`) and the ground
    ``-z_v <= 0`` on the vertical axis; a row is active when ``dist < margin`` (physical units)
    and reads ``J_g x_dot <= max(-gamma (g + b), 0)`` (control barrier, sec. 4.5 / module
    docstring) with the buffer ``b`` in the units of ``g``:

    - length (``g = L^2 - L_max^2``, ``L_min^2 - L^2``): ``b = 2 L buffer`` (first order);
    - angle (``g = cos theta - cos theta_min``): ``b = cos theta_min - cos(theta_min + buffer)``
      (exact: the row aims at the angle ``theta_min + buffer``);
    - collision (``d_min - d``), rigidity (``rho_min - rho``), ground (``-z``): ``b = buffer``.

    ``contact_of(v)`` says whether vertex ``v`` is a foot (ground rows are for the others);
    default: ``v in support``.
    """
    n, dim, nv = spec.n, spec.dim, spec.nv
    x = np.asarray(x_hat, dtype=float).reshape(n, dim)
    if not spec.inequalities:
        return []
    out = list(_shape_rows(spec, x))
    if spec.ground:
        up = dim - 1                                       # vertical axis (z in 3D, y in 2D)
        sup = set(int(s) for s in support)
        for v in np.flatnonzero(x[:, up] < spec.margin_ground):
            v = int(v)
            foot = contact_of(v) if contact_of is not None else v in sup
            if foot:
                continue
            row = np.zeros(nv)
            row[v * dim + up] = -1.0                       # g = -z_v
            rate = -spec.gamma * (-float(x[v, up]) + spec.buffer_ground)
            hv = max(rate, 0.0)
            hs = max(hv, 0.5 * spec.gamma * (float(x[v, up]) - 0.5 * spec.buffer_ground))
            out.append(BarrierRow('ground', (v,), row, hv, f'ground[{v}]', hs, rate))
    return out


#: Shapes whose barrier rows (without the ground rows) :func:`_shape_rows` keeps.
_ROWS_MEMO: dict = {}


def _shape_rows(spec: ControlSpec, x: np.ndarray) -> tuple:
    """The barrier rows of :func:`barrier_rows` that depend on the shape alone (lengths,
    collisions, angles, rigidity index), memoised on the spec object and the exact bytes of
    ``x``: every agent of a process (an ``agent_container``) holds the same spec object and, after
    the estimation phase, the same ``x_hat`` bit for bit, and builds every row before keeping the
    ones it owns. The rows' arrays are read-only (shared by the agents)."""
    key = (id(spec), x.tobytes())
    hit = _ROWS_MEMO.get(key)
    if hit is not None and hit[0] is spec:
        return hit[1]
    out = []
    cs, rigidity = _shape_constraints(spec, x)
    kind = cs.kind
    value, limit = cs.value, cs.limit
    dist = np.full(len(cs), np.inf)
    margin = np.zeros(len(cs))
    buf = np.zeros(len(cs))
    m_lo = kind == 'length_min'
    m_hi = kind == 'length_max'
    m_co = kind == 'collision'
    m_an = kind == 'angle'
    m_ri = kind == 'rigidity'
    dist[m_lo] = value[m_lo] - limit[m_lo]
    dist[m_hi] = limit[m_hi] - value[m_hi]
    dist[m_co | m_an | m_ri] = value[m_co | m_an | m_ri] - limit[m_co | m_an | m_ri]
    margin[m_lo | m_hi] = spec.margin_length
    margin[m_co] = spec.margin_collision
    margin[m_an] = spec.margin_angle
    margin[m_ri] = spec.margin_rigidity
    buf[m_lo | m_hi] = 2.0 * value[m_lo | m_hi] * spec.buffer_length
    buf[m_co] = spec.buffer_collision
    th = np.radians(spec.angle_min_deg)
    buf[m_an] = np.cos(th) - np.cos(th + np.radians(spec.buffer_angle))
    buf[m_ri] = spec.buffer_rigidity
    active = np.flatnonzero(dist < margin)
    if len(active):
        J = cs.J
        h = np.maximum(-spec.gamma * (cs.g[active] + buf[active]), 0.0)
        for r, hv in zip(active, h):
            k = str(kind[r])
            where = tuple(int(i) for i in cs.where[r])
            label = f'{k}[{where[0]}]' if k in ('length_min', 'length_max') else f'{k}{list(where)}'
            hs = max(float(hv), -0.5 * spec.gamma * (float(cs.g[r]) + 0.5 * float(buf[r])))
            rate = -spec.gamma * (float(cs.g[r]) + float(buf[r]))
            out.append(BarrierRow(k, where, np.array(J[r], dtype=float), float(hv), label, hs,
                                  rate))
    if spec.rigidity_index_min > 0:                       # eq. 2.17, g_k = rho_min - rho_k
        for k, rho_k, grad in rigidity:             # eq. 2.17 and eq. RQ
            rate = -spec.gamma * (spec.rigidity_index_min - rho_k + spec.buffer_rigidity)
            hv = max(rate, 0.0)
            hs = max(hv, 0.5 * spec.gamma * (rho_k - spec.rigidity_index_min
                                             - 0.5 * spec.buffer_rigidity))
            out.append(BarrierRow('rigidity', (k,), -grad, hv, f'rigidity[{k}]', hs, rate))
    for r in out:
        r.J.setflags(write=False)
    out = tuple(out)
    if len(_ROWS_MEMO) >= SHAPE_MEMO_SIZE:
        _ROWS_MEMO.pop(next(iter(_ROWS_MEMO)))             # the oldest shape
    _ROWS_MEMO[key] = (spec, out)
    return out


#: Shapes whose constraint values and gradients :func:`_shape_constraints` keeps.
SHAPE_MEMO_SIZE = 4
_SHAPE_MEMO: dict = {}


def _shape_constraints(spec: ControlSpec, x: np.ndarray) -> tuple:
    """The constraint values and gradients of shape ``x`` (lengths, collisions, angles: eqs.
    2.11-2.14; the rigidity index rows, eq. 2.17) that :func:`barrier_rows` turns into rows.

    Memoised on the exact bytes of ``x`` and the limits: after the estimation phase every agent
    holds the same agreed ``x_hat`` bit for bit, and each builds every row before keeping the
    ones it owns, so the agents of one process (an ``agent_container``) would otherwise evaluate
    the same O(m^2) collision pairs and eigendecomposition once each. A different shape, or
    limits, is computed afresh; the values returned are read, never modified.
    """
    key = (x.tobytes(), spec.edges.tobytes(), spec.length_min, spec.length_max,
           spec.collision_distance, spec.angle_min_deg, spec.rigidity_index_min,
           spec.margin_rigidity)
    hit = _SHAPE_MEMO.get(key)
    if hit is not None:
        return hit
    from truss_kinematics.constraints import constraints
    include = ['length_min', 'length_max']
    if spec.collision_distance > 0:
        include.append('collision')
    if spec.angle_min_deg > 0:
        include.append('angle')
    cs = constraints(_limits_namespace(spec), x, rigidity=False, ground=False,
                     include=tuple(include))
    rigidity = (tuple(rigidity_index_rows(x, spec.edges, spec.rigidity_index_min,
                                          spec.margin_rigidity))
                if spec.rigidity_index_min > 0 else ())
    if len(_SHAPE_MEMO) >= SHAPE_MEMO_SIZE:
        _SHAPE_MEMO.pop(next(iter(_SHAPE_MEMO)))          # the oldest shape
    _SHAPE_MEMO[key] = (cs, rigidity)
    return cs, rigidity


def _row_holder(kind: str, where: tuple, owners: RowOwners) -> int:
    if kind in ('length_min', 'length_max', 'collision'):
        return int(owners.edge[where[0]])
    if kind in ('angle', 'ground'):
        return int(owners.vertex[where[0]])
    return owners.global_                                  # rigidity index (eq. 2.17)


def agent_feet(support: Sequence[int], x_hat: np.ndarray, dim: int, vertex: int,
               contact: bool, pinned: bool = False) -> list[tuple[int, int]]:
    """The foot coordinates (vertex, axis) of ``C`` (sec. 2.4.3) at ``vertex`` when it is in
    contact: all its coordinates when ``pinned`` (``support`` not needed), else its coordinates
    in the minimal contact rows of ``support`` (role order a, b, c)."""
    if not contact:
        return []
    if pinned:
        return [(int(vertex), j) for j in range(dim)]
    if vertex not in set(int(v) for v in support):
        return []
    from truss_kinematics.rigidity import contact_coordinates
    coords = contact_coordinates(list(support), dim, minimal=True,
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
        This agent's shape estimate (its copy after the estimation phase).
    support : sequence of int
        Foot vertices in role order (a, b, c); needed for ``feet='minimal'`` (and it tells the
        ground rows which vertices are feet besides the agent's own contact flag).
    contact : bool
        This agent's contact flag; as the owner of its vertex it then holds the foot rows.
    commands : iterable of NodeVelocity / ComVelocity / HoldCommand
        Commands *this agent* received (no other agent needs to know them).
    x_dot_ref : ndarray, shape (n*dim,) or (n, dim), optional
        Reference velocity to track (cost ``'nominal'``: defaults to :func:`x_dot_reference`;
        cost ``'rate'``: tracking term only when given, e.g. a gait schedule).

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
    owners = row_owners(graph)
    owns_vertex = owners.vertex[v] == agent
    pinned = spec.feet == 'pinned'
    # cost -------------------------------------------------------------------------------------
    D_rows, f_rows = [], []
    if spec.cost == 'rate' and spec.w_edge > 0 and len(my_edges):                  # (4.23)
        w = spec.w_edge / graph.edge_holders()[my_edges]
        R_rows, _ = rigidity_rows(x, spec.edges, my_edges, n, dim)
        D_rows.append(np.sqrt(w)[:, None] * R_rows)
        f_rows.append(np.zeros(len(my_edges)))
    ref = x_dot_ref
    if ref is None and spec.cost == 'nominal':                                     # (4.25)
        ref = x_dot_reference(spec, x)
    if ref is not None and spec.w_track > 0 and not (contact and pinned):
        ref = np.asarray(ref, dtype=float).reshape(nv)
        wv = np.sqrt(spec.w_track / graph.vertex_holders()[v])
        Dv = np.zeros((dim, nv))
        Dv[:, v * dim:(v + 1) * dim] = wv * np.eye(dim)
        D_rows.append(Dv)
        f_rows.append(-wv * ref[v * dim:(v + 1) * dim])
    if spec.eps > 0:
        D_rows.append(np.sqrt(spec.eps / graph.N) * np.eye(nv))
        f_rows.append(np.zeros(nv))
    # equalities -------------------------------------------------------------------------------
    A_rows, b_rows, labels = [], [], []
    if owns_vertex:
        for (fv, axis) in agent_feet(support, x, dim, v, contact, pinned=pinned):   # (4.26)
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
    if tube >= 0 and spec.tubes and owners.tube[tube] == agent:                    # tube length
        R_t, _ = rigidity_rows(x, spec.edges, spec.tubes[tube], n, dim)
        A_rows.append(R_t.sum(axis=0)[None, :])
        b_rows.append(np.zeros(1))
        labels.append(f'tube_length[{tube}]')
    A = np.vstack(A_rows) if A_rows else np.zeros((0, nv))
    b = np.concatenate(b_rows) if b_rows else np.zeros(0)
    # barrier rows this agent owns -------------------------------------------------------------
    G_rows, h_rows, hs_rows, g_labels = [], [], [], []
    sup = set(int(s) for s in support)

    def contact_of(u: int) -> bool:
        return bool(contact) if u == v else u in sup

    for kind, where, row, hv, label, hs, rate in barrier_rows(spec, x, support, contact_of):
        own = _row_holder(kind, where, owners) == agent
        # ground rows depend on the vertex's own contact flag, which only its agents know
        if not (own or (spec.replicate_barriers and kind != 'ground')):
            continue
        # a degenerate estimate (coincident vertices, crossing segments) gives non-finite or
        # zero constraint gradients: such rows carry no direction to respect and are dropped
        if not (np.all(np.isfinite(row)) and np.isfinite(hv) and np.any(row != 0.0)):
            continue
        G_rows.append(row)
        h_rows.append(hv)
        hs_rows.append(hs if np.isfinite(hs) else hv)
        g_labels.append(label)
        if own and spec.w_restore > 0 and np.isfinite(rate) and rate < 0.0:   # restoring term
            nrm = float(np.linalg.norm(row))
            c = np.sqrt(spec.w_restore) / nrm
            D_rows.append(c * row[None, :])
            f_rows.append(np.array([-c * max(rate, -spec.restore_speed * nrm)]))
    G = np.vstack(G_rows) if G_rows else np.zeros((0, nv))
    h = np.array(h_rows) if h_rows else np.zeros(0)
    D = np.vstack(D_rows) if D_rows else np.zeros((0, nv))
    f = np.concatenate(f_rows) if f_rows else np.zeros(0)
    return LocalProblem(nv, D, f, A, b, G, h, labels=labels + g_labels,
                        h_safe=np.array(hs_rows) if hs_rows else np.zeros(0))


def control_problems(spec: ControlSpec, graph: AgentGraph, x_hat: np.ndarray,
                     support: Sequence[int], contacts: Optional[Sequence[bool]] = None,
                     commands: Optional[dict] = None,
                     x_dot_ref: Optional[np.ndarray] = None) -> list[LocalProblem]:
    """Every agent's control problem (harness use). ``x_hat`` is one shape (n, dim) or one per
    agent (N, n, dim); ``contacts[a]`` defaults to "agent's vertex is in ``support``";
    ``commands`` maps agent index -> list of commands it received."""
    commands = commands or {}
    sup = set(int(s) for s in support)
    if contacts is None:
        contacts = [graph.vertex_of[a] in sup for a in range(graph.N)]
    X = np.asarray(x_hat, dtype=float)
    per_agent = X.size == graph.N * spec.nv and X.reshape(-1).size != spec.nv
    if x_dot_ref is None and spec.cost == 'nominal' and not per_agent:
        x_dot_ref = x_dot_reference(spec, X)
    return [agent_control_problem(
        spec, graph, a, X.reshape(graph.N, -1)[a] if per_agent else X, support=support,
        contact=contacts[a], commands=commands.get(a, ()), x_dot_ref=x_dot_ref)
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
    solution of ``B_a^T s_dot = R x_dot`` (eq. 3.14, docs/errata.md); shape (n_modules,)."""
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
