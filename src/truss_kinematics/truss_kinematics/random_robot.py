"""Seeded random minimally rigid robots (sec. 2.6.4).

"Starting with a triangular base and iteratively adding one node and connecting it with 3 randomly
selected existing nodes. For each node, the node position is randomly regenerated until all
constraints are satisfied." In 2D a new node is joined to 2 existing nodes (Henneberg 0-extension,
``2n - 3`` edges); in 3D to 3 (``3n - 6`` edges). Each extension keeps the graph minimally rigid,
and the rigidity-index constraint keeps every intermediate framework infinitesimally rigid.
"""
from __future__ import annotations

import numpy as np

from .constraints import is_feasible, segment_distances
from .rigidity import rigidity_index
from .model import Limits, Robot, robot_from_dict

__all__ = ['random_minimally_rigid_graph', 'random_minimally_rigid', 'random7_dict']


def random_minimally_rigid_graph(n: int, dim: int, rng: np.random.Generator) -> np.ndarray:
    """Edges of a random Henneberg (0-extension) graph on ``n >= 3`` vertices: a triangle, then
    each vertex joined to ``dim`` random earlier vertices. Shape (dim n - dim(dim+1)/2, 2) for
    ``n >= dim``."""
    if n < 3:
        raise ValueError('need at least 3 vertices')
    edges = [[0, 1], [1, 2], [0, 2]]
    for v in range(3, n):
        for u in sorted(rng.choice(v, size=min(dim, v), replace=False)):
            edges.append([int(u), v])
    return np.array(edges, dtype=int)


def _robot(name, x, edges, support, limits: Limits) -> Robot:
    d = {'name': name, 'dim': x.shape[1], 'nodes': x.tolist(), 'edges': edges.tolist(),
         'support': list(support), 'limits': dict(vars(limits))}
    if x.shape[1] == 2:
        d['plane'] = 'floor'           # vertices anywhere in the plane: no ground
    return robot_from_dict(d, source=f'<random {name}>')


def random_minimally_rigid(n: int, seed: int, dim: int = 3, limits: Limits | None = None,
                           radius: float = 2.0, max_tries: int = 5000, stable: bool = False,
                           name: str | None = None, neighbours: str = 'random',
                           max_attempts: int = 20, batch: int = 1) -> Robot:
    """Build a random minimally rigid robot as in sec. 2.6.4.

    Parameters
    ----------
    n : int
        Number of vertices (>= 3).
    seed : int
        Seed of ``numpy.random.default_rng``; the result is a pure function of the arguments.
    dim : int
        2 or 3 (2D robots are ``plane: floor``: vertices anywhere in the plane).
    limits : Limits, optional
        Feasibility limits (default: sec. 2.6.4 values: lengths 0.5-4, 10 deg, 0.15, 0.005).
    radius : float
        New vertices are sampled uniformly in a ball of this radius around the centroid of the
        vertices they connect to (3D: upper half space z >= 0).
    max_tries : int
        Samples per vertex before the neighbour choice is redrawn.
    stable : bool
        3D: also require the centre of mass to project inside the support triangle (vertices
        0, 1, 2 on the ground), so the robot stands still.
    name : str, optional
    neighbours : {'random', 'local'}
        'random' (sec. 2.6.4): the new vertex joins ``dim`` vertices drawn uniformly from all
        existing ones. 'local': one random anchor vertex plus ``dim - 1`` drawn from its 5 nearest
        vertices; large robots (50 vertices) stay feasible this way, while with 'random' the
        structure gets entangled and sampling stalls.
    batch : int
        Candidate positions drawn and checked at once (vectorised); 1 reproduces the sequential
        sampling (and the library robot ``random7``), larger values are much faster for big robots.
    max_attempts : int
        Full restarts (from a new base triangle) before giving up with RuntimeError.

    Large robots usually need ``rigidity_index_min = 0``: the worst-case index of eq. 2.17 falls
    with the number of vertices (about 1e-6 at 20 vertices here), so the 0.005 of sec. 2.6.4 only
    suits small robots.

    Returns
    -------
    Robot
        Support ``[0, 1, 2]`` (3D; the base triangle at z = 0) or ``[0, 1]`` (2D).
    """
    limits = Limits() if limits is None else limits
    rng = np.random.default_rng(seed)
    name = name or f'random{n}_seed{seed}'
    support = [0, 1, 2] if dim == 3 else [0, 1]
    for _attempt in range(max_attempts):
        x = _base_triangle(rng, dim, limits)
        edges = [[0, 1], [1, 2], [0, 2]]
        ok = True
        for v in range(3, n):
            placed = False
            for _redraw in range(20):
                if neighbours == 'local':
                    anchor = int(rng.integers(v))
                    near = np.argsort(np.linalg.norm(x - x[anchor], axis=1))[1:6]
                    nb = sorted([anchor] + [int(u)
                                            for u in rng.choice(near, size=min(dim - 1, len(near)),
                                                                replace=False)])
                else:
                    nb = sorted(int(u) for u in rng.choice(v, size=min(dim, v), replace=False))
                cand_edges = np.array(edges + [[u, v] for u in nb])
                centre = x[nb].mean(axis=0)
                for _ in range(max(1, max_tries // (20 * batch))):
                    P = np.array([centre + radius * _ball(rng, dim) for _ in range(batch)])
                    if dim == 3:
                        P[:, 2] = np.abs(P[:, 2])
                    good = np.nonzero(_new_vertex_ok(x, np.array(edges), nb, P, limits))[0]
                    for c in good:                       # first candidate that also keeps rigidity
                        xv = np.vstack([x, P[c]])
                        if limits.rigidity_index_min <= 0.0 or \
                                rigidity_index(xv, cand_edges) >= limits.rigidity_index_min:
                            x, edges, placed = xv, cand_edges.tolist(), True
                            break
                    if placed:
                        break
                if placed:
                    break
            if not placed:
                ok = False
                break
        if not ok:
            continue
        robot = _robot(name, x, np.array(edges), support, limits)
        if not is_feasible(robot, robot.x0):     # the incremental checks are exact; re-verify
            continue
        if stable and dim == 3 and not _com_inside(robot):
            continue
        return robot
    raise RuntimeError(f'could not build a feasible random robot with n={n}, seed={seed}')


def _new_vertex_ok(x: np.ndarray, edges: np.ndarray, nb, P: np.ndarray,
                   limits: Limits) -> np.ndarray:
    """Which candidate positions P (c, dim) of a new vertex joined to ``nb`` keep every geometric
    constraint (lengths 2.11, collisions 2.12, angles 2.14, ground) of a framework (x, edges) that
    already satisfies them: only the constraints that involve a new edge are evaluated."""
    c, dim = P.shape
    nb = np.asarray(nb, dtype=int)
    D = P[:, None, :] - x[nb][None, :, :]                      # new edge vectors (c, q, dim)
    L = np.linalg.norm(D, axis=2)
    ok = np.all((L >= limits.length_min) & (L <= limits.length_max), axis=1)
    if dim == 3:
        ok &= P[:, 2] >= 0.0
    cmin = np.cos(np.radians(limits.angle_min_deg))
    # angles at the new vertex between its new edges
    for a in range(len(nb)):
        for b in range(a + 1, len(nb)):
            u, w = -D[:, a], -D[:, b]
            cos = np.einsum('ij,ij->i', u, w) / (L[:, a] * L[:, b])
            ok &= cos <= cmin
    for a, u in enumerate(nb):
        # angles at the neighbour u between the new edge and its existing edges
        others = np.concatenate([edges[edges[:, 0] == u, 1], edges[edges[:, 1] == u, 0]])
        if others.size:
            E = x[others] - x[u]                              # (o, dim)
            cos = (D[:, a] @ E.T) / (L[:, a][:, None] * np.linalg.norm(E, axis=1)[None, :])
            ok &= np.all(cos <= cmin, axis=1)
        # collisions of the new edge with every existing edge not touching u
        far = edges[(edges[:, 0] != u) & (edges[:, 1] != u)]
        if far.size and ok.any():
            k = far.shape[0]
            P1 = np.repeat(x[u][None], c * k, axis=0)
            Q1 = np.repeat(P, k, axis=0)
            P2 = np.tile(x[far[:, 0]], (c, 1))
            Q2 = np.tile(x[far[:, 1]], (c, 1))
            d = segment_distances(P1, Q1, P2, Q2)[0].reshape(c, k)
            ok &= np.all(d > limits.collision_distance, axis=1)
    return ok


def _ball(rng, dim):
    while True:
        p = rng.uniform(-1.0, 1.0, dim)
        if p @ p <= 1.0:
            return p


def _base_triangle(rng, dim, limits: Limits) -> np.ndarray:
    cmin = np.cos(np.radians(max(limits.angle_min_deg, 20.0)))
    while True:
        pts = rng.uniform(-1.5, 1.5, (3, 2))
        L = np.linalg.norm(pts - np.roll(pts, 1, axis=0), axis=1)
        if L.min() < max(limits.length_min, 0.8) or L.max() > limits.length_max:
            continue
        ok = True
        for i in range(3):
            u, w = pts[(i + 1) % 3] - pts[i], pts[(i + 2) % 3] - pts[i]
            if u @ w / (np.linalg.norm(u) * np.linalg.norm(w)) > cmin:
                ok = False
        if ok:
            return np.hstack([pts, np.zeros((3, 1))]) if dim == 3 else pts


def _com_inside(robot: Robot) -> bool:
    from .mass import center_of_mass
    c = center_of_mass(robot.x0, robot)[:2]
    tri = robot.x0[list(robot.support), :2]
    signs = []
    for i in range(3):
        a, b = tri[i], tri[(i + 1) % 3]
        signs.append((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
    signs = np.array(signs)
    return bool(np.all(signs > 0) or np.all(signs < 0))


def random7_dict(seed: int = 7) -> dict:
    """YAML-ready dict of the library robot ``random7`` (7 vertices, 15 edges, sec. 2.6.4)."""
    r = random_minimally_rigid(7, seed, dim=3, stable=True, name='random7')
    return {'name': 'random7', 'dim': 3, 'nodes': [[float(round(v, 12)) for v in p] for p in r.x0],
            'edges': r.edges.tolist(), 'support': list(r.support), 'limits': dict(vars(r.limits))}
