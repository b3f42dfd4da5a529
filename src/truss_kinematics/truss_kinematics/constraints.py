"""Feasibility constraints ``g(x) <= 0`` with analytic, vectorised Jacobians (sec. 2.5).

Notation
--------
x          (n, dim) vertex positions; Jacobians are w.r.t. ``x.reshape(-1)``
L_k        edge length; eq. 2.11 in squared form: ``L_min^2 - L_k^2 <= 0``, ``L_k^2 - L_max^2 <= 0``
d_ij^kl    distance between the segments of two edges that share no vertex (eq. 2.12);
           ``d_min - d <= 0``; there are ``(N_L^2 - N_L)/2 - sum_i (g_i^2 - g_i)/2``
           pairs (eq. 2.13)
cos theta  cosine of the angle at vertex i between edges (i, j), (i, k) (eq. 2.14);
           ``cos theta - cos theta_min <= 0`` (the angle must stay *above* theta_min: the printed
           inequality is reversed, docs/errata.md); ``-N_L + sum_i g_i^2 / 2`` triples (eq. 2.15)
rho        worst-case rigidity index (eq. 2.17); ``rho_min - rho <= 0``
z_i        ground (3D and vertical-plane 2D robots; z is the last coordinate): ``-z_i <= 0``
           (sec. 2.6.2, ``G x >= 0``)
move       ``||p_i - p_i^prev||^2 - d_move^2 <= 0`` (eq. 2.19), only when ``x_prev`` is given

The segment distance is the minimum of ``||r + s d_1 - t d_2||`` over ``s, t in [0, 1]``
(:func:`segment_distances`), taken over five candidate point pairs: the closest points of the two
lines with ``s`` clamped and ``t`` projected, and each end point against the other segment. The
line parameter comes from ``s = (d_1 x d_2) . (d_2 x r) / |d_1 x d_2|^2`` with the normal
``d_1 x d_2`` formed from exact products (error-free transformations), so nearly parallel segments
need no angle threshold: the distance is accurate to a few units in the last place of the
coordinates at every angle (a threshold on ``a e - b^2``, the usual closed form, over-reports it
by up to ``L theta`` below about 1e-6 rad). Its gradient follows from the envelope (Danskin)
theorem at the closest points ``s, t``:
``dd/dp_i = (1-s) n, dd/dp_j = s n, dd/dp_k = -(1-t) n, dd/dp_l = -t n`` with ``n`` the unit
vector between the closest points. Crossing segments (d = 0; an open set of configurations in
2D) get a zero gradient: callers must keep segments apart rather than separate crossed ones.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .model import Robot
from .rigidity import rigidity_index_gradient

__all__ = [
    'KINDS', 'ConstraintSet', 'collision_pairs', 'angle_triples', 'collision_count', 'angle_count',
    'segment_distances', 'segment_distance_gradient', 'constraints', 'violations', 'is_feasible',
]

KINDS = ('length_min', 'length_max', 'collision', 'angle', 'rigidity', 'ground', 'move')


class _LazyWhere:
    """List-like view of the ``where`` tuples, built from index arrays only when accessed."""

    def __init__(self, blocks):
        self._blocks = blocks        # list of (k, q) int arrays, one per family
        self._list = None

    def _materialise(self):
        if self._list is None:
            self._list = [tuple(int(v) for v in row) for blk in self._blocks for row in blk]
        return self._list

    def __getitem__(self, i):
        return self._materialise()[i]

    def __len__(self):
        return sum(len(b) for b in self._blocks)

    def __iter__(self):
        return iter(self._materialise())

    def __eq__(self, other):
        return list(self) == list(other)


@dataclass
class ConstraintSet:
    """Stacked constraints ``g(x) <= 0``.

    Attributes
    ----------
    g : ndarray, shape (k,)
        Constraint values (feasible when ``<= 0``).
    J : ndarray, shape (k, n*dim), or scipy.sparse.csr_matrix, or None
        ``dg/dx`` (None when not requested).
    kind : ndarray of str, shape (k,)
        One of :data:`KINDS` per row.
    where : list of tuple
        Edge indices (length: ``(k,)``; collision: ``(k1, k2)``), vertex triple ``(i, j, k)``
        (angle, i the shared vertex), ``(i,)`` vertex (ground, move), ``()`` (rigidity).
    value, limit : ndarray, shape (k,)
        Physical value and its limit: length [m], distance [m], angle [deg], index, z [m],
        displacement [m].
    """

    g: np.ndarray
    J: object
    kind: np.ndarray
    where: list
    value: np.ndarray
    limit: np.ndarray

    def __len__(self) -> int:
        return int(self.g.shape[0])

    def select(self, kind: str) -> np.ndarray:
        """Boolean mask of the rows of one kind."""
        return self.kind == kind

    def max_violation(self) -> float:
        """``max(0, max g)``."""
        return float(max(0.0, self.g.max(initial=0.0)))


# ----------------------------------------------------------------------------------------------
# topology (cached per edge list)

@functools.lru_cache(maxsize=64)
def _topology(edges_bytes: bytes, m: int, n: int):
    edges = np.frombuffer(edges_bytes, dtype=np.int64).reshape(m, 2)
    # collision pairs: edge pairs without a shared vertex
    a, b = np.triu_indices(m, k=1)
    ea, eb = edges[a], edges[b]
    share = (ea[:, :1] == eb).any(axis=1) | (ea[:, 1:] == eb).any(axis=1)
    pairs = np.stack([a[~share], b[~share]], axis=1)
    # angle triples: (i, j, k) for each vertex i and each pair of its incident edges
    triples = []
    for i in range(n):
        nb = np.concatenate([edges[edges[:, 0] == i, 1], edges[edges[:, 1] == i, 0]])
        if nb.size >= 2:
            u, v = np.triu_indices(nb.size, k=1)
            triples.append(np.stack([np.full(u.size, i), nb[u], nb[v]], axis=1))
    tri = np.concatenate(triples) if triples else np.zeros((0, 3), dtype=np.int64)
    pairs.setflags(write=False)
    tri.setflags(write=False)
    return pairs, tri


def _edges64(edges) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(edges, dtype=np.int64).reshape(-1, 2))


def collision_pairs(edges, n: int | None = None) -> np.ndarray:
    """Pairs of edge indices that share no vertex, shape (P, 2); ``P`` is eq. 2.13."""
    e = _edges64(edges)
    n = int(e.max()) + 1 if n is None else n
    return _topology(e.tobytes(), e.shape[0], n)[0]


def angle_triples(edges, n: int | None = None) -> np.ndarray:
    """Vertex triples ``(i, j, k)``: edges (i, j) and (i, k) meet at i; shape (T, 3), T is
    eq. 2.15."""
    e = _edges64(edges)
    n = int(e.max()) + 1 if n is None else n
    return _topology(e.tobytes(), e.shape[0], n)[1]


def collision_count(edges, n: int) -> int:
    """Eq. 2.13: ``(N_L^2 - N_L)/2 - sum_i (g_i^2 - g_i)/2``."""
    g = np.bincount(_edges64(edges).reshape(-1), minlength=n)
    m = len(edges)
    return int((m * m - m) // 2 - np.sum(g * g - g) // 2)


def angle_count(edges, n: int) -> int:
    """Eq. 2.15: ``-N_L + sum_i g_i^2 / 2``."""
    g = np.bincount(_edges64(edges).reshape(-1), minlength=n)
    return int(-len(edges) + np.sum(g * g) // 2)


# ----------------------------------------------------------------------------------------------
# geometry kernels

_SPLIT = 134217729.0          # 2^27 + 1, Dekker's splitting constant for float64


def _two_product(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``a * b = p + e`` exactly (Dekker's TwoProduct, no fused multiply-add), elementwise."""
    p = a * b
    c = _SPLIT * a
    ah = c - (c - a)
    al = a - ah
    c = _SPLIT * b
    bh = c - (c - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


def _cross_accurate(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``u x v`` to full relative precision even for nearly parallel ``u, v``.

    Each component ``u_i v_j - u_j v_i`` is formed from the exact products (:func:`_two_product`),
    so the cancellation of nearly equal products leaves no rounding error behind (a plain cross
    product of vectors at angle ``theta`` has a relative error of about ``1e-16 / theta``).

    Parameters
    ----------
    u, v : ndarray, shape (k, 3) or (k, 2)

    Returns
    -------
    ndarray, shape (k, 3), or (k, 1) in 2D (the scalar cross product)
    """
    i, j = ([0], [1]) if u.shape[1] == 2 else ([1, 2, 0], [2, 0, 1])
    p1, e1 = _two_product(u[:, i], v[:, j])               # u_i v_j for every component at once
    p2, e2 = _two_product(u[:, j], v[:, i])
    return (p1 - p2) + (e1 - e2)


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Plain ``u x v``: (k, 3) -> (k, 3), (k, 2) -> (k, 1)."""
    i, j = ([0], [1]) if u.shape[1] == 2 else ([1, 2, 0], [2, 0, 1])
    return u[:, i] * v[:, j] - u[:, j] * v[:, i]


def _unit_clip(v: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``clip(v, 0, 1)`` into ``out`` (cheaper than ``np.clip`` on small arrays)."""
    return np.minimum(np.maximum(v, 0.0, out=out), 1.0, out=out)


def segment_distances(P1, Q1, P2, Q2):
    """Minimum distance between segments ``P1 Q1`` and ``P2 Q2`` (eq. 2.12), vectorised.

    ``min ||r + s d1 - t d2||`` over ``s, t in [0, 1]`` (``d1 = Q1 - P1``, ``d2 = Q2 - P2``,
    ``r = P1 - P2``), a convex quadratic on the unit square, is attained at the closest points of
    the two lines or on an edge of the square. The smallest of five candidate pairs is returned:

    0. ``s`` of the closest points of the lines, clamped to [0, 1], with ``t`` the projection of
       that point onto the second segment (clamped);
    1-4. ``P1``, ``Q1`` projected onto the second segment, ``P2``, ``Q2`` onto the first.

    Every candidate is a pair of points on the segments, so the result never under-reports the
    distance; the one nearest the true minimum is within a few rounding errors of it. The line
    parameter ``s = (d1 x d2) . (d2 x r) / |d1 x d2|^2`` uses the accurately rounded normal
    (:func:`_cross_accurate`): for ``d1, d2, r`` as rounded its error is ``~1e-16 |r| / (|d1|
    theta)`` at angle ``theta``, which moves the distance by ``~1e-16 |r|`` at any angle,
    parallel included (``d1 x d2 = 0``: ``s = 0``, every ``s`` is a line minimiser). The
    distance is 1-Lipschitz in every end point; the closest points are not: for nearly parallel
    segments at offset ``h`` an end point moved by ``delta`` moves them by up to
    ``~h delta / (L theta^2)``, so below about ``theta = 1e-7`` rad the returned ``s, t`` (and
    the gradient built on them) are those of a problem within rounding of the given one.

    Parameters
    ----------
    P1, Q1, P2, Q2 : ndarray, shape (k, dim)

    Returns
    -------
    d : ndarray, shape (k,)
    s, t : ndarray, shape (k,)
        Closest points ``P1 + s (Q1 - P1)`` and ``P2 + t (Q2 - P2)``.
    diff : ndarray, shape (k, dim)
        Vector from the second closest point to the first.
    """
    P1, Q1, P2, Q2 = (np.asarray(v, dtype=float) for v in (P1, Q1, P2, Q2))
    d1 = Q1 - P1
    d2 = Q2 - P2
    r = P1 - P2
    a = np.einsum('ij,ij->i', d1, d1)
    e = np.einsum('ij,ij->i', d2, d2)
    b = np.einsum('ij,ij->i', d1, d2)
    c = np.einsum('ij,ij->i', d1, r)
    f = np.einsum('ij,ij->i', d2, r)
    n = _cross_accurate(d1, d2)
    nn = np.einsum('ij,ij->i', n, n)
    sn = np.einsum('ij,ij->i', n, _cross(d2, r))
    k = a.shape[0]
    inv_a = np.divide(1.0, a, out=np.zeros(k), where=a > 0.0)    # zero-length segment: s = 0
    inv_e = np.divide(1.0, e, out=np.zeros(k), where=e > 0.0)
    with np.errstate(over='ignore'):
        s_line = np.divide(sn, nn, out=np.zeros(k), where=nn > 0.0)   # parallel: any s; 0
    S = np.empty((5, k))
    T = np.empty((5, k))
    _unit_clip(s_line, S[0])                                   # lines' closest points, clamped
    _unit_clip((f + b * S[0]) * inv_e, T[0])                   # ... and t projected
    S[1], S[2] = 0.0, 1.0                                      # P1, Q1 onto the second segment
    _unit_clip(f * inv_e, T[1])
    _unit_clip((f + b) * inv_e, T[2])
    _unit_clip(-c * inv_a, S[3])                               # P2, Q2 onto the first segment
    _unit_clip((b - c) * inv_a, S[4])
    T[3], T[4] = 0.0, 1.0
    D = (P1 + S[:, :, None] * d1) - (P2 + T[:, :, None] * d2)      # (5, k, dim)
    D2 = np.einsum('cij,cij->ci', D, D)
    best = np.argmin(D2, axis=0)
    idx = np.arange(k)
    return np.sqrt(D2[best, idx]), S[best, idx], T[best, idx], D[best, idx]


def segment_distance_gradient(P1, Q1, P2, Q2, eps: float = 1e-12):
    """Segment distance (eq. 2.12) and its gradient with respect to the four end points, vectorised.

    The one implementation shared by the constraint set here and the greedy planner's rows
    (``truss_planner.greedy.FeasibilityRows``). Envelope theorem at the closest points of
    :func:`segment_distances`: ``dd/dP1 = (1-s) n``, ``dd/dQ1 = s n``, ``dd/dP2 = -(1-t) n``,
    ``dd/dQ2 = -t n`` with ``n`` the unit vector from the second closest point to the first;
    touching or crossing segments (``d <= eps``) get a zero gradient (see the module notes).

    Parameters
    ----------
    P1, Q1, P2, Q2 : ndarray, shape (k, dim)

    Returns
    -------
    d : ndarray, shape (k,)
    grad : ndarray, shape (k, 4, dim)
        ``grad[:, 0]`` = dd/dP1, then dd/dQ1, dd/dP2, dd/dQ2.
    """
    d, s, t, diff = segment_distances(P1, Q1, P2, Q2)
    ok = d > eps
    nrm = np.where(ok[:, None], diff / np.where(ok, d, 1.0)[:, None], 0.0)
    w = np.stack([1.0 - s, s, t - 1.0, -t], axis=1)               # dd/dp = w * n
    return d, w[:, :, None] * nrm[:, None, :]


@functools.lru_cache(maxsize=128)
def _plan(edges_bytes: bytes, m: int, n: int, dim: int, families: tuple):
    """Topology-only structure of the stacked constraints (cached): per family its kind, the
    vertices each row touches and the ``where`` labels; the Jacobian's row/column indices."""
    edges = np.frombuffer(edges_bytes, dtype=np.int64).reshape(m, 2)
    pairs, triples = _topology(edges_bytes, m, n)
    ar = np.arange(n)[:, None]
    spec = {
        'length_min': (edges, np.arange(m)[:, None]),
        'length_max': (edges, np.arange(m)[:, None]),
        'collision': (np.concatenate([edges[pairs[:, 0]], edges[pairs[:, 1]]],
                                     axis=1).reshape(-1, 4), pairs),
        'angle': (triples, triples),
        'rigidity': (np.arange(n)[None, :], np.zeros((1, 0), dtype=np.int64)),
        'ground': (ar, ar),
        'move': (ar, ar),
    }
    kinds, counts, wheres, rows, cols = [], [], [], [], []
    start = 0
    for fam in families:
        verts, where = spec[fam]
        k = verts.shape[0]
        kinds.append(fam)
        counts.append(k)
        wheres.append(where)
        rows.append(np.repeat(np.arange(start, start + k), verts.shape[1] * dim))
        cols.append((verts[:, :, None] * dim + np.arange(dim)).reshape(-1))
        start += k
    kind = np.repeat(np.array(kinds, dtype=object), counts) if kinds else np.zeros(0, dtype=object)
    rows = np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64)
    cols = np.concatenate(cols) if cols else np.zeros(0, dtype=np.int64)
    for arr in (kind, rows, cols):
        arr.setflags(write=False)
    return pairs, triples, kind, tuple(wheres), rows, cols, start


# ----------------------------------------------------------------------------------------------
# the individual families: each returns (g (k,), gradient blocks (k, q, dim), value (k,), limit)

def _lengths(x, edges, lmin, lmax):
    d = x[edges[:, 0]] - x[edges[:, 1]]
    L2 = np.einsum('ij,ij->i', d, d)
    L = np.sqrt(L2)
    grad = np.stack([2.0 * d, -2.0 * d], axis=1)                  # d(L^2)/d(p_i, p_j)
    return ((lmin * lmin - L2, -grad, L, lmin),                   # eq. 2.11 lower
            (L2 - lmax * lmax, grad, L, lmax))                    # eq. 2.11 upper


def _collisions(x, edges, pairs, dmin):
    dim = x.shape[1]
    if len(pairs) == 0:
        return np.zeros(0), np.zeros((0, 4, dim)), np.zeros(0), dmin
    e1 = edges[pairs[:, 0]]
    e2 = edges[pairs[:, 1]]
    # touching/crossing segments (d = 0): in 2D crossing is an open set where d stays 0, so the
    # gradient there is 0 (a plateau of g = d_min); the unit vector is undefined and set to 0.
    # eq. 2.12
    d, grad = segment_distance_gradient(x[e1[:, 0]], x[e1[:, 1]], x[e2[:, 0]], x[e2[:, 1]])
    return dmin - d, -grad, d, dmin                              # g = dmin - d


def _angles(x, triples, theta_min_deg):
    dim = x.shape[1]
    if len(triples) == 0:
        return np.zeros(0), np.zeros((0, 3, dim)), np.zeros(0), theta_min_deg
    i, j, k = triples[:, 0], triples[:, 1], triples[:, 2]
    u = x[j] - x[i]
    w = x[k] - x[i]
    nu = np.sqrt(np.einsum('ij,ij->i', u, u))
    nw = np.sqrt(np.einsum('ij,ij->i', w, w))
    inv = 1.0 / (nu * nw)
    c = np.einsum('ij,ij->i', u, w) * inv                        # eq. 2.14
    dcu = w * inv[:, None] - (c / (nu * nu))[:, None] * u
    dcw = u * inv[:, None] - (c / (nw * nw))[:, None] * w
    grads = np.stack([-(dcu + dcw), dcu, dcw], axis=1)
    cmin = np.cos(np.radians(theta_min_deg))
    ang = np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))
    return c - cmin, grads, ang, theta_min_deg


def _rigidity(x, edges, rho_min):
    rho, grad = rigidity_index_gradient(x, edges)                 # eq. 2.17
    return np.array([rho_min - rho]), -grad[None], np.array([rho]), rho_min


def _ground(x):
    n, dim = x.shape
    z = x[:, dim - 1]
    grads = np.zeros((n, 1, dim))
    grads[:, 0, dim - 1] = -1.0
    return -z, grads, z, 0.0


def _move(x, x_prev, dmove):
    dx = x - x_prev
    d2 = np.einsum('ij,ij->i', dx, dx)                           # eq. 2.19 (squared)
    return d2 - dmove * dmove, 2.0 * dx[:, None, :], np.sqrt(d2), dmove


def constraints(robot: Robot, x: np.ndarray, x_prev: np.ndarray | None = None, *,
                rigidity: bool | None = None, ground: bool | None = None, jacobian: bool = True,
                sparse: bool = False, include: tuple[str, ...] | None = None) -> ConstraintSet:
    """All feasibility constraints ``g(x) <= 0`` of ``robot`` at ``x`` and their Jacobian.

    Parameters
    ----------
    robot : Robot
        Supplies the edges and :class:`~truss_kinematics.model.Limits` (any object with
        ``edges`` and ``limits`` works).
    x : ndarray, shape (n, dim)
    x_prev : ndarray, shape (n, dim), optional
        Previous configuration for the per-step move bound (eq. 2.19); omitted when None.
    rigidity : bool, optional
        Include the rigidity-index constraint (eq. 2.17). Default: when
        ``limits.rigidity_index_min > 0``. (Theorem 2: the planner may drop it for K5.)
    ground : bool, optional
        Include ``z >= 0`` (the last coordinate) for every vertex. Default: ``robot.has_ground``
        (3D robots and 2D ``plane: vertical`` ones; a ``plane: floor`` robot has no ground; an
        object without ``has_ground``: 3D only).
    jacobian : bool
        Compute ``dg/dx``.
    sparse : bool
        Return J as ``scipy.sparse.csr_matrix`` instead of a dense array.
    include : tuple of str, optional
        Restrict to these kinds (see :data:`KINDS`).

    Returns
    -------
    ConstraintSet
        Rows in the order length_min, length_max, collision, angle, rigidity, ground, move.
        The row structure depends only on the topology and the options; it is cached.
    """
    x = np.asarray(x, dtype=float)
    n, dim = x.shape
    lim = robot.limits
    edges = _edges64(robot.edges)
    want = set(KINDS if include is None else include)
    if rigidity is None:
        rigidity = lim.rigidity_index_min > 0.0
    if ground is None:
        ground = bool(getattr(robot, 'has_ground', dim == 3))
    on = {'length_min': True, 'length_max': True, 'collision': True, 'angle': True,
          'rigidity': bool(rigidity), 'ground': bool(ground), 'move': x_prev is not None}
    families = tuple(f for f in KINDS if on[f] and f in want)
    pairs, triples, kind, wheres, rows, cols, count = _plan(edges.tobytes(), edges.shape[0], n, dim,
                                                            families)
    parts = []
    if 'length_min' in families or 'length_max' in families:
        lo, hi = _lengths(x, edges, lim.length_min, lim.length_max)
        if 'length_min' in families:
            parts.append(lo)
        if 'length_max' in families:
            parts.append(hi)
    if 'collision' in families:
        parts.append(_collisions(x, edges, pairs, lim.collision_distance))
    if 'angle' in families:
        parts.append(_angles(x, triples, lim.angle_min_deg))
    if 'rigidity' in families:
        parts.append(_rigidity(x, edges, lim.rigidity_index_min))
    if 'ground' in families:
        parts.append(_ground(x))
    if 'move' in families:
        parts.append(_move(x, np.asarray(x_prev, dtype=float), lim.move_max))
    g = np.concatenate([p[0] for p in parts]) if parts else np.zeros(0)
    value = np.concatenate([p[2] for p in parts]) if parts else np.zeros(0)
    limit = np.concatenate([np.full(len(p[0]), float(p[3]))
                            for p in parts]) if parts else np.zeros(0)
    J = None
    if jacobian:
        vals = np.concatenate([p[1].reshape(-1) for p in parts]) if parts else np.zeros(0)
        if sparse:
            import scipy.sparse as sp
            J = sp.csr_matrix((vals, (rows, cols)), shape=(count, n * dim))
        else:
            J = np.zeros((count, n * dim))
            J[rows, cols] = vals          # (row, col) pairs are unique: a row touches a vertex once
    return ConstraintSet(g=g, J=J, kind=kind, where=_LazyWhere(list(wheres)), value=value,
                         limit=limit)


def violations(robot: Robot, x: np.ndarray, x_prev: np.ndarray | None = None, tol: float = 1e-9,
               **kwargs) -> list[dict]:
    """Violated constraints as ``{constraint, where, value, limit}`` dicts (physical units).

    ``where`` is a list of edge indices (length, collision), vertex indices (angle: shared vertex
    first; ground, move) or empty (rigidity).
    """
    cs = constraints(robot, x, x_prev, jacobian=False, **kwargs)
    out = []
    for r in np.nonzero(cs.g > tol)[0]:
        out.append({'constraint': str(cs.kind[r]), 'where': [int(v) for v in cs.where[r]],
                    'value': float(cs.value[r]), 'limit': float(cs.limit[r])})
    return out


def is_feasible(robot: Robot, x: np.ndarray, x_prev: np.ndarray | None = None, tol: float = 1e-9,
                **kwargs) -> bool:
    """True when every constraint holds (within ``tol``)."""
    cs = constraints(robot, x, x_prev, jacobian=False, **kwargs)
    return bool(np.all(cs.g <= tol))
