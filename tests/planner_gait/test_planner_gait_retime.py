"""Retimed gait schedules (truss_planner.retime) against the limits they are timed for."""
import numpy as np
import pytest

from truss_kinematics.model import load_robot
from truss_planner.gait import gait_dir, load_gait
from truss_planner.retime import (SpeedLimits, actuator_coordinates, knot_durations, knot_times,
                                  speed_bound_duration)

GAITS = ['octahedron_iso_roll', 'octahedron_roll', 'k5_roll']


def _load(name):
    prim = load_gait(gait_dir() / f'{name}.yaml')
    return prim, load_robot(prim.robot)


def _check_limits(robot, X, T, lim, tips):
    q = actuator_coordinates(robot, X)
    V = np.diff(q, axis=0) / T[:, None]
    assert np.abs(V).max() <= lim.margin * lim.v_max * (1 + 1e-9)
    vv = np.linalg.norm(np.diff(X, axis=0), axis=2).max(axis=1) / T
    vv[list(tips)] = 0.0
    assert vv.max() <= lim.margin * lim.v_vertex * (1 + 1e-9)
    Vp = np.vstack([np.zeros((1, V.shape[1])), V, np.zeros((1, V.shape[1]))])
    jump = np.abs(np.diff(Vp, axis=0)).max(axis=1)
    Tp = np.concatenate([[0.0], T, [0.0]])
    assert np.all(jump <= lim.margin * lim.a_max * 0.5 * (Tp[:-1] + Tp[1:]) * (1 + 1e-9))
    assert np.all(T >= lim.t_min)


@pytest.mark.parametrize('name', GAITS)
@pytest.mark.parametrize('lim', [SpeedLimits(), SpeedLimits(v_max=0.05, a_max=0.05, margin=0.5),
                                 SpeedLimits(v_vertex=0.1, a_max=1.0, margin=1.0)])
def test_every_interval_within_the_limits(name, lim):
    prim, robot = _load(name)
    X = prim.configurations
    T = knot_durations(robot, X, lim, prim.tip_knots)
    assert T.shape == (X.shape[0] - 1,)
    _check_limits(robot, X, T, lim, prim.tip_knots)
    times = knot_times(robot, X, lim, prim.tip_knots)
    np.testing.assert_allclose(np.diff(times), T)
    assert times[0] == 0.0


@pytest.mark.parametrize('name', GAITS)
def test_speed_only_timing_is_the_closed_form_and_beats_no_bound(name):
    """Without the acceleration limit each interval is exactly as long as its fastest actuator
    (or vertex, or t_min) needs: the closed form, computed here from the module positions."""
    prim, robot = _load(name)
    X = prim.configurations
    lim = SpeedLimits(a_max=np.inf, v_vertex=np.inf, margin=1.0, t_min=1e-6)
    T = knot_durations(robot, X, lim)
    q = actuator_coordinates(robot, X)
    expect = np.maximum(np.abs(np.diff(q, axis=0)).max(axis=1) / lim.v_max, lim.t_min)
    np.testing.assert_allclose(T, expect, rtol=1e-12)
    np.testing.assert_allclose(T.sum(), speed_bound_duration(robot, X, lim.v_max), rtol=1e-6)
    # the margin and the acceleration limit only ever lengthen the schedule
    assert knot_durations(robot, X, SpeedLimits(), prim.tip_knots).sum() >= T.sum()


@pytest.mark.parametrize('name', GAITS)
def test_tip_approach_runs_at_its_fraction_of_the_speed_limit(name):
    """Speed-only timing: each approach interval is exactly 1/factor times as long, the others
    are unchanged (closed form), and the full limits still hold everywhere."""
    prim, robot = _load(name)
    X = prim.configurations
    base = dict(a_max=np.inf, v_vertex=np.inf, margin=1.0, t_min=1e-6)
    T0 = knot_durations(robot, X, SpeedLimits(**base), prim.tip_knots)
    lim = SpeedLimits(**base, approach_knots=3, approach_factor=0.25)
    T = knot_durations(robot, X, lim, prim.tip_knots)
    slow = np.zeros(len(T), dtype=bool)
    for k in prim.tip_knots:
        slow[max(0, k - 3):k] = True
    expect = np.where(slow, np.maximum(T0 / 0.25, 1e-6), T0)
    np.testing.assert_allclose(T, expect, rtol=1e-12)
    full = SpeedLimits(approach_knots=3, approach_factor=0.25)
    _check_limits(robot, X, knot_durations(robot, X, full, prim.tip_knots), full, prim.tip_knots)


def test_isoperimetric_coordinates_are_module_positions_and_lar_member_lengths():
    prim, robot = _load('octahedron_iso_roll')
    assert actuator_coordinates(robot, prim.configurations[:2]).shape == (2, robot.n_modules)
    prim, robot = _load('k5_roll')
    assert actuator_coordinates(robot, prim.configurations[:2]).shape == (2, len(robot.edges))


def test_rejected_limits_and_shapes():
    with pytest.raises(ValueError, match='v_max must be positive'):
        SpeedLimits(v_max=0.0)
    with pytest.raises(ValueError, match=r'margin must be in \(0, 1\]'):
        SpeedLimits(margin=1.5)
    with pytest.raises(ValueError, match='t_min must be positive'):
        SpeedLimits(t_min=0.0)
    with pytest.raises(ValueError, match='approach_knots must be an integer >= 0'):
        SpeedLimits(approach_knots=-1)
    with pytest.raises(ValueError, match=r'approach_factor must be in \(0, 1\]'):
        SpeedLimits(approach_factor=0.0)
    robot = load_robot('octahedron')
    with pytest.raises(ValueError, match='shape'):
        knot_durations(robot, np.zeros((3, 18)))
