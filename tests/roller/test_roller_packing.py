"""Packed and unpacked collectives give the same trajectory.

The octahedron's twelve ``roller_node`` agents run once as twelve processes and once packed into
three ``agent_container`` processes (:mod:`truss_bringup.container`; co-located agents hand their
rounds over in-process, :mod:`admm_node.local_bus`), each time against the real
simulator node (``truss_sim``, in this process) stepped in *lockstep* by the test: the sim clock
is held at every cycle start until all twelve modules have finished that cycle and the simulator
has their motor commands. With the wall-time safety nets (neighbour, round and measurement
timeouts) set far beyond any scheduling delay, each module's cycle is then a function of its
inputs alone -- the measurement of the cycle start, the teleop command, the neighbours' round
messages -- and the two runs must agree bit for bit: vertex positions, motor commands and every
module's status.

Why lockstep: the collective's normal clock is a wall timer in the simulator, so the sim time at
which a motor command lands, and the measurement a cycle uses, depend on how fast the machine
runs the rounds; two runs of the same seed -- packed or not -- then differ by about the speed
times the timing jitter (millimetres).
"""
from __future__ import annotations

import re
import time

import numpy as np
import pytest

from conftest import child_env, spin_until
from roller_testkit import hold_gait

rclpy = pytest.importorskip('rclpy')

CYCLES = 25
PERIOD = 0.1
STEP_RATE = 20.0
SETTLE = 0.2            # wall seconds for a measurement or a teleop command to arrive
READY_SETTLE = 5.0      # wall seconds for every module to match its neighbours' endpoints
MODULE_PARAMS = {'use_sim_time': True, 'neighbour_timeout': 30.0, 'round_timeout': 30.0,
                 'measurement_timeout_wall': 60.0, 'cycle_rate': 1.0 / PERIOD}


def _commanded(sim, m):
    """The velocity motor ``m`` was sent in the cycle at the current sim time: the latest one
    waiting for its ``apply_at`` (sync_commands), or one applied at this time; None: not yet."""
    waiting = sim._pending.get(m)
    if waiting and waiting[-1][0] > sim.sim.time + 1e-6:     # not the last cycle's (due now)
        return waiting[-1][1]
    vel, received = sim._commands.get(m, (0.0, -1.0))
    return vel if received >= sim.sim.time - 1e-9 else None


def _lockstep_run(tmp_path, processes):
    from geometry_msgs.msg import Twist
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock as ClockMsg
    from truss_msgs.msg import AdmmExchange, ModuleStatus

    from truss_bringup.bringup import Collective
    from truss_kinematics.model import load_robot
    from truss_sim.conversions import clock_msg
    from truss_sim.sim_node import TrussSimNode
    from truss_util import qos, topics

    robot = load_robot('octahedron')
    env = child_env()
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=int(env['ROS_DOMAIN_ID']))
    executor = SingleThreadedExecutor(context=ctx)
    sim = TrussSimNode(context=ctx, parameter_overrides=[
        Parameter('robot', value='octahedron'), Parameter('publish_clock', value=False),
        Parameter('step_rate', value=STEP_RATE), Parameter('real_time_factor', value=0.001),
        Parameter('measurement_every', value=int(STEP_RATE * PERIOD)),
        Parameter('support_mode', value='sliding'), Parameter('seed', value=7),
        Parameter('relative_position_noise', value=0.01), Parameter('encoder_noise', value=0.001),
        Parameter('command_timeout', value=10.0)])
    harness = rclpy.create_node('lockstep', context=ctx)
    clock_pub = harness.create_publisher(ClockMsg, topics.CLOCK, qos.QOS_CLOCK)
    twist_pub = harness.create_publisher(Twist, topics.module_topic(3, 'cmd_vel'),
                                         qos.QOS_COMMAND)
    statuses: dict[int, dict[str, ModuleStatus]] = {}

    def on_status(msg):
        statuses.setdefault(int(msg.cycle), {})[msg.agent] = msg

    for i in range(robot.n_modules):
        harness.create_subscription(ModuleStatus, topics.module_topic(i, 'status'), on_status,
                                    qos.QOS_STATUS)
    # a reader outside the collective (as a recorder) gets module 0's rounds, packed or not
    rounds_seen: set[int] = set()
    harness.create_subscription(AdmmExchange, topics.module_topic(0, 'admm'),
                                lambda m: rounds_seen.add(int(m.cycle)), qos.QOS_ADMM)
    sim._timer.cancel()                 # the test steps the simulator (step_once), not its timer
    executor.add_node(sim)
    executor.add_node(harness)
    twist = Twist()
    twist.linear.x = 0.02
    col = Collective('octahedron', run_dir=tmp_path / f'p{processes}', sim=False,
                     module_params=MODULE_PARAMS, env=env, processes=processes)
    xs, cmds, stat = [], [], []
    active = list(robot.active_modules)
    try:
        col.start()
        col.wait_until_up(90.0)
        admm = [topics.module_topic(i, 'admm') for i in range(robot.n_modules)]
        # a container's agents take their co-located neighbours' rounds from its in-process bus
        # (admm_node.local_bus): only the neighbours in other processes subscribe by DDS
        process_of = {n: k for k, s in enumerate(col.specs)
                      for n in [s.node_name, *s.more_nodes]}
        where = [process_of[f'/{topics.module_name(i)}/{topics.ROLLER_NODE}']
                 for i in range(robot.n_modules)]
        deg = [sum(where[j] != where[i] for j in robot.module_neighbours(i))
               for i in range(robot.n_modules)]
        local = {topics.module_name(i): len(robot.module_neighbours(i)) - deg[i]
                 for i in range(robot.n_modules)}
        assert spin_until(executor, lambda: all(
            harness.count_subscribers(t) >= d for t, d in zip(admm, deg)), 60.0)
        # every module must be ready (its own endpoints matched) at the first tick: the clock
        # is held there, so a module that is not would never start
        spin_until(executor, lambda: False, READY_SETTLE)
        sim._publish(force=True)                         # measurements at t = 0
        clock_pub.publish(clock_msg(0.0))
        spin_until(executor, lambda: False, SETTLE)
        steps = int(round(STEP_RATE * PERIOD))
        for k in range(1, CYCLES + 1):
            for _ in range(steps):
                sim.step_once()                          # the last one publishes measurements
            twist_pub.publish(twist)
            spin_until(executor, lambda: False, SETTLE)  # measurement, teleop delivered
            t_k = k * PERIOD
            done = lambda: (len(statuses.get(k, {})) == robot.n_modules and all(  # noqa: E731
                _commanded(sim, m) is not None for m in active))
            deadline = time.monotonic() + 60.0
            while not done() and time.monotonic() < deadline:
                clock_pub.publish(clock_msg(t_k))        # best effort: repeated until answered
                spin_until(executor, done, 0.05)
            late = sorted(statuses.get(0, {}))          # a module not ready reports cycle 0
            assert not late, f'not ready at the first tick (discovery still running): {late}'
            assert done(), (f'cycle {k}: statuses from {sorted(statuses.get(k, {}))}, '
                            f'commands {sim._commands}')
            xs.append(np.array(sim.sim.x))
            cmds.append([_commanded(sim, m) for m in active])
            stat.append([(s.state, s.reason, s.scale, s.disagreement)
                         for _, s in sorted(statuses[k].items())])
    finally:
        col.shutdown()
        executor.shutdown(timeout_sec=1.0)
        harness.destroy_node()
        sim.destroy_node()
        rclpy.try_shutdown(context=ctx)
    # what each module says it takes from its process's bus (its start-up line)
    said = {}
    for log in (tmp_path / f'p{processes}').glob('*.log'):
        for m in re.finditer(r'(module_\d+): all \d+ neighbours present \((\d+|none) in this '
                             r'process\)', log.read_text()):
            said[m.group(1)] = 0 if m.group(2) == 'none' else int(m.group(2))
    assert said == local
    assert set(range(1, CYCLES + 1)) <= rounds_seen, sorted(rounds_seen)
    return np.array(xs), np.array(cmds), stat


def test_packed_and_unpacked_collectives_move_identically(tmp_path):
    x1, u1, s1 = _lockstep_run(tmp_path, None)       # one process per module
    x3, u3, s3 = _lockstep_run(tmp_path, 3)          # three containers of four modules, their
    #                                                  co-located rounds by the in-process bus
    moving = [any(st == 0 for st, *_ in row) for row in s1]
    assert sum(moving) >= CYCLES // 2, s1[-1]        # the teleop command moved the robot
    assert np.ptp(x1[:, 3, 0]) > 1e-3                # vertex 3 went somewhere
    assert s1 == s3
    assert np.array_equal(u1, u3)
    assert np.array_equal(x1, x3)


def test_pack_specs_groups_consecutive_agents_and_keeps_each_command_line():
    pytest.importorskip('ament_index_python')
    from truss_bringup.bringup import module_specs
    from truss_bringup.container import pack_specs, split_node_args
    specs = module_specs('octahedron')
    packed = pack_specs(specs, 5)
    assert len(packed) == 5
    names = [n for p in packed for n in [p.node_name, *p.more_nodes]]
    assert names == [s.node_name for s in specs]
    for p in packed:
        own, nodes = split_node_args(p.argv[1:])
        assert own == ['--executor', 'events', '--cpu-policy', 'batch']
        for kind, args in nodes:
            spec = next(s for s in specs if args == s.argv[1:])
            assert kind == 'roller_node' and spec.node_name in [p.node_name, *p.more_nodes]
    assert [len(p.more_nodes) + 1 for p in packed] == [2, 3, 2, 3, 2]
    assert len(pack_specs(specs, 40)) == len(specs)
    with pytest.raises(ValueError, match='processes: expected at least 1'):
        pack_specs(specs, 0)


def test_split_node_args_rejects_bad_command_lines():
    from truss_bringup.container import split_node_args
    with pytest.raises(ValueError, match='no node given'):
        split_node_args(['--executor', 'single'])
    with pytest.raises(ValueError, match="unknown node kind"):
        split_node_args(['--node', 'truss_sim', '--ros-args'])
    with pytest.raises(ValueError, match='missing node kind'):
        split_node_args(['--node'])
    own, nodes = split_node_args(['--executor', 'single', '--node', 'roller_node', '--ros-args',
                                  '-p', 'module_id:=1', '--node', 'admm_node'])
    assert own == ['--executor', 'single']
    assert nodes == [('roller_node', ['--ros-args', '-p', 'module_id:=1']), ('admm_node', [])]


def test_bringup_cli_rejects_a_bad_process_count(tmp_path, capsys):
    pytest.importorskip('ament_index_python')
    from truss_bringup.bringup import main
    assert main(['--processes', '0', '--run-dir', str(tmp_path)]) == 2
    assert 'processes: expected at least 1, got 0' in capsys.readouterr().err


def test_container_rejects_a_bad_node_with_one_line():
    import subprocess
    pytest.importorskip('ament_index_python')
    from truss_bringup.bringup import executable_path
    exe = str(executable_path('truss_bringup', 'agent_container'))
    proc = subprocess.run([exe, '--node', 'roller_node', '--ros-args', '-r', '__ns:=/module_0',
                           '-p', 'robot_file:=octahedron', '-p', 'module_id:=0',
                           '--node', 'roller_node', '--ros-args', '-r', '__ns:=/module_1',
                           '-p', 'robot_file:=octahedron', '-p', 'module_id:=99'],
                          env=child_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    err = [ln for ln in proc.stderr.splitlines() if ln.startswith('agent_container:')]
    assert len(err) == 1 and err[0].startswith('agent_container: node 2 (roller_node')
    assert 'module_id: 99 out of range' in err[0]
    proc = subprocess.run([exe, '--executor', 'single'], env=child_env(), capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2 and 'no node given' in proc.stderr


def test_share_clock_gives_a_container_one_clock_subscription(ros_context):
    """``share_clock``: of three sim-time nodes only the first keeps its ``/clock`` subscription,
    and every node's clock follows the published time; a wall-time node is left alone."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock as ClockMsg

    import rclpy
    from truss_bringup.container import share_clock
    from truss_util import qos, topics

    sim = [Parameter('use_sim_time', value=True)]
    nodes = [rclpy.create_node(f'packed_{i}', context=ros_context, parameter_overrides=sim)
             for i in range(3)]
    wall = rclpy.create_node('wall_time', context=ros_context)
    pub_node = rclpy.create_node('clock_source', context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    for n in (*nodes, wall, pub_node):
        ex.add_node(n)
    try:
        assert share_clock([*nodes, wall]) == 2
        pub = pub_node.create_publisher(ClockMsg, topics.CLOCK, qos.QOS_CLOCK)
        assert spin_until(ex, lambda: pub_node.count_subscribers(topics.CLOCK) == 1, 10.0)
        msg = ClockMsg()
        msg.clock.sec = 42

        def all_at_42():
            pub.publish(msg)
            return all(n.get_clock().now().nanoseconds == 42 * 10**9 for n in nodes)

        assert spin_until(ex, all_at_42, 10.0, step=0.05)
        assert pub_node.count_subscribers(topics.CLOCK) == 1
        assert wall.get_clock().now().nanoseconds > 10**18          # still on wall time
    finally:
        for n in (*nodes, wall, pub_node):
            n.destroy_node()


def test_the_clock_thread_keeps_a_busy_containers_clocks_current(ros_context):
    """``ClockThread``: with the container's executor never spun (a control cycle holding it),
    every sim-time node's clock still follows each published time, through the thread's one
    ``/clock`` subscription; the nodes' own subscriptions are gone, a wall-time node is left
    alone, and ``close`` ends the thread."""
    import time

    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock as ClockMsg

    import rclpy
    from truss_bringup.container import ClockThread
    from truss_util import qos, topics

    sim = [Parameter('use_sim_time', value=True)]
    nodes = [rclpy.create_node(f'busy_{i}', context=ros_context, parameter_overrides=sim)
             for i in range(3)]
    wall = rclpy.create_node('busy_wall_time', context=ros_context)
    pub_node = rclpy.create_node('busy_clock_source', context=ros_context)
    clock = ClockThread(context=ros_context, name='busy_container_io')
    try:
        assert clock.start([*nodes, wall]) == 3 and clock.thread.is_alive()
        pub = pub_node.create_publisher(ClockMsg, topics.CLOCK, qos.QOS_CLOCK)
        deadline = time.monotonic() + 10.0
        while pub_node.count_subscribers(topics.CLOCK) != 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert pub_node.count_subscribers(topics.CLOCK) == 1
        for sec in (7, 8, 9):
            msg = ClockMsg()
            msg.clock.sec = sec
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline and not all(
                    n.get_clock().now().nanoseconds == sec * 10**9 for n in nodes):
                pub.publish(msg)
                time.sleep(0.02)
            assert [n.get_clock().now().nanoseconds for n in nodes] == [sec * 10**9] * 3
        assert wall.get_clock().now().nanoseconds > 10**18          # still on wall time
    finally:
        clock.close()
        assert not clock.thread.is_alive()
        for n in (*nodes, wall, pub_node):
            n.destroy_node()


def _octahedron_module(context, i: int, cycle_rate: float = 10.0, **kwargs):
    """A RollerNode of the octahedron's module ``i`` in ``/module_<i>`` (``kwargs``: its
    container options, ``io_node``, ``external_tick``)."""
    from rclpy.parameter import Parameter

    from roller_node.roller_node import RollerNode

    from conftest import ROBOTS
    return RollerNode(namespace=f'module_{i}', context=context, parameter_overrides=[
        Parameter('robot_file', value=str(ROBOTS / 'octahedron.yaml')),
        Parameter('module_id', value=i), Parameter('cycle_rate', value=cycle_rate)], **kwargs)


def test_a_packed_modules_measurements_arrive_in_the_io_thread(ros_context):
    """A roller node built with ``io_node=`` a started ``ClockThread``'s node takes its
    measurements while its own executor never spins (a container busy in a control cycle): the
    subscription of ``/module_1/measurement`` is the I/O node's, and the message published there
    becomes the node's measurement."""
    import time

    from geometry_msgs.msg import Vector3
    from truss_msgs.msg import ModuleMeasurement

    import rclpy
    from truss_bringup.container import ClockThread
    from truss_util import qos

    io = ClockThread(context=ros_context, name='packed_io')
    node = _octahedron_module(ros_context, 1, io_node=io.node)
    pub_node = rclpy.create_node('packed_sensor', context=ros_context)
    try:
        io.start([node])
        topic = '/module_1/measurement'
        subs = {i.node_name for i in pub_node.get_subscriptions_info_by_topic(topic)}
        pub = pub_node.create_publisher(ModuleMeasurement, topic, qos.QOS_SENSOR)
        msg = ModuleMeasurement(module_id=1, vertex=1, encoder_position=1.13,
                                neighbour_vertices=[0, 2],
                                relative_positions=[Vector3(x=-0.5, y=-1.0, z=0.0),
                                                    Vector3(x=-1.1, y=0.0, z=0.0)])
        deadline = time.monotonic() + 10.0
        while node.meas is None and time.monotonic() < deadline:
            subs = {i.node_name for i in pub_node.get_subscriptions_info_by_topic(topic)}
            pub.publish(msg)
            time.sleep(0.05)
        assert subs == {'packed_io'}
        assert node.meas is not None and node.meas.neighbour_vertices == (0, 2)
    finally:
        io.close()
        for n in (node, pub_node):
            n.destroy_node()


def test_a_packed_modules_commands_arrive_in_the_io_thread_and_wait_in_its_inbox(ros_context):
    """A roller node built with ``io_node=`` takes its command topics in the I/O thread too:
    the subscriptions of ``/planner/gait`` and ``/module_1/cmd_vel`` are the I/O node's, and
    while the node's own executor never spins, a gait schedule from the node ``truss_planner``
    (owner-filtered) and a teleop twist wait in ``node.inbox``. Only the node's own thread
    applies them (``inbox.drain()``, at its next cycle or watchdog tick), in arrival order; a
    gait from another node is dropped in the I/O thread and counted."""
    import time

    import numpy as np
    from geometry_msgs.msg import Twist
    from truss_msgs.msg import GaitSchedule

    import rclpy
    from truss_bringup.container import ClockThread
    from truss_util import qos

    io = ClockThread(context=ros_context, name='packed_cmd_io')
    node = _octahedron_module(ros_context, 1, io_node=io.node)
    planner = rclpy.create_node('truss_planner', context=ros_context)
    stranger = rclpy.create_node('intruder', context=ros_context)
    robot = node.robot
    x = np.asarray(robot.x0, dtype=float)

    def gait(seq):
        return hold_gait(robot, x, 1.0, seq, 'packed_gait')
    try:
        io.start([node])
        gait_topic, teleop_topic = '/planner/gait', '/module_1/cmd_vel'
        subs = {t: {i.node_name for i in planner.get_subscriptions_info_by_topic(t)}
                for t in (gait_topic, teleop_topic)}
        assert subs == {gait_topic: {'packed_cmd_io'}, teleop_topic: {'packed_cmd_io'}}
        gait_pub = planner.create_publisher(GaitSchedule, gait_topic, qos.QOS_EVENTS)
        foreign_pub = stranger.create_publisher(GaitSchedule, gait_topic, qos.QOS_EVENTS)
        teleop_pub = planner.create_publisher(Twist, teleop_topic, qos.QOS_COMMAND)
        deadline = time.monotonic() + 10.0
        while not (gait_pub.get_subscription_count() and teleop_pub.get_subscription_count()
                   and foreign_pub.get_subscription_count()) and time.monotonic() < deadline:
            time.sleep(0.05)
        foreign_pub.publish(gait(99))
        gait_pub.publish(gait(3))
        teleop_pub.publish(Twist())
        def queued():
            return sorted(type(m).__name__ for _, m in list(node.inbox._queue))
        while queued() != ['GaitSchedule', 'Twist', 'str'] and time.monotonic() < deadline:
            time.sleep(0.05)
        # the planner's gait, the twist, and the warning of the stranger's dropped gait
        assert queued() == ['GaitSchedule', 'Twist', 'str']
        assert node._command_topics.dropped == 1 and node._dropped() == 1
        assert node.cmds.gait is None and node.cmds.teleop is None     # none applied yet
        assert node.inbox.drain() == 3 and len(node.inbox) == 0
        assert node.cmds.gait is not None and node.cmds.gait.sequence == 3
        assert node.cmds.teleop is not None
        assert node.inbox.drain() == 0
    finally:
        io.close()
        for n in (node, planner, stranger):
            n.destroy_node()


def test_the_cycle_ticker_starts_a_containers_modules_with_one_clock_reading(ros_context):
    """``CycleTicker``: the modules built with ``external_tick=True`` have no cycle timer of
    their own; the ticker makes one timer per cycle period, on the group's first node, and each
    tick calls every module's ``cycle_tick`` in turn with the same clock reading. A node
    without ``external_tick`` keeps its own timer and is not ticked."""

    from truss_bringup.container import CycleTicker


    def module(i, tick, rate=10.0):
        return _octahedron_module(ros_context, i, external_tick=tick, cycle_rate=rate)
    nodes = [module(0, True), module(1, True), module(2, True, rate=5.0), module(3, False)]
    try:
        own = [len(list(n.timers)) for n in nodes]
        ticker = CycleTicker(nodes)
        assert [sorted(x.agent_name for x in g) for g in ticker.groups] == \
            [['module_0', 'module_1'], ['module_2']]
        assert [len(list(n.timers)) - k for n, k in zip(nodes, own)] == [1, 0, 1, 0]
        assert own[3] == own[0] + 1                   # the untouched node's own cycle timer
        calls = []
        for n in nodes:
            n.cycle_tick = (lambda now, wall, n=n: calls.append((n.agent_name, now, wall)))
        ticker.timers[0].callback()
        assert [c[0] for c in calls] == ['module_0', 'module_1']
        assert calls[0][1:] == calls[1][1:]
    finally:
        for n in nodes:
            n.destroy_node()
