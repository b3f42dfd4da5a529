"""Planar isometries of the gait bookkeeping (3x3 homogeneous, acting on x, y; z is untouched).

A primitive is placed on the grid by a rigid motion of the plane (rotation, reflection or
translation) and a relabelling of the robot's vertices (sec. 2.7.3).

Notation
--------
G            planar isometry, 3x3 homogeneous: ``G @ [x, y, 1]``; acts on ``(..., 3)`` points
             through x, y and keeps z
Refl_pq      reflection across the line through p and q (fig. 2.7: the roll over edge (b, c)
             maps the start triangle onto the next one)
perm         relabelling, ``A[i] ~= B[perm[i]]``
"""
from __future__ import annotations

import numpy as np

from .common import GaitError

__all__ = ['iso2', 'apply_iso2', 'reflection_across']


def iso2(points_from: np.ndarray, points_to: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """Planar isometry mapping three points onto three congruent points (least squares, exact
    for congruent triangles).

    Parameters
    ----------
    points_from, points_to : ndarray, shape (3, 2)
    tol : float
        Largest fit residual, relative to ``max(1, |points_from|)``, of congruent triangles.

    Returns
    -------
    ndarray, shape (3, 3)
    """
    P = np.asarray(points_from, float)
    Qp = np.asarray(points_to, float)
    pc, qc = P.mean(0), Qp.mean(0)
    U, _, Vt = np.linalg.svd((P - pc).T @ (Qp - qc))
    # allow reflections: choose the orthogonal map that fits best
    best = None
    for D in (np.diag([1.0, 1.0]), np.diag([1.0, -1.0])):
        Rc = Vt.T @ D @ U.T
        err = np.linalg.norm((P - pc) @ Rc.T - (Qp - qc))
        if best is None or err < best[0]:
            best = (err, Rc)
    R = best[1]
    G = np.eye(3)
    G[:2, :2] = R
    G[:2, 2] = qc - R @ pc
    if best[0] > tol * max(1.0, np.abs(P).max()):
        raise GaitError(f'triangles are not congruent (residual {best[0]:.3g})')
    return G


def apply_iso2(G: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Apply a planar isometry to ``(..., 3)`` points (x, y transformed, z kept)."""
    X = np.asarray(X, float)
    out = X.copy()
    out[..., :2] = X[..., :2] @ G[:2, :2].T + G[:2, 2]
    return out


def reflection_across(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Planar reflection across the line through ``p`` and ``q`` (3x3 homogeneous)."""
    p, q = np.asarray(p, float)[:2], np.asarray(q, float)[:2]
    u = (q - p) / np.linalg.norm(q - p)
    R = 2.0 * np.outer(u, u) - np.eye(2)
    G = np.eye(3)
    G[:2, :2] = R
    G[:2, 2] = p - R @ p
    return G


def _match(A: np.ndarray, B: np.ndarray, tol: float) -> np.ndarray:
    """Permutation ``perm`` with ``A[i] ~= B[perm[i]]`` (raises when not unique)."""
    D = np.linalg.norm(A[:, None, :] - B[None, :, :], axis=2)
    perm = np.argmin(D, axis=1)
    if np.any(D[np.arange(len(A)), perm] > tol) or len(set(perm.tolist())) != len(A):
        raise GaitError('configurations do not match up to a relabelling')
    return perm
