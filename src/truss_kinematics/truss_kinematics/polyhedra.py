"""Larger library robots from convex polyhedra: triangulated hulls, tubes from a face colouring.

An isoperimetric robot whose every edge lies in exactly one tube needs every vertex of even
degree (each tube passing a vertex uses two of its edges). A triangulated sphere whose vertex
degrees are all even has 2-colourable faces (Heawood), and one colour class is then a set of
edge-disjoint triangles covering every edge once: those triangles are the tubes. The regular
octahedron is the smallest case (4 tubes, 12 modules); the icosahedron (every degree 5) has no
such routing at all, so it can only be built as a linear-actuator truss.

Builders (coordinates on the unit sphere, then scaled so the longest edge is ``edge`` metres and
stood on a face with its centroid over the origin):

- :func:`tetrakis_hexahedron`: cube with a pyramid on every face, 14 vertices (degrees 6 and 4),
  36 edges, 24 congruent isosceles faces; as an isoperimetric robot 12 triangular tubes, 36
  modules.
- :func:`disdyakis_dodecahedron`: the barycentric subdivision of the cube, 26 vertices (degrees
  8, 6, 4), 72 edges, 48 congruent scalene faces; 24 tubes, 72 modules.
- :func:`icosahedron`: 12 vertices (degree 5), 30 edges, 20 equilateral faces (a linear-actuator
  truss only).

Faces of every builder are congruent under the polyhedron's symmetry group, so all tubes have
the same length.

Notation
--------
n, m        numbers of vertices and edges
x           vertex positions, ``(n, 3)`` [m]
F           triangular faces of the convex hull, ``(2n - 4, 3)``, outward-oriented
c(f)        face colour in {0, 1}; faces sharing an edge have different colours
"""
from __future__ import annotations

import itertools
import math

import numpy as np

__all__ = ['hull_faces', 'edges_of', 'face_colouring', 'stand_on_face', 'tetrakis_hexahedron',
           'disdyakis_dodecahedron', 'icosahedron', 'polyhedron_robot']


def hull_faces(x: np.ndarray) -> np.ndarray:
    """Triangular faces of the convex hull of ``x`` (``(f, 3)`` vertex indices, counter-clockwise
    seen from outside).

    Raises
    ------
    ValueError
        If a point is not a hull vertex or a hull facet is not a triangle (coplanar points).
    """
    from scipy.spatial import ConvexHull
    x = np.asarray(x, dtype=float)
    hull = ConvexHull(x)
    if len(hull.vertices) != len(x):
        raise ValueError(f'{len(x) - len(hull.vertices)} points are not hull vertices')
    faces = []
    centre = x.mean(axis=0)
    for simplex in hull.simplices:
        a, b, c = (int(v) for v in simplex)
        nrm = np.cross(x[b] - x[a], x[c] - x[a])
        if np.dot(nrm, x[a] - centre) < 0.0:
            b, c = c, b
        faces.append((a, b, c))
    # coplanar neighbours (a quad split in two by qhull) would leave a flat edge
    normals = {f: eq[:3] for f, eq in zip(faces, hull.equations)}
    for f, g in itertools.combinations(faces, 2):
        if len(set(f) & set(g)) == 2 and abs(float(np.dot(normals[f], normals[g]))) > 1 - 1e-9:
            raise ValueError(f'faces {f} and {g} are coplanar: the hull is not triangulated')
    return np.array(faces, dtype=int)


def edges_of(faces: np.ndarray) -> list[list[int]]:
    """Sorted unique edges ``[i, j]`` (i < j) of a set of triangles."""
    out = set()
    for f in faces:
        for k in range(3):
            a, b = int(f[k]), int(f[(k + 1) % 3])
            out.add((min(a, b), max(a, b)))
    return [list(e) for e in sorted(out)]


def face_colouring(faces: np.ndarray) -> np.ndarray:
    """Colour ``c(f)`` in {0, 1} with different colours across every edge (breadth first from
    face 0).

    Raises
    ------
    ValueError
        If the faces are not 2-colourable (some vertex has odd degree).
    """
    by_edge: dict[tuple[int, int], list[int]] = {}
    for i, f in enumerate(faces):
        for k in range(3):
            a, b = int(f[k]), int(f[(k + 1) % 3])
            by_edge.setdefault((min(a, b), max(a, b)), []).append(i)
    colour = -np.ones(len(faces), dtype=int)
    colour[0] = 0
    queue = [0]
    while queue:
        i = queue.pop()
        f = faces[i]
        for k in range(3):
            a, b = int(f[k]), int(f[(k + 1) % 3])
            for j in by_edge[(min(a, b), max(a, b))]:
                if j == i:
                    continue
                if colour[j] < 0:
                    colour[j] = 1 - colour[i]
                    queue.append(j)
                elif colour[j] == colour[i]:
                    raise ValueError(f'faces {i} and {j} share edge [{a}, {b}] and cannot take '
                                     'different colours (a vertex of odd degree)')
    return colour


def _rotation_to(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotation matrix taking the unit vector ``u`` onto the unit vector ``v`` (Rodrigues)."""
    w = np.cross(u, v)
    s, c = float(np.linalg.norm(w)), float(np.dot(u, v))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        p = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        k = np.cross(u, p)
        k /= np.linalg.norm(k)
        return 2.0 * np.outer(k, k) - np.eye(3)
    k = w / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * kx + (1 - c) * kx @ kx


def stand_on_face(x: np.ndarray, face) -> np.ndarray:
    """``x`` rotated so ``face`` lies on z = 0 with the body above it, its first vertex on the
    -y axis and its centroid over the origin."""
    x = np.asarray(x, dtype=float)
    a, b, c = (int(v) for v in face)
    nrm = np.cross(x[b] - x[a], x[c] - x[a])
    nrm /= np.linalg.norm(nrm)
    if np.dot(nrm, x[a] - x.mean(axis=0)) < 0:
        nrm = -nrm
    y = (x - x[[a, b, c]].mean(axis=0)) @ _rotation_to(nrm, np.array([0.0, 0.0, -1.0])).T
    ang = math.atan2(y[a, 1], y[a, 0])
    t = -math.pi / 2 - ang
    rz = np.array([[math.cos(t), -math.sin(t), 0.0], [math.sin(t), math.cos(t), 0.0],
                   [0.0, 0.0, 1.0]])
    y = y @ rz.T
    y[:, 2] -= y[[a, b, c], 2].mean()
    y[np.abs(y) < 1e-13] = 0.0
    return y


def tetrakis_hexahedron() -> np.ndarray:
    """Cube vertices and face centres on the unit sphere, ``(14, 3)``: cube vertices first."""
    cube = [np.array(p) / math.sqrt(3.0) for p in itertools.product((-1.0, 1.0), repeat=3)]
    axes = [s * np.eye(3)[i] for i in range(3) for s in (-1.0, 1.0)]
    return np.array(cube + axes)


def disdyakis_dodecahedron() -> np.ndarray:
    """Barycentric subdivision of the cube on the unit sphere, ``(26, 3)``: face centres (6),
    cube vertices (8), edge midpoints (12).

    Face centres ``(+-1, 0, 0)``, cube vertices ``0.62 (+-1, +-1, +-1)``, edge midpoints
    ``0.74 (+-1, +-1, 0)``: a convex hull with 48 triangles and no four vertices coplanar (the
    Catalan proportions are not needed: every face is one of the 48 images of one triangle under
    the cube's symmetry group, so all are congruent). Of the proportions that keep the hull
    triangulated, these give the largest worst-case rigidity index (eq. 2.17) on a 0.04 grid:
    0.0024.
    """
    axes = [s * np.eye(3)[i] for i in range(3) for s in (-1.0, 1.0)]
    cube = [0.62 * np.array(p) for p in itertools.product((-1.0, 1.0), repeat=3)]
    mids = []
    for i, j in itertools.combinations(range(3), 2):
        for si, sj in itertools.product((-1.0, 1.0), repeat=2):
            p = np.zeros(3)
            p[i], p[j] = si, sj
            mids.append(0.74 * p)
    return np.array(axes + cube + mids)


def icosahedron() -> np.ndarray:
    """The regular icosahedron's 12 vertices ``(0, +-1, +-phi)`` and cyclic permutations."""
    phi = (1.0 + math.sqrt(5.0)) / 2.0
    pts = []
    for s1, s2 in itertools.product((-1.0, 1.0), repeat=2):
        pts += [[0.0, s1, s2 * phi], [s1, s2 * phi, 0.0], [s2 * phi, 0.0, s1]]
    return np.array(pts)


def polyhedron_robot(name: str, x: np.ndarray, size: float, *, tubes: bool,
                     rigidity_index_min: float = 0.005) -> dict:
    """YAML-ready dict of a robot on the hull of ``x``, standing on hull face 0, vertices
    renumbered so the support is ``[0, 1, 2]``; scaled to tubes of length ``size`` [m] (with
    ``tubes``) or to the longest edge ``size`` [m] (without).

    With ``tubes``, one colour class of the faces (the one holding the support face) becomes the
    tubes, each with stop 0 at its lowest-numbered vertex; limits as for the other isoperimetric
    library robots (minimum edge 0.28 m, maximum the tube length minus twice that, collision
    distance 0.1 m). Without, a linear-actuator truss with the limits of ``octahedron_lar``.
    ``rigidity_index_min`` is the limit of eq. 2.17 (the index of a truss falls with its size:
    0.005 is the dissertation's value for six vertices).
    """
    faces = hull_faces(x)
    # renumber: support face first, then by height after standing on it
    y = stand_on_face(x, faces[0])
    rest = [i for i in np.lexsort((y[:, 1], y[:, 0], np.round(y[:, 2], 9)))
            if i not in set(faces[0].tolist())]
    order = [int(v) for v in faces[0]] + [int(v) for v in rest]
    new = {old: k for k, old in enumerate(order)}
    y = y[order]
    faces = np.array([[new[int(v)] for v in f] for f in faces])
    edges = edges_of(faces)
    lengths = [float(np.linalg.norm(y[i] - y[j])) for i, j in edges]
    if tubes:
        f0 = faces[0]
        perimeter = sum(float(np.linalg.norm(y[f0[i]] - y[f0[(i + 1) % 3]])) for i in range(3))
        y = y * (size / perimeter)
    else:
        y = y * (size / max(lengths))
    d = {'name': name, 'dim': 3, 'nodes': [[float(round(v, 12)) for v in p] for p in y],
         'edges': edges, 'support': [0, 1, 2]}
    if tubes:
        colour = face_colouring(faces)
        tube_faces = [f for f, c in zip(faces, colour) if c == colour[0]]
        out, total = [], None
        for f in sorted(tube_faces, key=lambda f: sorted(f.tolist())):
            k = int(np.argmin(f))
            stops = [int(f[(k + i) % 3]) for i in range(3)]
            length = sum(float(np.linalg.norm(y[stops[i]] - y[stops[(i + 1) % 3]]))
                         for i in range(3))
            total = length if total is None else total
            if abs(length - total) > 1e-9 * total:
                raise ValueError(f'{name}: tubes of different lengths ({length} and {total})')
            out.append({'stops': stops, 'length': float(round(length, 12))})
        d['tubes'] = out
        lmin = 0.28
        d['limits'] = {'length_min': lmin, 'length_max': float(round(total - 2 * lmin, 12)),
                       'collision_distance': 0.1, 'angle_min_deg': 10.0,
                       'rigidity_index_min': rigidity_index_min, 'move_max': 0.05}
    else:
        d['limits'] = {'length_min': 0.5, 'length_max': 4.0, 'collision_distance': 0.15,
                       'angle_min_deg': 10.0, 'rigidity_index_min': rigidity_index_min,
                       'move_max': 0.075}
    return d
