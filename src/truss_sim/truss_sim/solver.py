"""Vertex positions from edge lengths, the support held (Newton with warm start; pure, no rclpy).

Given target edge lengths ``L*`` and the current configuration ``x`` (the warm start), find ``x'``
with ``||p_i - p_j|| = L*_k`` for every edge (eq. 2.1) while the ground contact holds (sec. 2.4.3).
The contact is imposed by parametrising the vertex positions with only the coordinates
that may move::

    x' = x + P theta          x, x' : (n, dim) stacked row-major, P : (n*dim, f)

Support modes (``mode``):

``'pinned'``  every support vertex is fixed in every coordinate (feet never slide). Edges between
              two support vertices cannot change length; a target that changes one is refused.
``'sliding'`` the dissertation's minimal contact constraint ``C`` (sec. 2.4.3, eq. 2.4): foot ``a``
              fixed in all coordinates; foot ``b`` fixed vertically and across the line ``a -> b``
              (it may slide along the horizontal direction of ``b - a``); in 3D foot ``c`` is fixed
              vertically only. The horizontal direction of ``b - a`` replaces the world axis of the
              text, so the constraint stays independent of the edge ``ab`` at any heading.
              In 2D there is no vertical: ``a`` is fixed, ``b`` slides along ``b - a``.

Newton's method solves ``r(theta) = L(x + P theta) - L* = 0`` with the Jacobian ``J = R(x) P``
(``R`` the scaled rigidity matrix of eq. 2.3; this is ``H = [R; C]`` of eq. 2.4 with ``C``
eliminated). ``J`` is assembled edge by edge as ``J[k] = u_k (P_i - P_j)`` with the unit edge
vector ``u_k`` (a private fast form of ``truss_kinematics.rigidity.rigidity_matrix(x) @ P``, checked
against it in the tests).
When ``J`` is square it is LU-factorised; when there are more equations than unknowns
(over-constrained networks, sec. 2.4.5) the Gauss-Newton normal equations are used and the residual
must still vanish (otherwise the lengths are inconsistent), unless ``strain_max > 0``: then the
members are compliant (each an actuator in series with a stiff spring of equal stiffness), the
least-squares point ``min ||L(x') - L*||^2`` is the equilibrium, and it is accepted while every
member's strain ``|L_k - L*_k| / L*_k`` stays within ``strain_max``. Independently driven
actuators of an over-constrained truss (K5: ten members, nine shape coordinates) never hold
their lengths consistent to 1e-9; real members take up the difference as strain.
A backtracking line search keeps
``||r||`` decreasing. The solve is refused (``SolveResult.ok`` false, with a reason) when it does
not converge, when the configuration is singular (reciprocal condition number of ``J`` or ``J^T J``
below ``rcond_min``: not infinitesimally rigid, eq. 2.5 undefined), or when a vertex would jump
farther than ``max_vertex_step`` (a jump to another solution branch).

Notation
--------
n, dim  vertices and dimension; ``x`` is ``(n, dim)``
m       edges; ``edges`` is ``(m, 2)``
L*      target edge lengths, shape (m,)
R       scaled rigidity matrix (eq. 2.3), shape (m, n*dim)
P       basis of the admissible vertex displacements, shape (n*dim, f)
J       ``R P`` restricted to the edges that involve a movable coordinate
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from truss_kinematics.rigidity import edge_lengths

__all__ = ['SUPPORT_MODES', 'SolveResult', 'NewtonSystem', 'displacement_basis', 'newton_system',
           'solve_positions']

SUPPORT_MODES = ('pinned', 'sliding')


@dataclass(frozen=True)
class SolveResult:
    """Outcome of :func:`solve_positions`.

    Attributes
    ----------
    ok : bool
    x : ndarray, shape (n, dim)
        The solution (a copy of the warm start when ``ok`` is false).
    reason : str
        Why the solve was refused; empty when ``ok``.
    iterations : int
        Newton iterations used.
    max_relative_error : float
        ``max_k |L_k(x) - L*_k| / L*_k`` at the returned ``x``.
    rcond : float
        Reciprocal condition number estimate of the final Newton matrix (1-norm, LAPACK gecon).
    """

    ok: bool
    x: np.ndarray
    reason: str
    iterations: int
    max_relative_error: float
    rcond: float


def displacement_basis(x: np.ndarray, support: tuple[int, ...], mode: str) -> np.ndarray:
    """Basis ``P`` of the vertex displacements the ground contact admits (module docstring).

    Parameters
    ----------
    x : ndarray, shape (n, dim)
        Current configuration (sets the sliding direction of foot b).
    support : tuple of int
        Support vertices ``(a, b, c)`` in 3D, ``(a, b)`` in 2D.
    mode : {'pinned', 'sliding'}

    Returns
    -------
    ndarray, shape (n*dim, f)
        Orthonormal columns; ``f = n*dim - 3*len(support)`` (pinned) or ``n*dim - d(d+1)/2``
        (sliding).
    """
    if mode not in SUPPORT_MODES:
        raise ValueError(f'support_mode: expected one of {SUPPORT_MODES}, got {mode!r}')
    n, dim = x.shape
    columns: list[np.ndarray] = []
    fixed = set(support)
    for i in range(n):
        if i in fixed:
            continue
        for j in range(dim):
            e = np.zeros(n * dim)
            e[i * dim + j] = 1.0
            columns.append(e)
    if mode == 'sliding':
        a, b = support[0], support[1]
        w = np.array(x[b] - x[a], dtype=float)
        if dim == 3:
            w[2] = 0.0
        norm = float(np.linalg.norm(w))
        if norm < 1e-12:
            raise ValueError(f'support feet {a} and {b} coincide (horizontally): sliding direction '
                             'undefined')
        e = np.zeros(n * dim)
        e[b * dim:(b + 1) * dim] = w / norm
        columns.append(e)
        if dim == 3:
            c = support[2]
            for j in (0, 1):
                e = np.zeros(n * dim)
                e[c * dim + j] = 1.0
                columns.append(e)
    if not columns:
        return np.zeros((n * dim, 0))
    return np.stack(columns, axis=1)


@dataclass(frozen=True)
class NewtonSystem:
    """The fixed structure of the position solve for one support (build with :func:`newton_system`).

    Attributes
    ----------
    P : ndarray, shape (n*dim, f)
        :func:`displacement_basis`.
    active : ndarray of bool, shape (m,)
        Edges with at least one movable coordinate (the Newton equations); the others join two
        fixed vertices and are consistency checks.
    E : ndarray of int, shape (m_a, 2)
        The active edges.
    D : ndarray, shape (m_a, dim, f)
        ``P_i - P_j`` (rows of P of the edge's two vertices), so that the Jacobian of the active
        lengths is ``J[k] = u_k @ D[k]`` with ``u_k = (p_i - p_j) / L_k`` (eq. 2.3 times P).
    """

    P: np.ndarray
    active: np.ndarray
    E: np.ndarray
    D: np.ndarray


def newton_system(x: np.ndarray, edges: np.ndarray, support: tuple[int, ...],
                  mode: str) -> NewtonSystem:
    """Precompute the structure of :func:`solve_positions` for one support (see NewtonSystem)."""
    n, dim = x.shape
    P = displacement_basis(x, support, mode)
    moved = np.abs(P).sum(axis=1) > 0.0
    vertex_moves = moved.reshape(n, dim).any(axis=1)
    active = vertex_moves[edges[:, 0]] | vertex_moves[edges[:, 1]]
    E = np.ascontiguousarray(edges[active])
    Pb = P.reshape(n, dim, P.shape[1])
    D = Pb[E[:, 0]] - Pb[E[:, 1]]
    return NewtonSystem(P=P, active=active, E=E, D=D)


def _lengths(xv: np.ndarray, E: np.ndarray, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Edge vectors and lengths of ``E`` for a stacked configuration ``xv`` (n*dim,)."""
    X = xv.reshape(-1, dim)
    d = X[E[:, 0]] - X[E[:, 1]]
    return d, np.sqrt(np.einsum('ij,ij->i', d, d))


def _factor(A: np.ndarray) -> tuple[tuple, float]:
    """LU factors of a square matrix (LAPACK getrf) and its reciprocal 1-norm condition (gecon)."""
    lu, piv, info = _getrf(A)
    if info > 0:
        return (lu, piv), 0.0
    anorm = float(np.abs(A).sum(axis=0).max()) if A.size else 0.0
    if anorm == 0.0:
        return (lu, piv), 0.0
    rcond, info = _gecon(lu, anorm, norm='1')
    return (lu, piv), float(rcond) if info == 0 else 0.0


_getrf = sla.lapack.get_lapack_funcs('getrf', dtype=np.float64)
_getrs = sla.lapack.get_lapack_funcs('getrs', dtype=np.float64)
_gecon = sla.lapack.get_lapack_funcs('gecon', dtype=np.float64)


def solve_positions(x: np.ndarray, edges: np.ndarray, L_target: np.ndarray,
                    support: tuple[int, ...], mode: str = 'pinned', *,
                    tol: float = 1e-9, max_iterations: int = 30, rcond_min: float = 1e-10,
                    max_vertex_step: float = np.inf, P: np.ndarray | None = None,
                    max_length_change: float = 0.02, system: NewtonSystem | None = None,
                    x_guess: np.ndarray | None = None, strain_max: float = 0.0) -> SolveResult:
    """Solve the vertex positions that meet ``L_target`` with the support held (module docstring).

    Parameters
    ----------
    x : ndarray, shape (n, dim)
        The current configuration (it satisfies the contact); the default warm start.
    edges : ndarray of int, shape (m, 2)
    L_target : ndarray, shape (m,)
        Target edge lengths [m], all positive.
    support : tuple of int
    mode : {'pinned', 'sliding'}
    tol : float
        Required ``max_k |L_k - L*_k| / L*_k``; Newton iterates until 1e-3 of it (or no further
        progress) and refuses when ``tol`` itself is not met.
    max_iterations : int
    rcond_min : float
        Refuse when the reciprocal condition number of the Newton matrix is below this.
    max_vertex_step : float
        Refuse when a vertex moves farther than this [m].
    P : ndarray, shape (n*dim, f), optional
        Precomputed :func:`displacement_basis` (ignored when ``system`` is given).
    max_length_change : float
        Larger length changes are followed by continuation: the targets move from the current
        lengths to ``L_target`` in equal sub-steps of at most this much [m], each solved from the
        previous one, so the solution stays on the branch the motion follows.
    system : NewtonSystem, optional
        Precomputed :func:`newton_system` for this support (it depends only on the support and,
        in sliding mode, on the direction ``b - a``).
    x_guess : ndarray, shape (n, dim), optional
        A better warm start (e.g. extrapolated from the last step); it must satisfy the contact
        like ``x``. Used when its length residual is smaller than that of ``x``.
    strain_max : float
        Over-constrained trusses only: accept the least-squares configuration when no member's
        relative length error exceeds this (compliant members, module docstring); 0: the
        lengths must be met to ``tol``.

    Returns
    -------
    SolveResult
    """
    x = np.asarray(x, dtype=float)
    L_target = np.asarray(L_target, dtype=float)
    if system is None:
        if P is None:
            system = newton_system(x, edges, support, mode)
        else:
            n, dim = x.shape
            moved = np.abs(P).sum(axis=1) > 0.0
            vm = moved.reshape(n, dim).any(axis=1)
            active = vm[edges[:, 0]] | vm[edges[:, 1]]
            E = np.ascontiguousarray(edges[active])
            Pb = P.reshape(n, dim, P.shape[1])
            system = NewtonSystem(P=P, active=active, E=E, D=Pb[E[:, 0]] - Pb[E[:, 1]])
    L_now = edge_lengths(x, edges)
    change = float(np.max(np.abs(L_target - L_now))) if L_now.size else 0.0
    n_sub = max(1, int(np.ceil(change / max_length_change)))
    if n_sub == 1:
        return _newton(x, edges, L_target, L_now, tol, max_iterations, rcond_min, max_vertex_step,
                       system, x_guess, strain_max)
    x_cur, iterations = x, 0
    for k in range(1, n_sub + 1):
        L_k = L_target if k == n_sub else L_now + (L_target - L_now) * (k / n_sub)
        res = _newton(x_cur, edges, L_k, edge_lengths(x_cur, edges), tol, max_iterations, rcond_min,
                      np.inf, system, None, strain_max)
        iterations += res.iterations
        if not res.ok:
            return SolveResult(False, x.copy(), res.reason, iterations, res.max_relative_error,
                               res.rcond)
        x_cur = res.x
    jump = np.linalg.norm(x_cur - x, axis=1)
    if float(jump.max()) > max_vertex_step:
        v = int(np.argmax(jump))
        return SolveResult(False, x.copy(), f'vertex {v} would move {jump[v]:.3f} m in one step '
                           f'(> max_vertex_step {max_vertex_step} m)', iterations,
                           res.max_relative_error, res.rcond)
    return SolveResult(True, x_cur, '', iterations, res.max_relative_error, res.rcond)


def _newton(x: np.ndarray, edges: np.ndarray, L_target: np.ndarray, L_now: np.ndarray, tol: float,
            max_iterations: int, rcond_min: float, max_vertex_step: float, system: NewtonSystem,
            x_guess: np.ndarray | None, strain_max: float = 0.0) -> SolveResult:
    """Newton / Gauss-Newton from ``x`` (or ``x_guess``) towards ``L_target`` (one sub-step)."""
    n, dim = x.shape
    P, active, E, D = system.P, system.active, system.E, system.D
    x0 = x.copy()

    def fail(reason: str, it: int, err: float, rcond: float) -> SolveResult:
        return SolveResult(False, x0.copy(), reason, it, err, rcond)

    # Edges between two fixed vertices are consistency checks (pinned feet do not slide).
    rel_now = np.abs(L_now - L_target) / L_target
    # (compliant members, strain_max > 0: such an edge may be strained as far as any other)
    fixed_bad = np.flatnonzero(~active & (rel_now > max(tol, strain_max)))
    if fixed_bad.size:
        k = int(fixed_bad[0])
        i, j = (int(v) for v in edges[k])
        return fail(f'edge {k} between support vertices {i} and {j} would change length by '
                    f'{L_target[k] - L_now[k]:+.3e} m, but pinned feet do not slide', 0,
                    float(rel_now.max()), np.nan)
    Lt = L_target[active]
    f = P.shape[1]
    if f == 0:
        err = float(rel_now.max()) if rel_now.size else 0.0
        return SolveResult(True, x0.copy(), '', 0, err, 1.0)
    if E.shape[0] < f:
        return fail(f'not rigid: {E.shape[0]} length equations for {f} free coordinates',
                    0, float(rel_now.max()), 0.0)
    square = E.shape[0] == f
    xv = x.reshape(-1).copy()
    d, L = _lengths(xv, E, dim)
    r = L - Lt
    if x_guess is not None:
        xg = np.asarray(x_guess, dtype=float).reshape(-1)
        dg, Lg = _lengths(xg, E, dim)
        if float((Lg - Lt) @ (Lg - Lt)) < float(r @ r):
            xv, d, L, r = xg.copy(), dg, Lg, Lg - Lt
    goal = tol * 1e-3
    rcond = np.nan
    it = 0
    for it in range(1, max_iterations + 1):
        J = np.einsum('kd,kdf->kf', d / L[:, None], D)     # R(x) P restricted to the active edges
        if square:
            (lu, piv), rcond = _factor(J)
            rhs = -r
        else:
            (lu, piv), rcond = _factor(J.T @ J)
            rcond = float(np.sqrt(rcond))                   # cond(J^T J) = cond(J)^2
            rhs = -(J.T @ r)
        if not rcond >= rcond_min:
            return fail(f'singular configuration (reciprocal condition number {rcond:.2e} < '
                        f'{rcond_min:.1e}): the truss is not infinitesimally rigid here', it,
                        float(np.max(np.abs(r) / Lt)), rcond)
        delta, _info = _getrs(lu, piv, rhs)
        dx = P @ delta
        norm0 = float(r @ r)
        step = 1.0
        for _ in range(12):
            xv_try = xv + step * dx
            d_try, L_try = _lengths(xv_try, E, dim)
            r_try = L_try - Lt
            if float(r_try @ r_try) < norm0 or norm0 == 0.0:
                break
            step *= 0.5
        else:
            break                                           # no descent: stalled
        xv, d, L, r = xv_try, d_try, L_try, r_try
        if float(np.max(np.abs(r) / Lt)) <= goal or float(np.max(np.abs(step * dx))) < 1e-15:
            break
    x_new = xv.reshape(n, dim)
    err_all = np.abs(edge_lengths(x_new, edges) - L_target) / L_target
    err = float(err_all.max())
    compliant = not square and np.isfinite(err) and err <= strain_max
    if not np.isfinite(err) or (err > tol and not compliant):
        k = int(np.nanargmax(err_all)) if np.isfinite(err_all).any() else 0
        kind = 'inconsistent lengths' if not square else 'Newton did not converge'
        return fail(f'no configuration meets the edge lengths ({kind}; edge {k} off by '
                    f'{err_all[k]:.2e} relative after {it} iterations)', it, err, rcond)
    moves = np.sqrt(np.einsum('ij,ij->i', x_new - x0, x_new - x0))
    if float(moves.max()) > max_vertex_step:
        v = int(np.argmax(moves))
        return fail(f'vertex {v} would move {moves[v]:.3f} m in one step (> max_vertex_step '
                    f'{max_vertex_step} m)', it, err, rcond)
    return SolveResult(True, x_new.copy(), '', it, err, rcond)
