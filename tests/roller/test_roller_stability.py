"""Support-polygon rows (roller_node.stability): closed forms, and a centre-of-mass command that
stops in agreement over the support edge instead of tipping."""
import numpy as np
import pytest

from admm_node.consensus import AdmmParams
from admm_node.graphs import module_graph
from roller_node.agent import AgentSettings, ModuleAgent
from roller_node.control_problem import ControlSettings, VertexCommand
from roller_node.cycle import CycleMachine
from roller_node.stability import support_polygon, support_rows
from truss_kinematics.model import load_robot

from roller_testkit import run_network_cycle


def test_rows_of_an_equilateral_support_in_closed_form():
    s = 1.0
    feet = np.array([[0.0, 0.0, 0.0], [s, 0.0, 0.0], [s / 2, s * np.sqrt(3) / 2, 0.0]])
    top = np.array([[s / 2, s * np.sqrt(3) / 6, 0.8]])
    x = np.vstack([feet, top])
    mass = np.ones(4)
    r_in = s * np.sqrt(3) / 6                        # inradius: the COM is over the incentre
    assert sorted(support_polygon(x)) == [0, 1, 2]
    G, h, labels = support_rows(x, mass, gamma=2.0, margin=r_in + 0.01, buffer=0.05)
    assert len(labels) == 3
    np.testing.assert_allclose(h, 2.0 * (r_in - 0.05))
    # moving the whole body by v changes d by n . v: the row is -n . v
    for row, lab in zip(G, labels):
        a, b = (int(t) for t in lab[len('support['):-1].split(','))
        e = x[b, :2] - x[a, :2]
        nrm = np.array([-e[1], e[0]]) / np.linalg.norm(e)
        v = np.array([0.3, -0.2, 0.0])
        assert row @ np.tile(v, 4) == pytest.approx(-nrm @ v[:2])
    G, h, labels = support_rows(x, mass, gamma=2.0, margin=r_in - 0.01, buffer=0.05)
    assert G.shape == (0, 12) and not labels             # far from every edge: no row


def test_a_reference_rolls_the_robot_only_over_the_edge_it_moves_the_centre_of_mass_to():
    """With the tracking velocity: the row of the edge the reference carries the centre of mass
    towards (faster than TIP_SPEED) is left out, every other edge's row is kept; a reference
    moving away from an edge, or too slowly towards it, keeps that edge's row."""
    from admm_node.support_polygon import TIP_SPEED
    s = 1.0
    feet = np.array([[0.0, 0.0, 0.0], [s, 0.0, 0.0], [s / 2, s * np.sqrt(3) / 2, 0.0]])
    x = np.vstack([feet, [[s / 2, s * np.sqrt(3) / 6, 0.8]]])
    mass = np.ones(4)
    margin = s * np.sqrt(3) / 6 + 0.01                     # every edge's row active

    def edges(labels):
        return {tuple(sorted(int(t) for t in lab[8:-1].split(','))) for lab in labels}

    towards_01 = np.tile([0.0, -0.05, 0.0], (4, 1))        # -y: over the edge (0, 1)
    _, _, labels = support_rows(x, mass, 2.0, margin, 0.05, x_dot_ref=towards_01)
    assert edges(labels) == {(0, 2), (1, 2)}
    _, _, labels = support_rows(x, mass, 2.0, margin, 0.05, x_dot_ref=-towards_01)
    assert edges(labels) == {(0, 1)}     # away from (0, 1): towards vertex 2, so over both others
    slow = towards_01 * (0.5 * TIP_SPEED / 0.05)
    _, _, labels = support_rows(x, mass, 2.0, margin, 0.05, x_dot_ref=slow)
    assert len(labels) == 3


def test_fewer_than_three_feet_give_no_polygon():
    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.5, 0.5]])
    assert support_polygon(x) == []
    assert support_rows(x, np.ones(3), 2.0, 1.0, 0.05)[0].shape == (0, 9)


@pytest.mark.slow
def test_com_command_stops_over_the_support_edge_in_agreement():
    """A centre-of-mass velocity command towards +x on the octahedron: the collective moves the
    centre of mass at the commanded speed while far from the edge, then stops about the buffer
    inside the support edge (never beyond it; it may slide along the edge), every module
    applying the same motion."""
    robot = load_robot('octahedron')
    p = AdmmParams(alpha_p=0.3, alpha_r=3.0)
    s = AgentSettings(est_iterations=4, ctrl_iterations=10,
                      est=AdmmParams(alpha_p=1.0, alpha_r=10.0), ctrl=p,
                      control=ControlSettings(support=True))
    agents = [ModuleAgent(robot, i, s) for i in range(robot.n_modules)]
    machines = [CycleMachine(a, verdict_rounds=module_graph(robot).diameter()) for a in agents]
    v_cmd = np.array([0.03, 0.0, 0.0])
    cmds = {0: [VertexCommand('com', -1, v_cmd)]}
    rng = np.random.default_rng(0)
    w = robot.mass / robot.mass.sum()
    x = robot.x0.copy()
    feet = list(robot.support)
    dists, speeds = [], []
    for c in range(200):
        fins = run_network_cycle(machines, robot, x, c, cmds, rng)
        assert all(f.reason == '' for f in fins.values())
        x_dot = fins[0].result.x_dot
        for f in fins.values():
            np.testing.assert_allclose(f.result.x_dot, x_dot, atol=1e-12)
        for a in agents:
            a.predict(x_dot, 0.1)
        x = x + 0.1 * x_dot
        com = w @ x[:, :2]
        speeds.append(np.linalg.norm(w @ x_dot[:, :2]))
        d = []
        for a, b in zip(feet, feet[1:] + feet[:1]):
            e = x[b, :2] - x[a, :2]
            nrm = np.array([-e[1], e[0]]) / np.linalg.norm(e)
            d.append(abs(nrm @ (com - x[a, :2])))
        dists.append(min(d))
    assert np.median(speeds[10:60]) == pytest.approx(0.03, rel=0.1)   # the commanded speed
    assert min(dists) > 0.05 - 0.01                           # never beyond the buffer
    assert dists[-1] < 0.05 + 0.02                             # it did reach the edge
    # and stopped moving towards it (the motion left may slide along the edge, as the
    # constrained optimum of the command does)
    assert abs(dists[-1] - dists[-20]) < 2e-3
