"""In-process harness: N consensus-ADMM agents on a graph, vectorised across agents.

Runs exactly the iteration of :class:`admm_node.consensus.Agent` (eqs. 4.15-4.17) for all agents
at once with stacked arrays: the neighbour sums are one product with the adjacency matrix, the
local steps one batched product with the cached ``M_i^{-1}`` (shape (N, nv, nv)). Agents whose
problem has inequalities take an OSQP step each; distance problems (4.22) take a batched
Levenberg-Marquardt step (:class:`admm_node.estimation.DistanceBatch`).

The harness sees every agent, so it can apply a *global* residual stopping rule (all agents
below the tolerances); a real collective cannot, and runs a fixed number of iterations
(sec. 4.3.2) -- see :mod:`admm_node.exchange`.

Notation
--------
X  (N, nv)  agents' local copies x_i        P  (N, nv)  consensus multipliers p_i
R  (N, a)   equality multipliers r_i (zero-padded to the largest a_i)
W  (N, N)   adjacency matrix; d (N,) degrees
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .consensus import (AdmmError, affine_x_blocks, AdmmParams, Agent, LocalProblem, QpStep,
                        local_rhs_constant,
                        local_step_matrix)
from .estimation import DistanceBatch, DistanceProblem
from .graphs import AgentGraph

__all__ = ['AdmmState', 'RunResult', 'Harness', 'run_agents', 'make_agents']


@dataclass
class AdmmState:
    """Stacked state of all agents (for warm start across cycles)."""

    X: np.ndarray
    P: np.ndarray
    R: np.ndarray

    def copy(self) -> AdmmState:
        return AdmmState(self.X.copy(), self.P.copy(), self.R.copy())


@dataclass
class RunResult:
    """Outcome of :meth:`Harness.run`.

    Attributes
    ----------
    X : ndarray, shape (N, nv)
        Final local copies.
    iterations : int
        Iterations done.
    converged : bool
        Residual stopping rule met (False when it is disabled).
    primal, dual, constraint : ndarray, shape (iterations, N)
        Per-agent residuals of every iteration.
    history : ndarray, shape (iterations + 1, N, nv) or None
        Iterates (only with ``record=True``).
    """

    X: np.ndarray
    iterations: int
    converged: bool
    primal: np.ndarray
    dual: np.ndarray
    constraint: np.ndarray
    history: Optional[np.ndarray] = None

    @property
    def mean(self) -> np.ndarray:
        """Mean of the agents' copies, shape (nv,)."""
        return self.X.mean(axis=0)

    @property
    def disagreement(self) -> float:
        """Largest difference between two agents' copies."""
        return float(np.max(self.X.max(axis=0) - self.X.min(axis=0)))


def _neighbours_of(graph) -> tuple:
    return graph.neighbours if isinstance(graph, AgentGraph) else tuple(
        tuple(int(j) for j in nb) for nb in graph)


class Harness:
    """Vectorised consensus ADMM over a communication graph.

    Parameters
    ----------
    problems : sequence of LocalProblem (or all DistanceProblem)
        One per agent, all with the same ``nv``.
    graph : AgentGraph or sequence of neighbour lists
    params : AdmmParams
    lm_iterations : int
        Levenberg-Marquardt steps per ADMM iteration for distance problems.
    """

    def __init__(self, problems: Sequence[LocalProblem], graph, params: AdmmParams,
                 lm_iterations: int = 3) -> None:
        self.neighbours = _neighbours_of(graph)
        self.N = len(self.neighbours)
        if len(problems) != self.N:
            raise AdmmError(f'{len(problems)} problems for {self.N} agents')
        self.W = np.zeros((self.N, self.N))
        for i, nb in enumerate(self.neighbours):
            if not nb:
                raise AdmmError(f'agent {i} has no neighbours')
            self.W[i, list(nb)] = 1.0
        if not np.array_equal(self.W, self.W.T):
            raise AdmmError('communication graph is not symmetric')
        self.d = self.W.sum(axis=1)
        self.params = params
        self.lm_iterations = int(lm_iterations)
        self.nv = problems[0].nv
        self.state: AdmmState = None  # type: ignore[assignment]
        self.set_problems(problems)
        self.reset()

    def set_problems(self, problems: Sequence[LocalProblem]) -> None:
        """Install the next cycle's problems; the state is kept (warm start), ``r`` when the
        equality row counts are unchanged."""
        if any(p.nv != self.nv for p in problems):
            raise AdmmError('all problems must have the same nv')
        pr = self.params
        self.problems = list(problems)
        self.is_distance = all(isinstance(p, DistanceProblem) for p in problems)
        if any(isinstance(p, DistanceProblem) for p in problems) and not self.is_distance:
            raise AdmmError('mixing distance and quadratic problems is not supported')
        M = np.stack([local_step_matrix(p, int(d), pr) for p, d in zip(problems, self.d)])
        self.M = M
        self.M_inv = np.linalg.inv(M)
        self.C = np.stack([local_rhs_constant(p, pr) for p in problems])
        a_max = max(p.A.shape[0] for p in problems)
        self.A = np.zeros((self.N, a_max, self.nv))
        self.b = np.zeros((self.N, a_max))
        self.a_rows = np.array([p.A.shape[0] for p in problems])
        for i, p in enumerate(problems):
            self.A[i, :p.A.shape[0]] = p.A
            self.b[i, :p.A.shape[0]] = p.b
        self.AT = np.ascontiguousarray(self.A.transpose(0, 2, 1))
        self.qp = {i: QpStep(M[i], p.G, p.h, eps=pr.qp_eps, max_iter=pr.qp_max_iter)
                   for i, p in enumerate(problems) if p.has_inequalities}
        self.G = [p.G for p in problems]
        self.h = [p.h for p in problems]
        self.batch = (DistanceBatch(problems, max_iter=self.lm_iterations)
                      if self.is_distance else None)
        self._T = None
        if self.state is not None and self.state.R.shape[1] != a_max:
            self.state.R = np.zeros((self.N, a_max))
        self._rows = [p.A.shape[0] for p in problems]
        if self.state is not None:
            for i, k in enumerate(self._rows):
                self.state.R[i, k:] = 0.0

    def affine_map(self) -> tuple[np.ndarray, np.ndarray]:
        """The whole iteration (4.15)-(4.17) of a quadratic equality-only problem as one affine
        map ``z' = T z + c`` on ``z = [X, P, R]`` (row-major). Substituting 4.15 and 4.16 into
        the local step gives, per agent::

            x_i' = M_i^{-1} (C_i + alpha_r A_i^T b_i - p_i - A_i^T r_i
                             - alpha_r A_i^T A_i x_i + 2 alpha_p sum_j x_j)

        Cached per problem set; one dense mat-vec per iteration is the fastest form in numpy.
        """
        if self._T is not None:
            return self._T, self._c
        N, nv, a = self.N, self.nv, self.A.shape[1]
        a_p, a_r = self.params.alpha_p, self.params.alpha_r
        nx, nr = N * nv, N * a
        T = np.zeros((2 * nx + nr, 2 * nx + nr))
        c = np.zeros(2 * nx + nr)
        I = np.eye(nv)
        Lap = np.diag(self.d) - self.W
        # P' = P + a_p (L kron I) X
        T[nx:2 * nx, :nx] = a_p * np.kron(Lap, I)
        T[nx:2 * nx, nx:2 * nx] = np.eye(nx)
        # R' = R + a_r (A X - b)
        for i in range(N):
            xi = slice(i * nv, (i + 1) * nv)
            ri = slice(2 * nx + i * a, 2 * nx + (i + 1) * a)
            T[ri, xi] = a_r * self.A[i]
            T[ri, ri] = np.eye(a)
            c[ri] = -a_r * self.b[i]
            xx, xp, xr, xn, x1 = affine_x_blocks(self.M_inv[i], self.A[i], self.b[i], self.C[i],
                                                 a_p, a_r)
            T[xi, xi] = xx
            for j in self.neighbours[i]:
                T[xi, j * nv:(j + 1) * nv] = xn
            T[xi, nx + i * nv:nx + (i + 1) * nv] = xp
            T[xi, ri] = xr
            c[xi] = x1
        self._T, self._c = T, c
        return T, c

    def reset(self, X0: Optional[np.ndarray] = None) -> None:
        """Cold start: zero multipliers; copies ``X0`` (shape (nv,) for all, or (N, nv))."""
        X = np.zeros((self.N, self.nv))
        if X0 is not None:
            X[:] = np.asarray(X0, dtype=float)
        self.state = AdmmState(X, np.zeros((self.N, self.nv)), np.zeros((self.N, self.A.shape[1])))

    def constraint_violation(self, X: np.ndarray) -> np.ndarray:
        """Each agent's largest equality/inequality violation at its own copy, shape (N,)."""
        v = np.zeros(self.N)
        if self.A.shape[1]:
            v = np.max(np.abs(np.einsum('nai,ni->na', self.A, X) - self.b), axis=1)
        for i, G in enumerate(self.G):
            if G.shape[0]:
                v[i] = max(v[i], float(np.max(np.maximum(G @ X[i] - self.h[i], 0.0))))
        return v

    def run(self, iterations: Optional[int] = None, record: bool = False,
            callback: Optional[Callable[[int, np.ndarray], None]] = None,
            residuals: bool = True) -> RunResult:
        """Run ADMM iterations from the current state (warm start) and return the result.

        Parameters
        ----------
        iterations : int, optional
            Budget (default ``params.iterations``).
        record : bool
            Keep every iterate in ``history``.
        callback : callable, optional
            ``callback(k, X)`` after every iteration.
        residuals : bool
            Compute per-iteration residuals (needed for residual stopping; off for benchmarks).
        """
        K = self.params.iterations if iterations is None else int(iterations)
        a_p, a_r = self.params.alpha_p, self.params.alpha_r
        st = self.state
        X, P, R = st.X, st.P, st.R
        W, d = self.W, self.d[:, None]
        M_inv, C, A, AT, b = self.M_inv, self.C, self.A, self.AT, self.b
        has_A = A.shape[1] > 0
        stop_rule = self.params.residual_stopping and residuals
        prim = np.zeros((K, self.N))
        dual = np.zeros((K, self.N))
        cons = np.zeros((K, self.N))
        hist = [X.copy()] if record else None
        converged = False
        k = 0
        fused = self.batch is None and not self.qp
        if fused:
            T, c = self.affine_map()
            nx = self.N * self.nv
            z = np.concatenate([X.ravel(), P.ravel(), R.ravel()])
            if not (residuals or record or callback is not None or stop_rule):
                for _ in range(1, K + 1):
                    z = T @ z + c
                X = z[:nx].reshape(self.N, self.nv)
                P = z[nx:2 * nx].reshape(self.N, self.nv)
                R = z[2 * nx:].reshape(self.N, -1)
                K_done = K
                self.state = AdmmState(X.copy(), P.copy(), R.copy())
                return RunResult(X=X.copy(), iterations=K_done, converged=False,
                                 primal=prim[:0], dual=dual[:0], constraint=cons[:0])
        for k in range(1, K + 1):
            Y = W @ X                                              # sum_j x_j^k
            P = P + a_p * (d * X - Y)                              # (4.15)
            if has_A:
                R = R + a_r * (np.matmul(A, X[:, :, None])[:, :, 0] - b)  # (4.16)
                rhs = C - P - np.matmul(AT, R[:, :, None])[:, :, 0] + a_p * (d * X + Y)
            else:
                rhs = C - P + a_p * (d * X + Y)                    # (4.17)
            if self.batch is not None:
                Xn = self.batch.solve(X, self.M, rhs)
            else:
                Xn = np.matmul(M_inv, rhs[:, :, None])[:, :, 0]
                for i, qp in self.qp.items():
                    Xn[i] = qp.solve(rhs[i])
            if residuals:
                prim[k - 1] = np.linalg.norm(X - Y / d, axis=1)
                dual[k - 1] = a_p * self.d * np.linalg.norm(Xn - X, axis=1)
                cons[k - 1] = self.constraint_violation(Xn)
            X = Xn
            if record:
                hist.append(X.copy())
            if callback is not None:
                callback(k, X)
            if stop_rule:
                pp = self.params
                if (np.all(prim[k - 1] <= pp.eps_primal) and np.all(dual[k - 1] <= pp.eps_dual)
                        and np.all(cons[k - 1] <= pp.eps_constraint)):
                    converged = True
                    break
        self.state = AdmmState(X, P, R)
        n_it = k if K > 0 else 0
        return RunResult(X=X.copy(), iterations=n_it, converged=converged,
                         primal=prim[:n_it], dual=dual[:n_it], constraint=cons[:n_it],
                         history=np.stack(hist) if record else None)


def make_agents(problems: Sequence[LocalProblem], graph, params: AdmmParams,
                x0: Optional[np.ndarray] = None, lm_iterations: int = 3) -> list[Agent]:
    """One :class:`Agent` per problem (the per-agent implementation, as a node runs it)."""
    from .estimation import LMLocalSolver
    nbs = _neighbours_of(graph)
    out = []
    for p, nb in zip(problems, nbs):
        solver = LMLocalSolver(max_iter=lm_iterations) if isinstance(p, DistanceProblem) else None
        out.append(Agent(p, len(nb), params, x0=x0, local_solver=solver))
    return out


def run_agents(agents: Sequence[Agent], graph, iterations: int) -> np.ndarray:
    """Synchronous rounds of separate :class:`Agent` objects (reference / baseline).

    Every agent steps with its neighbours' vectors of the same round. Returns the final copies,
    shape (N, nv).
    """
    nbs = _neighbours_of(graph)
    for _ in range(int(iterations)):
        xs = [a.x for a in agents]
        for a, nb in zip(agents, nbs):
            a.step(np.stack([xs[j] for j in nb]))
    return np.stack([a.x for a in agents])
