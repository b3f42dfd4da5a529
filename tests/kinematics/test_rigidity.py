"""Rigidity matrix, contact, H, node velocities, rigidity tests, master-slave, simplex volume."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from truss_kinematics import rigidity as rg
from truss_kinematics.random_robot import random_minimally_rigid_graph

from .conftest import central_fd, perturbed, robot


def _R_loop(x, edges):
    """Direct construction of R from the definition under eq. 2.3 (one entry at a time)."""
    n, d = x.shape
    R = np.zeros((len(edges), n * d))
    for k, (i, j) in enumerate(edges):
        L = np.sqrt(sum((x[i, c] - x[j, c]) ** 2 for c in range(d)))
        for c in range(d):
            R[k, i * d + c] = (x[i, c] - x[j, c]) / L
            R[k, j * d + c] = (x[j, c] - x[i, c]) / L
    return R


@pytest.mark.parametrize('name', ['k5', 'octahedron', 'truss_fig45_2d', 'single_tube_2d'])
def test_R_matches_loop_and_is_length_jacobian(name):
    r = robot(name)
    x = perturbed(r.x0, 1)
    R = rg.rigidity_matrix(x, r.edges)
    np.testing.assert_allclose(R, _R_loop(x, r.edges), atol=1e-14)
    # eq. 2.3: R is the Jacobian of L(x)
    np.testing.assert_allclose(R, central_fd(lambda y: rg.edge_lengths(y, r.edges), x), atol=1e-7)
    Ru = rg.unscaled_rigidity_matrix(x, r.edges)
    np.testing.assert_allclose(Ru, R * rg.edge_lengths(x, r.edges)[:, None], atol=1e-14)


def test_contact_matrix_rows():
    C = rg.contact_matrix([4, 1, 2], n=5, dim=3)
    assert C.shape == (6, 15)
    assert np.all(C.sum(axis=1) == 1.0)
    assert sorted(np.nonzero(C)[1].tolist()) == sorted([12, 13, 14, 4, 5, 8])
    C2 = rg.contact_matrix([0, 1], n=3, dim=2)
    assert C2.shape == (3, 6) and set(np.nonzero(C2)[1]) == {0, 1, 3}
    assert rg.contact_matrix([0, 1, 2], n=4, dim=3, minimal=False).shape == (9, 12)
    assert rg.contact_matrix([0, 1], n=4, dim=2, minimal=False).shape == (4, 8)


def test_contact_lateral_axis_follows_geometry():
    # feet a, b aligned with y: fixing b in y would leave the rotation about z free
    x = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.5, 0.0], [0.3, 0.4, 0.8]])
    edges = np.array([[i, j] for i in range(4) for j in range(i + 1, 4)])
    H_naive = np.vstack([rg.rigidity_matrix(x, edges), rg.contact_matrix([0, 1, 2], 4, 3)])
    assert rg.numerical_rank(H_naive) < 12
    H = rg.H_matrix(x, edges, [0, 1, 2])
    assert H.shape == (12, 12) and rg.numerical_rank(H) == 12


@pytest.mark.parametrize('name', ['octahedron_lar', 'truss_fig45_2d', 'random7'])
def test_node_velocities_minimally_rigid(name):
    r = robot(name)
    x = perturbed(r.x0, 2, 0.02)
    L_dot = np.random.default_rng(3).standard_normal(r.m)
    x_dot = rg.node_velocities(x, r.edges, r.support, L_dot)
    np.testing.assert_allclose(rg.rigidity_matrix(x, r.edges) @ x_dot.reshape(-1), L_dot,
                               atol=1e-10)
    C = rg.contact_matrix(r.support, r.n, r.dim, x=x)
    np.testing.assert_allclose(C @ x_dot.reshape(-1), 0.0, atol=1e-12)
    # the support feet do not move in the fixed coordinates; foot a not at all
    np.testing.assert_allclose(x_dot[r.support[0]], 0.0, atol=1e-12)


def test_over_constrained_k5_master_slave():
    r = robot('k5')
    x = perturbed(r.x0, 4, 0.02)
    H = rg.H_matrix(x, r.edges, r.support)
    assert H.shape == (16, 15) and rg.numerical_rank(H) == 15
    ms = rg.master_slave_split(H)
    assert len(ms.master) == 15 and len(ms.slave) == 1
    assert ms.slave[0] < r.m                                   # an edge is the slave, not a contact
    U2 = rg.compatibility_matrix(H)
    assert U2.shape == (1, 16)
    # a compatible L_dot: generated from a real motion
    x_dot_true = np.random.default_rng(5).standard_normal(15)
    x_dot_true[[0, 1, 2]] = 0.0
    C = rg.contact_matrix(r.support, r.n, 3, x=x)
    # project the motion onto C x_dot = 0
    P = np.eye(15) - np.linalg.pinv(C) @ C
    x_dot_true = P @ x_dot_true
    L_dot = rg.rigidity_matrix(x, r.edges) @ x_dot_true
    rhs = np.concatenate([L_dot, np.zeros(6)])
    np.testing.assert_allclose(U2 @ rhs, 0.0, atol=1e-10)            # eq. 2.8
    for method in ('lstsq', 'master_slave'):
        x_dot = rg.node_velocities(x, r.edges, r.support, L_dot, method=method)
        np.testing.assert_allclose(x_dot.reshape(-1), x_dot_true, atol=1e-9)
    # eq. 2.10: the slave rate follows from the master rates
    np.testing.assert_allclose(ms.slave_rates(H, rhs[ms.master]), rhs[ms.slave], atol=1e-9)
    # an incompatible L_dot is detected
    bad = L_dot.copy()
    bad[ms.slave[0]] += 0.1
    assert abs((U2 @ np.concatenate([bad, np.zeros(6)]))[0]) > 1e-3


def test_rigidity_verdicts_library():
    assert rg.is_minimally_rigid(robot('octahedron').x0, robot('octahedron').edges)
    k5 = robot('k5')
    assert (rg.is_infinitesimally_rigid(k5.x0, k5.edges)
            and not rg.is_minimally_rigid(k5.x0, k5.edges))
    assert rg.internal_flexes(k5.x0, k5.edges) == 0
    # removing an octahedron edge leaves one internal flex
    o = robot('octahedron_lar')
    assert rg.internal_flexes(o.x0, o.edges[1:]) == 1
    # a planar (coplanar) 3D framework is not infinitesimally rigid
    x = o.x0.copy()
    x[:, 2] = 0.0
    x[3:, :2] *= 1.7
    assert not rg.is_infinitesimally_rigid(x, o.edges)


def test_max_rank_small():
    assert (rg.max_rigidity_rank(2, 3) == 1 and rg.max_rigidity_rank(4, 3) == 6
            and rg.max_rigidity_rank(3, 2) == 3)
    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    assert rg.is_infinitesimally_rigid(x, np.array([[0, 1]]))


@pytest.mark.parametrize('seed', range(5))
@pytest.mark.parametrize('dim', [2, 3])
def test_rigidity_index_gradient_fd(seed, dim):
    rng = np.random.default_rng(seed)
    n = 7
    edges = random_minimally_rigid_graph(n, dim, rng)
    edges = np.vstack([edges, [[0, n - 1]]]) if [0, n - 1] not in edges.tolist() else edges
    x = rng.uniform(-1.0, 1.0, (n, dim))
    rho, g = rg.rigidity_index_gradient(x, edges)
    assert rho == pytest.approx(rg.rigidity_index(x, edges), rel=1e-12)
    np.testing.assert_allclose(g.reshape(1, -1), central_fd(lambda y: rg.rigidity_index(y, edges),
                                                            x), atol=1e-7)


@pytest.mark.parametrize('seed', range(4))
@pytest.mark.parametrize('dim', [2, 3])
def test_rigidity_eigen_rows_gradient_and_hessian_fd(seed, dim):
    """The first row is the index and its gradient; every gradient matches central differences of
    its value and every Hessian central differences of the analytic gradient."""
    rng = np.random.default_rng(60 + seed)
    n = 7
    edges = random_minimally_rigid_graph(n, dim, rng)
    x = rng.uniform(-1.0, 1.0, (n, dim))
    k = 3
    rho, g, H = rg.rigidity_eigen_rows(x, edges, k, hessian=True)
    r0, g0 = rg.rigidity_index_gradient(x, edges)
    assert rho[0] == pytest.approx(r0, rel=1e-12)
    np.testing.assert_allclose(g[0], g0, atol=1e-12)
    for e in range(k):
        np.testing.assert_allclose(
            g[e].reshape(1, -1),
            central_fd(lambda y, e=e: rg.rigidity_eigen_rows(y, edges, k)[0][e], x), atol=1e-7)
        np.testing.assert_allclose(
            H[e], central_fd(lambda y, e=e: rg.rigidity_eigen_rows(y, edges, k)[1][e].reshape(-1),
                             x), atol=1e-5)
        np.testing.assert_allclose(H[e], H[e].T, atol=1e-12)
    with pytest.raises(ValueError, match=r'k must be in \[1, '):
        rg.rigidity_eigen_rows(x, edges, 0)


def test_rigidity_index_is_scale_invariant_and_bounded():
    r = robot('random7')
    rho = rg.rigidity_index(r.x0, r.edges)
    assert 0.0 < rho <= 1.0
    assert rg.rigidity_index(3.0 * r.x0 + 1.0, r.edges) == pytest.approx(rho, rel=1e-10)
    # the printed "trace" form: tr(R_u^T R_u) = 2 sum L^2 (docs/errata.md)
    Ru = rg.unscaled_rigidity_matrix(r.x0, r.edges)
    assert np.trace(Ru.T @ Ru) == pytest.approx(2 * np.sum(rg.edge_lengths(r.x0, r.edges) ** 2))


@pytest.mark.parametrize('dim', [2, 3])
def test_trace_normalised_rigidity_index(dim):
    """``normalisation='trace'``: the eigenvalue over tr(R_u^T R_u) (computed here from the matrix
    itself), gradient by central differences; its limit is the default index's limit times 2."""
    rng = np.random.default_rng(40 + dim)
    edges = random_minimally_rigid_graph(7, dim, rng)
    x = rng.uniform(-1.0, 1.0, (7, dim))
    Ru = rg.unscaled_rigidity_matrix(x, edges)
    lam = np.linalg.eigvalsh(Ru.T @ Ru)[dim * (dim + 1) // 2]
    rho_tr = rg.rigidity_index(x, edges, normalisation='trace')
    assert rho_tr == pytest.approx(lam / np.trace(Ru.T @ Ru), rel=1e-12)
    assert rho_tr == pytest.approx(0.5 * rg.rigidity_index(x, edges), rel=1e-12)
    rho, g = rg.rigidity_index_gradient(x, edges, normalisation='trace')
    assert rho == pytest.approx(rho_tr, rel=1e-12)
    np.testing.assert_allclose(
        g.reshape(1, -1),
        central_fd(lambda y: rg.rigidity_index(y, edges, normalisation='trace'), x), atol=1e-7)
    # the same constraint on either index: lambda / tr >= 0.005  <=>  lambda / sum L^2 >= 0.01
    assert rg.rigidity_limit_sum_sq(0.005, 'trace') == 0.01
    assert rg.rigidity_limit_sum_sq(0.005) == 0.005
    for bad in ('sum', 'Trace', ''):
        with pytest.raises(ValueError, match='normalisation must be one of'):
            rg.rigidity_index(x, edges, normalisation=bad)
        with pytest.raises(ValueError, match='normalisation must be one of'):
            rg.rigidity_limit_sum_sq(0.005, bad)


def test_rigidity_index_goes_to_zero_when_coplanar():
    # fig. 2.3: a minimally rigid graph loses rigidity when E is coplanar with D, A, B
    base = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.4, 0.9, 0.0], [0.5, 0.3, 0.9]])
    edges = [[i, j] for i in range(4) for j in range(i + 1, 4)] + [[4, 0], [4, 1], [4, 3]]
    plane_pt = base[0] + 0.3 * (base[1] - base[0]) + 0.3 * (base[3] - base[0])   # in plane A, B, D
    x = np.vstack([base, plane_pt])
    assert rg.rigidity_index(x, edges) < 1e-12
    x[4] += np.array([0.0, 0.2, 0.0])
    assert rg.rigidity_index(x, edges) > 1e-4


def test_signed_volume_and_gradient():
    p = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    # eq. 2.18 with this ordering: (p4-p1) . (p3-p1) x (p2-p1) = e_z . (e_y x e_x) = -1
    assert rg.signed_volume(*p) == pytest.approx(-1.0)
    swapped = p[[0, 2, 1, 3]]
    assert rg.signed_volume(*swapped) == pytest.approx(1.0)
    q = perturbed(p, 7, 0.2)
    V, g = rg.signed_volume_gradient(*q)
    fd = central_fd(lambda y: rg.signed_volume(*y), q)
    np.testing.assert_allclose(g.reshape(1, -1), fd, atol=1e-8)
    stacked = np.stack([q, swapped], axis=1)                       # (4, 2, 3): four stacked points
    np.testing.assert_allclose(rg.signed_volume(*stacked), [rg.signed_volume(*q), 1.0])


def test_tetrahedra_and_orientations():
    k5 = robot('k5')
    tets, V = rg.simplex_orientations(k5.x0, k5.edges)
    assert len(tets) == 5                        # C(5, 4) cliques in K5
    assert np.all(np.abs(V) > 1e-6)
    # mirroring the framework flips every orientation (Theorem 1: a different equivalence class)
    _, Vm = rg.simplex_orientations(k5.x0 * np.array([1.0, -1.0, 1.0]), k5.edges)
    np.testing.assert_allclose(Vm, -V)
    assert len(rg.tetrahedra(robot('octahedron').edges)) == 0
    r7 = robot('random7')
    brute = [q for q in itertools.combinations(range(7), 4)
             if all(sorted(e) in r7.edges.tolist() or sorted(e)[::-1] in r7.edges.tolist()
                    for e in itertools.combinations(q, 2))]
    assert sorted(map(tuple, rg.tetrahedra(r7.edges).tolist())) == sorted(brute)


def test_singular_H_raises():
    r = robot('truss_fig45_2d')
    # collinear
    x = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0], [5.0, 0.0]])
    with pytest.raises(np.linalg.LinAlgError, match='[Ss]ingular'):
        rg.node_velocities(x, r.edges, r.support, np.ones(r.m))
