"""Consensus ADMM core (eqs. 4.15-4.17): local step, harness vs per-agent, vs centralised."""
import numpy as np
import pytest

from admm_node.centralized import solve_quadratic, stack_constraints
from admm_node.consensus import (AdmmError, AdmmParams, Agent, LocalProblem, constraint_violation,
                                 local_step_matrix)
from admm_node.harness import Harness, make_agents, run_agents

RING6 = [(1, 5), (0, 2), (1, 3), (2, 4), (3, 5), (4, 0)]
RING6_CHORD = [(1, 5, 3), (0, 2), (1, 3), (2, 4, 0), (3, 5), (4, 0)]


def random_problems(rng, N=6, nv=5, eq_at=(0, 3), ineq_at=()):
    probs = []
    for i in range(N):
        D = rng.standard_normal((3, nv))
        f = rng.standard_normal(3)
        A = rng.standard_normal((1, nv)) if i in eq_at else None
        b = rng.standard_normal(1) if i in eq_at else None
        G = rng.standard_normal((2, nv)) if i in ineq_at else None
        h = -np.abs(rng.standard_normal(2)) if i in ineq_at else None
        probs.append(LocalProblem(nv, D, f, A, b, G, h))
    return probs


def test_local_step_is_the_argmin_of_4_17():
    rng = np.random.default_rng(1)
    nv = 4
    pr = LocalProblem(nv, rng.standard_normal((3, nv)), rng.standard_normal(3),
                      rng.standard_normal((2, nv)), rng.standard_normal(2))
    ag = Agent(pr, 2, AdmmParams(alpha_p=0.7, alpha_r=1.3), x0=rng.standard_normal(nv))
    ag.p = rng.standard_normal(nv)
    ag.r = rng.standard_normal(2)
    nbrs = rng.standard_normal((2, nv))
    x_prev = ag.x.copy()
    p_prev, r_prev = ag.p.copy(), ag.r.copy()
    ag.step(nbrs)
    # multiplier updates (4.15), (4.16)
    np.testing.assert_allclose(ag.p, p_prev + 0.7 * (2 * x_prev - nbrs.sum(0)), atol=1e-14)
    np.testing.assert_allclose(ag.r, r_prev + 1.3 * (pr.A @ x_prev - pr.b), atol=1e-14)
    # the new x makes the full 4.17 objective stationary: central finite differences
    def obj(x):
        cons = pr.A @ x - pr.b
        return (pr.cost(x) + ag.p @ x + ag.r @ cons
                + 0.7 * sum(np.sum((x - (x_prev + xj) / 2) ** 2) for xj in nbrs)
                + 1.3 * cons @ cons)
    h = 1e-6
    grad = np.array([(obj(ag.x + h * e) - obj(ag.x - h * e)) / (2 * h) for e in np.eye(nv)])
    assert np.max(np.abs(grad)) < 1e-6
    # the printed 4.19/4.20 (no -2 D^T f, D^T D without the factor 2) is a different point
    M_printed = pr.D.T @ pr.D + 2 * 1.3 * pr.A.T @ pr.A + 2 * 0.7 * 2 * np.eye(nv)
    x_printed = np.linalg.solve(M_printed, 2 * 1.3 * pr.A.T @ pr.b - ag.p - pr.A.T @ ag.r
                                + 0.7 * (2 * x_prev + nbrs.sum(0)))
    assert np.linalg.norm(x_printed - ag.x) > 1e-3


def test_local_objective_helper_matches_gradient_zero():
    rng = np.random.default_rng(2)
    pr = LocalProblem(3, rng.standard_normal((2, 3)), rng.standard_normal(2))
    ag = Agent(pr, 3, AdmmParams())
    nbrs = rng.standard_normal((3, 3))
    x_prev = ag.x.copy()
    ag.step(nbrs)
    nb_sum = nbrs.sum(0)
    f0 = ag.local_objective(ag.x, x_prev, nb_sum)
    for e in np.eye(3):
        assert ag.local_objective(ag.x + 1e-3 * e, x_prev, nb_sum) > f0


def test_harness_equals_per_agent_implementation():
    rng = np.random.default_rng(3)
    probs = random_problems(rng)
    params = AdmmParams(alpha_p=0.8, alpha_r=2.0, iterations=60)
    h = Harness(probs, RING6_CHORD, params)
    res = h.run()
    fast = Harness(probs, RING6_CHORD, params).run(residuals=False)   # fused affine map
    agents = make_agents(probs, RING6_CHORD, params)
    X = run_agents(agents, RING6_CHORD, 60)
    assert np.max(np.abs(res.X - X)) < 1e-10
    assert np.max(np.abs(fast.X - X)) < 1e-10


def test_distributed_matches_centralised_and_holds_local_equalities():
    rng = np.random.default_rng(4)
    probs = random_problems(rng)
    x_star = solve_quadratic(probs)
    A, b, _, _ = stack_constraints(probs)
    assert np.max(np.abs(A @ x_star - b)) < 1e-10
    res = Harness(probs, RING6_CHORD, AdmmParams(alpha_p=1.0, alpha_r=3.0, iterations=3000)).run()
    diff = np.max(np.abs(res.X - x_star))
    print(f'max |x_i - x*| = {diff:.2e}')
    assert diff < 1e-6
    for i, p in enumerate(probs):
        assert constraint_violation(p, res.X[i]) < 1e-6


def test_local_inequalities_by_qp_step_match_centralised_qp():
    rng = np.random.default_rng(5)
    probs = random_problems(rng, ineq_at=(1, 4))
    x_star = solve_quadratic(probs)
    _, _, G, h = stack_constraints(probs)
    # the inequalities matter: the unconstrained optimum violates them
    x_free = solve_quadratic([LocalProblem(p.nv, p.D, p.f, p.A, p.b) for p in probs])
    assert np.max(G @ x_free - h) > 1e-3
    res = Harness(probs, RING6, AdmmParams(alpha_p=1.0, alpha_r=3.0, iterations=1500)).run()
    diff = np.max(np.abs(res.X - x_star))
    print(f'max |x_i - x*| = {diff:.2e}')
    assert diff < 1e-5
    for i, p in enumerate(probs):
        assert constraint_violation(p, res.X[i]) < 1e-5
    # the per-agent Agent with its own OSQP step gives the same iterates
    params = AdmmParams(alpha_p=1.0, alpha_r=3.0)
    X = run_agents(make_agents(probs, RING6, params), RING6, 40)
    X2 = Harness(probs, RING6, params).run(40).X
    assert np.max(np.abs(X - X2)) < 1e-6


def test_residual_stopping_and_fixed_iterations():
    rng = np.random.default_rng(6)
    probs = random_problems(rng)
    fixed = Harness(probs, RING6_CHORD, AdmmParams(alpha_p=1.0, alpha_r=3.0, iterations=50)).run()
    assert fixed.iterations == 50 and not fixed.converged
    params = AdmmParams(alpha_p=1.0, alpha_r=3.0, iterations=5000, eps_primal=1e-6,
                        eps_dual=1e-6, eps_constraint=1e-6)
    res = Harness(probs, RING6_CHORD, params).run()
    assert res.converged and res.iterations < 5000
    assert np.all(res.primal[-1] <= 1e-6) and np.all(res.constraint[-1] <= 1e-6)
    assert np.max(np.abs(res.X - solve_quadratic(probs))) < 1e-4


def test_step_matrix_formula():
    rng = np.random.default_rng(7)
    pr = LocalProblem(3, rng.standard_normal((2, 3)), np.zeros(2), rng.standard_normal((1, 3)),
                      [0.])
    M = local_step_matrix(pr, 4, AdmmParams(alpha_p=0.5, alpha_r=2.0))
    np.testing.assert_allclose(M, 2 * pr.D.T @ pr.D + 4.0 * pr.A.T @ pr.A + 4.0 * np.eye(3))


def test_rejected_inputs():
    with pytest.raises(AdmmError, match='D must have shape'):
        LocalProblem(3, np.zeros((2, 4)), np.zeros(2))
    with pytest.raises(AdmmError, match='f must have shape'):
        LocalProblem(3, np.zeros((2, 3)), np.zeros(3))
    with pytest.raises(AdmmError, match='NaN'):
        LocalProblem(2, [[np.nan, 0.0]], [0.0])
    with pytest.raises(AdmmError, match='alpha_p must be a positive'):
        AdmmParams(alpha_p=0.0)
    with pytest.raises(AdmmError, match='at least one neighbour'):
        Agent(LocalProblem(2, np.eye(2), np.zeros(2)), 0, AdmmParams())
    ag = Agent(LocalProblem(2, np.eye(2), np.zeros(2)), 2, AdmmParams())
    with pytest.raises(AdmmError, match=r'expected neighbour vectors of shape \(2, 2\)'):
        ag.step(np.zeros((1, 2)))
    with pytest.raises(AdmmError, match='NaN or inf'):
        ag.step(np.array([[np.nan, 0.0], [0.0, 0.0]]))
    with pytest.raises(AdmmError, match='not symmetric'):
        Harness([LocalProblem(1, [[1.0]], [0.0])] * 3, [(1,), (0, 2), (0,)], AdmmParams())


@pytest.mark.parametrize('eq_at', [(0, 3), ()])
def test_fast_step_fused_map_equals_checked_step(eq_at):
    """Agent.fast_step's fused affine map (one mat-vec) is the iteration 4.15-4.17 of
    Agent.step, for agents with and without equality rows (max difference stated)."""
    rng = np.random.default_rng(11)
    probs = random_problems(rng, eq_at=eq_at)
    params = AdmmParams(alpha_p=0.8, alpha_r=2.0)
    worst = 0.0
    for i, pr in enumerate(probs):
        d = len(RING6_CHORD[i])
        a, b = Agent(pr, d, params), Agent(pr, d, params)
        x0 = rng.standard_normal(pr.nv)
        a.x, b.x = x0.copy(), x0.copy()
        for _ in range(30):
            X = rng.standard_normal((d, pr.nv))
            a.step(X)
            b.fast_step(X)
            for u, v in ((a.x, b.x), (a.p, b.p), (a.r, b.r)):
                worst = max(worst, float(np.max(np.abs(u - v), initial=0.0)))
                np.testing.assert_allclose(v, u, rtol=1e-11, atol=1e-12)
        assert b.iteration == 30
        assert b._F is not None                      # the fused path is the one under test
    print(f'max |fast_step - step| over x, p, r: {worst:.1e}')


def test_fast_step_follows_a_new_problem_and_an_assigned_x():
    """The fused map is rebuilt by warm_start (new problem) and reads x as assigned."""
    rng = np.random.default_rng(12)
    p1, p2 = random_problems(rng, N=2)
    params = AdmmParams(alpha_p=1.0, alpha_r=2.0)
    a, b = Agent(p1, 2, params), Agent(p1, 2, params)
    X = rng.standard_normal((2, p1.nv))
    a.step(X), b.fast_step(X)
    for ag in (a, b):
        ag.warm_start(p2, x=np.arange(p2.nv, dtype=float))
    a.step(X), b.fast_step(X)
    np.testing.assert_allclose(b.x, a.x, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(b.p, a.p, rtol=1e-11, atol=1e-12)
