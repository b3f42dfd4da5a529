"""Launch-free integration test: truss_sim + the admm_node vertex agents of a
linear-actuator truss (one process each, or packed), started as child processes by
truss_bringup.bringup.Collective (the demo's bring-up) in the test's private ROS domain."""
import re
import time

import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

rclpy = pytest.importorskip('rclpy')

from conftest import child_env  # noqa: E402


def test_vertex_specs_name_every_vertex():
    from truss_bringup.bringup import BringupError, agent_specs, vertex_specs
    specs = vertex_specs('octahedron_lar', {'rate': 10.0})
    assert [s.node_name for s in specs] == [f'/vertex_{i}/vertex_agent' for i in range(6)]
    assert '__ns:=/vertex_2' in specs[2].argv and '--params-file' in specs[2].argv
    assert specs[2].argv[0].endswith('install/admm_node/lib/admm_node/admm_node')
    assert 'vertex:=2' in specs[2].argv and 'rate:=10.0' in specs[2].argv
    assert [s.node_name for s in agent_specs('k5')] == [f'/vertex_{i}/vertex_agent'
                                                        for i in range(5)]
    assert agent_specs('octahedron')[0].node_name == '/module_0/roller_node'
    with pytest.raises(BringupError, match=r'vertex 6 does not exist \(vertices are 0..5\)'):
        vertex_specs('octahedron_lar', vertices=[6])
    with pytest.raises(BringupError, match=r'has tubes'):
        vertex_specs('octahedron')


@pytest.mark.parametrize('processes', [None, 2], ids=['one_process_per_agent', 'two_containers'])
def test_lar_collective_runs_cycles_in_agreement_and_follows_teleop(tmp_path, processes):
    """octahedron_lar: every vertex agent reports running cycles; a teleop Twist on
    /vertex_3/cmd_vel (0.05 m/s in +x) moves vertex 3 in +x with the rest of the truss following,
    every running cycle agreed (end-of-cycle disagreement below 1e-9), the feet stay put, no
    feasibility limit is violated, and only vertex 3's agent received the command. Once with one
    process per vertex agent, once with the six packed into two ``agent_container`` processes
    (their co-located rounds by the in-process bus, admm_node.local_bus)."""
    import os
    from geometry_msgs.msg import Twist
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from truss_bringup.bringup import Collective
    from truss_kinematics.constraints import violations
    from truss_kinematics.model import load_robot
    from truss_msgs.msg import ModuleStatus, MotorCommand, TrussState
    from truss_util import qos, topics

    robot = load_robot('octahedron_lar')
    status, states, cmds = [], [], []
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=int(os.environ['ROS_DOMAIN_ID']))
    node = Node('lar_test_observer', context=ctx)
    for i in range(robot.n):
        node.create_subscription(ModuleStatus, topics.vertex_topic(i, 'status'),
                                 lambda m, i=i: status.append((i, m)), qos.QOS_STATUS)
    node.create_subscription(TrussState, topics.TRUSS_STATE, lambda m: states.append(
        (m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec,
         np.array(m.positions).reshape(-1, 3))), qos.QOS_STATE)
    # a deep queue: the observer's one executor also takes states and statuses, and a command
    # dropped from a full KEEP_LAST queue would hide the first send of an apply_at
    deep = QoSProfile(depth=1000, reliability=qos.QOS_COMMAND.reliability,
                      durability=qos.QOS_COMMAND.durability)
    for i in range(robot.n):
        node.create_subscription(MotorCommand, topics.vertex_topic(i, 'actuator_cmd'),
                                 lambda m, i=i: cmds.append((i, m)), deep)
    pub = node.create_publisher(Twist, topics.vertex_topic(3, 'cmd_vel'), qos.QOS_COMMAND)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    col = Collective('octahedron_lar', run_dir=tmp_path / 'run', env=child_env(),
                     sim_params={'real_time_factor': 0.5}, processes=processes)

    def spin(seconds, until=None, every=None):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if until is not None and until():
                return True
            if every is not None:
                every()
            executor.spin_once(timeout_sec=0.02)
        return until() if until is not None else True

    def running(k=3):
        last = {}
        for i, m in status:
            last.setdefault(i, []).append(m.state)
        return len(last) == robot.n and all(len(v) >= k and not any(v[-k:])
                                            for v in last.values())
    try:
        col.start()
        col.wait_until_up(90.0)
        # every agent running, and the simulator's states reaching this observer (its discovery
        # of the simulator is separate from its discovery of the agents)
        assert spin(120.0, lambda: running() and len(states) > 0), (
            col.poll(), len(states), [(i, m.reason) for i, m in status[-6:]])
        n0 = len(states)
        x0 = states[-1][1].copy()
        t_up = states[-1][0]          # every agent running: this observer is matched with all
        msg = Twist()
        msg.linear.x = 0.05
        moved = spin(180.0, lambda: states[-1][1][3, 0] - x0[3, 0] > 0.08,
                     every=lambda: pub.publish(msg))
        assert moved, (col.poll(), [(i, m.reason) for i, m in status[-6:]])
        pub.publish(Twist())
        spin(1.0)
        x1 = states[-1][1]
        d = x1 - x0
        print(f'vertex 3 moved {d[3]} m; vertices 4, 5: {d[4]}, {d[5]}')
        assert d[3, 0] > 0.08 and np.all(np.abs(d[3, 1:]) < 0.5 * d[3, 0])
        assert np.abs(d[[4, 5]]).max() > 0.01                         # the truss follows
        feet = list(robot.support)
        assert max(np.abs(s[1][feet] - x0[feet]).max() for s in states[n0:]) < 5e-3
        run = [m for _, m in status if m.state == ModuleStatus.STATE_RUNNING and m.cycle > 0]
        assert run and max(m.disagreement for m in run) < 1e-9
        assert all(0.0 < m.scale <= 1.0 for m in run)
        assert [v for s in states[n0:] for v in violations(robot, s[1], tol=1e-9)] == []
        # sync_commands: the commands of a cycle carry one apply_at, the same on every agent
        # (flooded with the verdict), later than they were first sent (command_period repeats
        # carry it on)
        moving = [(i, m) for i, m in cmds if not m.hold]          # running cycles' commands
        at = [(i, m.apply_at.sec + 1e-9 * m.apply_at.nanosec,
               m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec) for i, m in moving]
        timed = [(i, a, st) for i, a, st in at if a > 0.0]
        assert len(timed) >= 0.8 * len(at), (len(timed), len(at))
        # the first send of an apply_at is seen only once this observer is matched with its
        # sender (before, a reliable volatile writer does not deliver to it, and the first seen
        # is a repeat): judged from t_up on
        first = {}
        for i, a, st in timed:
            first[(i, a)] = min(st, first.get((i, a), st))
        judged = {k: st for k, st in first.items() if k[1] > t_up + 0.5}
        assert len(judged) >= 10, (len(judged), t_up)
        late = {k: st for k, st in judged.items() if not k[1] > st}
        assert not late, (late, len(first))
        senders = {}                  # judged from t_up on too: before, not yet matched with all
        for i, a, _ in timed:
            if a > t_up + 0.5:
                senders.setdefault(round(a, 6), set()).add(i)
        assert len(senders) >= 10, (len(senders), t_up)
        owners = {robot.edge_owner(k) for k in range(robot.m)}
        shared = [a for a, who in senders.items() if who == owners]
        assert len(shared) >= 0.8 * len(senders), senders     # every owner, the same apply_at
        text = '\n'.join(f.read_text() for f in col.run_dir.glob('*.log'))
        got = re.findall(r'\[vertex_(\d+)\.vertex_agent\]: [^\n]*teleop command received', text)
        assert sorted(set(int(g) for g in got)) == [3], got
        if processes:                         # co-located neighbours' rounds came by the bus
            local = re.findall(r'neighbours present \((\d+|none) in this process\)', text)
            assert len(local) == robot.n and any(v != 'none' for v in local), local
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        col.shutdown()
    for name, p in col.procs.items():
        assert p.poll() is not None, f'{name} survived'
