"""Default demo goal: a centroid of the triangular grid spanned by the initial support triangle,
about three body lengths from the start."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import ROBOTS


def test_grid_centroids_are_triangle_centroids():
    from truss_bringup.demo import grid_centroids
    tri = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, np.sqrt(3) / 2]])
    c = grid_centroids(tri, extent=2)
    assert c.shape == (2 * 25, 2)
    # the support triangle's own centroid is one of them
    assert np.min(np.linalg.norm(c - tri.mean(axis=0), axis=1)) < 1e-12
    # every centroid is at distance 1/sqrt(3) (circumradius) from three lattice points
    a, b = tri[1] - tri[0], tri[2] - tri[0]
    lattice = np.array([i * a + j * b for i in range(-4, 5) for j in range(-4, 5)])
    for p in c:
        d = np.sort(np.linalg.norm(lattice - p, axis=1))
        assert d[:3] == pytest.approx([1 / np.sqrt(3)] * 3)
        assert d[3] > 1 / np.sqrt(3) + 1e-6


def test_default_goal_octahedron():
    from truss_kinematics.model import load_robot
    from truss_bringup.analysis import body_length
    from truss_bringup.demo import default_goal, grid_centroids
    robot = load_robot(ROBOTS / 'octahedron.yaml')
    g = default_goal(robot)
    sup = robot.x0[list(robot.support), :2]
    start = sup.mean(axis=0)
    bl = body_length(robot.x0)
    assert abs(np.linalg.norm(g - start) - 3 * bl) < 0.5 * np.linalg.norm(sup[1] - sup[0])
    assert g[0] > start[0]
    assert np.min(np.linalg.norm(grid_centroids(sup) - g, axis=1)) < 1e-12


def test_process_count_of_the_demo():
    import os

    from truss_bringup.demo import process_count
    assert process_count('cores') == len(os.sched_getaffinity(0))
    assert process_count('agents') is None
    assert process_count('3') == 3
    with pytest.raises(ValueError, match='expected at least 1 process, got 0'):
        process_count('0')
    with pytest.raises(ValueError, match="expected 'cores', 'agents' or a count"):
        process_count('many')
