"""Distributed shape estimation problems (dissertation sec. 4.4, eqs. 4.21 and 4.22).

Each agent knows only its own measurements; the builders below take exactly those, so one API
serves vertex agents of a LAR truss and roller-module agents of an isoperimetric robot:

- relative positions (4.21): the agent at vertex ``i`` measured ``v_ij ~ p_j - p_i`` for the
  vertices ``j`` at the other ends of the edges it senses::

      J_i(x) = sum_j ||p_j - p_i - v_ij||^2 = ||D_i x + f_i||^2                         (4.21)

  quadratic, so the ADMM local step is closed form (:mod:`admm_node.consensus`);
- relative distances (4.22): the agent measured the lengths ``L_m,k`` of the edges it senses::

      J_i(x) = sum_k w_k (||p_a(k) - p_b(k)|| - L_m,k)^2                                 (4.22)

  non-convex; the local step of 4.17 is solved by Levenberg-Marquardt with the analytic
  residual Jacobian ``d e_k / d p_a = u_k``, ``d e_k / d p_b = -u_k``,
  ``u_k = (p_a - p_b)/||p_a - p_b||``.

Anchors (sec. 4.4 and 4.6.1) remove the translation (4.21) and rigid-motion (4.22) invariance:
foot a is fixed in all axes; foot b in the vertical axis and in the horizontal axis along which
``b - a`` is shorter (chosen from the foot positions, so the anchors fix the rotation about the
vertical even when ``b - a`` is parallel to y; 2D: foot b in that one axis); foot c in the
vertical axis (:func:`truss_kinematics.rigidity.contact_coordinates`). An anchor is a linear
equality ``x[v*dim + axis] = value`` held **only by the agents sitting at that
vertex** (they know it from their contact sensor).

Notation
--------
n, dim     vertices and dimension; x is the stacked (n*dim,) position vector
v_ij       measured relative position p_j - p_i, shape (dim,)
L_m,k      measured length of edge k [m]
w_k        weight of a distance row (1 by default)
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .consensus import AdmmError, AdmmParams, LocalProblem
from .graphs import AgentGraph, other_end

__all__ = [
    'ESTIMATION_PARAMS', 'DISTANCE_PARAMS', 'Anchor', 'foot_anchors', 'anchor_rows', 'anchors_at',
    'relative_position_problem',
    'DistanceProblem', 'distance_problem', 'distance_residuals', 'distance_jacobian',
    'distance_cost', 'distance_gradient', 'LMLocalSolver', 'DistanceBatch',
    'measure_relative_positions', 'measure_lengths', 'relative_position_problems', 'with_prior',
    'distance_problems', 'AgentMeasurement',
]


#: Hyperparameters tuned on the octahedron (vertex and module graphs): 200 iterations of 4.21
#: reach ~1e-7 of the centralised estimate on both graphs.
ESTIMATION_PARAMS = AdmmParams(alpha_p=0.5, alpha_r=10.0, iterations=200)
#: For the distance problem (4.22) with one LM step per iteration (``lm_iterations=1``).
DISTANCE_PARAMS = AdmmParams(alpha_p=0.2, alpha_r=10.0, iterations=200)

# ---------------------------------------------------------------------------------------------
# anchors

@dataclass(frozen=True)
class Anchor:
    """Linear equality ``x[vertex*dim + axis] = value`` (a known foot coordinate) [m]."""

    vertex: int
    axis: int
    value: float


def foot_anchors(support: Sequence[int], positions: np.ndarray, dim: int) -> list[Anchor]:
    """Anchors of sec. 4.6.1 = the minimal contact coordinates of sec. 2.4.3.

    3D: foot a fixed in x, y, z; foot b in one lateral axis and z; foot c in z. 2D: foot a in
    both axes; foot b in the axis along which ``b - a`` is shorter. The coordinates are
    :func:`truss_kinematics.rigidity.contact_coordinates` (lateral axis chosen from the positions),
    so the anchors match the feet constraints ``C x_dot = 0`` of the control problem.

    Parameters
    ----------
    support : sequence of int
        Foot vertices in role order (a, b, c).
    positions : ndarray, shape (n, dim)
        Known foot positions (only the rows of the feet are used).
    dim : int
    """
    from truss_kinematics.rigidity import contact_coordinates
    x = np.asarray(positions, dtype=float).reshape(-1, dim)
    try:
        coords = contact_coordinates(list(support), dim, minimal=True, x=x)
    except ValueError as exc:
        raise AdmmError(str(exc)) from None
    return [Anchor(int(v), int(j), float(x[v, j])) for v, j in coords]


def anchor_rows(anchors: Iterable[Anchor], n: int, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Stack anchors into ``A x = b``; shapes (a, n*dim), (a,)."""
    anchors = list(anchors)
    A = np.zeros((len(anchors), n * dim))
    b = np.zeros(len(anchors))
    for r, an in enumerate(anchors):
        if not (0 <= an.vertex < n and 0 <= an.axis < dim):
            raise AdmmError(f'anchor {an} outside n={n}, dim={dim}')
        A[r, an.vertex * dim + an.axis] = 1.0
        b[r] = an.value
    return A, b


def anchors_at(anchors: Iterable[Anchor], vertex: int) -> list[Anchor]:
    """The anchors an agent sitting at ``vertex`` holds."""
    return [a for a in anchors if a.vertex == vertex]


# ---------------------------------------------------------------------------------------------
# measurements of one agent

@dataclass
class AgentMeasurement:
    """What one agent sensed this cycle.

    Attributes
    ----------
    vertex : int
        Vertex the agent sits at.
    neighbour_vertices : ndarray of int, shape (k,)
        Vertex at the other end of each sensed edge.
    relative_positions : ndarray, shape (k, dim)
        ``p[neighbour] - p[vertex]`` [m] (world-aligned).
    lengths : ndarray, shape (k,)
        Measured lengths of the sensed edges [m].
    edge_ids : ndarray of int, shape (k,)
    contact : bool
    """

    vertex: int
    neighbour_vertices: np.ndarray
    relative_positions: np.ndarray
    lengths: np.ndarray
    edge_ids: np.ndarray
    contact: bool = False


def _sensed(graph: AgentGraph, a: int) -> tuple[np.ndarray, np.ndarray]:
    v = graph.vertex_of[a]
    es = np.asarray(graph.edges_of[a], dtype=int)
    nb = np.array([other_end(graph.edges, e, v) for e in es], dtype=int)
    return es, nb


def measure_relative_positions(graph: AgentGraph, x_true: np.ndarray, sigma: float,
                               rng: np.random.Generator,
                               support: Sequence[int] = ()) -> list[AgentMeasurement]:
    """Simulated measurements of every agent: relative positions and lengths with N(0, sigma^2)
    noise per component (independent per agent), from the true shape ``x_true`` (n, dim)."""
    x = np.asarray(x_true, dtype=float).reshape(graph.n, graph.dim)
    out = []
    for a in range(graph.N):
        v = graph.vertex_of[a]
        es, nb = _sensed(graph, a)
        rel = x[nb] - x[v]
        out.append(AgentMeasurement(
            vertex=v, neighbour_vertices=nb,
            relative_positions=rel + sigma * rng.standard_normal(rel.shape),
            lengths=np.linalg.norm(rel, axis=1) + sigma * rng.standard_normal(len(es)),
            edge_ids=es, contact=v in set(support)))
    return out


def measure_lengths(graph: AgentGraph, x_true: np.ndarray, sigma: float,
                    rng: np.random.Generator) -> list[AgentMeasurement]:
    """Like :func:`measure_relative_positions`; the same noise model, for the distance problem."""
    return measure_relative_positions(graph, x_true, sigma, rng)


# ---------------------------------------------------------------------------------------------
# relative positions (4.21)

def relative_position_problem(n: int, dim: int, vertex: int, neighbour_vertices: Sequence[int],
                              relative_positions: np.ndarray,
                              anchors: Iterable[Anchor] = ()) -> LocalProblem:
    """Local problem of eq. 4.21 for the agent at ``vertex``.

    Parameters
    ----------
    n, dim : int
    vertex : int
        Vertex the agent sits at.
    neighbour_vertices : sequence of int, length k
        Vertex each measurement points to.
    relative_positions : ndarray, shape (k, dim)
        Measured ``p_j - p_i`` [m].
    anchors : iterable of Anchor
        Anchors this agent holds (normally ``anchors_at(all_anchors, vertex)``).

    Returns
    -------
    LocalProblem
        ``J_i = ||D x + f||^2`` with ``D x + f = p_j - p_i - v_ij`` stacked; anchors as ``A x = b``.
    """
    nb = np.asarray(neighbour_vertices, dtype=int).reshape(-1)
    V = np.asarray(relative_positions, dtype=float).reshape(len(nb), dim)
    if not (0 <= vertex < n) or np.any((nb < 0) | (nb >= n)):
        raise AdmmError(f'vertex indices out of range 0..{n - 1}: {vertex}, {nb.tolist()}')
    if not np.all(np.isfinite(V)):
        raise AdmmError('relative positions contain NaN or inf')
    k = len(nb)
    D = np.zeros((k * dim, n * dim))
    rows = np.arange(k * dim)
    axes = np.tile(np.arange(dim), k)
    D[rows, np.repeat(nb, dim) * dim + axes] = 1.0
    D[rows, vertex * dim + axes] -= 1.0
    A, b = anchor_rows(anchors, n, dim)
    return LocalProblem(nv=n * dim, D=D, f=-V.reshape(-1), A=A, b=b)


def with_prior(problem: LocalProblem, x_pred: np.ndarray, coords: Sequence[int],
               weight: float) -> LocalProblem:
    """``problem`` plus the prior term ``weight ||x[coords] - x_pred[coords]||^2`` (eq. EP).

    The estimate of a cycle is then the fixed-gain (steady-state information) filter

        x_hat_k = argmin_x  sum_i J_i(x) + w sum_v ||p_v - p_v^-||^2                      (EP)

    with ``p^-`` the last agreed estimate moved along the applied motion (every agent has the same
    one, so the prior needs no message); each agent holds the term of its own vertex, so the sum
    over the agents is the centralised (EP). For one coordinate seen by ``m`` unit-weight rows
    each new estimate is the weighted mean ``(m z + w p^-) / (m + w)`` of the measurement's
    solution ``z`` and the prediction: white measurement noise is averaged over about
    ``(m + w) / m`` cycles, at the price of following an unpredicted motion (a slip, a tip) with
    that time constant; callers drop the term when the measurement contradicts the prediction.

    Parameters
    ----------
    problem : LocalProblem
        A quadratic estimation problem (eq. 4.21), shape ``nv``.
    x_pred : ndarray, shape (nv,)
        The prediction ``p^-`` [m].
    coords : sequence of int
        Indices into ``x`` the term covers (an agent's own vertex: ``v*dim .. v*dim+dim-1``).
    weight : float
        ``w`` (>= 0, finite; 0 returns ``problem`` itself).
    """
    if not (np.isfinite(weight) and weight >= 0.0):
        raise AdmmError(f'prior weight must be finite and >= 0, got {weight}')
    x_pred = np.asarray(x_pred, dtype=float).reshape(-1)
    if x_pred.shape != (problem.nv,) or not np.all(np.isfinite(x_pred)):
        raise AdmmError(f'prior needs {problem.nv} finite values, got shape {x_pred.shape}')
    idx = np.asarray(coords, dtype=int).reshape(-1)
    if weight == 0.0 or idx.size == 0:
        return problem
    if np.any((idx < 0) | (idx >= problem.nv)):
        raise AdmmError(f'prior coordinates out of range 0..{problem.nv - 1}: {idx.tolist()}')
    c = np.sqrt(weight)
    P = np.zeros((idx.size, problem.nv))
    P[np.arange(idx.size), idx] = c
    return LocalProblem(problem.nv, np.vstack([problem.D, P]),
                        np.concatenate([problem.f, -c * x_pred[idx]]), problem.A, problem.b,
                        problem.G, problem.h, labels=list(problem.labels),
                        h_safe=problem.h_safe)


def relative_position_problems(graph: AgentGraph, measurements: Sequence[AgentMeasurement],
                               anchors: Iterable[Anchor]) -> list[LocalProblem]:
    """Eq. 4.21 problems of every agent; each agent holds the anchors at its own vertex."""
    anchors = list(anchors)
    return [relative_position_problem(graph.n, graph.dim, m.vertex, m.neighbour_vertices,
                                      m.relative_positions, anchors_at(anchors, m.vertex))
            for m in measurements]


# ---------------------------------------------------------------------------------------------
# relative distances (4.22)

def distance_residuals(x: np.ndarray, pairs: np.ndarray, lengths: np.ndarray,
                       dim: int) -> np.ndarray:
    """``e_k = ||p_a - p_b|| - L_k``, shape (k,); ``x`` shape (n*dim,)."""
    P = np.asarray(x, dtype=float).reshape(-1, dim)
    d = P[pairs[:, 0]] - P[pairs[:, 1]]
    return np.sqrt(np.einsum('ij,ij->i', d, d)) - lengths


def distance_jacobian(x: np.ndarray, pairs: np.ndarray, dim: int) -> np.ndarray:
    """Analytic ``d e / d x``, shape (k, n*dim): ``u_k`` at p_a, ``-u_k`` at p_b."""
    P = np.asarray(x, dtype=float).reshape(-1, dim)
    d = P[pairs[:, 0]] - P[pairs[:, 1]]
    nrm = np.sqrt(np.einsum('ij,ij->i', d, d))
    u = d / np.maximum(nrm, 1e-12)[:, None]
    k = len(pairs)
    Jm = np.zeros((k, P.size))
    cols = np.arange(dim)
    rows = np.arange(k)[:, None]
    Jm[rows, pairs[:, [0]] * dim + cols] = u
    Jm[rows, pairs[:, [1]] * dim + cols] -= u
    return Jm


def distance_cost(x: np.ndarray, pairs: np.ndarray, lengths: np.ndarray, weights: np.ndarray,
                  dim: int) -> float:
    """``sum_k w_k e_k^2`` (eq. 4.22 restricted to the agent's rows)."""
    e = distance_residuals(x, pairs, lengths, dim)
    return float(np.sum(weights * e * e))


def distance_gradient(x: np.ndarray, pairs: np.ndarray, lengths: np.ndarray,
                      weights: np.ndarray, dim: int) -> np.ndarray:
    """``2 J_e^T (w * e)``, shape (n*dim,)."""
    e = distance_residuals(x, pairs, lengths, dim)
    return 2.0 * distance_jacobian(x, pairs, dim).T @ (weights * e)


class DistanceProblem(LocalProblem):
    """Local problem of eq. 4.22: no quadratic part (``D`` empty), nonlinear distance rows.

    Extra attributes: ``pairs`` (k, 2) vertex pairs, ``lengths`` (k,), ``weights`` (k,), ``dim``.
    :meth:`cost` and :meth:`gradient` include the distance rows.
    """

    def __init__(self, n: int, dim: int, pairs, lengths, weights=None, A=None, b=None) -> None:
        super().__init__(nv=n * dim, D=np.zeros((0, n * dim)), f=np.zeros(0), A=A, b=b)
        self.dim = int(dim)
        self.pairs = np.asarray(pairs, dtype=int).reshape(-1, 2)
        self.lengths = np.asarray(lengths, dtype=float).reshape(-1)
        self.weights = (np.ones(len(self.lengths)) if weights is None
                        else np.asarray(weights, dtype=float).reshape(-1))
        if not (len(self.pairs) == len(self.lengths) == len(self.weights)):
            raise AdmmError('pairs, lengths and weights must have the same length')
        if np.any(self.pairs < 0) or np.any(self.pairs >= n):
            raise AdmmError(f'distance pair vertex out of range 0..{n - 1}')
        if not np.all(np.isfinite(self.lengths)) or np.any(self.lengths < 0):
            raise AdmmError('measured lengths must be finite and >= 0')

    def cost(self, x: np.ndarray) -> float:
        return distance_cost(x, self.pairs, self.lengths, self.weights, self.dim)

    def gradient(self, x: np.ndarray) -> np.ndarray:
        return distance_gradient(x, self.pairs, self.lengths, self.weights, self.dim)


def distance_problem(n: int, dim: int, vertex: int, neighbour_vertices: Sequence[int],
                     lengths: Sequence[float], anchors: Iterable[Anchor] = (),
                     weights: Optional[Sequence[float]] = None) -> DistanceProblem:
    """Local problem of eq. 4.22 for the agent at ``vertex``: its sensed edge lengths.

    Parameters
    ----------
    neighbour_vertices : sequence of int, length k
        Other end of each sensed edge.
    lengths : sequence of float, length k
        Measured edge lengths [m].
    anchors : iterable of Anchor
        Anchors this agent holds.
    weights : sequence of float, optional
        Row weights (default 1: each edge counted by both end agents, as in sec. 4.4.2).
    """
    nb = np.asarray(neighbour_vertices, dtype=int).reshape(-1)
    pairs = np.stack([np.full(len(nb), int(vertex)), nb], axis=1)
    A, b = anchor_rows(anchors, n, dim)
    return DistanceProblem(n, dim, pairs, lengths, weights, A, b)


def distance_problems(graph: AgentGraph, measurements: Sequence[AgentMeasurement],
                      anchors: Iterable[Anchor]) -> list[DistanceProblem]:
    """Eq. 4.22 problems of every agent; each agent holds the anchors at its own vertex."""
    anchors = list(anchors)
    return [distance_problem(graph.n, graph.dim, m.vertex, m.neighbour_vertices, m.lengths,
                             anchors_at(anchors, m.vertex)) for m in measurements]


class LMLocalSolver:
    """Levenberg-Marquardt solve of the ADMM local step (4.17) with distance rows (4.22).

    Minimises ``F(x) = sum_k w_k e_k(x)^2 + 1/2 x^T M x - rhs^T x`` from ``x_start`` with at most
    ``max_iter`` damped Gauss-Newton steps (Hessian ``2 J_e^T W J_e + M + mu I``); a step is kept
    only if ``F`` decreases. Use as ``Agent(..., local_solver=LMLocalSolver())``.
    """

    def __init__(self, max_iter: int = 3, mu0: float = 1e-3, tol: float = 1e-12) -> None:
        self.max_iter = int(max_iter)
        self.mu0 = float(mu0)
        self.tol = float(tol)
        self.mu: dict[int, float] = {}

    def __call__(self, agent, x_start: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        pr: DistanceProblem = agent.problem
        M = agent.M
        mu = self.mu.get(id(agent), self.mu0)
        x = np.array(x_start, dtype=float)

        def F(z):
            return pr.cost(z) + 0.5 * z @ M @ z - rhs @ z

        fx = F(x)
        eye = np.eye(x.size)
        for _ in range(self.max_iter):
            e = distance_residuals(x, pr.pairs, pr.lengths, pr.dim)
            Je = distance_jacobian(x, pr.pairs, pr.dim)
            g = 2.0 * Je.T @ (pr.weights * e) + M @ x - rhs
            if np.linalg.norm(g) < self.tol:
                break
            H = 2.0 * (Je.T * pr.weights) @ Je + M
            for _ in range(8):
                x_try = x - np.linalg.solve(H + mu * eye, g)
                f_try = F(x_try)
                if f_try <= fx + 1e-13 * (1.0 + abs(fx)):
                    x, fx = x_try, f_try
                    mu = max(mu / 3.0, 1e-9)
                    break
                mu = min(mu * 4.0, 1e6)
        self.mu[id(agent)] = mu
        return x


class DistanceBatch:
    """Vectorised LM local steps of all agents of a distance problem at once (harness use).

    Agents' rows are padded to the same count with zero weight.

    Parameters
    ----------
    problems : sequence of DistanceProblem
    max_iter, mu0 : as :class:`LMLocalSolver`
    """

    def __init__(self, problems: Sequence[DistanceProblem], max_iter: int = 3,
                 mu0: float = 1e-3) -> None:
        N = len(problems)
        dim = problems[0].dim
        nv = problems[0].nv
        q = max(len(p.lengths) for p in problems)
        self.N, self.dim, self.nv, self.q = N, dim, nv, q
        self.I = np.zeros((N, q), dtype=int)
        self.J = np.zeros((N, q), dtype=int)
        self.L = np.zeros((N, q))
        self.w = np.zeros((N, q))
        for a, p in enumerate(problems):
            k = len(p.lengths)
            self.I[a, :k] = p.pairs[:, 0]
            self.J[a, :k] = p.pairs[:, 1]
            self.J[a, k:] = 1 if nv // dim > 1 else 0
            self.L[a, :k] = p.lengths
            self.w[a, :k] = p.weights
        cols = np.arange(dim)
        self._ci = self.I[:, :, None] * dim + cols          # (N, q, dim)
        self._cj = self.J[:, :, None] * dim + cols
        self._aa = np.arange(N)[:, None, None]
        self._qq = np.arange(q)[None, :, None]
        self.max_iter = int(max_iter)
        self.mu = np.full(N, float(mu0))
        self._eye = np.eye(nv)
        self._fi = self._ci.reshape(N, q * dim)             # flat gather indices
        self._fj = self._cj.reshape(N, q * dim)
        self._rows = np.arange(N)[:, None]
        # selector S[a, q] (dim, nv): +I at the columns of p_I, -I at those of p_J
        S = np.zeros((N, q, dim, nv))
        dd = np.arange(dim)[None, None, :]
        S[self._aa, self._qq, dd, self._ci] += 1.0
        S[self._aa, self._qq, dd, self._cj] -= 1.0
        self._S = S
        self._last = None

    def residuals(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residuals ``e`` (N, q) and unit vectors ``u`` (N, q, dim) at the agents' copies."""
        d = (X[self._rows, self._fi] - X[self._rows, self._fj]).reshape(self.N, self.q, self.dim)
        nrm = np.sqrt((d * d).sum(axis=2))
        return nrm - self.L, d / np.maximum(nrm, 1e-12)[:, :, None]

    def costs(self, X: np.ndarray) -> np.ndarray:
        """Each agent's distance cost at its own copy, shape (N,)."""
        e, _ = self.residuals(X)
        return (self.w * e * e).sum(axis=1)

    def jacobians(self, u: np.ndarray) -> np.ndarray:
        """Analytic residual Jacobians ``d e / d x`` of every agent, shape (N, q, nv)."""
        return np.matmul(u[:, :, None, :], self._S)[:, :, 0, :]

    def solve(self, X0: np.ndarray, M: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """LM steps for every agent: argmin sum w e^2 + 1/2 x^T M x - rhs^T x.

        Parameters
        ----------
        X0 : ndarray, shape (N, nv)   start (the previous iterates)
        M : ndarray, shape (N, nv, nv)
        rhs : ndarray, shape (N, nv)
        """
        X = X0
        if self._last is not None and self._last[0] is X0:
            e, u = self._last[1], self._last[2]          # residuals of the previous result
        else:
            e, u = self.residuals(X)
        MX = np.matmul(M, X[:, :, None])[:, :, 0]
        fx = (self.w * e * e).sum(axis=1) + ((0.5 * MX - rhs) * X).sum(axis=1)
        mu = self.mu
        for it in range(self.max_iter):
            if it:
                MX = np.matmul(M, X[:, :, None])[:, :, 0]
            Je = self.jacobians(u)
            JW = Je * self.w[:, :, None]
            JWT = JW.transpose(0, 2, 1)
            g = 2.0 * np.matmul(JWT, e[:, :, None])[:, :, 0] + MX - rhs
            H = 2.0 * np.matmul(JWT, Je) + M
            pending = np.ones(self.N, dtype=bool)
            for _ in range(6):
                step = np.linalg.solve(H + mu[:, None, None] * self._eye, g[:, :, None])[:, :, 0]
                Xt = X - step
                et, ut = self.residuals(Xt)
                MXt = np.matmul(M, Xt[:, :, None])[:, :, 0]
                ft = (self.w * et * et).sum(axis=1) + ((0.5 * MXt - rhs) * Xt).sum(axis=1)
                ok = pending & (ft <= fx + 1e-13 * (1.0 + np.abs(fx)))
                if ok.all():
                    X, e, u, fx = Xt, et, ut, ft
                    mu = np.maximum(mu / 3.0, 1e-9)
                    break
                X = np.where(ok[:, None], Xt, X)
                e = np.where(ok[:, None], et, e)
                u = np.where(ok[:, None, None], ut, u)
                fx = np.where(ok, ft, fx)
                mu = np.where(ok, np.maximum(mu / 3.0, 1e-9),
                              np.where(pending, np.minimum(mu * 4.0, 1e6), mu))
                pending &= ~ok
                if not pending.any():
                    break
        self.mu = mu
        self._last = (X, e, u)
        return X
