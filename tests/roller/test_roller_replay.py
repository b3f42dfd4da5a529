"""roller_node.replay (pure): the node's settings from its parameter table, the command replay of
recorded inputs against closed forms (gait clock, task ramp, teleop ramp), and the synchronous
round driver of the convergence benchmark against matrix powers of the same iteration."""
from __future__ import annotations

import numpy as np
import pytest

from admm_node.finite_time import average_step, laplacian_steps
from roller_node import replay as rp
from roller_node.agent import ModuleAgent
from truss_kinematics.model import load_robot
from truss_bringup.analysis.cycle_log import CycleLog, MeasurementRow


@pytest.fixture(scope='module')
def octa():
    return load_robot('octahedron')


def test_defaults_match_the_node_table():
    pytest.importorskip('rclpy')
    from roller_node.roller_node import PARAMS
    assert rp.parameter_defaults() == {k: v.default for k, v in PARAMS.items()}


def test_settings_follow_the_parameters():
    p = rp.node_parameters({'est_iterations': 7, 'ctrl_alpha_p': 2, 'w_edge_tracking': 0.5,
                            'speed_margin': 0.5, 'max_speed': 0.2, 'use_sim_time': True})
    s = rp.agent_settings(p)
    assert s.est_iterations == 7 and s.ctrl.alpha_p == 2.0 and isinstance(s.ctrl.alpha_p, float)
    assert s.speed_limit == pytest.approx(0.1)
    assert s.agreement is True and s.residual_stop == p['residual_stop']
    assert rp.control_settings(p, True).w_edge == 0.5
    assert rp.control_settings(p, False).w_edge == p['w_edge']
    assert rp.lead_time(p) == pytest.approx(p['estimate_lead'] / p['cycle_rate'])
    with pytest.raises(ValueError, match='no such parameter'):
        rp.node_parameters({'ctrl_iterationz': 3})
    assert 'ctrl_iterationz' not in rp.node_parameters({'ctrl_iterationz': 3}, strict=False)


def _log(robot, gait=None, tasks=(), teleop=None, contact=False):
    log = CycleLog(bag=None, dim=robot.dim, t=np.array([0.0, 5.0]),
                   x=np.stack([robot.x0, robot.x0]), support=[tuple(robot.support)] * 2)
    if gait is not None:
        log.gaits = [gait]
    log.tasks = list(tasks)
    log.teleop = teleop or {}
    m = robot.modules[3]
    log.measurements = {3: [MeasurementRow(0.0, 0.0, (), np.zeros((0, 3)), contact)]}
    assert m.vertex not in robot.support
    return log


def test_gait_clock_waits_while_held_and_runs_at_the_applied_scale(octa):
    """Knots X0 -> X1 over 10 s from t = 1.0; cycles start at 1.0, 1.1, 1.2, 1.3; cycle 1 held,
    cycle 2 moved at scale 0.5: at 1.3 the schedule is (1.2 - 1.1) + 0.5 (1.3 - 1.2) = 0.15 s
    behind, and the reference is eq. (GT) there (closed form of the linear interpolation)."""
    X0 = octa.x0
    X1 = octa.x0 + np.array([0.2, 0.0, 0.0])
    gait = (0.9, dict(name='g', sequence=1, start=1.0, dim=3, n_vertices=octa.n, n_knots=2,
                      configurations=np.stack([X0, X1]).reshape(-1).tolist(), times=[0.0, 10.0]))
    log = _log(octa, gait=gait)
    p = rp.node_parameters()
    starts = {(m, c): 1.0 + 0.1 * c for m in range(octa.n_modules) for c in range(4)}
    x_hat2 = octa.x0 + 0.01
    estimates = {0: octa.x0, 2: x_hat2}
    moved = {(m, c): s for m in range(octa.n_modules) for c, s in ((0, 1.0), (2, 0.5))}
    act = rp.replay_commands(octa, log, p, starts, estimates, moved)
    tau = 1.3 - 0.15 - 1.0
    x_ref = X0 + tau / 10.0 * (X1 - X0)
    want = (X1 - X0) / 10.0 + p['gait_gain'] * (x_ref - x_hat2)
    np.testing.assert_allclose(act[(3, 3)].x_dot_ref, want, atol=1e-12)
    # cycle 0 starts at knot 0 (the reference is at rest there) on the robot file's estimate
    np.testing.assert_allclose(act[(0, 0)].x_dot_ref, 0.0, atol=1e-15)
    # cycle 1 (nothing held before it): 0.1 s into the schedule, on cycle 0's estimate, whose
    # feet are on the ground: the reference is anchored to them (eq. FA of
    # admm_node.gait_tracking), which takes out the 2 mm the schedule moved its feet, so only the
    # feedforward is left (cycle 3's estimate is 1 cm up, no feet: no anchoring there)
    np.testing.assert_allclose(act[(5, 1)].x_dot_ref, (X1 - X0) / 10.0, atol=1e-12)


def test_task_ramp_and_teleop_ramp(octa):
    task = (0.5, dict(kind=0, target=-1, value=[0.02, 0.0, 0.0], stamp=0.5, duration=0.0,
                      sequence=1))
    lin = np.array([0.04, 0.0, 0.0])
    teleop = {3: [(1.05, lin, np.zeros(3)), (1.15, lin, np.zeros(3))]}
    log = _log(octa, tasks=[task], teleop=teleop)
    p = rp.node_parameters()
    a = p['command_accel']
    starts = {(m, c): 0.6 + 0.1 * c for m in range(octa.n_modules) for c in range(8)}
    act = rp.replay_commands(octa, log, p, starts, {}, {})
    # centre of mass: ramp from the task's stamp, a (t - stamp) / |v| of the value
    com = [c for c in act[(0, 1)].commands if c.vertex < 0]
    assert len(com) == 1
    np.testing.assert_allclose(com[0].value, [0.02 * a * 0.2 / 0.02, 0.0, 0.0], atol=1e-12)
    # teleop of module 3 (received at 1.05): the first cycle after it starts the ramp at 0,
    # each later cycle adds a * (cycle period) towards the command
    tv = [c for c in act[(3, 5)].commands if c.kind == 'teleop']
    np.testing.assert_allclose(tv[0].value, 0.0, atol=1e-15)
    tv = [c for c in act[(3, 6)].commands if c.kind == 'teleop']
    np.testing.assert_allclose(tv[0].value, [a * 0.1, 0.0, 0.0], atol=1e-12)
    assert not [c for c in act[(2, 6)].commands if c.kind == 'teleop']   # its own module only


def test_rejected_inputs_are_ignored(octa):
    stale = (2.0, dict(kind=0, target=-1, value=[0.02, 0.0, 0.0], stamp=0.0, duration=0.0,
                       sequence=1))
    log = _log(octa, tasks=[stale], teleop={3: [(1.0, np.array([9.0, 0.0, 0.0]), np.zeros(3))]})
    act = rp.replay_commands(octa, log, rp.node_parameters(),
                             {(3, 0): 2.5, (3, 1): 2.6}, {}, {})
    assert act[(3, 1)].commands == [] and act[(3, 1)].x_dot_ref is None


def test_seed_agent(octa):
    ag = ModuleAgent(octa, 3)
    x = octa.x0 + 0.05
    xd = np.full((octa.n, octa.dim), 0.01)
    rp.seed_agent(ag, x, xd)
    np.testing.assert_allclose(ag.est.x, x.reshape(-1))
    np.testing.assert_allclose(ag.ctrl.x, xd.reshape(-1))
    np.testing.assert_allclose(ag.x_hat, x)
    rp.seed_agent(ag, x, None)
    np.testing.assert_allclose(ag.ctrl.x, xd.reshape(-1))      # warm start kept, motion forgot


def test_copies_spread():
    Y = np.array([[0.0, 1.0], [0.5, -1.0], [0.2, 0.0]])
    assert rp.copies_spread(Y) == 2.0
    assert rp.copies_spread(Y[:1]) == 0.0
    with pytest.raises(ValueError, match='shape'):
        rp.copies_spread(np.zeros(3))


def _path_graph(N):
    return [[j for j in (i - 1, i + 1) if 0 <= j < N] for i in range(N)]


class _Agent:
    """Keeps its own copy (as an ADMM agent keeps its x) and updates it from the neighbours'."""

    def __init__(self, y, update):
        self.y, self.update, self.k = np.array(y, dtype=float), update, 0

    def step(self, X):
        self.y = self.update(self.y, X, self.k)
        self.k += 1
        return self.y


def test_synchronous_phase_counts_rounds_like_the_matrix_power():
    """Linear consensus ``y_i <- y_i + e (sum_j y_j - d_i y_i)`` on a path: round r gives
    ``W^r Y0``; the first r >= 1 with spread <= tol and every copy moved <= tol is the count."""
    N, eps, tol = 5, 0.3, 1e-4
    nb = _path_graph(N)
    Y0 = np.random.default_rng(1).standard_normal((N, 3))
    W = np.eye(N)
    for i in range(N):
        for j in nb[i]:
            W[i, j] += eps
            W[i, i] -= eps
    want, prev = None, Y0
    for r in range(1, 500):
        Y = np.linalg.matrix_power(W, r) @ Y0
        if np.max(Y.max(0) - Y.min(0)) <= tol and np.abs(Y - prev).max() <= tol:
            want = r
            break
        prev = Y
    assert want is not None and want > 10
    agents = [_Agent(Y0[i], lambda y, X, k: y + eps * (X.sum(axis=0) - len(X) * y))
              for i in range(N)]
    res = rp.synchronous_phase(lambda i, X: agents[i].step(X), Y0, nb, tol, 500)
    assert res.rounds == want
    assert res.rounds_run == want and len(res.spreads) == want + 1
    np.testing.assert_allclose(res.Y, np.linalg.matrix_power(W, want) @ Y0, atol=1e-12)
    assert res.wall_per_round > 0.0
    capped = rp.synchronous_phase(lambda i, X: X.mean(axis=0) + i, Y0, nb, tol, 7)
    assert capped.rounds is None and capped.rounds_run == 7


def test_synchronous_phase_budget_with_finite_time_averaging():
    """K finite-time averaging rounds on a path give every agent the mean: agreement after
    exactly the budget, and the copies are the mean (closed form)."""
    N = 6
    nb = _path_graph(N)
    W = np.zeros((N, N))
    for i in range(N):
        for j in nb[i]:
            W[i, j] = 1.0
    steps = laplacian_steps(W)
    Y0 = np.random.default_rng(2).standard_normal((N, 4))
    agents = [_Agent(Y0[i], lambda y, X, k: average_step(y, X, float(steps[k])))
              for i in range(N)]
    res = rp.synchronous_phase(lambda i, X: agents[i].step(X), Y0, nb, 1e-9, 0,
                               budget=len(steps))
    assert res.rounds == len(steps) == N - 1
    np.testing.assert_allclose(res.Y, np.tile(Y0.mean(axis=0), (N, 1)), atol=1e-10)
    agents = [_Agent(Y0[i], lambda y, X, k: average_step(y, X, float(steps[k])))
              for i in range(N)]
    short = rp.synchronous_phase(lambda i, X: agents[i].step(X), Y0, nb, 1e-9, 0, budget=1)
    assert short.rounds is None and short.rounds_run == 1


def test_synchronous_phase_rejects_bad_inputs():
    with pytest.raises(ValueError, match='one row per agent'):
        rp.synchronous_phase(lambda i, X: X[0], np.zeros((2, 3)), _path_graph(3), 1e-4, 10)
    with pytest.raises(ValueError, match='tol'):
        rp.synchronous_phase(lambda i, X: X[0], np.zeros((3, 3)), _path_graph(3), 0.0, 10)
