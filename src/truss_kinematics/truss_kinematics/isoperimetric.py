"""Isoperimetric robots: tube matrix B, module encoder positions, tube-length invariants and the
roller Jacobian J_theta (sec. 3.4, idealised kinematics).

This is the idealised model (edges meet exactly at the joints). The offset model of sec. 3.4.1
(eqs. 3.16-3.20: points A, B, D per module, R_node, R_bisect, R_planar) is
:mod:`truss_kinematics.offsets`.

Notation
--------
s        (n_modules,) encoder positions: arc length from the tube start to the module
         (passive module: s = 0); edge k of a tube has length ``s_{k+1} - s_k``, ``s_N``
         = tube length
B        (n_modules, m) with ``L_dot = B^T s_dot`` (eq. 3.14, signs per docs/errata.md): column of
         tube edge k has -1 at the module of stop k and +1 at the module of stop k+1 (mod N)
B_a      rows of B of the active modules (passive modules removed, sec. 3.4)
theta    roller angles, ``s = r_roller theta``
J_theta  (n*dim, n_active), ``x_dot = H^{-1} [B_a^T; 0] r_roller theta_dot`` (eq. 3.15)
T        (n_tubes, n*dim) tube-length rows: ``T x_dot`` = rate of each tube's total length
"""
from __future__ import annotations

import numpy as np

from .model import Robot
from .rigidity import H_matrix, edge_lengths, rigidity_matrix

__all__ = [
    'B_matrix', 'B_active', 'module_positions', 'edge_lengths_from_modules', 'tube_lengths',
    'tube_length_rows', 'J_theta', 'module_rates', 'tube_edge_mask',
]


def B_matrix(robot: Robot) -> np.ndarray:
    """Tube matrix B with ``L_dot = B^T s_dot`` (eq. 3.14); shape (n_modules, m).

    Edges that belong to no tube have a zero column (fixed length).
    """
    B = np.zeros((robot.n_modules, robot.m))
    first = 0
    for tube in robot.tubes:
        N = len(tube.stops)
        for k, e in enumerate(tube.edge_ids):
            B[first + k, e] -= 1.0
            B[first + (k + 1) % N, e] += 1.0
        first += N
    return B


def B_active(robot: Robot) -> np.ndarray:
    """Rows of B of the active modules; shape (n_active, m)."""
    return B_matrix(robot)[list(robot.active_modules)]


def tube_edge_mask(robot: Robot) -> np.ndarray:
    """Boolean (m,) mask of the edges that belong to a tube."""
    mask = np.zeros(robot.m, dtype=bool)
    for tube in robot.tubes:
        mask[list(tube.edge_ids)] = True
    return mask


def module_positions(robot: Robot, x: np.ndarray) -> np.ndarray:
    """Encoder positions s of every module in shape x (docs/conventions.md); shape (n_modules,).

    ``s`` at stop k is the sum of the tube's edge lengths 0..k-1 (passive module: 0).
    """
    L = edge_lengths(x, robot.edges)
    s = np.zeros(robot.n_modules)
    first = 0
    for tube in robot.tubes:
        N = len(tube.stops)
        s[first:first + N] = np.concatenate([[0.0], np.cumsum(L[list(tube.edge_ids)])[:-1]])
        first += N
    return s


def edge_lengths_from_modules(robot: Robot, s: np.ndarray) -> np.ndarray:
    """Edge lengths implied by the encoder positions s; shape (m,).

    Tube edge k has length ``s_{k+1} - s_k`` with ``s_N`` = tube length (the tube length is the
    invariant from the robot file). Edges outside every tube keep their length in ``robot.x0``.
    """
    s = np.asarray(s, dtype=float)
    L = edge_lengths(robot.x0, robot.edges).copy()
    first = 0
    for tube in robot.tubes:
        N = len(tube.stops)
        ss = np.concatenate([s[first:first + N] - s[first], [tube.length]])
        L[list(tube.edge_ids)] = np.diff(ss)
        first += N
    return L


def tube_lengths(robot: Robot, x: np.ndarray) -> np.ndarray:
    """Current total length of every tube (sum of its edge lengths); shape (n_tubes,)."""
    L = edge_lengths(x, robot.edges)
    return np.array([L[list(t.edge_ids)].sum() for t in robot.tubes])


def tube_length_rows(robot: Robot, x: np.ndarray) -> np.ndarray:
    """Rows T with ``T x_dot`` = rate of change of each tube's length (sum of the R rows of its
    edges, docs/errata.md); shape (n_tubes, n*dim). Isoperimetric motion has ``T x_dot = 0``."""
    R = rigidity_matrix(x, robot.edges)
    return np.array([R[list(t.edge_ids)].sum(axis=0)
                     for t in robot.tubes]).reshape(len(robot.tubes), -1)


def J_theta(robot: Robot, x: np.ndarray, r_roller: float = 1.0, support=None) -> np.ndarray:
    """Roller Jacobian ``J_theta = H^{-1} [B_a^T; 0] r_roller`` (eq. 3.15), passive modules removed.

    For a square invertible H (minimally rigid with minimal contact) this is exact; otherwise the
    least-squares solution of ``H x_dot = [B_a^T; 0] r theta_dot`` is used column by column.

    Parameters
    ----------
    robot : Robot
    x : ndarray, shape (n, dim)
    r_roller : float
        Roller radius (``s_dot = r_roller theta_dot``); 1.0 gives the Jacobian w.r.t. ``s_dot``.
    support : sequence of int, optional
        Contact vertices (default ``robot.support``).

    Returns
    -------
    ndarray, shape (n*dim, n_active)

    Raises
    ------
    numpy.linalg.LinAlgError
        When a square H is singular.
    """
    support = robot.support if support is None else support
    H = H_matrix(x, robot.edges, support)
    Ba = B_active(robot)
    rhs = np.vstack([Ba.T, np.zeros((H.shape[0] - robot.m, Ba.shape[0]))]) * r_roller
    if H.shape[0] == H.shape[1]:
        return np.linalg.solve(H, rhs)
    return np.linalg.lstsq(H, rhs, rcond=None)[0]


def module_rates(robot: Robot, x: np.ndarray, x_dot: np.ndarray) -> np.ndarray:
    """Active module rates ``s_dot``: least-squares solution of ``B_a^T s_dot = R x_dot``
    (docs/errata.md); shape (n_active,). Exact when ``x_dot`` keeps every tube length
    (``T x_dot = 0``) and is realisable."""
    L_dot = rigidity_matrix(x, robot.edges) @ np.asarray(x_dot, dtype=float).reshape(-1)
    Ba = B_active(robot)
    return np.linalg.lstsq(Ba.T, L_dot, rcond=None)[0]
