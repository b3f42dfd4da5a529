"""Node start-up from the installed executables: a bad parameter or file gives one line naming
it and exit status 2 (every node kind), the default parameter files hold exactly the declared
defaults, and a node remapped into a namespace has its topics under it."""
from __future__ import annotations

import importlib
import subprocess
import time

import pytest
import yaml

from conftest import ROBOTS, child_env, spin_until

pytestmark = pytest.mark.ros

# (package, executable, node module): every node of the stack with a default parameter file
NODES = [
    ('truss_sim', 'truss_sim', 'truss_sim.sim_node'),
    ('roller_node', 'roller_node', 'roller_node.roller_node'),
    ('admm_node', 'admm_node', 'admm_node.vertex_agent_node'),
    ('truss_planner', 'planner_node', 'truss_planner.planner_node'),
    ('truss_bringup', 'recorder', 'truss_bringup.recorder_node'),
    ('truss_bringup', 'rerun_viewer', 'truss_bringup.rerun_node'),
]


def _exe(package: str, executable: str) -> str:
    from truss_bringup.bringup import BringupError, executable_path
    try:
        return str(executable_path(package, executable))
    except BringupError as exc:
        pytest.skip(str(exc))


def _run(package: str, executable: str, *ros_args: str) -> subprocess.CompletedProcess:
    return subprocess.run([_exe(package, executable), '--ros-args', *ros_args],
                          capture_output=True, text=True, env=child_env(), timeout=60)


OCTA = str(ROBOTS / 'octahedron.yaml')
LAR = str(ROBOTS / 'octahedron_lar.yaml')


@pytest.mark.parametrize('package, executable, args, line', [
    ('truss_sim', 'truss_sim', ['-p', 'step_rate:=-5.0'],
     'truss_sim: parameter step_rate: -5.0 is outside the range [0.1, 10000.0]'),
    ('truss_sim', 'truss_sim', ['-p', 'step_rate:=fast'],
     "truss_sim: parameter step_rate: expected a double, got 'fast' (a string)"),
    ('truss_sim', 'truss_sim', ['-p', 'robot:=/nonexistent/robot.yaml'],
     'truss_sim: parameter robot: /nonexistent/robot.yaml: <file>: cannot read robot file'),
    ('truss_sim', 'truss_sim', ['--params-file', '/nonexistent/params.yaml'],
     "truss_sim: failed to initialize rcl: Couldn't parse params file: "
     "'--params-file /nonexistent/params.yaml'"),
    ('roller_node', 'roller_node', ['-r', '__ns:=/module_3', '-p', f'robot_file:={OCTA}',
                                    '-p', 'module_id:=3', '-p', 'cycle_rate:=0.0'],
     'roller_node: parameter cycle_rate: 0.0 is outside the range [0.1, 200.0]'),
    ('roller_node', 'roller_node', ['-p', f'robot_file:={OCTA}', '-p', 'module_id:=3'],
     "roller_node: parameter module_id: module_3 must run in the namespace module_3, not '/'"),
    ('admm_node', 'admm_node', ['-r', '__ns:=/vertex_1', '-p', f'robot:={LAR}', '-p', 'vertex:=1',
                                '-p', 'rate:=5'],
     'admm_node: parameter rate: expected a double, got 5 (an integer)'),
    ('truss_planner', 'planner_node', ['-p', 'period:=0.0'],
     'truss_planner: parameter period: 0.0 is outside the range [0.001, 100.0]'),
    ('truss_planner', 'planner_node', ['-p', 'mode:=gait', '-p', 'gait:=no_such_gait'],
     'truss_planner: parameter gait: '),
    ('truss_bringup', 'recorder', [],
     'recorder: parameter output: the bag directory is required'),
    ('truss_bringup', 'rerun_viewer', ['-p', 'sink:=nowhere.rrd', '-p', 'robot:=no_such_robot'],
     'rerun_viewer: parameter robot: no_such_robot: <file>: cannot read robot file'),
])
def test_a_bad_start_up_value_is_one_line_naming_it_and_exit_2(package, executable, args, line):
    r = _run(package, executable, *args)
    ours = [ln for ln in r.stderr.splitlines() if not ln.startswith('[')]   # rcl's own log lines
    assert r.returncode == 2, (r.returncode, r.stderr[-800:])
    assert 'Traceback' not in r.stderr, r.stderr[-800:]
    assert len(ours) == 1 and ours[0].startswith(line), r.stderr[-800:]


@pytest.mark.parametrize('package, executable, module', NODES)
def test_default_parameter_file_holds_the_declared_defaults(package, executable, module):
    from rclpy.parameter import Parameter
    from truss_util.data import params_file
    spec = importlib.import_module(module).PARAMS
    doc = yaml.safe_load(params_file(package, executable).read_text())
    assert list(doc) == ['/**']
    values = doc['/**']['ros__parameters']
    with_default = [n for n, p in spec.items() if not isinstance(p.default, Parameter.Type)]
    assert list(values) == with_default
    for name, value in values.items():
        default = spec[name].default
        assert value == default and type(value) is type(default), (name, value, default)


def test_the_simulator_starts_from_its_installed_parameter_file():
    from truss_util.data import params_file
    proc = subprocess.Popen([_exe('truss_sim', 'truss_sim'), '--ros-args', '--params-file',
                             str(params_file('truss_sim', 'truss_sim')), '-p', 'step_rate:=5.0'],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=child_env())
    try:
        line = proc.stdout.readline()
        t0 = time.monotonic()
        while 'simulating' not in line and time.monotonic() - t0 < 30 and proc.poll() is None:
            line = proc.stdout.readline()
        assert "simulating 'octahedron'" in line and '5 Hz' in line, line
    finally:
        proc.terminate()
        proc.wait(10)


def test_a_namespaced_collective_has_its_topics_under_the_namespace(ros_context, ros_executor):
    """``-r __ns:=/robot_a`` (simulator) and ``-r __ns:=/robot_a/module_3`` (module 3): every
    name of the module and the simulator is under /robot_a, and the module's status arrives
    there."""
    from rclpy.node import Node
    from truss_msgs.msg import ModuleStatus
    from truss_util import qos
    env = child_env()
    procs = [
        subprocess.Popen([_exe('truss_sim', 'truss_sim'), '--ros-args', '-r', '__ns:=/robot_a',
                          '-p', f'robot:={OCTA}', '-p', 'step_rate:=10.0'], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
        subprocess.Popen([_exe('roller_node', 'roller_node'), '--ros-args',
                          '-r', '__ns:=/robot_a/module_3', '-p', f'robot_file:={OCTA}',
                          '-p', 'module_id:=3'], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
    ]
    probe = Node('ns_probe', context=ros_context)
    status = []
    probe.create_subscription(ModuleStatus, '/robot_a/module_3/status', status.append,
                              qos.QOS_STATUS)
    ros_executor.add_node(probe)
    want_nodes = {'/robot_a/truss_sim', '/robot_a/module_3/roller_node'}
    want_topics = {'/robot_a/truss/state', '/robot_a/module_3/measurement',
                   '/robot_a/module_3/motor_cmd', '/robot_a/module_3/status',
                   '/robot_a/module_3/admm', '/robot_a/module_3/cmd_vel', '/robot_a/planner/task',
                   '/robot_a/planner/gait', '/robot_a/module_4/admm'}

    def graph():
        nodes = {('' if ns == '/' else ns) + '/' + n
                 for n, ns in probe.get_node_names_and_namespaces()}
        names = {t for t, _ in probe.get_topic_names_and_types()}
        return nodes, names

    try:
        ok = spin_until(ros_executor, lambda: want_nodes <= graph()[0]
                        and want_topics <= graph()[1] and status, 60.0)
        nodes, names = graph()
        assert ok, (sorted(want_nodes - nodes), sorted(want_topics - names), len(status))
        # the names the two nodes themselves publish and subscribe (by node: other tests'
        # participants on the domain, or their not yet expired graph entries, do not count)
        ours = set()
        for name, ns in (('truss_sim', '/robot_a'), ('roller_node', '/robot_a/module_3')):
            for by_node in (probe.get_publisher_names_and_types_by_node,
                            probe.get_subscriber_names_and_types_by_node):
                ours |= {t for t, _ in by_node(name, ns)}
        ours -= {'/rosout', '/parameter_events', '/clock'}     # global by ROS convention
        assert want_topics <= ours, sorted(want_topics - ours)
        assert all(t.startswith('/robot_a/') for t in ours), sorted(ours)
        assert status[-1].agent == 'module_3'
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        ros_executor.remove_node(probe)
        probe.destroy_node()
