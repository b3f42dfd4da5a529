"""Fig. 3.14 workspace comparison: areas, nesting, batched manipulability vs library Jacobians."""
from __future__ import annotations

import numpy as np
import pytest

from truss_kinematics import workspace as ws
from truss_kinematics.isoperimetric import J_theta
from truss_kinematics.loads import J_L, manipulability_from_jacobian


@pytest.fixture(scope='module')
def res():
    return ws.compute_workspaces(h=0.01, n_base=51)


def test_area_B_matches_exact(res):
    exact = ws.annulus_intersection_area(0.5, 1.0, 1.0) / 2.0
    assert res.areas['B'] == pytest.approx(exact, rel=0.01)


def test_lens_formula():
    # equal unit discs at distance 1: 2 pi/3 - sqrt(3)/2
    assert ws._lens(1.0, 1.0, 1.0) == pytest.approx(2 * np.pi / 3 - np.sqrt(3) / 2)
    assert ws._lens(1.0, 0.5, 0.2) == pytest.approx(np.pi * 0.25)
    assert ws._lens(1.0, 1.0, 2.5) == 0.0


def test_nesting_and_ratios(res):
    A, B, C = (res.masks[k] for k in 'ABC')
    # B subset C subset A (fig. 3.14 text), allowing grid boundary cells
    assert (B & ~C).sum() <= 0.002 * B.sum()
    assert (C & ~A).sum() <= 0.002 * C.sum()
    r = res.ratios
    assert 3.2 < r['A/C'] < 3.6          # dissertation: 3.4
    assert 6.5 < r['A/B'] < 7.1          # dissertation: 6.8


def test_closed_form_base_length_solves_the_tube_constraint():
    # the base length of robot A from the closed form closes the tube (L1 + L2 + L3 = 3) and equals
    # the root found by bisection of the increasing function L3 -> L1 + |p - (L3, 0)| + L3 - 3
    from scipy.optimize import brentq
    rng = np.random.default_rng(0)
    pts = rng.uniform([-1.1, 0.01], [1.6, 1.3], (200, 2))
    ok, L3 = ws._mask_A(pts[:, 0], pts[:, 1])
    assert 20 < ok.sum() < 200
    for p, o, l3 in zip(pts, ok, L3):
        L1 = np.hypot(*p)
        def f(b):
            return L1 + np.hypot(p[0] - b, p[1]) + b - 3.0
        if f(0.5) > 0:                       # even the shortest base overfills the tube
            assert not o
            continue
        root = brentq(f, 0.5, 10.0, xtol=1e-13)
        assert l3 == pytest.approx(root, abs=1e-9)
        assert o == bool(L1 >= 0.5 and 3.0 - L1 - root >= 0.5)


@pytest.mark.parametrize('seed', range(4))
def test_batched_manipulability_matches_library(seed):
    a, b, c = ws.triangle_robots()
    rng = np.random.default_rng(seed)
    p = np.array([rng.uniform(0.2, 0.8), rng.uniform(0.5, 0.8)])
    L3 = rng.uniform(0.6, 0.95)
    x = np.array([[0.0, 0.0], [L3, 0.0], p])
    muA = ws.manipulability_A(p[None], np.array([L3]))[0]
    assert muA == pytest.approx(manipulability_from_jacobian(J_theta(a, x), 2, 2), rel=1e-9)
    muC = ws.manipulability_truss(p[None], np.array([L3]), True)[0]
    assert muC == pytest.approx(manipulability_from_jacobian(J_L(x, c.edges, c.support), 2, 2),
                                rel=1e-9)
    # B: base pinned: full contact (both base nodes fixed in x and y)
    from truss_kinematics.rigidity import contact_matrix, rigidity_matrix
    H = np.vstack([rigidity_matrix(x, b.edges), contact_matrix([0, 1], 3, 2, minimal=False)])
    J = np.linalg.solve(H, np.vstack([np.eye(2), np.zeros((4, 2))]))
    muB = ws.manipulability_truss(p[None], np.array([L3]), False)[0]
    assert muB == pytest.approx(manipulability_from_jacobian(J, 2, 2), rel=1e-9)


def test_cli_writes_png(tmp_path, capsys):
    out = tmp_path / 'ws.png'
    assert ws.main(['--grid', '0.02', '--out', str(out)]) == 0
    assert out.stat().st_size > 10000
    text = capsys.readouterr().out
    assert 'A/C =' in text and 'A/B =' in text
    assert ws.main(['--grid', '5']) == 2
