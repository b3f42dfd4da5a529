"""Geometry of a recorded state: body length, the margin to every feasibility limit
(positive = feasible, in physical units), tube lengths, point in polygon."""
from __future__ import annotations

from typing import Any
from collections.abc import Sequence

import numpy as np

__all__ = ['MARGIN_UNITS', 'body_length', 'margins_of', 'point_in_polygon']

MARGIN_UNITS = {'length_min': 'm', 'length_max': 'm', 'collision': 'm', 'angle': 'deg',
                'rigidity': '1', 'ground': 'm', 'tube_length': 'm'}


def body_length(x0: np.ndarray) -> float:
    """Largest distance between two vertices of a configuration ``x0`` (n, dim) [m]."""
    d = x0[:, None, :] - x0[None, :, :]
    return float(np.sqrt((d * d).sum(-1)).max())


def margins_of(robot: Any, x: np.ndarray, support: Sequence[int] = ()
               ) -> dict[str, tuple[float, list]]:
    """Smallest physical margin (positive = feasible) of each limit kind at configuration ``x``.

    Parameters
    ----------
    robot : Robot
    x : ndarray, shape (n, dim)
    support : sequence of int
        Vertices in ground contact. The ground margin is the lowest height of the *other*
        vertices (feet sit at z = 0 by construction), unless a foot is below the ground, which is
        then reported (negative margin).

    Returns
    -------
    dict
        kind -> (margin, where) for length_min, length_max, collision, angle, rigidity and (3D
        and 2D ``plane: vertical`` robots) ground; ``where`` names the edges / vertices of the
        tightest row.
    """
    from truss_kinematics.constraints import constraints
    cs = constraints(robot, x, jacobian=False)
    out: dict[str, tuple[float, list]] = {}
    margin = np.where(cs.kind == 'length_max', cs.limit - cs.value, cs.value - cs.limit)
    feet = {int(v) for v in support}
    for kind in dict.fromkeys(cs.kind.tolist()):
        rows = np.nonzero(cs.kind == kind)[0]
        if kind == 'ground' and feet:
            free = [r for r in rows if cs.where[r][0] not in feet]
            below = [r for r in rows if margin[r] < 0.0]
            rows = np.asarray(free + below if free else rows)
        r = rows[np.argmin(margin[rows])]
        out[str(kind)] = (float(margin[r]), [int(v) for v in cs.where[r]])
    return out


def _tube_edge_sums(robot: Any, edge_lengths: np.ndarray) -> np.ndarray:
    """(T, n_tubes) sum of each tube's recorded edge lengths."""
    return np.stack([edge_lengths[:, list(tube.edge_ids)].sum(axis=1) for tube in robot.tubes],
                    axis=1)


def point_in_polygon(p: np.ndarray, poly: np.ndarray) -> bool:
    """2D point in convex polygon (vertices in any order) test."""
    c = poly.mean(axis=0)
    ang = np.arctan2(poly[:, 1] - c[1], poly[:, 0] - c[0])
    poly = poly[np.argsort(ang)]
    k = len(poly)
    for i in range(k):
        a, b = poly[i], poly[(i + 1) % k]
        if (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) < -1e-12:
            return False
    return True
