"""truss_bringup.analysis.convergence on synthetic recorded cycles (pure, no ROS): the per-cycle
distance of the agreed motion from the centralised one against an independent centralised answer
(the sum of the modules' own local problems, solved centrally), the agreed vectors, the holds
and the summary."""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from admm_node.centralized import solve_quadratic
from admm_node.control import ComVelocity, NodeVelocity
from roller_node.control_problem import VertexCommand, control_problem
from roller_node.replay import control_settings, node_parameters
from truss_kinematics.model import load_robot
from truss_bringup.analysis import convergence as cv
from truss_bringup.analysis.cycle_log import CycleLog, PhaseRecord, StatusRow

from conftest import ROBOTS

CYCLE = 7
T_START = 1.0


@pytest.fixture(scope='module')
def octa():
    return load_robot(ROBOTS / 'octahedron.yaml')


def _status(agent, cycle, held=False, reason='', scale=1.0, ref=None, t=1.05, dis=1e-16):
    nan = float('nan')
    return StatusRow(agent=agent, t=t, cycle=cycle, held=held, reason=reason, disagreement=dis,
                     admm_disagreement=2e-3, estimation_disagreement=4e-3,
                     scale=nan if held else scale, residual=0.0, x_dot_ref=ref,
                     estimation_iterations=8, control_iterations=14, cycle_time=0.05)


def _independent(robot, x, com, ref, params):
    """Centralised optimum of the sum of the modules' local problems (what ADMM solves), with
    the centre-of-mass command held by module 0 only and every module tracking ``ref``."""
    st = control_settings(params, ref is not None)
    feet = set(robot.support)
    probs = [control_problem(robot, m, x, robot.modules[m].vertex in feet,
                             [VertexCommand('com', -1, com)] if m == 0 else (), ref, st)
             for m in range(robot.n_modules)]
    return solve_quadratic(probs)


def _log(robot, x_ctrl, ref, scale=1.0, est=None, with_task=True):
    """A run with one recorded cycle: the true shape stays at the robot file's, a centre-of-mass
    task (0.02, 0, 0) m/s since t = 0.5 s, every module reporting ``ref`` and ``scale``, the
    modules' final exchanged vectors ``x_ctrl`` (control) and ``est`` (estimation)."""
    agents = [f'module_{m}' for m in range(robot.n_modules)]
    x = robot.x0
    log = CycleLog(bag=None, dim=robot.dim, t=np.array([0.0, 1.0, 2.0]),
                   x=np.stack([x, x, x]), support=[tuple(robot.support)] * 3,
                   has_x_dot_ref=True)
    log.status = [_status(a, CYCLE, scale=scale, ref=ref) for a in agents]
    est = x.reshape(-1) if est is None else est
    log.phases[(0, CYCLE)] = PhaseRecord(start={a: T_START for a in agents},
                                         final={a: (7, est.copy()) for a in agents})
    log.phases[(1, CYCLE)] = PhaseRecord(start={a: T_START + 0.03 for a in agents},
                                         final={a: (14, np.asarray(x_ctrl, float).copy())
                                                for a in agents})
    if with_task:
        log.tasks = [(0.5, dict(kind=0, target=-1, value=[0.02, 0.0, 0.0], stamp=0.5,
                                duration=0.0, sequence=1))]
    return log


@pytest.fixture(scope='module')
def case(octa):
    rng = np.random.default_rng(14)
    ref = 0.05 * rng.standard_normal(octa.n * octa.dim)
    params = node_parameters()
    x_star = _independent(octa, octa.x0, np.array([0.02, 0.0, 0.0]), ref, params)
    return ref, params, x_star


def test_agreed_motion_equal_to_centralised_has_zero_distance(octa, case):
    ref, params, x_star = case
    table = cv.cycle_table(_log(octa, x_star, ref), octa, params)
    assert list(table['cycle']) == [CYCLE]
    assert table['motion_distance'][0] < 1e-6
    assert table['motion_distance_scaled'][0] < 1e-6
    assert table['applied_vs_centralised'][0] < 1e-6
    assert table['admm_gap'][0] < 1e-6
    assert table['tracking'][0] == 1.0
    assert table['centralised_speed'][0] == pytest.approx(np.abs(x_star).max(), abs=1e-6)
    assert table['estimation_error'][0] == pytest.approx(0.0, abs=1e-15)
    assert table['control_spread'][0] == 0.0
    assert table['t_start'][0] == T_START
    assert table['reference_spread'][0] == 0.0
    assert table['solver_failures'] == 0


def test_known_perturbation_gives_its_inf_norm(octa, case):
    ref, params, x_star = case
    rng = np.random.default_rng(3)
    d = rng.uniform(-0.01, 0.01, x_star.size)
    d[5] = 0.03                                         # ||d||_inf = 0.03
    scale = 0.5
    table = cv.cycle_table(_log(octa, x_star + d, ref, scale=scale), octa, params)
    assert table['motion_distance'][0] == pytest.approx(0.03, abs=1e-6)
    assert table['motion_distance_scaled'][0] == pytest.approx(scale * 0.03, abs=1e-6)
    applied = np.abs(scale * (x_star + d) - x_star).max()
    assert table['applied_vs_centralised'][0] == pytest.approx(applied, abs=1e-6)
    assert table['scale'][0] == scale


def test_estimation_error_is_the_inf_norm_against_the_true_shape(octa, case):
    ref, params, x_star = case
    e = np.zeros(octa.n * octa.dim)
    e[4] = -0.02
    table = cv.cycle_table(_log(octa, x_star, ref, est=octa.x0.reshape(-1) + e), octa, params)
    assert table['estimation_error'][0] == pytest.approx(0.02, abs=1e-12)
    # one coordinate of one vertex off: the mean offset is e / n on that axis
    n = octa.n
    assert table['shape_error'][0] == pytest.approx(0.02 * (1 - 1 / n), abs=1e-12)
    t = cv.cycle_table(_log(octa, x_star, ref, est=(octa.x0 + [0.05, -0.02, 0.0]).reshape(-1)),
                       octa, params)
    assert t['estimation_error'][0] == pytest.approx(0.05)
    assert t['shape_error'][0] == pytest.approx(0.0, abs=1e-15)


def test_a_flooded_run_takes_its_estimate_from_the_recorded_shares(octa, case):
    """With estimate_method flooded the modules exchange their shares of eq. 4.21, not the
    estimate: the analysis solves the recorded shares as the modules did (here exact
    measurements of a shifted shape: the estimate is that shape, so the error is the shift's)
    and falls back to the exchanged vectors of a run without them."""
    from admm_node.estimation import Anchor
    from roller_node.agent import measured_vertices, measurement_layout
    ref, params, x_star = case
    assert params['estimate_method'] == 'flooded'
    shift = np.zeros((octa.n, 3))
    shift[:, 0] = 0.01
    xs = octa.x0 + shift                          # the whole shape 1 cm along x
    lay = measurement_layout(octa)
    first = {}
    for m in range(octa.n_modules):
        v = octa.modules[m].vertex
        nb = measured_vertices(octa, m)
        anchors = ([Anchor(v, a, float(xs[v, a])) for a in range(3)]
                   if m == min(octa.modules_at_vertex(octa.support[0])) else [])
        first[f'module_{m}'] = lay.pack(m, nb, xs[list(nb)] - xs[v], anchors)
    log = _log(octa, x_star, ref)
    log.phases[(0, CYCLE)].first = first
    table = cv.cycle_table(log, octa, params)
    assert table['estimation_error'][0] == pytest.approx(0.01, abs=1e-12)
    assert table['shape_error'][0] < 1e-12
    assert table['estimation_spread'][0] == 0.0
    # without the shares (an ADMM run): the exchanged estimate (the true shape here)
    table = cv.cycle_table(_log(octa, x_star, ref), octa, params)
    assert table['estimation_error'][0] < 1e-12


def test_admm_gap_is_measured_at_the_agreed_estimate(octa, case):
    """Modules that agree on the optimum of their own (estimated) problem: no ADMM gap (D4),
    and the whole distance from the true-state optimum (D1) is the estimation error's."""
    ref, params, x_star = case
    x_hat = octa.x0 + np.random.default_rng(5).uniform(-0.01, 0.01, octa.x0.shape)
    x_hat[list(octa.support), 2] = 0.0
    x_opt = _independent(octa, x_hat, np.array([0.02, 0.0, 0.0]), ref, params)
    table = cv.cycle_table(_log(octa, x_opt, ref, est=x_hat.reshape(-1)), octa, params)
    assert table['admm_gap'][0] < 1e-6
    assert table['motion_distance'][0] == pytest.approx(np.abs(x_opt - x_star).max(), abs=1e-6)
    assert table['motion_distance'][0] > 1e-4


def test_without_the_task_the_centralised_motion_differs(octa, case):
    """The task replay matters: without the centre-of-mass command the centralised optimum is
    another motion, so the agreed motion of the commanded cycle is measurably off it."""
    ref, params, x_star = case
    table = cv.cycle_table(_log(octa, x_star, ref, with_task=False), octa, params)
    assert table['motion_distance'][0] > 1e-3


def test_held_cycle_applies_nothing(octa, case):
    """A held cycle's status carries no reference: it is replayed from the gait schedule (here
    one whose eq. (GT) reference at the cycle start is exactly ``ref``: constant knot velocity
    ``ref``, on the reference position at the estimate), and nothing was applied."""
    ref, params, x_star = case
    log = _log(octa, x_star, ref)
    v = ref.reshape(octa.n, octa.dim)
    tau, span = 0.4, 10.0
    conf = np.stack([octa.x0 - tau * v, octa.x0 + (span - tau) * v])
    log.gaits = [(0.0, dict(name='g', sequence=1, start=T_START - tau, dim=3, n_vertices=octa.n,
                            n_knots=2, configurations=conf.reshape(-1).tolist(),
                            times=[0.0, span]))]
    log.status = [replace(s, held=True, reason='collective stopped (common motion scale 0)',
                          x_dot_ref=None) for s in log.status]
    table = cv.cycle_table(log, octa, params)
    assert table['scale'][0] == 0.0
    assert table['held_agents'][0] == octa.n_modules
    assert table['tracking'][0] == 1.0
    assert table['motion_distance'][0] < 1e-6
    assert table['applied_vs_centralised'][0] == pytest.approx(np.abs(x_star).max(), abs=1e-6)


def test_reference_spread_of_the_modules_references(octa, case):
    ref, params, x_star = case
    log = _log(octa, x_star, ref)
    delta = np.zeros_like(ref)
    delta[7] = -0.004
    log.status[5] = replace(log.status[5], x_dot_ref=ref + delta)
    table = cv.cycle_table(log, octa, params)
    assert table['reference_spread'][0] == pytest.approx(0.004, abs=1e-15)


def test_agreed_vector_needs_every_agent_at_one_iteration():
    a = {'a': (3, np.array([1.0, 2.0])), 'b': (3, np.array([3.0, 2.5]))}
    x, spread, it = cv.agreed_vector(a, ['a', 'b'])
    np.testing.assert_allclose(x, [2.0, 2.25])
    assert spread == 2.0 and it == 3
    assert cv.agreed_vector(a, ['a', 'b', 'c'])[0] is None
    assert cv.agreed_vector({'a': a['a'], 'b': (2, a['b'][1])}, ['a', 'b'])[0] is None


def test_motion_distances_reject_bad_inputs():
    with pytest.raises(ValueError, match='components'):
        cv.motion_distances(np.zeros(3), np.zeros(4), 1.0)
    with pytest.raises(ValueError, match='scale'):
        cv.motion_distances(np.zeros(3), np.zeros(3), 1.5)


def test_reference_of_cycle_is_the_minimiser_of_the_split_tracking_cost(octa):
    """Modules at a vertex with different references: the summed cost ``sum_i ||x_v - r_i||^2``
    is minimised at the mean (closed form); a module without a reference does not count."""
    v = octa.modules[3].vertex
    at_v = list(octa.modules_at_vertex(v))
    assert len(at_v) >= 2
    rng = np.random.default_rng(0)
    refs = {m: rng.standard_normal(octa.n * octa.dim) for m in at_v}
    refs[max(range(octa.n_modules), key=lambda m: m not in at_v)] = None
    r = cv.reference_of_cycle(octa, refs).reshape(octa.n, octa.dim)
    want = np.mean([refs[m].reshape(octa.n, octa.dim)[v] for m in at_v], axis=0)
    np.testing.assert_allclose(r[v], want)
    assert cv.reference_of_cycle(octa, {0: None}) is None


def test_commands_of_cycle_one_row_per_command(octa):
    v = octa.modules[3].vertex
    cmds = {m: [VertexCommand('com', -1, np.array([0.02, 0.0, 0.0]))] for m in range(3)}
    cmds[3] = [VertexCommand('teleop', v, np.array([0.0, 0.1, 0.0]))]
    out = cv.commands_of_cycle(octa, cmds)
    assert out == [ComVelocity((0.02, 0.0, 0.0)), NodeVelocity(v, (0.0, 0.1, 0.0))]


def test_holds_by_reason_and_summary(octa, case):
    ref, params, x_star = case
    log = _log(octa, x_star, ref)
    log.status += [_status('module_1', 8, held=True, reason='silent neighbour module_4', t=1.2),
                   _status('module_2', 8, held=True, reason='silent neighbour module_5', t=1.3),
                   _status('module_0', 9, held=True, reason='consensus failed (disagreement '
                           '0.0031 > tolerance 0.002)', t=1.4)]
    h = cv.held_by_reason(log.status)
    assert h['agent_cycles'] == octa.n_modules + 3 and h['held'] == 3
    assert h['held_share'] == pytest.approx(3 / (octa.n_modules + 3))
    assert h['by_reason'][0] == {'reason': 'silent neighbour <module>', 'agent_cycles': 2,
                                 'agents': 2, 't_first': 1.2, 't_last': 1.3}
    assert h['by_reason'][1]['reason'] == 'consensus failed (disagreement # > tolerance #)'
    table = cv.cycle_table(log, octa, params)
    s = cv.summarize_convergence(table, log, params, {})
    json.dumps(s)                                       # JSON-ready
    assert s['cycles'] == 1 and s['motion_distance']['n'] == 1
    assert s['disagreement']['median'] == pytest.approx(1e-16)
    assert s['motion_distance']['max'] < 1e-6
    text = '\n'.join(cv.format_convergence(s))
    assert 'unscaled (D1)' in text and 'silent neighbour <module>' in text


def test_stats_closed_form():
    v = np.array([3.0, 1.0, np.nan, 2.0, 10.0])
    s = cv.stats(v)
    assert s == {'n': 4, 'median': 2.5, 'p99': pytest.approx(np.percentile([1, 2, 3, 10], 99)),
                 'max': 10.0}
    assert cv.stats([]) == {'n': 0, 'median': None, 'p99': None, 'max': None}


def test_run_module_params(tmp_path):
    (tmp_path / 'run.json').write_text(json.dumps({'argv': [
        '--seed', '1', '--module-param', 'w_edge=2', '--module-param=agreement=false',
        '--module-param', 'est_iterations=10']}))
    assert cv.run_module_params(tmp_path) == {'w_edge': 2, 'agreement': False,
                                              'est_iterations': 10}
    (tmp_path / 'run.json').write_text(json.dumps({'module_params': {'w_track': 3.0},
                                                   'argv': ['--module-param', 'w_edge=2']}))
    assert cv.run_module_params(tmp_path) == {'w_track': 3.0}
    # a bag directory: run.json of the run folder above it; none there: no overrides
    (tmp_path / 'bag').mkdir()
    assert cv.run_module_params(tmp_path / 'bag') == {'w_track': 3.0}
    (tmp_path / 'other' / 'bag').mkdir(parents=True)
    assert cv.run_module_params(tmp_path / 'other' / 'bag') == {}


def test_lar_robot_rejected():
    lar = load_robot(ROBOTS / 'octahedron_lar.yaml')
    with pytest.raises(ValueError, match='no roller modules'):
        cv.cycle_table(CycleLog(bag=None), lar, node_parameters())


def test_plot_writes_a_png(octa, case, tmp_path):
    ref, params, x_star = case
    table = cv.cycle_table(_log(octa, x_star, ref), octa, params)
    p = cv.plot_convergence(table, tmp_path / 'c.png')
    assert p.is_file() and p.stat().st_size > 1000
