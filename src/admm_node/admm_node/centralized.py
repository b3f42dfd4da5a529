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

from typing import Optional, Sequence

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
                  cost: str = 'rate', k: float = 1.0, L_nom: Optional[np.ndarray] = None,
                  inequalities: bool = True, inequality_margin: float = 0.05,
                  inequality_gain: float = 1.0, ground_margin: float = 0.02,
                  collision_distance: Optional[float] = None,
                  angle_min_deg: Optional[float] = None,
                  angle_margin_deg: float = 5.0, feet: str = 'minimal') -> np.ndarray:
    """Centralised control problem (4.28)-(4.29) built from the *global* matrices of
    :mod:`truss_kinematics` (independent of the per-agent split of :mod:`admm_node.control`).

    ``min ||R x_dot||^2`` (4.23) or ``min ||x_dot + k R^T (L - L_nom)||^2`` (4.25) subject to
    ``C x_dot = 0`` (4.26), the commands (4.27), the tube-length rows of an isoperimetric robot and
    the active length/ground/collision/angle inequalities (same activation rules as
    :mod:`admm_node.control`, global rows from :func:`truss_kinematics.constraints.constraints`).
    ``collision_distance`` / ``angle_min_deg`` default to the robot's limits; ``feet`` is
    ``'minimal'`` (sec. 2.4.3) or ``'pinned'`` (all foot coordinates). Returns ``x_dot``,
    shape (n*dim,).
    """
    from truss_kinematics.isoperimetric import tube_length_rows
    from truss_kinematics.mass import mass_matrix
    from truss_kinematics.rigidity import contact_matrix, edge_lengths, rigidity_matrix

    from .control import ComVelocity, HoldCommand, NodeVelocity
    n, dim = robot.n, robot.dim
    nv = n * dim
    x = np.asarray(x, dtype=float).reshape(n, dim)
    R = rigidity_matrix(x, robot.edges)
    L = edge_lengths(x, robot.edges)
    if cost == 'rate':
        H, g = 2.0 * R.T @ R, np.zeros(nv)
    elif cost == 'nominal':
        L_nom = edge_lengths(robot.x0, robot.edges) if L_nom is None else np.asarray(L_nom)
        ref = -k * R.T @ (L - L_nom)
        H, g = 2.0 * np.eye(nv), -2.0 * ref
    else:
        raise AdmmError(f'unknown cost {cost!r}')
    A_rows = [contact_matrix(list(support), n, dim, minimal=feet != 'pinned', x=x)]
    b_rows = [np.zeros(A_rows[0].shape[0])]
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
    A = np.vstack(A_rows)
    b = np.concatenate(b_rows)
    G_rows, h_rows = [], []
    if inequalities:
        lim = robot.limits
        for e in range(robot.m):
            if L[e] > lim.length_max - inequality_margin:
                G_rows.append(R[e])
                h_rows.append(inequality_gain * (lim.length_max - L[e]))
            if L[e] < lim.length_min + inequality_margin:
                G_rows.append(-R[e])
                h_rows.append(inequality_gain * (L[e] - lim.length_min))
        up = dim - 1
        for v in range(n):
            if v not in set(int(s) for s in support) and x[v, up] < ground_margin:
                row = np.zeros(nv)
                row[v * dim + up] = -1.0
                G_rows.append(row)
                h_rows.append(inequality_gain * x[v, up])
        if collision_distance is None:
            collision_distance = lim.collision_distance
        if angle_min_deg is None:
            angle_min_deg = lim.angle_min_deg
        from truss_kinematics.constraints import constraints
        inc = tuple(k for k, on in (('collision', collision_distance > 0),
                                    ('angle', angle_min_deg > 0)) if on)
        if inc:
            from dataclasses import replace
            cs = constraints(replace(robot, limits=replace(
                lim, collision_distance=max(collision_distance, 1e-9),
                angle_min_deg=max(angle_min_deg, 1e-9))), x, rigidity=False, ground=False,
                include=inc)
            for r in range(len(cs)):
                if cs.kind[r] == 'collision':
                    active = cs.value[r] < collision_distance + inequality_margin
                else:
                    active = cs.value[r] < angle_min_deg + angle_margin_deg
                if active:
                    G_rows.append(cs.J[r])
                    h_rows.append(-inequality_gain * cs.g[r])
    G = np.vstack(G_rows) if G_rows else np.zeros((0, nv))
    h = np.array(h_rows) if h_rows else np.zeros(0)
    return solve_qp(H, g, A, b, G, h)
