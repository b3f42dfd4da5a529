"""Consensus ADMM agent with local linear constraints (dissertation sec. 4.3, eqs. 4.15-4.17).

Every agent ``i`` keeps a local copy ``x_i`` of the whole global vector (stacked vertex positions
or velocities, row-major ``n*dim``), a local cost ``J_i``, local linear equalities
``A_i x = b_i`` and, beyond the dissertation, local linear inequalities ``G_i x <= h_i``. One
iteration uses only the neighbours' vectors of the previous iteration:

    p_i^{k+1} = p_i^k + alpha_p * sum_{j in N_i} (x_i^k - x_j^k)                         (4.15)
    r_i^{k+1} = r_i^k + alpha_r * (A_i x_i^k - b_i)                                     (4.16)
    x_i^{k+1} = argmin_x J_i(x) + p_i^T x + r_i^T (A_i x - b_i)
                + alpha_p * sum_j ||x - (x_i^k + x_j^k)/2||^2 + alpha_r ||A_i x - b_i||^2  (4.17)
                [ s.t. G_i x <= h_i ]

(4.17 prints the multiplier term as ``r_i^T (A_i x_i^k - b_i)``, a constant at the previous
iterate; the term in ``x`` is the one eq. 4.19 solves with, docs/errata.md.)

Closed-form local step for the quadratic cost ``J_i = ||D_i x + f_i||^2`` (eq. 4.18). Setting the
gradient of 4.17 to zero gives (derived here; the printed 4.19/4.20 drops the linear term
``-2 D^T f`` and the factor 2 on ``D^T D``)::

    M_i x = -2 D_i^T f_i + 2 alpha_r A_i^T b_i - p_i - A_i^T r_i + alpha_p (d_i x_i^k + sum_j x_j^k)
    M_i   = 2 D_i^T D_i + 2 alpha_r A_i^T A_i + 2 alpha_p d_i I

``M_i`` is constant for a problem, so its inverse is computed once per problem (cached). With
inequalities the same quadratic (Hessian ``M_i``, linear term ``-rhs``) is minimised subject to
``G_i x <= h_i`` exactly through its dual (:class:`DualQpStep`, the default: a non-negative least
squares problem in the few multipliers of the active barrier rows, solved by the Lawson-Hanson
active-set method in microseconds), or by OSQP (:class:`QpStep`, ``qp_method='osqp'``).

Notation
--------
nv        length of the global vector (``n*dim``)
x_i       agent i's copy of the global vector, shape (nv,)
p_i       consensus multiplier (sum of lambda_ij + nu_ij, sec. 4.3), shape (nv,)
r_i       multiplier of the local equalities, shape (a_i,)
D_i, f_i  quadratic local cost ``||D_i x + f_i||^2``, shapes (q_i, nv), (q_i,)
A_i, b_i  local equalities, shapes (a_i, nv), (a_i,)
G_i, h_i  local inequalities, shapes (g_i, nv), (g_i,)
d_i       degree of agent i in the communication graph
alpha_p   consensus penalty / step;  alpha_r  constraint penalty / step

Residuals (per agent, per iteration): primal ``||x_i^k - mean_j x_j^k||``, dual
``alpha_p * d_i * ||x_i^{k+1} - x_i^k||``, constraint ``max(|A_i x - b_i|, max(G_i x - h_i, 0))``.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

__all__ = ['affine_x_blocks',
    'LocalProblem', 'AdmmParams', 'Agent', 'StepResult', 'QpStep', 'DualQpStep',
    'local_step_matrix',
    'local_rhs_constant', 'constraint_violation', 'AdmmError',
]


class AdmmError(ValueError):
    """An ADMM problem or agent was set up with inconsistent inputs."""


def _as_2d(a, nv: int, name: str) -> np.ndarray:
    if a is None:
        return np.zeros((0, nv))
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 1 and arr.size == 0:
        return np.zeros((0, nv))
    if arr.ndim != 2 or arr.shape[1] != nv:
        raise AdmmError(f'{name} must have shape (rows, {nv}), got {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise AdmmError(f'{name} contains NaN or inf')
    return arr


def _as_1d(a, rows: int, name: str) -> np.ndarray:
    if a is None:
        arr = np.zeros(0)
    else:
        arr = np.asarray(a, dtype=float).reshape(-1)
    if arr.shape != (rows,):
        raise AdmmError(f'{name} must have shape ({rows},), got {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise AdmmError(f'{name} contains NaN or inf')
    return arr


@dataclass
class LocalProblem:
    """One agent's share of the centralised problem (4.3)-(4.4), quadratic cost (4.18).

    ``J_i(x) = ||D x + f||^2`` subject to ``A x = b`` and ``G x <= h``.

    Parameters
    ----------
    nv : int
        Length of the global vector.
    D : ndarray, shape (q, nv)
    f : ndarray, shape (q,)
    A : ndarray, shape (a, nv), optional
    b : ndarray, shape (a,), optional
    G : ndarray, shape (g, nv), optional
    h : ndarray, shape (g,), optional
    labels : list of str, optional
        One label per equality row then per inequality row (for logs and status).
    h_safe : ndarray, shape (g,), optional
        Bounds ``G x <= h_safe`` (at least ``h``) that an applied motion must keep: barrier rows
        at the limit itself rather than at the buffered level (:func:`admm_node.control.
        barrier_rows`); default ``h``.
    """

    nv: int
    D: np.ndarray
    f: np.ndarray
    A: np.ndarray = None
    b: np.ndarray = None
    G: np.ndarray = None
    h: np.ndarray = None
    labels: list = field(default_factory=list)
    h_safe: np.ndarray = None

    def __post_init__(self) -> None:
        nv = int(self.nv)
        if nv <= 0:
            raise AdmmError(f'nv must be positive, got {nv}')
        self.nv = nv
        self.D = _as_2d(self.D, nv, 'D')
        self.f = _as_1d(self.f, self.D.shape[0], 'f')
        self.A = _as_2d(self.A, nv, 'A')
        self.b = _as_1d(self.b, self.A.shape[0], 'b')
        self.G = _as_2d(self.G, nv, 'G')
        self.h = _as_1d(self.h, self.G.shape[0], 'h')
        self.h_safe = (self.h.copy() if self.h_safe is None
                       else np.maximum(_as_1d(self.h_safe, self.G.shape[0], 'h_safe'), self.h))

    @property
    def has_inequalities(self) -> bool:
        return self.G.shape[0] > 0

    def cost(self, x: np.ndarray) -> float:
        """``||D x + f||^2``; ``x`` shape (nv,) or (k, nv) (returns shape (k,))."""
        res = np.asarray(x) @ self.D.T + self.f
        return np.sum(res * res, axis=-1)

    def gradient(self, x: np.ndarray) -> np.ndarray:
        """``2 D^T (D x + f)``, shape (nv,)."""
        return 2.0 * self.D.T @ (self.D @ x + self.f)


def constraint_violation(problem: LocalProblem, x: np.ndarray) -> float:
    """Largest violation of the agent's equalities and inequalities at ``x`` (shape (nv,))."""
    v = 0.0
    if problem.A.shape[0]:
        v = max(v, float(np.max(np.abs(problem.A @ x - problem.b))))
    if problem.G.shape[0]:
        v = max(v, float(np.max(np.maximum(problem.G @ x - problem.h, 0.0))))
    return v


@dataclass(frozen=True)
class AdmmParams:
    """Hyperparameters and stopping rule of consensus ADMM (sec. 4.3.2).

    Attributes
    ----------
    alpha_p : float
        Consensus penalty/step (eqs. 4.15, 4.17).
    alpha_r : float
        Local-constraint penalty/step (eqs. 4.16, 4.17).
    iterations : int
        Fixed iteration budget (the dissertation's stopping rule).
    eps_primal, eps_dual, eps_constraint : float
        Residual-based stopping: stop early once every agent's residuals are below these
        (0 disables residual stopping).
    qp_eps, qp_max_iter : float, int
        OSQP tolerance and iteration cap of the inequality-constrained local step.
    qp_method : {'dual', 'osqp'}
        Inequality-constrained local step: exact dual active set (:class:`DualQpStep`) or OSQP.
    """

    alpha_p: float = 1.0
    alpha_r: float = 1.0
    iterations: int = 200
    eps_primal: float = 0.0
    eps_dual: float = 0.0
    eps_constraint: float = 0.0
    qp_eps: float = 1e-9
    qp_max_iter: int = 20000
    qp_method: str = 'dual'

    def __post_init__(self) -> None:
        if self.qp_method not in ('dual', 'osqp'):
            raise AdmmError(f"qp_method must be 'dual' or 'osqp', got {self.qp_method!r}")
        for name in ('alpha_p', 'alpha_r'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise AdmmError(f'{name} must be a positive finite number, got {v}')
        if int(self.iterations) < 0:
            raise AdmmError(f'iterations must be >= 0, got {self.iterations}')
        for name in ('eps_primal', 'eps_dual', 'eps_constraint'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise AdmmError(f'{name} must be >= 0, got {v}')

    @property
    def residual_stopping(self) -> bool:
        return self.eps_primal > 0 or self.eps_dual > 0 or self.eps_constraint > 0

    def converged(self, primal: float, dual: float, constraint: float) -> bool:
        """Residual test of one agent (False when residual stopping is disabled)."""
        if not self.residual_stopping:
            return False
        return (primal <= self.eps_primal and dual <= self.eps_dual
                and constraint <= self.eps_constraint)


_ONE = np.ones(1)


def affine_x_blocks(M_inv: np.ndarray, A: np.ndarray, b: np.ndarray, c: np.ndarray,
                    alpha_p: float, alpha_r: float) -> tuple:
    """Blocks of the closed-form local step (4.17) with 4.15 and 4.16 substituted::

        x' = xx x + xp p + xr r + xn sum_j x_j + x1

    ``xx = -alpha_r M^-1 A^T A``, ``xp = -M^-1``, ``xr = -M^-1 A^T``, ``xn = 2 alpha_p M^-1``,
    ``x1 = M^-1 (c + alpha_r A^T b)`` (``c``: :func:`local_rhs_constant`); shapes (nv, nv),
    (nv, nv), (nv, m), (nv, nv), (nv,). Shared by :meth:`Agent.fast_step` and the in-process
    harness's global map.
    """
    MiAT = M_inv @ A.T
    return (-alpha_r * MiAT @ A, -M_inv, -MiAT, 2.0 * alpha_p * M_inv,
            M_inv @ (c + alpha_r * A.T @ b))


def local_step_matrix(problem: LocalProblem, degree: int, params: AdmmParams) -> np.ndarray:
    """``M_i = 2 D^T D + 2 alpha_r A^T A + 2 alpha_p d_i I`` (corrected eq. 4.20), shape
    (nv, nv)."""
    nv = problem.nv
    return (2.0 * problem.D.T @ problem.D + 2.0 * params.alpha_r * problem.A.T @ problem.A
            + 2.0 * params.alpha_p * degree * np.eye(nv))


def local_rhs_constant(problem: LocalProblem, params: AdmmParams) -> np.ndarray:
    """Constant part of the right-hand side of the local step: ``-2 D^T f + 2 alpha_r A^T b``."""
    return -2.0 * problem.D.T @ problem.f + 2.0 * params.alpha_r * problem.A.T @ problem.b


class QpStep:
    """OSQP solve of ``min 1/2 x^T M x - rhs^T x  s.t.  G x <= h`` (set up once, warm-started).

    The inequality-constrained local step of eq. 4.17 (beyond the dissertation): ``M`` is the
    local step matrix, ``rhs`` the right-hand side of the closed form. ``eps`` / ``max_iter`` are
    OSQP's absolute and relative tolerance and iteration cap.
    """

    def __init__(self, M: np.ndarray, G: np.ndarray, h: np.ndarray,
                 eps: float = 1e-9, max_iter: int = 20000) -> None:
        import osqp
        from scipy import sparse
        if not (np.all(np.isfinite(M)) and np.all(np.isfinite(G)) and np.all(np.isfinite(h))):
            raise AdmmError('local QP step: non-finite M, G or h')
        self._solver = osqp.OSQP()
        self._solver.setup(
            P=sparse.csc_matrix(np.triu(M)), q=np.zeros(M.shape[0]),
            A=sparse.csc_matrix(G), l=np.full(G.shape[0], -np.inf), u=np.asarray(h, float),
            eps_abs=eps, eps_rel=eps, max_iter=max_iter, polishing=False, verbose=False,
            warm_starting=True)
        self.last_status = ''

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        self._solver.update(q=-rhs)
        res = self._solver.solve(raise_error=False)
        self.last_status = str(res.info.status)
        if res.x is None or not np.all(np.isfinite(res.x)):
            raise AdmmError(f'local QP step failed: {res.info.status}')
        return np.asarray(res.x, dtype=float)


class DualQpStep:
    """Exact solve of ``min 1/2 x^T M x - rhs^T x  s.t.  G x <= h`` through its dual.

    With ``x(lam) = M^-1 (rhs - G^T lam)`` the dual is ``min_{lam >= 0} 1/2 lam^T Q lam - c^T lam``,
    ``Q = G M^-1 G^T``, ``c = G M^-1 rhs - h``; with the Cholesky factor ``Q + delta I = L L^T``
    it is the non-negative least-squares problem ``min_{lam >= 0} ||L^T lam - L^-1 c||^2``, which
    the Lawson-Hanson active-set method (scipy.optimize.nnls) solves exactly in a few steps for the
    handful of barrier rows a local step has. ``delta`` (1e-12 of the trace) keeps ``Q``
    definite when rows are dependent; it shifts the solution by about ``delta * lam``.
    ``M^-1`` is the agent's cached inverse; everything but ``c`` is set up once per problem.
    """

    def __init__(self, M_inv: np.ndarray, G: np.ndarray, h: np.ndarray) -> None:
        from scipy.linalg import cho_factor
        if not (np.all(np.isfinite(M_inv)) and np.all(np.isfinite(G)) and np.all(np.isfinite(h))):
            raise AdmmError('local QP step: non-finite M, G or h')
        self._M_inv = M_inv
        self._G = np.asarray(G, dtype=float)
        self._h = np.asarray(h, dtype=float)
        self._GMi = self._G @ M_inv                      # (g, nv)
        Q = self._GMi @ self._G.T
        Q = 0.5 * (Q + Q.T)
        delta = 1e-12 * max(float(np.trace(Q)), 1e-300)
        self._cho = cho_factor(Q + delta * np.eye(Q.shape[0]), lower=True)
        self._Lt = np.tril(self._cho[0]).T               # L^T
        self.last_status = ''

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        from scipy.linalg import solve_triangular
        from scipy.optimize import nnls
        x_free = self._M_inv @ rhs
        c = self._G @ x_free - self._h
        if np.all(c <= 0.0):                             # the unconstrained minimiser is feasible
            self.last_status = 'solved'
            return x_free
        b = solve_triangular(self._cho[0], c, lower=True)
        lam, _ = nnls(self._Lt, b, maxiter=50 * max(1, len(c)))
        x = x_free - self._GMi.T @ lam
        viol = float(np.max(self._G @ x - self._h))
        self.last_status = 'solved' if viol <= 1e-9 * (1.0 + float(np.max(np.abs(self._h)))) \
            else f'inaccurate (violation {viol:.2e})'
        if not np.all(np.isfinite(x)):
            raise AdmmError('local QP step failed: non-finite solution')
        return x


@dataclass
class StepResult:
    """Residuals of one agent after one iteration."""

    primal: float
    dual: float
    constraint: float
    converged: bool


class Agent:
    """One consensus-ADMM agent (eqs. 4.15-4.17) with a quadratic local cost.

    Parameters
    ----------
    problem : LocalProblem
        The agent's local cost and constraints.
    degree : int
        Number of neighbours ``d_i`` in the communication graph (>= 1).
    params : AdmmParams
    x0 : ndarray, shape (nv,), optional
        Initial local copy (default zeros).
    local_solver : callable, optional
        Replaces the closed-form/QP local step for a cost with a nonlinear part ``J_nl``:
        ``local_solver(agent, x_start, rhs) -> x_new`` must return
        ``argmin_x J_nl(x) + 1/2 x^T M_i x - rhs^T x`` with ``M_i = agent.M`` (the quadratic part
        of 4.17 and of ``||D x + f||^2``). Used for the distance problem (eq. 4.22), see
        :mod:`admm_node.estimation`.

    Notes
    -----
    Public API of a control loop (used by roller_node and the vertex node):

    - warm start: :meth:`warm_start` / :meth:`set_problem` swap in the next cycle's problem and
      keep ``x``, ``p`` and (when the number of equality rows is unchanged) ``r``; :meth:`reset`
      starts cold; ``x`` may be assigned (e.g. a prediction of the next estimate);
    - :meth:`step`: one checked iteration with residuals; :meth:`fast_step`: the same iteration
      without input checks and residuals (the caller validated its inputs at the boundary);
    - :meth:`local_step`: the local minimisation of eq. 4.17 alone (closed form, OSQP QP step
      when :attr:`has_qp`, or the custom ``local_solver``).
    """

    def __init__(self, problem: LocalProblem, degree: int, params: AdmmParams,
                 x0: Optional[np.ndarray] = None,
                 local_solver: Optional[Callable] = None) -> None:
        if int(degree) < 1:
            raise AdmmError(f'an agent needs at least one neighbour, got degree {degree}')
        self.degree = int(degree)
        self.params = params
        self.local_solver = local_solver
        self.problem: LocalProblem = None  # type: ignore[assignment]
        self.x = np.zeros(problem.nv)
        self.p = np.zeros(problem.nv)
        self.r = np.zeros(problem.A.shape[0])
        self.iteration = 0
        self.set_problem(problem)
        if x0 is not None:
            self.x = np.array(x0, dtype=float).reshape(problem.nv)

    # -- problem management -------------------------------------------------------------------
    def set_problem(self, problem: LocalProblem) -> None:
        """Install a (new) local problem; keeps x and p (warm start), and r if shapes match."""
        if self.problem is not None and problem.nv != self.problem.nv:
            raise AdmmError(f'problem size changed from {self.problem.nv} to {problem.nv}')
        if self.r.shape[0] != problem.A.shape[0]:
            self.r = np.zeros(problem.A.shape[0])
        self.problem = problem
        M = local_step_matrix(problem, self.degree, self.params)
        self._M = M
        self._M_inv = np.linalg.inv(M)       # once per problem (M is SPD: 2 alpha_p d I > 0)
        self._c = local_rhs_constant(problem, self.params)
        if not problem.has_inequalities:
            self._qp = None
        elif self.params.qp_method == 'dual':
            self._qp = DualQpStep(self._M_inv, problem.G, problem.h)
        else:
            self._qp = QpStep(M, problem.G, problem.h, eps=self.params.qp_eps,
                              max_iter=self.params.qp_max_iter)
        # the fused map of fast_step, built at its first call for this problem (agents stepped
        # only with step(), e.g. by the harness, never need it)
        self._fusable = self._qp is None and self.local_solver is None
        self._F = None
        self.iteration = 0

    def _fused_map(self) -> np.ndarray:
        """The closed-form iteration (4.15)-(4.17) as one affine map, shape (2 nv + m, 2 nv + m +
        d nv + 1): ``[x'; p'; r'] = F [x; p; r; x_1; ...; x_d; 1]`` (neighbour rows stacked).

        Substituting 4.15 and 4.16 into the right-hand side of 4.17 (the ``alpha_p d x`` terms
        cancel)::

            x' = M^-1 (c + alpha_r A^T b) - M^-1 p - M^-1 A^T r - alpha_r M^-1 A^T A x
                 + 2 alpha_p M^-1 sum_j x_j
            p' = p + alpha_p d x - alpha_p sum_j x_j
            r' = r + alpha_r A x - alpha_r b

        with ``c`` the constant of the closed form (:func:`local_rhs_constant`).
        """
        pr, a_p, a_r, d = self.problem, self.params.alpha_p, self.params.alpha_r, self.degree
        nv, m, A = pr.nv, pr.A.shape[0], pr.A
        xx, xp, xr, xn, x1 = affine_x_blocks(self._M_inv, A, pr.b, self._c, a_p, a_r)
        I = np.eye(nv)
        F = np.zeros((2 * nv + m, 2 * nv + m + d * nv + 1))
        X0, P0, R0, N0 = 0, nv, 2 * nv, 2 * nv + m            # column blocks
        F[:nv, X0:P0], F[:nv, P0:R0], F[:nv, R0:N0], F[:nv, -1] = xx, xp, xr, x1
        F[nv:2 * nv, X0:P0] = a_p * d * I                      # (4.15)
        F[nv:2 * nv, P0:R0] = I
        F[2 * nv:, X0:P0] = a_r * A                            # (4.16)
        F[2 * nv:, R0:N0] = np.eye(m)
        F[2 * nv:, -1] = -a_r * pr.b
        for j in range(d):
            cols = slice(N0 + j * nv, N0 + (j + 1) * nv)
            F[:nv, cols] = xn
            F[nv:2 * nv, cols] = -a_p * I
        return F

    def warm_start(self, problem: LocalProblem, x: Optional[np.ndarray] = None) -> None:
        """Install the next cycle's problem keeping the multipliers (and ``x``, unless given)."""
        self.set_problem(problem)
        if x is not None:
            self.x = np.array(x, dtype=float).reshape(problem.nv)

    @property
    def has_qp(self) -> bool:
        """True when the local step is an OSQP QP (the problem has inequality rows)."""
        return self._qp is not None

    @property
    def qp_status(self) -> str:
        """OSQP status of the last QP local step ('' before the first one or without a QP)."""
        return self._qp.last_status if self._qp is not None else ''

    @property
    def M(self) -> np.ndarray:
        """The local step matrix ``M_i`` (corrected eq. 4.20), shape (nv, nv)."""
        return self._M

    def reset(self, x0: Optional[np.ndarray] = None) -> None:
        """Cold start: zero multipliers, local copy ``x0`` (default zeros)."""
        nv = self.problem.nv
        self.x = np.zeros(nv) if x0 is None else np.array(x0, dtype=float).reshape(nv)
        self.p = np.zeros(nv)
        self.r = np.zeros(self.problem.A.shape[0])
        self.iteration = 0

    # -- one iteration ------------------------------------------------------------------------
    def step(self, x_neighbours: np.ndarray) -> StepResult:
        """One ADMM iteration from the neighbours' vectors of the same (previous) iteration.

        Parameters
        ----------
        x_neighbours : ndarray, shape (d_i, nv)
            ``x_j^k`` of every neighbour ``j`` (any order).

        Returns
        -------
        StepResult
            Residuals: primal ``||x_i^k - mean_j x_j^k||`` (before the update), dual
            ``alpha_p d_i ||x_i^{k+1} - x_i^k||``, constraint violation at ``x_i^{k+1}``.
        """
        X = np.asarray(x_neighbours, dtype=float)
        nv = self.problem.nv
        if X.shape != (self.degree, nv):
            raise AdmmError(f'expected neighbour vectors of shape ({self.degree}, {nv}), '
                            f'got {X.shape}')
        if not np.all(np.isfinite(X)):
            raise AdmmError('a neighbour vector contains NaN or inf')
        a_p, a_r = self.params.alpha_p, self.params.alpha_r
        d = self.degree
        x_old = self.x
        nbr_sum = X.sum(axis=0)
        primal = float(np.linalg.norm(x_old - nbr_sum / d))
        self.p = self.p + a_p * (d * x_old - nbr_sum)                              # (4.15)
        if self.r.size:
            self.r = self.r + a_r * (self.problem.A @ x_old - self.problem.b)      # (4.16)
        rhs = (self._c - self.p - self.problem.A.T @ self.r
               + a_p * (d * x_old + nbr_sum))                                      # (4.17)
        x_new = self.local_step(rhs, x_old)
        self.x = x_new
        self.iteration += 1
        dual = float(a_p * d * np.linalg.norm(x_new - x_old))
        cons = constraint_violation(self.problem, x_new)
        return StepResult(primal, dual, cons, self.params.converged(primal, dual, cons))

    def local_step(self, rhs: np.ndarray, x_start: Optional[np.ndarray] = None) -> np.ndarray:
        """``argmin_x 1/2 x^T M_i x - rhs^T x`` [s.t. ``G_i x <= h_i``]: the local step of 4.17.

        Closed form ``M_i^{-1} rhs`` (cached inverse), the OSQP QP step when the problem has
        inequality rows, or ``local_solver(agent, x_start, rhs)`` when one was given.
        ``rhs`` has shape (nv,); returns shape (nv,).
        """
        if self.local_solver is not None:
            return self.local_solver(self, self.x if x_start is None else x_start, rhs)
        if self._qp is not None:
            return self._qp.solve(rhs)
        return self._M_inv @ rhs

    def fast_step(self, x_neighbours: np.ndarray) -> np.ndarray:
        """:meth:`step` without input checks and residuals; returns the new ``x`` (a view).

        The same iteration (4.15)-(4.17), for control loops that validate their inputs at the
        message boundary and measure agreement themselves. With the closed-form local step it is
        one matrix-vector product with the fused affine map (:meth:`_fused_map`; equal to
        :meth:`step` up to rounding, about 1e-15 relative): two numpy calls instead of a dozen,
        which matters more than the flops inside a busy 12-process round. With the OSQP step or
        a ``local_solver`` the multipliers are updated as in :meth:`step`.
        ``x_neighbours`` has shape (d_i, nv), C-contiguous float64.
        """
        if self._fusable:
            F = self._F
            if F is None:
                F = self._F = self._fused_map()
            nv = self.problem.nv
            s = F @ np.concatenate((self.x, self.p, self.r, x_neighbours.reshape(-1), _ONE))
            self.x, self.p, self.r = s[:nv], s[nv:2 * nv], s[2 * nv:]
            self.iteration += 1
            return self.x
        a_p, a_r, d = self.params.alpha_p, self.params.alpha_r, self.degree
        x_old = self.x
        nbr_sum = x_neighbours.sum(axis=0)
        self.p = self.p + a_p * (d * x_old - nbr_sum)                              # (4.15)
        if self.r.size:
            A = self.problem.A
            self.r = self.r + a_r * (A @ x_old - self.problem.b)                   # (4.16)
            rhs = self._c - self.p - A.T @ self.r + a_p * (d * x_old + nbr_sum)    # (4.17)
        else:
            rhs = self._c - self.p + a_p * (d * x_old + nbr_sum)
        self.x = self.local_step(rhs, x_old)
        self.iteration += 1
        return self.x

    def local_objective(self, x: np.ndarray, x_prev: np.ndarray, nbr_sum: np.ndarray) -> float:
        """The objective of eq. 4.17 at ``x`` with the current multipliers (for tests)."""
        a_p, a_r = self.params.alpha_p, self.params.alpha_r
        pr = self.problem
        # sum_j ||x - (x_prev + x_j)/2||^2 written with the neighbour sum only up to a constant
        # that does not depend on x: d ||x||^2 - x^T (d x_prev + nbr_sum)
        cons = pr.A @ x - pr.b
        return float(pr.cost(x) + self.p @ x + self.r @ cons
                     + a_p * (self.degree * x @ x - x @ (self.degree * x_prev + nbr_sum))
                     + a_r * cons @ cons)


def neighbour_block(xs: Sequence[np.ndarray]) -> np.ndarray:
    """Stack neighbour vectors into shape (d, nv)."""
    return np.vstack([np.asarray(v, dtype=float).reshape(1, -1) for v in xs])
