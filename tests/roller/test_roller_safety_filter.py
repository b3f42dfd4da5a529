"""roller_node.safety_filter: the roller rates filtered onto every barrier row, checked against an
independent solve of the same problem (scipy SLSQP) and the rows themselves."""
from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import minimize

from admm_node.control import barrier_rows
from truss_kinematics.model import load_robot
from truss_kinematics.rigidity import node_velocities, rigidity_eigen_rows
from truss_kinematics.isoperimetric import B_active

from roller_node.control_problem import ControlSettings, control_spec
from roller_node.pid import Pid, PidGains
from roller_node.realised import realised_motion
from roller_node.safety_filter import realisation_matrix, safety_filter

S_MAX = 0.09


def _in_band(name: str, depth: float):
    """The robot with its rigidity limit moved so that the start shape's smallest eigenvalue is
    ``depth`` above it: inside the barrier's buffer band (buffer 0.006)."""
    r = load_robot(name)
    rho, _, _ = rigidity_eigen_rows(r.x0, r.edges, k=1)
    return replace(r, limits=replace(r.limits, rigidity_index_min=float(rho[0]) - depth))


def test_realisation_matrix_columns_are_node_velocities():
    robot = load_robot('tetrakis')
    M = realisation_matrix(robot, robot.x0, robot.support)
    Ba = B_active(robot)
    for k in (0, 7, 23):
        np.testing.assert_allclose(
            M[:, k], node_velocities(robot.x0, robot.edges, robot.support, Ba[k]).reshape(-1),
            atol=1e-12)


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_filtered_motion_keeps_every_row_and_matches_an_independent_solve(seed):
    robot = _in_band('tetrakis', 0.002)           # below half the buffer: h_safe = 0
    spec, _ = control_spec(robot, ControlSettings(buffer_rigidity=0.006))
    x = robot.x0
    x_dot = np.random.default_rng(seed).normal(scale=0.05, size=x.shape)
    real = realised_motion(robot, x, x_dot, 0.02)
    rows = barrier_rows(spec, x, real.feet)
    G = np.array([r.J for r in rows])
    h = np.array([r.h_safe for r in rows])
    assert np.max(G @ real.x_real.reshape(-1) - h) > 1e-4          # the agreed motion breaks one
    res = safety_filter(robot, spec, x, real.s_dot, real.feet, S_MAX)
    assert res.changed and res.status in (1, 2)
    assert np.all(G @ res.x_real.reshape(-1) <= h + 1e-10)
    assert np.all(np.abs(res.s) <= S_MAX + 1e-12)
    assert np.all(res.s[[i for i in range(robot.n_modules) if robot.modules[i].passive]] == 0.0)
    # the same problem by SLSQP (objective ||M (s - s0)||^2, the same constraints)
    act = list(robot.active_modules)
    M = realisation_matrix(robot, x, real.feet)
    s0 = real.s_dot[act]
    GM = G @ M
    opt = minimize(lambda s: float(np.sum((M @ (s - s0)) ** 2)), np.zeros(len(act)),
                   jac=lambda s: 2.0 * M.T @ (M @ (s - s0)), method='SLSQP',
                   bounds=[(-S_MAX, S_MAX)] * len(act),
                   constraints=[{'type': 'ineq', 'fun': lambda s: h - GM @ s,
                                 'jac': lambda s: -GM}],
                   options={'ftol': 1e-14, 'maxiter': 500})
    assert opt.success
    np.testing.assert_allclose(res.x_real.reshape(-1), M @ opt.x, atol=1e-5)


def test_a_motion_that_keeps_every_row_is_left_as_it_is():
    robot = load_robot('tetrakis')                # far from every limit at its start shape
    spec, _ = control_spec(robot, ControlSettings(buffer_rigidity=0.006))
    x_dot = np.random.default_rng(4).normal(scale=0.02, size=robot.x0.shape)
    real = realised_motion(robot, robot.x0, x_dot, 0.02)
    res = safety_filter(robot, spec, robot.x0, real.s_dot, real.feet, S_MAX)
    assert not res.changed
    np.testing.assert_array_equal(res.s, real.s_dot)
    np.testing.assert_allclose(res.x_real, real.x_real, atol=1e-12)


def test_too_few_feet_is_refused():
    robot = load_robot('octahedron')
    spec, _ = control_spec(robot, ControlSettings())
    with pytest.raises(ValueError, match='3D minimal contact needs 3 support vertices'):
        safety_filter(robot, spec, robot.x0, np.zeros(robot.n_modules), robot.support[:2])


def _commands(gains, s_f, lag):
    """Each active module's motor command: its PID on the filtered rate ``s_f`` as feed-forward,
    its reference ``lag`` ahead of its encoder (the motion of earlier cycles not yet made)."""
    return np.array([Pid(gains).update(s_ref=float(e), s=0.0, dt=0.1, s_dot_ff=float(s)).u
                     for s, e in zip(s_f, lag)])


def test_the_default_motor_command_is_the_filtered_rate_and_a_position_correction_breaks_rows():
    """Only a common scale in [0, 1] of the filtered rates keeps every row (the rows' set is convex
    and holds 0); each module's own position correction is a motion no row checked. The node's
    default gains command the filtered rate itself."""
    from roller_node.roller_node import PARAMS      # the node module imports rclpy
    robot = _in_band('tetrakis', 0.002)
    spec, _ = control_spec(robot, ControlSettings(buffer_rigidity=0.006))
    x = robot.x0
    act = list(robot.active_modules)
    x_dot = np.random.default_rng(0).normal(scale=0.05, size=x.shape)
    real = realised_motion(robot, x, x_dot, 0.02)
    res = safety_filter(robot, spec, x, real.s_dot, real.feet, S_MAX)
    rows = barrier_rows(spec, x, real.feet)
    GM = np.array([r.J for r in rows]) @ realisation_matrix(robot, x, real.feet)
    h = np.array([r.h_safe for r in rows])
    lag = 0.15 * real.s_dot[act]           # the unfiltered motion, 0.15 s of it, not yet made
    default = PidGains(kp=PARAMS['pid_kp'].default, ki=PARAMS['pid_ki'].default,
                       kd=PARAMS['pid_kd'].default, u_max=S_MAX)
    u = _commands(default, res.s[act], lag)
    np.testing.assert_array_equal(u, res.s[act])
    assert np.all(GM @ u <= h + 1e-10)
    u_pid = _commands(PidGains(kp=2.0, ki=0.5, u_max=S_MAX), res.s[act], lag)
    assert np.max(GM @ u_pid - h) > 1e-4
