"""What a vertex agent holds per cycle (admm_node.vertex_commands) and the gait reference it tracks
(admm_node.gait_tracking): closed forms of the interpolation, the tracking law, the ramps, and the
rejected inputs."""
import math

import numpy as np
import pytest

from admm_node.control import ComVelocity, HoldCommand, NodeVelocity
from admm_node.gait_tracking import GaitRejected, interpolate, tracking_velocity, validate_gait
from admm_node.vertex_commands import CommandRejected, VertexCommands, validate_velocity


def _gait(**kw):
    base = dict(name='g', sequence=1, start=3.0, dim=2, n_vertices=2, n_knots=3,
                configurations=[0, 0, 1, 0, 0, 1, 1, 1, 0, 2, 1, 2], times=[0.0, 1.0, 3.0],
                robot_dim=2, robot_n=2, last_sequence=None)
    base.update(kw)
    return validate_gait(**base)


def test_interpolation_is_piecewise_linear_and_clamped():
    g = _gait()
    x, xd = g.reference(3.5)                     # halfway through the first segment
    np.testing.assert_allclose(x, [[0.0, 0.5], [1.0, 0.5]])
    np.testing.assert_allclose(xd, [[0.0, 1.0], [0.0, 1.0]])
    x, xd = g.reference(5.0)                     # halfway through the second (2 s long)
    np.testing.assert_allclose(x, [[0.0, 1.5], [1.0, 1.5]])
    np.testing.assert_allclose(xd, [[0.0, 0.5], [0.0, 0.5]])
    x, xd = g.reference(-1.0)
    np.testing.assert_allclose(x, g.configurations[0])
    assert not xd.any()
    x, xd = interpolate(g.times, g.configurations, 100.0)
    np.testing.assert_allclose(x, g.configurations[-1])
    assert not xd.any()
    assert g.end == pytest.approx(6.0)


def test_tracking_velocity_closed_form_and_cap():
    x_ref = np.array([[0.0, 0.5], [1.0, 0.5]])
    xd_ref = np.array([[0.0, 0.5], [0.0, 0.5]])
    x_hat = np.array([[0.0, 0.4], [1.0, 0.5]])
    np.testing.assert_allclose(tracking_velocity(x_ref, xd_ref, x_hat, 2.0, 1.0),
                               [[0.0, 0.7], [0.0, 0.5]])
    # the cap keeps the direction; a flat x_hat of shape (n*dim,) is accepted
    np.testing.assert_allclose(tracking_velocity(x_ref, xd_ref, x_hat.reshape(-1), 2.0, 0.6),
                               [[0.0, 0.6], [0.0, 0.5]])


@pytest.mark.parametrize('kw,match', [
    (dict(dim=3), r'dim: 3 does not match the robot'),
    (dict(n_vertices=3), r'n_vertices: 3 does not match the robot'),
    (dict(n_knots=0), r'n_knots: need at least one knot'),
    (dict(configurations=[0.0] * 11), r'configurations: 11 values, expected'),
    (dict(times=[0.0, 1.0]), r'times: 2 values, expected n_knots = 3'),
    (dict(times=[0.0, 1.0, 1.0]), r'times: not strictly increasing at knot 2'),
    (dict(times=[-1.0, 1.0, 2.0]), r'first knot time -1.0 is negative'),
    (dict(times=[0.0, math.nan, 2.0]), r'times: component 1 is not finite'),
    (dict(configurations=[0.0] * 5 + [math.inf] + [0.0] * 6), r'configurations: component 5'),
    (dict(start=math.nan), r'header.stamp: not finite'),
    (dict(last_sequence=1), r'sequence: 1 is not newer'),
])
def test_gait_rejections(kw, match):
    with pytest.raises(GaitRejected, match=match):
        _gait(**kw)


@pytest.mark.parametrize('lin,ang,dim,match', [
    ([math.nan, 0, 0], [0, 0, 0], 3, r'linear: component 0 is not finite'),
    ([0, 0, 0], [0, math.inf, 0], 3, r'angular: component 1 is not finite'),
    ([0.5, 0, 0], [0, 0, 0], 3, r'speed 0.5 m/s exceeds the limit 0.3 m/s'),
    ([0, 0, 0.01], [0, 0, 0], 2, r'linear.z: must be 0 for a 2D robot'),
])
def test_teleop_rejections(lin, ang, dim, match):
    with pytest.raises(CommandRejected, match=match):
        validate_velocity(lin, ang, dim, 0.3, what='/vertex_3/cmd_vel')


def test_teleop_is_ramped_up_and_down_and_refused_on_a_foot():
    c = VertexCommands(vertex=3, teleop_timeout=0.5, accel=0.05)
    v = validate_velocity([0.05, 0.0, 0.0], [0, 0, 0], 3, 0.3)
    c.set_teleop(v, 0.0, contact=False)
    assert c.active(0.0, False).commands == [] or \
        np.allclose(c.active(0.0, False).commands[0].velocity, 0.0)
    c.set_teleop(v, 0.4, contact=False)
    a = c.active(0.4, False)                     # 0.4 s at 0.05 m/s^2: 0.02 m/s
    assert a.commands == [NodeVelocity(3, (pytest.approx(0.02), 0.0, 0.0))]
    assert a.sources == ['teleop']
    c.set_teleop(v, 1.5, contact=False)
    assert c.active(1.5, False).commands[0].velocity[0] == pytest.approx(0.05)
    # the operator stopped sending: after the timeout the command ramps down to 0, then ends
    assert c.active(2.1, False).commands[0].velocity[0] == pytest.approx(0.05 - 0.05 * 0.6)
    assert c.active(3.0, False).commands == []
    with pytest.raises(CommandRejected, match=r'vertex 3 is a foot'):
        c.set_teleop(v, 3.0, contact=True)
    c.set_teleop(np.zeros(3), 3.0, contact=True)  # a zero command on a foot is fine


def test_tasks_ramp_from_the_first_stamp_of_a_series_and_expire():
    c = VertexCommands(vertex=0, accel=0.05)
    com = [ComVelocity((0.03, 0.0, 0.0))]
    c.set_task(com, (0, -1), stamp=10.0, duration=1.0)
    assert c.active(10.3, False).commands == [ComVelocity((pytest.approx(0.015), 0.0, 0.0))]
    c.set_task(com, (0, -1), stamp=10.5, duration=1.0)      # the same series: the ramp goes on
    assert c.active(10.9, False).commands == [ComVelocity((pytest.approx(0.03), 0.0, 0.0))]
    assert c.active(11.6, False).commands == []              # expired at 11.5
    c.set_task(com, (0, -1), stamp=20.0, duration=0.0)       # a new series (the last expired)
    assert c.active(20.2, False).commands[0].velocity[0] == pytest.approx(0.01)
    assert c.active(500.0, False).commands[0].velocity[0] == pytest.approx(0.03)   # no expiry
    c.set_task([HoldCommand()], (3, -1), stamp=30.0, duration=0.0)
    a = c.active(30.0, False)
    assert a.commands == [HoldCommand()] and a.sources == ['task hold']
    c.set_task([], (1, 4), stamp=31.0, duration=0.0)         # a node task for another vertex
    assert c.active(31.0, False).commands == []


def test_gait_clock_waits_while_the_collective_holds():
    g = _gait(start=0.0)
    c = VertexCommands(vertex=0)
    c.set_gait(g)
    c.pause_gait(0.5)            # held for half a second: the reference at 1.5 is that of 1.0
    np.testing.assert_allclose(c.active(1.5, False).gait[0], g.reference(1.0)[0])
    assert c.active(1.5, False).sources == ['gait g']
    c.set_gait(g)                # a new schedule restarts the clock
    assert c.gait_delay == 0.0
