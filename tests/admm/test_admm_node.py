"""Integration: the admm_node vertex agents of the octahedron as real ROS nodes."""
import os
import signal
import subprocess
import time

import numpy as np
import pytest

from conftest import KILL_STALL, REPO_ROOT, ROBOTS, child_env, spin_until

pytestmark = pytest.mark.ros

ROBOT = str(ROBOTS / 'octahedron_lar.yaml')
EXE = REPO_ROOT / 'install' / 'admm_node' / 'lib' / 'admm_node' / 'admm_node'


def _measurements(seed=7, sigma=0.02):
    from truss_kinematics.model import load_robot

    from admm_node import estimation as est
    from admm_node.graphs import vertex_graph
    r = load_robot(ROBOT)
    g = vertex_graph(r)
    meas = est.measure_relative_positions(g, r.x0, sigma, np.random.default_rng(seed), r.support)
    return r, g, meas


def _measurement_publisher(node, meas):
    from admm_node.conversions import vertex_measurement_to_msg
    from truss_msgs.msg import VertexMeasurement
    from truss_util.qos import QOS_SENSOR
    pubs = [node.create_publisher(VertexMeasurement, f'/vertex_{i}/measurement', QOS_SENSOR)
            for i in range(len(meas))]

    def tick():
        for p, m in zip(pubs, meas):
            p.publish(vertex_measurement_to_msg(m, node.get_clock().now().to_msg()))
    return node.create_timer(0.1, tick)


@pytest.mark.parametrize('estimation', ['relative_positions',
                                        pytest.param('distances', marks=pytest.mark.slow)])
def test_six_vertex_agents_agree_with_centralised(ros_context, estimation):
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from admm_node import control as ctl
    from admm_node import estimation as est
    from admm_node.centralized import solve_control, solve_quadratic
    from admm_node.vertex_agent_node import VertexAgentNode
    r, g, meas = _measurements()
    executor = SingleThreadedExecutor(context=ros_context)
    agents = []
    for i in range(r.n):
        node = VertexAgentNode(namespace=f'vertex_{i}', context=ros_context, parameter_overrides=[
            Parameter('robot', value=ROBOT), Parameter('vertex', value=i),
            Parameter('rate', value=5.0), Parameter('timeout', value=5.0),
            Parameter('estimation', value=estimation),
            # a cold start needs far more rounds than the warm-started collective's budget
            Parameter('estimation_iterations', value=200),
            Parameter('control_iterations', value=300),
            # the measurements below are static: the estimate must not move with the motion
            Parameter('predict', value=False), Parameter('estimate_lead', value=0.0),
            # the reference is eq. 4.21 alone, without the prior of eq. EP
            Parameter('estimate_prior', value=0.0),
            # the anchors of the centralised reference below (sec. 4.6.1)
            Parameter('anchor_mode', value='every_foot')])
        agents.append(node)
        executor.add_node(node)
    cmd = ctl.NodeVelocity(4, (0.0, 0.05, 0.0))
    agents[4].set_commands([cmd])                       # only vertex 4 knows the command
    feeder = Node('feeder', context=ros_context)
    _measurement_publisher(feeder, meas)
    executor.add_node(feeder)
    try:
        assert spin_until(executor, lambda: all(a.cycles_done >= 2 for a in agents), 120.0), \
            [a.hold_reason for a in agents]
        anchors = est.foot_anchors(r.support, r.x0, 3)
        if estimation == 'relative_positions':
            x_star = solve_quadratic(est.relative_position_problems(g, meas, anchors))
        else:
            from admm_node.centralized import solve_distance
            x_star = solve_distance(est.distance_problems(g, meas, anchors), agents[0].x_hat)
        X = np.stack([a.x_hat.reshape(-1) for a in agents])
        diff = np.max(np.abs(X - x_star))
        print(f'{estimation} estimate: max |x_hat_i - x*| = {diff:.2e}')
        assert diff < 1e-6
        assert np.max(np.abs(x_star - r.x0.reshape(-1))) < 0.1      # near the true shape
        xd_star = solve_control(r, x_star.reshape(r.n, 3), r.support, [cmd], feet='pinned')
        XD = np.stack([a.x_dot for a in agents])
        diff_c = np.max(np.abs(XD - xd_star))
        print(f'control: max |x_dot_i - x_dot*| = {diff_c:.2e}')
        assert diff_c < 1e-5
        for a in agents:                                # everyone obeys vertex 4's command
            np.testing.assert_allclose(a.x_dot[12:15], [0.0, 0.05, 0.0], atol=1e-5)
            assert a.hold_reason == ''
            assert a.disagreement < 1e-5                 # reported as ModuleStatus.disagreement
        # the owned actuators' rates are R_k x_dot of the agreed motion
        from truss_kinematics.rigidity import rigidity_matrix
        R = rigidity_matrix(x_star.reshape(r.n, 3), r.edges)
        for a in agents:
            np.testing.assert_allclose(a.L_dot, R[a.owned] @ xd_star, atol=1e-5)
    finally:
        for a in agents:
            a.destroy_node()
        feeder.destroy_node()
        executor.shutdown(timeout_sec=1.0)


@pytest.mark.slow
def test_killed_agent_detected_by_neighbours_within_1s(ros_context, ros_executor):
    if not EXE.exists():
        pytest.skip('admm_node not built (bash scripts/build.sh)')
    from rclpy.node import Node
    from truss_msgs.msg import ModuleStatus
    from truss_util.qos import QOS_STATUS
    r, g, meas = _measurements()
    procs = []
    env = child_env()
    for i in range(r.n):
        procs.append(subprocess.Popen(
            [str(EXE), '--ros-args', '-r', f'__ns:=/vertex_{i}', '-p', f'robot:={ROBOT}',
             '-p', f'vertex:={i}',
             '-p', 'rate:=5.0', '-p', 'estimation_iterations:=30', '-p',
             'control_iterations:=30', '-p', 'timeout:=0.3', '-p', 'liveliness_lease:=0.3'],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            start_new_session=True))
    node = Node('kill_watch', context=ros_context)
    _measurement_publisher(node, meas)
    status = {i: [] for i in range(r.n)}
    for i in range(r.n):
        node.create_subscription(ModuleStatus, f'/vertex_{i}/status',
                                 lambda m, i=i: status[i].append((time.monotonic(), m)),
                                 QOS_STATUS)
    ros_executor.add_node(node)
    victim = 3
    try:
        def running():
            return all(any(m.state == ModuleStatus.STATE_RUNNING and m.cycle >= 2
                           for _, m in status[i]) for i in range(r.n))
        assert spin_until(ros_executor, running, 90.0), \
            {i: [m.reason for _, m in status[i][-2:]] for i in status}
        os.killpg(procs[victim].pid, signal.SIGKILL)
        t_kill = time.monotonic()
        procs[victim].wait(5)
        nbrs = g.neighbours[victim]

        def detected():
            return all(any(t > t_kill and m.state == ModuleStatus.STATE_HOLD
                           and f'vertex_{victim}' in m.reason for t, m in status[j]) for j in nbrs)
        assert spin_until(ros_executor, detected, 1.0 + KILL_STALL)
        delays = {j:
                      min(t
                          for t, m in status[j] if t > t_kill and m.state == ModuleStatus.STATE_HOLD
                         and f'vertex_{victim}' in m.reason) - t_kill for j in nbrs}
        print('detection delays [s]:', {j: round(d, 3) for j, d in delays.items()})
        print('first hold reasons:', {j: next(m.reason for t, m in status[j] if t > t_kill and
                                              m.state == ModuleStatus.STATE_HOLD) for j in nbrs})
        # timeout 0.3 s + one 0.2 s cycle + margin, plus the middleware stall after a SIGKILL
        # that all participants of a host sometimes share (conftest.KILL_STALL)
        assert max(delays.values()) < 1.0 + KILL_STALL
        # and they keep holding: no RUNNING status from a neighbour after the detection
        spin_until(ros_executor, lambda: False, 1.5)
        for j in nbrs:
            after = [m for t, m in status[j] if t > t_kill + delays[j]]
            assert after and all(m.state == ModuleStatus.STATE_HOLD for m in after)
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
        for p in procs:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(5)
        node.destroy_node()


SIM_EXE = REPO_ROOT / 'install' / 'truss_sim' / 'lib' / 'truss_sim' / 'truss_sim'


@pytest.mark.slow
def test_agents_drive_the_simulated_truss(ros_context, ros_executor):
    """truss_sim (LAR octahedron) + six admm_node processes: a node-velocity task sent on
    /planner/task (held only by vertex 4's agent) moves vertex 4 in +y; the feet stay put."""
    if not (EXE.exists() and SIM_EXE.exists()):
        pytest.skip('workspace not built (bash scripts/build.sh)')
    from rclpy.node import Node
    from truss_msgs.msg import ModuleStatus, TaskCommand, TrussState
    from truss_util.qos import QOS_COMMAND, QOS_STATE, QOS_STATUS
    env = child_env()
    procs = [subprocess.Popen([str(SIM_EXE), '--ros-args', '-p', f'robot:={ROBOT}',
                               '-p', 'publish_clock:=false'], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)]
    for i in range(6):
        procs.append(subprocess.Popen(
            [str(EXE), '--ros-args', '-r', f'__ns:=/vertex_{i}', '-p', f'robot:={ROBOT}',
             '-p', f'vertex:={i}',
             '-p', 'rate:=5.0', '-p', 'estimation_iterations:=60',
             '-p', 'control_iterations:=100', '-p', 'timeout:=2.0'],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True))
    node = Node('drive_watch', context=ros_context)
    states, status, reasons = [], {}, set()

    def on_status(m, i):
        status[i] = m
        if m.state == ModuleStatus.STATE_HOLD:
            reasons.add(m.reason.split(':')[0])
    node.create_subscription(TrussState, '/truss/state', lambda m: states.append(
        np.array(m.positions).reshape(-1, 3)), QOS_STATE)
    for i in range(6):
        node.create_subscription(ModuleStatus, f'/vertex_{i}/status',
                                 lambda m, i=i: on_status(m, i), QOS_STATUS)
    planner = Node('truss_planner', context=ros_context)    # the node the agents obey
    pub = planner.create_publisher(TaskCommand, '/planner/task', QOS_COMMAND)
    ros_executor.add_node(node)
    try:
        assert spin_until(ros_executor, lambda: len(status) == 6 and all(
            s.state == ModuleStatus.STATE_RUNNING for s in status.values()) and states, 90.0)
        x_start = states[-1].copy()
        reasons.clear()
        task = TaskCommand()
        task.kind, task.target = TaskCommand.KIND_NODE_VELOCITY, 4
        task.value.y = 0.02
        node.create_timer(0.5, lambda: pub.publish(task))
        assert spin_until(ros_executor, lambda: states[-1][4, 1] - x_start[4, 1] > 0.03, 120.0)
        x_end = states[-1]
        dy = x_end[4, 1] - x_start[4, 1]
        drift = np.abs(x_end[4, [0, 2]] - x_start[4, [0, 2]]).max()
        print(f'vertex 4 moved {dy:.3f} m in y, {drift:.4f} m in x/z')
        assert drift < 0.3 * dy
        assert np.max(np.abs(x_end[:3] - x_start[:3])) < 1e-9      # pinned feet
        # holds on a loaded machine (a slow neighbour) are allowed; invalid commands are not
        print('hold reasons during the motion:', reasons or 'none')
        assert not any('non-finite' in r or 'max_rate' in r for r in reasons)
    finally:
        for p in procs:
            os.killpg(p.pid, signal.SIGINT)
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(5)
        planner.destroy_node()
        node.destroy_node()


@pytest.mark.parametrize('param,value,match', [
    ('executor', 'fancy', "parameter executor: expected one of 'events', 'single', got 'fancy'"),
    ('cpu_policy', 'fifo',
     "parameter cpu_policy: expected one of 'normal', 'batch', 'idle', got 'fifo'"),
    ('rate', 0.0, r'parameter rate: 0.0 is outside the range \[0.01, 1000.0\]'),
    ('rate', 'fast', r"parameter rate: expected a double, got 'fast' \(a string\)"),
    ('vertex', 6, 'parameter vertex: 6 outside 0..5'),
])
def test_bad_parameters_are_rejected_with_the_parameter_named(ros_context, param, value, match):
    from rclpy.parameter import Parameter

    from admm_node.vertex_agent_node import VertexAgentNode
    with pytest.raises(ValueError, match=match):
        VertexAgentNode(namespace='vertex_0', context=ros_context, parameter_overrides=[
            Parameter('robot', value=ROBOT), Parameter(param, value=value)])
