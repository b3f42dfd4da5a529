"""Support-polygon rows of the control problem: the centre of mass stays over the feet (pure).

A centre-of-mass or teleop command (sec. 4.5) moves the body by deforming it over pinned feet;
pushed on, the centre of mass leaves the support polygon and the robot tips, which only a gait
means to do. Without a gait reference the control problem therefore keeps the horizontal centre
of mass ``c = sum_v w_v x_v`` (``w``: the robot's normalised vertex masses, sec. 2.6.1) inside
the support polygon with the same barrier form as the other feasibility rows: for a support edge
``(p, q)`` with inward unit normal ``n`` (horizontal) and signed distance ``d = n . (c - p)``,

    g = -d <= 0,    J_g x_dot = -sum_v w_v n . x_dot_v[:2] <= max(gamma (d - b), 0)

active once ``d`` is below ``margin``, aiming ``b`` inside the edge. The feet are pinned, so the
edge does not move. The robot stops with its centre of mass ``b`` inside the edge, in agreement
(the common motion scale keeps the row, :mod:`admm_node.safe_scale`), instead of tipping or
failing to agree.

A gait reference may tip the robot, but only over the edge it means to: with ``x_dot_ref``
(the tracking velocity, eq. GT of :mod:`admm_node.gait_tracking`) the row of an edge is left out
while the reference moves the centre of mass towards it faster than ``TIP_SPEED``,
``n_e . c_dot_ref < -TIP_SPEED`` with ``c_dot_ref = sum_v w_v x_dot_ref_v[:2]`` (a planned roll),
and kept for every other edge. Just after a roll the centre of mass is close to the pivot edge
while the reference carries it away from it: that edge's row keeps noise and tracking error
from rolling the robot back (the 36-module robot rolled over one edge and back five times in a
run without it).

Which vertices are feet is read from the agreed shape estimate (height below ``height_tol``):
every agent has the same estimate, so every agent builds the same polygon. The row is global
(it touches every vertex) and has one holder, agent 0 (as the rigidity index, sec. 2.5): module 0
of an isoperimetric robot (roller_node.control_problem), vertex 0 of a linear-actuator truss
(:mod:`admm_node.vertex_agent`).

Notation
--------
w      (n,) normalised vertex masses;   c (2,) horizontal centre of mass [m]
n_e    (2,) inward unit normal of support edge e;   d_e = n_e . (c - p_e) [m]
"""
from __future__ import annotations

import numpy as np

__all__ = ['support_polygon', 'support_rows', 'TIP_SPEED']

#: Reference speed of the centre of mass towards a support edge [m/s] above which the edge's row
#: is left out (a planned roll over it; module docstring). Tracking feedback on a centimetre-level
#: estimate error asks for millimetres per second.
TIP_SPEED = 0.005


def support_polygon(x_hat: np.ndarray, height_tol: float = 0.02) -> list[int]:
    """Feet of the estimate (height below ``height_tol``), as the counter-clockwise convex hull
    of their horizontal positions; [] with fewer than 3 feet. ``x_hat`` shape (n, 3)."""
    x = np.asarray(x_hat, dtype=float)
    feet = [int(v) for v in np.flatnonzero(np.abs(x[:, 2]) < height_tol)]
    if len(feet) < 3:
        return []
    from scipy.spatial import ConvexHull
    try:
        hull = ConvexHull(x[feet, :2])
    except Exception:            # collinear feet: no polygon
        return []
    return [feet[i] for i in hull.vertices]       # counter-clockwise in 2D


def support_rows(x_hat: np.ndarray, mass: np.ndarray, gamma: float, margin: float,
                 buffer: float, height_tol: float = 0.02,
                 x_dot_ref: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, list]:
    """Barrier rows ``G x_dot <= h`` of the support polygon edges within ``margin``; with
    ``x_dot_ref`` (n, 3) not for the edges the reference rolls the robot over (module docstring).

    Parameters
    ----------
    x_hat : ndarray, shape (n, 3)
    mass : ndarray, shape (n,)
        Vertex masses (normalised here).
    gamma, margin, buffer : float
        Barrier rate [1/s], activation distance [m], target distance inside the edge [m].

    Returns
    -------
    G : ndarray, shape (k, 3 n)
    h : ndarray, shape (k,)
    labels : list of str
    """
    x = np.asarray(x_hat, dtype=float)
    n = x.shape[0]
    w = np.asarray(mass, dtype=float)
    w = w / w.sum()
    poly = support_polygon(x, height_tol)
    G, h, labels = [], [], []
    if not poly:
        return np.zeros((0, 3 * n)), np.zeros(0), labels
    c = w @ x[:, :2]
    c_dot = (None if x_dot_ref is None
             else w @ np.asarray(x_dot_ref, dtype=float).reshape(n, 3)[:, :2])
    for a, b in zip(poly, poly[1:] + poly[:1]):
        e = x[b, :2] - x[a, :2]
        nrm = np.array([-e[1], e[0]]) / np.linalg.norm(e)     # inward for a CCW polygon
        d = float(nrm @ (c - x[a, :2]))
        if d >= margin:
            continue
        if c_dot is not None and float(nrm @ c_dot) < -TIP_SPEED:
            continue                                          # the reference rolls over it
        row = np.zeros((n, 3))
        row[:, :2] = -w[:, None] * nrm[None, :]
        G.append(row.reshape(-1))
        h.append(max(gamma * (d - buffer), 0.0))
        labels.append(f'support[{a},{b}]')
    if not G:
        return np.zeros((0, 3 * n)), np.zeros(0), labels
    return np.array(G), np.array(h), labels
