"""The roller_node executable's boundary: parameters validated with clear errors, read-only
structure parameters, malformed measurements rejected."""
import subprocess

import pytest

from conftest import ROBOTS, child_env

pytestmark = pytest.mark.ros


def _run(*params):
    from truss_bringup.bringup import executable_path
    argv = [str(executable_path('roller_node', 'roller_node')), '--ros-args']
    for p in params:
        argv += ['-p', p]
    return subprocess.run(argv, capture_output=True, text=True, env=child_env(), timeout=60)


@pytest.mark.parametrize('params,match', [
    ((), 'parameter robot_file: empty'),
    ((f'robot_file:={ROBOTS}/octahedron.yaml', 'module_id:=12'),
     'parameter module_id: 12 out of range 0..11'),
    ((f'robot_file:={ROBOTS}/octahedron_lar.yaml',), 'has no tubes'),
    (('robot_file:=/nonexistent/robot.yaml',), r'cannot read robot file'),
    ((f'robot_file:={ROBOTS}/octahedron.yaml', 'executor:=fancy'),
     "parameter executor: expected one of 'events', 'single', got 'fancy'"),
    ((f'robot_file:={ROBOTS}/octahedron.yaml', 'cpu_policy:=fifo'),
     "parameter cpu_policy: expected one of 'normal', 'batch', 'idle', got 'fifo'"),
    ((f'robot_file:={ROBOTS}/octahedron.yaml', 'cycle_rate:=0.0'),
     'parameter cycle_rate: 0.0 is outside the range [0.1, 200.0]'),
    ((f'robot_file:={ROBOTS}/octahedron.yaml', 'cycle_rate:=fast'),
     "parameter cycle_rate: expected a double, got 'fast' (a string)"),
    ((f'robot_file:={ROBOTS}/octahedron.yaml', 'module_id:=3'),
     "parameter module_id: module_3 must run in the namespace module_3, not '/'"),
])
def test_bad_parameters_exit_with_a_clear_error(params, match):
    r = _run(*params)
    assert r.returncode == 2, (r.returncode, r.stderr[-500:])
    assert match in r.stderr or pytest.fail(r.stderr[-800:])
    assert 'Traceback' not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_a_bad_publisher_list_on_the_command_line_is_one_line_naming_it():
    """``-p command_publishers:=[planner-1]`` (a YAML list on the command line, as
    ``./trussbot bringup --module-param`` passes it): exit 2, one line."""
    from truss_bringup.bringup import executable_path
    r = subprocess.run([str(executable_path('roller_node', 'roller_node')), '--ros-args',
                        '-r', '__ns:=/module_3', '-p', f'robot_file:={ROBOTS}/octahedron.yaml',
                        '-p', 'module_id:=3',
                        '-p', 'command_publishers:=[truss_planner, planner-1]'],
                       capture_output=True, text=True, env=child_env(), timeout=60)
    assert r.returncode == 2, (r.returncode, r.stderr[-500:])
    assert ("parameter command_publishers: 'planner-1': not a valid ROS 2 node name"
            in r.stderr), r.stderr[-800:]
    assert 'Traceback' not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_structure_parameters_are_read_only_and_node_runs_in_the_module_namespace(ros_context):
    from rclpy.parameter import Parameter
    from roller_node.roller_node import RollerNode
    node = RollerNode(namespace='module_4', context=ros_context, parameter_overrides=[
        Parameter('robot_file', value=str(ROBOTS / 'octahedron.yaml')),
        Parameter('module_id', value=4)])
    try:
        assert node.get_fully_qualified_name() == '/module_4/roller_node'
        assert node.agent.neighbours == (3, 5, 6)
        res = node.set_parameters([Parameter('module_id', value=5)])
        assert not res[0].successful
        res = node.set_parameters([Parameter('robot_file', value='x.yaml')])
        assert not res[0].successful
        assert node.get_parameter('module_id').value == 4
    finally:
        node.destroy_node()


def test_malformed_measurement_is_rejected(ros_context):
    from geometry_msgs.msg import Vector3
    from rclpy.parameter import Parameter
    from truss_msgs.msg import ModuleMeasurement
    from roller_node.roller_node import RollerNode
    node = RollerNode(namespace='module_1', context=ros_context, parameter_overrides=[
        Parameter('robot_file', value=str(ROBOTS / 'octahedron.yaml')),
        Parameter('module_id', value=1)])
    try:
        good = ModuleMeasurement(module_id=1, vertex=1, encoder_position=1.13,
                                 neighbour_vertices=[0, 2],
                                 relative_positions=[Vector3(x=-0.5, y=-1.0, z=0.0),
                                                     Vector3(x=-1.1, y=0.0, z=0.0)])
        node._on_measurement(good)
        assert node.meas is not None and node.meas.neighbour_vertices == (0, 2)
        node.meas = None
        for bad in (ModuleMeasurement(module_id=2, vertex=1, neighbour_vertices=[0, 2],
                                      relative_positions=good.relative_positions),
                    ModuleMeasurement(module_id=1, vertex=1, neighbour_vertices=[0, 3],
                                      relative_positions=good.relative_positions),
                    ModuleMeasurement(module_id=1, vertex=1, neighbour_vertices=[0, 2],
                                      relative_positions=[Vector3(x=float('nan')), Vector3()])):
            node._on_measurement(bad)
            assert node.meas is None
    finally:
        node.destroy_node()


def test_a_node_far_behind_the_clock_is_back_on_it_after_one_held_cycle(ros_context):
    """A node 3000 cycles behind the clock whose cycle holds at once (no measurement yet: it is
    aborted) does not chain the next one in the same callback (no clock or measurement message
    was taken meanwhile), and the next start is back on the clock (admm_node.cycle_numbers):
    it does not run through the 3000 numbers back to back."""
    import math
    from rclpy.parameter import Parameter
    from roller_node.roller_node import RollerNode
    node = RollerNode(namespace='module_2', context=ros_context, parameter_overrides=[
        Parameter('robot_file', value=str(ROBOTS / 'octahedron.yaml')),
        Parameter('module_id', value=2)])
    try:
        behind = 3000
        now = node._now()
        node._maybe_start(now - behind * node.period, 0.0)
        assert node.cycles_held == 1 and node.cycles_run == 0     # not chained
        first = node.machine.cycle
        node._maybe_start(node._now(), 0.0)                        # what the cycle timer does
        due = int(math.floor(node._now() / node.period + 1e-6))
        assert first <= due - behind + 1
        assert due - 1 <= node.machine.cycle <= due + 1
        assert node.cycles_held == 2 and node.cycles_run == 0
        assert not node._pending and not node._draining
    finally:
        node.destroy_node()


def test_a_schedule_waits_for_a_robot_behind_it_also_after_a_held_cycle(ros_context):
    """The schedule's reference waits (``CommandState.wait_for_robot``) while the estimate is
    more than ``gait_lag_tol`` behind it, decided at every cycle start after the first: after a
    moving cycle and after a held one (no measurement: the cycles hold)."""
    import numpy as np
    from rclpy.parameter import Parameter
    from roller_node.roller_node import RollerNode
    node = RollerNode(namespace='module_2', context=ros_context, parameter_overrides=[
        Parameter('robot_file', value=str(ROBOTS / 'octahedron.yaml')),
        Parameter('module_id', value=2), Parameter('gait_lag_tol', value=0.1)])
    try:
        robot = node.robot
        ahead = robot.x0.copy()
        top = [v for v in range(robot.n) if v not in robot.support]
        ahead[top, 0] += 0.6              # feet as they are: the centre of mass 0.3 m ahead
        t0 = node._now()
        node.intake.take_gait(dict(name='g', sequence=1, start=t0, dim=3, n_vertices=robot.n,
                                   n_knots=2, configurations=np.tile(ahead.ravel(), 2).tolist(),
                                   times=[0.0, 60.0]))
        assert node.cmds.gait_lag(t0, node.agent.x_hat) == pytest.approx(0.3, abs=1e-9)
        node._maybe_start(t0, 0.0)
        assert node.cycles_held == 1 and not node.cmds._gait_waiting     # the first cycle
        node._maybe_start(t0 + 0.2, 0.0)
        assert node.cycles_held == 2 and node.cmds._gait_waiting
    finally:
        node.destroy_node()
