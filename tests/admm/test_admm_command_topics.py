"""The command topics of both agent nodes are owner-filtered (admm_node.command_topics over
admm_node.owned_topics; one node in-process, private context): with ``teleop_publishers`` set to
one node, another node's cmd_vel is dropped and counted while the named node's is obeyed; a
stranger's gait is dropped under the default ``command_publishers`` and accepted with the opt-out
``['*']``; bad lists end the node with the parameter named."""
import numpy as np
import pytest

from conftest import ROBOTS, spin_until

pytestmark = pytest.mark.ros

KINDS = {   # node kind -> (module, class, namespace, parameters)
    'roller': ('roller_node.roller_node', 'RollerNode', 'module_3',
               {'robot_file': str(ROBOTS / 'octahedron.yaml'), 'module_id': 3}),
    'vertex': ('admm_node.vertex_agent_node', 'VertexAgentNode', 'vertex_3',
               {'robot': str(ROBOTS / 'octahedron_lar.yaml'), 'vertex': 3}),
}


def _agent(ros_context, kind, **params):
    import importlib
    from rclpy.parameter import Parameter
    module, cls, ns, base = KINDS[kind]
    node_cls = getattr(importlib.import_module(module), cls)
    return node_cls(namespace=ns, context=ros_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in {**base, **params}.items()])


def _twist(vx):
    from geometry_msgs.msg import Twist
    m = Twist()
    m.linear.x = vx
    return m


@pytest.mark.parametrize('kind', sorted(KINDS))
def test_teleop_from_the_named_node_only(ros_context, ros_executor, kind):
    """``teleop_publishers: ['teleop_keyboard']``: five Twists (0.07 m/s) from a node
    ``intruder`` are dropped (dropped count 5, the graph names the node), no teleop command is
    held; one Twist (0.05 m/s) from ``/teleop_keyboard`` is held."""
    from rclpy.node import Node
    from geometry_msgs.msg import Twist
    from truss_util.qos import QOS_COMMAND
    agent = _agent(ros_context, kind, teleop_publishers=['teleop_keyboard'])
    ok, other = Node('teleop_keyboard', context=ros_context), Node('intruder', context=ros_context)
    topic = agent.commands.cmd_vel_topic
    assert topic == f'/{KINDS[kind][2]}/cmd_vel'
    pub_ok, pub_other = (n.create_publisher(Twist, topic, QOS_COMMAND) for n in (ok, other))
    ros_executor.add_node(agent)
    try:
        assert spin_until(ros_executor, lambda: pub_ok.get_subscription_count() == 1
                          and pub_other.get_subscription_count() == 1, 10.0)
        for _ in range(5):
            pub_other.publish(_twist(0.07))
        owned = agent.owned_topics
        assert spin_until(ros_executor, lambda: owned.dropped == 5, 10.0), owned.dropped
        assert agent.cmds.teleop is None
        foreign = owned.filter.foreign_publishers()
        assert list(foreign) == [topic] and list(foreign[topic].values()) == [5]
        gid = next(iter(foreign[topic]))
        assert owned.filter.node_of(topic, gid) == '/intruder'
        text = owned.foreign_text(topic, gid, 'agent', 'parameter teleop_publishers')
        assert (f'dropped a message on {topic} from publisher {gid.hex()} (node /intruder), '
                'which the ROS graph does not attribute to /teleop_keyboard (parameter '
                'teleop_publishers) (5 foreign messages dropped so far)') in text
        pub_ok.publish(_twist(0.05))
        assert spin_until(ros_executor, lambda: agent.cmds.teleop is not None, 10.0)
        np.testing.assert_allclose(agent.cmds.teleop, [0.05, 0.0, 0.0])
        assert owned.dropped == 5
    finally:
        ros_executor.remove_node(agent)
        for n in (agent, ok, other):
            n.destroy_node()


def _gait_msg(robot, seq):
    from truss_msgs.msg import GaitSchedule
    g = GaitSchedule()
    g.header.frame_id = 'world'
    g.name = 'still'
    g.sequence = seq
    g.dim, g.n_vertices, g.n_knots = robot.dim, robot.n, 2
    g.configurations = np.concatenate([robot.x0.reshape(-1)] * 2).tolist()
    g.times = [0.0, 5.0]
    g.support_size = 3
    g.support = [int(v) for v in robot.support] * 2
    return g


def _held_gait(agent):
    """The sequence of the gait schedule the agent holds (None: none)."""
    return None if agent.cmds.gait is None else agent.cmds.gait.sequence


@pytest.mark.parametrize('kind', sorted(KINDS))
@pytest.mark.parametrize('command_publishers', [None, ['*']])
def test_a_strangers_gait_is_dropped_unless_anyone_may_command(ros_context, ros_executor, kind,
                                                               command_publishers):
    """A gait schedule from a node ``intruder`` and then one from ``/truss_planner``: with the
    default ``command_publishers`` the first is dropped (dropped count 1) and the planner's is
    held; with ``['*']`` both are held (the stranger's first) and nothing is dropped."""
    from rclpy.node import Node
    from truss_msgs.msg import GaitSchedule
    from truss_util.qos import QOS_EVENTS
    params = {} if command_publishers is None else {'command_publishers': command_publishers}
    agent = _agent(ros_context, kind, **params)
    planner, other = Node('truss_planner', context=ros_context), Node('intruder',
                                                                       context=ros_context)
    topic = agent.commands.gait_topic
    assert topic == '/planner/gait'
    pub_planner, pub_other = (n.create_publisher(GaitSchedule, topic, QOS_EVENTS)
                              for n in (planner, other))
    ros_executor.add_node(agent)
    try:
        assert spin_until(ros_executor, lambda: pub_planner.get_subscription_count() == 1
                          and pub_other.get_subscription_count() == 1, 10.0)
        pub_other.publish(_gait_msg(agent.robot, 1))
        if command_publishers is None:
            assert spin_until(ros_executor, lambda: agent.owned_topics.dropped == 1, 10.0)
            assert agent.cmds.gait is None
        else:
            assert spin_until(ros_executor, lambda: _held_gait(agent) == 1, 10.0)
            assert agent.cmds.gait.sequence == 1
        pub_planner.publish(_gait_msg(agent.robot, 2))
        assert spin_until(ros_executor, lambda: _held_gait(agent) == 2, 10.0)
        assert agent.cmds.gait.sequence == 2 and agent.cmds.gait.name == 'still'
        assert agent.owned_topics.dropped == (1 if command_publishers is None else 0)
    finally:
        ros_executor.remove_node(agent)
        for n in (agent, planner, other):
            n.destroy_node()


@pytest.mark.parametrize('kind', sorted(KINDS))
@pytest.mark.parametrize('param, value, match', [
    ('command_publishers', ['planner-1'],
     "parameter command_publishers: 'planner-1': not a valid ROS 2 node name"),
    ('command_publishers', 'truss_planner',
     "parameter command_publishers: expected a string array, got 'truss_planner' \\(a string\\)"),
    ('teleop_publishers', ['*', 'teleop_keyboard'],
     "parameter teleop_publishers: '\\*' accepts every publisher and cannot be combined"),
    ('teleop_publishers', ['lab//teleop'],
     "parameter teleop_publishers: 'lab//teleop': not a valid ROS 2 node name"),
])
def test_bad_publisher_parameters_end_the_node(ros_context, kind, param, value, match):
    with pytest.raises(ValueError, match=match):
        _agent(ros_context, kind, **{param: value})


def test_relative_names_resolve_in_the_collective_namespace(ros_context):
    """An agent in ``/lab/module_3`` takes commands from ``/lab/truss_planner`` by default and
    teleop from ``/lab/teleop_keyboard`` and ``/site/joystick``."""
    import importlib
    from rclpy.parameter import Parameter
    from admm_node.owner_filter import Owner
    RollerNode = importlib.import_module('roller_node.roller_node').RollerNode
    node = RollerNode(namespace='/lab/module_3', context=ros_context, parameter_overrides=[
        Parameter('robot_file', value=str(ROBOTS / 'octahedron.yaml')),
        Parameter('module_id', value=3),
        Parameter('teleop_publishers', value=['teleop_keyboard', '/site/joystick'])])
    try:
        c = node.commands
        assert (c.task_topic, c.gait_topic, c.cmd_vel_topic) == \
            ('/lab/planner/task', '/lab/planner/gait', '/lab/module_3/cmd_vel')
        assert c.planner_owners == (Owner('/lab', 'truss_planner'),)
        assert c.teleop_owners == (Owner('/lab', 'teleop_keyboard'), Owner('/site', 'joystick'))
        assert c.describe() == ('commands from /lab/truss_planner, teleop from '
                                '/lab/teleop_keyboard, /site/joystick')
        filtered = node.owned_topics.filter.topics
        assert {'/lab/planner/task', '/lab/planner/gait', '/lab/module_3/cmd_vel'} <= set(filtered)
        assert filtered['/lab/planner/task'].owners == (Owner('/lab', 'truss_planner'),)
    finally:
        node.destroy_node()
