"""The larger library robots from convex polyhedra (truss_kinematics.polyhedra): Euler's formula,
tubes covering every edge exactly once, equal tube lengths, standing on a face, rigidity, and the
icosahedron's odd degrees rejected."""
from __future__ import annotations

import numpy as np
import pytest

from truss_kinematics import polyhedra as ph
from truss_kinematics.constraints import is_feasible
from truss_kinematics.model import robot_from_dict
from truss_kinematics.rigidity import is_infinitesimally_rigid

CASES = [(ph.tetrakis_hexahedron, 14, 36, {4, 6}), (ph.disdyakis_dodecahedron, 26, 72, {4, 6, 8}),
         (ph.icosahedron, 12, 30, {5})]


@pytest.mark.parametrize('make, n, m, degrees', CASES)
def test_hulls_are_triangulated_spheres(make, n, m, degrees):
    x = make()
    faces = ph.hull_faces(x)
    edges = ph.edges_of(faces)
    assert (len(x), len(edges)) == (n, m)
    assert len(x) - len(edges) + len(faces) == 2                 # Euler
    assert len(edges) == 3 * len(x) - 6                          # triangulated
    assert set(np.bincount(np.array(edges).ravel()).tolist()) == degrees
    centre = x.mean(axis=0)
    for a, b, c in faces:                                        # outward orientation
        assert np.dot(np.cross(x[b] - x[a], x[c] - x[a]), x[a] - centre) > 0


def test_odd_degree_has_no_face_colouring():
    with pytest.raises(ValueError, match='odd degree'):
        ph.face_colouring(ph.hull_faces(ph.icosahedron()))
    with pytest.raises(ValueError, match='odd degree'):
        ph.polyhedron_robot('ico', ph.icosahedron(), 3.4, tubes=True)


def test_coplanar_points_are_rejected():
    cube = np.array([[i, j, k] for i in (0.0, 1.0) for j in (0.0, 1.0) for k in (0.0, 1.0)])
    with pytest.raises(ValueError, match='coplanar'):
        ph.hull_faces(cube)
    with pytest.raises(ValueError, match='not hull vertices'):
        ph.hull_faces(np.vstack([cube, [[0.5, 0.5, 0.5]]]))


@pytest.mark.parametrize('make, rigidity', [(ph.tetrakis_hexahedron, 0.005),
                                            (ph.disdyakis_dodecahedron, 0.001)])
def test_tubes_cover_every_edge_once_with_equal_lengths(make, rigidity):
    d = ph.polyhedron_robot('r', make(), 3.4, tubes=True, rigidity_index_min=rigidity)
    robot = robot_from_dict(d, 'r.yaml')
    covered = sorted(k for t in robot.tubes for k in t.edge_ids)
    assert covered == list(range(robot.m))                       # each edge in one tube
    assert all(len(t.stops) == 3 for t in robot.tubes)
    lengths = [t.length for t in robot.tubes]
    np.testing.assert_allclose(lengths, 3.4, rtol=1e-9)
    assert robot.n_modules == robot.m and len(robot.passive_modules) == len(robot.tubes)
    x = robot.x0
    np.testing.assert_allclose(x[[0, 1, 2], 2], 0.0, atol=1e-12)  # standing on the support face
    assert x[:, 2].min() > -1e-12
    np.testing.assert_allclose(x[[0, 1, 2], :2].mean(axis=0), 0.0, atol=1e-12)
    assert is_infinitesimally_rigid(x, robot.edges)
    assert is_feasible(robot, x)


def test_lar_is_scaled_to_its_longest_edge():
    d = ph.polyhedron_robot('ico', ph.icosahedron(), 1.5, tubes=False)
    x = np.array(d['nodes'])
    lengths = [np.linalg.norm(x[i] - x[j]) for i, j in d['edges']]
    np.testing.assert_allclose(lengths, 1.5, rtol=1e-9)           # regular: all edges equal
    assert 'tubes' not in d
