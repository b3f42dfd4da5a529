"""Flooding agreement (admm_node.flooding): frontiers against networkx's shortest paths, every
agent ends with the mean of all copies bit for bit, the round counts of the library's module graphs,
the method choice, and the rejected inputs."""
import networkx as nx
import numpy as np
import pytest

from admm_node.finite_time import steps_for_neighbours
from admm_node.flooding import Flood, FloodPlan, choose, flood_plan
from admm_node.sender_faults import MessageCheck
from admm_node.rounds import PHASE_CONTROL, PHASE_ESTIMATION
from truss_kinematics.model import load_robot


def _random_graph(N, p, seed):
    rng = np.random.default_rng(seed)
    while True:
        G = nx.gnp_random_graph(N, p, seed=int(rng.integers(1 << 30)))
        if nx.is_connected(G):
            return G


def _neighbours(G):
    return [sorted(G.neighbors(i)) for i in range(G.number_of_nodes())]


def _run(plan, copies):
    """Every agent through the plan's rounds, synchronously; returns each agent's mean."""
    N, nv = copies.shape
    agents = [Flood(plan, i, plan.neighbours[i], nv) for i in range(N)]
    for i, a in enumerate(agents):
        a.begin(copies[i])
    msgs = [copies[i].copy() for i in range(N)]        # round 0: the copies themselves
    for r in range(plan.D):
        for i, a in enumerate(agents):
            a.merge(r, np.array([msgs[j] for j in plan.neighbours[i]]))
        if r < plan.D - 1:
            msgs = [a.message() for a in agents]
            assert {len(m) for m in msgs} == {plan.W[r + 1] * nv}
    return [a.mean() for a in agents]


@pytest.mark.parametrize('seed', range(6))
def test_frontiers_are_the_shortest_path_spheres(seed):
    G = _random_graph(14, 0.25, seed)
    plan = FloodPlan(_neighbours(G))
    lengths = dict(nx.all_pairs_shortest_path_length(G))
    assert plan.D == nx.diameter(G)
    for s in range(14):
        for r in range(plan.D + 1):
            want = sorted(t for t, d in lengths[s].items() if d == r)
            assert list(plan.frontier[s][r]) == want
    assert plan.W[0] == 1


@pytest.mark.parametrize('seed', range(6))
def test_every_agent_ends_with_the_mean_of_all_copies_bit_for_bit(seed):
    G = _random_graph(17, 0.2, 100 + seed)
    plan = FloodPlan(_neighbours(G))
    copies = np.random.default_rng(seed).normal(size=(17, 9))
    means = _run(plan, copies)
    np.testing.assert_allclose(means[0], copies.mean(axis=0), rtol=0, atol=1e-15)
    for m in means:
        np.testing.assert_array_equal(m, means[0])


def test_the_library_module_graphs_flood_in_fewer_rounds_than_the_laplacian_steps():
    """Rounds per agreement: diameter against distinct non-zero Laplacian eigenvalues."""
    want = {'octahedron': (3, 4), 'tetrakis': (6, 12), 'disdyakis': (8, 28)}
    for name, (D, K) in want.items():
        robot = load_robot(name)
        nbrs = [robot.module_neighbours(j) for j in range(robot.n_modules)]
        plan = flood_plan(nbrs)
        assert (plan.rounds, len(steps_for_neighbours(tuple(tuple(n) for n in nbrs)))) == (D, K)
        assert choose('auto', K, plan) == 'flooding'
        copies = np.random.default_rng(1).normal(size=(robot.n_modules, robot.n * robot.dim))
        means = _run(plan, copies)
        for m in means:
            np.testing.assert_array_equal(m, means[0])


def test_choose_keeps_the_laplacian_steps_on_a_tie_and_names_the_method():
    plan = FloodPlan([[1, 2], [0, 2], [0, 1]])       # triangle: D = 1, K = 1
    assert choose('auto', 1, plan) == 'laplacian'
    assert choose('flooding', 1, plan) == 'flooding'
    with pytest.raises(ValueError, match="agreement method must be one of .*got 'gossip'"):
        choose('gossip', 1, plan)


def test_rejected_graphs_and_rounds():
    with pytest.raises(ValueError, match='not connected'):
        FloodPlan([[1], [0], [3], [2]])
    with pytest.raises(ValueError, match='1 is a neighbour of 0 but not 0 of 1'):
        FloodPlan([[1], []])
    with pytest.raises(ValueError, match='neighbour 5'):
        FloodPlan([[5], [0]])
    plan = FloodPlan([[1], [0, 2], [1]])
    with pytest.raises(ValueError, match='the graph says'):
        Flood(plan, 0, [2], 3)
    f = Flood(plan, 1, [0, 2], 3)
    f.begin(np.zeros(3))
    with pytest.raises(ValueError, match=r'shape \(2, 6\), \(2, 3\) expected'):
        f.merge(0, np.zeros((2, 6)))
    with pytest.raises(ValueError, match='round 1 merged, round 0 expected'):
        f.merge(1, np.zeros((2, 3)))
    with pytest.raises(ValueError, match='the mean after 0 of 2 rounds'):
        f.mean()


def test_message_check_takes_the_flooding_lengths_only():
    # a path: frontiers of at most 1, 2, 1 agents; only a copy has one copy's length
    plan = flood_plan([[1], [0, 2], [1, 3], [2]])
    assert plan.W == (1, 2, 2) and plan.lengths(6) == {6, 12}
    wide = flood_plan([[1, 2, 3], [0], [0], [0]]).lengths(4)   # a star: W = 1, 3
    assert wide == {4, 12}
    chk = MessageCheck(4, 4, lengths=wide)
    assert chk.check(0, PHASE_ESTIMATION, 3, np.zeros(12)) == ''
    assert chk.check(0, PHASE_CONTROL, 3, np.zeros(4)) == ''
    assert chk.check(0, PHASE_CONTROL, 3, np.zeros(8)) == \
        '8 values in a control vector (one of 4, 12 expected)'
    with pytest.raises(ValueError, match='lengths must be >= 1'):
        MessageCheck(4, 4, lengths=[0])
