"""Synchronous ADMM rounds over real ROS topics (in-process nodes, private context)."""
import numpy as np
import pytest

from conftest import ROBOTS, spin_until

pytestmark = pytest.mark.ros


def _setup(ros_context, n_iter=40):
    from rclpy.node import Node
    from truss_kinematics.model import load_robot

    from admm_node import estimation as est
    from admm_node.consensus import Agent
    from admm_node.exchange import PHASE_ESTIMATION, AdmmExchange, PhaseRunner
    from admm_node.graphs import vertex_graph

    r = load_robot(ROBOTS / 'octahedron_lar.yaml')
    g = vertex_graph(r)
    meas = est.measure_relative_positions(g, r.x0, 0.05, np.random.default_rng(4))
    probs = est.relative_position_problems(g, meas, est.foot_anchors(r.support, r.x0, 3))
    nodes, exs, runners, agents, done, fails = [], [], [], [], {}, {}
    for a in range(g.N):
        node = Node(f'exch_test_{a}', context=ros_context)
        ex = AdmmExchange(node, g.names[a], a, {j: g.names[j] for j in g.neighbours[a]}, g.nv,
                          timeout=0.5)
        ag = Agent(probs[a], g.degree(a), est.ESTIMATION_PARAMS)
        runner = PhaseRunner(ex, PHASE_ESTIMATION, n_iter,
                             on_done=lambda x, a=a: done.__setitem__(a, x.copy()),
                             on_fail=lambda why, s, a=a: fails.__setitem__(a, (why, s)))
        nodes.append(node), exs.append(ex), runners.append(runner), agents.append(ag)
    return r, g, probs, nodes, exs, runners, agents, done, fails


def _wait_matched(executor, exs):
    return spin_until(executor, lambda: all(
        s.get_publisher_count() > 0 for ex in exs for s in ex.subscriptions), 10.0)


def test_rounds_over_topics_equal_in_process_iterations(ros_context, ros_executor):
    from admm_node import estimation as est
    from admm_node.harness import Harness
    r, g, probs, nodes, exs, runners, agents, done, fails = _setup(ros_context, 40)
    for n in nodes:
        ros_executor.add_node(n)
    assert _wait_matched(ros_executor, exs)
    for a, run in enumerate(runners):
        run.start(0, agents[a])
    assert spin_until(ros_executor, lambda: len(done) == g.N or fails, 30.0)
    assert not fails
    X = np.stack([done[a] for a in range(g.N)])
    ref = Harness(probs, g, est.ESTIMATION_PARAMS).run(40).X
    diff = np.max(np.abs(X - ref))
    print(f'ROS rounds vs harness: max diff {diff:.2e}')
    assert diff < 1e-12
    assert all(ex.stats.rounds == 40 for ex in exs)
    for n in nodes:
        n.destroy_node()


def test_late_duplicate_and_malformed_messages_dropped(ros_context, ros_executor):
    from rclpy.node import Node
    from truss_msgs.msg import AdmmExchange as AdmmMsg

    from admm_node.exchange import AdmmExchange, RoundKey, publisher_qos
    rx_node = Node('rx', context=ros_context)
    tx_node = Node('tx', context=ros_context)
    ex = AdmmExchange(rx_node, 'vertex_0', 0, {1: 'vertex_1'}, 3, liveliness_lease=0.5)
    # a typed publisher with the QoS every AdmmExchange publisher offers
    pub = tx_node.create_publisher(AdmmMsg, '/vertex_1/admm', publisher_qos(0.5))
    ros_executor.add_node(rx_node)
    ros_executor.add_node(tx_node)
    assert spin_until(ros_executor, lambda: ex.subscriptions[0].get_publisher_count() > 0, 10.0)

    def send(it, x, sender_id=1):
        m = AdmmMsg()
        m.sender, m.sender_id, m.cycle, m.phase, m.iteration = 'vertex_1', sender_id, 0, 0, it
        m.x = list(map(float, x))
        pub.publish(m)
    ex.expect(RoundKey(0, 0, 0))
    send(0, [1, 2, 3])
    send(0, [9, 9, 9])                  # duplicate of round 0
    send(1, [4, 5, 6])                  # one round ahead: kept
    send(1, [1, 2])                     # wrong length
    send(1, [np.nan, 0, 0])             # NaN
    send(1, [0, 0, 0], sender_id=7)     # wrong sender
    assert spin_until(ros_executor, lambda: ex.stats.malformed == 3 and ex.stats.duplicate == 1
                      and ex.ready(), 5.0)
    np.testing.assert_allclose(ex.take(), [[1, 2, 3]])
    send(0, [7, 7, 7])                  # late: round 0 is closed
    assert spin_until(ros_executor, lambda: ex.stats.late == 1, 5.0)
    ex.expect(RoundKey(0, 0, 1))
    assert ex.ready()
    np.testing.assert_allclose(ex.take(), [[4, 5, 6]])
    rx_node.destroy_node()
    tx_node.destroy_node()


def test_silent_neighbour_detected_by_timeout(ros_context, ros_executor):
    import time
    from rclpy.node import Node

    from admm_node.exchange import AdmmExchange, RoundKey
    node = Node('lonely', context=ros_context)
    ex = AdmmExchange(node, 'vertex_0', 0, {1: 'vertex_1', 2: 'vertex_2'}, 3, timeout=0.3)
    ros_executor.add_node(node)
    ex.expect(RoundKey(0, 0, 0))
    assert ex.silent() == []
    t0 = time.monotonic()
    assert spin_until(ros_executor, lambda: ex.silent() == [1, 2], 3.0)
    assert 0.25 < time.monotonic() - t0 < 1.0
    with pytest.raises(ValueError, match='at least one neighbour'):
        AdmmExchange(node, 'vertex_5', 5, {}, 3)
    node.destroy_node()
