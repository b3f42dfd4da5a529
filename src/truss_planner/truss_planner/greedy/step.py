"""The one-step problem of the greedy planner for one support, solved by SQP (eqs. 2.23-2.27).

:class:`_SupportProblem` is the SQP workspace of the step for a fixed support: decision variables
are the coordinates of the free (non-support) vertices, rows involving only support vertices are
dropped, and the index maps of the sparse Jacobians and Hessians are precomputed, so an SQP
iteration (:class:`truss_planner.sqp.SQPSolver`, dense DAQP subproblems) is a handful of
vectorised calls. Its callbacks are shared with the SLSQP solve of the same problem
(:func:`truss_planner.greedy.slsqp.slsqp_step`).

The constraint curvature ``sum_i y_i d2 c_i`` of the SQP's Hessian model has the length, tube and
move rows and, whenever their multipliers are non-zero, the rigidity rows (the eigenvalue
Hessians of :func:`truss_kinematics.rigidity.rigidity_eigen_rows`). Without that term a step
along the rigidity limit (a shape leaning towards a roll with its index pinned at the planning
margin) took the SQP 20-56 iterations, or failed and went to SLSQP for 5-12 s; with it, 3.

Notation
--------
x, x_prev    (n, dim) vertex positions at steps j and j-1
z            (n_free*dim,) coordinates of the free vertices (the decision variables)
J            objective ``||L(x) - L_ref||^2``: L_ref = L(x_prev) for (2.28), l_N for (2.29)
L            (m,) edge lengths (2.1); R the scaled rigidity matrix (2.3)
B            objective Hessian ``2 R^T R + sum_k 2 r_k d2 L_k`` (r = L - L_ref)
c(z)         feasibility rows (2.26, tubes) then the move rows ``||p_i - p_i^prev||^2`` (2.27)
M_h          (n_h, n*dim) horizontal rows of the mass matrix (2.21): ``M_h x = x_com,target``;
             n_h = ``robot.n_horizontal`` (3D and 2D floor: x, y; 2D vertical: x)
d_move       move bound of (2.27)
"""
from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace
from typing import TYPE_CHECKING

import numpy as np

from truss_kinematics.rigidity import rigidity_eigen_rows

from ..sqp import SQPSolver

if TYPE_CHECKING:
    from .planner import GreedyPlanner

__all__ = ['GreedyStep']


@dataclass
class GreedyStep:
    """Result of one greedy step.

    Attributes
    ----------
    status : str
        ``'solved'`` (accepted), ``'feasible'`` (accepted: feasible, but the SQP iteration limit
        came before optimality was certified), ``'infeasible'`` (no feasible step found),
        ``'violates_limits'`` (the solver's point fails the independent check with the true limits),
        or the solver's ``'max_iter'`` / ``'stalled'``.
    x : ndarray, shape (n, dim)
        The new configuration (before any roll) when solved; otherwise ``x_prev`` unchanged.
    objective : float
    iterations, qp_iterations : int
    solve_time : float
        Wall time of the step [s] (setup included when a new support is met).
    max_violation : float
        Largest constraint violation at the solver's final iterate (true limits).
    message : str
    fallback : bool
        The step came from the SLSQP fallback.
    """

    status: str
    x: np.ndarray
    objective: float
    iterations: int
    qp_iterations: int
    solve_time: float
    max_violation: float
    message: str = ''
    fallback: bool = False

    @property
    def success(self) -> bool:
        """The step is accepted (``'solved'``, or ``'feasible'``: every constraint holds but the
        SQP hit its iteration limit before certifying optimality)."""
        return self.status in ('solved', 'feasible')


class _SupportProblem:
    """SQP workspace of the one-step problem for a fixed support (free vertices fixed).

    The decision variables are the coordinates of the free vertices; rows that involve only
    support vertices are constant and dropped. All index maps for the sparse Jacobians and the
    objective Hessian are precomputed here, so an SQP iteration is a handful of vectorised calls.
    """

    def __init__(self, planner: GreedyPlanner, support: tuple[int, ...]) -> None:
        self.planner = planner
        robot = planner.robot
        n, dim = robot.n, robot.dim
        E = np.asarray(robot.edges, dtype=int)
        m = len(E)
        self.support = support
        if len(set(support)) != len(support) or any(not 0 <= v < n for v in support):
            raise ValueError(f'support {support} must be distinct vertices of 0..{n - 1}')
        self.free = np.array([v for v in range(n) if v not in support], dtype=int)
        nfree = len(self.free)
        self.cols = (self.free[:, None] * dim + np.arange(dim)[None, :]).reshape(-1)
        nz = len(self.cols)
        self.nz = nz
        colmap = np.full(n * dim, -1)
        colmap[self.cols] = np.arange(nz)
        vfree = np.zeros(n, dtype=bool)
        vfree[self.free] = True
        rows = planner.rows
        keep = np.array([bool(vfree[np.atleast_1d(v)].any()) for v in rows.row_vertices],
                        dtype=bool)
        self.keep = np.flatnonzero(keep)
        nk = len(self.keep)
        newrow = np.full(rows.n_rows, -1)
        newrow[self.keep] = np.arange(nk)
        sel = (newrow[rows.jac_rows] >= 0) & (colmap[rows.jac_cols] >= 0)
        self._jsel = np.flatnonzero(sel)
        self._jflat = newrow[rows.jac_rows[sel]] * nz + colmap[rows.jac_cols[sel]]
        self.eq_rows = rows.equality[self.keep]
        margin = planner.margin
        lo = rows.lower[self.keep].copy()
        hi = rows.upper[self.keep].copy()
        ineq = ~self.eq_rows
        lo[ineq] = np.where(np.isfinite(lo[ineq]), lo[ineq] + margin, lo[ineq])
        hi[ineq] = np.where(np.isfinite(hi[ineq]), hi[ineq] - margin, hi[ineq])
        d2 = robot.limits.move_max ** 2
        self.true_lower = np.concatenate([rows.lower[self.keep], np.full(nfree, -np.inf)])
        self.true_upper = np.concatenate([rows.upper[self.keep], np.full(nfree, d2)])
        self.true_eq = np.concatenate([self.eq_rows, np.zeros(nfree, dtype=bool)])
        self.row_names = np.concatenate([rows.groups[self.keep], np.full(nfree, 'move')])
        self._last = None
        self._last_y = None
        self.c_lower = np.concatenate([lo, np.full(nfree, -np.inf)])
        self.c_upper = np.concatenate([hi, np.full(nfree, d2 - margin)])
        self.length_rows = np.flatnonzero(rows.groups[self.keep] == 'length')
        self.tube_rows = np.flatnonzero(rows.groups[self.keep] == 'tube')
        self.rigidity_rows = np.flatnonzero(rows.groups[self.keep] == 'rigidity')
        tube_ids = np.flatnonzero(rows.groups == 'tube')
        self.tube_edges = [rows.tubes[int(np.flatnonzero(tube_ids == self.keep[r])[0])]
                           for r in self.tube_rows]
        # linear rows: ground (2.25) for the free vertices, horizontal COM (2.21)
        nh, ng = planner.n_horizontal, (nfree if planner.ground else 0)
        Mh = planner.M[:nh]
        ground = np.zeros((ng, nz))
        ground[np.arange(ng), np.arange(ng) * dim + dim - 1] = 1.0
        self.fixed_cols = np.setdiff1d(np.arange(n * dim), self.cols)
        self.Mh_fixed = Mh[:, self.fixed_cols]
        A_lin = np.vstack([ground, Mh[:, self.cols]])
        self._Mh_free = Mh[:, self.cols]
        # mass fraction of the free vertices
        self._m_free = float(planner.M[0, self.cols[::dim]].sum())
        self.n_ground = ng
        lin_lo = np.concatenate([np.full(ng, margin), np.zeros(nh)])
        lin_hi = np.concatenate([np.full(ng, np.inf), np.zeros(nh)])
        self.sqp = SQPSolver(nz, nk + nfree, A_lin, lin_lo, lin_hi, planner.settings)
        # scaled rigidity matrix entries on the free columns: row k has +u_k at i, -u_k at j
        rk = np.repeat(np.arange(m), 2 * dim)
        vk = np.repeat(E.reshape(-1), dim)
        ck = (E.reshape(-1)[:, None] * dim + np.arange(dim)[None, :]).reshape(-1)
        rsel = colmap[ck] >= 0
        self._rsel = np.flatnonzero(rsel)
        self._rflat = rk[rsel] * nz + colmap[ck[rsel]]
        del vk
        # objective curvature sum_k w_k d2 L_k: blocks (i,i)+K, (j,j)+K, (i,j)-K, (j,i)-K
        he, ha, hflat, hsign = [], [], [], []
        for k in range(m):
            i, j = int(E[k, 0]), int(E[k, 1])
            for va, vb, sg in ((i, i, 1.0), (j, j, 1.0), (i, j, -1.0), (j, i, -1.0)):
                if not (vfree[va] and vfree[vb]):
                    continue
                for a in range(dim):
                    for b in range(dim):
                        he.append(k)
                        ha.append(a * dim + b)
                        hflat.append(colmap[va * dim + a] * nz + colmap[vb * dim + b])
                        hsign.append(sg)
        self._he = np.array(he, dtype=int)
        self._hab = np.array(ha, dtype=int)
        self._hflat = np.array(hflat, dtype=int)
        self._hsign = np.array(hsign)
        # Hessian of the squared length rows (2 A_k kron I) on the free coordinates
        lh = np.zeros((len(self.length_rows), nz, nz))
        eye = np.eye(dim)
        for q, r in enumerate(self.length_rows):
            k = self.keep[r]
            i, j = int(E[k, 0]), int(E[k, 1])
            for va, vb, sg in ((i, i, 1.0), (j, j, 1.0), (i, j, -1.0), (j, i, -1.0)):
                if vfree[va] and vfree[vb]:
                    a0, b0 = colmap[va * dim], colmap[vb * dim]
                    lh[q, a0:a0 + dim, b0:b0 + dim] += 2.0 * sg * eye
        self._len_hess = lh
        self._diag = np.arange(nz)
        # constant row Hessians as one (p, nz*nz) matrix: length rows (2 A_k kron I) and move
        # rows (2 I on the vertex block): their curvature sum_i y_i d2 c_i is one product
        hc = np.zeros((nk + nfree, nz * nz))
        hc[self.length_rows] = lh.reshape(len(self.length_rows), nz * nz)
        for a in range(nfree):
            for c in range(dim):
                q = a * dim + c
                hc[nk + a, q * nz + q] = 2.0
        self._hc_const = hc
        self._colmap = colmap.astype(np.int64)
        self._move_flat = np.arange(nfree)[:, None] * nz + np.arange(nz).reshape(nfree, dim)

    def callbacks(self, x_prev: np.ndarray) -> SimpleNamespace:
        """Objective, constraint and curvature callbacks of the step from ``x_prev`` (shared by the
        SQP/OSQP solver and the SLSQP baseline).

        Returns a namespace with ``to_x(z)``, ``fun(z) -> (f, g, B)``, ``cons(z) -> (c, J)``
        (feasibility rows of the kept set, then the move rows 2.27), ``hess_c(z, y)`` and
        ``z_prev``. With ``planner.compiled`` one compiled call evaluates everything at a new
        ``z`` (cached for the paired ``fun``/``cons`` calls); otherwise the numpy reference.
        """
        planner = self.planner
        robot = planner.robot
        n, dim = robot.n, robot.dim
        nz = self.nz
        x_prev = np.asarray(x_prev, dtype=float)
        xv_prev = x_prev.reshape(-1)
        z_prev = xv_prev[self.cols].copy()
        zp_free = z_prev.reshape(-1, dim)
        nfree = len(self.free)
        nk = len(self.keep)
        rows = planner.rows
        E = robot.edges
        m = len(E)
        L_ref = np.ascontiguousarray(planner.reference_lengths(x_prev), dtype=float)
        eye_flat = np.eye(dim).reshape(-1)

        def to_x(z):
            xv = xv_prev.copy()
            xv[self.cols] = z
            return xv.reshape(n, dim)

        def length_terms(x):
            dvec = x[E[:, 0]] - x[E[:, 1]]
            L = np.sqrt(np.einsum('ij,ij->i', dvec, dvec))
            return L, dvec / L[:, None]

        def lengths_hessian(L, u, w):
            # sum_k w_k d2 L_k on the free coordinates, d2 L_k = [[K, -K], [-K, K]],
            # K = (I - u u^T) / L_k on the blocks of edge (i, j)
            uu = (u[:, :, None] * u[:, None, :]).reshape(m, dim * dim)
            K = (eye_flat[None, :] - uu) * (w / L)[:, None]
            return np.bincount(self._hflat, weights=self._hsign * K[self._he, self._hab],
                               minlength=nz * nz).reshape(nz, nz)

        cache = {'z': None}
        if planner.compiled:
            from ..greedy_kernels import eval_problem
            kargs = planner.kernel_args

            def evaluate(z):
                key = z.tobytes()
                if key == cache['z']:
                    return cache['out']          # fun and cons at the same point: one evaluation
                out = eval_problem(to_x(z), zp_free, rows.edges, L_ref, kargs[0], kargs[1],
                                   kargs[2], kargs[3],
                                   kargs[4], kargs[5], self.keep, self._colmap, self.free, nz)
                cache['z'], cache['out'] = key, out  # keyed by value: callers may reuse z's buffer
                return out

            def fun(z):
                out = evaluate(z)
                return out[0], out[1], out[2]

            def cons(z):
                out = evaluate(z)
                return out[3], out[4]

            def length_state(z):
                out = evaluate(z)
                return out[5], out[6]
        else:
            def fun(z):
                # J = ||L - L_ref||^2 (2.28 / 2.29); exact Hessian 2 R^T R + sum_k 2 r_k d2 L_k
                x = to_x(z)
                L, u = length_terms(x)
                res = L - L_ref
                rdata = np.stack([u, -u], axis=1).reshape(-1)
                Rf = np.bincount(self._rflat, weights=rdata[self._rsel],
                                 minlength=m * nz).reshape(m, nz)
                return (float(res @ res), 2.0 * (Rf.T @ res),
                        2.0 * (Rf.T @ Rf) + lengths_hessian(L, u, 2.0 * res))

            def cons(z):
                x = to_x(z)
                v, data = rows.evaluate_data(x)
                J = np.bincount(self._jflat, weights=data[self._jsel],
                                minlength=nk * nz).reshape(nk, nz)
                dz = (z - z_prev).reshape(nfree, dim)
                mv = np.einsum('ij,ij->i', dz, dz)
                Jm = np.bincount(self._move_flat.reshape(-1), weights=2.0 * dz.reshape(-1),
                                 minlength=nfree * nz).reshape(nfree, nz)
                return np.concatenate([v[self.keep], mv]), np.vstack([J, Jm])

            def length_state(z):
                return length_terms(to_x(z))

        def hess_c(z, y):
            H = (y @ self._hc_const).reshape(nz, nz)          # length (2.11) and move (2.27) rows
            if len(self.tube_rows):  # tube rows (sec. 3.4)
                w = np.zeros(m)
                for r, ids in zip(self.tube_rows, self.tube_edges):
                    w[ids] += y[r]
                L, u = length_state(z)
                H += lengths_hessian(L, u, w)
            yr = y[self.rigidity_rows]                        # (2.17), the active eigenvalues
            if np.any(yr != 0.0):
                k = int(np.flatnonzero(yr)[-1]) + 1
                Hr = rigidity_eigen_rows(to_x(z), E, k, hessian=True)[2]
                H += np.tensordot(yr[:k], Hr, axes=1)[np.ix_(self.cols, self.cols)]
            return H

        return SimpleNamespace(to_x=to_x, fun=fun, cons=cons, hess_c=hess_c, z_prev=z_prev)

    def solve(self, x_prev: np.ndarray, com_target: np.ndarray) -> GreedyStep:
        planner = self.planner
        robot = planner.robot
        dim = robot.dim
        x_prev = np.asarray(x_prev, dtype=float)
        cb = self.callbacks(x_prev)
        to_x, fun, cons, hess_c, z_prev = cb.to_x, cb.fun, cb.cons, cb.hess_c, cb.z_prev
        fixed_vals = x_prev.reshape(-1)[self.fixed_cols]
        nfree = len(self.free)
        target = np.asarray(com_target, dtype=float).reshape(-1)[:planner.n_horizontal]
        com_rhs = target - self.Mh_fixed @ fixed_vals
        lin_lo = np.concatenate([np.full(self.n_ground, planner.margin), com_rhs])
        lin_hi = np.concatenate([np.full(self.n_ground, np.inf), com_rhs])
        d_move = robot.limits.move_max
        box = (z_prev - d_move, z_prev + d_move)         # the box around the move ball (2.27)
        res = None
        if planner.predictor:
            if (self._last is not None
                    and float(np.max(np.abs(self._last[0] - x_prev))) <= planner.predictor_tol):
                z_start = z_prev + self._last[1]          # continue the last step (smooth motion)
            else:
                # translate the free vertices horizontally so the start meets the centre-of-mass
                # row: the move rows (2.27) then have a non-zero gradient in the first subproblem
                # (at z_prev it vanishes and the first step runs into the move box)
                shift = (com_rhs - self._Mh_free @ z_prev) / self._m_free
                nrm = float(np.linalg.norm(shift))
                if nrm > 0.5 * d_move:
                    shift *= 0.5 * d_move / nrm
                z_start = z_prev + np.tile(np.concatenate([shift, np.zeros(dim - shift.size)]),
                                           nfree)
            # multipliers of the last solve on this support: constraint curvature from iteration 1
            res = self.sqp.solve(z_start, fun, cons, self.c_lower, self.c_upper, lin_lo, lin_hi,
                                 hess_c=hess_c, bounds=box, y0=self._last_y)
            if not res.success:                             # retry from x_prev, cold
                first = res
                res = self.sqp.solve(z_prev, fun, cons, self.c_lower, self.c_upper, lin_lo, lin_hi,
                                     hess_c=hess_c, bounds=box)
                res.iterations += first.iterations
                res.qp_iterations += first.qp_iterations
        if res is None:
            res = self.sqp.solve(z_prev, fun, cons, self.c_lower, self.c_upper, lin_lo, lin_hi,
                                 hess_c=hess_c,
                                 bounds=box)
        x_new = to_x(res.z)
        # acceptance check with the *true* limits (no margin) at the returned point
        c = res.c
        viol = np.maximum(0.0, np.maximum(self.true_lower - c, c - self.true_upper))
        viol[self.true_eq] = np.maximum(0.0,
                                        np.abs(c - self.true_lower)[self.true_eq] - planner.eq_tol)
        ground = (float(max(0.0, -res.z.reshape(nfree, dim)[:, -1].min(initial=0.0)))
                  if planner.ground else 0.0)
        max_viol = float(max(viol.max(initial=0.0), ground))
        com_err = float(np.max(np.abs(planner.M[:target.size] @ x_new.reshape(-1) - target),
                               initial=0.0))
        status, message = res.status, res.message
        if status in ('max_iter', 'stalled') and res.max_violation <= planner.settings.feas_tol:
            # feasible but optimality not certified within the iteration limit: accepted as a
            # feasible step (reported as such), if it passes the check below
            status = 'feasible'
            message = (f'feasible after {res.iterations} SQP iterations, optimality not certified '
                       f'({res.message})')
        if status in ('solved', 'feasible') and (max_viol > 0.0 or com_err > planner.com_tol):
            worst = (self.row_names[int(np.argmax(viol))] if viol.max(initial=0.0) >= ground
                     else 'ground')
            status = 'violates_limits'
            message = (f'solver point fails the check: violation {max_viol:.3g} ({worst}), COM '
                       f'error {com_err:.3g}')
        if status in ('solved', 'feasible'):
            self._last = (x_new.copy(), res.z - z_prev)
            self._last_y = (res.y_nonlinear.copy() if res.y_nonlinear.shape == (self.sqp.p,)
                            else None)
        else:
            self._last_y = None
            x_new = x_prev.copy()
        return GreedyStep(status=status, x=x_new, objective=res.f, iterations=res.iterations,
                          qp_iterations=res.qp_iterations, solve_time=res.solve_time,
                          max_violation=max_viol, message=message)
