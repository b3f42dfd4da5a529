"""Sequential quadratic programming (SQP) with dense active-set (DAQP) or OSQP subproblems.

Solves small dense nonlinear programs of the form

    min_z  f(z)
    s.t.   lin_lower <= A_lin z <= lin_upper        (fixed linear rows, e.g. eq. 2.24, 2.25)
           c_lower   <= c(z)    <= c_upper          (nonlinear rows with analytic
                                                    Jacobian, eq. 2.26)

Each iteration linearises ``c`` at the iterate ``z_k`` and solves the quadratic subproblem

    min_p  1/2 p^T B_k p + g_k^T p
    s.t.   lin_lower - A_lin z_k <= A_lin p <= lin_upper - A_lin z_k
           c_lower - c(z_k)      <= J_k p   <= c_upper - c(z_k)
           -Delta <= p <= Delta                      (box trust region)

with DAQP (:mod:`truss_planner.dense_qp`, the default: a dual active-set method, exact on its
active set whatever the conditioning of the rows) or OSQP (``SQPSettings.qp_solver``). The OSQP
problem is set up once per problem structure (dense sparsity pattern, so the matrices can be
updated in place) and every subproblem, in the same solve and in later solves, is warm-started
from the previous primal-dual solution. Either way a subproblem is first tried on the active set
of the last one. When a linearisation is inconsistent (the
subproblem is infeasible) the step comes from the elastic subproblem of Fletcher's Sl1QP (the
nonlinear rows relaxed by penalised slacks). Globalisation: backtracking line search on
the l1 exact penalty merit ``phi(z) = f(z) + nu * v(z)`` with ``v`` the total constraint
violation and ``nu`` above the largest multiplier; a rejected full step first gets a second-order
correction (the subproblem re-solved with the constraints shifted by their curvature residual)
against the Maratos effect.

Every solve returns a status; ``'solved'`` only when the final iterate satisfies every constraint
within ``feas_tol`` *and* the step has converged. Anything else (an infeasible subproblem, the
iteration limit, a stalled line search at an infeasible point) is reported as such.

Notation
--------
z       (n,) decision variables
f, g, B objective value, gradient (n,), positive semi-definite Hessian model (n, n)
c, J    (p,) nonlinear constraint values and Jacobian (p, n)
p       (n,) SQP step; y the OSQP multipliers
nu      l1 penalty parameter of the merit function
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from collections.abc import Callable

import numpy as np
import osqp
import scipy.sparse as sp
from scipy.linalg.lapack import dpotrf as _dpotrf

from . import dense_qp

__all__ = ['QP_SOLVERS', 'SQPSettings', 'SQPResult', 'SQPSolver', 'constraint_violation']

_INF = 1e30
#: Subproblem solvers of :class:`SQPSolver` (``SQPSettings.qp_solver``).
QP_SOLVERS = ('daqp', 'osqp')
_INFEASIBLE = {'primal infeasible', 'primal infeasible inaccurate'}
_USABLE = {'solved', 'solved inaccurate'}

ObjectiveFn = Callable[[np.ndarray], tuple[float, np.ndarray, np.ndarray]]
ConstraintFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class SQPSettings:
    """Settings of :class:`SQPSolver`.

    Attributes
    ----------
    max_iter : int
        SQP iterations per solve.
    step_tol : float
        Converged when ``||p||_inf <= step_tol`` (and feasible).
    feas_tol : float
        Largest constraint violation accepted at a solution.
    trust_radius : float
        Largest half width ``Delta`` of the box trust region on each step component (halved
        towards the accepted step after a damped line search, doubled back after full steps).
    hessian_reg : float
        Eigenvalue floor of B relative to its largest eigenvalue (keeps every subproblem
        strictly convex; an indefinite Hessian model is clipped).
    qp_eps : float
        OSQP ``eps_abs`` and ``eps_rel`` (the polished solution is exact on its active set).
    qp_max_iter : int
        OSQP ADMM iteration limit per subproblem.
    max_backtracks : int
        Line-search halvings before the step is declared stalled.
    obj_tol : float
        Also converged at a feasible iterate whose subproblem predicts an objective decrease below
        ``obj_tol * (1 + |f|)`` (slow creeping along curved active constraints).
    kkt_tol : float
        When positive, also converged right after a full (undamped, uncorrected) step to a
        feasible point where the subproblem's multipliers satisfy the first-order conditions of
        the nonlinear problem: ``||g + A_lin^T y_lin + J^T y_c||_inf <= kkt_tol`` (trust rows
        excluded, so an active trust box never passes) and complementarity
        ``|y_i| * distance of row i to its bound <= kkt_tol``. Saves the confirming subproblem
        whose only purpose is to return a step below ``step_tol``.
    qp_solver : {'daqp', 'osqp'}
        Subproblem solver: DAQP's dense dual active-set method (:mod:`truss_planner.dense_qp`;
        exact on its active set, a few dozen pivots whatever the conditioning of the rows) or
        OSQP (ADMM, warm-started, polished; thousands of iterations per subproblem when a
        rigidity row near its limit makes the rows badly scaled).
    reuse_active_set : bool
        Before calling the QP solver, solve the subproblem's KKT system on the active set of the
        last exact (DAQP or polished OSQP) solution (equalities always included) and accept
        that point only when it is primal feasible for every row and its multipliers have the
        right signs: then it *is* the unique optimum of the strictly convex subproblem.
        Otherwise (or when the KKT matrix is singular) the QP solver solves it, and its active
        set is remembered.
    """

    max_iter: int = 30
    step_tol: float = 1e-9
    feas_tol: float = 1e-9
    trust_radius: float = 1.0
    hessian_reg: float = 1e-9
    qp_eps: float = 1e-4
    qp_max_iter: int = 4000
    max_backtracks: int = 12
    obj_tol: float = 1e-9
    kkt_tol: float = 0.0
    qp_solver: str = 'daqp'
    reuse_active_set: bool = True

    def __post_init__(self) -> None:
        if self.qp_solver not in QP_SOLVERS:
            raise ValueError(f"qp_solver must be one of {QP_SOLVERS}, got {self.qp_solver!r}")


@dataclass
class SQPResult:
    """Outcome of one SQP solve.

    Attributes
    ----------
    z : ndarray, shape (n,)
        Final iterate.
    status : str
        ``'solved'``; ``'infeasible'`` (the linear rows admit no step, or the elastic SQP
        converged to a point that still violates the constraints: locally infeasible);
        ``'max_iter'``; ``'stalled'`` (no merit decrease possible at an infeasible point).
    success : bool
        ``status == 'solved'``.
    f : float
        Objective at ``z``.
    max_violation : float
        Largest constraint violation at ``z`` (linear and nonlinear rows).
    iterations : int
        SQP iterations.
    qp_iterations : int
        Total OSQP ADMM iterations.
    solve_time : float
        Wall time of the solve [s].
    y_nonlinear : ndarray, shape (p,)
        Multipliers of the nonlinear rows from the last subproblem.
    c : ndarray, shape (p,)
        Nonlinear row values at ``z``.
    message : str
        Human-readable detail.
    """

    z: np.ndarray
    status: str
    f: float
    max_violation: float
    iterations: int
    qp_iterations: int
    solve_time: float
    y_nonlinear: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    message: str = ''
    c: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))

    @property
    def success(self) -> bool:
        return self.status == 'solved'


class _QPOut:
    """What the SQP needs from one OSQP solve (read straight from the C extension: the Python
    wrapper's result namespace costs more than solving these small subproblems)."""

    __slots__ = ('x', 'y', 'status', 'status_polish', 'iter')

    def __init__(self, ext) -> None:
        info = ext.info
        self.status = info.status
        self.status_polish = int(info.status_polish)
        self.iter = int(info.iter)
        self.x = np.array(ext.solution.x, dtype=float)
        self.y = np.array(ext.solution.y, dtype=float)


class _KKTOut:
    """A subproblem solution from the remembered active set (same fields as :class:`_QPOut`)."""

    __slots__ = ('x', 'y', 'status', 'status_polish', 'iter')

    def __init__(self, x: np.ndarray, y: np.ndarray) -> None:
        self.x, self.y = x, y
        self.status, self.status_polish, self.iter = 'solved', 1, 0


def _fast_solve(solver: osqp.OSQP, q, l, u, Px, Ax) -> _QPOut:
    ext = solver._solver
    ext.update_data_vec(q=q, l=l, u=u)
    ext.update_data_mat(P_x=Px, P_i=None, A_x=Ax, A_i=None)
    ext.solve()
    return _QPOut(ext)


def _psd(B: np.ndarray, reg: float) -> np.ndarray:
    """Symmetric positive definite version of ``B``: eigenvalues clipped at ``reg`` (relative to
    the largest one) so every subproblem is strictly convex."""
    if _dpotrf(B, lower=1, clean=0, overwrite_a=0)[1] == 0:
        return B                         # positive definite (the usual case): keep it as it is
    B = 0.5 * (B + B.T)
    lam, V = np.linalg.eigh(B)
    floor = reg * max(1.0, float(np.abs(lam).max(initial=0.0)))
    if lam[0] >= floor:
        return B
    return (V * np.maximum(lam, floor)) @ V.T


def constraint_violation(values: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Elementwise violation ``max(0, lower - v, v - upper)``; shape of ``values``."""
    out = np.maximum(lower - values, values - upper)
    np.maximum(out, 0.0, out=out)
    return out


class SQPSolver:
    """SQP for a fixed problem structure; the OSQP workspace persists across solves (warm start).

    Parameters
    ----------
    n : int
        Number of variables.
    n_nonlinear : int
        Number of nonlinear constraint rows ``p``.
    A_lin : ndarray, shape (q, n)
        Fixed linear constraint rows (may have zero rows).
    lin_lower, lin_upper : ndarray, shape (q,)
        Their bounds (``-inf``/``inf`` allowed; equal for an equality).
    settings : SQPSettings, optional
    """

    def __init__(self, n: int, n_nonlinear: int, A_lin: np.ndarray | None = None,
                 lin_lower: np.ndarray | None = None, lin_upper: np.ndarray | None = None,
                 settings: SQPSettings | None = None) -> None:
        self.n = int(n)
        self.p = int(n_nonlinear)
        self.settings = settings or SQPSettings()
        A_lin = np.zeros((0, n)) if A_lin is None else np.asarray(A_lin, dtype=float).reshape(-1, n)
        self.q = A_lin.shape[0]
        self.A_lin = A_lin
        self.lin_lower = (np.full(self.q, -np.inf) if lin_lower is None
                          else np.asarray(lin_lower, float).copy())
        self.lin_upper = (np.full(self.q, np.inf) if lin_upper is None
                          else np.asarray(lin_upper, float).copy())
        if self.lin_lower.shape != (self.q,) or self.lin_upper.shape != (self.q,):
            raise ValueError(f'lin_lower/lin_upper must have shape ({self.q},)')
        self._triu = np.triu_indices(n)
        # CSC column-major order of the upper triangle: column j holds rows 0..j
        cols = np.concatenate([np.full(j + 1, j) for j in range(n)])
        rows = np.concatenate([np.arange(j + 1) for j in range(n)])
        self._P_rows, self._P_cols = rows, cols
        P_pattern = sp.csc_matrix((np.ones(rows.size), (rows, cols)), shape=(n, n))
        P_pattern.sort_indices()
        self._P_indptr, self._P_indices = P_pattern.indptr.copy(), P_pattern.indices.copy()
        # A = [A_lin; J; I]: dense pattern for the first q+p rows, diagonal for the trust rows
        qp = self.q + self.p
        self.m = qp + n
        indices = np.concatenate([np.concatenate([np.arange(qp), [qp + j]]) for j in range(n)])
        indptr = np.arange(n + 1) * (qp + 1)
        self._A_indices, self._A_indptr = indices.astype(np.int64), indptr.astype(np.int64)
        self._A_buf = np.vstack([A_lin, np.zeros((self.p, n)), np.ones((1, n))])
        self._A_full = np.vstack([A_lin, np.zeros((self.p, n)), np.eye(n)])    # [A_lin; J; I]
        self._A_dense = np.vstack([A_lin, np.zeros((self.p, n))])              # [A_lin; J]
        self._active: np.ndarray | None = None       # rows active in the last polished solution
        self.active_set_hits = 0
        self.polish_rescues = 0
        self._solver: osqp.OSQP | None = None
        self._esolver: osqp.OSQP | None = None
        self.elastic_steps = 0
        self.soc_steps = 0
        self.linear_restorations = 0  # starts moved onto the linear rows (_onto_linear_rows)
        self.setups = 0
        self.refinements = 0

    # -- OSQP plumbing ------------------------------------------------------------------------
    def _P_data(self, B: np.ndarray) -> np.ndarray:
        return B[self._P_rows, self._P_cols]

    def _A_data(self, J: np.ndarray) -> np.ndarray:
        M = self._A_buf                  # [A_lin; J; 1]: the fixed rows stay, J is copied in
        M[self.q:self.q + self.p] = J
        return M.T.flatten()             # column-major data of the dense pattern

    def _active_set_qp(self, B: np.ndarray, g: np.ndarray, J: np.ndarray, l: np.ndarray,
                       u: np.ndarray):
        """The subproblem solved on the remembered active set, or None when that point is not
        its optimum (KKT conditions of the strictly convex QP checked on every row; compiled,
        :func:`truss_planner.greedy_kernels.active_set_qp`)."""
        from .greedy_kernels import active_set_qp

        A = self._A_full
        A[self.q:self.q + self.p] = J
        ok, p, y = active_set_qp(B, g, A, l, u, self._active, _INF)
        return _KKTOut(p, y) if ok else None

    def _onto_linear_rows(self, z: np.ndarray,
                          bounds: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
        """The nearest point to ``z`` that satisfies the linear rows and ``bounds`` (one QP,
        ``min ||p||^2``), or ``z`` itself when it does already or no such point exists.

        Starting there, every SQP step keeps the linear rows: each subproblem enforces them at
        ``z + p`` and they hold at ``z``, so they hold along the whole (damped) step. Starting
        outside them (a greedy step's centre-of-mass target is a linear row the previous
        configuration misses by ``com_step``), a step damped by the line search leaves part of
        the way to go, and the trust region shrunk after it can exclude the rest: the subproblem
        then reported infeasible on a problem with a feasible point at hand.
        """
        if not self.q:
            return z
        Az = self.A_lin @ z
        tol = self.settings.feas_tol
        if np.all(Az >= self.lin_lower - tol) and np.all(Az <= self.lin_upper + tol):
            return z
        if bounds is None:
            tl, tu = np.full(self.n, -_INF), np.full(self.n, _INF)
        else:
            tl, tu = bounds[0] - z, bounds[1] - z
        l = np.concatenate([np.maximum(self.lin_lower - Az, -_INF), np.full(self.p, -_INF), tl])
        u = np.concatenate([np.minimum(self.lin_upper - Az, _INF), np.full(self.p, _INF), tu])
        res = self._solve_qp(np.eye(self.n), np.zeros(self.n), np.zeros((self.p, self.n)), l, u)
        self._active = None              # not the active set of the problem's own subproblems
        self.linear_restorations += 1
        if res.status not in _USABLE or res.x is None or not np.isfinite(res.x).all():
            return z                     # the main loop reports the linear rows infeasible
        return z + np.asarray(res.x, dtype=float)

    def _qp(self, B: np.ndarray, g: np.ndarray, J: np.ndarray, l: np.ndarray, u: np.ndarray):
        if self.settings.reuse_active_set and self._active is not None:
            out = self._active_set_qp(B, g, J, l, u)
            if out is not None:
                self.active_set_hits += 1
                return out
        res = self._solve_qp(B, g, J, l, u)
        if res.status_polish == 1 and res.status in _USABLE and np.isfinite(res.y).all():
            self._active = np.sign(res.y) * (res.y != 0.0)
        else:
            self._active = None
        return res

    def _solve_qp(self, B: np.ndarray, g: np.ndarray, J: np.ndarray, l: np.ndarray,
                  u: np.ndarray):
        if self.settings.qp_solver == 'daqp':
            A = self._A_dense                # [A_lin; J]: the fixed rows stay, J is copied in
            A[self.q:] = J
            return dense_qp.subproblem(B, g, A, l, u, iter_limit=self.settings.qp_max_iter)
        return self._osqp(B, g, J, l, u)

    def _osqp(self, B: np.ndarray, g: np.ndarray, J: np.ndarray, l: np.ndarray, u: np.ndarray):
        Px, Ax = self._P_data(B), self._A_data(J)
        if self._solver is None:
            P = sp.csc_matrix((Px, self._P_indices, self._P_indptr), shape=(self.n, self.n))
            A = sp.csc_matrix((Ax, self._A_indices, self._A_indptr), shape=(self.m, self.n))
            s = self.settings
            self._solver = osqp.OSQP()
            self._solver.setup(P, g, A, l, u, verbose=False, polishing=True, eps_abs=s.qp_eps,
                               eps_rel=s.qp_eps, max_iter=s.qp_max_iter, warm_starting=True,
                               polish_refine_iter=5, check_termination=10)
            self.setups += 1
            self._solver._solver.solve()
            res = _QPOut(self._solver._solver)
        else:
            res = _fast_solve(self._solver, g, l, u, Px, Ax)
        if res.status_polish != 1 and res.status in _USABLE and self.settings.reuse_active_set:
            # polishing failed: try the active set the ADMM point suggests (rows within eps of a
            # bound, multiplier sign as OSQP reports it) before an expensive tight re-solve
            A = self._A_full
            A[self.q:self.q + self.p] = J
            from .greedy_kernels import active_set_qp
            yv = res.y
            big = np.abs(yv) > 1e-6 * max(1.0, float(np.max(np.abs(yv), initial=0.0)))
            Ap = A @ res.x
            tol = 10.0 * self.settings.qp_eps * (1.0 + np.abs(Ap))
            near = np.where(u - Ap <= tol, 1.0, 0.0) - np.where(Ap - l <= tol, 1.0, 0.0)
            for guess in (np.sign(yv) * big, near):       # multipliers first, then primal rows
                guess[l == u] = 0.0
                ok, p_, y_ = active_set_qp(B, g, A, l, u, guess, _INF)
                if ok:
                    self.polish_rescues += 1
                    self._active = np.sign(y_) * (y_ != 0.0)
                    return _KKTOut(p_, y_)
        if res.status_polish != 1:
            # polishing failed (the ADMM point is only eps-accurate) or the subproblem looks
            # infeasible (OSQP's certificate test is loose): re-solve tightly, warm-started
            tight = min(self.settings.qp_eps, 1e-9)
            self._solver.update_settings(eps_abs=tight, eps_rel=tight, eps_prim_inf=1e-10,
                                         eps_dual_inf=1e-10,
                                         max_iter=10 * self.settings.qp_max_iter)
            self._solver._solver.solve()
            res2 = _QPOut(self._solver._solver)
            self._solver.update_settings(eps_abs=self.settings.qp_eps, eps_rel=self.settings.qp_eps,
                                         eps_prim_inf=1e-4, eps_dual_inf=1e-4,
                                         max_iter=self.settings.qp_max_iter)
            res2.iter += res.iter
            self.refinements += 1
            res = res2
        return res

    def _elastic_qp(self, B: np.ndarray, g: np.ndarray, J: np.ndarray, l_lin, u_lin, l_c, u_c, tl,
                    tu,
                    penalty: float):
        """Elastic subproblem (Sl1QP): the nonlinear rows may be violated by slacks ``s >= 0``
        at the cost ``penalty * sum(s)``; linear rows and the trust box stay hard.

        Variables ``w = [p (n), s (p)]`` with cost ``1/2 p^T B p + g^T p + penalty sum(s) + 1/2 s^T
        s`` (the small quadratic term on ``s`` keeps OSQP away from a pure LP); rows ``[A_lin 0]``,
        ``[J I] >= l_c``, ``[J -I] <= u_c``, ``[I 0]`` (trust box), ``[0 I] >= 0``.
        """
        if self.settings.qp_solver == 'daqp':
            return dense_qp.elastic_subproblem(B, g, self.A_lin, J, l_lin, u_lin, l_c, u_c, tl, tu,
                                               penalty, iter_limit=self.settings.qp_max_iter)
        n, p, q = self.n, self.p, self.q
        Px = np.concatenate([self._P_data(B), np.full(p, 1.0)])
        Mp = np.vstack([self.A_lin, J, J, np.ones((1, n))])
        Ax = np.concatenate([np.ascontiguousarray(Mp.T).reshape(-1), np.tile([1.0, -1.0, 1.0], p)])
        qv = np.concatenate([g, np.full(p, penalty)])
        l = np.concatenate([l_lin, l_c, np.full(p, -_INF), tl, np.zeros(p)])
        u = np.concatenate([u_lin, np.full(p, _INF), u_c, tu, np.full(p, _INF)])
        if self._esolver is None:
            P_ind = np.concatenate([self._P_indices, n + np.arange(p)])
            P_ptr = np.concatenate([self._P_indptr, self._P_indptr[-1] + 1 + np.arange(p)])
            cols_p = [np.concatenate([np.arange(q + 2 * p), [q + 2 * p + j]]) for j in range(n)]
            cols_s = [np.array([q + i, q + p + i, q + 2 * p + n + i]) for i in range(p)]
            A_ind = np.concatenate(cols_p + cols_s)
            A_ptr = np.concatenate([[0], np.cumsum([len(c) for c in cols_p + cols_s])])
            P = sp.csc_matrix((Px, P_ind, P_ptr), shape=(n + p, n + p))
            A = sp.csc_matrix((Ax, A_ind, A_ptr), shape=(q + 3 * p + n, n + p))
            st = self.settings
            self._esolver = osqp.OSQP()
            self._esolver.setup(P, qv, A, l, u, verbose=False, polishing=True, eps_abs=st.qp_eps,
                                eps_rel=st.qp_eps, max_iter=st.qp_max_iter, warm_starting=True,
                                polish_refine_iter=5, check_termination=10)
            self._esolver._solver.solve()
            return _QPOut(self._esolver._solver)
        return _fast_solve(self._esolver, qv, l, u, Px, Ax)

    def _kkt_ok(self, g, J, c, c_lower, c_upper, z, y, tol) -> bool:
        """First-order conditions at ``z`` with the last subproblem's multipliers ``y`` (OSQP
        convention: ``B p + g + A^T y = 0``, ``y > 0`` on active upper bounds)."""
        q, pn = self.q, self.p
        y_lin, y_c = y[:q], y[q:q + pn]
        r = g + self.A_lin.T @ y_lin + J.T @ y_c
        if float(np.max(np.abs(r), initial=0.0)) > tol:
            return False
        Az = self.A_lin @ z
        on_c = y_c != 0.0
        on_l = y_lin != 0.0
        gap_c = np.where(y_c[on_c] > 0.0, c_upper[on_c] - c[on_c], c[on_c] - c_lower[on_c])
        gap_l = np.where(y_lin[on_l] > 0.0, self.lin_upper[on_l] - Az[on_l],
                         Az[on_l] - self.lin_lower[on_l])
        comp = max(float(np.max(np.abs(y_c[on_c] * gap_c), initial=0.0)),
                   float(np.max(np.abs(y_lin[on_l] * gap_l), initial=0.0)))
        return comp <= tol  # (an infinite gap: inf > tol, not converged)

    # -- the solve ----------------------------------------------------------------------------
    def violation(self, z: np.ndarray, c: np.ndarray, c_lower: np.ndarray,
                  c_upper: np.ndarray) -> np.ndarray:
        """Violations of all rows (linear then nonlinear) at ``z`` with nonlinear values ``c``."""
        lin = constraint_violation(self.A_lin @ z, self.lin_lower, self.lin_upper)
        return np.concatenate([lin, constraint_violation(c, c_lower, c_upper)])

    def solve(self, z0: np.ndarray, fun: ObjectiveFn, cons: ConstraintFn, c_lower: np.ndarray,
              c_upper: np.ndarray, lin_lower: np.ndarray | None = None,
              lin_upper: np.ndarray | None = None,
              hess_c: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
              bounds: tuple[np.ndarray, np.ndarray] | None = None,
              y0: np.ndarray | None = None) -> SQPResult:
        """Run SQP from ``z0``.

        Parameters
        ----------
        z0 : ndarray, shape (n,)
        fun : callable
            ``fun(z) -> (f, g, B)``: value, gradient (n,), PSD Hessian model (n, n).
        cons : callable
            ``cons(z) -> (c, J)``: nonlinear values (p,) and Jacobian (p, n).
        c_lower, c_upper : ndarray, shape (p,)
            Bounds of the nonlinear rows.
        lin_lower, lin_upper : ndarray, shape (q,), optional
            New bounds of the linear rows for this solve (e.g. a new centre-of-mass target).
        hess_c : callable, optional
            ``hess_c(z, y) -> (n, n)``: (part of) ``sum_i y_i d2 c_i``, the constraint curvature
            of the Lagrangian with the last subproblem's multipliers, added to B from the second
            iteration (the sum is made positive definite by eigenvalue clipping).
        bounds : (ndarray, ndarray), optional
            Simple bounds ``lo <= z <= hi`` (n,), enforced on every iterate through the trust-region
            rows (intersected with the box of half width ``trust_radius`` around the iterate).
        y0 : ndarray, shape (p,), optional
            Multiplier estimate of the nonlinear rows (e.g. the previous, similar solve's
            ``y_nonlinear``): with it the constraint curvature enters from the first iteration.

        Returns
        -------
        SQPResult
        """
        t0 = time.perf_counter()
        s = self.settings
        if lin_lower is not None:
            self.lin_lower = np.asarray(lin_lower, float).copy()
        if lin_upper is not None:
            self.lin_upper = np.asarray(lin_upper, float).copy()
        c_lower = np.asarray(c_lower, dtype=float)
        c_upper = np.asarray(c_upper, dtype=float)
        z = np.asarray(z0, dtype=float).copy()
        if bounds is not None:
            z = np.clip(z, bounds[0], bounds[1])
        z = self._onto_linear_rows(z, bounds)
        f, g, B = fun(z)
        c, J = cons(z)
        viol = self.violation(z, c, c_lower, c_upper)
        nu = 1.0
        qp_iters = 0
        y_nl = np.zeros(self.p) if y0 is None else np.asarray(y0, dtype=float).copy()
        warm_y = y0 is not None
        status, message = 'max_iter', f'no convergence in {s.max_iter} SQP iterations'
        elastic_used = False
        radius = s.trust_radius
        best = None                                   # (f, z, c) of the best feasible iterate
        it = 0
        for it in range(1, s.max_iter + 1):
            Az = self.A_lin @ z
            if bounds is None:
                tl, tu = np.full(self.n, -radius), np.full(self.n, radius)
            else:
                tl = np.maximum(bounds[0] - z, -radius)
                tu = np.minimum(bounds[1] - z, radius)
            l = np.concatenate([np.maximum(self.lin_lower - Az, -_INF),
                                np.maximum(c_lower - c, -_INF), tl])
            u = np.concatenate([np.minimum(self.lin_upper - Az, _INF),
                                np.minimum(c_upper - c, _INF), tu])
            Bk = B + hess_c(z, y_nl) if (hess_c is not None and (it > 1 or warm_y)) else B
            Bk = _psd(Bk, s.hessian_reg)
            res = self._qp(Bk, g, J, l, u)
            qp_iters += int(res.iter)
            slack = 0.0
            if res.status in _INFEASIBLE:
                # inconsistent linearisation: take an elastic (l1-relaxed) step instead
                q, pn = self.q, self.p
                pen = max(100.0, 10.0 * nu)
                res = self._elastic_qp(Bk, g, J, l[:q], u[:q], l[q:q + pn], u[q:q + pn], l[q + pn:],
                                       u[q + pn:], pen)
                qp_iters += int(res.iter)
                self.elastic_steps += 1
                elastic_used = True
                if res.status in _INFEASIBLE:
                    status = 'infeasible'
                    message = (f'subproblem {it} infeasible: the linear rows (support, ground, '
                               'centre of mass) and the step box have no common point')
                    break
                # an elastic step only needs to be a descent direction of the merit (the line
                # search checks it), so an unpolished ADMM point is acceptable here
                if res.x is None or not np.isfinite(res.x).all():
                    status = 'stalled'
                    message = f'elastic subproblem {it} failed ({res.status})'
                    break
                w = np.asarray(res.x, dtype=float)
                slack = float(w[self.n:].sum())
                nu = max(nu, pen)
                ye = np.asarray(res.y, dtype=float)
                y_nl = (ye[q:q + pn] + ye[q + pn:q + 2 * pn]).copy()
                p = w[:self.n]
                y = np.concatenate([ye[:q], y_nl])
                lin_mult_max = float(np.max(np.abs(y), initial=0.0))
            else:
                usable = res.status_polish == 1 or res.status in _USABLE
                if res.x is None or not np.isfinite(res.x).all() or not usable:
                    status = 'stalled'
                    message = f'subproblem {it} failed ({res.status})'
                    break
                p = np.asarray(res.x, dtype=float)
                y = np.asarray(res.y, dtype=float)
                y_nl = y[self.q:self.q + self.p].copy()
                lin_mult_max = float(np.max(np.abs(y[:self.q + self.p]), initial=0.0))
            step = float(np.max(np.abs(p))) if p.size else 0.0
            total_viol = float(viol.sum())
            if step <= s.step_tol and float(viol.max(initial=0.0)) <= s.feas_tol:
                status, message = 'solved', 'converged'
                break
            model_decrease = -(float(g @ p) + 0.5 * float(p @ (Bk @ p)))
            if (slack == 0.0 and float(viol.max(initial=0.0)) <= s.feas_tol
                    and abs(model_decrease) <= s.obj_tol * (1.0 + abs(f))):
                status, message = 'solved', 'converged (objective stationary)'
                break
            if slack > 0.0 and step <= s.step_tol:
                status = 'infeasible'
                message = ('locally infeasible: the SQP stalled at a point violating the '
                           f'constraints by {float(viol.max(initial=0.0)):.3g}')
                break
            nu = max(nu, 1.1 * lin_mult_max + 1e-6)
            phi = f + nu * total_viol
            D = float(g @ p) - nu * (total_viol - slack)
            alpha = 1.0
            accepted = False
            corrected = False
            for bt in range(s.max_backtracks + 1):
                z_new = z + alpha * p
                f_new, g_new, B_new = fun(z_new)
                c_new, J_new = cons(z_new)
                viol_new = self.violation(z_new, c_new, c_lower, c_upper)
                phi_new = f_new + nu * float(viol_new.sum())
                if phi_new <= phi + 1e-4 * alpha * min(D, 0.0) + 1e-14 * (1.0 + abs(phi)):
                    accepted = True
                    break
                if bt == 0 and slack == 0.0:
                    # second-order correction (Maratos effect): re-solve with the constraint
                    # bounds shifted by the curvature residual c(z+p) - c(z) - J p
                    r = c_new - c - J @ p
                    q, pn = self.q, self.p
                    l2, u2 = l.copy(), u.copy()
                    l2[q:q + pn] -= r
                    u2[q:q + pn] -= r
                    res2 = self._qp(Bk, g, J, l2, u2)
                    qp_iters += int(res2.iter)
                    self.soc_steps += 1
                    if res2.status not in _INFEASIBLE and (res2.status_polish == 1
                                                           or res2.status in _USABLE):
                        p2 = np.asarray(res2.x, dtype=float)
                        z2 = z + p2
                        f2, g2, B2 = fun(z2)
                        c2, J2 = cons(z2)
                        v2 = self.violation(z2, c2, c_lower, c_upper)
                        if (f2 + nu * float(v2.sum())
                            <= phi + 1e-4 * min(D, 0.0) + 1e-14 * (1.0 + abs(phi))):
                            z_new, f_new, g_new, B_new = z2, f2, g2, B2
                            c_new, J_new, viol_new = c2, J2, v2
                            p = p2
                            accepted = True
                            corrected = True
                            break
                alpha *= 0.5
            if (not accepted and float(viol.max(initial=0.0)) > s.feas_tol
                and radius > 1e-3 * s.trust_radius):
                # no merit decrease along this step: retry with a much smaller trust region
                radius = max(0.1 * min(step, radius), 1e-3 * s.trust_radius)
                continue
            if not accepted:
                if float(viol.max(initial=0.0)) <= s.feas_tol and step <= 1e3 * s.step_tol:
                    status, message = 'solved', 'converged (merit flat)'
                elif float(viol.max(initial=0.0)) <= s.feas_tol:
                    status, message = ('stalled', 'line search failed at a feasible point (SQP '
                                                  f'iteration {it})')
                elif elastic_used:
                    status = 'infeasible'
                    message = ('locally infeasible: inconsistent linearisations, and the '
                               'elastic SQP cannot reduce the violation '
                               f'{float(viol.max(initial=0.0)):.3g} further')
                else:
                    status, message = 'stalled', f'line search failed at SQP iteration {it}'
                break
            z, f, g, B, c, J, viol = z_new, f_new, g_new, B_new, c_new, J_new, viol_new
            if float(viol.max(initial=0.0)) <= s.feas_tol and (best is None or f < best[0]):
                best = (f, z.copy(), c.copy())
            # trust region: shrink after a damped step (the model was poor), regrow after full ones
            if alpha < 1.0:
                radius = max(0.5 * alpha * step, 1e-3 * s.trust_radius)
            elif step >= 0.5 * radius:
                radius = min(2.0 * radius, s.trust_radius)
            if alpha * step <= s.step_tol and float(viol.max(initial=0.0)) <= s.feas_tol:
                status, message = 'solved', 'converged'
                break
            if (s.kkt_tol > 0.0 and alpha == 1.0 and not corrected and slack == 0.0
                    and float(viol.max(initial=0.0)) <= s.feas_tol
                    and self._kkt_ok(g, J, c, c_lower, c_upper, z, y, s.kkt_tol)):
                status, message = 'solved', 'converged (first-order conditions after a full step)'
                break
        if status == 'max_iter' and best is not None and float(viol.max(initial=0.0)) > s.feas_tol:
            # return the best feasible iterate seen (the status still says max_iter)
            f, z, c = best
            viol = self.violation(z, c, c_lower, c_upper)
            message += ' (returning the best feasible iterate)'
        max_v = float(viol.max(initial=0.0))
        if status == 'max_iter' and elastic_used and max_v > s.feas_tol:
            status = 'infeasible'
            message = (f'locally infeasible: {s.max_iter} elastic SQP iterations end at violation '
                       f'{max_v:.3g}')
        if status == 'solved' and max_v > s.feas_tol:
            status, message = 'stalled', f'converged to an infeasible point (violation {max_v:.3g})'
        return SQPResult(z=z, status=status, f=float(f), max_violation=max_v, iterations=it,
                         qp_iterations=qp_iters, solve_time=time.perf_counter() - t0,
                         y_nonlinear=y_nl, message=message, c=np.asarray(c, dtype=float).copy())
