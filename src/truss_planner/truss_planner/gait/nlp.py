"""Sparse nonlinear programme of a gait primitive (eqs. 2.30-2.39).

The decision vector ``z`` holds the free vertex coordinates of all knots; every knot
configuration is an affine function of it, ``x_full = T z + x_const`` (support feet and fixed
knots live in ``x_const``; the linked last knot of a periodic gait, eq. 2.39, is a rigid image of
knot 0 and appears in ``T``). All constraint Jacobians are assembled sparse in ``x_full`` and
mapped by ``T``. The solver is :func:`truss_planner.gait.sl1qp.solve_sl1qp`.

Notation
--------
K          number of knots (``N_steps + 1``; knot 0 is ``x^0``), ``X`` is ``(K, n, 3)``
L(x^j)     edge lengths of knot j, ``(m,)``
r          objective residuals ``L(x^j) - L(x^{j-1})``, j = 1..N (eq. 2.30: ``J = ||r||^2``)
C^j x^j=b  support feet of knot j held at their grid positions (eq. 2.31): eliminated (constant)
g, h       inequality ``g(z) <= 0`` and equality ``h(z) = 0`` constraints
M x        centre of mass (eq. 2.21) with the robot's lumped masses
d_move     node move bound between non-tipping knots (eq. 2.27)
c          edge-length change bound across a tip (eq. 2.37)

Constraint families (each row tagged with its family):

``length_min``/``length_max`` (2.11, on L), ``collision`` (2.12, ``d_min - d``), ``angle`` (2.14,
``cos theta - cos theta_min``: the angle stays *above* theta_min), ``rigidity`` (2.17,
``rho_min - rho``), ``ground`` (2.25, ``-z``), ``com`` (2.32, outward edge normals of the support
triangle), ``com_tip`` (2.34, equality), ``tube`` (sum of a tube's edge lengths, equality),
``move`` (2.27, squared), ``tip_dist`` (2.35-2.36, squared, equality), ``tip_len`` (2.37),
``tip_land`` (eq. RL below: the tip knot's shape rolled rigidly about the tipping edge lands on
``s`` with every other vertex ``clearance`` above the ground).

Rigid landing (eq. RL). At a tip knot the tipping edge ``(c1, c2)`` lies on the ground, so its
axis ``u`` and the horizontal outward normal ``w`` of the support triangle at that edge are
constants. A vertex ``p`` has the in-plane coordinates ``d = (p - x_c1) . w`` and ``z``; rolling
the frozen shape about the axis until ``s`` touches the ground (angle ``atan2(z_s, d_s)``) leaves
``p`` at the height

    z'(p) = (z d_s - d z_s) / rho_s,        rho_s = sqrt(d_s^2 + z_s^2),

and the rows read ``clearance - z'(p) <= 0`` for every vertex but ``c1, c2, s``. Without them
the knot after the tip may reach ``s`` only through the length change ``c`` of eq. 2.37, while the
body, which tips faster than its actuators move, lands on another vertex.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg  # noqa: F401  (sp.linalg)

from truss_kinematics.constraints import angle_triples, collision_pairs, segment_distances

__all__ = ['TipSpec', 'PeriodicLink', 'PrimitiveNLP']


@dataclass
class TipSpec:
    """One rolling event between knot ``knot`` and ``knot + 1``.

    Attributes
    ----------
    knot : int
        Tipping knot ``j*`` (centre of mass on the tipping edge).
    edge : tuple of int
        Vertices ``(c1, c2)`` of the tipping edge (support feet before and after).
    landing : int
        Vertex ``s`` that touches the ground after the tip.
    landing_xy : ndarray, shape (2,)
        Grid point where ``s`` lands.
    """

    knot: int
    edge: tuple
    landing: int
    landing_xy: np.ndarray


@dataclass
class PeriodicLink:
    """Eq. 2.39: ``x^N[i] = Q x^0[sigma[i]] + t`` (rigid map and node correspondence)."""

    Q: np.ndarray
    t: np.ndarray
    sigma: np.ndarray


class PrimitiveNLP:
    """Gait primitive optimisation problem (eqs. 2.30-2.37, optionally 2.39) on stacked knots.

    Parameters
    ----------
    edges : ndarray of int, shape (m, 2)
    mass : ndarray, shape (n,)
        Lumped vertex masses (sec. 2.6.1).
    limits : truss_kinematics.model.Limits
    K : int
        Number of knots (N_steps + 1).
    supports : list of K tuples of 3 int
        Support feet of each knot.
    triangles : list of K ndarray (3, 2)
        Corner positions of each knot's support triangle (same order as ``supports``).
    fixed : dict int -> ndarray (n, 3)
        Knots held fixed entirely (start and end of a one-step primitive, eq. 2.38).
    x_guess : ndarray, shape (K, n, 3)
        Initial guess (also supplies the feet positions).
    tips : list of TipSpec
    tubes : list of ndarray of int
        Edge ids of each tube (isoperimetric robots; equality rows keep their total lengths).
    tube_lengths : list of float
    rigidity : bool
        Enforce eq. 2.17 (not needed for K5, Theorem 2).
    move_max, tip_c : float
        ``d_move`` (2.27) and ``c`` (2.37).
    periodic : PeriodicLink or None
        When given, knot ``K-1`` is linked to knot 0 by eq. 2.39 (knot 0 is free).
    landing_clearance : float
        Ground rows of the knot after each tip read ``clearance - z <= 0`` (every vertex but the
        new feet that high above the ground, :class:`truss_planner.gait.GaitSpec`), and the rigid
        landing rows (eq. RL) of each tip knot keep the same clearance (none when 0).
    """

    def __init__(self, edges, mass, limits, K, supports, triangles, fixed, x_guess, tips,
                 tubes=(), tube_lengths=(), rigidity=False, move_max=None, tip_c=0.01,
                 periodic=None, landing_clearance=0.0):
        self.edges = np.asarray(edges, dtype=np.int64)
        self.m = self.edges.shape[0]
        self.mass = np.asarray(mass, dtype=float) / float(np.sum(mass))
        self.n = self.mass.shape[0]
        self.K = int(K)
        self.limits = limits
        self.supports = [tuple(int(v) for v in s) for s in supports]
        self.triangles = [np.asarray(t, dtype=float) for t in triangles]
        self.fixed = {int(k): np.asarray(v, dtype=float) for k, v in fixed.items()}
        self.tips = list(tips)
        self.tubes = [np.asarray(t, dtype=np.int64) for t in tubes]
        self.tube_lengths = np.asarray(tube_lengths, dtype=float)
        self.rigidity = bool(rigidity)
        self.d_move = float(limits.move_max if move_max is None else move_max)
        self.tip_c = float(tip_c)
        self.landing_clearance = float(landing_clearance)
        if not (np.isfinite(self.landing_clearance) and self.landing_clearance >= 0.0):
            raise ValueError(f'landing_clearance must be finite and >= 0, got {landing_clearance}')
        self.periodic = periodic
        self.cos_min = float(np.cos(np.radians(limits.angle_min_deg)))
        self.pairs = collision_pairs(self.edges, self.n)
        self.triples = angle_triples(self.edges, self.n)
        self._build_variables(np.asarray(x_guess, dtype=float))
        self._build_static()
        self._plans = {}
        self._margins = (None, None)

    # ------------------------------------------------------------------ variables
    def _col(self, k, i, c):
        return (k * self.n + i) * 3 + c

    def _build_variables(self, x_guess):
        K, n = self.K, self.n
        N = K - 1
        x_const = x_guess.copy()
        for k, xk in self.fixed.items():
            x_const[k] = xk
        free = np.ones((K, n), dtype=bool)
        for k in self.fixed:
            free[k] = False
        for k in range(K):
            free[k, list(self.supports[k])] = False
        if self.periodic is not None:
            free[N] = False
        self.free = free
        idx = -np.ones((K, n, 3), dtype=np.int64)
        idx[free] = np.arange(int(free.sum()) * 3).reshape(-1, 3)
        self.var_index = idx
        self.nz = int(free.sum()) * 3
        rows, cols, vals = [], [], []
        fk, fi = np.nonzero(free)
        for c in range(3):
            rows.append(self._col(fk, fi, c))
            cols.append(idx[fk, fi, c])
            vals.append(np.ones(fk.size))
        if self.periodic is not None:
            Q, sig = self.periodic.Q, self.periodic.sigma
            for i in range(n):
                j = int(sig[i])
                if not free[0, j]:
                    continue
                for a in range(3):
                    for b in range(3):
                        if Q[a, b] != 0.0:
                            rows.append(np.array([self._col(N, i, a)]))
                            cols.append(np.array([idx[0, j, b]]))
                            vals.append(np.array([Q[a, b]]))
        self.T = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                               shape=(K * n * 3, self.nz))
        self.x_const = x_const
        self.const_mask = np.ones((K, n, 3), dtype=bool)
        self.const_mask[free] = False
        if self.periodic is not None:
            for i in range(n):
                if free[0, int(self.periodic.sigma[i])]:
                    self.const_mask[N, i] = False
        self.z0 = x_guess[free].reshape(-1).copy()

    def x_of(self, z) -> np.ndarray:
        """Knot configurations ``(K, n, 3)`` of a decision vector."""
        x = (self.T @ z).reshape(self.K, self.n, 3)
        x = np.where(self.const_mask, self.x_const, x)
        if self.periodic is not None:
            N = self.K - 1
            Q, t, sig = self.periodic.Q, self.periodic.t, self.periodic.sigma
            x[N] = x[0][sig] @ Q.T + t
        return x

    def z_of(self, x) -> np.ndarray:
        """Decision vector of knot configurations (free coordinates)."""
        return np.asarray(x)[self.free].reshape(-1).copy()

    # ------------------------------------------------------------------ static structure
    def _build_static(self):
        K, N = self.K, self.K - 1
        ck = [k for k in range(K) if k not in self.fixed
              and not (self.periodic is not None and k == N)]
        self.cknots = np.array(ck, dtype=np.int64)
        tipk = {t.knot for t in self.tips}
        self.tip_knots = tipk
        mv = []
        for k in range(N):
            if k in tipk:
                continue
            nodes = np.nonzero(self.free[k] | self.free[k + 1]
                               | (~self.const_mask[k + 1].all(axis=1)))[0]
            for i in nodes:
                mv.append((k, i))
        self.move_pairs = np.array(mv, dtype=np.int64).reshape(-1, 2)
        # ground rows: non-support vertices of constraint knots
        gr = [(k, i) for k in ck for i in range(self.n) if i not in self.supports[k]]
        self.ground_pairs = np.array(gr, dtype=np.int64).reshape(-1, 2)
        landed = {t.knot + 1 for t in self.tips}
        self.ground_offset = np.array([self.landing_clearance if k in landed else 0.0
                                       for (k, _i) in gr], dtype=float)
        # centre of mass rows: outward normals of each knot's support triangle (2.32 / 2.34)
        com_rows = []   # (knot, normal(2), offset, is_equality)
        for k in ck:
            tri = self.triangles[k]
            cen = tri.mean(axis=0)
            tip_edge = None
            for t in self.tips:
                if t.knot == k:
                    tip_edge = set(t.edge)
            sup = self.supports[k]
            for e in range(3):
                p, q = tri[e], tri[(e + 1) % 3]
                d = q - p
                nrm = np.array([d[1], -d[0]]) / np.linalg.norm(d)
                if np.dot(nrm, cen - p) > 0:
                    nrm = -nrm
                eq = tip_edge is not None and {sup[e], sup[(e + 1) % 3]} == tip_edge
                com_rows.append((k, nrm, float(np.dot(nrm, p)), eq))
        self.com_rows = com_rows
        self._rigid_landing = [self._rigid_landing_frame(t) for t in self.tips] \
            if self.landing_clearance > 0.0 else []
        self._com = {'knot': np.array([r[0] for r in com_rows], dtype=np.int64),
                     'normal': np.array([r[1] for r in com_rows]).reshape(-1, 2),
                     'offset': np.array([r[2] for r in com_rows]),
                     'eq': np.array([r[3] for r in com_rows], dtype=bool)}

    def _rigid_landing_frame(self, tip: TipSpec) -> tuple:
        """Constants of eq. RL for one tip: ``(knot, s, others, origin, w)``."""
        k = tip.knot
        c1, c2 = (int(v) for v in tip.edge)
        sup = self.supports[k]
        a = next(v for v in sup if v not in (c1, c2))
        p1, p2, pa = (self.x_const[k, v] for v in (c1, c2, a))
        u = p2[:2] - p1[:2]
        w = np.array([u[1], -u[0]]) / np.linalg.norm(u)
        if np.dot(w, pa[:2] - p1[:2]) > 0.0:
            w = -w
        others = np.array([v for v in range(self.n) if v not in (c1, c2, tip.landing)],
                          dtype=np.int64)
        return k, int(tip.landing), others, p1.copy(), np.array([w[0], w[1], 0.0])

    def rigid_landing_heights(self, X) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Eq. RL for every tip: heights ``z'`` of the other vertices after the rigid roll, and
        their gradients in the other vertex and in ``s``.

        Returns
        -------
        zr : ndarray, shape (r,)
        grad_p, grad_s : ndarray, shape (r, 3)
        """
        zr, gp, gs = [], [], []
        for k, s, others, o, w in self._rigid_landing:
            ps = X[k, s] - o
            d_s, z_s = float(ps @ w), float(ps[2])
            rho = float(np.hypot(d_s, z_s))
            P = X[k, others] - o
            d, z = P @ w, P[:, 2]
            num = z * d_s - d * z_s
            zr.append(num / rho)
            e_z = np.array([0.0, 0.0, 1.0])
            gp.append(np.tile((d_s / rho) * e_z - (z_s / rho) * w, (others.size, 1)))
            dd = z / rho - num * d_s / rho ** 3
            dz = -d / rho - num * z_s / rho ** 3
            gs.append(dd[:, None] * w[None, :] + dz[:, None] * e_z[None, :])
        if not zr:
            return np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))
        return np.concatenate(zr), np.concatenate(gp), np.concatenate(gs)

    # ------------------------------------------------------------------ kernels
    def lengths(self, X):
        """Edge lengths ``(K, m)`` and unit vectors ``(K, m, 3)`` (from vertex 1 to vertex 0)."""
        D = X[:, self.edges[:, 0]] - X[:, self.edges[:, 1]]
        L = np.linalg.norm(D, axis=2)
        return L, D / L[..., None]

    def objective(self, z):
        """Residuals ``r`` (eq. 2.30) and their sparse Jacobian ``dr/dz``."""
        X = self.x_of(z)
        L, U = self.lengths(X)
        r = (L[1:] - L[:-1]).reshape(-1)
        K, m, n = self.K, self.m, self.n
        kk = np.arange(1, K)[:, None].repeat(m, 1)
        row = np.arange((K - 1) * m).reshape(K - 1, m)
        rows, cols, vals = [], [], []
        for sgn, kn in ((1.0, kk), (-1.0, kk - 1)):
            for end, s2 in ((0, 1.0), (1, -1.0)):
                vi = self.edges[:, end][None, :].repeat(K - 1, 0)
                for c in range(3):
                    rows.append(row.reshape(-1))
                    cols.append(self._col(kn, vi, c).reshape(-1))
                    vals.append((sgn * s2 * U[kn, np.arange(m)[None, :], c]).reshape(-1))
        J = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=((K - 1) * m, K * n * 3)) @ self.T
        return r, J

    def cost(self, z) -> float:
        """Eq. 2.30."""
        L, _ = self.lengths(self.x_of(z))
        return float(np.sum((L[1:] - L[:-1]) ** 2))

    def constraints(self, z, jac=True, eq_only=False):
        """All constraints: ``(g, Jg, fam_g, h, Jh, fam_h)`` with ``g <= 0``, ``h = 0``.

        Jacobians are sparse ``(rows, nz)`` (None when ``jac`` is False); ``fam_*`` are family
        names per row. ``eq_only`` skips the inequalities (``g`` is then empty).
        """
        X = self.x_of(z)
        lim = self.limits
        ncols = self.K * self.n * 3
        plans = self._plans.get(eq_only, (None, None))
        G = _Null() if eq_only else _Rows(ncols, plans[0])
        E = _Rows(ncols, plans[1])
        ck = self.cknots
        col = self._col
        # lengths (2.11)
        L, U = self.lengths(X)
        Lk, Uk = L[ck], U[ck]
        kk = ck[:, None].repeat(self.m, 1)
        v0 = self.edges[None, :, 0].repeat(ck.size, 0)
        v1 = self.edges[None, :, 1].repeat(ck.size, 0)
        verts = np.stack([col(kk, v0, 0), col(kk, v1, 0)], axis=-1)      # (nk, m, 2) base cols
        grads = np.stack([Uk, -Uk], axis=2)                               # (nk, m, 2, 3)
        vr = verts.reshape(-1, 2)
        G.add('length_max', (Lk - lim.length_max).reshape(-1), vr, grads.reshape(-1, 2, 3))
        G.add('length_min', (lim.length_min - Lk).reshape(-1), vr, -grads.reshape(-1, 2, 3))
        # collisions (2.12)
        if not eq_only and self.pairs.size:
            e1, e2 = self.edges[self.pairs[:, 0]], self.edges[self.pairs[:, 1]]
            P = self.pairs.shape[0]
            kk = ck[:, None].repeat(P, 1).reshape(-1)
            i1, j1 = np.tile(e1[:, 0], ck.size), np.tile(e1[:, 1], ck.size)
            i2, j2 = np.tile(e2[:, 0], ck.size), np.tile(e2[:, 1], ck.size)
            d, s, t, diff = segment_distances(X[kk, i1], X[kk, j1], X[kk, i2], X[kk, j2])
            nrm = diff / np.maximum(d, 1e-12)[:, None]
            gr = np.stack([(1 - s)[:, None] * nrm, s[:, None] * nrm,
                           -(1 - t)[:, None] * nrm, -t[:, None] * nrm], axis=1)
            vv = np.stack([col(kk, i1, 0), col(kk, j1, 0), col(kk, i2, 0), col(kk, j2, 0)], axis=1)
            G.add('collision', lim.collision_distance - d, vv, -gr)
        # angles (2.14, angle above theta_min)
        if not eq_only and self.triples.size:
            T3 = self.triples.shape[0]
            kk = ck[:, None].repeat(T3, 1).reshape(-1)
            vi, vj, vk = (np.tile(self.triples[:, q], ck.size) for q in range(3))
            a = X[kk, vj] - X[kk, vi]
            b = X[kk, vk] - X[kk, vi]
            na = np.linalg.norm(a, axis=1)
            nb = np.linalg.norm(b, axis=1)
            cs = np.einsum('ij,ij->i', a, b) / (na * nb)
            ga = b / (na * nb)[:, None] - cs[:, None] * a / (na * na)[:, None]
            gb = a / (na * nb)[:, None] - cs[:, None] * b / (nb * nb)[:, None]
            vv = np.stack([col(kk, vi, 0), col(kk, vj, 0), col(kk, vk, 0)], axis=1)
            G.add('angle', cs - self.cos_min, vv, np.stack([-ga - gb, ga, gb], axis=1))
        # rigidity (2.17)
        if not eq_only and self.rigidity:
            rho, grad = _rigidity_batch(X[ck], self.edges)
            vv = np.array([[col(k, i, 0) for i in range(self.n)] for k in ck])
            G.add('rigidity', lim.rigidity_index_min - rho, vv, -grad)
        # ground (2.25)
        gp = self.ground_pairs
        if not eq_only and gp.size:
            G.add('ground', self.ground_offset - X[gp[:, 0], gp[:, 1], 2],
                  col(gp[:, 0], gp[:, 1], 0)[:, None],
                  np.tile(np.array([[[0.0, 0.0, -1.0]]]), (gp.shape[0], 1, 1)))
        # centre of mass (2.32, 2.34)
        cr = self._com
        com = np.einsum('i,kic->kc', self.mass, X[cr['knot']])[:, :2]
        val = np.sum(cr['normal'] * com, axis=1) - cr['offset']
        for eq, box, fam in ((False, G, 'com'), (True, E, 'com_tip')):
            sel = cr['eq'] == eq
            if np.any(sel):
                ks = cr['knot'][sel]
                gg = self.mass[None, :, None] * np.concatenate([cr['normal'][sel],
                                                                np.zeros((ks.size, 1))],
                                                               1)[:, None, :]
                box.add(fam, val[sel], col(ks[:, None], np.arange(self.n)[None, :], 0), gg)
        # tube lengths (isoperimetric)
        for tube, tl in zip(self.tubes, self.tube_lengths):
            val = L[ck][:, tube].sum(axis=1) - tl
            kk = ck[:, None].repeat(tube.size, 1)
            vv = np.concatenate([col(kk, self.edges[tube, 0][None, :], 0),
                                 col(kk, self.edges[tube, 1][None, :], 0)], axis=1)
            Ut = U[ck][:, tube]
            E.add('tube', val, vv, np.concatenate([Ut, -Ut], axis=1))
        # move (2.27)
        mp = self.move_pairs
        if not eq_only and mp.size:
            dx = X[mp[:, 0] + 1, mp[:, 1]] - X[mp[:, 0], mp[:, 1]]
            vv = np.stack([col(mp[:, 0] + 1, mp[:, 1], 0), col(mp[:, 0], mp[:, 1], 0)], axis=1)
            G.add('move', np.sum(dx * dx, axis=1) - self.d_move ** 2, vv,
                  np.stack([2 * dx, -2 * dx], axis=1))
        # tipping (2.35-2.37)
        for tip in self.tips:
            k = tip.knot
            s = tip.landing
            for cnode in tip.edge:
                ell2 = float(np.sum((self.x_const[k + 1, cnode, :2] - tip.landing_xy) ** 2))
                dv = X[k, s] - X[k, cnode]
                E.add('tip_dist', np.array([dv @ dv - ell2]),
                      np.array([[col(k, s, 0), col(k, cnode, 0)]]), np.array([[2 * dv, -2 * dv]]))
            vv = np.concatenate([col(k + 1, self.edges[:, 0], 0)[:, None],
                                 col(k + 1, self.edges[:, 1], 0)[:, None],
                                 col(k, self.edges[:, 0], 0)[:, None],
                                 col(k, self.edges[:, 1], 0)[:, None]], axis=1)
            dl = L[k + 1] - L[k]
            gr = np.stack([U[k + 1], -U[k + 1], -U[k], U[k]], axis=1)
            G.add('tip_len', dl - self.tip_c, vv, gr)
            G.add('tip_len', -dl - self.tip_c, vv, -gr)
        # rigid landing (eq. RL)
        if not eq_only and self._rigid_landing:
            zr, gp_, gs_ = self.rigid_landing_heights(X)
            vv = np.concatenate([np.stack([col(k, others, 0), np.full(others.size, col(k, s, 0))],
                                          axis=1)
                                 for k, s, others, _o, _w in self._rigid_landing])
            G.add('tip_land', self.landing_clearance - zr, vv, -np.stack([gp_, gs_], axis=1))
        T = self.T if (jac or eq_only not in self._plans) else None
        g, Jg, fg = G.build(T)
        h, Jh, fh = E.build(T)
        if not jac:
            Jg = Jh = None
        self._plans[eq_only] = (getattr(G, 'plan', None), E.plan)
        return g, Jg, fg, h, Jh, fh

    def restore_equalities(self, z, iters: int = 10, tol: float = 1e-10):
        """Gauss-Newton least-norm projection of ``z`` onto the equality constraints (tube
        lengths, tipping distances, centre of mass on the tipping edge)."""
        z = np.asarray(z, float).copy()
        for _ in range(iters):
            _, _, _, h, Jh, _ = self.constraints(z, eq_only=True)
            if h.size == 0 or np.max(np.abs(h)) < tol:
                break
            A = Jh.tocsc()
            y = sp.linalg.spsolve((A @ A.T + 1e-12 * sp.identity(A.shape[0])).tocsc(), h)
            z = z - A.T @ y
        return z

    def violation(self, z) -> float:
        """Largest constraint violation at ``z``."""
        g, _, _, h, _, _ = self.constraints(z, jac=False)
        return float(max(np.max(g, initial=0.0), np.max(np.abs(h), initial=0.0)))

    def screen_margin(self, fam: np.ndarray) -> np.ndarray:
        """Rows with ``g > -margin`` enter the QP; the merit function always sees all rows."""
        if self._margins[0] is fam:
            return self._margins[1]
        lim = self.limits
        scale = max(lim.length_min, 0.2)
        table = {'length_max': 0.3 * scale * 4, 'length_min': 0.3 * scale * 2, 'collision': 0.35,
                 'angle': 0.35, 'rigidity': 4.0 * lim.rigidity_index_min, 'ground': 0.3,
                 'com': np.inf, 'move': np.inf, 'tip_len': np.inf}
        out = np.array([table.get(f, np.inf) for f in fam])
        self._margins = (fam, out)
        return out


class _Null:
    """Sink for skipped rows."""

    def add(self, *args, **kwargs):
        pass

    def build(self, T):
        return np.zeros(0), (sp.csr_matrix((0, T.shape[1])) if T is not None
                             else None), np.zeros(0, dtype=object)


class _Rows:
    """Accumulator of constraint rows with sparse gradient blocks (each block = 3 columns).

    The row layout of a problem never changes between calls, so the first call records it in a
    plan (families, sparsity pattern in ``z`` columns after the map ``T``, the scatter of the
    gradient entries into CSR order); later calls with the same plan only gather values.
    """

    def __init__(self, ncols, plan=None):
        self.ncols = ncols
        self.plan = plan
        self.vals, self.fams, self.rows, self.cols, self.data = [], [], [], [], []
        self.count = 0

    def add(self, fam, val, basecols, grads):
        val = np.asarray(val, dtype=float).reshape(-1)
        k = val.size
        if k == 0:
            return
        if self.plan is None:
            basecols = np.asarray(basecols).reshape(k, -1)
            q = basecols.shape[1]
            cols = (basecols[:, :, None] + np.arange(3)[None, None, :]).reshape(-1)
            rows = np.repeat(np.arange(self.count, self.count + k), q * 3)
            self.rows.append(rows)
            self.cols.append(cols)
            self.fams.append(np.full(k, fam, dtype=object))
        self.data.append(np.asarray(grads, dtype=float).reshape(-1))
        self.vals.append(val)
        self.count += k

    def make_plan(self, T):
        """Record the layout of the rows added so far (call once, after the first build)."""
        nz = T.shape[1]
        if self.count == 0:
            return {'count': 0, 'fam': np.zeros(0, dtype=object), 'nz': nz}
        rows = np.concatenate(self.rows)
        cols = np.concatenate(self.cols)
        Tc = sp.csr_matrix(T)
        Tc.sort_indices()
        cnt = np.diff(Tc.indptr)[cols]
        src = np.repeat(np.arange(cols.size), cnt)
        first = np.repeat(Tc.indptr[cols], cnt)
        offs = np.arange(src.size) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        tidx = first + offs
        zc = Tc.indices[tidx]
        key = rows[src].astype(np.int64) * nz + zc
        uniq, inv = np.unique(key, return_inverse=True)
        urow = uniq // nz
        indptr = np.zeros(self.count + 1, dtype=np.int64)
        np.add.at(indptr, urow + 1, 1)
        return {'count': self.count, 'fam': np.concatenate(self.fams), 'nz': nz, 'src': src,
                'w': Tc.data[tidx], 'inv': inv.reshape(-1), 'indices': (uniq % nz).astype(np.int32),
                'indptr': np.cumsum(indptr).astype(np.int32), 'nnz': uniq.size}

    def build(self, T):
        """Values, Jacobian in ``z`` columns (None without ``T``) and families of the rows."""
        plan = self.plan
        if plan is None:
            if T is None:
                raise ValueError('the first build of a row layout needs the variable map T')
            plan = self.plan = self.make_plan(T)
        if plan['count'] != self.count:
            raise RuntimeError('constraint row layout changed between calls')
        if self.count == 0:
            return np.zeros(0), (sp.csr_matrix((0, plan['nz'])) if T is not None
                                 else None), plan['fam']
        val = np.concatenate(self.vals)
        J = None
        if T is not None:
            dz = np.concatenate(self.data)[plan['src']] * plan['w']
            d = np.bincount(plan['inv'], weights=dz, minlength=plan['nnz'])
            J = sp.csr_matrix((d, plan['indices'], plan['indptr']), shape=(self.count, plan['nz']))
        return val, J, plan['fam']


def _rigidity_batch(X, edges):
    """Worst-case rigidity index (eq. 2.17 as corrected in docs/errata.md) and gradient for
    stacked knots.

    Parameters
    ----------
    X : ndarray, shape (k, n, 3)

    Returns
    -------
    rho : ndarray, shape (k,)
    grad : ndarray, shape (k, n, 3)
    """
    k, n, _ = X.shape
    m = edges.shape[0]
    D = X[:, edges[:, 0]] - X[:, edges[:, 1]]                 # (k, m, 3)
    Ru = np.zeros((k, m, n, 3))
    ar = np.arange(m)
    Ru[:, ar, edges[:, 0]] = D
    Ru[:, ar, edges[:, 1]] = -D
    Ru = Ru.reshape(k, m, 3 * n)
    lam, V = np.linalg.eigh(np.einsum('kai,kaj->kij', Ru, Ru))
    lt = np.maximum(lam[:, 6], 0.0)
    v = V[:, :, 6].reshape(k, n, 3)
    dv = v[:, edges[:, 0]] - v[:, edges[:, 1]]
    w = np.sum(D * dv, axis=2)
    ge = 2.0 * w[..., None] * dv
    S = np.sum(D * D, axis=(1, 2))
    inc = np.zeros((m, n))  # signed incidence, edge e: +1 at e0, -1 at e1
    inc[ar, edges[:, 0]] = 1.0
    inc[ar, edges[:, 1]] = -1.0
    dlam = np.einsum('en,kec->knc', inc, ge)
    dS = 2.0 * np.einsum('en,kec->knc', inc, D)
    rho = lt / S
    grad = (dlam * S[:, None, None] - lt[:, None, None] * dS) / (S * S)[:, None, None]
    return rho, grad
