"""Compiled (numba) evaluation of the greedy one-step problem: objective, constraint rows and their
analytic derivatives, restricted to the free coordinates, in one call per SQP iteration.

The same formulas as :class:`truss_planner.greedy.FeasibilityRows` (the numpy reference, which the
tests compare against this kernel and against central differences):

- objective (2.28)/(2.29): ``J = ||L - L_ref||^2``, gradient ``2 R^T (L - L_ref)``, Hessian
  ``2 R^T R + sum_k 2 r_k d2 L_k`` with ``d2 L_k = [[K, -K], [-K, K]]``, ``K = (I - u u^T)/L_k``;
- length rows ``L_k^2`` (2.11); segment distance ``d_ij^kl`` (2.12, the five-candidate closest
  points of :func:`truss_kinematics.constraints.segment_distances`, exact for nearly parallel
  segments; envelope-theorem gradient); angle rows ``cos theta`` (2.14); worst-case rigidity index
  ``lambda_{d(d+1)/2+1}(R_u^T R_u) / sum L^2`` (2.17, eigenvector gradient) and the next
  ``rig - 1`` eigenvalues over ``sum L^2`` (``greedy.rows.RIGIDITY_ROWS``); tube length sums;
  move rows ``||p_i - p_i^{j-1}||^2`` (2.27).

Notation
--------
x        (n, dim) positions; z the free coordinates, ``colmap[c]`` the z index of full
         column c or -1
newrow   (n_rows,) index of a feasibility row in the kept set, or -1 (rows of fixed vertices only)
pair_v   (n_pairs, 4) vertices (i, j, k, l) of two edges without a common vertex
triples  (n_triples, 3) (centre i, j, k) of two edges meeting at i
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ['eval_problem', 'eval_rows_full']


@njit(cache=True)
def _two_product(a, b):
    """``a * b = p + e`` exactly (Dekker's TwoProduct, as in truss_kinematics.constraints)."""
    p = a * b
    c = 134217729.0 * a
    ah = c - (c - a)
    al = a - ah
    c = 134217729.0 * b
    bh = c - (c - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


@njit(cache=True)
def _cross_comp(u0, u1, v0, v1):
    """``u0 v1 - u1 v0`` from exact products (accurate for nearly parallel vectors)."""
    p1, e1 = _two_product(u0, v1)
    p2, e2 = _two_product(u1, v0)
    return (p1 - p2) + (e1 - e2)


@njit(cache=True)
def _clip01(v):
    return min(max(v, 0.0), 1.0)


@njit(cache=True)
def _pair_dist2(p0, p1, q0, q1, s, t):
    dist2 = 0.0
    for j in range(p0.shape[0]):
        dd = (p0[j] + s * (p1[j] - p0[j])) - (q0[j] + t * (q1[j] - q0[j]))
        dist2 += dd * dd
    return dist2


@njit(cache=True)
def _seg(p0, p1, q0, q1):
    """Distance of two segments and the closest-point parameters (s, t).

    The algorithm of :func:`truss_kinematics.constraints.segment_distances` (the smallest of five
    candidate pairs: the lines' closest points with s clamped and t projected, and each end point
    projected onto the other segment; s from the accurately rounded normal ``d1 x d2``, so nearly
    parallel segments need no angle threshold). 2D points are taken with z = 0."""
    dim = p0.shape[0]
    d1x = p1[0] - p0[0]
    d1y = p1[1] - p0[1]
    d2x = q1[0] - q0[0]
    d2y = q1[1] - q0[1]
    rx = p0[0] - q0[0]
    ry = p0[1] - q0[1]
    d1z = p1[2] - p0[2] if dim == 3 else 0.0
    d2z = q1[2] - q0[2] if dim == 3 else 0.0
    rz = p0[2] - q0[2] if dim == 3 else 0.0
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    inv_a = 1.0 / a if a > 0.0 else 0.0
    inv_e = 1.0 / e if e > 0.0 else 0.0
    nx = _cross_comp(d1y, d1z, d2y, d2z)
    ny = _cross_comp(d1z, d1x, d2z, d2x)
    nz = _cross_comp(d1x, d1y, d2x, d2y)
    wx = d2y * rz - d2z * ry
    wy = d2z * rx - d2x * rz
    wz = d2x * ry - d2y * rx
    nn = nx * nx + ny * ny + nz * nz
    s0 = _clip01((nx * wx + ny * wy + nz * wz) / nn) if nn > 0.0 else 0.0
    b = d1x * d2x + d1y * d2y + d1z * d2z
    c = d1x * rx + d1y * ry + d1z * rz
    f = d2x * rx + d2y * ry + d2z * rz
    ss = (s0, 0.0, 1.0, _clip01(-c * inv_a), _clip01((b - c) * inv_a))
    ts = (_clip01((f + b * s0) * inv_e), _clip01(f * inv_e), _clip01((f + b) * inv_e), 0.0, 1.0)
    best = np.inf
    s = 0.0
    t = 0.0
    for q in range(5):
        d2q = _pair_dist2(p0, p1, q0, q1, ss[q], ts[q])
        if d2q < best:
            best = d2q
            s = ss[q]
            t = ts[q]
    return math.sqrt(best), s, t


@njit(cache=True)
def _rows(x, edges, pair_v, triples, rig, tube_ptr, tube_edges, vals, grads, gverts):
    """All feasibility rows at x. grads[r, slot, :] is d row / d x[gverts[r, slot]] (slot < 4),
    except the ``rig`` rigidity rows (the smallest non-trivial eigenvalues over sum L^2, returned
    separately). Returns (rho (rig,), drho (rig, n, dim))."""
    n, dim = x.shape
    m = edges.shape[0]
    r = 0
    for k in range(m):
        i = edges[k, 0]
        j = edges[k, 1]
        s = 0.0
        for c in range(dim):
            d = x[i, c] - x[j, c]
            s += d * d
            grads[r, 0, c] = 2.0 * d
            grads[r, 1, c] = -2.0 * d
        vals[r] = s
        gverts[r, 0] = i
        gverts[r, 1] = j
        gverts[r, 2] = -1
        gverts[r, 3] = -1
        r += 1
    for q in range(pair_v.shape[0]):
        a0 = pair_v[q, 0]
        a1 = pair_v[q, 1]
        b0 = pair_v[q, 2]
        b1 = pair_v[q, 3]
        dist, s, t = _seg(x[a0], x[a1], x[b0], x[b1])
        vals[r] = dist
        inv = 1.0 / max(dist, 1e-300)
        for c in range(dim):
            u = ((x[a0, c] + s * (x[a1, c] - x[a0, c]))
                 - (x[b0, c] + t * (x[b1, c] - x[b0, c]))) * inv
            grads[r, 0, c] = (1.0 - s) * u
            grads[r, 1, c] = s * u
            grads[r, 2, c] = -(1.0 - t) * u
            grads[r, 3, c] = -t * u
        gverts[r, 0] = a0
        gverts[r, 1] = a1
        gverts[r, 2] = b0
        gverts[r, 3] = b1
        r += 1
    for q in range(triples.shape[0]):
        i = triples[q, 0]
        j = triples[q, 1]
        k = triples[q, 2]
        na = 0.0
        nb = 0.0
        ab = 0.0
        for c in range(dim):
            da = x[j, c] - x[i, c]
            db = x[k, c] - x[i, c]
            na += da * da
            nb += db * db
            ab += da * db
        na = math.sqrt(na)
        nb = math.sqrt(nb)
        cs = ab / (na * nb)
        vals[r] = cs
        for c in range(dim):
            da = x[j, c] - x[i, c]
            db = x[k, c] - x[i, c]
            ga = db / (na * nb) - cs * da / (na * na)
            gb = da / (na * nb) - cs * db / (nb * nb)
            grads[r, 0, c] = -(ga + gb)
            grads[r, 1, c] = ga
            grads[r, 2, c] = gb
        gverts[r, 0] = i
        gverts[r, 1] = j
        gverts[r, 2] = k
        gverts[r, 3] = -1
        r += 1
    rho = np.zeros(rig)
    drho = np.zeros((rig, n, dim))
    if rig > 0:
        nd = n * dim
        Ru = np.zeros((m, nd))
        S = 0.0
        for kk in range(m):
            i = edges[kk, 0]
            j = edges[kk, 1]
            for c in range(dim):
                d = x[i, c] - x[j, c]
                Ru[kk, i * dim + c] = d
                Ru[kk, j * dim + c] = -d
                S += d * d
        lam, V = np.linalg.eigh(Ru.T @ Ru)
        tcount = dim * (dim + 1) // 2
        for e in range(rig):
            lt = lam[tcount + e]
            v = V[:, tcount + e]
            rho[e] = max(lt, 0.0) / S
            for kk in range(m):
                i = edges[kk, 0]
                j = edges[kk, 1]
                w = 0.0
                for c in range(dim):
                    w += (x[i, c] - x[j, c]) * (v[i * dim + c] - v[j * dim + c])
                for c in range(dim):
                    dv = v[i * dim + c] - v[j * dim + c]
                    dl = 2.0 * w * dv
                    ds = 2.0 * (x[i, c] - x[j, c])
                    drho[e, i, c] += (dl * S - lt * ds) / (S * S)
                    drho[e, j, c] -= (dl * S - lt * ds) / (S * S)
            vals[r] = rho[e]
            gverts[r, 0] = -2          # marker: dense rigidity row
            gverts[r, 1] = e           # of eigenvalue e
            r += 1
    for tt in range(tube_ptr.shape[0] - 1):
        s = 0.0
        for q in range(tube_ptr[tt], tube_ptr[tt + 1]):
            k = tube_edges[q]
            i = edges[k, 0]
            j = edges[k, 1]
            L = 0.0
            for c in range(dim):
                d = x[i, c] - x[j, c]
                L += d * d
            s += math.sqrt(L)
        vals[r] = s
        gverts[r, 0] = -3          # marker: tube row
        r += 1
    return rho, drho


@njit(cache=True)
def eval_rows_full(x, edges, pair_v, triples, rig, tube_ptr, tube_edges, n_rows):
    """Values (n_rows,) and dense Jacobian (n_rows, n*dim) of every feasibility row (reference
    layout of :meth:`FeasibilityRows.evaluate`)."""
    n, dim = x.shape
    vals = np.zeros(n_rows)
    grads = np.zeros((n_rows, 4, dim))
    gverts = np.full((n_rows, 4), -1, dtype=np.int64)
    rho, drho = _rows(x, edges, pair_v, triples, rig, tube_ptr, tube_edges, vals, grads, gverts)
    J = np.zeros((n_rows, n * dim))
    for r in range(n_rows):
        if gverts[r, 0] == -2:
            e = gverts[r, 1]
            for i in range(n):
                for c in range(dim):
                    J[r, i * dim + c] = drho[e, i, c]
        elif gverts[r, 0] == -3:
            pass
        else:
            for slot in range(4):
                v = gverts[r, slot]
                if v >= 0:
                    for c in range(dim):
                        J[r, v * dim + c] += grads[r, slot, c]
    _tube_jac_full(x, edges, tube_ptr, tube_edges, n_rows - (tube_ptr.shape[0] - 1), J)
    return vals, J


@njit(cache=True)
def _tube_jac_full(x, edges, tube_ptr, tube_edges, r0, J):
    n, dim = x.shape
    for tt in range(tube_ptr.shape[0] - 1):
        for q in range(tube_ptr[tt], tube_ptr[tt + 1]):
            k = tube_edges[q]
            i = edges[k, 0]
            j = edges[k, 1]
            L = 0.0
            for c in range(dim):
                d = x[i, c] - x[j, c]
                L += d * d
            L = math.sqrt(L)
            for c in range(dim):
                u = (x[i, c] - x[j, c]) / L
                J[r0 + tt, i * dim + c] += u
                J[r0 + tt, j * dim + c] -= u


@njit(cache=True)
def eval_problem(x, z_prev_free, edges, L_ref, pair_v, triples, rig, tube_ptr, tube_edges, n_rows,
                 keep, colmap, free, nz):
    """Everything one SQP iteration of the greedy step needs, on the free coordinates.

    Parameters
    ----------
    x : (n, dim) current positions (free vertices from the iterate, support vertices fixed)
    z_prev_free : (n_free, dim) free vertex positions at step j-1 (move rows, 2.27)
    keep : (n_keep,) kept feasibility rows; colmap : (n*dim,) z index or -1; free : (n_free,)

    Returns
    -------
    f : float; g : (nz,); B : (nz, nz); c : (n_keep + n_free,); J : (n_keep + n_free, nz)
    L : (m,) edge lengths; U : (m, dim) unit edge vectors (for the constraint curvature)
    """
    n, dim = x.shape
    m = edges.shape[0]
    # objective ---------------------------------------------------------------------------
    f = 0.0
    g = np.zeros(nz)
    B = np.zeros((nz, nz))
    L = np.zeros(m)
    U = np.zeros((m, dim))
    Rf = np.zeros((m, nz))
    for k in range(m):
        i = edges[k, 0]
        j = edges[k, 1]
        s = 0.0
        for c in range(dim):
            d = x[i, c] - x[j, c]
            s += d * d
        Lk = math.sqrt(s)
        L[k] = Lk
        for c in range(dim):
            U[k, c] = (x[i, c] - x[j, c]) / Lk
        res = Lk - L_ref[k]
        f += res * res
        for c in range(dim):
            ci = colmap[i * dim + c]
            cj = colmap[j * dim + c]
            if ci >= 0:
                Rf[k, ci] = U[k, c]
                g[ci] += 2.0 * res * U[k, c]
            if cj >= 0:
                Rf[k, cj] = -U[k, c]
                g[cj] -= 2.0 * res * U[k, c]
        w = 2.0 * res / Lk
        for a in range(dim):
            for b in range(dim):
                Kab = w * ((1.0 if a == b else 0.0) - U[k, a] * U[k, b])
                ia = colmap[i * dim + a]
                ja = colmap[j * dim + a]
                ib = colmap[i * dim + b]
                jb = colmap[j * dim + b]
                if ia >= 0 and ib >= 0:
                    B[ia, ib] += Kab
                if ja >= 0 and jb >= 0:
                    B[ja, jb] += Kab
                if ia >= 0 and jb >= 0:
                    B[ia, jb] -= Kab
                if ja >= 0 and ib >= 0:
                    B[ja, ib] -= Kab
    B += 2.0 * (Rf.T @ Rf)
    # constraint rows ---------------------------------------------------------------------
    vals = np.zeros(n_rows)
    grads = np.zeros((n_rows, 4, dim))
    gverts = np.full((n_rows, 4), -1, dtype=np.int64)
    rho, drho = _rows(x, edges, pair_v, triples, rig, tube_ptr, tube_edges, vals, grads, gverts)
    nk = keep.shape[0]
    nfree = free.shape[0]
    cvec = np.zeros(nk + nfree)
    J = np.zeros((nk + nfree, nz))
    n_tube = tube_ptr.shape[0] - 1
    r_tube0 = n_rows - n_tube
    for q in range(nk):
        r = keep[q]
        cvec[q] = vals[r]
        if r >= r_tube0:
            tt = r - r_tube0
            for qq in range(tube_ptr[tt], tube_ptr[tt + 1]):
                k = tube_edges[qq]
                i = edges[k, 0]
                j = edges[k, 1]
                for c in range(dim):
                    ci = colmap[i * dim + c]
                    cj = colmap[j * dim + c]
                    if ci >= 0:
                        J[q, ci] += U[k, c]
                    if cj >= 0:
                        J[q, cj] -= U[k, c]
        elif gverts[r, 0] == -2:
            e = gverts[r, 1]
            for i in range(n):
                for c in range(dim):
                    ci = colmap[i * dim + c]
                    if ci >= 0:
                        J[q, ci] = drho[e, i, c]
        else:
            for slot in range(4):
                v = gverts[r, slot]
                if v >= 0:
                    for c in range(dim):
                        ci = colmap[v * dim + c]
                        if ci >= 0:
                            J[q, ci] += grads[r, slot, c]
    for a in range(nfree):
        v = free[a]
        s = 0.0
        for c in range(dim):
            d = x[v, c] - z_prev_free[a, c]
            s += d * d
            J[nk + a, colmap[v * dim + c]] = 2.0 * d
        cvec[nk + a] = s
    return f, g, B, cvec, J, L, U


@njit(cache=True)
def active_set_qp(B, g, A, l, u, active, inf):
    """Solve ``min 1/2 p^T B p + g^T p`` s.t. ``l <= A p <= u`` on a guessed active set.

    Rows with ``l == u`` and rows with ``active != 0`` (+1: upper bound, -1: lower bound, the
    OSQP sign convention of the multipliers) are held at their bound; linearly dependent ones are
    dropped (Gram-Schmidt, relative tolerance 1e-10). The KKT system is solved densely and the
    point accepted only when every row satisfies its bounds (1e-9 relative) and every held
    inequality multiplier has its sign (1e-10): the KKT conditions of the strictly convex QP.

    Returns
    -------
    ok : bool
    p : (n,) solution; y : (m,) multipliers (``B p + g + A^T y = 0``, zero off the set)
    """
    m, n = A.shape
    p = np.zeros(n)
    y = np.zeros(m)
    rows = np.empty(n, dtype=np.int64)
    Q = np.zeros((n, n))
    k = 0
    for i in range(m):
        eq = l[i] == u[i]
        if not (eq or active[i] != 0.0):
            continue
        b = u[i] if (eq or active[i] > 0.0) else l[i]
        if abs(b) >= inf:
            return False, p, y
        nrm0 = 0.0
        v = np.empty(n)
        for c in range(n):
            v[c] = A[i, c]
            nrm0 += v[c] * v[c]
        nrm0 = math.sqrt(nrm0)
        if nrm0 == 0.0:
            continue
        for r in range(k):                      # project out the rows already held
            d = 0.0
            for c in range(n):
                d += Q[r, c] * v[c]
            for c in range(n):
                v[c] -= d * Q[r, c]
        nrm = 0.0
        for c in range(n):
            nrm += v[c] * v[c]
        nrm = math.sqrt(nrm)
        if nrm <= 1e-10 * nrm0:
            continue                            # dependent: the primal check covers it
        if k == n:
            return False, p, y
        for c in range(n):
            Q[k, c] = v[c] / nrm
        rows[k] = i
        k += 1
    K = np.zeros((n + k, n + k))
    rhs = np.zeros(n + k)
    for a in range(n):
        for c in range(n):
            K[a, c] = B[a, c]
        rhs[a] = -g[a]
    for r in range(k):
        i = rows[r]
        for c in range(n):
            K[n + r, c] = A[i, c]
            K[c, n + r] = A[i, c]
        eq = l[i] == u[i]
        rhs[n + r] = u[i] if (eq or active[i] > 0.0) else l[i]
    sol = np.linalg.solve(K, rhs)
    for a in range(n + k):
        if not np.isfinite(sol[a]):
            return False, p, y
    for a in range(n):
        p[a] = sol[a]
    for r in range(k):
        i = rows[r]
        yi = sol[n + r]
        if l[i] != u[i]:
            if active[i] > 0.0 and yi < -1e-10:
                return False, p, y
            if active[i] < 0.0 and yi > 1e-10:
                return False, p, y
        y[i] = yi
    for i in range(m):
        ap = 0.0
        for c in range(n):
            ap += A[i, c] * p[c]
        tol = 1e-9 * (1.0 + min(abs(ap), 1e6))
        if ap < l[i] - tol or ap > u[i] + tol:
            return False, p, y
    return True, p, y
