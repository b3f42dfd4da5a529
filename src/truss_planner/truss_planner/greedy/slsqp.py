"""The greedy one-step problem (eqs. 2.23-2.27) solved by scipy's SLSQP.

The planner's fallback when its SQP/OSQP solve fails (:class:`~truss_planner.greedy.GreedyPlanner`
with ``fallback=True``), and the baseline of the benchmarks and tests: the same variables,
objective, analytic gradients, constraints, margins and acceptance check as the planner's step.

Notation
--------
z            (n_free*dim,) coordinates of the free vertices (the decision variables)
J            objective ``||L(x) - L_ref||^2`` (2.28 / 2.29)
c(z)         feasibility rows (2.26, tubes) then the move rows (2.27)
G z >= 0     ground rows of the free vertices (2.25), kept ``margin`` above z = 0
M_h          horizontal rows of the mass matrix (2.21): ``M_h x = x_com,target``
"""
from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from .step import GreedyStep

if TYPE_CHECKING:
    from .planner import GreedyPlanner

__all__ = ['slsqp_step']


def slsqp_step(planner: GreedyPlanner, x_prev: np.ndarray, support, com_target: np.ndarray,
               maxiter: int = 200, ftol: float = 1e-12,
               x_start: np.ndarray | None = None) -> GreedyStep:
    """The same one-step problem (2.23-2.27) solved by scipy's SLSQP (baseline and cross-check).

    Same variables (free vertex coordinates), objective, analytic gradients (the same callbacks,
    compiled or not as the planner is), constraints, margins and acceptance check as
    :meth:`GreedyPlanner.step`. ``x_start`` is the initial guess (default ``x_prev``).
    """
    from scipy.optimize import minimize

    robot = planner.robot
    dim = robot.dim
    prob = planner.problem(support)
    x_prev = np.asarray(x_prev, dtype=float)
    cb = prob.callbacks(x_prev)
    target = np.asarray(com_target, dtype=float).reshape(-1)[:planner.n_horizontal]
    Mh = planner.M[:planner.n_horizontal]
    nfree = len(prob.free)
    margin = planner.margin
    lo, hi = prob.c_lower, prob.c_upper
    eq = np.concatenate([prob.eq_rows, np.zeros(nfree, dtype=bool)])
    has_lo = np.isfinite(lo) & ~eq
    has_hi = np.isfinite(hi) & ~eq
    ng = nfree if planner.ground else 0
    ground = np.zeros((ng, prob.nz))
    ground[np.arange(ng), np.arange(ng) * dim + dim - 1] = 1.0
    com_rhs = target - prob.Mh_fixed @ x_prev.reshape(-1)[prob.fixed_cols]
    Mh_free = Mh[:, prob.cols]

    def f(z):
        return cb.fun(z)[0]

    def df(z):
        return cb.fun(z)[1]

    def g_ineq(z):
        c, _ = cb.cons(z)
        return np.concatenate([c[has_lo] - lo[has_lo], hi[has_hi] - c[has_hi], ground @ z - margin])

    def dg_ineq(z):
        _, J = cb.cons(z)
        return np.vstack([J[has_lo], -J[has_hi], ground])

    def h_eq(z):
        c, _ = cb.cons(z)
        return np.concatenate([Mh_free @ z - com_rhs, c[eq] - lo[eq]])

    def dh_eq(z):
        _, J = cb.cons(z)
        return np.vstack([Mh_free, J[eq]])

    t0 = time.perf_counter()
    z0 = (cb.z_prev.copy() if x_start is None
          else np.asarray(x_start, dtype=float).reshape(-1)[prob.cols].copy())
    res = minimize(f, z0, jac=df, method='SLSQP',
                   constraints=[{'type': 'ineq', 'fun': g_ineq, 'jac': dg_ineq},
                                {'type': 'eq', 'fun': h_eq, 'jac': dh_eq}],
                   options={'maxiter': maxiter, 'ftol': ftol})
    c, _ = cb.cons(res.x)
    viol = np.maximum(0.0, np.maximum(prob.true_lower - c, c - prob.true_upper))
    viol[prob.true_eq] = np.maximum(0.0, np.abs(c - prob.true_lower)[prob.true_eq] - planner.eq_tol)
    gmin = float(res.x.reshape(nfree, dim)[:, -1].min(initial=0.0)) if planner.ground else 0.0
    max_viol = float(max(viol.max(initial=0.0), -gmin, 0.0))
    x_new = cb.to_x(res.x)
    com_err = float(np.max(np.abs(Mh @ x_new.reshape(-1) - target), initial=0.0))
    solve_time = time.perf_counter() - t0
    if res.success and max_viol <= 0.0 and com_err <= planner.com_tol:
        status, message = 'solved', str(res.message)
    elif res.success:
        status, message = ('violates_limits', f'{res.message}; violation {max_viol:.3g}, COM error '
                                              f'{com_err:.3g}')
    else:
        status, message = ('infeasible' if res.status == 4 else 'failed'), str(res.message)
    return GreedyStep(status=status, x=x_new if status == 'solved' else x_prev.copy(),
                      objective=float(res.fun),
                      iterations=int(res.nit), qp_iterations=0, solve_time=solve_time,
                      max_violation=max_viol, message=message)
