"""Symmetric states and virtual rolls: node bookkeeping of a gait on the grid (sec. 2.7.3).

A robot in the symmetric configuration sits on a grid triangle with its vertices playing the
canonical roles of ``x0``; a virtual roll over a support edge (the one-roll correspondence
``sigma``, reflected across the tipping edge) gives the next symmetric state without solving
anything.

Notation
--------
x0           symmetric configuration of the spec, support ``(a, b, c)`` on z = 0
G, pi        state on the grid: robot vertex i sits at ``G(x0[pi[i]])``
sigma        one-roll node correspondence, ``X^N[i] = Refl_bc(x0[sigma[i]])``
h, rho       placement of the canonical roll: robot vertex i follows ``h(X^j[rho[i]])``
s            landing vertex: the vertex that touches the ground after the tip
"""
from __future__ import annotations

from dataclasses import dataclass
from collections.abc import Sequence

import numpy as np

from .common import GaitError
from .isometry import _match, apply_iso2, iso2, reflection_across
from .spec import GaitSpec

__all__ = ['GridState', 'identity_state']


@dataclass
class GridState:
    """Robot in a symmetric configuration on the grid: vertex i sits at ``G(x0[pi[i]])``.

    Attributes
    ----------
    G : ndarray, shape (3, 3)
        Planar isometry from the canonical frame.
    pi : ndarray of int, shape (n,)
        Canonical role of each robot vertex.
    """

    G: np.ndarray
    pi: np.ndarray

    def positions(self, x0: np.ndarray) -> np.ndarray:
        return apply_iso2(self.G, np.asarray(x0)[self.pi])

    def support(self, canonical_support: Sequence[int]) -> tuple:
        inv = np.argsort(self.pi)
        return tuple(int(inv[k]) for k in canonical_support)


def identity_state(n: int) -> GridState:
    """The canonical state (robot labels = canonical roles, identity placement)."""
    return GridState(np.eye(3), np.arange(n))


def _virtual_roll(spec: GaitSpec, state: GridState,
                  edge: tuple) -> tuple[GridState, np.ndarray, np.ndarray, int]:
    """Roll a symmetric state over its support edge ``edge`` (robot vertices) with the one-roll
    correspondence ``sigma``. Returns (new state, h, rho, landing vertex)."""
    x0 = spec.x0
    a, b, c = spec.support
    pos = state.positions(x0)
    sup = state.support(spec.support)
    u, v = edge
    if u not in sup or v not in sup or u == v:
        raise GaitError(f'edge {edge} is not a support edge of {sup}')
    w = [s for s in sup if s not in edge][0]
    h = iso2(x0[[a, b, c], :2], pos[[w, u, v], :2])
    rho = _match(pos, apply_iso2(h, x0), 1e-6 * max(1.0, np.abs(x0).max()))
    refl = reflection_across(x0[b], x0[c])
    newG = h @ refl
    newpi = spec.sigma[rho]
    landing = int(np.nonzero(newpi == a)[0][0])
    return GridState(newG, newpi), h, rho, landing


def _roll_sequence(spec: GaitSpec, rolls: int):
    """Canonical multi-roll bookkeeping: tipping edges, landing vertices, supports and the end
    state for the straight pattern (each roll keeps the newest vertex of the previous edge)."""
    state = identity_state(spec.robot.n)
    a, b, c = spec.support
    edge = (b, c)
    out = []
    for _ in range(rolls):
        sup = state.support(spec.support)
        new_state, h, rho, s = _virtual_roll(spec, state, edge)
        out.append({'edge': edge, 'landing': s, 'support_before': sup, 'h': h, 'rho': rho,
                    'state_before': state, 'state_after': new_state})
        # next edge: the newest endpoint of this edge and the landing vertex, ordered (landing,
        # kept) so that the placement maps canonical b onto the landing vertex: then the map from
        # one (triangle, tipping edge) to the next is the glide reflection along the straight
        # strip (eq. 2.39), not the rotation about the kept vertex (which circles a vertex)
        keep = edge[0]
        edge = (s, keep) if spec.pattern == 'straight' else (keep, s)
        state = new_state
    return out, state


def _support_triangle(spec: GaitSpec, state: GridState, sup: tuple) -> np.ndarray:
    return state.positions(spec.x0)[list(sup), :2]
