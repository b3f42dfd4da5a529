"""Quasistatic rolling over a support edge (sec. 2.4.3), as the greedy planner sees it.

Feet do not slide. When the horizontal projection of the centre of mass leaves the support
triangle, the body rotates rigidly about the support edge closest to the centre of mass until the
next vertex touches the ground (z = 0); the new support is that edge plus the new vertex. This
repeats until the centre of mass is inside the support triangle.

Notation
--------
x        (n, 3) vertex positions, ground plane z = 0, z up
support  the three vertices on the ground
c        horizontal centre of mass (2,)
e        unit axis of the pivot edge (horizontal); n_out its outward horizontal normal
phi_v    angle of vertex v above the ground, measured about the pivot from the outward side:
         rotating by theta lowers every vertex from phi_v to phi_v - theta
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ['RollEvent', 'inside_support', 'support_margin', 'roll', 'settle']


@dataclass(frozen=True)
class RollEvent:
    """One rotation about a support edge.

    Attributes
    ----------
    old_support, new_support : tuple of int
    pivot : tuple of int
        The two vertices of the edge the body rotated about.
    angle : float
        Rotation angle [rad].
    """

    old_support: tuple[int, ...]
    new_support: tuple[int, ...]
    pivot: tuple[int, int]
    angle: float


def _edge_normals(tri: np.ndarray):
    """Outward unit normals (3, 2) and offsets (3,) of the edges (0-1, 1-2, 2-0) of a triangle."""
    centroid = tri.mean(axis=0)
    normals, offsets = [], []
    for k in range(3):
        a, b = tri[k], tri[(k + 1) % 3]
        t = b - a
        nrm = np.array([t[1], -t[0]])
        nrm /= np.linalg.norm(nrm)
        if nrm @ (centroid - a) > 0:
            nrm = -nrm
        normals.append(nrm)
        offsets.append(nrm @ a)
    return np.array(normals), np.array(offsets)


def support_margin(x: np.ndarray, support, com_xy: np.ndarray) -> float:
    """Signed distance of the horizontal centre of mass inside the support triangle: positive
    inside, negative outside (the largest violation of the three edge half-planes) [m]."""
    tri = np.asarray(x, dtype=float)[list(support), :2]
    normals, offsets = _edge_normals(tri)
    return float(-np.max(normals @ np.asarray(com_xy, float) - offsets))


def inside_support(x: np.ndarray, support, com_xy: np.ndarray, tol: float = 1e-12) -> bool:
    """True when the horizontal centre of mass lies in the closed support triangle."""
    return support_margin(x, support, com_xy) >= -tol


def roll(x: np.ndarray, support, com: np.ndarray) -> tuple[np.ndarray, RollEvent]:
    """One rigid rotation about the support edge closest to the (outside) centre of mass.

    Parameters
    ----------
    x : ndarray, shape (n, 3)
    support : sequence of 3 int
    com : ndarray, shape (3,)
        Centre of mass (only its horizontal part chooses the edge).

    Returns
    -------
    x_new : ndarray, shape (n, 3)
    event : RollEvent
    """
    x = np.asarray(x, dtype=float)
    support = tuple(int(v) for v in support)
    c = np.asarray(com, dtype=float)[:2]
    tri = x[list(support), :2]
    normals, offsets = _edge_normals(tri)
    # outside edges; the closest of them (distance from c to the edge segment)
    best, best_d = None, np.inf
    for k in range(3):
        if normals[k] @ c - offsets[k] <= 0.0:
            continue
        a, b = tri[k], tri[(k + 1) % 3]
        t = np.clip((c - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        d = np.linalg.norm(c - (a + t * (b - a)))
        if d < best_d:
            best, best_d = k, d
    if best is None:
        raise ValueError('roll: the centre of mass is inside the support triangle')
    ia, ib = support[best], support[(best + 1) % 3]
    pa, pb = x[ia], x[ib]
    e = pb - pa
    e[2] = 0.0
    e /= np.linalg.norm(e)
    n_out = np.array([normals[best][0], normals[best][1], 0.0])
    zhat = np.array([0.0, 0.0, 1.0])
    r = x - pa
    u = r @ n_out
    w = r @ zhat
    phi = np.arctan2(w, u)
    others = [v for v in range(len(x)) if v not in (ia, ib)]
    phis = phi[others]
    j = int(np.argmin(phis))
    theta = float(max(phis[j], 0.0))
    v_new = others[j]
    along = r @ e
    ct, st = np.cos(theta), np.sin(theta)
    u2 = u * ct + w * st
    w2 = -u * st + w * ct
    x_new = pa + along[:, None] * e + u2[:, None] * n_out + w2[:, None] * zhat
    x_new[[ia, ib, v_new], 2] = 0.0       # exact contact (removes rounding)
    new_support = (ia, ib, v_new)
    return x_new, RollEvent(old_support=support, new_support=new_support, pivot=(ia, ib), angle=theta)


def settle(x: np.ndarray, support, mass: np.ndarray, max_rolls: int = 12,
           tol: float = 1e-12) -> tuple[np.ndarray, tuple[int, ...], list[RollEvent]]:
    """Roll (repeatedly) until the centre of mass is over the support triangle.

    Parameters
    ----------
    x : ndarray, shape (n, 3)
    support : sequence of 3 int
    mass : ndarray, shape (n,)
    max_rolls : int
    tol : float
        A centre of mass this far outside still counts as inside [m].

    Returns
    -------
    x : ndarray, shape (n, 3)
    support : tuple of int
    events : list of RollEvent
    """
    x = np.asarray(x, dtype=float)
    w = np.asarray(mass, dtype=float)
    w = w / w.sum()
    support = tuple(int(v) for v in support)
    events: list[RollEvent] = []
    for _ in range(max_rolls):
        com = w @ x
        if inside_support(x, support, com[:2], tol):
            break
        x, ev = roll(x, support, com)
        support = ev.new_support
        events.append(ev)
    return x, support, events
