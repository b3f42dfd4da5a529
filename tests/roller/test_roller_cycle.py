"""roller_node's glue on the shared round machine (pure CycleMachine over admm_node.rounds, whose
own unit tests are tests/admm/test_admm_rounds.py): the module agents finish every cycle under
random delivery, a dead module makes its neighbours abort and the abort reaches the whole
collective naming the root cause, verdict flooding."""
import numpy as np
import pytest

from admm_node.consensus import AdmmParams
from roller_node.agent import AgentSettings, ModuleAgent
from roller_node.cycle import ABORT_ITERATION, PHASE_ESTIMATION, CycleMachine
from truss_kinematics.model import load_robot

from roller_testkit import exact_measurement, run_network_cycle

P = AdmmParams(alpha_p=0.3, alpha_r=3.0)


def _machines(robot, timeout=0.5, method='auto'):
    s = AgentSettings(est_iterations=3, ctrl_iterations=5, est=P, ctrl=P,
                      agreement_method=method)
    return [CycleMachine(ModuleAgent(robot, i, s), round_timeout=timeout)
            for i in range(robot.n_modules)]


# the agreement rounds of the octahedron's module graph: its diameter (3) with flooding, its
# distinct non-zero Laplacian eigenvalues (4) with the finite-time average; 'auto' floods
@pytest.mark.parametrize('method, rounds', [('auto', 3), ('flooding', 3), ('laplacian', 4)])
def test_all_modules_finish_every_cycle_with_random_delivery(method, rounds):
    robot = load_robot('octahedron')
    ms = _machines(robot, method=method)
    rng = np.random.default_rng(0)
    for c in range(3):
        fins = run_network_cycle(ms, robot, robot.x0, c, rng=rng)
        assert sorted(fins) == list(range(12))
        assert all(f.result is not None and f.reason == '' for f in fins.values())
        assert all((f.est_iterations, f.ctrl_iterations) == (3 + rounds, 5 + rounds)
                   for f in fins.values())
        assert max(f.result.disagreement for f in fins.values()) < 1e-12
        if method != 'laplacian':      # every module takes the mean of the same copies
            ref = fins[0].result
            for f in fins.values():
                np.testing.assert_array_equal(f.result.x_dot, ref.x_dot)
                np.testing.assert_array_equal(f.result.x_hat, ref.x_hat)


def test_dead_module_neighbours_time_out_and_everyone_aborts():
    robot = load_robot('octahedron')
    ms = _machines(robot, timeout=0.5)
    rng = np.random.default_rng(2)
    run_network_cycle(ms, robot, robot.x0, 0, rng=rng)          # one normal cycle
    dead = 4
    fins = run_network_cycle(ms, robot, robot.x0, 1, rng=rng, drop={dead}, now_wall=10.0)
    assert not fins                                               # everyone waits for module 4
    nbrs = robot.module_neighbours(dead)
    # the neighbours' monitors report module 4 silent -> they abort and announce it
    queue = []
    for j in nbrs:
        out, fin = ms[j].check_timeout(10.2, silent=[dead])
        assert fin and fin[0].result is None and fin[0].reason == f'silent neighbour module_{dead}'
        assert out and out[0].iteration == ABORT_ITERATION
        np.testing.assert_array_equal(out[0].x, [dead])     # the marker carries the cause
        queue += [(j, o) for o in out]
    # deliver the abort markers: it propagates to every other module within the same cycle
    reasons = {j: f'silent neighbour module_{dead}' for j in nbrs}
    while queue:
        i, o = queue.pop(0)
        for j in robot.module_neighbours(i):
            if j == dead:
                continue
            out, fin = ms[j].receive(i, o.cycle, o.phase, o.iteration, o.x, 10.3)
            queue += [(j, oo) for oo in out]
            for f in fin:
                assert f.result is None
                reasons[j] = f.reason
    assert sorted(reasons) == [j for j in range(12) if j != dead]
    assert all(not ms[j].active for j in reasons)
    assert any('aborted cycle 1' in r for r in reasons.values())
    # every hold reason names the root cause, also two hops away
    assert all(f'module_{dead}' in r for r in reasons.values()), reasons


def test_round_timeout_without_silence():
    robot = load_robot('octahedron')
    ms = _machines(robot, timeout=0.3)
    ms[0].start(0, exact_measurement(robot, 0, robot.x0), 0.0)
    assert ms[0].check_timeout(0.2) == ([], [])
    out, fin = ms[0].check_timeout(0.4)
    assert fin[0].reason.startswith('consensus incomplete: no estimation round 0 of cycle 0 '
                                    'from module_')
    assert out[0].iteration == ABORT_ITERATION


def test_hold_reason_starts_and_aborts_the_cycle():
    robot = load_robot('octahedron')
    ms = _machines(robot)
    out, fin = ms[5].start(7, exact_measurement(robot, 5, robot.x0), 0.0,
                           hold_reason='stale measurement')
    assert fin[0].reason == 'stale measurement' and fin[0].cycle == 7
    assert [o.iteration for o in out] == [ABORT_ITERATION]
    with pytest.raises(ValueError, match='cycle 7 is not after the current cycle 7'):
        ms[5].start(7, None, 0.0)


def test_late_module_joins_the_neighbours_cycle():
    """A neighbour we wait for is already in a later cycle: abort without announcing."""
    robot = load_robot('octahedron')
    ms = _machines(robot)
    ms[0].start(3, exact_measurement(robot, 0, robot.x0), 0.0)
    j = robot.module_neighbours(0)[0]
    out, fin = ms[0].receive(j, 5, PHASE_ESTIMATION, 0, robot.x0.reshape(-1), 0.1)
    assert fin and 'already in cycle 5' in fin[0].reason and not out


def test_bad_round_timeout_rejected():
    robot = load_robot('octahedron')
    with pytest.raises(ValueError, match='round_timeout must be positive'):
        CycleMachine(ModuleAgent(robot, 0), round_timeout=0.0)


def test_external_abort_announces_and_ends_the_cycle():
    robot = load_robot('octahedron')
    ms = _machines(robot)
    ms[2].start(0, exact_measurement(robot, 2, robot.x0), 0.0)
    out, fin = ms[2].abort('no measurement for 2.1 s', [2])
    assert fin[0].reason == 'no measurement for 2.1 s' and not ms[2].active
    assert out[0].iteration == ABORT_ITERATION and out[0].x.tolist() == [2.0]
    assert ms[2].abort('again') == ([], [])



def test_verdict_flooding_makes_everyone_hold_when_one_module_disagrees():
    """Module 5 alone finds the agreement insufficient (tolerance 0; without agreement rounds,
    3 ADMM rounds leave the copies apart); after diameter-many verdict rounds every module knows
    and holds; with a loose tolerance everyone runs."""
    robot = load_robot('octahedron')
    s = AgentSettings(est_iterations=2, ctrl_iterations=3, est=P, ctrl=P, agreement=False)
    for tol5, expect_hold in ((0.0, True), (10.0, False)):
        ms = [CycleMachine(ModuleAgent(robot, i, s), consensus_tol=(tol5 if i == 5 else 10.0),
                           verdict_rounds=3) for i in range(robot.n_modules)]
        from roller_node.control_problem import VertexCommand
        cmds = {3: [VertexCommand('teleop', 3, np.array([0.05, 0.0, 0.0]))]}
        fins = run_network_cycle(ms, robot, robot.x0, 0, cmds, rng=np.random.default_rng(4))
        assert sorted(fins) == list(range(12))
        reasons = {i: f.reason for i, f in fins.items()}
        if expect_hold:
            assert reasons[5].startswith('consensus failed (disagreement')
            assert all(r == 'consensus failed at another module (flooded verdict)'
                       for i, r in reasons.items() if i != 5), reasons
        else:
            assert all(r == '' for r in reasons.values())
        assert all(f.result is not None for f in fins.values())


def test_a_catch_up_cycle_runs_more_estimation_rounds_and_lands_closer():
    """A cycle with ``extra_est`` runs that many more ADMM estimation rounds on every module and,
    after the body moved over its feet under a settled estimate, ends closer to the centralised
    estimate (eq. 4.21 with exact measurements: the true shape) than the cycle without them."""
    import copy
    robot = load_robot('octahedron')
    ms = _machines(robot)
    rng = np.random.default_rng(4)
    x0 = np.array(robot.x0, dtype=float)
    for c in range(6):
        run_network_cycle(ms, robot, x0, c, rng=rng)
    moved = x0.copy()
    moved[:, 0] += 0.05 * np.sin(np.arange(robot.n))     # the shape changed by up to 5 cm
    moved[:, 1] += 0.04 * np.cos(np.arange(robot.n))
    moved[list(robot.support)] = x0[list(robot.support)]   # the feet (anchors) stay
    err = {}
    for extra in (0, 12):
        trial = copy.deepcopy(ms)
        fins = run_network_cycle(trial, robot, moved, 6, rng=np.random.default_rng(5),
                                 extra_est=extra)
        assert sorted(fins) == list(range(12))
        # ADMM rounds, then the 3 flooding rounds of the module graph (its diameter)
        assert all(f.est_iterations == 3 + extra + 3 for f in fins.values())
        x_hat = fins[0].result.x_hat
        assert all(np.allclose(f.result.x_hat, x_hat, atol=1e-12) for f in fins.values())
        err[extra] = float(np.max(np.linalg.norm(x_hat - moved, axis=1)))
    print(f'estimate error after one cycle: {err[0] * 1e3:.2f} mm with 3 rounds, '
          f'{err[12] * 1e3:.2f} mm with 3 + 12')
    assert err[12] < 0.5 * err[0]


def test_catch_up_rounds_grow_with_the_squared_diameter():
    from roller_node.agent import catch_up_rounds
    from admm_node.graphs import module_graph
    assert [catch_up_rounds(d) for d in (1, 3, 6, 8)] == [1, 12, 48, 85]
    diam = {name: module_graph(load_robot(name)).diameter()
            for name in ('octahedron', 'tetrakis', 'disdyakis')}
    assert diam == {'octahedron': 3, 'tetrakis': 6, 'disdyakis': 8}
    with pytest.raises(ValueError, match='diameter must be >= 1, got 0'):
        catch_up_rounds(0)
