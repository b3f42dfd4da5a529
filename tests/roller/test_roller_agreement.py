"""Agreement every cycle (finite-time averaging after each ADMM phase) and the common safe scale,
checked against independent answers: the mean of the ADMM copies, the centralised solve of the
same cycle, every module's own constraint rows."""
from dataclasses import replace

import numpy as np
import pytest

from admm_node.centralized import solve_qp, stack_constraints
from admm_node.consensus import AdmmParams
from admm_node.graphs import module_graph
from admm_node.safe_scale import feasible_scale, limiting_row
from roller_node.agent import AgentSettings, ModuleAgent
from roller_node.control_problem import ControlSettings, VertexCommand
from roller_node.cycle import CycleMachine
from roller_node.realised import realised_motion
from truss_kinematics.model import load_robot

from roller_testkit import exact_measurement, run_network_cycle

EST = AdmmParams(alpha_p=1.0, alpha_r=10.0)
CTRL = AdmmParams(alpha_p=0.3, alpha_r=3.0)


def _central(problems):
    H = sum(2 * p.D.T @ p.D for p in problems)
    g = sum(2 * p.D.T @ p.f for p in problems)
    A, b, G, h = stack_constraints(problems)
    return solve_qp(H, g, A, b, G, h)


def _agents(robot, **kw):
    s = AgentSettings(est_iterations=4, ctrl_iterations=10, est=EST, ctrl=CTRL, **kw)
    return [ModuleAgent(robot, i, s) for i in range(robot.n_modules)]


@pytest.mark.parametrize('method', ['flooding', 'laplacian'])
@pytest.mark.parametrize('name', ['octahedron', 'triangle3_2d'])
def test_agreed_vectors_are_the_means_of_the_admm_copies(name, method):
    """Driving the phases by hand: after the agreement rounds every module holds exactly the mean
    of the ADMM copies it started them from (estimate, then motion), with either method."""
    robot = load_robot(name)
    agents = _agents(robot, agreement_method=method)
    assert agents[0].agreement_method == method
    rng = np.random.default_rng(2)
    K = agents[0].agreement_rounds
    assert K > 0
    nb = [list(a.neighbours) for a in agents]
    v = np.zeros(robot.dim)
    v[0] = 0.05
    cmds = {3: [VertexCommand('teleop', robot.modules[3].vertex, v)]}
    X = np.array([a.begin_estimation(exact_measurement(robot, i, robot.x0, noise=0.01, rng=rng))
                  for i, a in enumerate(agents)])
    for _ in range(4):
        X = np.array([a.estimation_step(X[nb[i]]) for i, a in enumerate(agents)])
    est_mean = X.mean(axis=0)
    assert np.abs(X - est_mean).max() > 1e-4          # the ADMM copies do differ
    for _ in range(K):
        X = np.array([a.estimation_step(X[nb[i]]) for i, a in enumerate(agents)])
    np.testing.assert_allclose(X, np.broadcast_to(est_mean, X.shape), atol=1e-12)
    X = np.array([a.begin_control(cmds.get(i, ())) for i, a in enumerate(agents)])
    for a in agents:
        np.testing.assert_allclose(a.x_hat.reshape(-1), est_mean, atol=1e-12)
    for _ in range(10):
        X = np.array([a.control_step(X[nb[i]]) for i, a in enumerate(agents)])
    ctrl_mean = X.mean(axis=0)
    for _ in range(K):
        X = np.array([a.control_step(X[nb[i]]) for i, a in enumerate(agents)])
    np.testing.assert_allclose(X, np.broadcast_to(ctrl_mean, X.shape), atol=1e-12)


def test_warm_started_cycles_agree_exactly_and_stay_near_the_centralised_motion():
    """Forty cycles with noisy measurements and random message order: every cycle ends with one
    estimate and one motion on all twelve modules; after the first cycles the motion stays within
    3e-3 m/s of the centralised solve of the same cycle (median below 1e-3; ten ADMM rounds)."""
    robot = load_robot('octahedron')
    agents = _agents(robot)
    machines = [CycleMachine(a, verdict_rounds=module_graph(robot).diameter()) for a in agents]
    rng = np.random.default_rng(4)
    cmds = {3: [VertexCommand('teleop', 3, np.array([0.05, 0.0, 0.0]))]}
    x = robot.x0.copy()
    err = []
    for c in range(40):
        fins = run_network_cycle(machines, robot, x, c, cmds, rng, noise=0.01)
        res = [fins[i].result for i in range(robot.n_modules)]
        assert all(f.reason == '' for f in fins.values())
        X_hat = np.array([r.x_hat.reshape(-1) for r in res])
        X_dot = np.array([r.x_dot.reshape(-1) for r in res])
        assert np.abs(X_hat - X_hat[0]).max() < 1e-12
        assert np.abs(X_dot - X_dot[0]).max() < 1e-12
        err.append(np.abs(X_dot[0] - _central([a.ctrl.problem for a in agents])).max())
        for a, r in zip(agents, res):
            a.predict(r.x_dot, 0.1)
        x = x + 0.1 * res[0].x_dot
    assert max(err[10:]) < 3e-3
    assert np.median(err[10:]) < 1e-3


def _random_rows(rng, g):
    """Rows ``G`` (g, 4), bounds ``h`` >= 0 (about 30 % zero) and a motion ``x`` (4,)."""
    return (rng.normal(size=(g, 4)), np.abs(rng.normal(size=g)) * (rng.random(g) < 0.7),
            rng.normal(size=4) * 3)


def test_feasible_scale_closed_form():
    rng = np.random.default_rng(0)
    for _ in range(200):
        G, h, x = _random_rows(rng, 5)
        t = feasible_scale(G, h, x)
        assert 0.0 <= t <= 1.0
        assert np.all(G @ (t * x) <= h + 1e-12)
        if t < 1.0:       # the largest such t: one row is tight
            assert np.isclose(np.max(G @ (t * x) - h), 0.0, atol=1e-12)
    assert feasible_scale(np.zeros((0, 3)), np.zeros(0), np.ones(3)) == 1.0
    # a row with h < 0 cannot be met by scaling and does not pull t down
    assert feasible_scale(np.array([[1.0, 0.0]]), np.array([-1.0]), np.array([1.0, 0.0])) == 1.0


def test_limiting_row_is_the_row_that_sets_the_scale():
    rng = np.random.default_rng(5)
    for _ in range(200):
        G, h, x = _random_rows(rng, 6)
        (t, k), t_ref = limiting_row(G, h, x), feasible_scale(G, h, x)
        assert t == t_ref
        if t == 1.0:
            assert k == -1
        else:                                   # row k alone gives the same scale
            assert feasible_scale(G[[k]], h[[k]], x) == pytest.approx(t, abs=1e-12)
    assert limiting_row(np.zeros((0, 3)), np.zeros(0), np.ones(3)) == (1.0, -1)


def test_the_collective_applies_one_scale_that_keeps_every_row_and_the_speed_limit():
    """An edge close to its maximum length and a teleop command pushing it longer, with only
    two ADMM control rounds (far from converged): the mean of the copies violates the holder's
    barrier row, the scale flooded with the verdict brings the motion the rollers make of it
    back inside, the same on every module, and no roller exceeds the speed limit."""
    robot = load_robot('single_tube_2d')
    L = np.linalg.norm(robot.x0[robot.edges[:, 0]] - robot.x0[robot.edges[:, 1]], axis=1)
    robot2 = replace(robot, limits=replace(robot.limits, length_max=float(L[8]) + 0.02))
    s = AgentSettings(est_iterations=2, ctrl_iterations=2, est=EST, ctrl=CTRL,
                      control=ControlSettings(gamma=2.0), speed_limit=0.03)
    agents = [ModuleAgent(robot2, i, s) for i in range(robot2.n_modules)]
    machines = [CycleMachine(a, verdict_rounds=module_graph(robot2).diameter()) for a in agents]
    cmds = {4: [VertexCommand('teleop', 4, np.array([0.0, 0.1]))]}
    rng = np.random.default_rng(0)
    scales, limiting = [], set()
    for c in range(5):
        fins = run_network_cycle(machines, robot2, robot2.x0, c, cmds, rng)
        assert all(f.reason == '' for f in fins.values())
        sc = {f.scale for f in fins.values()}
        assert len(sc) == 1                              # one common scale
        scales.append(sc.pop())
        res = fins[0].result
        # the rows hold for the motion the rollers make of the applied (scaled) motion
        x_real = realised_motion(robot2, res.x_hat, res.x_dot, s.foot_height_tol).x_real
        for i, a in enumerate(agents):
            pr = a.ctrl.problem
            assert np.all(pr.G @ x_real.reshape(-1) <= pr.h_safe + 1e-9), (c, i)
            assert abs(fins[i].result.s_dot) <= 0.03 + 1e-12
        limiting.update(f.result.limiting for f in fins.values())
    assert min(scales) < 1.0                             # the scale did act
    # and the modules name what set their scale: the edge's row, or a roller's speed limit
    assert 'length_max[8]' in limiting or 'roller speed' in limiting, limiting
    assert all(v in ('', 'roller speed', 'vertex speed') or v.startswith('length_max[')
               for v in limiting), limiting


def test_a_rolled_body_stops_the_collective_until_the_estimate_catches_up():
    """The body rolled 12 deg about a support edge while the estimate stayed: the modules whose
    measurements no longer fit the agreed estimate set their scale to 0, every module applies 0
    (no motion on a stale estimate), and once the estimate has caught up they move again."""
    robot = load_robot('octahedron')
    agents = _agents(robot, residual_stop=0.06)
    machines = [CycleMachine(a, verdict_rounds=module_graph(robot).diameter()) for a in agents]
    cmds = {3: [VertexCommand('teleop', 3, np.array([0.05, 0.0, 0.0]))]}
    rng = np.random.default_rng(0)
    x = robot.x0.copy()
    for c in range(5):
        fins = run_network_cycle(machines, robot, x, c, cmds, rng, noise=0.005)
        assert all(f.scale > 0.0 for f in fins.values())
    # tip the true body rigidly about its support edge (0, 1) until the next vertex lands
    p0, p1 = x[0], x[1]
    u = (p1 - p0) / np.linalg.norm(p1 - p0)

    def rot(th):
        K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
        R = np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K
        return (x - p0) @ R.T + p0

    sign = 1.0 if rot(0.01)[2, 2] > 0 else -1.0          # the direction that lifts vertex 2
    ths = np.linspace(0.0, 1.5, 30001)[1:]
    first = next(th for th in ths if np.min(np.delete(rot(sign * th)[:, 2], [0, 1])) <= 0.0)
    x_rolled = rot(sign * first)
    lander = int(np.argmin(np.delete(x_rolled[:, 2], [0, 1])) + 2)
    support = (0, 1, lander)
    assert np.degrees(first) > 5.0
    scales = []
    for c in range(5, 60):
        fins = run_network_cycle(machines, robot, x_rolled, c, cmds, rng, noise=0.005,
                                 support=support)
        sc = {f.scale for f in fins.values()}
        assert len(sc) == 1
        scales.append(sc.pop())
        if scales[-1] == 0.0:
            assert all(np.allclose(f.result.x_dot, 0.0) and f.result.s_dot == 0.0
                       for f in fins.values())
        for ag, f in zip(agents, fins.values()):
            ag.predict(f.result.x_dot, 0.0)
    assert scales[0] == 0.0                   # stopped at once
    assert scales[-1] > 0.0                   # and moving again by itself


def _partial_cycle(machines, robot, x, cycle, n_messages, rng):
    """A cycle aborted in its estimation phase: only the first ``n_messages`` messages are
    delivered (in random order), then every module times out, each at its own round."""
    queue = []
    for i in rng.permutation(len(machines)):
        out, _ = machines[i].start(cycle, exact_measurement(robot, int(i), x), 0.0, ())
        queue += [(int(i), o) for o in out]
    for _ in range(n_messages):
        i, o = queue.pop(int(rng.integers(len(queue))))
        for j in robot.module_neighbours(i):
            out, _ = machines[j].receive(i, o.cycle, o.phase, o.iteration, o.x, 0.0)
            queue += [(j, oo) for oo in out]
    fins = []
    for m in machines:
        fins += m.check_timeout(1e6)[1]
    return fins


@pytest.mark.parametrize('reset', [False, True])
def test_cycles_aborted_mid_round_bias_the_estimate_unless_the_agents_restart_cold(reset):
    """The shape changes by decimetres (as in a tip) and the next cycles abort in their
    estimation phase, each module at its own round: the estimation multipliers then no longer
    sum to zero, later symmetric rounds keep that sum, and the agreed estimate stays off the
    (noise-free) true shape by centimetres for good. With the cold start that roller_node
    applies after every aborted cycle (``AgreedPhases.reset``) the sum is zero again and the
    estimate converges to the true shape (up to the translation the anchors fix)."""
    from truss_sim.core import SimConfig, Simulator
    robot = load_robot('octahedron')
    agents = _agents(robot)
    machines = [CycleMachine(a) for a in agents]
    rng = np.random.default_rng(4)
    x = robot.x0.copy()
    for c in range(15):
        run_network_cycle(machines, robot, x, c, {}, rng)
    sim = Simulator(robot, SimConfig(encoder_resolution=0.0))
    for _ in range(100):
        assert sim.step({10: 0.1, 11: -0.1, 4: 0.08, 5: -0.08}, 0.02).accepted
    x = sim.x.copy()                                    # decimetres from the start
    assert np.abs(x - robot.x0).max() > 0.15
    c = 15
    for _ in range(4):
        fins = _partial_cycle(machines, robot, x, c, int(rng.integers(15, 50)), rng)
        assert fins and all(f.result is None for f in fins)       # every module aborted
        if reset:
            for a in agents:
                a.reset()
        c += 1
    p_sum = np.abs(sum(a.est.p for a in agents)).max()
    for _ in range(40):
        fins = run_network_cycle(machines, robot, x, c, {}, rng)
        c += 1
    x_hat = np.mean([f.result.x_hat for f in fins.values()], axis=0)
    err = np.abs(x_hat - x - (x_hat - x).mean(axis=0)).max()
    if reset:
        assert p_sum < 1e-9 and err < 1e-3
    else:
        assert p_sum > 1e-2 and err > 5e-3


@pytest.mark.parametrize('phase', ['estimation', 'control'])
@pytest.mark.parametrize('bad', [1e5, np.nan])
def test_a_diverging_admm_copy_aborts_the_cycle_before_it_is_sent(phase, bad):
    """A round that leaves this module's own copy beyond what its neighbours accept from a correct
    agent (1e3 m, 1e2 m/s; admm_node.sender_faults.MessageCheck) or not finite aborts the cycle
    (CycleAbort: announced, this module the cause) instead of going out as a 'faulty' message."""
    from admm_node.rounds import CycleAbort
    robot = load_robot('octahedron')
    agents = _agents(robot)
    rng = np.random.default_rng(3)
    nb = [list(a.neighbours) for a in agents]
    X = np.array([a.begin_estimation(exact_measurement(robot, i, robot.x0, noise=0.01, rng=rng))
                  for i, a in enumerate(agents)])
    if phase == 'control':
        X = np.array([a.begin_control() for a in agents])
    step = {'estimation': ModuleAgent.estimation_step, 'control': ModuleAgent.control_step}[phase]
    ok = step(agents[0], X[nb[0]])                  # a plausible round goes through
    assert np.all(np.isfinite(ok))
    with pytest.raises(CycleAbort, match=f'{phase} ADMM copy diverged: .* after round 2 '
                                         r'\(at most 1000?\)'):
        step(agents[0], np.full_like(X[nb[0]], bad))


@pytest.mark.parametrize('method', ['flooding', 'laplacian'])
def test_a_round_of_another_length_aborts_the_cycle_instead_of_raising(method):
    """Neighbours whose vectors are not as long as this round's (an agent that ran other catch-up
    rounds floods where this one still runs ADMM) abort the cycle with a reason (CycleAbort, which
    the round machine announces), not a ValueError that ended the whole container."""
    from admm_node.rounds import CycleAbort
    robot = load_robot('octahedron')
    agents = _agents(robot, agreement_method=method)
    rng = np.random.default_rng(4)
    nb = [list(a.neighbours) for a in agents]
    X = np.array([a.begin_estimation(exact_measurement(robot, i, robot.x0, noise=0.01, rng=rng))
                  for i, a in enumerate(agents)])
    wide = np.tile(X[nb[0]], (1, 4))                 # a flooding round's width
    with pytest.raises(CycleAbort, match=r'neighbours sent 72 values, this agent expects 18 '
                                         r'\(the agents disagree on the rounds of this cycle\)'):
        agents[0].estimation_step(wide)
    for _ in range(4):                               # the ADMM rounds, then the agreement ones
        X = np.array([a.estimation_step(X[nb[i]]) for i, a in enumerate(agents)])
    if method == 'laplacian':
        with pytest.raises(CycleAbort, match='averaging round 1: neighbours sent 72 values'):
            agents[0].estimation_step(wide)
    X = np.array([a.begin_control() for a in agents])
    with pytest.raises(CycleAbort, match='ADMM round 1: neighbours sent 72 values'):
        agents[0].control_step(np.tile(X[nb[0]], (1, 4)))
