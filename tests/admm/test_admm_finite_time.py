"""Finite-time exact average consensus (admm_node.finite_time) against the mean itself."""
import numpy as np
import pytest

from admm_node.finite_time import average_step, laplacian_steps, steps_for_neighbours
from admm_node.graphs import module_graph, vertex_graph
from truss_kinematics.model import load_robot


def _run(W, X0):
    steps = laplacian_steps(W)
    nbrs = [np.flatnonzero(W[i]) for i in range(len(W))]
    Y = X0.copy()
    for inv_lam in steps:
        Y = np.array([average_step(Y[i], Y[nbrs[i]], inv_lam) for i in range(len(W))])
    return Y, steps


def _random_connected(rng, N, p):
    while True:
        W = np.triu((rng.random((N, N)) < p).astype(float), 1)
        W = W + W.T
        L = np.diag(W.sum(1)) - W
        if np.linalg.eigvalsh(L)[1] > 1e-6:
            return W


@pytest.mark.parametrize('name', ['octahedron', 'triangle3_2d', 'single_tube_2d', 'k5',
                                  'octahedron_lar', 'random7'])
def test_library_graphs_reach_the_mean_in_k_rounds(name):
    robot = load_robot(name)
    g = module_graph(robot) if robot.is_isoperimetric else vertex_graph(robot)
    W = g.adjacency()
    rng = np.random.default_rng(3)
    X0 = rng.normal(size=(g.N, g.nv))
    Y, steps = _run(W, X0)
    np.testing.assert_allclose(Y, np.broadcast_to(X0.mean(0), Y.shape), atol=1e-12)
    lam = np.linalg.eigvalsh(np.diag(W.sum(1)) - W)
    assert len(steps) == len(np.unique(np.round(lam[1:], 8)))   # one round per distinct eigenvalue


def test_octahedron_modules_need_four_rounds_and_k5_one():
    assert len(laplacian_steps(module_graph(load_robot('octahedron')).adjacency())) == 4
    assert len(laplacian_steps(vertex_graph(load_robot('k5')).adjacency())) == 1


@pytest.mark.parametrize('seed', range(5))
def test_random_graphs_reach_the_mean(seed):
    rng = np.random.default_rng(seed)
    N = int(rng.integers(5, 25))
    W = _random_connected(rng, N, 0.25)
    X0 = rng.normal(scale=10.0, size=(N, 7))
    Y, steps = _run(W, X0)
    # rounding grows with the number of rounds (up to about 1e-9 relative for K ~ 20)
    assert np.abs(Y - X0.mean(0)).max() < 1e-7 * np.abs(X0).max()


def test_fewer_rounds_do_not_reach_the_mean():
    W = module_graph(load_robot('octahedron')).adjacency()
    steps = laplacian_steps(W)
    nbrs = [np.flatnonzero(W[i]) for i in range(len(W))]
    X0 = np.random.default_rng(0).normal(size=(len(W), 3))
    Y = X0.copy()
    for inv_lam in steps[:-1]:
        Y = np.array([average_step(Y[i], Y[nbrs[i]], inv_lam) for i in range(len(W))])
    assert np.abs(Y - X0.mean(0)).max() > 1e-3


def test_steps_for_neighbours_equal_the_adjacency_version():
    robot = load_robot('octahedron')
    W = module_graph(robot).adjacency()
    nb = tuple(tuple(robot.module_neighbours(j)) for j in range(robot.n_modules))
    np.testing.assert_array_equal(steps_for_neighbours(nb), laplacian_steps(W))


def test_rejects_disconnected_and_asymmetric_graphs():
    W = np.zeros((4, 4))
    W[0, 1] = W[1, 0] = W[2, 3] = W[3, 2] = 1.0
    with pytest.raises(ValueError, match='not connected'):
        laplacian_steps(W)
    W[0, 2] = 1.0
    with pytest.raises(ValueError, match='symmetric'):
        laplacian_steps(W)
