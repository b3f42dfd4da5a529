"""Input validation and hold logic of a roller module: every rejected input names its reason."""
import math

import numpy as np
import pytest

from roller_node.safety import (TASK_COM_VELOCITY, TASK_HOLD, TASK_NODE_POSITION,
                                TASK_NODE_VELOCITY,
                                CommandRejected, HoldMonitor, validate_gait, validate_task,
                                validate_vertex_velocity)


def test_vertex_velocity_accepts_and_projects_to_dim():
    v = validate_vertex_velocity([0.05, 0.0, 0.01], [0.0, 0.0, 0.3], dim=3, v_max=0.1)
    np.testing.assert_array_equal(v, [0.05, 0.0, 0.01])
    v2 = validate_vertex_velocity([0.05, -0.02, 0.0], [0.0, 0.0, 0.0], dim=2, v_max=0.1)
    np.testing.assert_array_equal(v2, [0.05, -0.02])


@pytest.mark.parametrize('lin,ang,dim,match', [
    ([math.nan, 0.0, 0.0], [0.0, 0.0, 0.0], 3, r'cmd_vel.linear: component 0 is not finite'),
    ([0.0, math.inf, 0.0], [0.0, 0.0, 0.0], 3, r'cmd_vel.linear: component 1 is not finite'),
    ([0.0, 0.0, 0.0], [0.0, 0.0, -math.inf], 3, r'cmd_vel.angular: component 2 is not finite'),
    ([0.2, 0.0, 0.0], [0.0, 0.0, 0.0], 3, r'speed 0.2 m/s exceeds the limit 0.1'),
    ([0.0, 0.0, 0.01], [0.0, 0.0, 0.0], 2, r'linear.z: must be 0 for a 2D robot'),
])
def test_vertex_velocity_rejections(lin, ang, dim, match):
    with pytest.raises(CommandRejected, match=match):
        validate_vertex_velocity(lin, ang, dim=dim, v_max=0.1)


def _task(**kw):
    base = dict(kind=TASK_COM_VELOCITY, target=-1, value=[0.01, 0.0, 0.0], stamp=10.0,
                duration=0.0, sequence=5, n_vertices=6, dim=3, v_max=0.1, now=10.1, max_age=0.5,
                last_sequence=4)
    base.update(kw)
    return validate_task(**base)


def test_task_accepted_and_expiry():
    t = _task(duration=2.0)
    assert t.kind_name == 'COM_VELOCITY'
    np.testing.assert_array_equal(t.value, [0.01, 0.0, 0.0])
    assert not t.expired(11.9) and t.expired(12.1)
    assert not _task(duration=0.0).expired(1e9)
    n = _task(kind=TASK_NODE_VELOCITY, target=3)
    assert n.target == 3
    h = _task(kind=TASK_HOLD, value=[0.0, 0.0, 0.0])
    assert h.kind == TASK_HOLD


@pytest.mark.parametrize('kw,match', [
    (dict(kind=9), r'kind: unknown kind 9'),
    (dict(sequence=4), r'sequence: 4 is not newer than the last accepted 4'),
    (dict(stamp=5.0), r'stale COM_VELOCITY command \(stamped 5.100 s ago'),
    (dict(stamp=20.0), r'stamped 9.900 s in the future'),
    (dict(stamp=math.nan), r'header.stamp: not finite'),
    (dict(duration=-1.0), r'duration: must be finite and >= 0'),
    (dict(duration=math.inf), r'duration: must be finite and >= 0'),
    (dict(value=[math.nan, 0.0, 0.0]), r'value: component 0 is not finite'),
    (dict(value=[0.5, 0.0, 0.0]), r'COM_VELOCITY speed 0.5 m/s exceeds the limit'),
    (dict(kind=TASK_NODE_VELOCITY, target=6), r'target: vertex 6 does not exist'),
    (dict(kind=TASK_NODE_VELOCITY, target=-1), r'target: vertex -1 does not exist'),
    (dict(target=2), r'target: must be -1 for COM_VELOCITY'),
    (dict(kind=TASK_NODE_POSITION, target=1, duration=0.0), r'NODE_POSITION needs a positive'),
    (dict(dim=2, value=[0.0, 0.0, 0.01]), r'value.z: must be 0 for a 2D robot'),
])
def test_task_rejections(kw, match):
    with pytest.raises(CommandRejected, match=match):
        _task(**kw)


def _gait(**kw):
    n, dim = 2, 2
    base = dict(name='g', sequence=1, start=3.0, dim=dim, n_vertices=n, n_knots=3,
                configurations=[0, 0, 1, 0, 0, 1, 1, 1, 0, 2, 1, 2], times=[0.0, 1.0, 3.0],
                robot_dim=dim, robot_n=n, last_sequence=None)
    base.update(kw)
    return validate_gait(**base)


def test_gait_reference_interpolates_piecewise_linear():
    g = _gait()
    x, xd = g.reference(3.5)   # halfway through the first segment
    np.testing.assert_allclose(x, [[0.0, 0.5], [1.0, 0.5]])
    np.testing.assert_allclose(xd, [[0.0, 1.0], [0.0, 1.0]])
    x, xd = g.reference(5.0)   # halfway through the second segment (2 s long)
    np.testing.assert_allclose(x, [[0.0, 1.5], [1.0, 1.5]])
    np.testing.assert_allclose(xd, [[0.0, 0.5], [0.0, 0.5]])
    x, xd = g.reference(100.0)
    np.testing.assert_allclose(x, [[0.0, 2.0], [1.0, 2.0]])
    assert not xd.any()
    assert g.end == pytest.approx(6.0)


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
    (dict(last_sequence=1), r'sequence: 1 is not newer'),
])
def test_gait_rejections(kw, match):
    with pytest.raises(CommandRejected, match=match):
        _gait(**kw)


def test_hold_monitor_measurement_and_neighbours():
    m = HoldMonitor(measurement_timeout=0.5, neighbour_timeout_wall=1.0, neighbours=(2, 5))
    assert m.measurement_reason(0.0) == 'no measurement received yet'
    m.measurement(10.0)
    assert m.measurement_reason(10.4) == ''
    assert m.measurement_reason(10.6).startswith('stale measurement (0.600 s old')
    m.start(100.0)
    assert m.neighbour_reason(100.9) == ''
    m.heard(2, 100.8)
    assert m.silent_neighbours(101.5) == [5]
    assert m.neighbour_reason(101.5) == 'silent neighbour module_5'
    assert m.neighbour_reason(102.0) == 'silent neighbour module_2, module_5'
    # a new cycle: silence counts from its start (between cycles nobody sends), and a neighbour
    # that then stays quiet is silent again one timeout later
    m.cycle_started(105.0)
    assert m.silent_neighbours(105.9) == []
    m.heard(2, 105.5)
    assert m.silent_neighbours(106.2) == [5]
    assert m.silent_neighbours(106.6) == [2, 5]


def test_hold_monitor_consensus():
    m = HoldMonitor(disagreement_tol=1e-3)
    assert m.consensus_reason(5e-4, True) == ''
    assert m.consensus_reason(5e-4, False).startswith('consensus incomplete')
    assert m.consensus_reason(2e-3, True).startswith('consensus failed (disagreement 0.002')
    assert m.consensus_reason(math.nan, True).startswith('consensus failed (non-finite')


@pytest.mark.parametrize('kw,match', [
    (dict(measurement_timeout=0.0), 'measurement_timeout: must be finite and positive'),
    (dict(neighbour_timeout_wall=math.nan), 'neighbour_timeout_wall: must be finite'),
])
def test_hold_monitor_bad_parameters(kw, match):
    with pytest.raises(ValueError, match=match):
        HoldMonitor(**kw)
