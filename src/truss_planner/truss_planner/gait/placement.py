"""Placing a primitive on the grid and chaining it along grid moves (sec. 2.7.3).

A move of the A* search (:mod:`truss_planner.grid`) is made by mapping the primitive onto the
grid: a rigid motion of the plane, one of the six symmetries of the start triangle composed with
the robot's current state, and the relabelling that puts the canonical roles onto the robot's
vertices.

Notation
--------
G, pi        state on the grid: robot vertex i sits at ``G(x0[pi[i]])``
h, rho       placement of a primitive: robot vertex i follows ``h(X^j[rho[i]])``
D3           the six planar isometries of the start triangle onto itself
G_end        ``end_isometry``; the state after the move is ``(h G_end, pi_end[rho])``
J            cost of eq. 2.30, summed over the moves
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .common import GaitError
from .isometry import _match, apply_iso2, iso2
from .primitive import GaitPrimitive
from .rolls import GridState

__all__ = ['apply_primitive', 'chain_moves']


def _d3_elements(prim: GaitPrimitive) -> list[np.ndarray]:
    """The six planar isometries of the canonical start triangle onto itself."""
    tri = prim.triangles[0]
    out = []
    for perm in ((0, 1, 2), (1, 2, 0), (2, 0, 1), (0, 2, 1), (2, 1, 0), (1, 0, 2)):
        out.append(iso2(tri, tri[list(perm)]))
    return out


def apply_primitive(prim: GaitPrimitive, state: GridState, triangles: np.ndarray | None = None,
                    tip_edge: tuple | None = None, mirror: bool = False):
    """Map a primitive onto the grid for the next roll(s) (rigid transform + relabelling).

    The robot is in the symmetric configuration described by ``state`` (relative to the
    primitive's ``x0``). Choose the move either by the world triangles it must visit
    (``triangles``, shape (rolls+1, 3, 2) or (rolls+1, 2) centroids) or by the robot vertices of
    the first tipping edge (``tip_edge``) plus ``mirror`` for multi-roll primitives.

    Returns
    -------
    X : ndarray, shape (K, n, 3)
        Knot configurations in robot labels and world coordinates.
    support : ndarray of int, shape (K, 3)
        Feet (robot vertices) at each knot.
    new_state : GridState
        The symmetric state at the end.
    """
    X0 = prim.configurations
    pos = state.positions(prim.x0)
    tol = 1e-6 * max(1.0, float(np.abs(prim.x0).max()))
    want = None
    if triangles is not None:
        tr = np.asarray(triangles, float)
        want = tr.mean(axis=1) if tr.ndim == 3 else tr
        if want.shape[0] != prim.triangles.shape[0]:
            raise GaitError(f'primitive {prim.name} visits {prim.triangles.shape[0]} triangles, '
                            f'got {want.shape[0]}')
    cands = []
    for d in _d3_elements(prim):
        h = state.G @ d
        try:
            rho = _match(pos, apply_iso2(h, prim.x0), tol)
        except GaitError:
            continue
        cen = apply_iso2(h, np.concatenate([prim.triangles.mean(axis=1),
                                            np.zeros((prim.triangles.shape[0], 1))], 1))[:, :2]
        inv = np.argsort(rho)
        edge_nodes = {int(inv[prim.support[0][1]]), int(inv[prim.support[0][2]])}
        cands.append((h, rho, cen, edge_nodes, np.linalg.det(d[:2, :2]) < 0))
    chosen = None
    if want is not None:
        # the first placement whose triangles are the asked ones within a tenth of a side: a robot
        # placed within the start tolerance of the grid (feet a few mm off its corners, sec. 2.7.1)
        # still makes the move. Distinct grid triangles have centroids side/sqrt(3) apart, so this
        # picks the same triangles as an exact match would (the first of equals, as before).
        side = float(np.linalg.norm(prim.triangles[0][1] - prim.triangles[0][0]))
        errs = [float(np.max(np.linalg.norm(c[2] - want, axis=1))) for c in cands]
        if errs and min(errs) <= 0.1 * side:
            lim = min(errs) + 1e-6 * max(1.0, side)
            chosen = next((c[0], c[1]) for c, e in zip(cands, errs) if e <= lim)
    else:
        for h, rho, _cen, edge_nodes, refl in cands:
            if (tip_edge is not None and edge_nodes == set(tip_edge)
                and (prim.rolls == 1 or refl == mirror)):
                chosen = (h, rho)
                break
    if chosen is None:
        raise GaitError(f'primitive {prim.name} cannot make the requested move from this state')
    h, rho = chosen
    inv = np.argsort(rho)
    Y = apply_iso2(h, X0[:, rho])
    sup = inv[prim.support]
    new_state = GridState(h @ prim.end_isometry, prim.node_correspondence[rho])
    return Y, sup, new_state


def chain_moves(prim: GaitPrimitive, state: GridState, moves: Sequence[np.ndarray]):
    """Stitch a primitive along a sequence of grid moves (e.g. the moves of an A* result).

    Parameters
    ----------
    prim : GaitPrimitive
    state : GridState
        Symmetric state of the robot before the first move.
    moves : sequence of ndarray
        Per move the triangles it visits, shape (rolls+1, 3, 2) corners or (rolls+1, 2) centroids.

    Returns
    -------
    X : ndarray, shape (K_tot, n, 3)
        Knots of the whole schedule (the shared knot between two moves appears once).
    support : ndarray of int, shape (K_tot, 3)
    tip_knots : list of int
        Knots after which the robot tips (indices into ``X``).
    state : GridState
        Symmetric state after the last move.
    cost : float
        Sum of the primitives' costs (eq. 2.30).
    """
    Xs, sups, tips = [], [], []
    offset = 0
    for c, tri in enumerate(moves):
        Y, sup, state = apply_primitive(prim, state, triangles=np.asarray(tri, float))
        if c > 0:
            Y, sup = Y[1:], sup[1:]
        Xs.append(Y)
        sups.append(sup)
        tips.extend(int(t) + offset for t in prim.tip_knots)
        offset += prim.n_knots - 1
    if not Xs:
        x = state.positions(prim.x0)
        return x[None], np.array([state.support(prim.support[0])]), [], state, 0.0
    return np.concatenate(Xs), np.concatenate(sups), tips, state, float(prim.cost) * len(moves)
