"""Transition primitive (sec. 2.7.1): from an arbitrary feasible configuration on a support triangle
into the gait's start pose on that support, every limit met at every knot (checked independently
with truss_kinematics.constraints and own geometry); the planner node prepends it to the first gait
schedule when the measured state is not the start pose."""
import numpy as np
import pytest

from conftest import REPO_ROOT, ROBOTS, spin_until, truss_state_msg
from truss_kinematics.constraints import constraints
from truss_kinematics.isoperimetric import tube_lengths
from truss_kinematics.model import load_robot
from truss_planner.gait import (GaitError, apply_iso2, load_gait, place_start_pose,
                                start_transition,
                                transition_primitive)

GAITS = REPO_ROOT / 'src' / 'truss_planner' / 'config' / 'gaits'
TOL = 1e-6


def _feasible(robot, x, rigid):
    cs = constraints(robot, x, None, rigidity=rigid, jacobian=False)
    return not np.any(cs.g > 0.0)


def _project_tubes(robot, x, free, iters=30):
    """Gauss-Newton least-norm projection of the free vertices onto the tube lengths (own code)."""
    x = x.copy()
    E = robot.edges
    for _ in range(iters):
        D = x[E[:, 0]] - x[E[:, 1]]
        L = np.linalg.norm(D, axis=1)
        U = D / L[:, None]
        r = np.array([L[list(t.edge_ids)].sum() - t.length for t in robot.tubes])
        if np.max(np.abs(r)) < 1e-13:
            break
        J = np.zeros((len(robot.tubes), robot.n, 3))
        for ti, t in enumerate(robot.tubes):
            for e in t.edge_ids:
                J[ti, E[e, 0]] += U[e]
                J[ti, E[e, 1]] -= U[e]
        J[:, ~free] = 0.0
        A = J.reshape(len(robot.tubes), -1)
        x = x - (A.T @ np.linalg.lstsq(A @ A.T, r, rcond=None)[0]).reshape(robot.n, 3)
    return x


def _perturbed_start(robot, prim, seed, scale):
    """A feasible configuration on the start support, away from the start pose (seeded)."""
    rng = np.random.default_rng(seed)
    sup = [int(v) for v in prim.support[0]]
    free = np.ones(robot.n, dtype=bool)
    free[sup] = False
    rigid = bool(prim.info['rigidity'])
    for _ in range(200):
        x = prim.x0.copy()
        x[free] += rng.normal(scale=scale, size=(int(free.sum()), 3))
        if robot.tubes:
            x = _project_tubes(robot, x, free)
        if _feasible(robot, x, rigid) and x[:, 2].min() >= 0.0:
            return x, sup
    raise AssertionError('no feasible perturbed start found')


def _inside(tri, p):
    A = np.array([[tri[1, 0] - tri[0, 0], tri[2, 0] - tri[0, 0]],
                  [tri[1, 1] - tri[0, 1], tri[2, 1] - tri[0, 1]]])
    l1, l2 = np.linalg.solve(A, p - tri[0])
    return min(l1, l2, 1.0 - l1 - l2)


def _check_transition(robot, prim, tr, x_start, sup):
    X = tr.configurations
    assert tr.ok, tr.info
    rigid = bool(prim.info['rigidity'])
    move = float(prim.info['move_max'])
    mass = robot.mass / robot.mass.sum()
    np.testing.assert_allclose(X[0], x_start, atol=1e-12)
    # ends in the start pose: the gait's x0 relabelled and moved rigidly onto the same feet
    np.testing.assert_allclose(X[-1], tr.state.positions(prim.x0), atol=1e-8)
    pi = tr.state.pi
    D0 = np.linalg.norm(prim.x0[:, None] - prim.x0[None], axis=2)
    DN = np.linalg.norm(X[-1][:, None] - X[-1][None], axis=2)
    np.testing.assert_allclose(DN, D0[np.ix_(pi, pi)], atol=1e-8)
    assert {frozenset(map(int, e)) for e in pi[robot.edges]} == {frozenset(map(int, e))
                                                                 for e in robot.edges}
    tri = x_start[sup, :2]
    for k in range(X.shape[0]):
        x = X[k]
        assert list(tr.support[k]) == list(sup)
        np.testing.assert_allclose(x[sup], x_start[sup], atol=1e-12)  # feet never slide (2.31)
        cs = constraints(robot, x, X[k - 1] if k else None, rigidity=rigid, jacobian=False)
        bad = cs.g > TOL
        assert not np.any(bad), f'knot {k}: {list(zip(cs.kind[bad], cs.value[bad], cs.limit[bad]))}'
        assert x[:, 2].min() >= -TOL                                            # ground (2.25)
        assert _inside(tri, (mass @ x)[:2]) >= -1e-7                            # no tip (2.32)
        if k:
            assert np.max(np.linalg.norm(x - X[k - 1], axis=1)) <= move + TOL   # move bound (2.27)
        if robot.tubes:
            np.testing.assert_allclose(tube_lengths(robot, x), [t.length for t in robot.tubes],
                                       atol=1e-6)
    L = np.linalg.norm(X[:, robot.edges[:, 0]] - X[:, robot.edges[:, 1]], axis=2)
    assert tr.cost == pytest.approx(float(np.sum((L[1:] - L[:-1]) ** 2)), rel=1e-9)


@pytest.mark.parametrize('gait,robot_file,scale', [('k5_roll', 'k5.yaml', 0.04),
                                                   ('octahedron_iso_roll', 'octahedron.yaml',
                                                    0.05)])
def test_transition_from_perturbed_start_meets_every_limit(gait, robot_file, scale):
    prim = load_gait(GAITS / f'{gait}.yaml')
    robot = load_robot(ROBOTS / robot_file)
    x, sup = _perturbed_start(robot, prim, seed=7, scale=scale)
    state, target, dist = place_start_pose(prim, x, sup)
    assert dist > 0.01  # really away from it
    tr = transition_primitive(prim, robot, x, sup)
    _check_transition(robot, prim, tr, x, sup)
    assert tr.info['start_distance'] == pytest.approx(dist)


def test_transition_from_relabelled_rotated_start_on_another_triangle():
    """The robot stands elsewhere, rotated and with other vertices as feet: the start pose is
    found on those feet (automorphism + isometry) and the transition reaches it."""
    prim = load_gait(GAITS / 'k5_roll.yaml')
    robot = load_robot(ROBOTS / 'k5.yaml')
    x, _ = _perturbed_start(robot, prim, seed=3, scale=0.04)
    # relabel (K5: any permutation is an automorphism) and move by a rotation + translation
    perm = np.array([3, 4, 0, 1, 2])                  # new vertex i is old vertex perm[i]
    c, s = np.cos(2 * np.pi / 3), np.sin(2 * np.pi / 3)
    G = np.array([[c, -s, 1.5], [s, c, np.sqrt(3) / 2], [0, 0, 1.0]])
    xr = apply_iso2(G, x[perm])
    sup = [int(np.nonzero(perm == v)[0][0]) for v in prim.support[0]]
    tr = transition_primitive(prim, robot, xr, sup)
    _check_transition(robot, prim, tr, xr, sup)


def test_automorphisms_match_the_brute_force_and_the_icosahedral_group():
    """The backtracking search against every vertex permutation (small robots, tubes kept
    onto tubes), and on the 12-vertex icosahedron the order of its full symmetry group, 120
    (its 12! orderings are beyond the brute force)."""
    import itertools

    from truss_planner.gait.transition import _automorphisms

    def brute(edges, n, tubes):
        E = {frozenset(map(int, e)) for e in edges}
        ts = {frozenset(frozenset(map(int, edges[k])) for k in t) for t in tubes}
        out = []
        for p in itertools.permutations(range(n)):
            if {frozenset((p[a], p[b])) for a, b in edges} != E:
                continue
            if ts and {frozenset(frozenset((p[edges[k][0]], p[edges[k][1]])) for k in t)
                       for t in tubes} != ts:
                continue
            out.append(p)
        return out
    for name, count in (('octahedron', 24), ('k5', 120), ('octahedron_lar', 48)):
        robot = load_robot(ROBOTS / f'{name}.yaml')
        tubes = [list(t.edge_ids) for t in (robot.tubes or ())]
        ours = [tuple(int(v) for v in p) for p in _automorphisms(robot.edges, robot.n, tubes)]
        assert ours == brute(robot.edges, robot.n, tubes)
        assert len(ours) == count
    ico = load_robot(ROBOTS / 'icosahedron_lar.yaml')
    found = _automorphisms(ico.edges, ico.n)
    E = {frozenset(map(int, e)) for e in ico.edges}
    assert len(found) == 120 == len({tuple(p) for p in found})
    assert all({frozenset((int(p[a]), int(p[b]))) for a, b in ico.edges} == E for p in found)


def test_in_start_pose_needs_no_transition_and_rejects_bad_feet():
    from truss_planner.grid import TriangularGrid
    prim = load_gait(GAITS / 'k5_roll.yaml')
    robot = load_robot(ROBOTS / 'k5.yaml')
    tri = prim.triangles[0]
    grid = TriangularGrid(float(np.linalg.norm(tri[1] - tri[0])), (-4.0, -4.0, 4.0, 4.0),
                          origin=tri[0])
    state, tr, t = start_transition(prim, robot, prim.x0, prim.support[0], grid)
    assert tr is None and t == grid.triangle_at(tri.mean(axis=0))
    np.testing.assert_allclose(state.positions(prim.x0), prim.x0, atol=1e-9)
    x = prim.x0.copy()
    x[prim.support[0][1], 0] += 0.2  # feet not the triangle
    with pytest.raises(GaitError, match='not the gait .* support triangle'):
        place_start_pose(prim, x, prim.support[0])
    with pytest.raises(GaitError, match='not on the ground'):
        place_start_pose(prim, prim.x0, [0, 1, 3])
    with pytest.raises(GaitError, match='expected 3 distinct vertices'):
        place_start_pose(prim, prim.x0, [0, 0, 1])
    shifted = prim.x0.copy()
    shifted[:, 0] += 0.3  # congruent feet, off the grid
    with pytest.raises(GaitError, match='not on the corners of a grid triangle'):
        start_transition(prim, robot, shifted, prim.support[0], grid)


@pytest.mark.ros
def test_planner_node_prepends_transition_from_measured_state(ros_context, ros_executor):
    prim = load_gait(GAITS / 'k5_roll.yaml')
    robot = load_robot(ROBOTS / 'k5.yaml')
    x, sup = _perturbed_start(robot, prim, seed=11, scale=0.04)
    t = _node_after_first_plan(ros_context, ros_executor, 'transition_test_peer', x, sup)
    try:
        tr = t.node.transition
        assert tr is not None and tr.ok
        m = t.gaits[0]
        X = np.array(m.configurations).reshape(m.n_knots, robot.n, 3)
        S = np.array(m.support).reshape(m.n_knots, 3)
        Kt = tr.configurations.shape[0]
        np.testing.assert_allclose(X[0], x, atol=1e-9)                 # starts where the robot is
        np.testing.assert_allclose(X[:Kt], tr.configurations, atol=1e-9)
        np.testing.assert_allclose(X[Kt - 1], tr.state.positions(prim.x0), atol=1e-8)
        assert np.all(S[:Kt] == np.array(sup)) and min(m.tip_knots) >= Kt - 1
        # the whole schedule, transition included, timed from the actuator limits (the node's
        # default parameters)
        from truss_planner.planner_node import PARAMS
        from truss_planner.retime import SpeedLimits, knot_times
        lim = SpeedLimits(v_max=PARAMS['max_actuator_speed'].default,
                          v_vertex=PARAMS['max_vertex_speed'].default,
                          a_max=PARAMS['max_accel'].default, margin=PARAMS['speed_margin'].default)
        np.testing.assert_allclose(m.times, knot_times(robot, X, lim, list(m.tip_knots)),
                                   rtol=1e-9, atol=1e-9)
        assert np.all(np.diff(m.times) > 0.0)
    finally:
        t.node.destroy_node()
        t.peer.destroy_node()


def test_a_millimetre_from_the_start_pose_is_in_it_but_a_transition_needs_exact_feet():
    """Within start_tolerance (1 cm) of the pose, feet included (a collective that settled a
    millimetre away before its first plan), the robot is in the start pose: no transition and no
    GaitError. Farther away with such feet, the transition (feet held) is refused clearly."""
    from truss_planner.grid import TriangularGrid
    prim = load_gait(GAITS / 'k5_roll.yaml')
    robot = load_robot(ROBOTS / 'k5.yaml')
    tri = prim.triangles[0]
    grid = TriangularGrid(float(np.linalg.norm(tri[1] - tri[0])), (-4.0, -4.0, 4.0, 4.0),
                          origin=tri[0])
    rng = np.random.default_rng(5)
    x = prim.x0 + rng.uniform(-8e-4, 8e-4, prim.x0.shape)
    sup = [int(v) for v in prim.support[0]]
    x[sup, 2] = 0.0
    with pytest.raises(GaitError, match='not the gait'):                     # exact congruence
        place_start_pose(prim, x, sup)
    state, tr, t = start_transition(prim, robot, x, sup, grid, tol=0.01)
    assert tr is None and t == grid.triangle_at(tri.mean(axis=0))
    assert np.max(np.linalg.norm(state.positions(prim.x0) - x, axis=1)) < 0.01
    free = [v for v in range(robot.n) if v not in sup]
    far = x.copy()
    far[free[0], 2] += 0.05  # 5 cm off: a transition
    with pytest.raises(GaitError, match='not the gait'):
        start_transition(prim, robot, far, sup, grid, tol=0.01)

def _node_after_first_plan(ros_context, ros_executor, name, x=None, sup=None, wait_gait=True):
    """A K5 gait-mode planner node that has published its first schedule from the state ``x`` on
    ``sup`` (default: the gait's start pose), and a peer with the publishers the tests need;
    returns a namespace of both."""
    from types import SimpleNamespace

    from geometry_msgs.msg import PointStamped
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from truss_msgs.msg import GaitSchedule, TaskCommand, TipEvent, TrussState
    from truss_planner.planner_node import PlannerNode
    from truss_util.qos import QOS_COMMAND, QOS_EVENTS, QOS_STATE
    t = SimpleNamespace(prim=load_gait(GAITS / 'k5_roll.yaml'),
                        robot=load_robot(ROBOTS / 'k5.yaml'),
                        gaits=[], tasks=[])
    params = dict(robot='k5', mode='gait', gait='k5_roll', period=0.05,
                  bounds=[-4.0, -4.0, 4.0, 4.0])
    t.node = PlannerNode(context=ros_context,
                         parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    t.peer = Node(name, context=ros_context)
    ros_executor.add_node(t.node)
    ros_executor.add_node(t.peer)
    t.peer.create_subscription(GaitSchedule, '/planner/gait', t.gaits.append, QOS_EVENTS)
    t.peer.create_subscription(TaskCommand, '/planner/task', t.tasks.append, QOS_COMMAND)
    t.pub_state = t.peer.create_publisher(TrussState, '/truss/state', QOS_STATE)
    pub_goal = t.peer.create_publisher(PointStamped, '/planner/goal', QOS_COMMAND)
    t.pub_tip = t.peer.create_publisher(TipEvent, '/truss/tip_events', QOS_EVENTS)
    assert spin_until(ros_executor, lambda: pub_goal.get_subscription_count() > 0
                      and t.pub_state.get_subscription_count() > 0
                      and t.pub_tip.get_subscription_count() > 0, 10.0)
    in_pose = x is None
    t.start_sup = [int(v) for v in (t.prim.support[0] if sup is None else sup)]
    t.pub_state.publish(truss_state_msg(t.robot, t.prim.x0 if in_pose else x, t.start_sup))
    assert spin_until(ros_executor, lambda: t.node.session.x is not None, 10.0)
    g = PointStamped()
    g.header.frame_id = 'world'
    g.point.x, g.point.y = 2.0, 0.5
    pub_goal.publish(g)
    if not wait_gait:
        return t
    assert spin_until(ros_executor, lambda: t.gaits, 30.0)
    if in_pose:
        assert t.node.transition is None                                # started in the pose
    t.planned = t.node.session.plan.supports_planned
    return t


def _tip_onto(t, ros_executor, x, sup):
    """Publish an unplanned tip onto ``sup``, then the state ``x`` on it."""
    from truss_msgs.msg import TipEvent
    assert tuple(sorted(sup)) != t.planned[0]                           # an unplanned tip
    tip = TipEvent()
    tip.old_support, tip.new_support = t.start_sup, [int(v) for v in sup]
    t.pub_tip.publish(tip)
    assert spin_until(ros_executor, lambda: t.node.session.needs_alignment, 10.0)
    assert len(t.gaits) == 1                                # no schedule from the stale placement
    t.pub_state.publish(truss_state_msg(t.robot, x, sup))


@pytest.mark.ros
def test_planner_node_replans_with_a_transition_after_an_unplanned_tip(ros_context, ros_executor):
    """A tip onto a support the schedule did not plan: once a state on that support arrives, the
    node publishes a new schedule that starts at the measured shape with a transition into the
    start pose on the new feet (checked knot by knot against the transition's own limits)."""
    t = _node_after_first_plan(ros_context, ros_executor, 'replan_test_peer')
    prim, robot = t.prim, t.robot
    try:
        # the body ends up elsewhere: relabelled, rotated onto another grid triangle, perturbed
        x, _ = _perturbed_start(robot, prim, seed=3, scale=0.04)
        perm = np.array([3, 4, 0, 1, 2])
        c, s = np.cos(2 * np.pi / 3), np.sin(2 * np.pi / 3)
        xr = apply_iso2(np.array([[c, -s, 1.5], [s, c, np.sqrt(3) / 2], [0, 0, 1.0]]), x[perm])
        sup = [int(np.nonzero(perm == v)[0][0]) for v in prim.support[0]]
        _tip_onto(t, ros_executor, xr, sup)
        assert spin_until(ros_executor, lambda: len(t.gaits) >= 2, 60.0)
        tr = t.node.transition
        assert tr is not None
        _check_transition(robot, prim, tr, xr, sup)
        m = t.gaits[1]
        X = np.array(m.configurations).reshape(m.n_knots, robot.n, 3)
        Kt = tr.configurations.shape[0]
        np.testing.assert_allclose(X[0], xr, atol=1e-9)                  # starts where the robot is
        np.testing.assert_allclose(X[:Kt], tr.configurations, atol=1e-9)
        assert min(m.tip_knots) >= Kt - 1
        assert any(line.startswith('replan: tipped onto') for line in t.node.session.log)
    finally:
        t.node.destroy_node()
        t.peer.destroy_node()


@pytest.mark.ros
def test_planner_node_holds_when_the_gait_does_not_fit_the_feet_after_a_tip(ros_context,
                                                                             ros_executor):
    """After an unplanned tip onto feet that are not a grid triangle of the gait, the node holds
    and drops its goals instead of publishing a schedule from the old placement."""
    from truss_msgs.msg import TaskCommand
    t = _node_after_first_plan(ros_context, ros_executor, 'replan_hold_peer')
    try:
        perm = np.array([3, 4, 0, 1, 2])
        x = t.prim.x0[perm].copy()
        x[:, 0] += 0.3  # congruent feet, off the grid
        sup = [int(np.nonzero(perm == v)[0][0]) for v in t.prim.support[0]]
        _tip_onto(t, ros_executor, x, sup)
        assert spin_until(ros_executor, lambda: any(m.kind == TaskCommand.KIND_HOLD
                                                    for m in t.tasks), 10.0)
        assert not t.node.session.goals and len(t.gaits) == 1
    finally:
        t.node.destroy_node()
        t.peer.destroy_node()


@pytest.mark.parametrize('robot_name, gait_name', [('k5', 'k5_roll'),
                                                   ('octahedron', 'octahedron_iso_roll')])
def test_a_start_pose_off_the_grid_by_millimetres_plans_its_moves(robot_name, gait_name):
    """The placement start_transition accepts within start_tolerance has its feet a few mm off the
    grid corners; the session plans every A* move from it (the demo's planner died here with
    'cannot make the requested move'), the schedule starting where the robot is and keeping that
    offset rigidly: each knot is the exactly placed schedule moved by the start
    placement's error."""
    from truss_planner.grid import TriangularGrid
    from truss_planner.session import PlannerSession
    prim = load_gait(GAITS / f'{gait_name}.yaml')
    robot = load_robot(ROBOTS / f'{robot_name}.yaml')
    tri = prim.triangles[0]
    bounds = (-6.0, -6.0, 6.0, 6.0)
    grid = TriangularGrid(float(np.linalg.norm(tri[1] - tri[0])), bounds, origin=tri[0])
    c, s_ = np.cos(2e-3), np.sin(2e-3)                                   # 2 mrad, (4, -3) mm
    x = prim.x0 @ np.array([[c, s_, 0.0], [-s_, c, 0.0], [0.0, 0.0, 1.0]]) + [0.004, -0.003, 0.0]
    sup = [int(v) for v in prim.support[0]]
    state, tr, t = start_transition(prim, robot, x, sup, grid, tol=0.01)
    assert tr is None and t == grid.triangle_at(tri.mean(axis=0))
    exact = PlannerSession(robot, 'gait', bounds=bounds, gait=prim)
    off = PlannerSession(robot, 'gait', bounds=bounds, gait=prim)
    off.grid_state, off.current_tri = state, t
    for s in (exact, off):
        ok, why = s.add_goal([3.0, 1.2])
        assert ok, why
    plans = [s.tick() for s in (exact, off)]
    assert all(p is not None and p.kind == 'gait' for p in plans)
    X_exact, X_off = plans[0].plan.configurations, plans[1].plan.configurations
    assert X_off.shape == X_exact.shape and len(plans[1].plan.supports_planned) >= 3
    np.testing.assert_allclose(X_off[0], x, atol=1e-9)                  # starts where the robot is
    err = X_off - X_exact
    assert np.max(np.linalg.norm(err, axis=2)) < 0.02                  # the offset does not grow
    np.testing.assert_array_equal(plans[1].plan.support, plans[0].plan.support)
    # the off placement is not the exact one (the test would pass trivially otherwise)
    assert np.max(np.linalg.norm(err[0], axis=1)) > 1e-3


@pytest.mark.ros
def test_planner_node_holds_and_lives_when_a_move_cannot_be_made(ros_context, ros_executor,
                                                                  monkeypatch):
    """A GaitError while planning in a tick (here forced at the edge: apply_primitive raises) used
    to end the node (exit 2, the demo's 'process died: truss_planner'); it now holds, drops the
    goal, says why, and plans the next goal."""
    import truss_planner.gait as gait_mod
    from truss_msgs.msg import TaskCommand
    real = gait_mod.apply_primitive

    def refuse(prim, *args, **kwargs):
        raise gait_mod.GaitError(f'primitive {prim.name} cannot make the requested move from '
                                 'this state')
    monkeypatch.setattr(gait_mod, 'apply_primitive', refuse)
    t = _node_after_first_plan(ros_context, ros_executor, 'move_error_peer', wait_gait=False)
    try:
        assert spin_until(ros_executor, lambda: any(m.kind == TaskCommand.KIND_HOLD
                                                    for m in t.tasks), 10.0)
        assert not t.node.session.goals and not t.gaits and t.node.session.plan is None
        monkeypatch.setattr(gait_mod, 'apply_primitive', real)
        t.node._add_goal([2.0, 0.5], 'test')
        assert spin_until(ros_executor, lambda: t.gaits, 30.0)  # alive: the next goal plans
    finally:
        t.node.destroy_node()
        t.peer.destroy_node()
