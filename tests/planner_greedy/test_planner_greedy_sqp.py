"""SQP (DAQP or warm-started OSQP subproblems) on problems with closed-form answers."""
import numpy as np
import pytest

from truss_planner.sqp import QP_SOLVERS, SQPSettings, SQPSolver


def _disk(z):
    return np.array([z @ z]), 2.0 * z[None, :]


@pytest.mark.parametrize('qp_solver', QP_SOLVERS)
def test_projection_onto_disk_closed_form(qp_solver):
    # min ||z - (2, 2)||^2 s.t. ||z||^2 <= 1  ->  z* = (1, 1)/sqrt(2)
    def fun(z):
        return (float(((z - 2.0) ** 2).sum()), 2.0 * (z - 2.0), 2.0 * np.eye(2))
    res = SQPSolver(2, 1, settings=SQPSettings(qp_solver=qp_solver)).solve(
        np.zeros(2), fun, _disk, np.array([-np.inf]), np.array([1.0]))
    assert res.success, res.message
    np.testing.assert_allclose(res.z, np.full(2, 1.0 / np.sqrt(2.0)), atol=1e-8)
    assert res.max_violation <= 1e-9


@pytest.mark.parametrize('qp_solver', QP_SOLVERS)
def test_equality_on_circle_closed_form(qp_solver):
    # min z0 + z1 s.t. ||z||^2 = 2  ->  z* = (-1, -1)
    def fun(z):
        return (float(z.sum()), np.ones(2), np.zeros((2, 2)))
    solver = SQPSolver(2, 1, settings=SQPSettings(trust_radius=5.0, max_iter=60,
                                                  qp_solver=qp_solver))
    # the objective is linear: the curvature comes from the constraint (hess_c = 2 y I)
    res = solver.solve(np.array([0.5, -0.9]), fun, _disk, np.array([2.0]), np.array([2.0]),
                       hess_c=lambda z, y: 2.0 * y[0] * np.eye(2))
    assert res.success, res.message
    np.testing.assert_allclose(res.z, [-1.0, -1.0], atol=1e-7)


@pytest.mark.parametrize('qp_solver', QP_SOLVERS)
def test_hs071_known_optimum(qp_solver):
    # Hock-Schittkowski 71: f* = 17.0140173 at (1, 4.7429994, 3.8211503, 1.3794082)
    def fun(x):
        f = x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2]
        g = np.array([x[3] * (2 * x[0] + x[1] + x[2]), x[0] * x[3], x[0] * x[3] + 1.0,
                      x[0] * (x[0] + x[1] + x[2])])
        return f, g, np.eye(4)

    def cons(x):
        return (np.array([np.prod(x), x @ x]),
                np.array([[np.prod(np.delete(x, i)) for i in range(4)], 2.0 * x]))

    solver = SQPSolver(4, 2, A_lin=np.eye(4), lin_lower=np.ones(4), lin_upper=np.full(4, 5.0),
                       settings=SQPSettings(max_iter=300, qp_solver=qp_solver))
    res = solver.solve(np.array([1.0, 5.0, 5.0, 1.0]), fun, cons, np.array([25.0, 40.0]),
                       np.array([np.inf, 40.0]))
    assert res.success, res.message
    assert res.f == pytest.approx(17.0140173, abs=1e-5)
    np.testing.assert_allclose(res.z, [1.0, 4.7429994, 3.8211503, 1.3794082], atol=1e-4)


@pytest.mark.parametrize('qp_solver', QP_SOLVERS)
def test_inconsistent_linearisation_uses_elastic_step(qp_solver):
    # z0^2 >= 1 from z0 = 0.1: the linearisation asks for p >= 4.95 but the box allows 1
    def fun(z):
        return (float(z @ z), 2.0 * z, 2.0 * np.eye(1))
    def cons(z):
        return (np.array([z[0] ** 2]), np.array([[2.0 * z[0]]]))
    solver = SQPSolver(1, 1, settings=SQPSettings(trust_radius=1.0, qp_solver=qp_solver))
    res = solver.solve(np.array([0.1]), fun, cons, np.array([1.0]), np.array([np.inf]))
    assert res.success, res.message
    assert solver.elastic_steps >= 1
    np.testing.assert_allclose(res.z, [1.0], atol=1e-8)


def test_infeasible_linear_rows_reported():
    """z0 >= 3 with the box |z| <= 1: the linear rows and the box have no common point."""
    def fun(z):
        return (float(z @ z), 2.0 * z, 2.0 * np.eye(2))
    solver = SQPSolver(2, 1, A_lin=np.array([[1.0, 0.0]]), lin_lower=np.array([3.0]),
                       lin_upper=np.array([np.inf]))
    res = solver.solve(np.zeros(2), fun, _disk, np.array([-np.inf]), np.array([1.0]),
                       bounds=(np.full(2, -1.0), np.full(2, 1.0)))
    assert res.status == 'infeasible'
    assert not res.success
    assert 'no common point' in res.message


def test_linear_rows_feasible_but_the_nonlinear_row_not():
    """z0 >= 3 and ||z||^2 <= 1: the start moves onto the linear row, the disk stays out of
    reach, and the solve says so (not that the linear rows have no common point)."""
    def fun(z):
        return (float(z @ z), 2.0 * z, 2.0 * np.eye(2))
    solver = SQPSolver(2, 1, A_lin=np.array([[1.0, 0.0]]), lin_lower=np.array([3.0]),
                       lin_upper=np.array([np.inf]))
    res = solver.solve(np.zeros(2), fun, _disk, np.array([-np.inf]), np.array([1.0]))
    assert res.status == 'infeasible' and not res.success
    assert res.message.startswith('locally infeasible')
    assert solver.linear_restorations == 1
    assert res.z[0] == pytest.approx(3.0, abs=1e-6)


@pytest.mark.parametrize('a', [1.0, 4.0, 10.0])
def test_a_linear_equality_the_start_misses_is_met_despite_damped_steps(a):
    """min z1^2 + 0.01 z0^2 s.t. z0 = 1, z1 >= a z0^2 from z = 0: optimum (1, a), closed form.
    From a start off the equality, the first step was damped by the curved row and the shrunk
    trust region then excluded the rest of the way to z0 = 1 ('no common point'); starting on
    the linear rows, every step keeps them."""
    def fun(z):
        return (float(z[1] ** 2 + 0.01 * z[0] ** 2), np.array([0.02 * z[0], 2.0 * z[1]]),
                np.diag([0.02, 2.0]))

    def cons(z):
        return np.array([z[1] - a * z[0] ** 2]), np.array([[-2.0 * a * z[0], 1.0]])
    solver = SQPSolver(2, 1, A_lin=np.array([[1.0, 0.0]]), lin_lower=np.array([1.0]),
                       lin_upper=np.array([1.0]), settings=SQPSettings(trust_radius=1.5,
                                                                       max_iter=60))
    res = solver.solve(np.zeros(2), fun, cons, np.array([0.0]), np.array([np.inf]))
    assert res.success, res.message
    np.testing.assert_allclose(res.z, [1.0, a], atol=1e-6)


def test_infeasible_nonlinear_problem_not_accepted():
    # ||z||^2 <= 1 and ||z||^2 >= 4 cannot both hold
    def fun(z):
        return (float(z @ z), 2.0 * z, 2.0 * np.eye(2))
    def cons(z):
        return (np.array([z @ z, z @ z]), np.vstack([2.0 * z, 2.0 * z]))
    solver = SQPSolver(2, 2, settings=SQPSettings(trust_radius=0.5, max_iter=40))
    res = solver.solve(np.array([0.5, 0.5]), fun, cons, np.array([-np.inf, 4.0]),
                       np.array([1.0, np.inf]))
    assert not res.success
    assert res.status in ('infeasible', 'stalled', 'max_iter')
    assert res.max_violation > 0.1


def test_osqp_warm_start_reuses_workspace():
    def fun(z):
        return (float(((z - 2.0) ** 2).sum()), 2.0 * (z - 2.0), 2.0 * np.eye(2))
    solver = SQPSolver(2, 1, settings=SQPSettings(qp_solver='osqp'))
    for r in (1.0, 1.1, 1.2):
        res = solver.solve(np.zeros(2), fun, _disk, np.array([-np.inf]), np.array([r * r]))
        assert res.success
        np.testing.assert_allclose(np.linalg.norm(res.z), r, atol=1e-8)
    assert solver.setups == 1


def test_unknown_qp_solver_rejected():
    with pytest.raises(ValueError, match=r"qp_solver must be one of \('daqp', 'osqp'\), got 'cvx'"):
        SQPSettings(qp_solver='cvx')


@pytest.mark.parametrize('kkt_tol', [1e-8, 1e-6])
def test_first_order_stop_keeps_the_known_optimum(kkt_tol):
    # projection of (2, 2.5) onto the disk ||z||^2 <= 1 intersected with z0 >= 0.7 (linear row):
    # z* = (0.7, sqrt(0.51)); the first-order stop may save the confirming subproblem only
    def fun(z):
        return (float(((z - [2.0, 2.5]) ** 2).sum()), 2.0 * (z - [2.0, 2.5]), 2.0 * np.eye(2))
    def hc(z, y):
        return 2.0 * y[0] * np.eye(2)
    ref = SQPSolver(2, 1, np.array([[1.0, 0.0]]), np.array([0.7]), np.array([np.inf]))
    r0 = ref.solve(np.array([0.8, 0.1]), fun, _disk, np.array([-np.inf]), np.array([1.0]),
                   hess_c=hc)
    fast = SQPSolver(2, 1, np.array([[1.0, 0.0]]), np.array([0.7]), np.array([np.inf]),
                     settings=SQPSettings(kkt_tol=kkt_tol))
    r1 = fast.solve(np.array([0.8, 0.1]), fun, _disk, np.array([-np.inf]), np.array([1.0]),
                    hess_c=hc)
    assert r0.success and r1.success, (r0.message, r1.message)
    np.testing.assert_allclose(r1.z, [0.7, np.sqrt(0.51)], atol=1e-6)
    np.testing.assert_allclose(r0.z, [0.7, np.sqrt(0.51)], atol=1e-8)
    assert r1.iterations <= r0.iterations
    assert r1.max_violation <= 1e-9


def test_active_set_kkt_solve_matches_osqp_and_rejects_wrong_sets():
    """The compiled active-set solve returns the QP optimum when given the optimal active set
    (checked against OSQP, polished) and refuses sets that break a bound or a multiplier sign."""
    import osqp
    import scipy.sparse as sp
    from truss_planner.greedy_kernels import active_set_qp

    rng = np.random.default_rng(7)
    hits = 0
    for _ in range(20):
        n, m = 5, 12
        L = rng.normal(size=(n, n))
        B = L @ L.T + 0.5 * np.eye(n)
        g = rng.normal(size=n)
        A = rng.normal(size=(m, n))
        x0 = rng.normal(size=n)                             # a feasible point: bounds around it
        l = np.full(m, -1e30)
        u = A @ x0 + rng.uniform(0.0, 0.5, m)
        l[0] = u[0] = A[0] @ x0                             # one equality row
        solver = osqp.OSQP()
        solver.setup(sp.csc_matrix(B), g, sp.csc_matrix(A), l, u, verbose=False, polishing=True,
                     eps_abs=1e-10, eps_rel=1e-10, max_iter=20000)
        res = solver.solve(raise_error=False)
        assert res.info.status == 'solved'
        act = np.sign(res.y) * (np.abs(res.y) > 1e-8)
        ok, p, y = active_set_qp(B, g, A, l, u, act, 1e30)
        assert ok
        hits += 1
        np.testing.assert_allclose(p, res.x, atol=1e-7)
        np.testing.assert_allclose(B @ p + g + A.T @ y, 0.0, atol=1e-9)        # stationarity
        assert np.all(A @ p <= u + 1e-9)
        # the empty set (only the equality): accepted only if that point happens to be feasible
        ok0, p0, _ = active_set_qp(B, g, A, l, u, np.zeros(m), 1e30)
        assert ok0 == bool(np.all(A @ p0 <= u + 1e-9 * (1 + np.abs(A @ p0))))
        if np.any(act[1:] != 0):
            assert not ok0 or np.allclose(p0, res.x, atol=1e-7)
            # flipping the side of an active inequality breaks a multiplier sign or a bound
            bad = act.copy()
            k = 1 + int(np.flatnonzero(act[1:] != 0)[0])
            bad[k] = -bad[k]
            assert not active_set_qp(B, g, A, l, u, bad, 1e30)[0]
    assert hits == 20
