"""Greedy one-step planner: move the centre of mass one step with a feasible shape (sec. 2.6).

Each step solves (eqs. 2.23-2.27)

    min_{x^j}  J(x^j)                                   (2.23), J from (2.28) or (2.29)
    s.t.       C x^j = b                                (2.24)  support vertices stay put
               G x^j >= 0                               (2.25)  no vertex below the ground
               f(x^j) <= 0                              (2.26)  lengths (2.11), collisions (2.12),
                                                                angles (2.14, angle above the
                                                                minimum), rigidity index (2.17)
               ||p_i^j - p_i^{j-1}|| <= d_move          (2.27)
               M_h x^j = x_com,target                   the commanded horizontal centre-of-mass
                                                        step (sec. 2.6.1, eq. 2.21)
               sum_{k in tube} L_k(x^j) = tube length   isoperimetric robots only (sec. 3.4)

by SQP (:mod:`truss_planner.sqp`) over the coordinates of the free (non-support) vertices, with
warm-started OSQP subproblems and analytic gradients. After the step the robot settles: if the
centre of mass left the support triangle it rolls (:mod:`truss_kinematics.tipping`, sec. 2.4.3, the same rolls as the simulator's).

A step is accepted only when the solver converged *and* an evaluation of every constraint at the
returned configuration with the true limits passes; otherwise its status says why and the planner
stops (an infeasible step is never applied).

Notation
--------
x, x_prev   (n, dim) vertex positions at steps j and j-1
z           (n_free*dim,) coordinates of the free vertices (the decision variables)
L           (m,) edge lengths (2.1); R the scaled rigidity matrix (2.3)
l_N         (m,) nominal lengths of objective (2.29) (default: the robot's initial lengths)
M_h         (dim-1, n*dim) horizontal rows of the mass matrix (2.21)
d_move      move bound of (2.27); d_min collision distance (2.12); theta_min angle (2.14)
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Sequence

import numpy as np

from truss_kinematics.constraints import segment_distance_gradient
from truss_kinematics.mass import mass_matrix
from truss_kinematics.model import Robot
from truss_kinematics.rigidity import rigidity_index_gradient

from ..sqp import SQPSettings, SQPSolver
from truss_kinematics.tipping import TippingError, settle

__all__ = [
    'OBJECTIVES', 'FeasibilityRows', 'GreedyStep', 'GreedyRun', 'GreedyPlanner', 'constraint_report',
    'is_complete_graph', 'trajectory_cost',
]

OBJECTIVES = ('delta_length', 'nominal_length')   # (2.28), (2.29)
_OBJ_ALIASES = {'2.28': 'delta_length', '2.29': 'nominal_length', 'delta_length': 'delta_length',
                'nominal_length': 'nominal_length'}


def is_complete_graph(robot: Robot) -> bool:
    """True for K_n (every pair of vertices joined)."""
    return robot.m == robot.n * (robot.n - 1) // 2


# ----------------------------------------------------------------------------------------------
# constraint rows with analytic Jacobians (all vectorised over the rows)

class FeasibilityRows:
    """The feasibility constraints f(x) <= 0 of eq. 2.26 and the tube-length rows, for one robot.

    Rows (all with analytic Jacobians with respect to ``x.reshape(-1)``):

    - ``length``:  L_k^2 in [L_min^2, L_max^2] (2.11), one row per edge;
    - ``distance``: d_ij^kl >= d_min (2.12), one row per pair of edges without a common vertex
      (count 2.13);
    - ``angle``: cos(theta) <= cos(theta_min) (2.14, angle stays above the minimum), one row per
      pair of edges at a vertex (count 2.15);
    - ``rigidity``: worst-case rigidity index >= its minimum (2.17), when enforced;
    - ``tube``: sum of the tube's edge lengths = tube length (isoperimetric robots).

    Parameters
    ----------
    robot : Robot
    enforce_rigidity : bool, optional
        Default: enforced unless the graph is complete with n >= 5 (Theorem 2: collision
        avoidance already implies rigidity, as in sec. 2.6.4).
    """

    def __init__(self, robot: Robot, enforce_rigidity: bool | None = None) -> None:
        self.robot = robot
        self.n, self.dim = robot.n, robot.dim
        E = np.array(robot.edges, dtype=np.int64)          # writable copy (compiled kernels)
        self.edges = E
        lim = robot.limits
        self.limits = lim
        if enforce_rigidity is None:
            enforce_rigidity = not (is_complete_graph(robot) and robot.n >= 5)
        self.enforce_rigidity = bool(enforce_rigidity)
        pairs = []
        for a in range(len(E)):
            for b in range(a + 1, len(E)):
                if len({*E[a], *E[b]}) == 4:
                    pairs.append((a, b))
        self.pairs = np.array(pairs, dtype=int).reshape(-1, 2)
        triples = []
        for i in range(robot.n):
            nb = robot.vertex_neighbours(i)
            for aj in range(len(nb)):
                for ak in range(aj + 1, len(nb)):
                    triples.append((i, nb[aj], nb[ak]))
        self.triples = np.array(triples, dtype=int).reshape(-1, 3)
        self.tubes = [np.array(t.edge_ids, dtype=int) for t in robot.tubes]
        self.tube_lengths = np.array([t.length for t in robot.tubes])
        self.cos_min = math.cos(math.radians(lim.angle_min_deg))
        # vertices touched by each row (to drop rows that only involve fixed vertices)
        vt = [E[k] for k in range(len(E))]
        vt += [np.concatenate([E[a], E[b]]) for a, b in self.pairs]
        vt += [t for t in self.triples]
        if self.enforce_rigidity:
            vt.append(np.arange(robot.n))
        vt += [np.unique(E[ids].reshape(-1)) for ids in self.tubes]
        self.row_vertices = vt
        self.groups = (['length'] * len(E) + ['distance'] * len(self.pairs) + ['angle'] * len(self.triples)
                       + (['rigidity'] if self.enforce_rigidity else []) + ['tube'] * len(self.tubes))
        self.groups = np.array(self.groups)
        lower = np.concatenate([
            np.full(len(E), lim.length_min ** 2), np.full(len(self.pairs), lim.collision_distance),
            np.full(len(self.triples), -np.inf), [lim.rigidity_index_min] if self.enforce_rigidity else [],
            self.tube_lengths])
        upper = np.concatenate([
            np.full(len(E), lim.length_max ** 2), np.full(len(self.pairs), np.inf),
            np.full(len(self.triples), self.cos_min), [np.inf] if self.enforce_rigidity else [],
            self.tube_lengths])
        self.lower, self.upper = lower, upper
        self.equality = self.groups == 'tube'
        self._build_structure()

    @property
    def n_rows(self) -> int:
        return len(self.groups)

    def kernel_args(self) -> tuple:
        """(pair_v, triples, rig, tube_ptr, tube_edges, n_rows) for :mod:`greedy_kernels`."""
        E = self.edges
        pair_v = (np.concatenate([E[self.pairs[:, 0]], E[self.pairs[:, 1]]], axis=1) if len(self.pairs)
                  else np.zeros((0, 4), dtype=np.int64))
        tube_ptr = np.concatenate([[0], np.cumsum([len(t) for t in self.tubes])]).astype(np.int64)
        tube_edges = (np.concatenate(self.tubes) if self.tubes else np.zeros(0)).astype(np.int64)
        return (np.ascontiguousarray(pair_v, dtype=np.int64), np.ascontiguousarray(self.triples, dtype=np.int64),
                bool(self.enforce_rigidity), tube_ptr, tube_edges, int(self.n_rows))

    def _build_structure(self) -> None:
        """Row and column of every Jacobian entry, in the order :meth:`evaluate_data` fills them."""
        n, dim = self.n, self.dim
        E = self.edges
        rows, verts = [], []
        r0 = 0
        blocks = [E, np.concatenate([E[self.pairs[:, 0]], E[self.pairs[:, 1]]], axis=1) if len(self.pairs)
                  else np.zeros((0, 4), int), self.triples]
        for blk in blocks:
            k, nv = blk.shape
            rows.append(np.repeat(np.arange(r0, r0 + k), nv))
            verts.append(blk.reshape(-1))
            r0 += k
        if self.enforce_rigidity:
            rows.append(np.full(n, r0))
            verts.append(np.arange(n))
            r0 += 1
        for ids in self.tubes:
            rows.append(np.full(2 * len(ids), r0))
            verts.append(E[ids].reshape(-1))
            r0 += 1
        rv = np.concatenate(rows)
        vv = np.concatenate(verts)
        self.jac_rows = np.repeat(rv, dim)
        self.jac_vertex = np.repeat(vv, dim)
        self.jac_cols = (vv[:, None] * dim + np.arange(dim)[None, :]).reshape(-1)

    def evaluate_data(self, x: np.ndarray, jacobian: bool = True):
        """Row values (n_rows,) and the Jacobian entries at ``(jac_rows, jac_cols)`` (duplicates add).

        Parameters
        ----------
        x : ndarray, shape (n, dim)

        Returns
        -------
        values : ndarray, shape (n_rows,)
        data : ndarray, shape (len(jac_rows),) or None
        """
        E = self.edges
        vals, data = [], []
        dvec = x[E[:, 0]] - x[E[:, 1]]
        L2 = np.einsum('ij,ij->i', dvec, dvec)
        vals.append(L2)                                              # (2.11)
        if jacobian:
            data.append(np.stack([2.0 * dvec, -2.0 * dvec], axis=1).reshape(-1))
        if len(self.pairs):                                          # (2.12)
            ea, eb = E[self.pairs[:, 0]], E[self.pairs[:, 1]]
            dist, g = segment_distance_gradient(x[ea[:, 0]], x[ea[:, 1]], x[eb[:, 0]], x[eb[:, 1]])
            vals.append(dist)
            if jacobian:
                data.append(g.reshape(-1))
        if len(self.triples):                                        # (2.14)
            T = self.triples
            a = x[T[:, 1]] - x[T[:, 0]]
            b = x[T[:, 2]] - x[T[:, 0]]
            na = np.sqrt(np.einsum('ij,ij->i', a, a))
            nb = np.sqrt(np.einsum('ij,ij->i', b, b))
            nab = na * nb
            cos = np.einsum('ij,ij->i', a, b) / nab
            vals.append(cos)
            if jacobian:
                ga = b / nab[:, None] - (cos / (na * na))[:, None] * a
                gb = a / nab[:, None] - (cos / (nb * nb))[:, None] * b
                data.append(np.stack([-(ga + gb), ga, gb], axis=1).reshape(-1))
        if self.enforce_rigidity:                                    # (2.17)
            rho, grad = rigidity_index_gradient(x, E)
            vals.append(np.array([rho]))
            if jacobian:
                data.append(grad.reshape(-1))
        if self.tubes:                                               # tube length (sec. 3.4)
            L = np.sqrt(L2)
            u = dvec / L[:, None]
            vals.append(np.array([L[ids].sum() for ids in self.tubes]))
            if jacobian:
                for ids in self.tubes:
                    data.append(np.stack([u[ids], -u[ids]], axis=1).reshape(-1))
        v = np.concatenate(vals)
        return v, (np.concatenate(data) if jacobian else None)

    def evaluate(self, x: np.ndarray, jacobian: bool = True):
        """Row values (n_rows,) and, when asked, the dense Jacobian (n_rows, n*dim) at ``x`` (n, dim)."""
        x = np.asarray(x, dtype=float)
        v, data = self.evaluate_data(x, jacobian)
        if not jacobian:
            return v
        ncol = self.n * self.dim
        J = np.bincount(self.jac_rows * ncol + self.jac_cols, weights=data,
                        minlength=self.n_rows * ncol).reshape(self.n_rows, ncol)
        return v, J


# ----------------------------------------------------------------------------------------------
# the one-step problem for one support

@dataclass
class GreedyStep:
    """Result of one greedy step.

    Attributes
    ----------
    status : str
        ``'solved'`` (accepted), ``'feasible'`` (accepted: feasible, but the SQP iteration limit
        came before optimality was certified), ``'infeasible'`` (no feasible step found), ``'violates_limits'`` (the solver's point fails the independent check
        with the true limits), or the solver's ``'max_iter'`` / ``'stalled'``.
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

    def __init__(self, planner: 'GreedyPlanner', support: tuple[int, ...]) -> None:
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
        keep = np.array([bool(vfree[np.atleast_1d(v)].any()) for v in rows.row_vertices], dtype=bool)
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
        tube_ids = np.flatnonzero(rows.groups == 'tube')
        self.tube_edges = [rows.tubes[int(np.flatnonzero(tube_ids == self.keep[r])[0])] for r in self.tube_rows]
        # linear rows: ground (2.25) for the free vertices, horizontal COM (2.21)
        Mh = planner.M[:dim - 1]
        ground = np.zeros((nfree, nz))
        ground[np.arange(nfree), np.arange(nfree) * dim + dim - 1] = 1.0
        self.fixed_cols = np.setdiff1d(np.arange(n * dim), self.cols)
        self.Mh_fixed = Mh[:, self.fixed_cols]
        A_lin = np.vstack([ground, Mh[:, self.cols]])
        self._Mh_free = Mh[:, self.cols]
        self._m_free = float(planner.M[0, self.cols[::dim]].sum())     # mass fraction of the free vertices
        self.n_ground = nfree
        lin_lo = np.concatenate([np.full(nfree, margin), np.zeros(dim - 1)])
        lin_hi = np.concatenate([np.full(nfree, np.inf), np.zeros(dim - 1)])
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
        he, ha, hb, hflat, hsign = [], [], [], [], []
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
                out = eval_problem(to_x(z), zp_free, rows.edges, L_ref, kargs[0], kargs[1], kargs[2], kargs[3],
                                   kargs[4], kargs[5], self.keep, self._colmap, self.free, nz)
                cache['z'], cache['out'] = key, out      # keyed by value: callers may reuse z's buffer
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
                Rf = np.bincount(self._rflat, weights=rdata[self._rsel], minlength=m * nz).reshape(m, nz)
                return (float(res @ res), 2.0 * (Rf.T @ res),
                        2.0 * (Rf.T @ Rf) + lengths_hessian(L, u, 2.0 * res))

            def cons(z):
                x = to_x(z)
                v, data = rows.evaluate_data(x)
                J = np.bincount(self._jflat, weights=data[self._jsel], minlength=nk * nz).reshape(nk, nz)
                dz = (z - z_prev).reshape(nfree, dim)
                mv = np.einsum('ij,ij->i', dz, dz)
                Jm = np.bincount(self._move_flat.reshape(-1), weights=2.0 * dz.reshape(-1),
                                 minlength=nfree * nz).reshape(nfree, nz)
                return np.concatenate([v[self.keep], mv]), np.vstack([J, Jm])

            def length_state(z):
                return length_terms(to_x(z))

        def hess_c(z, y):
            H = (y @ self._hc_const).reshape(nz, nz)          # length (2.11) and move (2.27) rows
            if len(self.tube_rows):                                            # tube rows (sec. 3.4)
                w = np.zeros(m)
                for r, ids in zip(self.tube_rows, self.tube_edges):
                    w[ids] += y[r]
                L, u = length_state(z)
                H += lengths_hessian(L, u, w)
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
        target = np.asarray(com_target, dtype=float).reshape(-1)[:dim - 1]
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
                z_start = z_prev + np.tile(np.concatenate([shift, [0.0]]), nfree)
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
            res = self.sqp.solve(z_prev, fun, cons, self.c_lower, self.c_upper, lin_lo, lin_hi, hess_c=hess_c,
                                 bounds=box)
        x_new = to_x(res.z)
        # acceptance check with the *true* limits (no margin) at the returned point
        c = res.c
        viol = np.maximum(0.0, np.maximum(self.true_lower - c, c - self.true_upper))
        viol[self.true_eq] = np.maximum(0.0, np.abs(c - self.true_lower)[self.true_eq] - planner.eq_tol)
        ground = float(max(0.0, -res.z.reshape(nfree, dim)[:, -1].min(initial=0.0)))
        max_viol = float(max(viol.max(initial=0.0), ground))
        com_err = float(np.max(np.abs(planner.M[:dim - 1] @ x_new.reshape(-1) - target), initial=0.0))
        status, message = res.status, res.message
        if status in ('max_iter', 'stalled') and res.max_violation <= planner.settings.feas_tol:
            # feasible but optimality not certified within the iteration limit: accepted as a
            # feasible step (reported as such), if it passes the check below
            status = 'feasible'
            message = f'feasible after {res.iterations} SQP iterations, optimality not certified ({res.message})'
        if status in ('solved', 'feasible') and (max_viol > 0.0 or com_err > planner.com_tol):
            worst = self.row_names[int(np.argmax(viol))] if viol.max(initial=0.0) >= ground else 'ground'
            status = 'violates_limits'
            message = f'solver point fails the check: violation {max_viol:.3g} ({worst}), COM error {com_err:.3g}'
        if status in ('solved', 'feasible'):
            self._last = (x_new.copy(), res.z - z_prev)
            self._last_y = res.y_nonlinear.copy() if res.y_nonlinear.shape == (self.sqp.p,) else None
        else:
            self._last_y = None
            x_new = x_prev.copy()
        return GreedyStep(status=status, x=x_new, objective=res.f, iterations=res.iterations,
                          qp_iterations=res.qp_iterations, solve_time=res.solve_time,
                          max_violation=max_viol, message=message)


def constraint_report(robot: Robot, x: np.ndarray, x_prev: np.ndarray | None, support,
                      rows: FeasibilityRows | None = None, enforce_rigidity: bool | None = None) -> dict:
    """Evaluate every constraint of 2.24-2.27 at ``x`` with the true limits.

    Returns
    -------
    dict
        ``length_min``, ``length_max`` [m], ``distance_min`` [m], ``angle_min_deg``,
        ``rigidity_index``, ``move_max`` [m] (``nan`` without ``x_prev``), ``ground_min`` [m],
        ``support_shift`` [m] (how far support vertices moved), ``tube_error`` [m],
        ``max_violation`` (largest violation over all rows, in each row's unit) and ``worst``
        (name of the worst row group).
    """
    rows = rows or FeasibilityRows(robot, enforce_rigidity)
    x = np.asarray(x, dtype=float)
    lim = robot.limits
    v = rows.evaluate(x, jacobian=False)
    g = rows.groups
    L = np.sqrt(v[g == 'length'])
    out = {
        'length_min': float(L.min()), 'length_max': float(L.max()),
        'distance_min': float(v[g == 'distance'].min()) if np.any(g == 'distance') else np.inf,
        'angle_min_deg': float(np.degrees(np.arccos(np.clip(v[g == 'angle'].max(), -1, 1))))
        if np.any(g == 'angle') else 180.0,
        'rigidity_index': float(v[g == 'rigidity'][0]) if rows.enforce_rigidity else float('nan'),
        'ground_min': float(x[:, -1].min()),
        'tube_error': float(np.max(np.abs(v[g == 'tube'] - rows.tube_lengths))) if rows.tubes else 0.0,
    }
    viol = {
        'length': max(lim.length_min - out['length_min'], out['length_max'] - lim.length_max),
        'distance': lim.collision_distance - out['distance_min'],
        'angle': lim.angle_min_deg - out['angle_min_deg'],
        'rigidity': (lim.rigidity_index_min - out['rigidity_index']) if rows.enforce_rigidity else -np.inf,
        'ground': -out['ground_min'],
        'tube': out['tube_error'] - 1e-8 * max(1.0, float(rows.tube_lengths.max(initial=1.0))),
    }
    if x_prev is not None:
        x_prev = np.asarray(x_prev, dtype=float)
        mv = np.linalg.norm(x - x_prev, axis=1)
        sup = list(support)
        out['move_max'] = float(mv.max())
        out['support_shift'] = float(mv[sup].max())
        viol['move'] = out['move_max'] - lim.move_max
        viol['support'] = out['support_shift'] - 1e-12
    else:
        out['move_max'] = float('nan')
        out['support_shift'] = 0.0
    worst = max(viol, key=viol.get)
    out['max_violation'] = float(max(viol[worst], 0.0))
    out['worst'] = worst if viol[worst] > 0.0 else ''
    return out


# ----------------------------------------------------------------------------------------------
# planner over waypoints

@dataclass
class GreedyRun:
    """A greedy run through waypoints.

    Attributes
    ----------
    configurations : list of ndarray, shape (n, dim)
        Configuration after every accepted step (after any roll); index 0 is the start.
    supports : list of tuple
        Support after every step (index 0: start).
    rolled : list of bool
        ``rolled[j]``: the robot rolled after step j (interval j-1 -> j is a step plus a roll).
    pre_roll : list of ndarray
        Configuration after step j before rolling (equal to ``configurations[j]`` when it did
        not roll).
    steps : list of GreedyStep
        Every solve (the last one is the failed one when ``success`` is False).
    rolls : list of (int, truss_kinematics.tipping.TipEvent)
    waypoints_reached : int
    success : bool
    reason : str
    """

    configurations: list = field(default_factory=list)
    supports: list = field(default_factory=list)
    rolled: list = field(default_factory=list)
    pre_roll: list = field(default_factory=list)
    steps: list = field(default_factory=list)
    rolls: list = field(default_factory=list)
    waypoints_reached: int = 0
    success: bool = False
    reason: str = ''

    @property
    def solve_times(self) -> np.ndarray:
        return np.array([s.solve_time for s in self.steps])

    def com_path(self, mass: np.ndarray) -> np.ndarray:
        """Centre of mass after every step, shape (N+1, dim)."""
        w = np.asarray(mass, dtype=float)
        w = w / w.sum()
        return np.array([w @ x for x in self.configurations])


class GreedyPlanner:
    """Greedy one-step centre-of-mass planner (sec. 2.6) for any infinitesimally rigid robot.

    Parameters
    ----------
    robot : Robot
    objective : {'delta_length', 'nominal_length', '2.28', '2.29'}
        ``delta_length``: J = ||L(x^j) - L(x^{j-1})||^2 (2.28); ``nominal_length``:
        J = ||L(x^j) - l_N||^2 (2.29).
    nominal_lengths : float or ndarray, shape (m,), optional
        l_N of (2.29); default the initial edge lengths of the robot.
    com_step : float
        Horizontal centre-of-mass step per solve [m].
    enforce_rigidity : bool, optional
        See :class:`FeasibilityRows` (default: not for complete graphs with n >= 5).
    margin : float
        The solver keeps inequality rows this far inside their limits (in each row's unit), so
        the accepted point satisfies the true limits exactly.
    settings : SQPSettings, optional
    predictor : bool
        Start the SQP from the previous step's displacement when the step continues the last
        one (same support, no roll, ``x_prev`` within 1e-6 of the last result), otherwise from
        ``x_prev`` with the free vertices translated onto the centre-of-mass row, and with the
        last solve's multipliers for the constraint curvature; a failed attempt is retried from
        ``x_prev`` cold. Off: always from ``x_prev``, cold.
    fallback : bool
        When a step fails, solve the same problem with SLSQP (:func:`slsqp_step`) before
        declaring it infeasible; such steps carry ``fallback=True`` (counted in ``fallbacks``).
    compiled : bool
        Evaluate with the compiled kernels of :mod:`truss_planner.greedy_kernels` (default) or
        with the numpy reference implementation.
    """

    def __init__(self, robot: Robot, objective: str = 'delta_length', nominal_lengths=None,
                 com_step: float = 0.02, enforce_rigidity: bool | None = None, margin: float = 1e-7,
                 settings: SQPSettings | None = None, predictor: bool = True, compiled: bool = True,
                 fallback: bool = True) -> None:
        if objective not in _OBJ_ALIASES:
            raise ValueError(f'objective must be one of {sorted(_OBJ_ALIASES)}, got {objective!r}')
        if not com_step > 0.0:
            raise ValueError(f'com_step must be positive, got {com_step}')
        self.robot = robot
        self.objective = _OBJ_ALIASES[objective]
        self.com_step = float(com_step)
        self.margin = float(margin)
        self.com_tol = 1e-7
        self.eq_tol = 1e-7
        self.predictor = bool(predictor)
        self.predictor_tol = 1e-6        # x_prev this close to the last result continues its step
        self.compiled = bool(compiled)
        self.fallback = bool(fallback)
        self.fallbacks = 0
        self.rows = FeasibilityRows(robot, enforce_rigidity)
        self.kernel_args = self.rows.kernel_args()
        self.M = mass_matrix(robot)
        d_move = robot.limits.move_max
        self.settings = settings or SQPSettings(trust_radius=2.0 * d_move, step_tol=1e-6,
                                                feas_tol=min(1e-8, 0.5 * margin), max_iter=40, kkt_tol=1e-6)
        L0 = np.linalg.norm(robot.x0[robot.edges[:, 0]] - robot.x0[robot.edges[:, 1]], axis=1)
        if nominal_lengths is None:
            self.l_N = L0
        else:
            l_N = np.broadcast_to(np.asarray(nominal_lengths, dtype=float), L0.shape).copy()
            if not np.all(np.isfinite(l_N)) or np.any(l_N <= 0.0):
                raise ValueError('nominal_lengths must be positive and finite')
            self.l_N = l_N
        self._problems: dict[tuple[int, ...], _SupportProblem] = {}
        self._last_support, self._last_key = None, None

    def reference_lengths(self, x_prev: np.ndarray) -> np.ndarray:
        """The lengths the objective pulls towards: L(x^{j-1}) for (2.28), l_N for (2.29)."""
        if self.objective == 'delta_length':
            E = self.robot.edges
            return np.linalg.norm(x_prev[E[:, 0]] - x_prev[E[:, 1]], axis=1)
        return self.l_N

    def objective_value(self, x: np.ndarray, x_prev: np.ndarray) -> float:
        """J of the planner's objective at ``x`` (2.28 or 2.29)."""
        E = self.robot.edges
        L = np.linalg.norm(x[E[:, 0]] - x[E[:, 1]], axis=1)
        r = L - self.reference_lengths(np.asarray(x_prev, dtype=float))
        return float(r @ r)

    def com(self, x: np.ndarray) -> np.ndarray:
        """Centre of mass (dim,)."""
        return (self.M @ np.asarray(x, dtype=float).reshape(-1))

    def problem(self, support) -> _SupportProblem:
        if support is self._last_support:               # fast path: the same (immutable) tuple
            return self._problems[self._last_key]
        key = tuple(int(v) for v in support)
        if key not in self._problems:
            self._problems[key] = _SupportProblem(self, key)
        if type(support) is tuple:
            self._last_support, self._last_key = support, key
        return self._problems[key]

    def step(self, x_prev: np.ndarray, support, com_target: np.ndarray) -> GreedyStep:
        """One greedy step from ``x_prev`` moving the horizontal centre of mass to ``com_target``.

        Parameters
        ----------
        x_prev : ndarray, shape (n, dim)
        support : sequence of int
            Support vertices (fixed, eq. 2.24).
        com_target : ndarray, shape (dim-1,) or (dim,)
            Horizontal centre of mass after the step (extra components ignored).

        Returns
        -------
        GreedyStep
        """
        x_prev = np.asarray(x_prev, dtype=float)
        if x_prev.shape != (self.robot.n, self.robot.dim) or not np.all(np.isfinite(x_prev)):
            raise ValueError(f'x_prev must be a finite ({self.robot.n}, {self.robot.dim}) array')
        target = np.asarray(com_target, dtype=float).reshape(-1)
        if target.size < self.robot.dim - 1 or not np.all(np.isfinite(target)):
            raise ValueError(f'com_target must hold {self.robot.dim - 1} finite horizontal coordinates')
        t0 = time.perf_counter()
        prob = self.problem(support)
        out = prob.solve(x_prev, target)
        if not out.success and self.fallback:
            # the SQP/OSQP solve failed (or found no feasible step): cross-check with SLSQP on the
            # same problem before reporting the step as infeasible
            alt = slsqp_step(self, x_prev, support, target)
            self.fallbacks += 1
            if alt.success:
                alt.message = f'SLSQP fallback after SQP {out.status} ({out.message}): {alt.message}'
                alt.fallback = True
                prob._last = None
                out = alt
            else:
                out.message += f'; SLSQP fallback: {alt.status} ({alt.message})'
        out.solve_time = time.perf_counter() - t0
        return out

    def follow(self, waypoints: Sequence, x0: np.ndarray | None = None, support=None,
               max_steps: int | None = None, progress=None) -> GreedyRun:
        """Drive the centre of mass through ``waypoints`` (horizontal points) in order.

        Each step moves the horizontal centre of mass ``com_step`` towards the current waypoint
        (less for the last step); after each step the robot settles (rolls) if the centre of mass
        left the support triangle. Stops at the first step that is not solved.

        Parameters
        ----------
        waypoints : sequence of (dim-1,) points
        x0 : ndarray, shape (n, dim), optional
            Start (default ``robot.x0``); must satisfy every constraint.
        support : sequence of int, optional
            Start support (default ``robot.support``).
        max_steps : int, optional
            Step budget (default: 4 x path length / com_step + 200).
        progress : callable, optional
            ``progress(step_index, run)`` after every accepted step.

        Returns
        -------
        GreedyRun
        """
        robot = self.robot
        dim = robot.dim
        x = np.array(robot.x0 if x0 is None else x0, dtype=float)
        support = tuple(robot.support if support is None else support)
        wps = [np.asarray(w, dtype=float).reshape(-1)[:dim - 1] for w in waypoints]
        run = GreedyRun(configurations=[x.copy()], supports=[support], rolled=[False], pre_roll=[x.copy()])
        rep = constraint_report(robot, x, None, support, rows=self.rows)
        if rep['max_violation'] > 0.0:
            run.reason = f"start configuration violates the limits ({rep['worst']}: {rep['max_violation']:.3g})"
            return run
        c = self.com(x)[:dim - 1]
        path = sum(float(np.linalg.norm(b - a)) for a, b in zip([c] + wps[:-1], wps))
        if max_steps is None:
            max_steps = int(4 * path / self.com_step) + 200
        k = 0
        for wi, w in enumerate(wps):
            while True:
                c = self.com(x)[:dim - 1]
                dist = float(np.linalg.norm(w - c))
                if dist <= 1e-6:
                    break
                if k >= max_steps:
                    run.reason = f'step budget of {max_steps} exhausted before waypoint {wi}'
                    run.waypoints_reached = wi
                    return run
                target = w if dist <= self.com_step else c + (w - c) * (self.com_step / dist)
                st = self.step(x, support, target)
                run.steps.append(st)
                k += 1
                if not st.success:
                    run.reason = f'step {k} towards waypoint {wi}: {st.status} ({st.message})'
                    run.waypoints_reached = wi
                    return run
                x_pre = st.x
                rolled = False
                if dim == 3:
                    try:
                        x_new, support_new, events = settle(x_pre, support, robot.mass,
                                                            tol=1e-12, max_tips=12)
                    except TippingError as exc:
                        run.reason = f'step {k} towards waypoint {wi}: {exc}'
                        run.waypoints_reached = wi
                        return run
                    if events:
                        rolled = True
                        for ev in events:
                            run.rolls.append((len(run.configurations), ev))
                        support = support_new
                        x = x_new
                    else:
                        x = x_pre
                else:
                    x = x_pre
                run.configurations.append(x.copy())
                run.pre_roll.append(x_pre.copy())
                run.supports.append(tuple(support))
                run.rolled.append(rolled)
                if progress is not None:
                    progress(k, run)
            run.waypoints_reached = wi + 1
        run.success = True
        run.reason = 'all waypoints reached'
        return run


def trajectory_cost(configurations: Sequence[np.ndarray], edges: np.ndarray, distance: float,
                    rigid_intervals: Sequence[bool] | None = None, pre_roll: Sequence[np.ndarray] | None = None,
                    n_gauss: int = 3) -> float:
    """Cost (2.40): ``J = int_0^1 ||L_dot(x(t))||^2 dt / d``.

    The trajectory is scaled to take unit time with equal time per interval, and node positions
    are interpolated linearly inside an interval (``L_dot = R(x(t)) (x^{j} - x^{j-1}) / dt``,
    integrated with ``n_gauss``-point Gauss-Legendre quadrature). A quasistatic roll is a rigid
    rotation with no length change and takes no time: for an interval that ends in a roll, the
    shape change is the step to ``pre_roll[j]`` (the configuration before rolling).

    Parameters
    ----------
    configurations : sequence of ndarray, shape (n, dim)
    edges : ndarray, shape (m, 2)
    distance : float
        ``d``, the sum of straight-line distances between the waypoints.
    rigid_intervals, pre_roll : optional
        ``rigid_intervals[j]`` (j >= 1): interval j-1 -> j ends in a roll; then ``pre_roll[j]``
        is used as its end.

    Returns
    -------
    float
    """
    X = [np.asarray(x, dtype=float) for x in configurations]
    N = len(X) - 1
    if N <= 0 or distance <= 0.0:
        return 0.0
    E = np.asarray(edges, dtype=int)
    gx, gw = np.polynomial.legendre.leggauss(n_gauss)
    s_nodes, s_w = 0.5 * (gx + 1.0), 0.5 * gw
    dt = 1.0 / N
    total = 0.0
    for j in range(1, N + 1):
        a = X[j - 1]
        b = pre_roll[j] if (rigid_intervals is not None and rigid_intervals[j]) else X[j]
        b = np.asarray(b, dtype=float)
        dx = (b - a)
        for s, w in zip(s_nodes, s_w):
            xs = a + s * dx
            dv = xs[E[:, 0]] - xs[E[:, 1]]
            L = np.linalg.norm(dv, axis=1)
            Ldot = np.einsum('ij,ij->i', dv, dx[E[:, 0]] - dx[E[:, 1]]) / L / dt
            total += w * dt * float(Ldot @ Ldot)
    return total / distance


def slsqp_step(planner: GreedyPlanner, x_prev: np.ndarray, support, com_target: np.ndarray,
               maxiter: int = 200, ftol: float = 1e-12, x_start: np.ndarray | None = None) -> GreedyStep:
    """The same one-step problem (2.23-2.27) solved by scipy's SLSQP (baseline and cross-check).

    Same variables (free vertex coordinates), objective, analytic gradients (the same callbacks,
    compiled or not as the planner is), constraints, margins and acceptance check as
    :meth:`GreedyPlanner.step`. ``x_start`` is the initial guess (default ``x_prev``).
    """
    from scipy.optimize import minimize

    robot = planner.robot
    dim = robot.dim
    prob = planner.problem(support)
    x_prev = np.asarray(x_prev, dtype=float)
    cb = prob.callbacks(x_prev)
    target = np.asarray(com_target, dtype=float).reshape(-1)[:dim - 1]
    Mh = planner.M[:dim - 1]
    nfree = len(prob.free)
    margin = planner.margin
    lo, hi = prob.c_lower, prob.c_upper
    eq = np.concatenate([prob.eq_rows, np.zeros(nfree, dtype=bool)])
    has_lo = np.isfinite(lo) & ~eq
    has_hi = np.isfinite(hi) & ~eq
    ground = np.zeros((nfree, prob.nz))
    ground[np.arange(nfree), np.arange(nfree) * dim + dim - 1] = 1.0
    com_rhs = target - prob.Mh_fixed @ x_prev.reshape(-1)[prob.fixed_cols]
    Mh_free = Mh[:, prob.cols]

    def f(z):
        return cb.fun(z)[0]

    def df(z):
        return cb.fun(z)[1]

    def g_ineq(z):
        c, _ = cb.cons(z)
        return np.concatenate([c[has_lo] - lo[has_lo], hi[has_hi] - c[has_hi], ground @ z - margin])

    def dg_ineq(z):
        _, J = cb.cons(z)
        return np.vstack([J[has_lo], -J[has_hi], ground])

    def h_eq(z):
        c, _ = cb.cons(z)
        return np.concatenate([Mh_free @ z - com_rhs, c[eq] - lo[eq]])

    def dh_eq(z):
        _, J = cb.cons(z)
        return np.vstack([Mh_free, J[eq]])

    t0 = time.perf_counter()
    z0 = cb.z_prev.copy() if x_start is None else np.asarray(x_start, dtype=float).reshape(-1)[prob.cols].copy()
    res = minimize(f, z0, jac=df, method='SLSQP',
                   constraints=[{'type': 'ineq', 'fun': g_ineq, 'jac': dg_ineq},
                                {'type': 'eq', 'fun': h_eq, 'jac': dh_eq}],
                   options={'maxiter': maxiter, 'ftol': ftol})
    c, _ = cb.cons(res.x)
    viol = np.maximum(0.0, np.maximum(prob.true_lower - c, c - prob.true_upper))
    viol[prob.true_eq] = np.maximum(0.0, np.abs(c - prob.true_lower)[prob.true_eq] - planner.eq_tol)
    gmin = float(res.x.reshape(nfree, dim)[:, -1].min(initial=0.0))
    max_viol = float(max(viol.max(initial=0.0), -gmin, 0.0))
    x_new = cb.to_x(res.x)
    com_err = float(np.max(np.abs(Mh @ x_new.reshape(-1) - target), initial=0.0))
    solve_time = time.perf_counter() - t0
    if res.success and max_viol <= 0.0 and com_err <= planner.com_tol:
        status, message = 'solved', str(res.message)
    elif res.success:
        status, message = 'violates_limits', f'{res.message}; violation {max_viol:.3g}, COM error {com_err:.3g}'
    else:
        status, message = ('infeasible' if res.status == 4 else 'failed'), str(res.message)
    return GreedyStep(status=status, x=x_new if status == 'solved' else x_prev.copy(), objective=float(res.fun),
                      iterations=int(res.nit), qp_iterations=0, solve_time=solve_time,
                      max_violation=max_viol, message=message)
