"""Tipping (sec. 2.4.3): hand-built cases with closed-form answers, and settle() invariants."""
import math

import numpy as np
import pytest

from truss_kinematics.model import robot_from_dict
from truss_kinematics.rigidity import edge_lengths
from truss_sim.core import SimConfig, Simulator
from truss_kinematics.tipping import TippingError, center_of_mass, com_inside, settle, tip_once

TETRA_EDGES = [[0, 1], [1, 2], [0, 2], [0, 3], [1, 3], [2, 3]]


def _line_distance(p, a, b):
    u = (b - a) / np.linalg.norm(b - a)
    r = p - a
    return float(np.linalg.norm(r - (r @ u) * u))


def test_hand_built_tip_rotates_about_edge_ab_and_lands_on_the_apex():
    # feet a, b, c on the ground; heavy apex d beyond edge ab (y < 0): COM y = (0.8 - 6) / 13 < 0
    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.8, 0.0], [0.5, -0.6, 0.5]])
    mass = np.array([1.0, 1.0, 1.0, 10.0])
    assert not com_inside(x, (0, 1, 2), mass)
    x_new, support, events = settle(x, (0, 1, 2), mass)
    assert len(events) == 1
    ev = events[0]
    assert set(ev.pivot) == {0, 1} and ev.new_support[2] == 3 and set(support) == {0, 1, 3}
    phi = math.atan2(0.5, 0.6)                            # apex angle above the ground about ab
    assert ev.angle == pytest.approx(phi, abs=1e-12)
    # closed form of the rotated shape: apex on the ground at its distance from ab, c lifted
    np.testing.assert_allclose(x_new[3], [0.5, -math.hypot(0.6, 0.5), 0.0], atol=1e-12)
    np.testing.assert_allclose(x_new[2], [0.5, 0.8 * math.cos(phi), 0.8 * math.sin(phi)],
                               atol=1e-12)
    np.testing.assert_array_equal(x_new[:2], x[:2])
    np.testing.assert_allclose(ev.center_of_mass, center_of_mass(x_new, mass), atol=1e-15)
    assert com_inside(x_new, support, mass)


def test_stable_shape_does_not_tip():
    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.8, 0.0], [0.5, 0.3, 0.5]])
    x_new, support, events = settle(x, (0, 1, 2), np.ones(4))
    assert events == [] and support == (0, 1, 2)
    np.testing.assert_array_equal(x_new, x)


def test_nearest_edge_is_the_pivot():
    # COM beyond both edge bc and edge ca would be possible; here it is beyond bc only, near it
    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.7, 0.7, 0.4]])
    mass = np.array([0.1, 0.1, 0.1, 10.0])
    _, _, ev = tip_once(x, (0, 1, 2), mass)
    assert set(ev.pivot) == {1, 2} and ev.new_support[2] == 3
    # apex distance to the line x + y = 1 (outward normal (1,1)/sqrt2), height 0.4
    h = (0.7 + 0.7 - 1.0) / math.sqrt(2.0)
    assert ev.angle == pytest.approx(math.atan2(0.4, h), abs=1e-12)


def test_settle_invariants_on_random_rigid_bodies():
    rng = np.random.default_rng(21)
    tipped = 0
    for _ in range(200):
        feet = np.column_stack([rng.uniform(-1, 1, (3, 2)), np.zeros(3)])
        top = np.column_stack([rng.uniform(-2.5, 2.5, (4, 2)), rng.uniform(0.1, 2.0, 4)])
        x = np.vstack([feet, top])
        mass = rng.uniform(0.1, 2.0, 7)
        try:
            x_new, support, events = settle(x, (0, 1, 2), mass, max_tips=20)
        except TippingError:
            continue
        tipped += bool(events)
        d0 = np.linalg.norm(x[:, None] - x[None], axis=2)
        d1 = np.linalg.norm(x_new[:, None] - x_new[None], axis=2)
        np.testing.assert_allclose(d1, d0, atol=1e-9)                   # rigid motion
        assert np.all(x_new[:, 2] >= -1e-9)                             # nothing below the ground
        np.testing.assert_allclose(x_new[list(support), 2], 0.0, atol=1e-12)
        assert com_inside(x_new, support, mass)
        sup = (0, 1, 2)
        for ev in events:                                               # a chain of tips
            assert (ev.old_support == sup and set(ev.pivot) <= set(sup)
                    and 0.0 <= ev.angle <= math.pi)
            sup = ev.new_support
        assert sup == support
    assert tipped > 50


def test_simulator_tips_a_lar_tetrahedron_when_driven_over_an_edge():
    robot = robot_from_dict({
        'name': 'tetra', 'dim': 3, 'edges': TETRA_EDGES, 'support': [0, 1, 2],
        'nodes': [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.8, 0.0], [0.5, 0.2, 0.7]],
        'mass': {'per_node': [1.0, 1.0, 1.0, 10.0]}})
    sim = Simulator(robot, SimConfig(max_speed=0.2, motor_time_constant=0.0))
    rho = math.hypot(0.2, 0.7)                             # apex distance from the axis ab
    result = None
    for _ in range(400):
        before = sim.state
        result = sim.step({5: 0.2}, 0.01)                  # lengthen edge c-d: d swings over ab
        assert result.accepted, result.reason
        if result.tips:
            break
    assert result is not None and len(result.tips) == 1
    ev = result.tips[0]
    st = sim.state
    assert set(ev.pivot) == {0, 1} and ev.new_support[2] == 3 and set(st.support) == {0, 1, 3}
    assert st.tip_count == 1
    np.testing.assert_array_equal(st.x[:2], before.x[:2])              # the pivot feet stay
    assert st.x[3, 2] == 0.0 and st.x[3, 1] == pytest.approx(-rho, abs=1e-9)
    # c was on the ground at distance 0.8 from ab; after rotating by the tip angle it is lifted
    assert st.x[2, 2] == pytest.approx(0.8 * math.sin(ev.angle), abs=1e-9)
    assert _line_distance(st.x[2], st.x[0], st.x[1]) == pytest.approx(0.8, abs=1e-9)
    np.testing.assert_allclose(st.edge_lengths, edge_lengths(st.x, robot.edges), atol=0)
    np.testing.assert_allclose(st.edge_lengths, st.motor_positions, rtol=1e-9)
    assert sim.com_inside_support()
    # the step before the tip had the centre of mass inside (y >= 0), right after it is beyond ab
    assert before.center_of_mass[1] >= -1e-9


def test_unstable_initial_shape_settles_at_construction():
    robot = robot_from_dict({
        'name': 'leaning', 'dim': 3, 'edges': TETRA_EDGES, 'support': [0, 1, 2],
        'nodes': [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.8, 0.0], [0.5, -0.6, 0.5]],
        'mass': {'per_node': [1.0, 1.0, 1.0, 10.0]}})
    sim = Simulator(robot)
    assert len(sim.initial_tips) == 1 and set(sim.support) == {0, 1, 3}
    assert sim.state.tip_count == 1 and sim.com_inside_support()
    sim.reset()
    assert set(sim.support) == {0, 1, 3} and sim.state.tip_count == 0


@pytest.mark.parametrize('plane', ['vertical', 'floor'])
def test_2d_robot_never_tips(plane):
    robot = robot_from_dict({'name': 'lean2d', 'dim': 2, 'plane': plane,
                             'edges': [[0, 1], [1, 2], [0, 2]],
                             'nodes': [[0.0, 0.0], [1.0, 0.0], [3.0, 1.0]], 'support': [0, 1]})
    sim = Simulator(robot)
    for _ in range(10):
        assert sim.step({2: 0.05}, 0.02).tips == ()
    assert sim.state.tip_count == 0 and sim.support == (0, 1)


@pytest.mark.parametrize('plane', ['vertical', 'floor'])
def test_2d_ground_follows_the_plane(plane):
    """truss_fig45_2d as either kind; lengthening edge 5 (vertices 2, 4) pushes the free bottom
    vertex 2 (on y = 0) downwards. A vertical-plane robot stands on the ground: the step is
    refused; a floor-plane robot has no ground and moves. Either way the contact flags are the two
    fixed vertices (2D supports never change)."""
    import dataclasses
    from truss_kinematics.model import load_robot
    r = dataclasses.replace(load_robot('truss_fig45_2d'), plane=plane)
    sim = Simulator(r)
    x0 = sim.state.x.copy()
    assert sim.state.contact.tolist() == [True, True, False, False, False, False]
    results = [sim.step({5: 0.05}, 0.02) for _ in range(20)]
    if plane == 'vertical':
        assert not results[0].accepted
        assert results[0].reason.startswith('vertex 2 would go') and 'below the ground' in \
            results[0].reason
        np.testing.assert_array_equal(sim.state.x, x0)
    else:
        assert all(res.accepted for res in results)
        assert sim.state.x[2, 1] < -0.01
