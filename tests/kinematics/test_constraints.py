"""Feasibility constraints: values, analytic Jacobians vs central finite differences, counts."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from truss_kinematics import constraints as cn
from truss_kinematics.model import Limits, robot_from_dict
from truss_kinematics.random_robot import random_minimally_rigid, random_minimally_rigid_graph

from .conftest import central_fd, perturbed, robot


def _seg_dist_brute(p1, q1, p2, q2, k=401):
    """Dense sampling + local refinement reference for eq. 2.12."""
    s = np.linspace(0.0, 1.0, k)
    A = p1 + s[:, None] * (q1 - p1)
    Bp = p2 + s[:, None] * (q2 - p2)
    D = np.linalg.norm(A[:, None] - Bp[None], axis=2)
    i, j = np.unravel_index(np.argmin(D), D.shape)
    from scipy.optimize import minimize
    def f(st):
        return np.linalg.norm(p1 + st[0] * (q1 - p1) - p2 - st[1] * (q2 - p2))
    res = minimize(f, [s[i], s[j]], bounds=[(0, 1), (0, 1)], method='L-BFGS-B',
                   options={'ftol': 1e-15, 'gtol': 1e-12})
    return min(res.fun, D.min())


@pytest.mark.parametrize('seed', range(20))
def test_segment_distance_random(seed):
    rng = np.random.default_rng(seed)
    dim = 2 + seed % 2
    P = rng.uniform(-1, 1, (4, dim))
    d, s, t, diff = cn.segment_distances(*(P[i][None] for i in range(4)))
    assert d[0] == pytest.approx(_seg_dist_brute(*P), abs=1e-7)
    assert 0.0 <= s[0] <= 1.0 and 0.0 <= t[0] <= 1.0


def test_segment_distance_special_cases():
    def e(*v):
        return np.array([v], dtype=float)
    # parallel overlapping
    d, *_ = cn.segment_distances(e(0, 0, 0), e(2, 0, 0), e(1, 1, 0), e(3, 1, 0))
    assert d[0] == pytest.approx(1.0)
    # parallel disjoint (closest are endpoints)
    d, *_ = cn.segment_distances(e(0, 0, 0), e(1, 0, 0), e(3, 1, 0), e(4, 1, 0))
    assert d[0] == pytest.approx(np.hypot(2.0, 1.0))
    # collinear disjoint
    d, *_ = cn.segment_distances(e(0, 0, 0), e(1, 0, 0), e(2, 0, 0), e(5, 0, 0))
    assert d[0] == pytest.approx(1.0)
    # crossing
    d, s, t, _ = cn.segment_distances(e(-1, 0, 0), e(1, 0, 0), e(0, -1, 0.5), e(0, 1, 0.5))
    assert d[0] == pytest.approx(0.5) and s[0] == pytest.approx(0.5) and t[0] == pytest.approx(0.5)
    # endpoint to interior
    d, *_ = cn.segment_distances(e(0, 0, 0), e(1, 0, 0), e(0.5, 2, 0), e(0.5, 1, 0))
    assert d[0] == pytest.approx(1.0)


@pytest.mark.parametrize('name', ['k5', 'octahedron', 'octahedron_lar', 'random7', 'truss_fig45_2d',
                                  'single_tube_2d'])
def test_counts_match_eq_2_13_and_2_15(name):
    r = robot(name)
    pairs = cn.collision_pairs(r.edges, r.n)
    triples = cn.angle_triples(r.edges, r.n)
    assert len(pairs) == cn.collision_count(r.edges, r.n)
    assert len(triples) == cn.angle_count(r.edges, r.n)
    # brute force
    brute_pairs = [(a, b) for a, b in itertools.combinations(range(r.m), 2)
                   if not set(r.edges[a]) & set(r.edges[b])]
    assert sorted(map(tuple, pairs.tolist())) == brute_pairs


def test_counts_known_values():
    # K5: 10 edges, every vertex degree 4 -> 45 - 5*6 = 15 pairs; angles: -10 + 5*16/2 = 30
    k5 = robot('k5')
    assert cn.collision_count(k5.edges, 5) == 15 and cn.angle_count(k5.edges, 5) == 30
    # octahedron: 12 edges, degree 4 -> 66 - 6*6 = 30 pairs; angles -12 + 6*8 = 36
    o = robot('octahedron')
    assert cn.collision_count(o.edges, 6) == 30 and cn.angle_count(o.edges, 6) == 36
    cs = cn.constraints(o, o.x0)
    assert cs.select('collision').sum() == 30 and cs.select('angle').sum() == 36
    assert cs.select('length_min').sum() == 12 and cs.select('ground').sum() == 6


def _check_jacobian(robot_, x, x_prev=None, atol=1e-6, **kw):
    cs = cn.constraints(robot_, x, x_prev, **kw)
    fd = central_fd(lambda y: cn.constraints(robot_, y, x_prev, jacobian=False, **kw).g, x)
    np.testing.assert_allclose(cs.J, fd, atol=atol, rtol=1e-5)
    sp = cn.constraints(robot_, x, x_prev, sparse=True, **kw)
    np.testing.assert_allclose(sp.J.toarray(), cs.J, atol=1e-14)
    return cs


@pytest.mark.parametrize('seed', range(6))
@pytest.mark.parametrize('dim', [2, 3])
def test_all_jacobians_fd_random(seed, dim):
    rng = np.random.default_rng(100 + seed)
    n = 8
    edges = random_minimally_rigid_graph(n, dim, rng)
    x = rng.uniform(-1.5, 1.5, (n, dim))
    r = robot_from_dict({'name': 'fd', 'dim': dim, 'nodes': x.tolist(), 'edges': edges.tolist(),
                         'support': list(range(dim))} | ({'plane': 'vertical'} if dim == 2 else {}),
                        source='<fd>')
    x_prev = x + 0.05 * rng.standard_normal(x.shape)
    cs = _check_jacobian(r, x, x_prev, rigidity=True, ground=True)
    assert set(cs.kind) == set(cn.KINDS)


@pytest.mark.parametrize('name', ['k5', 'octahedron', 'random7'])
def test_jacobians_fd_library(name):
    r = robot(name)
    x = perturbed(r.x0, 21, 0.05)
    _check_jacobian(r, x, r.x0)


def test_values_and_violations():
    r = robot('k5')
    assert cn.violations(r, r.x0) == []
    assert cn.is_feasible(r, r.x0)
    x = r.x0.copy()
    x[3] = [0.0, 0.0, 3.0]                 # apex far up: centre-apex and base-apex edges too long
    lim = Limits(length_max=2.0)
    r2 = robot_from_dict({'name': 'k5', 'dim': 3, 'nodes': r.x0.tolist(), 'edges': r.edges.tolist(),
                          'support': [0, 1, 2], 'limits': dict(vars(lim))})
    v = cn.violations(r2, x)
    longs = [d for d in v if d['constraint'] == 'length_max']
    assert {tuple(d['where']) for d in longs} == {(2,), (5,), (7,), (9,)}  # edges with vertex 3
    d = longs[0]
    e = r2.edges[d['where'][0]]
    other = e[1 - list(e).index(3)]
    assert d['limit'] == 2.0 and d['value'] == pytest.approx(np.linalg.norm(x[3] - x[other]))
    # ground and move
    x = r.x0.copy()
    x[4, 2] = -0.1
    kinds = {d['constraint'] for d in cn.violations(r, x, x_prev=r.x0)}
    assert {'ground', 'move'} <= kinds
    # angle: squeeze an angle below 10 degrees
    x = r.x0.copy()
    x[4] = x[0] + 0.9 * (x[1] - x[0]) + np.array([0.0, 0.0, 0.02])
    ang = [d for d in cn.violations(r, x) if d['constraint'] == 'angle']
    assert ang and all(d['value'] < 10.0 for d in ang)


def test_collision_violation_detected():
    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, -0.5, 0.05], [0.5, 0.5, 0.05]])
    r = robot_from_dict({'name': 'x', 'dim': 3, 'nodes': x.tolist(), 'edges': [[0, 1], [2, 3]],
                         'support': [0, 1, 2], 'limits': {'length_min': 0.1}})
    v = [d for d in cn.violations(r, x, rigidity=False) if d['constraint'] == 'collision']
    assert len(v) == 1 and v[0]['where'] == [0, 1] and v[0]['value'] == pytest.approx(0.05)


def test_random_robot_generator_is_seeded_and_feasible():
    a = random_minimally_rigid(7, 3)
    b = random_minimally_rigid(7, 3)
    np.testing.assert_array_equal(a.x0, b.x0)
    assert a.m == 15 and cn.is_feasible(a, a.x0)
    from truss_kinematics.rigidity import is_minimally_rigid
    assert is_minimally_rigid(a.x0, a.edges)
    c = random_minimally_rigid(6, 4, dim=2)
    assert c.m == 9 and is_minimally_rigid(c.x0, c.edges)


def test_include_and_options_select_rows():
    r = robot('octahedron')
    x = perturbed(r.x0, 31, 0.02)
    full = cn.constraints(r, x, r.x0)
    part = cn.constraints(r, x, r.x0, include=('collision', 'move'))
    assert set(part.kind) == {'collision', 'move'}
    sel = np.isin(full.kind, ['collision', 'move'])
    np.testing.assert_allclose(part.g, full.g[sel])
    np.testing.assert_allclose(part.J, full.J[sel])
    assert list(part.where) == [w for w, k in zip(full.where, sel) if k]
    assert 'rigidity' not in set(cn.constraints(r, x, rigidity=False).kind)
    assert 'ground' not in set(cn.constraints(r, x, ground=False).kind)
    assert 'move' not in set(cn.constraints(r, x).kind)
    assert cn.constraints(r, x, jacobian=False).J is None


def test_ground_rows_follow_the_plane():
    """Default ``ground``: 3D and ``plane: vertical`` robots get ``-y_i <= 0`` for every vertex,
    ``plane: floor`` robots none, so a vertex below y = 0 is a violation only for the former."""
    import dataclasses
    vertical = robot('truss_fig45_2d')
    floor = dataclasses.replace(vertical, plane='floor')
    x = vertical.x0.copy()
    x[2, 1] = -0.05
    cs = cn.constraints(vertical, x, jacobian=False)
    assert int(np.sum(cs.kind == 'ground')) == vertical.n
    assert cn.violations(vertical, x) == [{'constraint': 'ground', 'where': [2], 'value': -0.05,
                                           'limit': 0.0}]
    assert 'ground' not in set(cn.constraints(floor, x, jacobian=False).kind)
    assert cn.is_feasible(floor, x)
    assert 'ground' not in set(cn.constraints(robot('triangle3_2d'), x, jacobian=False).kind)
    assert int(np.sum(cn.constraints(robot('k5'), robot('k5').x0).kind == 'ground')) == 5
