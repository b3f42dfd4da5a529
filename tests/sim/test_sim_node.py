"""In-process integration tests of the truss_sim node (private rclpy context, real timer).

A test node commands one module's motor through /module_4/motor_cmd; the encoder (measurement),
JointState and true state (TrussState) the node publishes must match a replay of the pure core with
the same command sequence, step by step.
"""
import math

import numpy as np
import pytest

pytest.importorskip('rclpy')
pytestmark = pytest.mark.ros

from conftest import spin_until  # noqa: E402


def _imports():
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger
    from truss_msgs.msg import (ModuleMeasurement, MotorCommand, TipEvent, TrussState,
                                VertexMeasurement)
    from visualization_msgs.msg import MarkerArray
    return dict(rclpy=rclpy, Parameter=Parameter, QoSProfile=QoSProfile,
                Reliability=ReliabilityPolicy,
                Clock=Clock, JointState=JointState, Trigger=Trigger,
                ModuleMeasurement=ModuleMeasurement,
                MotorCommand=MotorCommand, TipEvent=TipEvent, TrussState=TrussState,
                VertexMeasurement=VertexMeasurement, MarkerArray=MarkerArray)


def _sim_node(ctx, **params):
    from rclpy.parameter import Parameter
    from truss_sim.sim_node import TrussSimNode
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return TrussSimNode(context=ctx, parameter_overrides=overrides)


def _deep(m, reliable=True):
    rel = m['Reliability'].RELIABLE if reliable else m['Reliability'].BEST_EFFORT
    return m['QoSProfile'](depth=1000, reliability=rel)


PARAMS = dict(robot='octahedron', step_rate=50.0, real_time_factor=2.0, seed=3, encoder_noise=0.0,
              relative_position_noise=0.0, encoder_resolution=1e-4, motor_time_constant=0.1,
              max_speed=0.2, command_timeout=0.3)


def test_commanded_motor_matches_the_pure_core(ros_context, ros_executor):
    m = _imports()
    from truss_kinematics.model import load_robot
    from truss_util import qos, topics
    from truss_sim.conversions import time_from_msg, time_to_msg, truss_state_from_msg
    from truss_sim.core import SimConfig, Simulator

    sim_node = _sim_node(ros_context, **PARAMS)
    probe = m['rclpy'].create_node('probe', context=ros_context)
    states, joints, encoders, clocks = {}, {}, {}, []
    probe.create_subscription(m['TrussState'], topics.TRUSS_STATE,
                              lambda msg: states.__setitem__(msg.step, truss_state_from_msg(msg)),
                              _deep(m))
    probe.create_subscription(
        m['JointState'], topics.JOINT_STATES,
        lambda msg: joints.__setitem__(round(time_from_msg(msg.header.stamp) * 50), msg), _deep(m))
    probe.create_subscription(
        m['ModuleMeasurement'], topics.module_topic(4, 'measurement'),
        lambda msg: encoders.__setitem__(round(time_from_msg(msg.header.stamp) * 50), msg),
        _deep(m, reliable=False))
    pub = probe.create_publisher(m['MotorCommand'], topics.module_topic(4, 'motor_cmd'),
                                 qos.QOS_COMMAND)
    V = 0.15

    def on_clock(msg):
        t = time_from_msg(msg.clock)
        clocks.append(t)
        cmd = m['MotorCommand'](kind=m['MotorCommand'].KIND_ROLLER, motor_id=4)
        cmd.header.stamp = time_to_msg(t)
        cmd.velocity = V if 0.2 <= t < 1.0 else 0.0
        pub.publish(cmd)
    probe.create_subscription(m['Clock'], topics.CLOCK, on_clock, qos.QOS_CLOCK)
    ros_executor.add_node(sim_node)
    ros_executor.add_node(probe)
    try:
        assert spin_until(ros_executor, lambda: sim_node.sim.time >= 1.6, timeout=120.0)
        last = sim_node.sim.step_count
        assert spin_until(ros_executor, lambda: last in states and last in joints, timeout=20.0)
    finally:
        ros_executor.remove_node(probe)
        ros_executor.remove_node(sim_node)
    assert len(clocks) > 20 and all(b > a for a, b in zip(clocks, clocks[1:]))
    assert not sim_node.rejections and not sim_node.refusals
    robot = load_robot('octahedron')
    k4 = list(sim_node.sim.motor_ids).index(4)
    steps = sorted(k for k in joints if 1 <= k <= last)
    vel = {k: joints[k].velocity[4] for k in steps}
    # which steps applied V: from the first motion until the velocity starts to decay
    k0 = min(k for k in steps if vel[k] > 0.0)
    k1 = min(k for k in steps if k > k0 and vel[k] < vel[k - 1] if k - 1 in vel)
    assert 5 <= k0 < k1 <= last
    cfg = SimConfig(**{f: PARAMS[f] for f in ('encoder_noise', 'relative_position_noise',
                                              'encoder_resolution', 'motor_time_constant',
                                              'max_speed')})
    ref = Simulator(robot, cfg, seed=3)
    checked = 0
    for k in range(1, last + 1):
        res = ref.step({4: V} if k0 <= k < k1 else {}, 0.02)
        assert res.accepted
        st = ref.state
        if k in states:
            np.testing.assert_allclose(states[k]['x'], st.x, atol=1e-12)
            np.testing.assert_allclose(states[k]['module_positions'], st.module_positions,
                                       atol=1e-12)
            assert states[k]['time'] == pytest.approx(k * 0.02, abs=1e-9)
            checked += 1
        if k in joints:
            np.testing.assert_allclose(joints[k].position, st.module_positions, atol=1e-12)
            assert joints[k].velocity[4] == pytest.approx(st.motor_velocities[k4], abs=1e-12)
            assert list(joints[k].name) == [f'module_{i}' for i in range(robot.n_modules)]
        if k in encoders:
            e = encoders[k]
            assert e.encoder_position == pytest.approx(ref.encoder_positions()[k4], abs=1e-12)
            assert e.vertex == robot.modules[4].vertex and not e.contact
            rel = np.array([[v.x, v.y, v.z] for v in e.relative_positions])
            np.testing.assert_allclose(rel, st.x[list(e.neighbour_vertices)] - st.x[e.vertex],
                                       atol=1e-12)
    assert checked > 40
    # the motor moved about V * (k1 - k0) * dt, less the lag
    s4_initial = Simulator(robot, cfg).state.module_positions[4]
    moved = ref.state.module_positions[4] - s4_initial
    assert 0.5 * V * (k1 - k0) * 0.02 < moved < V * (k1 - k0) * 0.02 + 1e-9
    sim_node.destroy_node()
    probe.destroy_node()


def test_bad_commands_are_rejected_with_a_reason(ros_context, ros_executor):
    m = _imports()
    from truss_util import qos, topics
    from std_msgs.msg import Header
    from truss_sim.conversions import time_to_msg

    sim_node = _sim_node(ros_context, **PARAMS)
    probe = m['rclpy'].create_node('probe_bad', context=ros_context)
    MC = m['MotorCommand']
    pubs = {i: probe.create_publisher(MC, topics.module_topic(i, 'motor_cmd'), qos.QOS_COMMAND)
            for i in (0, 4, 5)}
    ros_executor.add_node(sim_node)
    ros_executor.add_node(probe)
    try:
        assert spin_until(ros_executor, lambda: sim_node.sim.time >= 0.6, timeout=60.0)
        now = sim_node.sim.time
        bad = [(4, MC(kind=MC.KIND_ROLLER, motor_id=4, velocity=math.nan),
                'velocity of motor 4 is NaN'),
               (4, MC(kind=MC.KIND_ROLLER, motor_id=4, velocity=math.inf),
                'velocity of motor 4 is infinite'),
               (0, MC(kind=MC.KIND_ROLLER, motor_id=0, velocity=0.1), 'module 0 is passive'),
               (5, MC(kind=MC.KIND_ROLLER, motor_id=77, velocity=0.1), 'unknown module 77'),
               (5, MC(kind=MC.KIND_ROLLER, motor_id=4, velocity=0.1),
                'motor_id 4 on the topic of module 5'),
               (4, MC(kind=MC.KIND_LINEAR_ACTUATOR, motor_id=4, velocity=0.1),
                'is not KIND_ROLLER'),
               (4, MC(kind=MC.KIND_ROLLER, motor_id=4, velocity=0.1,
                      header=Header(stamp=time_to_msg(now - 0.5))), 'stale'),
               (4, MC(kind=MC.KIND_ROLLER, motor_id=4, velocity=0.1,
                      apply_at=time_to_msg(now + 5.0)),
                'more than command_timeout 0.3 s ahead of sim time')]
        for topic_id, msg, _ in bad:
            pubs[topic_id].publish(msg)
        assert spin_until(ros_executor, lambda: len(sim_node.rejections) >= len(bad), timeout=30.0)
        reasons = [r for _, r in sim_node.rejections]
        for _, _, expected in bad:
            assert any(expected in r for r in reasons), (expected, reasons)
        t_end = sim_node.sim.time + 0.2
        assert spin_until(ros_executor, lambda: sim_node.sim.time >= t_end, timeout=60.0)
        assert np.all(sim_node.sim.state.motor_velocities == 0.0)    # nothing moved
        # a valid command without refresh goes stale after command_timeout: target back to 0
        pubs[4].publish(MC(kind=MC.KIND_ROLLER, motor_id=4, velocity=0.1))
        k4 = list(sim_node.sim.motor_ids).index(4)
        assert spin_until(ros_executor, lambda: sim_node.sim.state.motor_commands[k4] > 0.0,
                          timeout=30.0)
        t_cmd = sim_node.sim.time
        assert spin_until(ros_executor, lambda: sim_node.sim.state.motor_commands[k4] == 0.0,
                          timeout=60.0)
        assert sim_node.sim.time - t_cmd == pytest.approx(PARAMS['command_timeout'], abs=0.05)
    finally:
        ros_executor.remove_node(probe)
        ros_executor.remove_node(sim_node)
        sim_node.destroy_node()
        probe.destroy_node()


def test_a_stale_command_stops_the_motor_it_was_meant_for(ros_context, ros_executor):
    """A motor runs a valid command; its sender's next command arrives stale: it is rejected,
    and the motor stops at once instead of running the superseded command until
    command_timeout."""
    m = _imports()
    from truss_util import qos, topics
    from std_msgs.msg import Header
    from truss_sim.conversions import time_to_msg

    sim_node = _sim_node(ros_context, **PARAMS)
    probe = m['rclpy'].create_node('probe_stale', context=ros_context)
    MC = m['MotorCommand']
    pub = probe.create_publisher(MC, topics.module_topic(4, 'motor_cmd'), qos.QOS_COMMAND)
    ros_executor.add_node(sim_node)
    ros_executor.add_node(probe)
    try:
        assert spin_until(ros_executor, lambda: sim_node.sim.time >= 0.6, timeout=60.0)
        k4 = list(sim_node.sim.motor_ids).index(4)
        pub.publish(MC(kind=MC.KIND_ROLLER, motor_id=4, velocity=0.1))
        assert spin_until(ros_executor, lambda: sim_node.sim.state.motor_commands[k4] > 0.0,
                          timeout=30.0)
        t_run = sim_node.sim.time
        now = sim_node.sim.time
        pub.publish(MC(kind=MC.KIND_ROLLER, motor_id=4, velocity=0.05,
                       header=Header(stamp=time_to_msg(now - 2.0 * PARAMS['command_timeout']))))
        assert spin_until(ros_executor, lambda: sim_node.sim.state.motor_commands[k4] == 0.0,
                          timeout=30.0)
        assert any('stale' in r for _, r in sim_node.rejections)
        # well before the running command would have timed out by itself
        assert sim_node.sim.time - t_run < 0.5 * PARAMS['command_timeout']
    finally:
        ros_executor.remove_node(probe)
        ros_executor.remove_node(sim_node)
        sim_node.destroy_node()
        probe.destroy_node()


def test_commands_with_apply_at_switch_their_motors_in_the_same_step(ros_context,
                                                                      ros_executor):
    """Two modules' commands sent a few steps apart, both with the same future ``apply_at``,
    take effect in one step at ``apply_at`` (to half a step); a newer command due later leaves
    the one due earlier in place; a command without ``apply_at`` replaces the waiting ones at
    once."""
    m = _imports()
    from truss_util import qos, topics
    from truss_sim.conversions import time_to_msg

    sim_node = _sim_node(ros_context, **dict(PARAMS, command_timeout=1.0))
    probe = m['rclpy'].create_node('probe_apply_at', context=ros_context)
    MC = m['MotorCommand']
    pubs = {i: probe.create_publisher(MC, topics.module_topic(i, 'motor_cmd'), qos.QOS_COMMAND)
            for i in (4, 5)}
    ros_executor.add_node(sim_node)
    ros_executor.add_node(probe)
    ids = list(sim_node.sim.motor_ids)
    k4, k5 = ids.index(4), ids.index(5)
    switched = {}

    def watch():
        c = sim_node.sim.state.motor_commands
        for k in (k4, k5):
            if c[k] != 0.0 and k not in switched:
                switched[k] = sim_node.sim.time
        return len(switched) == 2
    try:
        assert spin_until(ros_executor, lambda: sim_node.sim.time >= 0.3, timeout=60.0)
        t_apply = sim_node.sim.time + 0.4
        pubs[4].publish(MC(kind=MC.KIND_ROLLER, motor_id=4, velocity=0.05,
                           apply_at=time_to_msg(t_apply)))
        t_mid = sim_node.sim.time + 0.1
        assert spin_until(ros_executor, lambda: sim_node.sim.time >= t_mid, timeout=60.0)
        assert not watch(), switched              # nothing before apply_at
        pubs[5].publish(MC(kind=MC.KIND_ROLLER, motor_id=5, velocity=-0.05,
                           apply_at=time_to_msg(t_apply)))
        assert spin_until(ros_executor, watch, timeout=60.0)
        dt = 1.0 / PARAMS['step_rate']
        assert switched[k4] == switched[k5], switched
        # the first step that starts at or after apply_at - dt / 2 used them (the watch sees the
        # sim time after that step)
        assert -0.5 * dt - 1e-9 <= switched[k4] - dt - t_apply < 0.5 * dt + 1e-9, (switched,
                                                                                  t_apply)
        # two waiting commands of one motor, sent in the order of their times: each in turn
        seen = []
        t1, t2 = sim_node.sim.time + 0.2, sim_node.sim.time + 0.4
        pubs[4].publish(MC(kind=MC.KIND_ROLLER, motor_id=4, velocity=0.03,
                           apply_at=time_to_msg(t1)))
        pubs[4].publish(MC(kind=MC.KIND_ROLLER, motor_id=4, velocity=0.01,
                           apply_at=time_to_msg(t2)))

        def follow():
            c = float(sim_node.sim.state.motor_commands[k4])
            if not seen or seen[-1][1] != c:
                seen.append((sim_node.sim.time, c))
            return sim_node.sim.time > t2 + 2 * dt
        assert spin_until(ros_executor, follow, timeout=60.0)
        assert [c for _, c in seen] == [0.05, 0.03, 0.01], seen
        assert abs(seen[1][0] - dt - t1) <= 0.5 * dt + 1e-9 and \
            abs(seen[2][0] - dt - t2) <= 0.5 * dt + 1e-9, (seen, t1, t2)
        # a waiting command is replaced by one without apply_at, which applies at once
        t_late = sim_node.sim.time + 0.5
        pubs[4].publish(MC(kind=MC.KIND_ROLLER, motor_id=4, velocity=0.02,
                           apply_at=time_to_msg(t_late)))
        pubs[4].publish(MC(kind=MC.KIND_ROLLER, motor_id=4, velocity=0.0, hold=True))
        assert spin_until(ros_executor,
                          lambda: sim_node.sim.state.motor_commands[k4] == 0.0, timeout=30.0)
        assert sim_node.sim.time < t_late
        t_end = t_late + 2 * dt
        assert spin_until(ros_executor, lambda: sim_node.sim.time >= t_end, timeout=60.0)
        assert sim_node.sim.state.motor_commands[k4] == 0.0      # the waiting one was dropped
    finally:
        ros_executor.remove_node(probe)
        ros_executor.remove_node(sim_node)
        sim_node.destroy_node()
        probe.destroy_node()


def test_reset_service_and_lar_actuators(ros_context, ros_executor):
    m = _imports()
    from truss_util import qos, topics
    from truss_sim.conversions import truss_state_from_msg

    sim_node = _sim_node(ros_context, robot='octahedron_lar', real_time_factor=4.0,
                         command_timeout=10.0)
    probe = m['rclpy'].create_node('probe_lar', context=ros_context)
    MC = m['MotorCommand']
    got = {}
    probe.create_subscription(m['VertexMeasurement'], topics.vertex_topic(3, 'measurement'),
                              lambda msg: got.__setitem__('meas', msg), qos.QOS_SENSOR)
    probe.create_subscription(m['TrussState'], topics.TRUSS_STATE,
                              lambda msg: got.__setitem__('state', truss_state_from_msg(msg)),
                              qos.QOS_STATE)
    probe.create_subscription(m['MarkerArray'], topics.MARKERS,
                              lambda msg: got.__setitem__('markers', msg), qos.QOS_STATE)
    pub3 = probe.create_publisher(MC, topics.vertex_topic(3, 'actuator_cmd'), qos.QOS_COMMAND)
    client = probe.create_client(m['Trigger'], topics.SIM_RESET)
    ros_executor.add_node(sim_node)
    ros_executor.add_node(probe)
    try:
        assert spin_until(ros_executor, lambda: client.service_is_ready() and 'meas' in got
                          and 'markers' in got, timeout=60.0)
        meas = got['meas']
        assert list(meas.edge_ids) == [3, 5, 6, 7] and len(meas.actuator_lengths) == 4
        assert 'markers' in got and len(got['markers'].markers) == 4
        # edge 0: vertex 0's
        pub3.publish(MC(kind=MC.KIND_LINEAR_ACTUATOR, motor_id=0, velocity=0.1))
        pub3.publish(MC(kind=MC.KIND_LINEAR_ACTUATOR, motor_id=6, velocity=0.05))  # edge 6 = (3, 1)
        assert spin_until(ros_executor, lambda: any('edge 0 is owned by vertex 0, not 3' in r
                                                    for _, r in sim_node.rejections), timeout=30.0)
        L0 = sim_node.sim.state.edge_lengths[6]
        assert spin_until(ros_executor, lambda: sim_node.sim.state.edge_lengths[6] > L0 + 0.01,
                          timeout=60.0)
        t_before = sim_node.sim.time
        future = client.call_async(m['Trigger'].Request())
        assert spin_until(ros_executor, future.done, timeout=30.0)
        assert future.result().success and 'reset' in future.result().message
        st = sim_node.sim.state
        assert st.time >= t_before and st.tip_count == 0
        L_init = np.linalg.norm(sim_node.robot.x0[3] - sim_node.robot.x0[1])
        assert st.edge_lengths[6] == pytest.approx(L_init, abs=1e-12)
    finally:
        ros_executor.remove_node(probe)
        ros_executor.remove_node(sim_node)
        sim_node.destroy_node()
        probe.destroy_node()


def test_mujoco_physics_publishes_the_dynamic_backend_state(ros_context, ros_executor):
    """physics:=mujoco behind the same topics: a constant command on module 4 from 0.2 s; every
    published TrussState and encoder reading equals a replay of the pure DynamicSimulator with
    the same command from the step the node first applied it, and the tubes keep their
    length."""
    pytest.importorskip('mujoco')
    m = _imports()
    from truss_kinematics.model import load_robot
    from truss_util import qos, topics
    from truss_sim.conversions import time_from_msg, time_to_msg, truss_state_from_msg
    from truss_sim.core import SimConfig
    from truss_sim.dynamics import DynamicsConfig, DynamicSimulator

    params = dict(PARAMS, physics='mujoco', real_time_factor=1.0)
    sim_node = _sim_node(ros_context, **params)
    assert isinstance(sim_node.sim, DynamicSimulator)
    probe = m['rclpy'].create_node('probe', context=ros_context)
    states, joints, encoders = {}, {}, {}
    probe.create_subscription(m['TrussState'], topics.TRUSS_STATE,
                              lambda msg: states.__setitem__(msg.step, truss_state_from_msg(msg)),
                              _deep(m))
    probe.create_subscription(
        m['JointState'], topics.JOINT_STATES,
        lambda msg: joints.__setitem__(round(time_from_msg(msg.header.stamp) * 50), msg), _deep(m))
    probe.create_subscription(
        m['ModuleMeasurement'], topics.module_topic(4, 'measurement'),
        lambda msg: encoders.__setitem__(round(time_from_msg(msg.header.stamp) * 50), msg),
        _deep(m, reliable=False))
    pub = probe.create_publisher(m['MotorCommand'], topics.module_topic(4, 'motor_cmd'),
                                 qos.QOS_COMMAND)
    V = 0.1

    def on_clock(msg):
        t = time_from_msg(msg.clock)
        cmd = m['MotorCommand'](kind=m['MotorCommand'].KIND_ROLLER, motor_id=4)
        cmd.header.stamp = time_to_msg(t)
        cmd.velocity = V if t >= 0.2 else 0.0
        pub.publish(cmd)
    probe.create_subscription(m['Clock'], topics.CLOCK, on_clock, qos.QOS_CLOCK)
    ros_executor.add_node(sim_node)
    ros_executor.add_node(probe)
    try:
        assert spin_until(ros_executor, lambda: sim_node.sim.time >= 1.2, timeout=120.0)
        last = sim_node.sim.step_count
        assert spin_until(ros_executor, lambda: last in states and last in joints, timeout=20.0)
    finally:
        ros_executor.remove_node(probe)
        ros_executor.remove_node(sim_node)
    assert not sim_node.rejections and not sim_node.refusals
    robot = load_robot('octahedron')
    k4 = list(sim_node.sim.motor_ids).index(4)
    steps = sorted(k for k in joints if 1 <= k <= last)
    k0 = min(k for k in steps if joints[k].velocity[4] > 1e-3)      # first step with V applied
    cfg = SimConfig(**{f: PARAMS[f] for f in ('encoder_noise', 'relative_position_noise',
                                              'encoder_resolution', 'motor_time_constant',
                                              'max_speed')})
    ref = DynamicSimulator(robot, cfg, DynamicsConfig(), seed=3)
    tubes = np.array([t.length for t in robot.tubes])
    checked = 0
    for k in range(1, last + 1):
        assert ref.step({4: V} if k >= k0 else {}, 0.02).accepted
        st = ref.state
        if k in states:
            np.testing.assert_allclose(states[k]['x'], st.x, atol=1e-12)
            np.testing.assert_allclose(states[k]['tube_lengths'], tubes, atol=5e-4)
            checked += 1
        if k in encoders:
            assert encoders[k].encoder_position == pytest.approx(ref.encoder_positions()[k4],
                                                                 abs=1e-12)
    assert checked > 30 and 5 <= k0 < last - 20
    moved = ref.state.module_positions[4] - DynamicSimulator(robot, cfg).state.module_positions[4]
    assert 0.5 * V * (last - k0) * 0.02 < moved < V * (last - k0) * 0.02
    sim_node.destroy_node()
    probe.destroy_node()


@pytest.mark.parametrize('params, match', [
    ({'robot': 'no_such_robot'}, 'parameter robot: .*no_such_robot.*cannot read robot file'),
    ({'robot_file': '/nonexistent/r.yaml'}, 'parameter robot_file: /nonexistent/r.yaml'),
    ({'support_mode': 'glued'}, "parameter support_mode: expected one of 'pinned', 'sliding'"),
    ({'physics': 'bullet'}, "parameter physics: expected one of 'quasistatic', 'mujoco'"),
    ({'physics': 'mujoco', 'pid_kd': 9000.0},
     r'parameter pid_kd: pid_kd \* physics_timestep / drive_inertia must be at most 5'),
    ({'physics': 'mujoco', 'robot': 'triangle3_2d'},
     "parameter robot: .*physics 'mujoco' simulates 3D robots"),
])
def test_bad_parameters_name_the_parameter(ros_context, params, match):
    with pytest.raises(ValueError, match=match):
        _sim_node(ros_context, **params)


def test_conversions_round_trip():
    from truss_kinematics.model import load_robot
    from truss_sim import conversions as conv
    from truss_sim.core import SimConfig, Simulator
    sim = Simulator(load_robot('octahedron'), SimConfig(relative_position_noise=0.01), seed=1)
    sim.step({4: 0.1}, 0.02)
    st = sim.state
    back = conv.truss_state_from_msg(conv.truss_state_to_msg(st, 'octahedron', sim.robot.edges))
    np.testing.assert_array_equal(back['x'], st.x)
    np.testing.assert_array_equal(back['module_positions'], st.module_positions)
    assert (back['support'] == st.support and back['step'] == 1
            and back['time'] == pytest.approx(0.02))
    for mm in sim.measurements():
        rt = conv.module_measurement_from_msg(conv.module_measurement_to_msg(mm), 3)
        assert (rt.encoder_position == mm.encoder_position
                and rt.neighbour_vertices == mm.neighbour_vertices)
        np.testing.assert_array_equal(rt.relative_positions, mm.relative_positions)
        assert rt.time == pytest.approx(mm.time, abs=1e-9)
    t = conv.time_to_msg(12.345678901)
    assert (t.sec, t.nanosec) == (12, 345678901)
    lar = Simulator(load_robot('truss_fig45_2d'))
    for vm in lar.measurements():
        rt = conv.vertex_measurement_from_msg(conv.vertex_measurement_to_msg(vm), 2)
        np.testing.assert_array_equal(rt.relative_positions, vm.relative_positions)
        np.testing.assert_array_equal(rt.actuator_lengths, vm.actuator_lengths)


def test_real_time_factor_can_change_at_run_time(ros_context):
    from rclpy.parameter import Parameter
    node = _sim_node(ros_context, step_rate=50.0, real_time_factor=1.0)
    try:
        assert node._timer.timer_period_ns == 20_000_000
        res = node.set_parameters([Parameter('real_time_factor', value=4.0)])
        assert res[0].successful
        assert node._timer.timer_period_ns == 5_000_000
        res = node.set_parameters([Parameter('seed', value=3)])          # structure is read-only
        assert not res[0].successful
    finally:
        node.destroy_node()
