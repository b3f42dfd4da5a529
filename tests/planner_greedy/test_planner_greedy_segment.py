"""The segment distance (eq. 2.12) shared by truss_kinematics.constraints and the greedy planner:
one implementation (and its compiled twin in greedy_kernels), exact against rational arithmetic for
nearly parallel segments at 1e-9..1e-3 rad, equal (1e-12) to the closed form greedy.py used before
where that form is exact, gradient equal to central differences (near-parallel ones in exact
arithmetic), used by both callers."""
import math
from fractions import Fraction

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


# ------------------------------------------------------------------ exact reference
def _exact_dist2(P1, Q1, P2, Q2):
    """Squared segment distance in exact rational arithmetic (the float inputs are exact
    rationals): the minimum of the convex quadratic ``F(s, t) = ||r + s d1 - t d2||^2`` over the
    unit square, which is its stationary point when inside, else on an edge of the square, where
    the 1-D minimiser is the clamped vertex of a parabola."""
    P1, Q1, P2, Q2 = ([v if isinstance(v, Fraction) else Fraction(float(v)) for v in p]
                      for p in (P1, Q1, P2, Q2))
    d1 = [q - p for q, p in zip(Q1, P1)]
    d2 = [q - p for q, p in zip(Q2, P2)]
    r = [p - q for p, q in zip(P1, P2)]

    def dot(u, v):
        return sum(x * y for x, y in zip(u, v))

    a, b, e, c, f, rr = dot(d1, d1), dot(d1, d2), dot(d2, d2), dot(d1, r), dot(d2, r), dot(r, r)

    def F(s, t):
        return a * s * s - 2 * b * s * t + e * t * t + 2 * c * s - 2 * f * t + rr

    def clip(v):
        return min(max(v, Fraction(0)), Fraction(1))

    cands = [(s, clip((f + b * s) / e)) for s in (Fraction(0), Fraction(1))]
    cands += [(clip((b * t - c) / a), t) for t in (Fraction(0), Fraction(1))]
    det = a * e - b * b
    if det != 0:
        s, t = (b * f - c * e) / det, (a * f - b * c) / det
        if 0 <= s <= 1 and 0 <= t <= 1:
            cands.append((s, t))
    return min(F(s, t) for s, t in cands)


def _near_parallel(rng, dim, theta, shift=None, offset=None):
    """Two segments of 0.3-4 m at angle ``theta``, the second moved ``offset`` along a normal
    (3D: normal to both; 2D: in the plane) and ``shift`` along the first; anywhere in a 10 m
    box. Returns P1, Q1, P2, Q2 (dim,) each."""
    u = rng.standard_normal(dim)
    u /= np.linalg.norm(u)
    w = rng.standard_normal(dim)
    w -= (w @ u) * u
    w /= np.linalg.norm(w)
    v = np.cross(u, w) if dim == 3 else w
    L1, L2 = rng.uniform(0.3, 4.0, 2)
    if shift is None:
        shift = rng.uniform(-1.5, 1.5) * 0.5 * (L1 + L2)
    if offset is None:
        offset = 0.0 if rng.random() < 0.25 else 10.0 ** rng.uniform(-8.0, 0.0)
    c1 = rng.uniform(-5.0, 5.0, dim)
    c2 = c1 + offset * v + shift * u
    u2 = math.cos(theta) * u + math.sin(theta) * w
    return c1 - 0.5 * L1 * u, c1 + 0.5 * L1 * u, c2 - 0.5 * L2 * u2, c2 + 0.5 * L2 * u2


def _kernel_distances(P):
    from truss_planner.greedy_kernels import _seg
    return np.array([_seg(*(np.ascontiguousarray(P[j, q]) for j in range(4)))[0]
                     for q in range(P.shape[1])])


@pytest.mark.parametrize('dim', [2, 3])
@pytest.mark.parametrize('impl', ['numpy', 'compiled'])
def test_near_parallel_distance_is_exact(dim, impl):
    """Random sweeps over angles 1e-9..1e-3 rad (log-uniform), offsets 0..1 m and shifts that put
    the minimum inside or at an end point: within 4e-15 m of the exact distance (a parallel
    threshold over-reports it by up to L theta, about 1e-6 m here)."""
    rng = np.random.default_rng(100 + dim)
    k = 300
    P = np.stack([np.stack(_near_parallel(rng, dim, 10.0 ** rng.uniform(-9.0, -3.0)))
                  for _ in range(k)], axis=1)                                  # (4, k, dim)
    exact = np.array([math.sqrt(_exact_dist2(*P[:, q])) for q in range(k)])
    if impl == 'numpy':
        d, s, t, diff = cn.segment_distances(*P)
        assert np.all((0.0 <= s) & (s <= 1.0) & (0.0 <= t) & (t <= 1.0))
        pts = (P[0] + s[:, None] * (P[1] - P[0])) - (P[2] + t[:, None] * (P[3] - P[2]))
        np.testing.assert_allclose(diff, pts, rtol=0, atol=0)
        np.testing.assert_allclose(d, np.linalg.norm(pts, axis=1), rtol=1e-15, atol=0)
    else:
        d = _kernel_distances(P)
    np.testing.assert_allclose(d, exact, rtol=0, atol=4e-15)
    # the sweep does exercise what a parallel threshold gets wrong
    d_old = _old_greedy_closed_form(*P)[0]
    assert np.max(np.abs(d_old - exact)) > 1e-8


@pytest.mark.parametrize('dim', [2, 3])
def test_exactly_parallel_and_general_pairs_are_exact(dim):
    rng = np.random.default_rng(7 + dim)
    P = rng.uniform(-3.0, 3.0, (4, 200, dim))
    par = np.stack([np.stack(_near_parallel(rng, dim, 0.0)) for _ in range(100)], axis=1)
    P = np.concatenate([P, par], axis=1)
    exact = np.array([math.sqrt(_exact_dist2(*P[:, q])) for q in range(P.shape[1])])
    np.testing.assert_allclose(cn.segment_distances(*P)[0], exact, rtol=0, atol=4e-15)
    np.testing.assert_allclose(_kernel_distances(P), exact, rtol=0, atol=4e-15)


@pytest.mark.parametrize('dim, theta', [(2, 1e-3), (2, 1e-5), (2, 1e-7), (2, 1e-9),
                                        (3, 1e-3), (3, 1e-5), (3, 1e-7)])
def test_near_parallel_gradient_matches_exact_differences(dim, theta):
    """The envelope gradient equals central differences of the exact squared distance
    (``dF = 2 d dd``; exact arithmetic, so the step can be 1e-10 L theta, far below the scale
    L theta on which the minimiser moves). Where the closest points are well conditioned: 2D
    side-by-side segments 0.2 m apart (a minimum at the converging end, at every angle); 3D
    crossing segments with an interior minimum at offset ``h = min(0.2, 1e6 theta^2)`` m (an end
    point rounded by 1e-15 m moves the closest points by about ``h 1e-15 / (L theta^2)``, see
    :func:`segment_distances`)."""
    rng = np.random.default_rng(int(-math.log10(theta)) + 10 * dim)
    offset = 0.2 if dim == 2 else min(0.2, 1e6 * theta * theta)
    for _ in range(6):
        shift = rng.uniform(-0.1, 0.1) if dim == 3 else rng.uniform(0.5, 1.0)
        P = np.stack(_near_parallel(rng, dim, theta, shift=shift, offset=offset))
        d, g = cn.segment_distance_gradient(*P[:, None])
        L = float(np.linalg.norm(P[1] - P[0]))
        h = Fraction(1e-10 * L * theta)
        X = [[Fraction(v) for v in p] for p in P.tolist()]
        num = np.zeros((4, dim))
        for e in range(4):
            for c in range(dim):
                Xp = [row[:] for row in X]
                Xm = [row[:] for row in X]
                Xp[e][c] += h
                Xm[e][c] -= h
                num[e, c] = float((_exact_dist2(*Xp) - _exact_dist2(*Xm)) / (2 * h))
        np.testing.assert_allclose(2.0 * d[0] * g[0], num, rtol=0, atol=1e-7 * d[0])
        assert np.abs(g[0]).max() > 0.1


@pytest.mark.parametrize('dim', [2, 3])
def test_shared_segment_distance_matches_the_old_greedy_form(dim):
    P = _cases(np.random.default_rng(11))
    if dim == 2:
        P = P[..., :2].copy()
        P[:, 5] = [[-1, 0.5], [1, 0.5], [0, -1], [0, -0.5]]  # no crossing in 2D (d = 0 plateau)
    d, g = cn.segment_distance_gradient(*P)
    d0, g0 = _old_greedy_closed_form(*P)
    np.testing.assert_allclose(d, d0, rtol=0, atol=1e-12)
    # exactly parallel pairs (case 4: overlapping) have a segment of closest points: both forms
    # return a valid pair there, not necessarily the same one
    unique = np.ones(P.shape[1], dtype=bool)
    unique[4] = False
    apart = (d > 1e-9) & unique
    assert apart.sum() > 300
    np.testing.assert_allclose(g[apart], g0[apart], rtol=0, atol=1e-12)
    # crossing segments (2D, d = 0 up to round-off): zero gradient by convention (the old form
    # normalised a round-off vector); rows at the collision limit are never near d = 0
    assert np.all(g[d <= 1e-12] == 0.0)
    assert dim == 2 or np.all(apart | (d <= 1e-12) | ~unique)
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
