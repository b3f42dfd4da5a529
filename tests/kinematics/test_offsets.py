"""Offset model of sec. 3.4.1 (eqs. 3.16-3.20): assembly, gradients, J_theta_full, flexes, limits.
"""
from __future__ import annotations

import numpy as np
import pytest

from truss_kinematics import isoperimetric as iso
from truss_kinematics import offsets as off
from truss_kinematics.loads import motor_torques
from truss_kinematics.offsets_study import generic_shape

from .conftest import central_fd, robot

ISO = ['octahedron', 'triangle3_2d', 'single_tube_2d']


def _all_constraints(model, X):
    cv = off.constraint_values(model, X)
    return np.concatenate([cv['node'], cv['bisect'], cv['planar']])


def _joint_J(model, X):
    r = model.robot
    J = off.J_theta_full(model, X)
    return J.reshape(model.n_points, r.dim, -1)[:r.n].reshape(r.n * r.dim, -1)


@pytest.mark.parametrize('name', ISO)
@pytest.mark.parametrize('delta', [0.05, 0.01])
def test_configuration_meets_every_constraint(name, delta):
    r = robot(name)
    model, X = off.offset_configuration(r, delta=delta)
    np.testing.assert_array_equal(X[:r.n], r.x0)                  # joints untouched
    assert np.max(np.abs(_all_constraints(model, X))) < 1e-10
    H = off.H_full(model, X)
    extra = 6 if r.dim == 3 else 4                                 # constraints per module
    assert H.shape == (r.m + extra * r.n_modules + (6 if r.dim == 3 else 3), X.size)
    assert H.shape[0] == H.shape[1]                                # eq. 3.19 is square


@pytest.mark.parametrize('name', ISO)
def test_rows_match_finite_differences(name):
    r = robot(name)
    model, X = off.offset_configuration(r, delta=0.05)
    Y = X + 0.01 * np.random.default_rng(3).standard_normal(X.shape)     # generic, off-manifold

    def f(Z):
        cv = off.constraint_values(model, Z)
        return np.concatenate([cv['segments'], cv['node'], cv['bisect'], cv['planar']])
    J_fd = central_fd(f, Y, h=1e-6)
    J = np.vstack([off.R_tube(model, Y), off.R_node(model, Y), off.R_bisect(model, Y),
                   off.R_planar(model, Y)])
    np.testing.assert_allclose(J, J_fd, atol=2e-7 * max(1.0, np.abs(J).max()))


@pytest.mark.parametrize('name', ISO)
def test_J_theta_full_realises_the_roller_rates(name):
    r = robot(name)
    model, X = off.offset_configuration(r, delta=0.04)
    s_dot = np.random.default_rng(5).uniform(-0.05, 0.05, len(r.active_modules))
    X_dot = off.J_theta_full(model, X) @ s_dot
    L_dot = off.R_tube(model, X) @ X_dot
    np.testing.assert_allclose(L_dot, iso.B_active(r).T @ s_dot, atol=1e-10)
    for t in r.tubes:                                               # tube length conserved
        assert abs(L_dot[list(t.edge_ids)].sum()) < 1e-12
    rest = np.vstack([off.R_node(model, X), off.R_bisect(model, X), off.R_planar(model, X)])
    # relative to the scale of the rows (the bisector rows carry 1/delta, entries up to ~40)
    assert np.max(np.abs(rest @ X_dot)) < 1e-9 * np.linalg.norm(rest, 2) * np.linalg.norm(X_dot)
    from truss_kinematics.rigidity import contact_matrix
    C = contact_matrix(r.support, model.n_points, r.dim, x=X)
    assert np.max(np.abs(C @ X_dot)) < 1e-12                        # feet stay put


@pytest.mark.parametrize('name, seed', [('single_tube_2d', None), ('single_tube_2d', 1),
                                        ('octahedron', 0), ('octahedron', 2), ('triangle3_2d', 0)])
def test_converges_to_the_ideal_model_linearly_in_delta(name, seed):
    """The joint velocities approach eq. 3.15's as the offsets vanish, at first order in delta."""
    r = robot(name)
    x = generic_shape(r, seed)
    Ji = iso.J_theta(r, x)
    err = []
    for delta in (0.02, 0.01, 0.005):
        model, X = off.offset_configuration(r, x, delta=delta)
        assert off.offset_flexes(model, X).shape[0] == 0            # generic shape: full rank
        err.append(np.abs(_joint_J(model, X) - Ji).max() / np.abs(Ji).max())
    assert err[0] > 1e-4                                            # offsets do matter
    for a, b in zip(err, err[1:]):
        assert 1.6 < a / b < 2.4                                    # first order in delta


@pytest.mark.parametrize('name', ['octahedron', 'triangle3_2d'])
def test_symmetric_triangular_tubes_keep_the_ideal_joint_kinematics(name):
    """Measured property: in the library's symmetric start shapes the offsets do not change the
    joints' motion (nor the roller torques) at all."""
    r = robot(name)
    model, X = off.offset_configuration(r, delta=0.05)
    Ji = iso.J_theta(r, r.x0)
    assert np.abs(_joint_J(model, X) - Ji).max() / np.abs(Ji).max() < 1e-5
    F = np.random.default_rng(2).standard_normal((r.n, r.dim))
    np.testing.assert_allclose(off.motor_torques_full(model, X, F), motor_torques(r, r.x0, F),
                               atol=1e-5 * np.abs(F).sum())


def test_symmetric_octahedron_has_one_out_of_plane_flex_per_module():
    r = robot('octahedron')
    model, X = off.offset_configuration(r, delta=0.05)
    V = off.offset_flexes(model, X)
    assert V.shape[0] == r.n_modules
    V = V.reshape(-1, model.n_points, 3)
    assert np.abs(V[:, :r.n]).max() < 1e-6                           # joints never move
    normals = []
    for t in r.tubes:
        a, b, c = (r.x0[v] for v in t.stops)
        nrm = np.cross(b - a, c - a)
        normals.append(nrm / np.linalg.norm(nrm))
    out = sum(float(((V[:, [model.B_index(mod.id), model.D_index(mod.id)]]
                      @ normals[mod.tube]) ** 2).sum())
              for mod in r.modules)
    assert out > (1.0 - 1e-9) * float((V ** 2).sum())               # all out of the tube planes
    for name in ('triangle3_2d', 'single_tube_2d'):
        m2, X2 = off.offset_configuration(robot(name), delta=0.05)
        assert off.offset_flexes(m2, X2).shape[0] == 0


@pytest.mark.parametrize('name, tol, tube_tol', [('single_tube_2d', 1e-7, 1e-9),
                                                ('octahedron', 1e-3, 2e-5)])
def test_integrated_motion_stays_assembled(name, tol, tube_tol):
    """RK4 on X_dot = J_theta_full s_dot keeps the constraints (single_tube_2d: full rank, only
    integration error; octahedron: its flat tubes are only second-order rigid, see
    offset_flexes, so the minimum-norm rates drift off the planar constraints at second order)."""
    r = robot(name)
    model, X = off.offset_configuration(r, delta=0.05)
    s_dot = np.random.default_rng(8).uniform(-0.05, 0.05, len(r.active_modules))
    tube0 = [off.segment_lengths(model, X)[list(t.edge_ids)].sum() for t in r.tubes]

    def f(Z):
        return (off.J_theta_full(model, Z) @ s_dot).reshape(Z.shape)
    h = 0.02
    for _ in range(25):                                              # RK4, 0.5 s
        k1 = f(X)
        k2 = f(X + 0.5 * h * k1)
        k3 = f(X + 0.5 * h * k2)
        k4 = f(X + h * k3)
        X = X + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert np.max(np.abs(_all_constraints(model, X))) < tol
    tube1 = [off.segment_lengths(model, X)[list(t.edge_ids)].sum() for t in r.tubes]
    np.testing.assert_allclose(tube1, tube0, rtol=0.0, atol=tube_tol)


def test_rejects_bad_input():
    with pytest.raises(ValueError, match='needs an isoperimetric robot'):
        off.offset_model(robot('k5'))
    r = robot('octahedron')
    with pytest.raises(ValueError, match='delta must be a finite length > 0'):
        off.offset_model(r, delta=0.0)
    with pytest.raises(ValueError, match='delta must be a finite length > 0'):
        off.offset_model(r, delta=float('nan'))
    with pytest.raises(ValueError, match='gap must satisfy 0 < gap < 2 delta'):
        off.offset_model(r, delta=0.05, gap=0.1)
    model, X = off.offset_configuration(r, delta=0.05)
    with pytest.raises(ValueError, match=r'X must have shape \(30, 3\)'):
        off.H_full(model, X[:-1])
    bad = X.copy()
    bad[7, 1] = np.nan
    with pytest.raises(ValueError, match='X contains NaN'):
        off.J_theta_full(model, bad)
    with pytest.raises(ValueError, match=r'F must have shape \(6, 3\) or \(30, 3\)'):
        off.motor_torques_full(model, X, np.zeros((5, 3)))
    with pytest.raises(ValueError, match=r'x must have shape \(6, 3\)'):
        off.offset_configuration(r, np.zeros((5, 3)))


def test_offsets_study_writes_table_and_plot(tmp_path, capsys):
    from truss_kinematics import offsets_study
    assert offsets_study.main(['--out', str(tmp_path), '--seeds', '1']) == 0
    import json
    data = json.loads((tmp_path / 'offsets.json').read_text())
    assert set(data['results']) == {'octahedron', 'triangle3_2d', 'single_tube_2d'}
    seed0 = data['results']['single_tube_2d']['seed 0']
    errs = [seed0[str(d)]['err_J'] for d in data['deltas']]
    assert all(a < b for a, b in zip(errs, errs[1:]))              # grows with the offset
    assert (tmp_path / 'offsets_convergence.png').stat().st_size > 10_000
    assert 'single_tube_2d' in capsys.readouterr().out
