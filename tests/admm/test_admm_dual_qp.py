"""The exact dual local QP step (admm_node.consensus.DualQpStep) against KKT conditions and OSQP."""
import numpy as np
import pytest

from admm_node.consensus import AdmmError, AdmmParams, DualQpStep, QpStep


def _problem(rng, nv=18, g=4):
    B = rng.normal(size=(nv, nv))
    M = B @ B.T + nv * np.eye(nv)
    G = rng.normal(size=(g, nv))
    h = np.abs(rng.normal(size=g)) * 0.1
    rhs = rng.normal(size=nv) * 10.0
    return M, G, h, rhs


@pytest.mark.parametrize('seed', range(20))
def test_solution_satisfies_kkt_and_matches_osqp(seed):
    rng = np.random.default_rng(seed)
    M, G, h, rhs = _problem(rng, g=int(rng.integers(1, 8)))
    x = DualQpStep(np.linalg.inv(M), G, h).solve(rhs)
    # KKT: primal feasible, stationarity with lam >= 0 on the active rows, complementarity
    assert np.all(G @ x <= h + 1e-9)
    grad = M @ x - rhs
    active = np.abs(G @ x - h) < 1e-7
    if active.any():
        lam, *_ = np.linalg.lstsq(G[active].T, -grad, rcond=None)
        assert np.all(lam >= -1e-7)
        np.testing.assert_allclose(G[active].T @ lam, -grad, atol=1e-6)
    else:
        np.testing.assert_allclose(grad, 0.0, atol=1e-8)
    x_osqp = QpStep(M, G, h, eps=1e-11, max_iter=200000).solve(rhs)
    np.testing.assert_allclose(x, x_osqp, atol=1e-6)


def test_dependent_rows_are_solved():
    rng = np.random.default_rng(0)
    M, G, h, rhs = _problem(rng, g=2)
    G = np.vstack([G, G[0]])                  # the same row twice
    h = np.concatenate([h, h[:1]])
    x = DualQpStep(np.linalg.inv(M), G, h).solve(rhs)
    x_osqp = QpStep(M, G, h, eps=1e-11, max_iter=200000).solve(rhs)
    assert np.all(G @ x <= h + 1e-9)
    np.testing.assert_allclose(x, x_osqp, atol=1e-6)


def test_unconstrained_minimiser_when_feasible():
    M = np.eye(3) * 2.0
    x = DualQpStep(np.linalg.inv(M), np.array([[1.0, 0.0, 0.0]]), np.array([10.0])).solve(
        np.array([1.0, 2.0, 3.0]))
    np.testing.assert_allclose(x, [0.5, 1.0, 1.5])


def test_rejects_bad_inputs():
    with pytest.raises(AdmmError, match='non-finite'):
        DualQpStep(np.eye(2), np.array([[np.nan, 0.0]]), np.array([1.0]))
    with pytest.raises(AdmmError, match="qp_method must be 'dual' or 'osqp'"):
        AdmmParams(qp_method='cvx')
