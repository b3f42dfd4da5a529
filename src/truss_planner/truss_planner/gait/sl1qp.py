"""Trust-region S-l1-QP solver of a gait primitive's NLP (:mod:`truss_planner.gait.nlp`).

Minimises the cost of eq. 2.30 subject to the primitive's constraints (eqs. 2.11-2.39, see
:mod:`truss_planner.gait.nlp`). A trust-region S-l1-QP (Fletcher) with a Gauss-Newton Hessian of
the sum of squares, sparse PIQP subproblems with elastic slacks (so every subproblem is feasible,
also from an infeasible initial guess), an exact l1 merit function evaluated on *all*
constraints, a projection of each trial point back onto the equality constraints (against the
Maratos effect), a second-order correction, and screening of far-from-active inequalities out of
the QP.

Notation
--------
z            decision vector (free vertex coordinates of all knots)
r, J_r       objective residuals of eq. 2.30 and their Jacobian: ``f = ||r||^2``
H            Gauss-Newton Hessian ``2 J_r^T J_r`` (plus a small diagonal)
g, J_g       inequality rows ``g(z) <= 0`` and their Jacobian
h, J_h       equality rows ``h(z) = 0`` and their Jacobian
d, delta     QP step and trust-region radius (``|d|_inf <= delta``) [m]
rho          l1 penalty weight of the merit ``phi = f + rho (sum max(g, 0) + sum |h|)``
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import piqp
import scipy.sparse as sp
import scipy.sparse.linalg  # noqa: F401  (sp.linalg)

from .nlp import PrimitiveNLP

__all__ = ['SQPResult', 'solve_sl1qp']


@dataclass
class SQPResult:
    """Outcome of :func:`solve_sl1qp`."""

    z: np.ndarray
    cost: float
    max_violation: float
    iterations: int
    converged: bool
    status: str
    time_s: float
    history: list = field(default_factory=list)


def _merit(nlp, z, rho):
    f = nlp.cost(z)
    g, _, _, h, _, _ = nlp.constraints(z, jac=False)
    v = float(np.sum(np.maximum(g, 0.0)) + np.sum(np.abs(h)))
    viol = float(max(np.max(g, initial=0.0), np.max(np.abs(h), initial=0.0)))
    return f + rho * v, f, viol


def solve_sl1qp(nlp: PrimitiveNLP, z0=None, *, max_iter: int = 200, delta0: float = 0.05,
                delta_max: float = 0.3, rho: float = 10.0, ctol: float = 1e-6, xtol: float = 1e-7,
                ftol: float = 1e-10, ftol_flat: float = 1e-6, progress=None,
                time_limit: float = 600.0) -> SQPResult:
    """Minimise eq. 2.30 subject to the primitive's constraints with a trust-region S-l1-QP.

    Parameters
    ----------
    nlp : PrimitiveNLP
    z0 : ndarray, shape (nz,), optional
        Initial guess (default ``nlp.z0``); may be infeasible.
    max_iter : int
    delta0, delta_max : float
        Initial and largest trust-region radius (infinity norm on vertex coordinates) [m].
    rho : float
        Initial l1 penalty weight (raised when the linearised constraints stay violated).
    ctol, xtol, ftol : float
        Constraint, step and relative predicted-reduction tolerances.
    ftol_flat : float
        Also converged after three accepted feasible steps that each lower the merit by less than
        this fraction.
    progress : callable(str) or None
        Receives one line per iteration.

    Returns
    -------
    SQPResult
    """
    t0 = time.perf_counter()
    z = (nlp.z0 if z0 is None else np.asarray(z0, dtype=float)).copy()
    nz = z.size
    delta = delta0
    phi, f, viol = _merit(nlp, z, rho)
    history = []
    converged = False
    status = 'max_iter'
    small_steps = 0
    flat = 0
    it = 0
    for it in range(1, max_iter + 1):
        if time.perf_counter() - t0 > time_limit:
            status = 'time_limit'
            break
        r, Jr = nlp.objective(z)
        g, Jg, fg, h, Jh, fh = nlp.constraints(z)
        # a row with g + delta ||Jg_row||_1 < 0 cannot become active inside the trust region
        # (|d|_inf <= delta): leaving it out does not change the QP's solution
        reach = np.asarray(abs(Jg).sum(axis=1)).reshape(-1)
        keep = (g > -nlp.screen_margin(fg)) & (g + 1.05 * delta * reach > -1e-12)
        gs, Jgs = g[keep], Jg[keep]
        grad = 2.0 * (Jr.T @ r)
        H = (2.0 * (Jr.T @ Jr)).tocsc()
        H = H + sp.diags(np.full(nz, 1e-8 + 1e-6 * max(float(H.diagonal().max()), 1e-12)))
        d, lin_viol0, lin_viol, qval, y = _qp_step(H, grad, gs, Jgs, h, Jh, delta, rho)
        if d is None:
            status = 'qp_failed'
            break
        dec = lin_viol0 - lin_viol
        if dec > 1e-12 and qval > 0.0:
            rho_need = 2.0 * qval / dec
            if rho_need > rho:
                rho = min(max(rho_need, 2.0 * rho), 1e8)
                phi, f, viol = _merit(nlp, z, rho)
        if y is not None:
            ns = int(keep.sum())
            yg = np.zeros(g.size)
            yg[keep] = np.maximum(y[:ns], 0.0)
            rho_y = 1.5 * float(np.max(np.abs(y), initial=0.0))
            if rho_y > rho:
                rho = min(rho_y, 1e8)
                phi, f, viol = _merit(nlp, z, rho)
        pred = rho * lin_viol0 - (qval + rho * lin_viol)
        step = float(np.max(np.abs(d)))
        if pred <= ftol * (1.0 + abs(f)) or step < xtol:
            if viol <= ctol:
                converged, status = True, 'converged'
                break
            delta = min(delta * 2.0, delta_max)
            small_steps += 1
            if small_steps > 5:
                status = 'stalled_infeasible'
                break
            continue
        small_steps = 0
        if h.size:
            # pull the trial point back onto the equality constraints (tube lengths, tipping)
            d = nlp.restore_equalities(z + d, iters=2, tol=1e-9) - z
        phi_new, f_new, viol_new = _merit(nlp, z + d, rho)
        ratio = (phi - phi_new) / pred
        if ratio < 0.5:
            # second-order correction: pull the equalities and active inequalities back
            d_soc = _soc(nlp, z + d, Jh, Jgs, gs + Jgs @ d, keep)
            if d_soc is not None:
                phi_s, f_s, viol_s = _merit(nlp, z + d + d_soc, rho)
                ratio_s = (phi - phi_s) / pred
                if ratio_s > ratio:
                    d, phi_new, f_new, viol_new, ratio = d + d_soc, phi_s, f_s, viol_s, ratio_s
        accepted = ratio >= 1e-4
        if accepted:
            rel = (phi - phi_new) / (1.0 + abs(phi))
            flat = flat + 1 if (rel < ftol_flat and viol_new <= ctol) else 0
            z = z + d
            phi, f, viol = phi_new, f_new, viol_new
        if ratio > 0.75 and step > 0.8 * delta:
            delta = min(2.0 * delta, delta_max)
        elif ratio < 0.25:
            delta = 0.3 * min(delta, step)
        history.append((it, f, viol, delta, rho, ratio, int(keep.sum()) + h.size))
        if progress is not None:
            progress(f'  it {it:3d}  cost {f:.6f}  viol {viol:.2e}  step {step:.2e}  '
                     f'delta {delta:.2e}  rho {rho:.1e}  ratio {ratio:+.2f}  rows '
                     f'{int(keep.sum()) + h.size}')
        if accepted and viol <= ctol and ((step < 1e-5 and abs(pred) < 1e-9 * (1 + f))
                                          or flat >= 3):
            converged, status = True, 'converged'
            break
        if delta < 1e-9:
            status = 'trust_region_collapsed'
            converged = viol <= ctol
            break
    return SQPResult(z=z, cost=nlp.cost(z), max_violation=nlp.violation(z), iterations=it,
                     converged=converged, status=status, time_s=time.perf_counter() - t0,
                     history=history)


def _piqp(P, c, A, b, G, hu, xl, xu, max_iter=200):
    solver = piqp.SparseSolver()
    solver.settings.eps_abs = 1e-9
    solver.settings.eps_rel = 1e-10
    solver.settings.max_iter = max_iter
    solver.setup(P, c, A, b, G, np.full(G.shape[0], -1e30), hu, xl, xu)
    status = solver.solve()
    res = solver.result
    if status != piqp.PIQP_SOLVED or not np.all(np.isfinite(res.x)):
        return None
    return res


def _qp_step(H, grad, g, Jg, h, Jh, delta, rho):
    """Trust-region QP step (PIQP, sparse proximal interior point).

    At a feasible point the plain QP ``min 1/2 d'Hd + grad'd`` s.t. ``g + Jg d <= 0``,
    ``h + Jh d = 0``, ``|d|_inf <= delta`` is solved (``d = 0`` is feasible). Otherwise the elastic
    l1 QP with slacks on every linearised constraint, weighted by the penalty ``rho``
    (``g + Jg d <= s``, ``h + Jh d = p - q``, ``s, p, q >= 0``), which is always feasible.

    Returns
    -------
    d, lin_viol0, lin_viol, qval, y
        Step, linearised l1 violation before and after, model value, multipliers per row
        (inequalities then equalities; ``grad + H d + Jg' y_g + Jh' y_h = 0``).
    """
    nz = grad.size
    ng, nh = g.size, h.size
    P = sp.triu(H).tocsc()
    lv0 = float(np.sum(np.maximum(g, 0.0)) + np.sum(np.abs(h)))
    if lv0 <= 1e-6:
        # (nearly) feasible: the plain QP is (nearly) feasible too; short iteration budget, the
        # elastic QP below catches the rest
        res = _piqp(P, grad, Jh.tocsc(), -h, Jg.tocsc(), -g, np.full(nz, -delta),
                    np.full(nz, delta),
                    max_iter=40)
        if res is not None:
            d = np.clip(res.x, -delta, delta)
            y = np.concatenate([res.z_u - res.z_l, res.y])
            return _finish(d, H, grad, g, Jg, h, Jh, lv0, y)
    # elastic multipliers are capped by rho: they carry no information for the penalty update
    ns = ng + 2 * nh
    Pe = sp.block_diag([P, sp.csc_matrix((ns, ns))], format='csc')
    c = np.concatenate([grad, np.full(ns, rho)])
    Ae = sp.hstack([Jh, sp.csc_matrix((nh, ng)), -sp.identity(nh), sp.identity(nh)], format='csc')
    Ge = sp.hstack([Jg, -sp.identity(ng), sp.csc_matrix((ng, 2 * nh))], format='csc')
    xl = np.concatenate([np.full(nz, -delta), np.zeros(ns)])
    xu = np.concatenate([np.full(nz, delta), np.full(ns, 1e30)])
    res = _piqp(Pe, c, Ae, -h, Ge, -g, xl, xu)
    if res is None:
        return None, lv0, 0.0, 0.0, None
    d = np.clip(res.x[:nz], -delta, delta)
    return _finish(d, H, grad, g, Jg, h, Jh, lv0, None)


def _finish(d, H, grad, g, Jg, h, Jh, lv0, y):
    lv = float(np.sum(np.maximum(g + Jg @ d, 0.0)) + np.sum(np.abs(h + Jh @ d)))
    qval = float(0.5 * d @ (H @ d) + grad @ d)
    return d, lv0, lv, qval, y


def _soc(nlp, z_trial, Jh, Jgs, g_lin, keep):
    """Second-order correction: least-norm ``A d_c = -c(z + d)`` on the equalities and the
    inequalities active in the QP (sparse normal equations)."""
    g, _, _, h, _, _ = nlp.constraints(z_trial, jac=False)
    act = g_lin > -1e-8
    rows, vals = [Jh], [h]
    if np.any(act):
        rows.append(Jgs[act])
        vals.append(g[keep][act])
    A = sp.vstack(rows).tocsr()
    c = np.concatenate(vals)
    if A.shape[0] == 0:
        return None
    M = (A @ A.T + 1e-10 * sp.identity(A.shape[0])).tocsc()
    try:
        y = sp.linalg.spsolve(M, c)
    except Exception:  # singular normal equations: skip the correction
        return None
    if not np.all(np.isfinite(y)):
        return None
    return -(A.T @ y)
