"""The 2D kind of the robot file in the control problem (eqs. 4.28-4.30): a ``plane: vertical``
robot has ground rows (its last coordinate is the height), a ``plane: floor`` one none; the
distributed solve matches the centralised one either way."""
import dataclasses

import numpy as np
import pytest

from conftest import ROBOTS
from truss_kinematics.model import load_robot

from admm_node import control as ctl
from admm_node.centralized import solve_control
from admm_node.consensus import AdmmParams
from admm_node.graphs import vertex_graph
from admm_node.harness import Harness


@pytest.mark.parametrize('plane', ['vertical', 'floor'])
def test_ground_rows_follow_the_plane(plane):
    """truss_fig45_2d as either kind, the task of fig. 4.5 (top vertex 5 at 0.3 m/s in +x, cost
    4.23). Vertex 2 (bottom right, free) rests on y = 0: in the vertical plane its ground row holds
    it there (y velocity 0, the barrier at the limit); on the floor nothing does, and the motion of
    least edge rate takes it to -y at 0.154 m/s."""
    base = load_robot(ROBOTS / 'truss_fig45_2d.yaml')
    assert base.plane == 'vertical'
    r = dataclasses.replace(base, plane=plane)
    spec = ctl.control_spec(r, cost='rate')
    assert spec.ground is (plane == 'vertical')
    assert ctl.control_spec(load_robot(ROBOTS / 'triangle3_2d.yaml')).ground is False
    g = vertex_graph(r)
    cmd = ctl.NodeVelocity(5, (0.3, 0.0))
    probs = ctl.control_problems(spec, g, r.x0, r.support, commands={5: [cmd]})
    labels = [lab for p in probs for lab in p.labels if lab.startswith('ground')]
    assert labels == (['ground[2]'] if plane == 'vertical' else [])
    x_star = solve_control(r, r.x0, r.support, [cmd], cost='rate').reshape(r.n, 2)
    res = Harness(probs, g, AdmmParams(alpha_p=0.25, alpha_r=10.0, iterations=3000)).run()
    np.testing.assert_allclose(res.X.mean(0).reshape(r.n, 2), x_star, atol=2e-3)
    if plane == 'vertical':
        assert abs(x_star[2, 1]) < 1e-9
    else:
        assert x_star[2, 1] == pytest.approx(-0.154, abs=1e-3)
