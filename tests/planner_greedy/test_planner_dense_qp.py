"""The SQP's dense subproblem solves (DAQP) against OSQP solved tightly and the KKT conditions,
in the SQP's row order and multiplier convention (``B p + g + A^T y = 0``, ``y > 0`` on an active
upper bound)."""
import numpy as np
import osqp
import pytest
import scipy.sparse as sp

from truss_planner.dense_qp import DAQP_INF, elastic_subproblem, subproblem


def _random_problem(rng, n=6, q=2, p=9):
    L = rng.normal(size=(n, n))
    B = L @ L.T + 0.3 * np.eye(n)
    g = rng.normal(size=n)
    A_lin = rng.normal(size=(q, n))
    J = rng.normal(size=(p, n))
    x0 = rng.uniform(-0.2, 0.2, size=n)                      # a feasible point inside the box
    l_lin = A_lin @ x0
    u_lin = l_lin.copy()
    u_lin[1:] += rng.uniform(0.0, 0.3, q - 1)                # row 0 an equality
    Jx = J @ x0
    l_c = np.where(rng.uniform(size=p) < 0.5, Jx - rng.uniform(0.0, 0.2, p), -DAQP_INF)
    u_c = Jx + rng.uniform(0.0, 0.2, p)
    tl, tu = np.full(n, -0.5), np.full(n, 0.5)
    return B, g, A_lin, J, l_lin, u_lin, l_c, u_c, tl, tu


def _osqp(P, q, A, l, u):
    s = osqp.OSQP()
    s.setup(sp.csc_matrix(P), q, sp.csc_matrix(A), l, u, verbose=False, polishing=True,
            eps_abs=1e-11, eps_rel=1e-11, max_iter=200000)
    res = s.solve(raise_error=False)
    assert res.info.status == 'solved'
    return res.x


@pytest.mark.parametrize('seed', range(8))
def test_subproblem_matches_osqp_and_kkt(seed):
    rng = np.random.default_rng(seed)
    B, g, A_lin, J, l_lin, u_lin, l_c, u_c, tl, tu = _random_problem(rng)
    n = g.size
    l = np.concatenate([l_lin, l_c, tl])
    u = np.concatenate([u_lin, u_c, tu])
    out = subproblem(B, g, np.vstack([A_lin, J]), l, u)
    assert out.status == 'solved' and out.status_polish == 1
    A = np.vstack([A_lin, J, np.eye(n)])
    np.testing.assert_allclose(out.x, _osqp(B, g, A, l, u), atol=1e-7)
    np.testing.assert_allclose(B @ out.x + g + A.T @ out.y, 0.0, atol=1e-9)     # stationarity
    Ax = A @ out.x
    assert np.all(Ax >= l - 1e-9) and np.all(Ax <= u + 1e-9)
    assert np.all(out.y[(out.y > 1e-9)] > 0) and np.all(np.abs(u - Ax)[out.y > 1e-9] < 1e-8)
    assert np.all(np.abs(Ax - l)[out.y < -1e-9] < 1e-8)                       # complementarity


@pytest.mark.parametrize('seed', range(4))
def test_elastic_subproblem_matches_osqp(seed):
    rng = np.random.default_rng(100 + seed)
    B, g, A_lin, J, l_lin, u_lin, l_c, u_c, tl, tu = _random_problem(rng)
    n, q, p = g.size, A_lin.shape[0], J.shape[0]
    l_c = l_c.copy()
    l_c[0] = u_c[0] = J[0] @ np.full(n, 5.0)          # out of the box's reach: needs a slack
    pen = 50.0
    out = elastic_subproblem(B, g, A_lin, J, l_lin, u_lin, l_c, u_c, tl, tu, pen)
    assert out.status == 'solved'
    P = np.zeros((n + p, n + p))
    P[:n, :n] = B
    P[n:, n:] = np.eye(p)
    I = np.eye(p)
    A = np.vstack([np.hstack([A_lin, np.zeros((q, p))]), np.hstack([J, I]), np.hstack([J, -I]),
                   np.hstack([np.eye(n), np.zeros((n, p))]), np.hstack([np.zeros((p, n)), I])])
    lo = np.concatenate([l_lin, l_c, np.full(p, -DAQP_INF), tl, np.zeros(p)])
    hi = np.concatenate([u_lin, np.full(p, DAQP_INF), u_c, tu, np.full(p, DAQP_INF)])
    np.testing.assert_allclose(out.x, _osqp(P, np.concatenate([g, np.full(p, pen)]), A, lo, hi),
                               atol=1e-6)
    assert out.x[n] > 0.1                                      # the unreachable row's slack
    np.testing.assert_allclose(P @ out.x + np.concatenate([g, np.full(p, pen)]) + A.T @ out.y,
                               0.0, atol=1e-8)


def test_infeasible_subproblem_reported():
    # p0 >= 2 and |p0| <= 1 (trust box): no point
    out = subproblem(np.eye(2), np.zeros(2), np.array([[1.0, 0.0]]),
                     np.array([2.0, -1.0, -1.0]), np.array([DAQP_INF, 1.0, 1.0]))
    assert out.status == 'primal infeasible' and out.status_polish == 0
