"""Sec. 2.9 study (truss_bringup.dynamics_study): the scaled gait robots, the plan's interpolation,
one primitive executed on the dynamic model at two speeds, and the command line."""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import GAITS

pytest.importorskip('mujoco')

from truss_bringup.dynamics_study import execute, gait_robot, main, plan_position  # noqa: E402
from truss_kinematics.rigidity import edge_lengths  # noqa: E402
from truss_planner.gait.primitive import load_gait  # noqa: E402
from truss_sim.dynamics import DynamicsConfig  # noqa: E402

STUDY = DynamicsConfig(pid_kp=2000.0, pid_ki=2000.0, pid_kd=200.0, drive_inertia=0.05,
                       total_mass=0.0)


def test_gait_robot_has_a_1_m_longest_actuator_and_1_kg_nodes():
    prim = load_gait(GAITS / 'k5_roll.yaml')
    prim.configurations = prim.configurations * 2.5          # any size is scaled back
    robot, X = gait_robot(prim)
    assert edge_lengths(X[0], prim.edges).max() == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(X * 2.5, prim.configurations, atol=1e-12)   # one scale for all
    np.testing.assert_allclose(robot.x0, X[0], atol=0)
    np.testing.assert_array_equal(robot.mass, np.ones(robot.n))
    assert robot.support == tuple(int(v) for v in prim.support[0])


def test_plan_is_linear_between_uniformly_spaced_knots():
    X = np.random.default_rng(0).normal(size=(5, 3, 3))
    T = 8.0                                                   # knots at 0, 2, 4, 6, 8 s
    for j in range(5):
        np.testing.assert_allclose(plan_position(X, T, 2.0 * j), X[j], atol=1e-15)
    np.testing.assert_allclose(plan_position(X, T, 3.0), 0.5 * (X[1] + X[2]), atol=1e-15)
    np.testing.assert_allclose(plan_position(X, T, 6.5), 0.75 * X[3] + 0.25 * X[4], atol=1e-15)
    np.testing.assert_allclose(plan_position(X, T, 20.0), X[4], atol=0)          # held after T
    with pytest.raises(ValueError, match=r'T: execution time must be a positive'):
        execute(load_gait(GAITS / 'k5_roll.yaml'), 0.0, STUDY)


def test_slower_execution_follows_the_plan_more_closely():
    """The octahedron's rolling gait in 2 s and in 8 s: it rolls by itself onto the planned
    support both times (one tip); the error is not counted during the roll (fewer than three
    nodes down: the fall takes about 0.6 s, between 3 % and 40 % of the time); the average error
    is below 1 cm at 8 s (sec. 2.9: below 1 cm from 6 s) and smaller than at 2 s."""
    prim = load_gait(GAITS / 'octahedron_roll.yaml')
    fast, slow = execute(prim, 2.0, STUDY), execute(prim, 8.0, STUDY)
    for run in (fast, slow):
        assert len(run.tips) == 1 and run.reached_planned_support
        assert 0.6 < run.counted_fraction < 0.97
        assert not run.counted[np.argmin(np.abs(run.t - run.tips[0][0])) - 1]  # before landing
    print(f'average error: {fast.mean_error * 100:.2f} cm in 2 s, {slow.mean_error * 100:.2f} cm '
          'in 8 s')
    assert slow.mean_error < 0.01
    assert slow.mean_error < fast.mean_error


def test_command_line_writes_the_figure_and_the_numbers(tmp_path, capsys):
    out = tmp_path / 'dyn'
    assert main(['--gaits', str(GAITS / 'k5_evert.yaml'), '--times', '3', '6',
                 '--out', str(out)]) == 0
    assert (out / 'fig2_15.png').stat().st_size > 10_000
    res = json.loads((out / 'results.json').read_text())
    assert [r['T'] for r in res['runs']] == [3.0, 6.0]
    assert all(r['gait'] == 'k5_evert' and r['tips'] == 1 for r in res['runs'])
    assert res['settings']['kp'] == 2000.0 and res['settings']['node_mass_kg'] == 1.0
    printed = capsys.readouterr().out
    assert '| k5_evert |' in printed and 'k5_evert: worst average error for T >= 6 s' in printed
    assert (out / 'table.md').read_text().startswith('| gait | T = 3 s | T = 6 s |')


@pytest.mark.parametrize('argv, message', [
    (['--times', '-1'], 'execution times must be positive'),
    (['--gaits', str(GAITS / 'octahedron_iso_roll.yaml')], 'isoperimetric robot'),
    (['--gaits', 'no_such_gait.yaml'], 'cannot read gait file'),
    (['--kd', '5000'], 'pid_kd \\* physics_timestep / drive_inertia must be at most 5'),
])
def test_command_line_rejects_bad_arguments(argv, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv + ['--out', str(tmp_path)])
    assert exc.value.code == 2
    import re
    assert re.search(message, capsys.readouterr().err)
