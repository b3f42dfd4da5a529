"""The flooded estimate (admm_node.flooded_estimate, roller_node.agent estimate_method
'flooded'): every module ends the estimation phase with the same vector bit for bit, equal to
the centralised least squares of eq. 4.21 (admm_node.centralized), in the module graph's diameter
of rounds; an unanchored axis keeps the last agreed translation; a rolled shape is followed in
one cycle; and the rejected inputs."""
import numpy as np
import pytest

from admm_node.centralized import solve_quadratic
from admm_node.consensus import AdmmError
from admm_node.estimation import Anchor, relative_position_problem
from admm_node.flooded_estimate import MeasurementLayout
from admm_node.graphs import module_graph
from roller_node.agent import AgentSettings, ModuleAgent, measured_vertices, measurement_layout
from roller_node.cycle import CycleMachine, ModuleCycle
from truss_kinematics.model import load_robot

from roller_testkit import exact_measurement, run_network_cycle


def _agents(robot, **kw):
    s = AgentSettings(estimate_method='flooded', **kw)
    return [ModuleAgent(robot, i, s) for i in range(robot.n_modules)]


def _estimate(robot, agents, x, noise, rng):
    """One estimation phase by hand; returns every module's final vector (N, nv)."""
    nb = [list(a.neighbours) for a in agents]
    X = [a.begin_estimation(exact_measurement(robot, i, x, noise=noise, rng=rng))
         for i, a in enumerate(agents)]
    for _ in range(agents[0].estimation_rounds):
        X = [a.estimation_step(np.array([X[j] for j in nb[i]])) for i, a in enumerate(agents)]
    return np.array(X)


def _centralised(robot, agents):
    """eq. 4.3 over the modules' own problems of this cycle (their measurements and anchors)."""
    probs = []
    for a in agents:
        m = a.measurement
        anchors = [Anchor(a.vertex, ax, float(a.anchor[ax])) for ax in a._anchor_axes]
        probs.append(relative_position_problem(robot.n, robot.dim, a.vertex,
                                               m.neighbour_vertices, m.relative_positions,
                                               anchors))
    return solve_quadratic(probs)


@pytest.mark.parametrize('name', ['octahedron', 'triangle3_2d', 'tetrakis'])
def test_every_module_ends_with_the_centralised_estimate_bit_for_bit(name):
    robot = load_robot(name)
    agents = _agents(robot)
    assert agents[0].estimation_rounds == module_graph(robot).diameter()
    rng = np.random.default_rng(7)
    X = _estimate(robot, agents, robot.x0, 0.01, rng)
    assert np.array_equal(X, np.broadcast_to(X[0], X.shape))        # bit for bit
    np.testing.assert_allclose(X[0], _centralised(robot, agents), atol=1e-10)
    # and it is an estimate: within a few noise sigmas of the true shape
    assert np.abs(X[0] - robot.x0.reshape(-1)).max() < 0.05
    for a in agents:
        np.testing.assert_array_equal(a.est.x, X[0])


def test_an_axis_without_anchors_keeps_the_feet_and_fits_the_measurements():
    """Only the differences are observed: along an axis without anchors the foot (a vertex
    anchored in another axis) keeps its previous position, without any foot the mean of all
    vertices stays; the normal equations of eq. 4.21 hold on every free coordinate."""
    robot = load_robot('octahedron')
    lay = measurement_layout(robot)
    rng = np.random.default_rng(3)
    x_true = robot.x0 + 0.02 * rng.standard_normal(robot.x0.shape)
    shares = []
    for j in range(robot.n_modules):
        nb = measured_vertices(robot, j)
        v = robot.modules[j].vertex
        rel = x_true[list(nb)] - x_true[v] + 0.005 * rng.standard_normal((len(nb), 3))
        anchors = [Anchor(v, 2, 0.0)] if j == 0 else []           # z only: x, y unanchored
        shares.append(lay.pack(j, nb, rel, anchors))
    T = np.array(shares)
    x_prev = robot.x0.reshape(-1) + np.array([0.3, -0.2, 0.0] * robot.n)
    x = lay.solve(T, x_prev).reshape(robot.n, 3)
    P = x_prev.reshape(robot.n, 3)
    foot = robot.modules[0].vertex
    np.testing.assert_allclose(x[foot, :2], P[foot, :2], atol=1e-12)
    V, held, _ = lay.unpack(T)
    grad = lay.B.T @ (lay.B @ x - V)                              # d/dx of 1/2 ||B x - V||^2
    assert held[robot.modules[0].vertex, 2] and held.sum() == 1
    np.testing.assert_allclose(grad[~held], 0.0, atol=1e-10)
    assert x[robot.modules[0].vertex, 2] == 0.0
    # an anchored axis is solved from the shares alone: another previous estimate gives the same
    # bits there (agents whose predictions differ still agree exactly)
    x2 = lay.solve(T, x_prev + 0.01 * rng.standard_normal(x_prev.shape)).reshape(robot.n, 3)
    assert np.array_equal(x2[:, 2], x[:, 2])
    # no anchor at all: the mean of all vertices stays
    T0 = T.copy()
    T0[0, lay.k * 3:] = 0.0
    x0 = lay.solve(T0, x_prev).reshape(robot.n, 3)
    np.testing.assert_allclose(x0.mean(axis=0), P.mean(axis=0), atol=1e-12)


def test_a_rolled_shape_is_followed_in_one_cycle():
    """A 12 deg roll about a support edge (as a tip leaves the shape): one flooded cycle brings
    every module's residual to noise level, where the ADMM estimate needs many (bench_tracking)."""
    robot = load_robot('tetrakis')
    agents = _agents(robot)
    machines = [CycleMachine(a, verdict_rounds=module_graph(robot).diameter()) for a in agents]
    rng = np.random.default_rng(5)
    run_network_cycle(machines, robot, robot.x0, 0, rng=rng)
    a, b = robot.support[:2]
    axis = robot.x0[b] - robot.x0[a]
    axis /= np.linalg.norm(axis)
    th = np.deg2rad(12.0)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    Rm = np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K
    x = (robot.x0 - robot.x0[a]) @ Rm.T + robot.x0[a]
    fins = run_network_cycle(machines, robot, x, 1, rng=rng, support=(a, b))
    assert len(fins) == robot.n_modules
    assert max(f.result.residual for f in fins.values()) < 1e-9
    # the pivot feet kept their place (feet do not slide), so the estimate is the rolled shape
    x_hat = fins[0].result.x_hat
    np.testing.assert_allclose(x_hat, x, atol=1e-9)
    assert {f.est_iterations for f in fins.values()} == {module_graph(robot).diameter()}


def test_catch_up_rounds_do_not_apply_to_the_flooded_estimate():
    robot = load_robot('octahedron')
    agent = _agents(robot)[0]
    cyc = ModuleCycle(agent, exact_measurement(robot, 0, robot.x0), extra_est=12)
    assert cyc.extra_est == 0
    assert cyc.phases[0].iterations == module_graph(robot).diameter()


def test_a_message_of_another_length_aborts_the_cycle():
    from admm_node.rounds import CycleAbort
    robot = load_robot('octahedron')
    agent = _agents(robot)[0]
    agent.begin_estimation(exact_measurement(robot, 0, robot.x0))
    with pytest.raises(CycleAbort, match='flooded estimate: flooding round 0'):
        agent.estimation_step(np.zeros((agent.degree, robot.n * 3)))


def test_rejected_inputs():
    robot = load_robot('octahedron')
    lay = measurement_layout(robot)
    nb = measured_vertices(robot, 0)
    v = robot.modules[0].vertex
    rel = robot.x0[list(nb)] - robot.x0[v]
    with pytest.raises(AdmmError, match='measured vertices'):
        lay.pack(0, (v,) + tuple(nb[1:]), rel)
    with pytest.raises(AdmmError, match='NaN or inf'):
        lay.pack(0, nb, np.full_like(rel, np.nan))
    with pytest.raises(AdmmError, match='cannot hold the anchor'):
        lay.pack(0, nb, rel, [Anchor((v + 1) % robot.n, 0, 0.0)])
    with pytest.raises(AdmmError, match='anchor value'):
        lay.pack(0, nb, rel, [Anchor(v, 0, np.inf)])
    T = np.array([lay.pack(j, measured_vertices(robot, j),
                           robot.x0[list(measured_vertices(robot, j))]
                           - robot.x0[robot.modules[j].vertex]) for j in range(robot.n_modules)])
    with pytest.raises(AdmmError, match='table of shape'):
        lay.solve(T[:-1], robot.x0.reshape(-1))
    bad = T.copy()
    bad[2, 0] = np.nan
    with pytest.raises(AdmmError, match='table contains NaN'):
        lay.solve(bad, robot.x0.reshape(-1))
    with pytest.raises(AdmmError, match='previous estimate'):
        lay.solve(T, robot.x0.reshape(-1)[:-1])
    with pytest.raises(ValueError, match='at least one agent'):
        MeasurementLayout(3, 2, [], [])
    with pytest.raises(ValueError, match='measures its own vertex'):
        MeasurementLayout(3, 2, [0, 1], [[0, 1], [2]])
    with pytest.raises(ValueError, match=r'vertices 0\.\.2'):
        MeasurementLayout(3, 2, [0, 1], [[1, 5], [2]])
    with pytest.raises(ValueError, match='estimate_method must be one of'):
        ModuleAgent(robot, 0, AgentSettings(estimate_method='kalman'))
