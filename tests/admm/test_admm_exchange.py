"""The shared round machine over real ROS topics (admm_node.exchange; in-process nodes, private
context): same iterates as the in-process harness, malformed/late/duplicate messages dropped,
silent neighbours detected, abort flooding across the topics."""
import time

import numpy as np
import pytest

from conftest import ROBOTS, spin_until

pytestmark = pytest.mark.ros

VERTEX_NODE = 'vertex_agent'      # truss_util.topics.VERTEX_NODE: the owner of vertex_<i>/admm


class EstAgent:
    """Round agent: ``k`` estimation rounds of an admm_node.consensus.Agent (no final exchange)."""

    def __init__(self, agent, k):
        from admm_node.rounds import PHASE_ESTIMATION, PhaseSpec
        self.agent = agent
        self.phases = (PhaseSpec(PHASE_ESTIMATION, k),)

    def begin_phase(self, phase):
        return self.agent.x.copy()

    def step(self, phase, X):
        self.agent.step(X)
        return self.agent.x.copy()

    def finish(self, X):
        return self.agent.x.copy(), True, ''


def _setup(ros_context, executor_kind='single', timeout=5.0):
    from rclpy.node import Node
    from truss_kinematics.model import load_robot

    from admm_node import estimation as est
    from admm_node.consensus import Agent
    from admm_node.exchange import AdmmExchange
    from admm_node.graphs import vertex_graph
    from admm_node.rounds import RoundMachine

    r = load_robot(ROBOTS / 'octahedron_lar.yaml')
    g = vertex_graph(r)
    meas = est.measure_relative_positions(g, r.x0, 0.05, np.random.default_rng(4))
    probs = est.relative_position_problems(g, meas, est.foot_anchors(r.support, r.x0, 3))
    nodes, exs, agents, dones = [], [], [], {}
    for a in range(g.N):
        # each agent's node is the owner of its topic: 'vertex_agent' in the namespace vertex_<a>
        node = Node(VERTEX_NODE, namespace=f'/{g.names[a]}', context=ros_context)
        m = RoundMachine(a, g.neighbours[a], nv=g.nv, round_timeout=timeout,
                         name=g.names.__getitem__)
        ex = AdmmExchange(node, g.names[a], a, {j: g.names[j] for j in g.neighbours[a]}, m,
                          lambda d, a=a: dones.__setitem__(a, d), liveliness_lease=0.5,
                          owner_node=VERTEX_NODE)
        nodes.append(node), exs.append(ex)
        agents.append(Agent(probs[a], g.degree(a), est.ESTIMATION_PARAMS))
    if executor_kind == 'events':
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor(context=ros_context)
    else:
        from rclpy.executors import SingleThreadedExecutor
        executor = SingleThreadedExecutor(context=ros_context)
    for n in nodes:
        executor.add_node(n)
    assert spin_until(executor, lambda: all(ex.matched() for ex in exs), 10.0)
    return r, g, probs, nodes, exs, agents, dones, executor


@pytest.mark.parametrize('executor_kind', ['single', 'events'])
def test_rounds_over_topics_equal_in_process_iterations(ros_context, executor_kind):
    from admm_node import estimation as est
    from admm_node.harness import Harness
    r, g, probs, nodes, exs, agents, dones, executor = _setup(ros_context, executor_kind)
    try:
        for a, ex in enumerate(exs):
            ex.start(0, EstAgent(agents[a], 40))
        assert spin_until(executor, lambda: len(dones) == g.N, 30.0), dones
        assert all(d.reason == '' and d.iterations == (40,) for d in dones.values()), dones
        X = np.stack([dones[a].result for a in range(g.N)])
        ref = Harness(probs, g, est.ESTIMATION_PARAMS).run(40).X
        diff = np.max(np.abs(X - ref))
        print(f'ROS rounds vs harness ({executor_kind}): max diff {diff:.2e}')
        assert diff < 1e-12
        # every round needed every neighbour's vector: 40 sent per agent, none malformed
        assert all(ex.stats.sent == 40 and ex.stats.malformed == 0 for ex in exs)
        assert all(ex.stats.received == 40 * g.degree(a) for a, ex in enumerate(exs))
    finally:
        for n in nodes:
            n.destroy_node()
        executor.shutdown(timeout_sec=1.0)


def test_late_duplicate_and_malformed_messages_dropped(ros_context, ros_executor):
    """From the topic's owner: a round ahead of the receiver is buffered, a second copy of a
    round (a replay) and every malformed message (wrong length, NaN, wrong sender id or name)
    are dropped and reported as faults of the owner; a round of a cycle already over that the
    sender had not sent before is dropped as late, no fault."""
    from rclpy.node import Node
    from truss_msgs.msg import AdmmExchange as AdmmMsg

    from admm_node.exchange import AdmmExchange, publisher_qos
    from admm_node.rounds import PHASE_ESTIMATION, RoundMachine
    rx_node = Node('rx', context=ros_context)
    tx_node = Node(VERTEX_NODE, namespace='/vertex_1', context=ros_context)
    steps, dones, faults = [], [], []

    class Rec(EstAgent):
        def __init__(self):
            from admm_node.rounds import PhaseSpec
            self.phases = (PhaseSpec(PHASE_ESTIMATION, 2),)
            self.x = np.zeros(3)

        def begin_phase(self, phase):
            return self.x

        def step(self, phase, X):
            steps.append(X.copy())
            return self.x

        def finish(self, X):
            return None, True, ''
    m = RoundMachine(0, [1], nv=3, round_timeout=5.0)
    ex = AdmmExchange(rx_node, 'vertex_0', 0, {1: 'vertex_1'}, m, dones.append,
                      liveliness_lease=0.5, owner_node=VERTEX_NODE,
                      on_fault=lambda j, why: faults.append((j, why)))
    # a typed publisher with the QoS every AdmmExchange publisher offers
    pub = tx_node.create_publisher(AdmmMsg, '/vertex_1/admm', publisher_qos(0.5))
    ros_executor.add_node(rx_node)
    ros_executor.add_node(tx_node)
    assert spin_until(ros_executor, lambda: ex.subscriptions[0].get_publisher_count() > 0, 10.0)

    def send(it, x, sender_id=1, sender='vertex_1', cycle=0):
        msg = AdmmMsg()
        msg.sender, msg.sender_id, msg.cycle, msg.phase, msg.iteration = (sender, sender_id,
                                                                          cycle, 0, it)
        msg.x = list(map(float, x))
        pub.publish(msg)
    send(0, [1, 2, 3])                  # the neighbour is ahead: buffered until the cycle starts
    assert spin_until(ros_executor, lambda: ex.stats.received == 1, 5.0)
    ex.start(0, Rec())
    assert spin_until(ros_executor, lambda: len(steps) == 1, 5.0)
    send(0, [9, 9, 9])                  # round 0 again: a replay
    send(1, [1, 2])                     # wrong length
    send(1, [np.nan, 0, 0])             # NaN
    send(1, [0, 0, 0], sender_id=7)     # wrong sender id
    send(1, [0, 0, 0], sender='vertex_9')   # wrong sender name
    send(1, [4, 5, 6])
    send(1, [4, 5, 6])                  # round 1 again: a replay
    assert spin_until(ros_executor, lambda: len(dones) == 1, 5.0)
    assert spin_until(ros_executor, lambda: ex.stats.faulty == 6, 5.0), faults
    whys = [w for _, w in faults]
    assert {j for j, _ in faults} == {1}
    assert '2 values in a estimation vector (3 expected)' in whys
    assert 'non-finite values in a estimation vector' in whys
    assert 'sender_id 7 on the topic of agent 1' in whys
    assert any('not an AdmmExchange of vertex_1' in w for w in whys)
    assert sum('replayed round (cycle 0, phase 0, iteration 0;' in w for w in whys) == 1
    assert sum('replayed round (cycle 0, phase 0, iteration 1;' in w for w in whys) == 1
    np.testing.assert_allclose(steps[0], [[1, 2, 3]])
    np.testing.assert_allclose(steps[1], [[4, 5, 6]])
    assert dones[0].reason == '' and dones[0].iterations == (2,)
    assert ex.stats.foreign == 0 and m.buffer.duplicate == 0
    send(2, [7, 7, 7])                  # late: cycle 0 is over (the sender had not sent it)
    assert spin_until(ros_executor, lambda: m.buffer.late == 1, 5.0)
    assert ex.stats.faulty == 6
    rx_node.destroy_node()
    tx_node.destroy_node()


@pytest.mark.parametrize('executor_kind', ['single', 'events'])
def test_only_the_owner_speaks_on_its_topic(ros_context, executor_kind):
    """A participant that is not the topic's owner (another node name, or the right name in
    another namespace) publishes a round with the owner's metadata: dropped and counted, the
    round waits; the owner's own message completes it. A restarted owner (new publisher, new
    GID) is accepted at once: the unknown GID makes the exchange read the graph again."""
    from rclpy.node import Node
    from truss_msgs.msg import AdmmExchange as AdmmMsg

    from admm_node.exchange import AdmmExchange, publisher_qos
    from admm_node.rounds import PHASE_ESTIMATION, PhaseSpec, RoundMachine
    if executor_kind == 'events':
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor(context=ros_context)
    else:
        from rclpy.executors import SingleThreadedExecutor
        executor = SingleThreadedExecutor(context=ros_context)
    rx = Node('rx', context=ros_context)
    owner = Node(VERTEX_NODE, namespace='/vertex_1', context=ros_context)
    strangers = [Node('intruder', context=ros_context),
                 Node(VERTEX_NODE, namespace='/vertex_2', context=ros_context)]
    steps, dones, foreign = [], [], []

    class Rec:
        phases = (PhaseSpec(PHASE_ESTIMATION, 2),)

        def begin_phase(self, phase):
            return np.zeros(3)

        def step(self, phase, X):
            steps.append(X.copy())
            return np.zeros(3)

        def finish(self, X):
            return None, True, ''
    m = RoundMachine(0, [1], nv=3, round_timeout=30.0)
    ex = AdmmExchange(rx, 'vertex_0', 0, {1: 'vertex_1'}, m, dones.append, liveliness_lease=0.5,
                      owner_node=VERTEX_NODE, on_foreign=lambda j, gid: foreign.append((j, gid)))
    pubs = [n.create_publisher(AdmmMsg, '/vertex_1/admm', publisher_qos(0.5))
            for n in [owner] + strangers]
    for n in [rx, owner] + strangers:
        executor.add_node(n)
    assert spin_until(executor, lambda: ex.subscriptions[0].get_publisher_count() == 3, 10.0)

    def msg(it, x):
        out = AdmmMsg()
        out.sender, out.sender_id, out.cycle, out.phase, out.iteration = 'vertex_1', 1, 0, 0, it
        out.x = list(map(float, x))
        return out
    try:
        ex.start(0, Rec())
        for p in pubs[1:]:
            p.publish(msg(0, [9, 9, 9]))
        assert spin_until(executor, lambda: ex.stats.foreign == 2, 5.0), ex.owners.topics
        assert steps == [] and {j for j, _ in foreign} == {1}
        assert len({gid for _, gid in foreign}) == 2
        pubs[0].publish(msg(0, [1, 2, 3]))
        assert spin_until(executor, lambda: len(steps) == 1, 5.0)
        np.testing.assert_allclose(steps[0], [[1, 2, 3]])
        # the owner restarts its publisher: a new GID, accepted
        owner.destroy_publisher(pubs[0])
        pubs[0] = owner.create_publisher(AdmmMsg, '/vertex_1/admm', publisher_qos(0.5))
        assert spin_until(executor, lambda: ex.subscriptions[0].get_publisher_count() == 3, 10.0)
        pubs[0].publish(msg(1, [4, 5, 6]))
        assert spin_until(executor, lambda: len(dones) == 1, 5.0), (ex.stats, ex.owners.topics)
        np.testing.assert_allclose(steps[1], [[4, 5, 6]])
        assert dones[0].reason == '' and ex.stats.foreign == 2 and ex.stats.received == 2
    finally:
        ex.destroy()
        for n in [rx, owner] + strangers:
            n.destroy_node()
        executor.shutdown(timeout_sec=1.0)


def test_silent_neighbour_detected_by_timeout(ros_context, ros_executor):
    from rclpy.node import Node

    from admm_node.exchange import AdmmExchange
    from admm_node.rounds import RoundMachine
    node = Node('lonely', context=ros_context)
    dones = []
    m = RoundMachine(0, [1, 2], nv=3, round_timeout=0.3, name=lambda j: f'vertex_{j}')
    ex = AdmmExchange(node, 'vertex_0', 0, {1: 'vertex_1', 2: 'vertex_2'}, m, dones.append)
    node.create_timer(0.02, ex.check)
    ros_executor.add_node(node)

    class One(EstAgent):
        def __init__(self):
            from admm_node.rounds import PHASE_ESTIMATION, PhaseSpec
            self.phases = (PhaseSpec(PHASE_ESTIMATION, 1),)

        def begin_phase(self, phase):
            return np.zeros(3)
    t0 = time.monotonic()
    ex.start(0, One())
    assert spin_until(ros_executor, lambda: dones, 3.0)
    assert 0.25 < time.monotonic() - t0 < 1.0
    assert dones[0].reason == ('consensus incomplete: no estimation round 0 of cycle 0 from '
                               'vertex_1, vertex_2 within 0.30 s')
    assert dones[0].causes == (1, 2)
    with pytest.raises(ValueError, match='at least one neighbour'):
        AdmmExchange(node, 'vertex_5', 5, {}, m, dones.append)
    with pytest.raises(ValueError, match='differ from the round machine'):
        AdmmExchange(node, 'vertex_5', 5, {3: 'vertex_3'}, m, dones.append)
    node.destroy_node()


def test_abort_of_one_agent_reaches_everyone_over_topics(ros_context):
    """Vertex 0 holds (its own reason): every agent of the octahedron aborts the same cycle and
    names vertex 0, also those two hops away."""
    r, g, probs, nodes, exs, agents, dones, executor = _setup(ros_context, 'events')
    try:
        for a, ex in enumerate(exs):
            ex.start(3, EstAgent(agents[a], 50), hold_reason='stale measurement' if a == 0 else '')
        assert spin_until(executor, lambda: len(dones) == g.N, 10.0), dones
        assert dones[0].reason == 'stale measurement'
        for a in range(1, g.N):
            assert dones[a].result is None and 'cycle 3' in dones[a].reason
            assert 'vertex_0' in dones[a].reason and dones[a].causes == (0,), dones[a]
    finally:
        for n in nodes:
            n.destroy_node()
        executor.shutdown(timeout_sec=1.0)


def test_exit_watchdog_ends_a_process_stuck_while_holding_the_gil():
    """The teardown watchdog fires even when the main thread never releases the GIL (as in the
    Fast DDS participant-destruction deadlock); a threading.Timer could not."""
    import subprocess
    import sys

    from conftest import child_env
    code = ('from truss_util.node_main import exit_watchdog\n'
            'exit_watchdog(0.5)\n'
            'sum(range(10 ** 12))        # one C call: holds the GIL for minutes\n')
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                       env=child_env(), timeout=60)
    assert r.returncode == 1 and 'Timeout' in r.stderr, (r.returncode, r.stderr[-300:])
    assert time.monotonic() - t0 < 20.0
