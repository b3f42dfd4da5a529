"""Finite-time exact average consensus on a known graph (pure: no rclpy).

Consensus ADMM (eqs. 4.15-4.17) brings the agents' copies ``x_i`` together only asymptotically:
on the octahedron's module graph plain ADMM needs about 80-150 rounds to bring the estimation
copies within 1e-4 m of each other from a cold start, far more than a 10 Hz control cycle holds.
Agents that act on different copies do not move as one body. This module closes that gap
exactly, in a number of rounds fixed by the graph alone, with the same messages (one vector per
agent per round, to the physical neighbours) as an ADMM round.

With the graph Laplacian ``L = D - W`` and its distinct non-zero eigenvalues
``lambda_1 .. lambda_K``, the polynomial ``prod_k (I - L / lambda_k)`` maps every vector onto its
mean (it is 1 on the eigenvalue 0, whose eigenvector is the ones vector, and 0 on every other
eigenvalue), so K rounds of::

    y_i^{k+1} = y_i^k - (1 / lambda_k) (d_i y_i^k - sum_{j in N_i} y_j^k)           (FT)

from ``y_i^0 = x_i`` leave every agent with ``mean_i x_i``, up to rounding (Kibangou,
"Graph Laplacian based matrix design for finite-time distributed average consensus", ACC 2012;
Sundaram and Hadjicostis, 2007). Every agent computes the same step sizes from the robot file,
which fixes the graph. ``K`` is the number of distinct non-zero Laplacian eigenvalues: 4 for the
octahedron's 12 modules (diameter 3), 1 for the complete graph K5. The steps are applied in Leja
order (each next eigenvalue the farthest, in product, from those already used), which keeps the
intermediate growth of the non-mean components, and so the rounding, small.

Each step preserves the mean exactly in exact arithmetic (``1^T L = 0``); in floating point the
agents end within rounding times the growth of the non-mean components: about 1e-16 relative on
the library robots (K <= 8), up to about 1e-9 on irregular graphs with K ~ 20 distinct
eigenvalues. K is at most N - 1 and at least the graph's diameter; a graph with many distinct
eigenvalues and a small diameter would agree in fewer rounds by flooding every copy
(diameter rounds, messages growing to N vectors), which this module does not do.

Notation
--------
L          (N, N) graph Laplacian ``diag(d) - W``
lambda_k   distinct non-zero eigenvalues of L, Leja-ordered
y_i^k      agent i's vector after k averaging rounds, shape (nv,)
d_i        degree of agent i
"""
from __future__ import annotations

import functools

import numpy as np

__all__ = ['laplacian_steps', 'average_step', 'steps_for_neighbours']


def _leja(values: np.ndarray) -> np.ndarray:
    """``values`` in Leja order: start with the largest, then each next maximises the product
    of distances to those already chosen."""
    rest = list(values)
    out = [max(rest)]
    rest.remove(out[0])
    while rest:
        prod = [np.prod([abs(v - u) for u in out]) for v in rest]
        out.append(rest.pop(int(np.argmax(prod))))
    return np.array(out)


def laplacian_steps(adjacency: np.ndarray, rel_tol: float = 1e-8) -> np.ndarray:
    """Step sizes ``1 / lambda_k`` of the finite-time average (FT) for a connected graph.

    Parameters
    ----------
    adjacency : ndarray, shape (N, N)
        Symmetric 0/1 adjacency matrix.
    rel_tol : float
        Eigenvalues closer than ``rel_tol * lambda_max`` count as one (multiplicity).

    Returns
    -------
    ndarray, shape (K,)
        ``1 / lambda_k``, Leja-ordered; empty for a single agent.

    Raises
    ------
    ValueError
        The matrix is not a symmetric adjacency matrix or the graph is not connected.
    """
    W = np.asarray(adjacency, dtype=float)
    if W.ndim != 2 or W.shape[0] != W.shape[1] or not np.array_equal(W, W.T):
        raise ValueError(f'adjacency must be a symmetric square matrix, got shape {W.shape}')
    N = W.shape[0]
    if N <= 1:
        return np.zeros(0)
    L = np.diag(W.sum(axis=1)) - W
    lam = np.linalg.eigvalsh(L)
    scale = max(float(lam[-1]), 1.0)
    if lam[1] <= rel_tol * scale:
        raise ValueError('finite-time average: the graph is not connected')
    distinct: list[float] = []
    for v in lam[1:]:
        if not distinct or v - distinct[-1] > rel_tol * scale:
            distinct.append(float(v))
        else:   # a cluster: its mean represents it
            distinct[-1] = 0.5 * (distinct[-1] + float(v))
    return 1.0 / _leja(np.array(distinct))


@functools.lru_cache(maxsize=64)
def _cached_steps(key: tuple) -> np.ndarray:
    N = len(key)
    W = np.zeros((N, N))
    for i, nbrs in enumerate(key):
        for j in nbrs:
            W[i, j] = W[j, i] = 1.0
    return laplacian_steps(W)


def steps_for_neighbours(neighbours: tuple) -> np.ndarray:
    """:func:`laplacian_steps` of the graph given as ``neighbours[i]`` = ids adjacent to agent
    ``i`` (cached; every agent of a robot computes the same array)."""
    key = tuple(tuple(sorted(int(j) for j in nb)) for nb in neighbours)
    return _cached_steps(key).copy()


def average_step(y: np.ndarray, X_nbrs: np.ndarray, inv_lambda: float) -> np.ndarray:
    """One round of (FT): ``y - inv_lambda * (d y - sum_j y_j)``.

    Parameters
    ----------
    y : ndarray, shape (nv,)
        Own vector.
    X_nbrs : ndarray, shape (d, nv)
        The neighbours' vectors of the same round.
    inv_lambda : float
        ``1 / lambda_k`` of this round (:func:`laplacian_steps`).
    """
    X = np.asarray(X_nbrs, dtype=float)
    return y - inv_lambda * (X.shape[0] * y - X.sum(axis=0))
