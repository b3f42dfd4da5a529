"""Jacobians, static loads, motor torques and manipulability (eqs. 3.12, 3.13, 3.15, sec. 3.6.1).

Notation
--------
J_L       (n*dim, m) ``x_dot = H^{-1} [I; 0] L_dot = J_L L_dot`` (eq. 3.12)
F         (n, dim) external forces applied at the vertices
tau_L     (m,) axial loads of the edges, ``tau_L = J_L^T F`` (eq. 3.13)
tau_roller (n_active,) motor torques ``J_theta^T F`` (sec. 3.4)
mu        manipulability index ``sqrt(det(J_p J_p^T))`` of one vertex (Yoshikawa [97], sec. 3.6.1),
          J_p the rows of the input-to-node Jacobian belonging to that vertex
"""
from __future__ import annotations

import numpy as np

from .isoperimetric import J_theta
from .model import Robot
from .rigidity import H_matrix

__all__ = ['J_L', 'axial_loads', 'motor_torques', 'manipulability', 'manipulability_from_jacobian']


def J_L(x: np.ndarray, edges: np.ndarray, support) -> np.ndarray:
    """Edge-rate Jacobian ``J_L = H^{-1} [I; 0]`` (eq. 3.12); least squares when H is not square.

    Returns
    -------
    ndarray, shape (n*dim, m)
    """
    H = H_matrix(x, edges, support)
    m = len(edges)
    rhs = np.vstack([np.eye(m), np.zeros((H.shape[0] - m, m))])
    if H.shape[0] == H.shape[1]:
        return np.linalg.solve(H, rhs)
    return np.linalg.lstsq(H, rhs, rcond=None)[0]


def axial_loads(x: np.ndarray, edges: np.ndarray, support, F: np.ndarray) -> np.ndarray:
    """Axial edge loads ``tau_L = J_L^T F`` (eq. 3.13); shape (m,).

    By virtual work ``tau_L . L_dot = F . x_dot``: ``tau_L[k] > 0`` means the load pulls edge k
    longer (tension), ``< 0`` compression; actuator k must exert ``-tau_L[k]`` to hold the shape.
    """
    return J_L(x, edges, support).T @ np.asarray(F, dtype=float).reshape(-1)


def motor_torques(robot: Robot, x: np.ndarray, F: np.ndarray, r_roller: float = 1.0,
                  support=None) -> np.ndarray:
    """Roller motor torques ``tau_roller = J_theta^T F`` (sec. 3.4); shape (n_active,)."""
    return J_theta(robot, x, r_roller, support).T @ np.asarray(F, dtype=float).reshape(-1)


def manipulability_from_jacobian(J: np.ndarray, vertex: int, dim: int) -> float:
    """Manipulability ``sqrt(det(J_p J_p^T))`` of ``vertex`` for the Jacobian J (n*dim, inputs)."""
    Jp = np.asarray(J)[vertex * dim:(vertex + 1) * dim]
    return float(np.sqrt(max(np.linalg.det(Jp @ Jp.T), 0.0)))


def manipulability(robot: Robot, x: np.ndarray, vertex: int, support=None) -> float:
    """Manipulability index of one vertex (sec. 3.6.1) with respect to unit actuator inputs:
    the active modules' ``s_dot`` for an isoperimetric robot (J_theta, r_roller = 1), the edge
    rates for a LAR (J_L)."""
    support = robot.support if support is None else support
    if robot.is_isoperimetric:
        J = J_theta(robot, x, 1.0, support)
    else:
        J = J_L(x, robot.edges, support)
    return manipulability_from_jacobian(J, vertex, robot.dim)
