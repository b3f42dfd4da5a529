"""Distributed shape estimation (eqs. 4.21, 4.22) vs centralised solves, on both agent graphs."""
import numpy as np
import pytest

from conftest import ROBOTS
from truss_kinematics.model import load_robot

from admm_node import estimation as est
from admm_node.centralized import solve_distance, solve_quadratic
from admm_node.consensus import AdmmError, AdmmParams, constraint_violation
from admm_node.graphs import module_graph, vertex_graph
from admm_node.harness import Harness, make_agents, run_agents

EST_PARAMS = est.ESTIMATION_PARAMS


@pytest.fixture(scope='module')
def octa_lar():
    return load_robot(ROBOTS / 'octahedron_lar.yaml')


@pytest.fixture(scope='module')
def octa_iso():
    return load_robot(ROBOTS / 'octahedron.yaml')


def _rel_problems(robot, graph, sigma, seed):
    rng = np.random.default_rng(seed)
    meas = est.measure_relative_positions(graph, robot.x0, sigma, rng, robot.support)
    anchors = est.foot_anchors(robot.support, robot.x0, robot.dim)
    return est.relative_position_problems(graph, meas, anchors), anchors


@pytest.mark.parametrize('kind', ['vertex', 'module'])
def test_relative_positions_match_centralised(kind, octa_lar, octa_iso):
    robot = octa_lar if kind == 'vertex' else octa_iso
    graph = vertex_graph(robot) if kind == 'vertex' else module_graph(robot)
    probs, anchors = _rel_problems(robot, graph, 0.05, 11)
    x_star = solve_quadratic(probs)
    res = Harness(probs, graph, EST_PARAMS).run()
    diff = np.max(np.abs(res.X - x_star))
    print(f'{kind}: 200 iterations, max |x_i - x*| = {diff:.2e}')
    assert diff < 1e-5
    # anchors held by the agents at the feet, nowhere else
    holders = [i for i, p in enumerate(probs) if p.A.shape[0]]
    assert set(graph.vertex_of[i] for i in holders) == set(robot.support)
    for i in holders:
        assert constraint_violation(probs[i], res.X[i]) < 1e-6


def test_relative_positions_noise_free_recover_truth(octa_lar):
    graph = vertex_graph(octa_lar)
    probs, _ = _rel_problems(octa_lar, graph, 0.0, 0)
    res = Harness(probs, graph, EST_PARAMS).run()
    assert np.max(np.abs(res.X - octa_lar.x0.reshape(-1))) < 1e-6


def test_relative_position_rows_closed_form():
    pr = est.relative_position_problem(3, 2, 1, [0, 2], np.array([[1.0, 2.0], [3.0, 4.0]]))
    x = np.arange(6.0)
    # D x + f = p_j - p_i - v_ij, stacked
    expect = np.concatenate([x[0:2] - x[2:4] - [1, 2], x[4:6] - x[2:4] - [3, 4]])
    np.testing.assert_allclose(pr.D @ x + pr.f, expect)


def test_distance_jacobian_and_gradient_by_central_differences():
    rng = np.random.default_rng(3)
    x = rng.standard_normal(12)
    pairs = np.array([[0, 1], [0, 2], [3, 0], [2, 1]])
    L = rng.uniform(0.5, 1.5, 4)
    w = rng.uniform(0.5, 2.0, 4)
    Jm = est.distance_jacobian(x, pairs, 3)
    g = est.distance_gradient(x, pairs, L, w, 3)
    h = 1e-6
    for c in range(12):
        e = np.zeros(12)
        e[c] = h
        fd = (est.distance_residuals(x + e, pairs, L, 3)
              - est.distance_residuals(x - e, pairs, L, 3)) / (2 * h)
        assert np.max(np.abs(fd - Jm[:, c])) < 1e-8
        fdg = (est.distance_cost(x + e, pairs, L, w, 3)
               - est.distance_cost(x - e, pairs, L, w, 3)) / (2 * h)
        assert abs(fdg - g[c]) < 1e-7


@pytest.mark.parametrize('kind', ['vertex', 'module'])
def test_distances_match_centralised(kind, octa_lar, octa_iso):
    robot = octa_lar if kind == 'vertex' else octa_iso
    graph = vertex_graph(robot) if kind == 'vertex' else module_graph(robot)
    rng = np.random.default_rng(5)
    meas = est.measure_lengths(graph, robot.x0, 0.02, rng)
    anchors = est.foot_anchors(robot.support, robot.x0, robot.dim)
    probs = est.distance_problems(graph, meas, anchors)
    x_init = robot.x0.reshape(-1) + 0.1 * rng.standard_normal(robot.n * robot.dim)
    h = Harness(probs, graph, est.DISTANCE_PARAMS, lm_iterations=1)
    h.reset(x_init)
    res = h.run(400)
    x_star = solve_distance(probs, res.X.mean(0))
    diff = np.max(np.abs(res.X - x_star))
    print(f'{kind}: 400 iterations, max |x_i - x*| = {diff:.2e}')
    assert diff < 1e-6
    # x* is a stationary point of the centralised cost on the anchor set, near the truth
    assert np.max(np.abs(x_star - robot.x0.reshape(-1))) < 0.1
    for i, p in enumerate(probs):
        assert constraint_violation(p, res.X[i]) < 1e-6


def test_distance_batch_equals_per_agent_lm(octa_lar):
    graph = vertex_graph(octa_lar)
    rng = np.random.default_rng(6)
    meas = est.measure_lengths(graph, octa_lar.x0, 0.02, rng)
    probs = est.distance_problems(graph, meas, est.foot_anchors(octa_lar.support, octa_lar.x0, 3))
    x_init = octa_lar.x0.reshape(-1) + 0.05 * rng.standard_normal(18)
    params = AdmmParams(alpha_p=1.0, alpha_r=5.0)
    h = Harness(probs, graph, params, lm_iterations=3)
    h.reset(x_init)
    X1 = h.run(30).X
    X2 = run_agents(make_agents(probs, graph, params, x0=x_init, lm_iterations=3), graph, 30)
    assert np.max(np.abs(X1 - X2)) < 1e-8


def test_warm_start_needs_fewer_iterations(octa_lar):
    graph = vertex_graph(octa_lar)
    params = AdmmParams(alpha_p=1.0, alpha_r=5.0, iterations=2000, eps_primal=1e-6,
                        eps_dual=1e-6, eps_constraint=1e-6)
    probs, _ = _rel_problems(octa_lar, graph, 0.02, 1)
    h = Harness(probs, graph, params)
    first = h.run()
    assert first.converged
    # next cycle: the robot moved a little, new measurements
    x_next = octa_lar.x0 + 0.01 * np.random.default_rng(2).standard_normal(octa_lar.x0.shape)
    x_next[list(octa_lar.support)] = octa_lar.x0[list(octa_lar.support)]
    meas = est.measure_relative_positions(graph, x_next, 0.02, np.random.default_rng(3))
    probs2 = est.relative_position_problems(
        graph, meas, est.foot_anchors(octa_lar.support, octa_lar.x0, 3))
    h.set_problems(probs2)
    warm = h.run()
    cold_h = Harness(probs2, graph, params)
    cold = cold_h.run()
    print(f'warm {warm.iterations} vs cold {cold.iterations} iterations')
    assert warm.converged and cold.converged
    assert warm.iterations < cold.iterations
    assert np.max(np.abs(warm.X - cold.X)) < 1e-4


def test_rejected_inputs():
    with pytest.raises(AdmmError, match='vertex indices out of range'):
        est.relative_position_problem(3, 2, 0, [5], np.zeros((1, 2)))
    with pytest.raises(AdmmError, match='relative positions contain NaN'):
        est.relative_position_problem(3, 2, 0, [1], np.array([[np.nan, 0.0]]))
    with pytest.raises(AdmmError, match='measured lengths must be finite'):
        est.distance_problem(3, 2, 0, [1], [-1.0])
    with pytest.raises(AdmmError, match='anchor .* outside'):
        est.anchor_rows([est.Anchor(7, 0, 0.0)], 3, 2)
    with pytest.raises(AdmmError, match='3D minimal contact needs 3 support'):
        est.foot_anchors([0, 1], np.zeros((4, 3)), 3)
