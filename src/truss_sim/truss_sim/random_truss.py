"""Fast random minimally rigid LAR robots for simulator tests and benchmarks (pure).

Henneberg type-1 construction (the graph part of sec. 2.6.4): start from a triangle on the ground
(the support) and add vertices one at a time at a random point above the ground near a random
existing vertex, each joined to its ``dim`` nearest existing vertices. Each step keeps the framework
minimally infinitesimally rigid (checked with the reciprocal condition number of ``H = [R; C]``), so
there are ``3n - 6`` edges in 3D (``2n - 3`` in 2D). Unlike
``truss_kinematics.random_robot.random_minimally_rigid`` it does not enforce the planner's
feasibility limits (collision distance, angles, rigidity index), which makes it fast enough for 50+
vertices; it does keep edges longer than ``length_min`` and the centre of mass over the support so
the robot stands.
"""
from __future__ import annotations

import numpy as np
from truss_kinematics.model import Robot, robot_from_dict

from truss_sim.solver import displacement_basis
from truss_kinematics.tipping import com_inside

__all__ = ['random_lar']


def _rigid(x: np.ndarray, edges: list, support: tuple[int, ...], rcond_min: float) -> bool:
    from truss_kinematics.rigidity import rigidity_matrix
    R = rigidity_matrix(x, np.array(edges))
    J = R @ displacement_basis(x, support, 'sliding')
    if J.shape[0] != J.shape[1]:
        return False
    s = np.linalg.svd(J, compute_uv=False)
    return bool(s[-1] / s[0] > rcond_min)


def random_lar(n: int, seed: int, dim: int = 3, spread: float = 1.0, length_min: float = 0.3,
               rcond_min: float = 1e-3, max_tries: int = 200) -> Robot:
    """A random minimally rigid linear-actuator robot (module docstring).

    Parameters
    ----------
    n : int
        Number of vertices (>= 3).
    seed : int
        Seed of ``numpy.random.default_rng``.
    dim : int
        2 or 3 (2D robots are ``plane: vertical``: built above the ground y = 0).
    spread : float
        Size of the random offset of a new vertex from its neighbours' centroid [m].
    length_min : float
        Minimum edge length [m].
    rcond_min : float
        Minimum ``sigma_min / sigma_max`` of ``H`` after each added vertex.
    max_tries : int
        Samples per vertex.

    Returns
    -------
    Robot
        Support ``(0, 1, 2)`` in 3D, ``(0, 1)`` in 2D.
    """
    if n < 3:
        raise ValueError(f'n: need at least 3 vertices, got {n}')
    rng = np.random.default_rng(seed)
    if dim == 3:
        x = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [1.0, 1.7, 0.0]])
        support = (0, 1, 2)
    else:
        x = np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 1.7]])
        support = (0, 1)
    edges = [[0, 1], [1, 2], [0, 2]]
    mass = None
    for v in range(3, n):
        for _ in range(max_tries):
            # a point near a random vertex, joined to its dim nearest vertices (a local mesh
            # conditions far better than joining random far-apart vertices)
            p = x[rng.integers(v)] + rng.uniform(-spread, spread, dim)
            p[-1] = abs(p[-1]) + 0.2 * spread
            nb = sorted(int(u) for u in np.argsort(np.linalg.norm(x - p, axis=1))[:dim])
            if np.min(np.linalg.norm(x[nb] - p, axis=1)) < length_min:
                continue
            xv = np.vstack([x, p])
            ev = edges + [[u, v] for u in nb]
            if not _rigid(xv, ev, support, rcond_min):
                continue
            if dim == 3:
                mass = np.bincount(np.array(ev).reshape(-1), minlength=v + 1).astype(float)
                if not com_inside(xv, support, mass, tol=-1e-3):
                    continue
            x, edges = xv, ev
            break
        else:
            raise RuntimeError(f'random_lar: could not place vertex {v} (n={n}, seed={seed})')
    d = {'name': f'random_lar{n}_seed{seed}', 'dim': dim, 'nodes': x.tolist(), 'edges': edges,
         'support': list(support)}
    if dim == 2:
        d['plane'] = 'vertical'        # built above the ground y = 0
    return robot_from_dict(d, source=f'<random_lar n={n} seed={seed}>')
