"""Centralised solves (eqs. 4.3-4.4): the reference every distributed result is checked against.

``min_x sum_i J_i(x)  s.t.  A_i x = b_i, G_i x <= h_i for all i``.

- quadratic costs ``J_i = ||D_i x + f_i||^2``: the KKT system (least squares, so redundant
  equality rows held by several agents are fine), or OSQP when there are inequalities;
- distance costs (4.22): Gauss-Newton / trust region (scipy ``least_squares``) in the null space of
  the anchor equalities, with the analytic Jacobian.

Notation
--------
H = 2 sum D_i^T D_i, g = 2 sum D_i^T f_i: the centralised quadratic ``1/2 x^T H x + g^T x``.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Optional

import numpy as np

from .consensus import AdmmError, LocalProblem
from .estimation import DistanceProblem, distance_jacobian, distance_residuals

__all__ = ['stack_constraints', 'solve_quadratic', 'solve_qp', 'solve_distance', 'total_cost']


def stack_constraints(problems: Sequence[LocalProblem]):
    """All agents' rows: ``(A, b, G, h)`` stacked."""
    A = np.vstack([p.A for p in problems])
    b = np.concatenate([p.b for p in problems])
    G = np.vstack([p.G for p in problems])
    h = np.concatenate([p.h for p in problems])
    return A, b, G, h


def total_cost(problems: Sequence[LocalProblem], x: np.ndarray) -> float:
    """``sum_i J_i(x)`` (eq. 4.3)."""
    return float(sum(p.cost(x) for p in problems))


def solve_qp(H: np.ndarray, g: np.ndarray, A: np.ndarray, b: np.ndarray,
             G: Optional[np.ndarray] = None, h: Optional[np.ndarray] = None,
             eps: float = 1e-10) -> np.ndarray:
    """``min 1/2 x^T H x + g^T x  s.t.  A x = b, G x <= h``; shape (nv,).

    Equality-only problems use the KKT system (lstsq); with inequalities OSQP (polished).
    """
    nv = H.shape[0]
    if G is None or G.shape[0] == 0:
        a = A.shape[0]
        K = np.block([[H, A.T], [A, np.zeros((a, a))]])
        rhs = np.concatenate([-g, b])
        sol = np.linalg.lstsq(K, rhs, rcond=1e-12)[0]
        return sol[:nv]
    import osqp
    from scipy import sparse
    Ac = np.vstack([A, G])
    lo = np.concatenate([b, np.full(G.shape[0], -np.inf)])
    up = np.concatenate([b, h])
    solver = osqp.OSQP()
    solver.setup(P=sparse.csc_matrix(np.triu(H)), q=g, A=sparse.csc_matrix(Ac), l=lo, u=up,
                 eps_abs=eps, eps_rel=eps, max_iter=200000, polishing=True, verbose=False)
    res = solver.solve(raise_error=False)
    if (res.x is None or not np.all(np.isfinite(res.x))
            or not str(res.info.status).startswith('solved')):
        raise AdmmError(f'centralised QP failed: {res.info.status}')
    return np.asarray(res.x, dtype=float)


def solve_quadratic(problems: Sequence[LocalProblem]) -> np.ndarray:
    """Centralised minimiser of ``sum_i ||D_i x + f_i||^2`` under all agents' constraints."""
    H = sum(2.0 * p.D.T @ p.D for p in problems)
    g = sum(2.0 * p.D.T @ p.f for p in problems)
    A, b, G, h = stack_constraints(problems)
    return solve_qp(H, g, A, b, G, h)


def solve_distance(problems: Sequence[DistanceProblem], x0: np.ndarray,
                   tol: float = 1e-14) -> np.ndarray:
    """Centralised local minimiser of eq. 4.22 (all agents' rows) from ``x0`` under the anchors.

    The anchors ``A x = b`` are eliminated: ``x = x_p + Z y`` with ``Z`` a null-space basis.
    """
    from scipy.linalg import null_space
    from scipy.optimize import least_squares
    dim = problems[0].dim
    pairs = np.vstack([p.pairs for p in problems])
    lengths = np.concatenate([p.lengths for p in problems])
    sw = np.sqrt(np.concatenate([p.weights for p in problems]))
    A, b, _, _ = stack_constraints(problems)
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    if A.shape[0]:
        Z = null_space(A)
        xp = np.linalg.lstsq(A, b, rcond=None)[0]
        xp = xp + Z @ (Z.T @ (x0 - xp))     # start at the projection of x0 onto A x = b
    else:
        Z = np.eye(x0.size)
        xp = x0.copy()

    def fun(y):
        return sw * distance_residuals(xp + Z @ y, pairs, lengths, dim)

    def jac(y):
        return (sw[:, None] * distance_jacobian(xp + Z @ y, pairs, dim)) @ Z

    res = least_squares(fun, np.zeros(Z.shape[1]), jac=jac, xtol=tol, ftol=tol, gtol=tol,
                        method='trf', max_nfev=2000)
    return xp + Z @ res.x


def solve_control(robot, x: np.ndarray, support: Sequence[int], commands: Sequence = (),
                  spec=None, x_dot_ref: Optional[np.ndarray] = None,
                  contacts: Optional[Sequence[bool]] = None, **spec_kwargs) -> np.ndarray:
    """Centralised control problem (4.28)-(4.30) built from the *global* matrices of
    :mod:`truss_kinematics` (independent of the per-agent split of :mod:`admm_node.control`).

    Cost ``w_edge ||R x_dot||^2`` (4.23; cost 'rate') + ``w_track ||x_dot - x_dot_ref||^2`` over
    the tracked vertices (cost 'nominal': ``x_dot_ref = -k R^T (L - L_nom)``, eq. 4.25) +
    ``eps ||x_dot||^2``, subject to ``C x_dot = 0`` (4.26; ``contact_matrix``), the commands
    (4.27), the tube-length rows ``T x_dot = 0`` of an isoperimetric robot and the barrier rows
    ``J_g x_dot <= max(-gamma (g + b), 0)`` of every feasibility constraint within its margin
    (global rows from :func:`truss_kinematics.constraints.constraints`, same activation rule as
    :func:`admm_node.control.barrier_rows`), with the restoring term
    ``w_restore ((J_g x_dot + gamma (g + b)) / ||J_g||)^2`` of each row inside its buffer band
    (its target speed along ``J_g`` capped at ``restore_speed``).

    Parameters
    ----------
    spec : admm_node.control.ControlSpec, optional
        Settings; default ``control_spec(robot, **spec_kwargs)``.
    x_dot_ref : ndarray, shape (n*dim,), optional
        Tracking reference (cost 'rate': adds the tracking term).
    contacts : sequence of bool, shape (n,), optional
        Which vertices are feet (default: ``support``).

    Returns
    -------
    ndarray, shape (n*dim,)
    """
    from dataclasses import replace as _replace

    from truss_kinematics.constraints import constraints
    from truss_kinematics.isoperimetric import tube_length_rows
    from truss_kinematics.mass import mass_matrix
    from truss_kinematics.rigidity import contact_matrix, edge_lengths, rigidity_matrix

    from .control import ComVelocity, HoldCommand, NodeVelocity, control_spec, rigidity_index_rows
    if spec is None:
        spec = control_spec(robot, **spec_kwargs)
    n, dim = robot.n, robot.dim
    nv = n * dim
    x = np.asarray(x, dtype=float).reshape(n, dim)
    R = rigidity_matrix(x, robot.edges)
    L = edge_lengths(x, robot.edges)
    feet = [int(v) for v in support] if contacts is None else \
        [v for v in range(n) if contacts[v]]
    pinned = spec.feet == 'pinned'
    H, g = np.zeros((nv, nv)), np.zeros(nv)
    if spec.cost == 'rate':
        H += 2.0 * spec.w_edge * R.T @ R
    ref = x_dot_ref
    if ref is None and spec.cost == 'nominal':
        ref = -spec.k * R.T @ (L - spec.L_nom)
    if ref is not None:
        w = np.ones(nv)
        if pinned:
            for v in feet:
                w[v * dim:(v + 1) * dim] = 0.0
        H += 2.0 * spec.w_track * np.diag(w)
        g += -2.0 * spec.w_track * w * np.asarray(ref, dtype=float).reshape(nv)
    H += 2.0 * spec.eps * np.eye(nv)
    A_rows, b_rows = [], []
    if feet:
        C = contact_matrix(feet, n, dim, minimal=not pinned, x=x)
        A_rows.append(C)
        b_rows.append(np.zeros(C.shape[0]))
    for cmd in commands:
        if isinstance(cmd, NodeVelocity):
            row = np.zeros((dim, nv))
            row[:, cmd.vertex * dim:(cmd.vertex + 1) * dim] = np.eye(dim)
            A_rows.append(row)
            b_rows.append(np.asarray(cmd.velocity, dtype=float))
        elif isinstance(cmd, ComVelocity):
            A_rows.append(mass_matrix(robot))
            b_rows.append(np.asarray(cmd.velocity, dtype=float))
        elif isinstance(cmd, HoldCommand):
            A_rows.append(np.eye(nv))
            b_rows.append(np.zeros(nv))
        else:
            raise AdmmError(f'unknown command {cmd!r}')
    if robot.is_isoperimetric:
        T = tube_length_rows(robot, x)
        A_rows.append(T)
        b_rows.append(np.zeros(T.shape[0]))
    A = np.vstack(A_rows) if A_rows else np.zeros((0, nv))
    b = np.concatenate(b_rows) if b_rows else np.zeros(0)
    G_rows, h_rows = [], []

    def barrier(J_g: np.ndarray, rate: float) -> None:
        # J_g x_dot <= max(rate, 0); inside the band (rate < 0) the restoring term
        # w_restore (u . x_dot - rho)^2 of admm_node.control: u the unit gradient, rho the
        # target speed along it, at most restore_speed
        nonlocal H, g
        G_rows.append(J_g)
        h_rows.append(max(rate, 0.0))
        if spec.w_restore > 0 and rate < 0:
            nrm = float(np.linalg.norm(J_g))
            u = J_g / nrm
            rho = max(rate / nrm, -spec.restore_speed)
            H = H + 2.0 * spec.w_restore * np.outer(u, u)
            g = g - 2.0 * spec.w_restore * rho * u

    if spec.inequalities:
        lim = _replace(robot.limits, length_min=spec.length_min, length_max=spec.length_max,
                       collision_distance=max(spec.collision_distance, 1e-9),
                       angle_min_deg=max(spec.angle_min_deg, 1e-9),
                       rigidity_index_min=spec.rigidity_index_min)
        inc = ['length_min', 'length_max']
        inc += ['collision'] if spec.collision_distance > 0 else []
        inc += ['angle'] if spec.angle_min_deg > 0 else []
        cs = constraints(_replace(robot, limits=lim), x, rigidity=False, ground=False,
                         include=tuple(inc))
        th = np.radians(spec.angle_min_deg)
        for r in range(len(cs)):
            k, val, lm = str(cs.kind[r]), float(cs.value[r]), float(cs.limit[r])
            if k == 'length_min':
                dist, mg, buf = val - lm, spec.margin_length, 2 * val * spec.buffer_length
            elif k == 'length_max':
                dist, mg, buf = lm - val, spec.margin_length, 2 * val * spec.buffer_length
            elif k == 'collision':
                dist, mg, buf = val - lm, spec.margin_collision, spec.buffer_collision
            elif k == 'angle':
                dist, mg = val - lm, spec.margin_angle
                buf = np.cos(th) - np.cos(th + np.radians(spec.buffer_angle))
            else:
                raise AdmmError(f'unexpected constraint kind {k!r}')
            if dist < mg and np.all(np.isfinite(cs.J[r])) and np.any(cs.J[r] != 0):
                barrier(cs.J[r], -spec.gamma * (cs.g[r] + buf))
        if spec.rigidity_index_min > 0:        # eq. 2.17: every eigenvalue near the limit
            for _, rho_k, grad in rigidity_index_rows(x, robot.edges, spec.rigidity_index_min,
                                                      spec.margin_rigidity):
                barrier(-grad, -spec.gamma * (spec.rigidity_index_min - rho_k
                                              + spec.buffer_rigidity))
        if spec.ground:
            up = dim - 1
            for v in range(n):
                if v not in set(feet) and x[v, up] < spec.margin_ground:
                    row = np.zeros(nv)
                    row[v * dim + up] = -1.0
                    barrier(row, -spec.gamma * (spec.buffer_ground - x[v, up]))
    G = np.vstack(G_rows) if G_rows else np.zeros((0, nv))
    h = np.array(h_rows) if h_rows else np.zeros(0)
    return solve_qp(H, g, A, b, G, h)
