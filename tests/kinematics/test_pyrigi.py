"""Rigidity verdicts against an independent library (PyRigi, exact rank on integer coordinates)."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from truss_kinematics.random_robot import random_minimally_rigid_graph
from truss_kinematics.rigidity import is_infinitesimally_rigid, is_minimally_rigid, internal_flexes

pyrigi = pytest.importorskip('pyrigi')


def _pyrigi(x, edges):
    G = pyrigi.Graph([tuple(map(int, e)) for e in edges])
    G.add_nodes_from(range(len(x)))
    F = pyrigi.Framework(G, {i: [int(v) for v in p] for i, p in enumerate(x)})
    return F.is_inf_rigid(), F.is_min_inf_rigid(), F.rigidity_matrix_rank()


def _cases():
    cases = []
    for seed in range(24):
        rng = np.random.default_rng(1000 + seed)
        dim = 2 + seed % 2
        n = int(rng.integers(5, 8))
        kind = ['henneberg', 'henneberg_plus', 'henneberg_minus', 'random', 'degenerate',
                'complete'][seed % 6]
        if kind == 'complete':
            edges = np.array(list(itertools.combinations(range(n), 2)))
        elif kind == 'random':
            allp = np.array(list(itertools.combinations(range(n), 2)))
            keep = rng.random(len(allp)) < 0.6
            edges = allp[keep] if keep.sum() else allp[:1]
        else:
            edges = random_minimally_rigid_graph(n, dim, rng)
            if kind == 'henneberg_plus':
                allp = set(itertools.combinations(range(n), 2)) - {tuple(sorted(e))
                                                                   for e in edges.tolist()}
                extra = sorted(allp)[int(rng.integers(len(allp)))]
                edges = np.vstack([edges, extra])
            elif kind == 'henneberg_minus':
                edges = np.delete(edges, int(rng.integers(len(edges))), axis=0)
        x = rng.integers(-6, 7, (n, dim)).astype(float)
        if kind == 'degenerate' or seed % 5 == 4:
            x[:, -1] = 0.0 if dim == 3 else 2.0 * x[:, 0] + 1.0    # coplanar (3D) / collinear (2D)
        if len({tuple(p) for p in x}) < n:                             # keep vertices distinct
            x[:, 0] += np.arange(n) * 13.0
        cases.append((seed, kind, x, edges))
    return cases


CASES = _cases()


@pytest.mark.parametrize('seed, kind, x, edges', CASES,
                         ids=[f'{c[0]}-{c[1]}-{c[2].shape[1]}d' for c in CASES])
def test_verdicts_match_pyrigi(seed, kind, x, edges):
    inf, mini, rank = _pyrigi(x, edges)
    assert is_infinitesimally_rigid(x, edges) == inf
    assert is_minimally_rigid(x, edges) == mini
    from truss_kinematics.rigidity import max_rigidity_rank
    assert internal_flexes(x, edges) == max_rigidity_rank(*x.shape) - rank


def test_case_mix_is_meaningful():
    verdicts = [_pyrigi(x, e)[0] for _, _, x, e in CASES]
    assert any(verdicts) and not all(verdicts)                  # both rigid and flexible cases
    assert any(k == 'degenerate' for _, k, _, _ in CASES)
