"""The estimate prior (eq. EP, admm_node.estimation.with_prior): closed form of the fixed-gain
filter and the distributed sum equal to the centralised (EP); rejected inputs."""
import numpy as np
import pytest

from conftest import ROBOTS
from truss_kinematics.model import load_robot

from admm_node import estimation as est
from admm_node.centralized import solve_quadratic
from admm_node.consensus import AdmmError, LocalProblem
from admm_node.graphs import vertex_graph


def test_one_coordinate_is_the_weighted_mean_of_measurement_and_prediction():
    """``min (x - z)^2 + w (x - p)^2`` is ``x = (z + w p) / (1 + w)``."""
    z, p, w = 0.3, -0.1, 4.0
    prob = LocalProblem(1, np.eye(1), np.array([-z]))
    x = solve_quadratic([est.with_prior(prob, np.array([p]), [0], w)])
    assert x[0] == pytest.approx((z + w * p) / (1 + w), abs=1e-12)
    assert est.with_prior(prob, np.array([p]), [0], 0.0) is prob


def test_the_agents_priors_sum_to_the_centralised_filter():
    """Every vertex agent adds the prior on its own vertex: the summed problems' minimiser is
    the centralised (EP) ``argmin sum_i J_i + w ||x - p||^2`` (anchors as equalities), solved
    here from the global normal equations in the anchors' null space."""
    r = load_robot(ROBOTS / 'octahedron_lar.yaml')
    g = vertex_graph(r)
    rng = np.random.default_rng(5)
    meas = est.measure_relative_positions(g, r.x0, 0.01, rng)
    anchors = est.foot_anchors(r.support, r.x0, r.dim)
    probs = est.relative_position_problems(g, meas, anchors)
    p = (r.x0 + 0.02 * rng.standard_normal(r.x0.shape)).reshape(-1)
    w = 3.0
    with_p = [est.with_prior(pr, p, range(m.vertex * 3, m.vertex * 3 + 3), w)
              for pr, m in zip(probs, meas)]
    x = solve_quadratic(with_p)
    H = sum(2 * q.D.T @ q.D for q in probs) + 2 * w * np.eye(p.size)
    gvec = sum(2 * q.D.T @ q.f for q in probs) - 2 * w * p
    A = np.vstack([q.A for q in probs])
    b = np.concatenate([q.b for q in probs])
    K = np.block([[H, A.T], [A, np.zeros((len(b), len(b)))]])
    want = np.linalg.solve(K, np.concatenate([-gvec, b]))[:p.size]
    np.testing.assert_allclose(x, want, atol=1e-9)


@pytest.mark.parametrize('args,match', [
    ((np.zeros(2), [0], -1.0), 'prior weight must be finite and >= 0'),
    ((np.zeros(2), [0], np.nan), 'prior weight must be finite and >= 0'),
    ((np.zeros(3), [0], 1.0), r'prior needs 2 finite values, got shape \(3,\)'),
    ((np.array([np.nan, 0.0]), [0], 1.0), 'prior needs 2 finite values'),
    ((np.zeros(2), [2], 1.0), r'prior coordinates out of range 0..1: \[2\]'),
])
def test_bad_priors_are_rejected(args, match):
    prob = LocalProblem(2, np.eye(2), np.zeros(2))
    with pytest.raises(AdmmError, match=match):
        est.with_prior(prob, *args)
