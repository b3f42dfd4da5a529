"""Comparison study (sec. 2.8): the cost 2.40 is the same quantity for greedy runs and gait
primitives (closed forms), split runs merge back into the single run, waypoints as described."""
import json
from types import SimpleNamespace

import numpy as np
import pytest

from truss_planner.greedy import trajectory_cost
from truss_planner.greedy.rows import RIGIDITY_ROWS
from truss_planner.study import (merge_results, parse_args, path_length,
                                 primitive_interval_cost, random_waypoints, rigid_align,
                                 summarize, with_rigidity_normalisation)

EDGES = np.array([[0, 1], [1, 2], [2, 0], [0, 3], [1, 3], [2, 3]])
X0 = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.8, 0.0], [0.5, 0.3, 0.7]])


def _lengths(x):
    return np.linalg.norm(x[EDGES[:, 0]] - x[EDGES[:, 1]], axis=1)


def _rot(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def test_uniform_scaling_closed_form():
    # x(t) = (1 + a t) x0 over N equal intervals in unit time: L_dot = a L0 exactly, so
    # J = int_0^1 a^2 ||L0||^2 dt / d = a^2 ||L0||^2 / d, whatever N
    a, d = 0.3, 2.5
    for N in (1, 4, 9):
        X = [(1.0 + a * j / N) * X0 for j in range(N + 1)]
        assert (trajectory_cost(X, EDGES, d)
                == pytest.approx(a * a * _lengths(X0) @ _lengths(X0) / d, rel=1e-12))


def test_rigid_motion_is_free_and_rolls_are_taken_out():
    X = [X0, X0 @ _rot(0.4).T + [0.2, 0.0, 0.0]]
    assert trajectory_cost(X, EDGES, 1.0, [False, True], [X0, X0]) == pytest.approx(0.0, abs=1e-28)
    np.testing.assert_allclose(rigid_align(X[1], X0), X0, atol=1e-12)


def test_primitive_interval_cost_matches_eq_2_30_for_length_linear_intervals():
    # knots: scale up by 10 % in 3 intervals, roll rigidly (tip interval with a 2 % scaling),
    # scale back: every interval scales uniformly, so its integral equals ||dL||^2 (eq. 2.30)
    s = [1.0, 1.033, 1.066, 1.1, 1.122, 1.08, 1.04, 1.0]
    X = [f * X0 for f in s]
    for j in range(4, len(X)):
        X[j] = X[j] @ _rot(1.1).T + [0.0, 0.7, 0.0]          # knots after the tip: rolled
    prim = SimpleNamespace(configurations=np.array(X), edges=EDGES, tip_knots=[3])
    L = np.array([_lengths(x) for x in X])
    eq_2_30 = float(np.sum(np.diff(L, axis=0) ** 2))
    assert primitive_interval_cost(prim) == pytest.approx(eq_2_30, rel=1e-10)


def test_waypoints_and_distance():
    w = random_waypoints(np.random.default_rng(0))
    assert w.shape == (5, 2) and np.all((w >= 0.0) & (w <= 5.0))
    assert path_length([[0, 0], [3, 4], [3, 0]]) == pytest.approx(9.0)


def test_split_runs_merge_into_the_single_run(tmp_path):
    def part(first, n, tag):
        rs = [{'success': bool(k % 2), 'cost': float(first + k), 'steps': 10} for k in range(n)]
        return {'trials': n, 'seed': 0, 'com_step': 0.01, 'first': first,
                'robots': {'k5': {'greedy 2.28': rs,
                                  'two-tiered x': [dict(r, steps=0) for r in rs]}}}
    for first, n, tag in ((0, 3, 'a'), (3, 4, 'b')):
        (tmp_path / tag).mkdir()
        (tmp_path / tag / 'results.json').write_text(json.dumps(part(first, n, tag)))
    m = merge_results([tmp_path / 'b', tmp_path / 'a'], tmp_path / 'out')
    assert m['trials'] == 7 and m['sequences']['k5'] == list(range(7))
    assert [r['cost'] for r in m['robots']['k5']['greedy 2.28']] == [float(k) for k in range(7)]
    assert (tmp_path / 'out' / 'fig2_14.png').stat().st_size > 0
    (tmp_path / 'c').mkdir()
    (tmp_path / 'c' / 'results.json').write_text(json.dumps(part(2, 2, 'c')))
    with pytest.raises(ValueError, match='overlap'):
        merge_results([tmp_path / 'a', tmp_path / 'c'], tmp_path / 'out2')


@pytest.mark.parametrize('argv,cmd,out,trials,seed', [
    (['--out', '/tmp/x', 'figs'], 'figs', '/tmp/x', 100, 0),       # was silently runs/greedy_figs
    (['figs', '--out', '/tmp/y'], 'figs', '/tmp/y', 100, 0),
    (['figs'], 'figs', 'runs/greedy_figs', 100, 0),
    (['--trials', '7', 'compare', '--seed', '3'], 'compare', 'runs/study', 7, 3),
    (['compare', '--trials', '9', '--out', 'o'], 'compare', 'o', 9, 0),
    (['--trials', '5'], None, 'runs/study', 5, 0),
])
def test_study_options_before_or_after_the_subcommand(argv, cmd, out, trials, seed):
    from truss_planner.study import parse_args
    a = parse_args(argv)
    assert (a.cmd, a.out, a.trials, a.seed) == (cmd, out, trials, seed)


def test_trace_normalised_rigidity_option():
    """``--rigidity-normalisation trace``: the planner's rigidity row enforces lambda / sum L^2 >=
    2 x 0.005, so a shape whose trace-normalised index is below 0.005 (and the default one above
    it) is feasible for the default study and not for this one."""
    from truss_kinematics.constraints import is_feasible
    from truss_kinematics.model import load_robot
    from truss_kinematics.rigidity import rigidity_index
    from truss_planner.greedy import FeasibilityRows
    robot = load_robot('octahedron_lar')
    assert with_rigidity_normalisation(robot) is robot
    tr = with_rigidity_normalisation(robot, 'trace')
    assert tr.limits.rigidity_index_min == 2 * robot.limits.rigidity_index_min
    assert tr.limits.length_max == robot.limits.length_max and tr.edges is robot.edges
    assert with_rigidity_normalisation(robot, 'trace', 0.02).limits.rigidity_index_min == 0.04
    assert with_rigidity_normalisation(robot, limit=0.02).limits.rigidity_index_min == 0.02
    rows = FeasibilityRows(tr, True)
    assert rows.lower[rows.groups == 'rigidity'].tolist() == [0.01] * RIGIDITY_ROWS
    # flatten the top triangle towards the bottom one until 0.005 <= lambda / sum L^2 < 0.01
    x = robot.x0.copy()
    lo, hi = 0.0, 1.0
    for _ in range(60):
        f = 0.5 * (lo + hi)
        y = x.copy()
        y[3:, 2] *= f
        rho = rigidity_index(y, robot.edges)
        lo, hi = (f, hi) if rho < 0.0075 else (lo, f)
    assert 0.005 < rho < 0.01
    assert rigidity_index(y, robot.edges, normalisation='trace') < 0.005
    assert is_feasible(robot, y, include=('rigidity',))
    assert not is_feasible(tr, y, include=('rigidity',))
    args = parse_args(['compare', '--rigidity-normalisation', 'trace', '--trials', '3'])
    assert args.rigidity_normalisation == 'trace' and args.trials == 3
    assert parse_args([]).rigidity_normalisation == 'sum_sq'
    assert parse_args(['--rigidity-index-min', '0.02']).rigidity_index_min == 0.02
    assert parse_args([]).rigidity_index_min is None
    assert parse_args([]).fallback is True
    assert parse_args(['compare', '--no-fallback']).fallback is False
    assert parse_args(['--no-fallback', 'compare']).fallback is False
    with pytest.raises(SystemExit):
        parse_args(['--rigidity-normalisation', 'sum'])
    table = summarize({'trials': 1, 'seed': 0, 'com_step': 0.01, 'robots': {},
                       'rigidity_normalisation': 'trace'})
    assert 'normalised by tr(R^T R) = 2 sum L^2' in table


def test_merge_refuses_mixed_rigidity_normalisations(tmp_path):
    def part(first, norm):
        r = {'trials': 1, 'seed': 0, 'com_step': 0.01, 'first': first,
             'robots': {'k5': {'greedy 2.28': [{'success': True, 'cost': 1.0, 'steps': 1}]}}}
        if norm is not None:
            r['rigidity_normalisation'] = norm
        return r
    for tag, first, norm in (('a', 0, None), ('b', 1, 'sum_sq'), ('c', 2, 'trace')):
        (tmp_path / tag).mkdir()
        (tmp_path / tag / 'results.json').write_text(json.dumps(part(first, norm)))
    m = merge_results([tmp_path / 'a', tmp_path / 'b'], tmp_path / 'ab')
    assert m['rigidity_normalisation'] == 'sum_sq' and m['trials'] == 2
    with pytest.raises(ValueError, match='rigidity_normalisation trace differs from sum_sq'):
        merge_results([tmp_path / 'a', tmp_path / 'c'], tmp_path / 'ac')
