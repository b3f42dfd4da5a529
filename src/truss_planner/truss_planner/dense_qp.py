"""Dense active-set solves of the SQP's quadratic subproblems (DAQP).

The greedy step's subproblems are small and dense (``n`` = 3 x free vertices, at most a few
hundred rows) and, near a limit, badly conditioned: a rigidity-index row's gradient is about
0.025 per m against order-one length rows. OSQP's ADMM needs thousands of iterations per
subproblem there (and a tight re-solve when its polishing fails); a dual active-set method
solves the same problem exactly in a few dozen pivots, whatever the conditioning. DAQP
(Arnström, Bemporad and Axehill, "A dual active-set solver for embedded quadratic programming
using recursive LDL^T updates", IEEE TAC 2022) is such a solver.

Both functions take the SQP's row order and return its multiplier convention (OSQP's):
``B p + g + A^T y = 0`` with ``y > 0`` on an active upper bound, ``y < 0`` on an active lower
bound, and bounds of magnitude ``>= 1e30`` meaning none.

Notation
--------
B, g        (n, n) positive definite Hessian model, (n,) gradient
A_lin, J    (q, n) linear rows, (p, n) linearised nonlinear rows
tl, tu      (n,) trust box on the step ``p``
s           (p,) elastic slacks of the Sl1QP subproblem
"""
from __future__ import annotations

import numpy as np

import daqp

__all__ = ['DenseQPOut', 'subproblem', 'elastic_subproblem', 'DAQP_INF']

#: DAQP's infinity: bounds at or beyond it are absent (the SQP clips its bounds to +-1e30).
DAQP_INF = 1e30
_EQUALITY, _SOFT_NONE = 5, 0
_OPTIMAL = (1, 2)               # optimal; optimal with soft constraints relaxed
_INFEASIBLE = -1


class DenseQPOut:
    """One subproblem's outcome, with the fields the SQP reads (as its OSQP result).

    Attributes
    ----------
    x : ndarray, shape (n,)
    y : ndarray
        Multipliers in the SQP's row order.
    status : str
        ``'solved'``, ``'primal infeasible'`` or ``'daqp exit <flag>'``.
    status_polish : int
        1 when solved (an active-set solution is exact on its active set), else 0.
    iter : int
        Active-set iterations.
    """

    __slots__ = ('x', 'y', 'status', 'status_polish', 'iter')

    def __init__(self, x: np.ndarray, y: np.ndarray, flag: int, iterations: int) -> None:
        self.x, self.y, self.iter = x, y, int(iterations)
        if flag in _OPTIMAL:
            self.status, self.status_polish = 'solved', 1
        else:
            self.status = 'primal infeasible' if flag == _INFEASIBLE else f'daqp exit {flag}'
            self.status_polish = 0


def _solve(H: np.ndarray, f: np.ndarray, A: np.ndarray, blo: np.ndarray, bup: np.ndarray,
           iter_limit: int) -> tuple[np.ndarray, np.ndarray, int, int]:
    """DAQP on ``min 1/2 w^T H w + f^T w`` s.t. ``blo <= [w; A w] <= bup`` (the first ``len(w)``
    bounds are simple bounds): ``(w, lam, exitflag, iterations)``."""
    bup = np.minimum(bup, DAQP_INF)
    blo = np.maximum(blo, -DAQP_INF)
    sense = np.where(bup == blo, _EQUALITY, _SOFT_NONE).astype(np.int32)
    w, _, flag, info = daqp.solve(np.ascontiguousarray(H), np.ascontiguousarray(f),
                                  np.ascontiguousarray(A), bup, blo, sense, iter_limit=iter_limit)
    return (np.asarray(w, dtype=float), np.asarray(info['lam'], dtype=float), int(flag),
            int(info['iterations']))


def subproblem(B: np.ndarray, g: np.ndarray, A: np.ndarray, l: np.ndarray, u: np.ndarray,
               iter_limit: int = 2000) -> DenseQPOut:
    """The SQP subproblem ``min 1/2 p^T B p + g^T p`` s.t. ``l <= [A; I] p <= u``.

    Parameters
    ----------
    B : ndarray, shape (n, n)
        Positive definite.
    g : ndarray, shape (n,)
    A : ndarray, shape (q + p, n)
        The general rows ``[A_lin; J]`` (C-contiguous).
    l, u : ndarray, shape (q + p + n,)
        Bounds in the SQP's order: linear rows, nonlinear rows, trust box.
    iter_limit : int

    Returns
    -------
    DenseQPOut
        ``y`` of shape (q + p + n,), in the same order.
    """
    n = g.shape[0]
    k = l.shape[0] - n                       # general rows q + p; the trust box goes first
    w, lam, flag, it = _solve(B, g, A, np.concatenate([l[k:], l[:k]]),
                              np.concatenate([u[k:], u[:k]]), iter_limit)
    return DenseQPOut(w, np.concatenate([lam[n:], lam[:n]]), flag, it)


def elastic_subproblem(B: np.ndarray, g: np.ndarray, A_lin: np.ndarray, J: np.ndarray, l_lin,
                       u_lin, l_c, u_c, tl, tu, penalty: float,
                       iter_limit: int = 4000) -> DenseQPOut:
    """The elastic (Sl1QP) subproblem: the nonlinear rows relaxed by slacks ``s >= 0``.

    ``min 1/2 p^T B p + g^T p + penalty sum(s) + 1/2 s^T s`` over ``w = [p, s]`` s.t.
    ``l_lin <= A_lin p <= u_lin``, ``J p + s >= l_c``, ``J p - s <= u_c``, ``tl <= p <= tu``,
    ``s >= 0`` (the small quadratic term keeps the problem strictly convex).

    Returns
    -------
    DenseQPOut
        ``x = w`` of shape (n + p,); ``y`` in the order rows ``A_lin`` (q), ``J p + s`` (p),
        ``J p - s`` (p), trust box (n), ``s >= 0`` (p).
    """
    n, q, p = g.shape[0], A_lin.shape[0], J.shape[0]
    H = np.zeros((n + p, n + p))
    H[:n, :n] = B
    H[np.arange(n, n + p), np.arange(n, n + p)] = 1.0
    f = np.concatenate([g, np.full(p, float(penalty))])
    eye = np.eye(p)
    A = np.vstack([np.hstack([A_lin, np.zeros((q, p))]), np.hstack([J, eye]), np.hstack([J, -eye])])
    blo = np.concatenate([tl, np.zeros(p), l_lin, l_c, np.full(p, -DAQP_INF)])
    bup = np.concatenate([tu, np.full(p, DAQP_INF), u_lin, np.full(p, DAQP_INF), u_c])
    w, lam, flag, it = _solve(H, f, A, blo, bup, iter_limit)
    nb = n + p
    y = np.concatenate([lam[nb:], lam[:n], lam[n:nb]])
    return DenseQPOut(w, y, flag, it)
