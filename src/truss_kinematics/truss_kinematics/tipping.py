"""Quasistatic tipping over a support edge (sec. 2.4.3; pure, no rclpy).

The one implementation of rolling: the simulator (``truss_sim.core``) and the greedy planner
(``truss_planner.greedy``) both settle the robot with :func:`settle`.

The robot stands on three feet (the support) on the ground plane ``z = g``. When the ground
projection of the centre of mass ``x_com = M x`` (eq. 2.21) leaves the support triangle, the body
rotates rigidly about the support edge nearest to the centre of mass until the next vertex touches
the ground; the two pivot vertices and that vertex are the new support. This repeats until the
centre of mass is inside (:func:`settle`).

Tip geometry. Pivot edge ``(p, q)`` with horizontal unit direction ``u = (x_q - x_p)/|x_q - x_p|``,
horizontal outward normal ``e1`` (pointing from the support triangle towards the centre of mass) and
vertical ``e2``. A vertex at ``r = x - x_p = a u + h e1 + z e2`` (``z >= 0`` above the ground) sits
at the angle ``alpha = atan2(z, h)`` in the plane normal to the pivot. Tipping outwards by
``phi`` maps ``(h, z) -> (h cos(phi) + z sin(phi), -h sin(phi) + z cos(phi))``, which lowers the
centre of mass. Vertex v touches the ground at ``phi = alpha_v``; the first to land is the vertex
with the smallest ``alpha`` (every other vertex stays above the ground, ``alpha_v - phi >= 0``).

Notation
--------
x        vertex positions, shape (n, 3)
mass     lumped vertex masses ``m_vec`` (sec. 2.6.1), shape (n,)
g        ground height [m]
support  three vertex indices in contact
phi      rotation angle about the pivot edge [rad]
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ['TipEvent', 'center_of_mass', 'support_margins', 'com_inside', 'tip_once', 'settle',
           'TippingError']


class TippingError(RuntimeError):
    """The body did not come to rest within the allowed number of tips."""


@dataclass(frozen=True)
class TipEvent:
    """One rotation about a support edge.

    Attributes
    ----------
    time : float
        Sim time of the tip [s] (0 when produced outside a simulator).
    old_support, new_support : tuple of int
    pivot : tuple of int
        The two vertices of the support edge the body rotated about.
    angle : float
        Rotation angle ``phi`` [rad], >= 0.
    center_of_mass : ndarray, shape (3,)
        Centre of mass after the tip [m].
    """

    time: float
    old_support: tuple[int, ...]
    new_support: tuple[int, ...]
    pivot: tuple[int, int]
    angle: float
    center_of_mass: np.ndarray


def center_of_mass(x: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """``x_com = M x`` with ``M = (m_vec / sum m_vec) (x) I_d`` (eq. 2.21, normalised).

    Parameters
    ----------
    x : ndarray, shape (n, dim)
    mass : ndarray, shape (n,)

    Returns
    -------
    ndarray, shape (dim,)
    """
    w = np.asarray(mass, dtype=float)
    return (w @ x) / w.sum()


def _ccw(support: tuple[int, ...], x: np.ndarray) -> tuple[int, ...]:
    """Support vertices ordered counter-clockwise in the ground plane."""
    a, b, c = support
    pa, pb, pc = x[a, :2], x[b, :2], x[c, :2]
    cross = (pb[0] - pa[0]) * (pc[1] - pa[1]) - (pb[1] - pa[1]) * (pc[0] - pa[0])
    return (a, b, c) if cross >= 0.0 else (a, c, b)


def support_margins(x: np.ndarray, support: tuple[int, ...],
                    point: np.ndarray) -> tuple[np.ndarray, tuple]:
    """Signed horizontal distances of ``point`` to the support triangle's edges (positive outside).

    Parameters
    ----------
    x : ndarray, shape (n, 3)
    support : tuple of 3 int
    point : ndarray, shape (2,) or (3,)
        Only x and y are used.

    Returns
    -------
    margins : ndarray, shape (3,)
        ``margins[k]`` for the edge ``(order[k], order[k+1])``; all <= 0 when inside.
    order : tuple of 3 int
        The support in counter-clockwise order.
    """
    order = _ccw(tuple(support), x)
    p = np.asarray(point, dtype=float)[:2]
    out = np.empty(3)
    for k in range(3):
        a, b = x[order[k], :2], x[order[(k + 1) % 3], :2]
        t = b - a
        length = math.hypot(t[0], t[1])
        if length < 1e-15:
            out[k] = np.inf
            continue
        # outward normal of a CCW polygon edge is (t_y, -t_x) / |t|
        out[k] = ((p[0] - a[0]) * t[1] - (p[1] - a[1]) * t[0]) / length
    return out, order


def com_inside(x: np.ndarray, support: tuple[int, ...], mass: np.ndarray,
               tol: float = 1e-9) -> bool:
    """True when the centre of mass projects inside the support triangle (within ``tol`` m)."""
    margins, _ = support_margins(x, support, center_of_mass(x, mass))
    return bool(np.all(margins <= tol))


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    t = b - a
    tt = float(t @ t)
    s = 0.0 if tt == 0.0 else min(1.0, max(0.0, float((p - a) @ t) / tt))
    return float(np.linalg.norm(p - (a + s * t)))


def tip_once(x: np.ndarray, support: tuple[int, ...], mass: np.ndarray, ground: float = 0.0,
             tol: float = 1e-9,
             time: float = 0.0) -> tuple[np.ndarray, tuple[int, ...], TipEvent | None]:
    """One tip when the centre of mass is outside the support (module docstring).

    Parameters
    ----------
    x : ndarray, shape (n, 3)
    support : tuple of 3 int
    mass : ndarray, shape (n,)
    ground : float
        Ground height ``g``.
    tol : float
        Margin [m] within which the centre of mass counts as inside.
    time : float
        Stamp of the event.

    Returns
    -------
    x_new : ndarray, shape (n, 3)
        Rotated configuration (a copy of ``x`` when stable).
    support_new : tuple of int
        ``(p, q, landing vertex)``; unchanged when stable.
    event : TipEvent or None
        None when the centre of mass was inside.
    """
    x = np.asarray(x, dtype=float)
    com = center_of_mass(x, mass)
    margins, order = support_margins(x, support, com)
    outside = [k for k in range(3) if margins[k] > tol]
    if not outside:
        return x.copy(), tuple(support), None
    # nearest support edge (segment distance) among those the centre of mass is beyond
    dists = [(_segment_distance(com[:2], x[order[k], :2], x[order[(k + 1) % 3], :2]), k)
             for k in outside]
    _, k = min(dists)
    p, q = order[k], order[(k + 1) % 3]
    u = np.array([x[q, 0] - x[p, 0], x[q, 1] - x[p, 1], 0.0])
    u /= np.linalg.norm(u)
    e1 = np.array([u[1], -u[0], 0.0])                       # outward normal of the CCW edge
    e2 = np.array([0.0, 0.0, 1.0])
    r = x - x[p]
    r[:, 2] = x[:, 2] - ground
    a_c = r @ u
    h = r @ e1
    z = r[:, 2]
    alpha = np.arctan2(np.maximum(z, 0.0), h)
    rho = np.hypot(h, z)
    candidates = [v for v in range(x.shape[0]) if v not in (p, q) and rho[v] > 1e-12]
    if not candidates:
        raise TippingError(f'every vertex lies on the pivot edge ({p}, {q}): nothing to land on')
    land = min(candidates, key=lambda v: (alpha[v], v))
    phi = float(alpha[land])
    cphi, sphi = math.cos(phi), math.sin(phi)
    h_new = h * cphi + z * sphi
    z_new = -h * sphi + z * cphi
    x_new = x[p] + np.outer(a_c, u) + np.outer(h_new, e1) + np.outer(z_new, e2)
    x_new[:, 2] += ground - x[p, 2]
    x_new[p] = x[p]
    x_new[q] = x[q]
    x_new[land, 2] = ground
    new_support = (p, q, land)
    event = TipEvent(time=time, old_support=tuple(support), new_support=new_support, pivot=(p, q),
                     angle=phi, center_of_mass=center_of_mass(x_new, mass))
    return x_new, new_support, event


def settle(x: np.ndarray, support: tuple[int, ...], mass: np.ndarray, ground: float = 0.0,
           tol: float = 1e-9, max_tips: int = 10, time: float = 0.0
           ) -> tuple[np.ndarray, tuple[int, ...], list[TipEvent]]:
    """Tip repeatedly until the centre of mass is inside the support (sec. 2.4.3).

    Parameters
    ----------
    x, support, mass, ground, tol, time
        As in :func:`tip_once`.
    max_tips : int
        Give up after this many tips.

    Returns
    -------
    x_new : ndarray, shape (n, 3)
    support_new : tuple of int
    events : list of TipEvent
        In order; empty when the robot was stable.

    Raises
    ------
    TippingError
        When the centre of mass is still outside after ``max_tips`` tips.
    """
    events: list[TipEvent] = []
    x_cur = np.asarray(x, dtype=float).copy()
    sup = tuple(support)
    for _ in range(max_tips):
        x_cur, sup, event = tip_once(x_cur, sup, mass, ground, tol, time)
        if event is None:
            return x_cur, sup, events
        events.append(event)
    if com_inside(x_cur, sup, mass, tol):
        return x_cur, sup, events
    raise TippingError(f'the body did not come to rest after {max_tips} tips (support {sup})')
