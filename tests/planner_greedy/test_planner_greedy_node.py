"""The truss_planner node in-process: greedy centre-of-mass commands, refused goals with a reason,
replanning on deviation, gait schedules from A* (private rclpy context, spin_until)."""
import numpy as np
import pytest

from conftest import ROBOTS, spin_until, truss_state_msg

pytestmark = pytest.mark.ros


def _goal(x, y, frame='world'):
    from geometry_msgs.msg import PointStamped
    m = PointStamped()
    m.header.frame_id = frame
    m.point.x, m.point.y = float(x), float(y)
    return m


def _make(ros_context, ros_executor, **params):
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from truss_planner.planner_node import PlannerNode
    node = PlannerNode(context=ros_context, parameter_overrides=[Parameter(k, value=v)
                                                                 for k, v in params.items()])
    peer = Node('planner_test_peer', context=ros_context)
    ros_executor.add_node(node)
    ros_executor.add_node(peer)
    return node, peer


def test_greedy_mode_commands_refuses_and_replans(ros_context, ros_executor):
    from truss_kinematics.model import load_robot
    from truss_msgs.msg import TaskCommand, TrussState
    from geometry_msgs.msg import PointStamped
    from truss_util.qos import QOS_COMMAND, QOS_STATE
    robot = load_robot(ROBOTS / 'k5.yaml')
    node, peer = _make(ros_context, ros_executor, robot='k5', mode='greedy', objective='2.29',
                       com_step=0.01, greedy_output='com_velocity',
                       period=0.05, bounds=[-3.0, -3.0, 3.0, 3.0], obstacles=[1.0, 1.0, 2.0, 2.0])
    tasks = []
    peer.create_subscription(TaskCommand, '/planner/task', tasks.append, QOS_COMMAND)
    pub_state = peer.create_publisher(TrussState, '/truss/state', QOS_STATE)
    pub_goal = peer.create_publisher(PointStamped, '/planner/goal', QOS_COMMAND)
    assert spin_until(ros_executor, lambda: pub_goal.get_subscription_count() > 0
                      and pub_state.get_subscription_count() > 0, 10.0)
    # refused: outside the grid, inside an obstacle, wrong frame
    pub_goal.publish(_goal(10.0, 0.0))
    pub_goal.publish(_goal(1.5, 1.5))
    pub_goal.publish(_goal(0.5, 0.0, frame='map'))
    assert spin_until(ros_executor, lambda: len(node.refused) >= 2 and node.rejections, 10.0)
    assert 'outside the grid bounds' in node.refused[0]
    assert 'inside the obstacle' in node.refused[1]
    assert "frame_id 'map'" in node.rejections[0][1]
    # accepted goal: a centre-of-mass velocity towards +x of com_step / period
    pub_state.publish(truss_state_msg(robot, robot.x0, robot.support))
    pub_goal.publish(_goal(0.3, 0.0))
    assert spin_until(ros_executor, lambda: any(t.kind == TaskCommand.KIND_COM_VELOCITY
                                                for t in tasks), 20.0)
    t = next(t for t in tasks if t.kind == TaskCommand.KIND_COM_VELOCITY)
    v = np.array([t.value.x, t.value.y, t.value.z])
    np.testing.assert_allclose(v, [0.01 / 0.05, 0.0, 0.0], atol=1e-9)
    assert t.duration == pytest.approx(0.05) and t.target == -1
    # the measured centre of mass jumps away from the commanded one: replan is logged
    x = robot.x0.copy()
    x[:, 1] += 0.3
    pub_state.publish(truss_state_msg(robot, x, robot.support))
    assert spin_until(ros_executor, lambda: node.session.replans >= 1, 10.0)
    assert any(line.startswith('replan: deviation') for line in node.session.log)
    # a malformed state is rejected with the topic named
    bad = truss_state_msg(robot, robot.x0, robot.support)
    bad.positions = bad.positions[:-1]
    pub_state.publish(bad)
    assert spin_until(ros_executor, lambda: any(r[0] == '/truss/state' for r in node.rejections),
                      10.0)
    node.destroy_node()
    peer.destroy_node()


def test_greedy_mode_publishes_a_horizon_schedule_from_the_measured_state(ros_context,
                                                                          ros_executor):
    from geometry_msgs.msg import PointStamped
    from truss_msgs.msg import GaitSchedule, TrussState
    from truss_kinematics.model import load_robot
    from truss_planner.greedy.rows import constraint_report
    from truss_util.qos import QOS_COMMAND, QOS_EVENTS, QOS_STATE
    robot = load_robot(ROBOTS / 'octahedron.yaml')
    node, peer = _make(ros_context, ros_executor, robot=str(ROBOTS / 'octahedron.yaml'),
                       mode='greedy', com_step=0.01, horizon=25, margin_rigidity=0.005)
    gaits = []
    peer.create_subscription(GaitSchedule, '/planner/gait', gaits.append, QOS_EVENTS)
    pub_state = peer.create_publisher(TrussState, '/truss/state', QOS_STATE)
    pub_goal = peer.create_publisher(PointStamped, '/planner/goal', QOS_COMMAND)
    assert spin_until(ros_executor, lambda: pub_goal.get_subscription_count() > 0
                      and pub_state.get_subscription_count() > 0, 10.0)
    pub_state.publish(truss_state_msg(robot, robot.x0, robot.support))
    assert spin_until(ros_executor, lambda: node.session.x is not None, 10.0)
    pub_goal.publish(_goal(1.0, 0.0))
    assert spin_until(ros_executor, lambda: gaits, 20.0)
    g = gaits[0]
    K = len(g.times)
    X = np.array(g.configurations).reshape(K, robot.n, 3)
    np.testing.assert_allclose(X[0], robot.x0, atol=1e-12)       # from the measured state
    assert 1 < K <= 26 and np.all(np.diff(g.times) > 0.0)
    for x in X:                      # every knot inside the limits by the planning margin
        rep = constraint_report(robot, x, None, robot.support)
        assert rep['max_violation'] == 0.0
        assert rep['rigidity_index'] >= robot.limits.rigidity_index_min + 0.005 - 1e-7
    node.destroy_node()
    peer.destroy_node()


def test_gait_mode_publishes_schedule_and_refuses_blocked_goal(ros_context, ros_executor):
    from truss_msgs.msg import GaitSchedule
    from geometry_msgs.msg import PointStamped
    from truss_util.qos import QOS_COMMAND, QOS_EVENTS
    node, peer = _make(ros_context, ros_executor, robot='k5', mode='gait', gait='k5_roll',
                       period=0.1,
                       bounds=[-4.0, -4.0, 4.0, 4.0], obstacles=[-4.0, 2.0, 4.0, 4.0])
    gaits = []
    peer.create_subscription(GaitSchedule, '/planner/gait', gaits.append, QOS_EVENTS)
    pub_goal = peer.create_publisher(PointStamped, '/planner/goal', QOS_COMMAND)
    assert spin_until(ros_executor, lambda: pub_goal.get_subscription_count() > 0, 10.0)
    pub_goal.publish(_goal(0.0, 3.0))                    # inside the obstacle band
    assert spin_until(ros_executor, lambda: node.refused, 10.0)
    assert 'obstacle' in node.refused[0] or 'blocked' in node.refused[0]
    pub_goal.publish(_goal(2.0, 0.5))
    assert spin_until(ros_executor, lambda: gaits, 20.0)
    g = gaits[0]
    assert g.name == 'k5_roll' and g.dim == 3 and g.n_vertices == 5
    assert len(g.configurations) == g.n_knots * 5 * 3 and len(g.times) == g.n_knots
    assert len(g.support) == 3 * g.n_knots and len(g.tip_knots) >= 1
    X = np.array(g.configurations).reshape(g.n_knots, 5, 3)
    assert np.all(np.isfinite(X)) and X[:, :, 2].min() > -1e-6
    tri = node.session.grid.triangle_at([2.0, 0.5])
    sup_end = X[-1][np.array(g.support[-3:])]
    # ends on the goal triangle
    assert node.session.grid.triangle_at(sup_end[:, :2].mean(axis=0)) == tri
    node.destroy_node()
    peer.destroy_node()


def test_gait_session_correspondence_and_tip_replan():
    """Pure session: the schedule's node correspondence maps the end shape onto the start shape
    placed on the goal triangle; an unexpected tip triggers an A* replan."""
    from truss_kinematics.model import load_robot
    from truss_planner.gait import gait_dir, load_gait
    from truss_planner.session import PlannerSession
    robot = load_robot(ROBOTS / 'k5.yaml')
    prim = load_gait(gait_dir() / 'k5_roll.yaml')
    s = PlannerSession(robot, 'gait', bounds=(-4.0, -4.0, 4.0, 4.0), gait=prim)
    ok, why = s.add_goal([1.5, 0.8])
    assert ok, why
    cmd = s.tick()
    assert cmd.kind == 'gait'
    plan = cmd.plan
    X = plan.configurations
    corr = plan.node_correspondence
    # the end configuration is the start configuration (relabelled) moved rigidly in the plane:
    # equal pairwise distances under the correspondence
    D0 = np.linalg.norm(X[0][:, None] - X[0][None], axis=2)
    D1 = np.linalg.norm(X[-1][:, None] - X[-1][None], axis=2)
    np.testing.assert_allclose(D1, D0[np.ix_(corr, corr)], atol=1e-6)
    assert len(plan.tip_knots) == len(plan.supports_planned) >= 1
    wrong = tuple(sorted(set(range(robot.n)) - set(plan.supports_planned[0])))[:3]
    s.x = X[plan.tip_knots[0] + 1]
    s.on_tip(wrong)
    assert s.replans == 1
    assert any(line.startswith('replan: tipped onto') for line in s.log)
    assert s.needs_alignment and s.tip_support == tuple(sorted(wrong)) and s.plan is None
    # the next tick broadcasts the replanned schedule (it used to be planned and never returned)
    cmd2 = s.tick()
    assert cmd2 is not None and cmd2.kind == 'gait' and cmd2.plan is s.plan
    assert cmd2.plan is not plan
