"""The segment distance (eq. 2.12) shared by truss_kinematics.constraints and the greedy planner:
one implementation, numerically identical (1e-12) to the closed form greedy.py used before,
gradient equal to central differences, used by both callers."""
import numpy as np
import pytest

from conftest import ROBOTS
from truss_kinematics import constraints as cn
from truss_kinematics.model import load_robot
from truss_planner import greedy


def _old_greedy_closed_form(P0, P1, Q0, Q1):
    """Frozen copy of the closed form greedy.py carried before the merge (reference values)."""
    d1, d2, r = P1 - P0, Q1 - Q0, P0 - Q0
    a = np.einsum('ij,ij->i', d1, d1)
    e = np.einsum('ij,ij->i', d2, d2)
    f = np.einsum('ij,ij->i', d2, r)
    c = np.einsum('ij,ij->i', d1, r)
    b = np.einsum('ij,ij->i', d1, d2)
    denom = a * e - b * b
    par = denom <= 1e-12 * a * e
    s = np.where(par, 0.0, np.clip((b * f - c * e) / np.where(par, 1.0, denom), 0.0, 1.0))
    t = (b * s + f) / e
    lo, hi = t < 0.0, t > 1.0
    s = np.where(lo, np.clip(-c / a, 0.0, 1.0), np.where(hi, np.clip((b - c) / a, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    diff = (P0 + s[:, None] * d1) - (Q0 + t[:, None] * d2)
    dist = np.linalg.norm(diff, axis=1)
    u = diff / np.maximum(dist, 1e-300)[:, None]
    grad = np.stack([(1.0 - s)[:, None] * u, s[:, None] * u, -(1.0 - t)[:, None] * u,
                     -t[:, None] * u], axis=1)
    return dist, grad


def _cases(rng, k=400, dim=3):  # 3D; 2D callers drop z
    P = rng.normal(size=(4, k, dim))
    # special cases: parallel, collinear overlapping, end point minima, perpendicular crossings
    base = np.array([1.0, 0.0, 0.0][:dim])
    for q, (o2, l2) in enumerate([((0.0, 1.0, 0.0), 2.0), ((0.5, 0.0, 0.0), 1.0),
                                  ((3.0, 1.0, 0.0), 1.0),
                                  ((-2.0, 0.3, 0.2), 0.5), ((0.2, 1e-3, 0.0), 3.0)]):
        P[0, q] = 0.0
        P[1, q] = base
        P[2, q] = np.array(o2[:dim])
        P[3, q] = np.array(o2[:dim]) + l2 * base
    P[:, 5] = [[-1, 0, 0], [1, 0, 0], [0, -1, 0.5], [0, 1, 0.5]]
    P[:, 6] = [[0, 0, 0], [1, 0, 0], [0.5, 2, 0], [0.5, 1, 0]]
    return P


@pytest.mark.parametrize('dim', [2, 3])
def test_shared_segment_distance_matches_the_old_greedy_form(dim):
    P = _cases(np.random.default_rng(11))
    if dim == 2:
        P = P[..., :2].copy()
        P[:, 5] = [[-1, 0.5], [1, 0.5], [0, -1], [0, -0.5]]  # no crossing in 2D (d = 0 plateau)
    d, g = cn.segment_distance_gradient(*P)
    d0, g0 = _old_greedy_closed_form(*P)
    np.testing.assert_allclose(d, d0, rtol=0, atol=1e-12)
    apart = d > 1e-9
    assert apart.sum() > 300
    np.testing.assert_allclose(g[apart], g0[apart], rtol=0, atol=1e-12)
    # crossing segments (2D, d = 0 up to round-off): zero gradient by convention (the old form
    # normalised a round-off vector); rows at the collision limit are never near d = 0
    assert np.all(g[d <= 1e-12] == 0.0)
    assert dim == 2 or np.all(apart | (d <= 1e-12))
    # the same values as segment_distances (the function the constraint set reported before)
    np.testing.assert_allclose(d, cn.segment_distances(*P)[0], rtol=0, atol=0)


def test_shared_segment_gradient_matches_central_differences():
    rng = np.random.default_rng(5)
    P = rng.normal(size=(4, 60, 3))
    _, g = cn.segment_distance_gradient(*P)
    h = 1e-6
    for e in range(4):
        for c in range(3):
            Pp, Pm = P.copy(), P.copy()
            Pp[e, :, c] += h
            Pm[e, :, c] -= h
            num = (cn.segment_distance_gradient(*Pp)[0]
                   - cn.segment_distance_gradient(*Pm)[0]) / (2 * h)
            np.testing.assert_allclose(g[:, e, c], num, atol=1e-6)


def test_both_callers_use_the_shared_function():
    robot = load_robot(ROBOTS / 'octahedron_lar.yaml')
    rng = np.random.default_rng(2)
    x = robot.x0 + rng.normal(0.0, 0.05, robot.x0.shape)
    rows = greedy.FeasibilityRows(robot)
    v, J = rows.evaluate(x)
    E = robot.edges
    ea, eb = E[rows.pairs[:, 0]], E[rows.pairs[:, 1]]
    d, g = cn.segment_distance_gradient(x[ea[:, 0]], x[ea[:, 1]], x[eb[:, 0]], x[eb[:, 1]])
    np.testing.assert_array_equal(v[rows.groups == 'distance'], d)
    cs = cn.constraints(robot, x, include=('collision',))
    np.testing.assert_array_equal(cs.value, d)                 # same pair order (collision_pairs)
    np.testing.assert_array_equal(cs.g, robot.limits.collision_distance - d)
    assert not hasattr(greedy, 'segment_distance')             # no second copy left in greedy.py
