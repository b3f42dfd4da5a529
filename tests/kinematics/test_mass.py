"""Vertex masses of sec. 2.6.1 (uniform edges, half of each edge's mass to each end:
``m_i = d_i / (2 N_L)``) on irregular graphs, against values counted by hand from the edge lists,
and centres of mass that depend on the rule (a rule of 1/n would fail every test here)."""
from __future__ import annotations

import numpy as np
import pytest

from truss_kinematics.mass import center_of_mass, mass_matrix
from truss_kinematics.model import robot_from_dict
from truss_kinematics.tipping import com_inside, settle

from .conftest import robot

# K4 on 0..3 plus vertex 4 joined to 1, 2, 3: degrees 3, 4, 4, 4, 3 (N_L = 9). Feet 0, 1, 2 on the
# ground; vertex 4 hangs out over the support edge (1, 2), the line x + y = 1.
LEAN = {'name': 'lean', 'dim': 3, 'support': [0, 1, 2],
        'nodes': [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.2, 0.2, 1.0],
                  [1.35, 1.35, 0.5]],
        'edges': [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3], [1, 4], [2, 4], [3, 4]]}


def test_masses_of_irregular_library_robots_by_hand():
    # random7 (15 edges): vertex 0 is in edges (0,1) (0,2) (0,3) (0,4) (0,6), ... -> degrees
    # 5, 4, 5, 5, 5, 3, 3
    r = robot('random7')
    np.testing.assert_allclose(r.mass, np.array([5, 4, 5, 5, 5, 3, 3]) / 30.0, rtol=1e-15)
    # truss_fig45_2d (9 edges): bottom corners and top in 2 edges, the others in 4
    r = robot('truss_fig45_2d')
    np.testing.assert_allclose(r.mass, np.array([2, 4, 2, 4, 4, 2]) / 18.0, rtol=1e-15)
    # octahedron: 4-regular, the rule gives 1/6 each
    np.testing.assert_allclose(robot('octahedron').mass, np.full(6, 1.0 / 6.0), rtol=1e-15)


def test_masses_and_total_of_a_dict_robot_by_hand():
    r = robot_from_dict(dict(LEAN))
    np.testing.assert_allclose(r.mass, np.array([3, 4, 4, 4, 3]) / 18.0, rtol=1e-15)
    heavy = robot_from_dict(dict(LEAN, mass={'total': 36.0}))
    np.testing.assert_allclose(heavy.mass, [6.0, 8.0, 8.0, 8.0, 6.0], rtol=1e-15)
    given = robot_from_dict(dict(LEAN, mass={'per_node': [1.0, 0.0, 0.0, 0.0, 1.0]}))
    np.testing.assert_allclose(given.mass, [1.0, 0.0, 0.0, 0.0, 1.0])


def test_centre_of_mass_by_hand():
    # lean: x_com = (3*0 + 4*1 + 4*0 + 4*0.2 + 3*1.35) / 18 = 8.85 / 18, y by symmetry the same,
    # z = (4*1 + 3*0.5) / 18 = 5.5 / 18 (uniform masses: 2.55/5, 2.55/5, 1.5/5)
    r = robot_from_dict(dict(LEAN))
    want = np.array([8.85, 8.85, 5.5]) / 18.0
    np.testing.assert_allclose(center_of_mass(r.x0, r), want, rtol=1e-14)
    np.testing.assert_allclose(mass_matrix(r) @ r.x0.reshape(-1), want, rtol=1e-14)
    assert abs(want[0] - 2.55 / 5.0) > 0.01
    # random7: sum_i d_i p_i / 30 from the file's coordinates
    r7 = robot('random7')
    deg = np.array([5, 4, 5, 5, 5, 3, 3], dtype=float)
    np.testing.assert_allclose(center_of_mass(r7.x0, r7), deg @ r7.x0 / 30.0, rtol=1e-14)
    assert np.linalg.norm(deg @ r7.x0 / 30.0 - r7.x0.mean(axis=0)) > 0.01


def test_whether_the_robot_tips_depends_on_the_rule():
    """With the degree rule the overhanging light vertex keeps the centre of mass inside the
    support (x + y = 17.7/18 < 1); with equal masses it would be outside (5.1/5 > 1) and the robot
    would roll over the edge (1, 2)."""
    r = robot_from_dict(dict(LEAN))
    c = center_of_mass(r.x0, r)
    assert c[0] + c[1] == pytest.approx(17.7 / 18.0, rel=1e-14)
    assert com_inside(r.x0, r.support, r.mass)
    x, sup, events = settle(r.x0, r.support, r.mass)
    assert events == [] and sup == tuple(r.support)
    np.testing.assert_array_equal(x, r.x0)
    uniform = np.full(r.n, 1.0 / r.n)
    assert not com_inside(r.x0, r.support, uniform)
    _, sup_u, events_u = settle(r.x0, r.support, uniform)
    assert len(events_u) >= 1 and set(events_u[0].pivot) == {1, 2} and set(sup_u) != {0, 1, 2}
