"""Isoperimetric B, encoder positions, J_theta, tube-length invariants; mass matrix; loads."""
from __future__ import annotations

import numpy as np
import pytest

from truss_kinematics import isoperimetric as iso
from truss_kinematics.loads import J_L, axial_loads, manipulability, motor_torques
from truss_kinematics.mass import center_of_mass, mass_matrix
from truss_kinematics.rigidity import H_matrix, edge_lengths, numerical_rank, rigidity_matrix

from .conftest import perturbed, robot

ISO = ['octahedron', 'triangle3_2d', 'single_tube_2d']


@pytest.mark.parametrize('name', ISO)
def test_B_signs_and_invariants(name):
    r = robot(name)
    B = iso.B_matrix(r)
    assert B.shape == (r.n_modules, r.m)
    assert np.all(np.sort(B, axis=0)[0] == -1.0) and np.all(np.sort(B, axis=0)[-1] == 1.0)
    np.testing.assert_allclose(B.sum(axis=0), 0.0)            # each column: one -1, one +1
    # 1^T B^T = 0 per tube: the total length of every tube is invariant
    for t in r.tubes:
        np.testing.assert_allclose(B[:, list(t.edge_ids)].sum(axis=1), 0.0)
    # moving module m ahead lengthens the edge behind it and shortens the edge ahead
    for mod in r.active_modules:
        behind, ahead = r.module_edge_ids(mod)
        assert B[mod, behind] == 1.0 and B[mod, ahead] == -1.0


@pytest.mark.parametrize('name', ISO)
def test_module_positions_round_trip(name):
    r = robot(name)
    x = perturbed(r.x0, 11, 0.03)
    s = iso.module_positions(r, x)
    assert np.all(s[list(r.passive_modules)] == 0.0)
    # with the tube lengths of x, the encoder positions reproduce the edge lengths
    L = edge_lengths(x, r.edges)
    first = 0
    for t in r.tubes:
        N = len(t.stops)
        ss = np.append(s[first:first + N], L[list(t.edge_ids)].sum())
        np.testing.assert_allclose(np.diff(ss), L[list(t.edge_ids)], atol=1e-12)
        first += N
    # at x0 the tube lengths are the file's
    np.testing.assert_allclose(iso.edge_lengths_from_modules(r, iso.module_positions(r, r.x0)),
                               edge_lengths(r.x0, r.edges), atol=1e-12)
    # L_dot = B^T s_dot: finite-difference along a motion
    np.testing.assert_allclose(iso.tube_lengths(r, r.x0), [t.length for t in r.tubes], atol=1e-9)


@pytest.mark.parametrize('name', ISO)
def test_J_theta_preserves_tube_lengths(name):
    r = robot(name)
    x = perturbed(r.x0, 12, 0.02)
    J = iso.J_theta(r, x, r_roller=0.05)
    assert J.shape == (r.n * r.dim, len(r.active_modules))
    T = iso.tube_length_rows(r, x)
    assert T.shape == (len(r.tubes), r.n * r.dim)
    np.testing.assert_allclose(T @ J, 0.0, atol=1e-10)
    # T rows are the gradient of the tube lengths
    R = rigidity_matrix(x, r.edges)
    for ti, t in enumerate(r.tubes):
        np.testing.assert_allclose(T[ti], R[list(t.edge_ids)].sum(axis=0))
    # edge rates are B_a^T r theta_dot, support fixed
    th = np.random.default_rng(1).standard_normal(J.shape[1])
    np.testing.assert_allclose(R @ J @ th, iso.B_active(r).T @ (0.05 * th), atol=1e-10)
    # a small step along J keeps the tube lengths to second order
    xd = (J @ th).reshape(x.shape)
    h = 1e-4
    dl = iso.tube_lengths(r, x + h * xd) - iso.tube_lengths(r, x)
    assert np.abs(dl).max() < 1e-6
    # and module_rates recovers the inputs
    np.testing.assert_allclose(iso.module_rates(r, x, xd), 0.05 * th, atol=1e-9)


def test_octahedron_inputs_and_mobility():
    r = robot('octahedron')
    J = iso.J_theta(r, r.x0)
    assert numerical_rank(J) == 8
    assert H_matrix(r.x0, r.edges, r.support).shape == (18, 18)


def test_mass_matrix_and_com():
    r = robot('random7')
    M = mass_matrix(r)
    assert M.shape == (3, 21)
    np.testing.assert_allclose(M @ r.x0.reshape(-1), center_of_mass(r.x0, r))
    np.testing.assert_allclose(center_of_mass(r.x0, r), (r.mass @ r.x0) / r.mass.sum())
    w = np.array([1.0, 2.0, 3.0])
    x = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    np.testing.assert_allclose(mass_matrix(w, 2) @ x.reshape(-1), [2.0 / 6.0, 3.0 / 6.0])


@pytest.mark.parametrize('name', ['octahedron_lar', 'truss_fig45_2d', 'random7'])
def test_axial_loads_balance(name):
    r = robot(name)
    x = perturbed(r.x0, 13, 0.02)
    F = np.random.default_rng(14).standard_normal(x.shape)
    tau = axial_loads(x, r.edges, r.support, F)
    # virtual work: tau . L_dot = F . x_dot for every admissible motion
    L_dot = np.random.default_rng(15).standard_normal(r.m)
    x_dot = J_L(x, r.edges, r.support) @ L_dot
    assert tau @ L_dot == pytest.approx(F.reshape(-1) @ x_dot, rel=1e-9)
    # equilibrium at every free coordinate: F + R^T(-tau) + C^T reaction = 0
    H = H_matrix(x, r.edges, r.support)
    R = H[:r.m]
    C = H[r.m:]
    reaction = np.linalg.lstsq(C.T, -(F.reshape(-1) - R.T @ tau), rcond=None)[0]
    np.testing.assert_allclose(F.reshape(-1) - R.T @ tau + C.T @ reaction, 0.0, atol=1e-9)


def test_known_load_on_a_triangle():
    # 2D triangle, apex loaded straight down by 1 N: legs in compression 1/(2 cos 30deg) (tau < 0),
    # base in tension (tau > 0) of leg * sin 30deg
    x = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, np.sqrt(3) / 2]])
    edges = np.array([[0, 1], [1, 2], [2, 0]])
    F = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, -1.0]])
    tau = axial_loads(x, edges, [0, 1], F)
    leg = 1.0 / (2.0 * np.cos(np.radians(30.0)))
    np.testing.assert_allclose(tau, [leg * np.sin(np.radians(30.0)), -leg, -leg], atol=1e-12)


def test_motor_torques_virtual_work():
    r = robot('octahedron')
    x = perturbed(r.x0, 16, 0.02)
    F = np.random.default_rng(17).standard_normal(x.shape)
    tq = motor_torques(r, x, F, r_roller=0.03)
    th = np.random.default_rng(18).standard_normal(len(r.active_modules))
    x_dot = iso.J_theta(r, x, 0.03) @ th
    assert tq @ th == pytest.approx(F.reshape(-1) @ x_dot, rel=1e-9)


def test_manipulability_two_link():
    # vertex 2 of a triangle with pinned base: J_L for vertex 2; mu = |det| of its 2x2 block
    r = robot('truss_fig45_2d')
    mu = manipulability(r, r.x0, 5)
    J = J_L(r.x0, r.edges, r.support)[10:12]
    assert mu == pytest.approx(np.sqrt(np.linalg.det(J @ J.T)))
    assert mu > 0.0


@pytest.mark.parametrize('name', ISO)
def test_moving_one_module_exchanges_length(name):
    # docs/conventions.md: module m moving ds lengthens the edge behind, shortens the one ahead
    r = robot(name)
    s = iso.module_positions(r, r.x0)
    L0 = iso.edge_lengths_from_modules(r, s)
    for mod in r.active_modules:
        s2 = s.copy()
        s2[mod] += 0.01
        dL = iso.edge_lengths_from_modules(r, s2) - L0
        behind, ahead = r.module_edge_ids(mod)
        expect = np.zeros(r.m)
        expect[behind] = 0.01
        expect[ahead] = -0.01
        np.testing.assert_allclose(dL, expect, atol=1e-12)
        np.testing.assert_allclose(dL, iso.B_matrix(r).T @ (s2 - s), atol=1e-12)      # eq. 3.14


@pytest.mark.parametrize('name', ISO)
def test_tube_length_rows_fd(name):
    from .conftest import central_fd
    r = robot(name)
    x = perturbed(r.x0, 41, 0.03)
    np.testing.assert_allclose(iso.tube_length_rows(r, x),
                               central_fd(lambda y: iso.tube_lengths(r, y), x), atol=1e-7)
    np.testing.assert_allclose(mass_matrix(r), central_fd(lambda y: center_of_mass(y, r), x),
                               atol=1e-8)
