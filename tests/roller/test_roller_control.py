"""The roller modules' distributed estimation + control (in-process, pure): every distributed
result is checked against the centralised solve of the same problem."""
import numpy as np
import pytest

from admm_node.consensus import AdmmParams
from roller_node.agent import AgentSettings, ModuleAgent
from roller_node.control_problem import ControlSettings, VertexCommand, control_problem, module_rate
from roller_node.cycle import CycleMachine
from truss_kinematics.isoperimetric import J_theta, module_rates, tube_length_rows
from truss_kinematics.model import load_robot
from truss_kinematics.rigidity import rigidity_matrix

from roller_testkit import exact_measurement, run_network_cycle

P = AdmmParams(alpha_p=0.3, alpha_r=3.0)


def _centralised(problems):
    """min sum ||D_i x + f_i||^2 s.t. stacked A_i x = b_i (KKT, least squares for redundancy)."""
    D = np.vstack([p.D for p in problems])
    f = np.concatenate([p.f for p in problems])
    A = np.vstack([p.A for p in problems])
    b = np.concatenate([p.b for p in problems])
    nv = D.shape[1]
    K = np.block([[2 * D.T @ D, A.T], [A, np.zeros((len(A), len(A)))]])
    return np.linalg.lstsq(K, np.concatenate([-2 * D.T @ f, b]), rcond=None)[0][:nv]


def _agents(robot, est=4, ctrl=12, agreement=False):
    s = AgentSettings(est_iterations=est, ctrl_iterations=ctrl, est=P, ctrl=P, agreement=agreement)
    return [ModuleAgent(robot, i, s) for i in range(robot.n_modules)]


def _run(agents, robot, x, commands, k_est, k_ctrl):
    X = np.array([a.begin_estimation(exact_measurement(robot, i, x)) for i, a in enumerate(agents)])
    for _ in range(k_est):
        X = np.array([a.estimation_step(X[list(a.neighbours)]) for a in agents])
    X = np.array([a.begin_control(commands.get(i, ())) for i, a in enumerate(agents)])
    for _ in range(k_ctrl):
        X = np.array([a.control_step(X[list(a.neighbours)]) for a in agents])
    return X


@pytest.mark.parametrize('robot_name,vertex,teleop_module',
                         [('octahedron', 3, 3), ('octahedron', 5, 7),
                                                             ('single_tube_2d', 4, 4)])
def test_teleop_known_to_one_module_matches_centralised(robot_name, vertex, teleop_module):
    robot = load_robot(robot_name)
    assert robot.modules[teleop_module].vertex == vertex
    agents = _agents(robot)
    v = np.zeros(robot.dim)
    v[0] = 0.05
    cmds = {teleop_module: [VertexCommand('teleop', vertex, v)]}
    X = _run(agents, robot, robot.x0, cmds, 300, 1500)
    # estimation converged to the true shape (noise-free relative positions + foot anchors)
    for a in agents:
        np.testing.assert_allclose(a.x_hat, robot.x0, atol=1e-9)
    sol = _centralised([a.ctrl.problem for a in agents])
    assert np.abs(X - sol).max() < 1e-6          # every agent's copy = centralised solution
    x_dot = sol.reshape(robot.n, robot.dim)
    np.testing.assert_allclose(x_dot[vertex], v, atol=1e-9)                 # the command is obeyed
    np.testing.assert_allclose(x_dot[list(robot.support)], 0.0, atol=1e-9)  # feet stay put
    np.testing.assert_allclose(tube_length_rows(robot, robot.x0) @ sol, 0.0, atol=1e-9)
    # the roller rates: own conversion == least squares of B_a^T s_dot = R x_dot (truss_kinematics)
    s_dot = np.array([module_rate(robot, m, robot.x0, x_dot) for m in robot.active_modules])
    np.testing.assert_allclose(s_dot, module_rates(robot, robot.x0, sol), atol=1e-9)
    # and the forward kinematics of eq. 3.15 give back the agreed motion
    np.testing.assert_allclose(J_theta(robot, robot.x0) @ s_dot, sol, atol=1e-8)


def test_com_velocity_command_matches_centralised():
    robot = load_robot('octahedron')
    agents = _agents(robot)
    vc = np.array([0.01, 0.005, 0.0])
    cmds = {i: [VertexCommand('com', -1, vc)] for i in range(robot.n_modules)}   # broadcast
    X = _run(agents, robot, robot.x0, cmds, 300, 1500)
    sol = _centralised([a.ctrl.problem for a in agents])
    assert np.abs(X - sol).max() < 1e-6
    m = robot.mass / robot.mass.sum()
    np.testing.assert_allclose(m @ sol.reshape(robot.n, 3), vc, atol=1e-9)


def test_estimate_anchored_at_feet_with_noisy_measurements_matches_centralised():
    robot = load_robot('octahedron')
    rng = np.random.default_rng(3)
    agents = _agents(robot)
    x = robot.x0
    meas = []
    for i in range(robot.n_modules):
        m = exact_measurement(robot, i, x)
        meas.append(m.__class__(m.stamp, m.encoder, m.neighbour_vertices,
                                m.relative_positions
                                + 0.01 * rng.standard_normal(m.relative_positions.shape),
                                m.contact))
    X = np.array([a.begin_estimation(meas[i]) for i, a in enumerate(agents)])
    for _ in range(1500):
        X = np.array([a.estimation_step(X[list(a.neighbours)]) for a in agents])
    sol = _centralised([a.est.problem for a in agents])
    assert np.abs(X - sol).max() < 1e-6
    est = sol.reshape(robot.n, 3)
    # anchors (one-foot mode): every foot's height, the lowest-index foot's whole position
    np.testing.assert_allclose(est[list(robot.support), 2], 0.0, atol=1e-9)
    f0 = min(robot.support)
    np.testing.assert_allclose(est[f0], x[f0], atol=1e-9)
    assert np.abs(est - x).max() < 0.03        # noise 0.01 m per coordinate


def test_tube_row_has_one_holder_per_tube():
    robot = load_robot('octahedron')
    labels = [control_problem(robot, i, robot.x0, False).labels for i in range(robot.n_modules)]
    holders = [i for i, lab in enumerate(labels) if any(l.startswith('tube') for l in lab)]
    assert holders == list(robot.passive_modules)


def test_barrier_row_near_length_limit_is_respected():
    """An edge 0.05 m below length_max: the modules holding it add J_g x_dot <= -gamma (g + b)
    (b: the 5 mm buffer), and the agreed motion respects it while a teleop command pushes the
    edge longer."""
    robot = load_robot('single_tube_2d')
    from dataclasses import replace
    L = np.linalg.norm(robot.x0[robot.edges[:, 0]] - robot.x0[robot.edges[:, 1]], axis=1)
    # pretend edge 8 (3-4) is close to its maximum
    lim = replace(robot.limits, length_max=float(L[8]) + 0.05)
    robot2 = replace(robot, limits=lim)
    cs = ControlSettings(gamma=2.0)
    # one holder: the lowest-id module sensing edge 8 (the module at its first stop)
    sensing = [i for i in range(robot2.n_modules) if 8 in robot2.module_edge_ids(i)]
    holders = [i for i in range(robot2.n_modules)
               if 'length_max[8]' in control_problem(robot2, i, robot2.x0, False, (),
                                                     settings=cs).labels]
    assert len(sensing) == 2 and holders == [min(sensing)], (sensing, holders)
    s = AgentSettings(est_iterations=0, ctrl_iterations=1, ctrl=P, control=cs)
    agents = [ModuleAgent(robot2, i, s) for i in range(robot2.n_modules)]
    v = np.array([0.0, 0.1])       # vertex 4 straight up: lengthens edges 3-4 and 5-4
    X = _run(agents, robot2, robot2.x0, {4: [VertexCommand('teleop', 4, v)]}, 300, 3000)
    x_dot = X.mean(axis=0)
    R = rigidity_matrix(robot2.x0, robot2.edges)
    g = L[8] ** 2 - lim.length_max ** 2
    J = 2 * L[8] * R[8]
    b = 2 * L[8] * cs.buffer_length             # aims 5 mm inside the limit
    assert J @ x_dot <= -cs.gamma * (g + b) + 1e-6
    assert R[8] @ x_dot > 0.0                        # the command does lengthen the edge
    assert np.abs(X - x_dot).max() < 1e-4       # still agreed


@pytest.mark.parametrize('agreement', [False, True])
def test_network_cycles_warm_start_agree_and_track(agreement):
    """Full cycles through CycleMachine with random message order. Plain ADMM: after the
    transient of a new command the agents agree within 1e-3 m/s at the end of every cycle. With
    the agreement rounds: every cycle ends with the same vector on every module (the transient is
    still there in the ADMM copies before them), equal to the mean of the ADMM copies."""
    robot = load_robot('octahedron')
    agents = _agents(robot, agreement=agreement)
    machines = [CycleMachine(a, verdict_rounds=3) for a in agents]
    rng = np.random.default_rng(1)
    x = robot.x0.copy()
    cmds = {3: [VertexCommand('teleop', 3, np.array([0.05, 0.0, 0.0]))]}
    dis, admm_dis = [], []
    for c in range(40):
        fins = run_network_cycle(machines, robot, x, c, cmds, rng)
        assert len(fins) == robot.n_modules and all(f.result is not None for f in fins.values())
        dis.append(max(f.result.disagreement for f in fins.values()))
        admm_dis.append(max(f.result.admm_disagreement for f in fins.values()))
        x_dot = np.mean([f.result.x_dot for f in fins.values()], axis=0)
        for i, f in fins.items():
            agents[i].predict(f.result.x_dot, 0.1)
        x = x + 0.1 * x_dot
    assert max(dis[15:]) < 1e-3
    assert admm_dis[0] > 1e-3          # the transient is real: cold start of a new command
    if agreement:
        assert max(dis) < 1e-12        # agreed from the first cycle on
    else:
        assert dis[0] > 1e-3


def test_fast_step_equals_checked_step():
    """The control loop's Agent.fast_step is the same iteration as Agent.step (with and without
    an active barrier row, i.e. closed form and OSQP local step)."""
    from dataclasses import replace
    from admm_node.consensus import Agent
    robot = load_robot('octahedron')
    rng = np.random.default_rng(5)
    cmd = [VertexCommand('teleop', 3, np.array([0.05, 0.0, 0.0]))]
    prob = control_problem(robot, 3, robot.x0, False, cmd)
    tight = replace(robot, limits=replace(robot.limits, length_max=1.2))    # edges 1.13 m: active
    prob_qp = control_problem(tight, 0, tight.x0, True, ())
    assert not prob.has_inequalities and prob_qp.has_inequalities
    for pr in (prob, prob_qp):
        d = len(robot.module_neighbours(3))
        a, b = Agent(pr, d, P), Agent(pr, d, P)
        assert a.has_qp == pr.has_inequalities
        for _ in range(20):
            X = rng.standard_normal((d, pr.nv))
            a.step(X)
            b.fast_step(X)
            np.testing.assert_allclose(b.x, a.x, rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(b.p, a.p, rtol=1e-12, atol=1e-14)
            np.testing.assert_allclose(b.r, a.r, rtol=1e-12, atol=1e-14)


def test_foot_anchor_one_holder_and_settles_after_touch_down():
    """Only the lowest-id module at a foot anchors it (one holder per vertex); at start-up it
    anchors every axis at the robot file's shape, after a later touch-down only the height at once
    and the horizontal axes after ``anchor_settle_cycles`` cycles, at the estimate then."""
    robot = load_robot('octahedron')
    v = robot.support[0]
    here = sorted(robot.modules_at_vertex(v))
    assert len(here) == 2
    s = AgentSettings(est_iterations=1, ctrl_iterations=1, est=P, ctrl=P, anchor_settle_cycles=5,
                      anchor_mode='every_foot')
    agents = {i: ModuleAgent(robot, i, s) for i in here}
    rows = {}
    for i, a in agents.items():
        a.begin_estimation(exact_measurement(robot, i, robot.x0))
        rows[i] = a.est.problem.A.shape[0]
    assert rows == {here[0]: 3, here[1]: 0}
    a = agents[here[0]]
    np.testing.assert_allclose(a.est.problem.b, robot.x0[v])
    m = exact_measurement(robot, here[0], robot.x0)
    lift = m.__class__(m.stamp, m.encoder, m.neighbour_vertices, m.relative_positions, False)
    a.begin_estimation(lift)
    assert a.est.problem.A.shape[0] == 0                      # lifted off: no anchor
    a.est.x = a.est.x + 0.01                                 # the estimate moved meanwhile
    counts = []
    for _ in range(7):
        a.begin_estimation(m)
        counts.append(a.est.problem.A.shape[0])
    assert counts == [1, 1, 1, 1, 1, 3, 3], counts
    A, b = a.est.problem.A, a.est.problem.b
    z = [r for r in range(3) if A[r, v * 3 + 2] == 1.0][0]
    assert b[z] == 0.0                                        # the height is the ground
    np.testing.assert_allclose(np.delete(b, z), (a.est.x.reshape(-1, 3)[v])[:2], atol=1e-12)


def test_one_foot_anchor_mode_pins_one_horizontal_position_and_hands_it_over():
    """'one_foot' (the 3D default): every foot holds its height, only the lowest-index foot on
    the ground (in the agreed estimate) holds its horizontal position; when that foot lifts,
    the next foot takes over at its agreed estimate (no jump)."""
    robot = load_robot('octahedron')
    s = AgentSettings(est_iterations=1, ctrl_iterations=1, est=P, ctrl=P)
    assert s.anchor_mode == 'one_foot'
    feet = sorted(robot.support)
    holders = {v: min(robot.modules_at_vertex(v)) for v in feet}
    agents = {v: ModuleAgent(robot, holders[v], s) for v in feet}
    for v, a in agents.items():
        a.begin_estimation(exact_measurement(robot, holders[v], robot.x0))
    assert agents[feet[0]].est.problem.A.shape[0] == 3            # x, y, z of the first foot
    np.testing.assert_allclose(agents[feet[0]].est.problem.b, robot.x0[feet[0]])
    for v in feet[1:]:
        A, b = agents[v].est.problem.A, agents[v].est.problem.b
        assert A.shape[0] == 1 and A[0, v * 3 + 2] == 1.0 and b[0] == 0.0   # height only
    # the first foot lifted (the agreed estimate has it in the air): the next foot takes over
    a = agents[feet[1]]
    x_hat = robot.x0.copy()
    x_hat[feet[0], 2] = 0.2
    x_hat[feet[1], :2] += 0.003                        # the agreed estimate of the new holder
    a.x_hat = x_hat
    a.begin_estimation(exact_measurement(robot, holders[feet[1]], robot.x0))
    A, b = a.est.problem.A, a.est.problem.b
    assert A.shape[0] == 3
    np.testing.assert_allclose(sorted(b), sorted([*x_hat[feet[1], :2], 0.0]), atol=1e-12)
