"""Gait primitive NLP: analytic sparse Jacobians against central finite differences, variable
mapping, and a full optimisation that ends symmetric (one-step and periodic, eq. 2.39)."""
from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import brentq

from truss_planner.gait import apply_iso2, build_problem, optimise_primitive, spec_by_name


def _fd_check(nlp, z, rng, n_dirs=6, h=1e-6):
    r, Jr = nlp.objective(z)
    g, Jg, fg, e, Je, fe = nlp.constraints(z)
    for _ in range(n_dirs):
        v = rng.standard_normal(z.size)
        v /= np.linalg.norm(v)
        rp, _ = nlp.objective(z + h * v)
        rm, _ = nlp.objective(z - h * v)
        np.testing.assert_allclose(Jr @ v, (rp - rm) / (2 * h), atol=1e-6)
        gp, _, _, ep, _, _ = nlp.constraints(z + h * v, jac=False)
        gm, _, _, em, _, _ = nlp.constraints(z - h * v, jac=False)
        fd_g = (gp - gm) / (2 * h)
        an_g = Jg @ v
        # segment distance and rigidity index are only piecewise smooth: compare where smooth
        smooth = np.abs(fd_g - an_g) < 1e-4
        assert smooth.mean() > 0.99, f'{np.unique(fg[~smooth], return_counts=True)}'
        np.testing.assert_allclose(an_g[fg != 'collision'], fd_g[fg != 'collision'], atol=2e-5)
        np.testing.assert_allclose(Je @ v, (ep - em) / (2 * h), atol=1e-6)


@pytest.mark.parametrize('name', ['k5_roll', 'octahedron_roll', 'octahedron_iso_roll',
                                  'k5_roll@periodic'])
def test_jacobians_match_central_differences(name):
    rng = np.random.default_rng(7)
    nlp, _ = build_problem(spec_by_name(name))
    z = nlp.z0 + 0.01 * rng.standard_normal(nlp.z0.size)
    _fd_check(nlp, z, rng)


def test_rigid_landing_rows_match_central_differences():
    rng = np.random.default_rng(11)
    nlp, _ = build_problem(replace(spec_by_name('k5_roll'), landing_clearance=0.02))
    z = nlp.z0 + 0.01 * rng.standard_normal(nlp.z0.size)
    _, _, fg, _, _, _ = nlp.constraints(z)
    assert np.sum(fg == 'tip_land') == 2          # K5: vertices 0 and 4 besides the edge and s
    _fd_check(nlp, z, rng)


def test_rigid_landing_heights_are_the_rolled_shape():
    """Eq. RL against the rotation itself: Rodrigues about the tipping edge, in the sense that
    lifts the old third foot, by the angle (brentq) that puts ``s`` on the ground."""
    rng = np.random.default_rng(5)
    nlp, meta = build_problem(replace(spec_by_name('k5_roll'), landing_clearance=0.02))
    X = nlp.x_of(nlp.z0 + 0.02 * rng.standard_normal(nlp.z0.size))
    zr, _, _ = nlp.rigid_landing_heights(X)
    (tip,) = nlp.tips
    k, (c1, c2), s = tip.knot, tip.edge, tip.landing
    (a,) = [v for v in meta['supports'][k] if v not in (c1, c2)]
    o = X[k, c1]
    u = (X[k, c2] - o) / np.linalg.norm(X[k, c2] - o)
    Kx = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])

    def rot(th):
        return np.eye(3) + np.sin(th) * Kx + (1 - np.cos(th)) * Kx @ Kx

    sign = 1.0 if (rot(1e-3) @ (X[k, a] - o))[2] > 0 else -1.0
    th = brentq(lambda t: (rot(sign * t) @ (X[k, s] - o))[2], 1e-9, np.pi - 1e-9, xtol=1e-14)
    others = [v for v in range(nlp.n) if v not in (c1, c2, s)]
    np.testing.assert_allclose(zr, ((X[k, others] - o) @ rot(sign * th).T)[:, 2], atol=1e-10)


def test_variable_mapping_round_trip_and_fixed_parts():
    nlp, meta = build_problem(spec_by_name('k5_evert'))
    z = np.random.default_rng(3).standard_normal(nlp.nz)
    X = nlp.x_of(z)
    np.testing.assert_allclose(nlp.z_of(X), z)
    np.testing.assert_allclose(X[0], nlp.fixed[0])
    np.testing.assert_allclose(X[-1], nlp.fixed[nlp.K - 1])
    for k in range(nlp.K):
        sup = list(meta['supports'][k])
        np.testing.assert_allclose(X[k, sup, 2], 0.0)


def test_periodic_gait_satisfies_eq_2_39():
    spec = spec_by_name('k5_roll@periodic')
    prim = optimise_primitive(spec)
    assert prim.info['converged'], prim.info
    X = prim.configurations
    # x^N = A x^0 + b with the node correspondence (eq. 2.39)
    np.testing.assert_allclose(X[-1], apply_iso2(prim.end_isometry, X[0][prim.node_correspondence]),
                               atol=1e-8)
    # A is orientation reversing: the glide reflection along the straight strip of triangles
    assert np.linalg.det(prim.end_isometry[:2, :2]) == pytest.approx(-1.0)
    assert prim.tip_knots == [0]
    L = prim.lengths()
    assert prim.cost == pytest.approx(float(np.sum((L[1:] - L[:-1]) ** 2)))
