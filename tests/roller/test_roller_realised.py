"""roller_node.realised: the motion the rollers make of an agreed motion, checked against the
simulator's own quasistatic step (truss_sim.solver) and closed forms."""
import numpy as np
import pytest

from admm_node.control import module_rates
from truss_kinematics.isoperimetric import B_active
from truss_kinematics.model import load_robot
from truss_kinematics.rigidity import edge_lengths, node_velocities, rigidity_matrix
from truss_sim.solver import solve_positions

from roller_node.realised import realised_motion, vertex_speed_scale

TOL_FOOT = 0.02


def _sim_step(robot, x, s_dot, dt):
    """The simulator's quasistatic step for roller rates ``s_dot`` over ``dt``: the positions
    that meet the new edge lengths with the feet held (sliding contact, compliant members)."""
    L = edge_lengths(x, robot.edges)
    L_target = L + dt * (B_active(robot).T @ s_dot[list(robot.active_modules)])
    res = solve_positions(x, robot.edges, L_target, tuple(robot.support), 'sliding',
                          strain_max=0.002)
    assert res.ok, res.reason
    return res.x


@pytest.mark.parametrize('name', ['octahedron', 'tetrakis'])
def test_realised_edge_rates_are_the_simulators_step(name):
    """A random agreed motion (it breaks the tube lengths, as a finite ADMM solve does): the
    edge rates of ``x_real`` equal the length changes of the simulator's step over a short
    ``dt`` divided by ``dt`` (a finite difference of the physics, independent of eq. 2.5), and
    the feet stay put."""
    robot = load_robot(name)
    rng = np.random.default_rng(3)
    x = robot.x0.copy()
    x_dot = rng.normal(scale=0.05, size=x.shape)
    real = realised_motion(robot, x, x_dot, TOL_FOOT)
    assert set(real.feet) == set(int(v) for v in robot.support)
    np.testing.assert_allclose(real.s_dot, module_rates(robot, x, x_dot), atol=0.0)
    dt = 1e-5
    x_next = _sim_step(robot, x, real.s_dot, dt)
    L_rate_sim = (edge_lengths(x_next, robot.edges) - edge_lengths(x, robot.edges)) / dt
    L_rate = rigidity_matrix(x, robot.edges) @ real.x_real.reshape(-1)
    scale = np.max(np.abs(L_rate))
    np.testing.assert_allclose(L_rate, L_rate_sim, atol=1e-4 * scale)
    assert np.max(np.abs(real.x_real[list(robot.support), 2])) < 1e-9 * scale
    # the agreed motion itself does not keep these rates: the check is not trivial
    L_rate_agreed = rigidity_matrix(x, robot.edges) @ x_dot.reshape(-1)
    assert np.max(np.abs(L_rate_agreed - L_rate_sim)) > 0.1 * scale


def test_a_realisable_motion_is_its_own_realisation():
    """Node velocities made by some roller rates (eq. 2.5) are realised as they are, with the
    same rates (octahedron: minimally rigid, every edge rate realisable)."""
    robot = load_robot('octahedron')
    rng = np.random.default_rng(1)
    s = np.zeros(robot.n_modules)
    s[list(robot.active_modules)] = rng.normal(scale=0.05, size=len(robot.active_modules))
    L_dot = B_active(robot).T @ s[list(robot.active_modules)]
    x_dot = node_velocities(robot.x0, robot.edges, robot.support, L_dot)
    real = realised_motion(robot, robot.x0, x_dot, TOL_FOOT)
    np.testing.assert_allclose(real.x_real, x_dot, atol=1e-12)
    np.testing.assert_allclose(real.s_dot, s, atol=1e-12)


def test_too_few_feet_falls_back_to_the_agreed_motion():
    """Mid-tip the estimate holds two feet: no minimal contact, and the agreed motion is
    judged as it is."""
    robot = load_robot('octahedron')
    x = robot.x0.copy()
    x[robot.support[2], 2] = 0.1
    x_dot = np.random.default_rng(2).normal(scale=0.05, size=x.shape)
    real = realised_motion(robot, x, x_dot, TOL_FOOT)
    assert len(real.feet) == 2
    np.testing.assert_array_equal(real.x_real, x_dot)


def test_vertex_speed_scale_closed_form():
    x = np.array([[0.3, 0.4, 0.0], [0.0, 0.1, 0.0]])      # fastest vertex: 0.5 m/s
    assert vertex_speed_scale(x, 0.25) == pytest.approx(0.5)
    assert vertex_speed_scale(x, 0.5) == 1.0
    assert vertex_speed_scale(x, float('inf')) == 1.0
    assert vertex_speed_scale(np.zeros((2, 3)), 0.1) == 1.0
