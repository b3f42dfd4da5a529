"""Mass matrix and centre of mass (sec. 2.6.1).

Notation
--------
m_vec   (n,) mass lumped at each vertex; uniform edges give ``m_vec_i = d_i / (2 N_L)``
M       (dim, n*dim) mass matrix, ``x_com = M x`` (eq. 2.21) with masses normalised to sum 1,
        so ``x_com_dot = M x_dot = M H^{-1} L_dot`` (eq. 2.22)
"""
from __future__ import annotations

import numpy as np

__all__ = ['mass_vector', 'mass_matrix', 'center_of_mass']


def mass_vector(robot_or_mass) -> np.ndarray:
    """Vertex masses ``m_vec`` (n,) of a :class:`~truss_kinematics.model.Robot` or an array."""
    mass = getattr(robot_or_mass, 'mass', robot_or_mass)
    return np.asarray(mass, dtype=float).reshape(-1)


def mass_matrix(robot_or_mass, dim: int | None = None) -> np.ndarray:
    """Mass matrix ``M = (m_vec / sum m_vec) kron I_dim`` (eq. 2.21), so that ``com = M @ x_vec``.

    Parameters
    ----------
    robot_or_mass : Robot or ndarray, shape (n,)
    dim : int, optional
        Required when a mass array is passed; defaults to ``robot.dim``.

    Returns
    -------
    ndarray, shape (dim, n*dim)
    """
    if dim is None:
        dim = getattr(robot_or_mass, 'dim', None)
        if dim is None:
            raise ValueError('dim is required when a mass array is given')
    w = mass_vector(robot_or_mass)
    w = w / w.sum()
    return np.kron(w[None, :], np.eye(dim))


def center_of_mass(x: np.ndarray, mass) -> np.ndarray:
    """Centre of mass ``sum_i m_i p_i / sum_i m_i`` (eq. 2.21).

    Parameters
    ----------
    x : ndarray, shape (n, dim)
    mass : Robot or ndarray, shape (n,)

    Returns
    -------
    ndarray, shape (dim,)
    """
    w = mass_vector(mass)
    return (w @ np.asarray(x, dtype=float)) / w.sum()
