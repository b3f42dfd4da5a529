"""Position solve from edge lengths: accuracy, agreement with scipy.optimize.root, refusals."""
import numpy as np
import pytest
from scipy.optimize import root

from truss_kinematics.model import load_robot, robot_from_dict
from truss_sim.random_truss import random_lar
from truss_kinematics.rigidity import edge_lengths
from truss_sim.core import SimConfig, Simulator
from truss_sim.solver import displacement_basis, solve_positions


def _scipy_solve(x, edges, L, P):
    """Independent reference: scipy's hybrid root finder on the same parametrisation."""
    n, dim = x.shape

    def fun(theta):
        xv = x.reshape(-1) + P @ theta
        Lx = edge_lengths(xv.reshape(n, dim), edges)
        return Lx - L
    if P.shape[1] == len(edges):
        sol = root(fun, np.zeros(P.shape[1]), method='hybr', options={'xtol': 1e-14})
    else:
        sol = root(fun, np.zeros(P.shape[1]), method='lm', options={'xtol': 1e-14, 'ftol': 1e-14})
    return (x.reshape(-1) + P @ sol.x).reshape(n, dim)


@pytest.mark.parametrize('name, mode', [('octahedron_lar', 'sliding'), ('octahedron_lar', 'pinned'),
                                        ('truss_fig45_2d', 'sliding'), ('truss_fig45_2d', 'pinned'),
                                        ('random20', 'sliding'), ('k5', 'pinned')])
def test_solve_meets_lengths_and_matches_scipy(name, mode):
    robot = random_lar(20, seed=4) if name == 'random20' else load_robot(name)
    x, edges = np.array(robot.x0), robot.edges
    rng = np.random.default_rng(11)
    P = displacement_basis(x, robot.support, mode)
    for _ in range(5):
        # a realisable target: lengths of a nearby shape that respects the contact
        x_target = x + (P @ rng.normal(0.0, 0.005, P.shape[1])).reshape(x.shape)
        L = edge_lengths(x_target, edges)
        res = solve_positions(x, edges, L, robot.support, mode, tol=1e-9)
        assert res.ok, res.reason
        rel = np.abs(edge_lengths(res.x, edges) - L) / L
        assert rel.max() <= 1e-9
        assert res.max_relative_error == pytest.approx(rel.max(), abs=1e-15)
        np.testing.assert_allclose(res.x, x_target, atol=1e-8)   # the shape the lengths came from
        ref = _scipy_solve(x, edges, L, P)
        assert np.abs(edge_lengths(ref, edges) - L).max() < 1e-9
        np.testing.assert_allclose(res.x, ref, atol=1e-8)
        if mode == 'pinned':
            np.testing.assert_array_equal(res.x[list(robot.support)], x[list(robot.support)])
        else:
            a = robot.support[0]
            np.testing.assert_array_equal(res.x[a], x[a])


def test_pinned_refuses_change_of_a_support_edge():
    robot = load_robot('octahedron_lar')
    x = np.array(robot.x0)
    L = edge_lengths(x, robot.edges)
    L[0] += 0.01                                          # edge 0 joins feet 0 and 1
    res = solve_positions(x, robot.edges, L, robot.support, 'pinned')
    assert not res.ok
    assert 'edge 0 between support vertices 0 and 1' in res.reason and 'do not slide' in res.reason
    np.testing.assert_array_equal(res.x, x)


def test_sliding_feet_stay_on_the_ground_and_on_their_line():
    robot = load_robot('octahedron_lar')
    x = np.array(robot.x0)
    L = edge_lengths(x, robot.edges)
    L[0] += 0.05
    res = solve_positions(x, robot.edges, L, robot.support, 'sliding')
    assert res.ok, res.reason
    a, b, c = robot.support
    np.testing.assert_array_equal(res.x[a], x[a])
    assert res.x[b, 2] == x[b, 2] and res.x[c, 2] == x[c, 2]
    d0, d1 = x[b, :2] - x[a, :2], res.x[b, :2] - x[a, :2]
    assert abs(d0[0] * d1[1] - d0[1] * d1[0]) < 1e-12    # b slid along a -> b
    assert np.linalg.norm(res.x[b] - res.x[a]) == pytest.approx(L[0], rel=1e-12)


def test_infeasible_lengths_are_refused():
    robot = load_robot('octahedron_lar')
    x = np.array(robot.x0)
    L = edge_lengths(x, robot.edges)
    L[6] *= 3.0                                           # breaks the triangle inequality
    res = solve_positions(x, robot.edges, L, robot.support, 'pinned')
    assert not res.ok
    assert 'no configuration meets the edge lengths' in res.reason
    np.testing.assert_array_equal(res.x, x)


def test_inconsistent_over_constrained_lengths_are_refused():
    robot = load_robot('k5')                              # 10 edges, 9 = 3n - 6 needed
    x = np.array(robot.x0)
    L = edge_lengths(x, robot.edges)
    L[9] += 0.01                                          # one edge alone cannot change
    res = solve_positions(x, robot.edges, L, robot.support, 'sliding')
    assert not res.ok and 'inconsistent lengths' in res.reason


def _least_squares_reference(x, edges, L, P):
    """Independent reference: scipy's Levenberg-Marquardt on min ||L(x + P theta) - L*||."""
    from scipy.optimize import least_squares
    n, dim = x.shape

    def fun(theta):
        return edge_lengths((x.reshape(-1) + P @ theta).reshape(n, dim), edges) - L
    sol = least_squares(fun, np.zeros(P.shape[1]), method='lm', xtol=1e-15, ftol=1e-15)
    return (x.reshape(-1) + P @ sol.x).reshape(n, dim)


@pytest.mark.parametrize('mode', ['sliding', 'pinned'])
def test_compliant_members_take_the_least_squares_shape(mode):
    robot = load_robot('k5')
    x = np.array(robot.x0)
    rng = np.random.default_rng(5)
    P = displacement_basis(x, robot.support, mode)
    moved = np.abs(P).sum(axis=1).reshape(x.shape).any(axis=1)
    free = np.flatnonzero(moved[robot.edges[:, 0]] | moved[robot.edges[:, 1]])
    for _ in range(5):
        L = edge_lengths(x, robot.edges)
        L[free] += rng.normal(0.0, 5e-4, free.size)          # independently driven: inconsistent
        rigid = solve_positions(x, robot.edges, L, robot.support, mode)
        assert not rigid.ok and 'inconsistent lengths' in rigid.reason
        res = solve_positions(x, robot.edges, L, robot.support, mode, strain_max=2e-3)
        assert res.ok, res.reason
        ref = _least_squares_reference(x, robot.edges, L, P)
        np.testing.assert_allclose(res.x, ref, atol=1e-8)
        strain = np.abs(edge_lengths(res.x, robot.edges) - L) / L
        assert 1e-6 < strain.max() <= 2e-3
        assert res.max_relative_error == pytest.approx(strain.max(), rel=1e-9)
    L = edge_lengths(x, robot.edges)
    L[free[0]] += 0.02                                       # beyond what members can take up
    res = solve_positions(x, robot.edges, L, robot.support, mode, strain_max=2e-3)
    assert not res.ok and 'inconsistent lengths' in res.reason


def test_singular_configuration_is_refused():
    flat = robot_from_dict({'name': 'flat', 'dim': 2, 'plane': 'vertical',
                            'nodes': [[0.0, 0.0], [2.0, 0.0], [1.0, 0.0]],
                            'edges': [[0, 1], [1, 2], [0, 2]], 'support': [0, 1]})
    res = solve_positions(np.array(flat.x0), flat.edges, edge_lengths(flat.x0, flat.edges),
                          flat.support, 'sliding')
    assert not res.ok and 'singular configuration' in res.reason
    with pytest.raises(ValueError, match='cannot simulate robot .flat.*singular configuration'):
        Simulator(flat, SimConfig(support_mode='sliding'))


def test_not_rigid_robot_is_refused():
    quad = robot_from_dict({'name': 'quad', 'dim': 2, 'plane': 'floor',
                            'nodes': [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]],
                            'edges': [[0, 1], [1, 2], [2, 3], [3, 0]], 'support': [0, 1]})
    with pytest.raises(ValueError, match='not rigid: 3 length equations for 4 free coordinates'):
        Simulator(quad)


def test_large_vertex_motion_is_refused():
    robot = load_robot('octahedron_lar')
    x = np.array(robot.x0)
    L = edge_lengths(x, robot.edges)
    L[3:6] *= 1.3
    res = solve_positions(x, robot.edges, L, robot.support, 'pinned', max_vertex_step=0.05)
    assert not res.ok and 'in one step (> max_vertex_step 0.05 m)' in res.reason
    assert solve_positions(x, robot.edges, L, robot.support, 'pinned').ok


def test_continuation_follows_the_branch_of_a_large_change():
    robot = load_robot('octahedron_lar')
    x = np.array(robot.x0)
    P = displacement_basis(x, robot.support, 'pinned')
    rng = np.random.default_rng(5)
    direction = (P @ rng.normal(size=P.shape[1])).reshape(x.shape)
    x_target = x + 0.08 * direction                       # ~0.2 m moves: many sub-steps
    L = edge_lengths(x_target, robot.edges)
    res = solve_positions(x, robot.edges, L, robot.support, 'pinned', max_length_change=0.01)
    assert res.ok, res.reason
    np.testing.assert_allclose(res.x, x_target, atol=1e-8)


def test_displacement_basis_dimensions():
    robot = load_robot('octahedron_lar')
    x = np.array(robot.x0)
    assert displacement_basis(x, robot.support, 'pinned').shape == (18, 9)
    P = displacement_basis(x, robot.support, 'sliding')
    assert P.shape == (18, 12)
    np.testing.assert_allclose(P.T @ P, np.eye(12), atol=1e-15)
    with pytest.raises(ValueError, match='support_mode: expected one of'):
        displacement_basis(x, robot.support, 'glued')


@pytest.mark.parametrize('mode', ['pinned', 'sliding'])
def test_newton_system_jacobian_equals_rigidity_matrix_times_basis(mode):
    from truss_kinematics.rigidity import rigidity_matrix
    from truss_sim.solver import newton_system
    robot = random_lar(8, seed=3)
    x = np.array(robot.x0)
    sys_ = newton_system(x, robot.edges, robot.support, mode)
    d = x[sys_.E[:, 0]] - x[sys_.E[:, 1]]
    u = d / np.linalg.norm(d, axis=1)[:, None]
    J_fast = np.einsum('kd,kdf->kf', u, sys_.D)
    J_ref = rigidity_matrix(x, robot.edges)[sys_.active] @ sys_.P
    np.testing.assert_allclose(J_fast, J_ref, atol=1e-15)
    # and J is the derivative of the lengths: central finite differences along the basis
    h = 1e-6
    for c in range(sys_.P.shape[1]):
        xp = (x.reshape(-1) + h * sys_.P[:, c]).reshape(x.shape)
        xm = (x.reshape(-1) - h * sys_.P[:, c]).reshape(x.shape)
        fd = (edge_lengths(xp, sys_.E) - edge_lengths(xm, sys_.E)) / (2 * h)
        np.testing.assert_allclose(J_fast[:, c], fd, atol=1e-8)


def test_warm_start_guess_is_used_only_when_better():
    robot = load_robot('octahedron_lar')
    x = np.array(robot.x0)
    P = displacement_basis(x, robot.support, 'pinned')
    dx = (P @ np.random.default_rng(0).normal(0.0, 0.003, P.shape[1])).reshape(x.shape)
    L = edge_lengths(x + dx, robot.edges)
    cold = solve_positions(x, robot.edges, L, robot.support, 'pinned')
    warm = solve_positions(x, robot.edges, L, robot.support, 'pinned', x_guess=x + 0.9 * dx)
    bad = solve_positions(x, robot.edges, L, robot.support, 'pinned', x_guess=x - 5.0 * dx)
    assert cold.ok and warm.ok and bad.ok
    assert warm.iterations < cold.iterations and bad.iterations == cold.iterations
    np.testing.assert_allclose(warm.x, x + dx, atol=1e-10)
    np.testing.assert_allclose(bad.x, x + dx, atol=1e-10)


def test_pinned_feet_without_support_edges_explain_the_refusal():
    # K5 stands on feet 0, 1, 2 (joined); drop edge 1-2 from the support triangle: 9 edges remain
    robot = robot_from_dict({'name': 'open_feet', 'dim': 3, 'support': [0, 1, 2],
                             'nodes': [[0.0, -0.577, 0.0], [0.5, 0.289, 0.0], [-0.5, 0.289, 0.0],
                                       [0.0, 0.0, 0.816], [0.1, 0.05, 0.3]],
                             'edges': [[0, 1], [0, 2], [0, 3], [0, 4], [1, 3], [1, 4], [2, 3],
                                       [2, 4],
                                       [3, 4]]})
    sim = Simulator(robot, SimConfig(support_mode='pinned', strain_max=0.0))
    res = sim.step({8: 0.1}, 0.02)
    assert not res.accepted
    assert ('inconsistent lengths' in res.reason and "support_mode 'sliding' lets "
                                                     "feet slide" in res.reason)
    assert Simulator(robot, SimConfig(support_mode='sliding')).step({8: 0.1}, 0.02).accepted


def test_sliding_basis_follows_the_heading_of_the_support():
    sim = Simulator(load_robot('octahedron_lar'), SimConfig(support_mode='sliding'))
    x = np.array(sim.x)
    c, s_ = np.cos(0.7), np.sin(0.7)
    # same support, new heading
    turned = x @ np.array([[c, s_, 0.0], [-s_, c, 0.0], [0.0, 0.0, 1.0]])
    P0 = sim._system(x, sim.support).P
    P1 = sim._system(turned, sim.support).P
    a, b = sim.support[:2]
    w = turned[b] - turned[a]
    w[2] = 0.0
    col = P1[:, -3].reshape(x.shape)[b]                   # the sliding column of foot b
    np.testing.assert_allclose(col, w / np.linalg.norm(w), atol=1e-12)
    assert not np.allclose(P0, P1)
