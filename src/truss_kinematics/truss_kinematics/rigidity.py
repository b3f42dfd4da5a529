"""Rigidity: edge lengths, scaled rigidity matrix, contact matrix, H(x), node velocities, rigidity
tests, master-slave split of over-constrained graphs, rigidity index and signed simplex volume.

Notation (dissertation sec. 2.4-2.5)
------------------------------------
x        (n, dim) vertex positions; ``x_vec = x.reshape(-1)`` (row-major, docs/conventions.md)
L        (m,) edge lengths, eq. 2.1
R        (m, n*dim) scaled rigidity matrix, ``L_dot = R x_dot`` (eq. 2.3)
R_u      (m, n*dim) unscaled rigidity matrix (rows ``p_i - p_j`` / ``p_j - p_i``)
C        (c, n*dim) contact matrix, ``C x_dot = 0`` (sec. 2.4.3)
H        [R; C] (eq. 2.4); ``x_dot = H^{-1} [L_dot; 0]`` (eq. 2.5)
H_m, H_s master and slave rows of an over-constrained H (eqs. 2.6-2.10)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    'edge_lengths', 'edge_vectors', 'rigidity_matrix', 'unscaled_rigidity_matrix', 'contact_matrix',
    'contact_coordinates', 'H_matrix', 'node_velocities', 'max_rigidity_rank', 'rigidity_rank',
    'is_infinitesimally_rigid', 'is_minimally_rigid', 'internal_flexes', 'rigidity_index',
    'rigidity_index_gradient', 'rigidity_eigen_rows', 'RIGIDITY_NORMALISATIONS',
    'rigidity_limit_sum_sq', 'MasterSlave',
    'master_slave_split', 'compatibility_matrix',
    'signed_volume', 'signed_volume_gradient', 'numerical_rank', 'tetrahedra',
    'simplex_orientations',
]


def _as_x(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim != 2:
        raise ValueError(f'x must be an (n, dim) array, got shape {x.shape}')
    return x


def edge_vectors(x: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """``p_i - p_j`` for every edge ``(i, j)``; shape (m, dim)."""
    x = _as_x(x)
    edges = np.asarray(edges, dtype=int)
    return x[edges[:, 0]] - x[edges[:, 1]]


def edge_lengths(x: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Edge lengths ``L_k = ||p_i - p_j||`` (eq. 2.1).

    Parameters
    ----------
    x : ndarray, shape (n, dim)
    edges : ndarray of int, shape (m, 2)

    Returns
    -------
    ndarray, shape (m,)
    """
    return np.linalg.norm(edge_vectors(x, edges), axis=1)


def _fill_rows(n: int, dim: int, edges: np.ndarray, rows_i: np.ndarray) -> np.ndarray:
    """Matrix with ``rows_i`` in the block of vertex i and ``-rows_i`` in the block of vertex j."""
    m = len(edges)
    out = np.zeros((m, n, dim))
    k = np.arange(m)
    out[k, edges[:, 0]] = rows_i
    out[k, edges[:, 1]] = -rows_i
    return out.reshape(m, n * dim)


def rigidity_matrix(x: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Scaled rigidity matrix R(x) with ``L_dot = R x_dot`` (eq. 2.3).

    Row k (edge ``(i, j)``) holds ``(p_i - p_j)/L_k`` in the columns of vertex i and
    ``(p_j - p_i)/L_k`` in the columns of vertex j.

    Parameters
    ----------
    x : ndarray, shape (n, dim)
    edges : ndarray of int, shape (m, 2)

    Returns
    -------
    ndarray, shape (m, n*dim)
    """
    x = _as_x(x)
    edges = np.asarray(edges, dtype=int)
    d = x[edges[:, 0]] - x[edges[:, 1]]
    L = np.linalg.norm(d, axis=1)
    return _fill_rows(x.shape[0], x.shape[1], edges, d / L[:, None])


def unscaled_rigidity_matrix(x: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Standard (unscaled) rigidity matrix R_u: rows ``p_i - p_j`` / ``p_j - p_i``; shape
    (m, n*dim)."""
    x = _as_x(x)
    edges = np.asarray(edges, dtype=int)
    return _fill_rows(x.shape[0], x.shape[1], edges, x[edges[:, 0]] - x[edges[:, 1]])


def contact_coordinates(support, dim: int, minimal: bool = True,
                        x: np.ndarray | None = None) -> list[tuple[int, int]]:
    """(vertex, coordinate) pairs fixed by the contact matrix (sec. 2.4.3).

    3D minimal: foot a in x, y, z; foot b in the vertical z and one lateral direction; foot c in z.
    2D minimal: foot a in both coordinates; foot b in the vertical (last) coordinate.
    ``minimal=False``: every coordinate of every support vertex (3D: 9 rows, 2D: 4 rows: the
    "2 fixed nodes" of docs/schema.md, e.g. the pinned robot B of fig. 3.14).

    The lateral direction of foot b is y by default. When ``x`` is given it is the horizontal axis
    along which ``b - a`` has the *smaller* component (y if ``|dx| >= |dy|``, else x): fixing b
    in that axis stops the rotation about the vertical axis through a even when ``b - a`` is
    parallel to y. (2D: the vertical row of b is replaced by x when ``b - a`` is more vertical than
    horizontal, for the same reason.)
    """
    support = [int(v) for v in support]
    if not minimal:
        return [(v, j) for v in support for j in range(dim)]
    if dim == 3:
        if len(support) < 3:
            raise ValueError(f'3D minimal contact needs 3 support vertices, got {support}')
        a, b, c = support[:3]
        lateral = 1
        if x is not None:
            d = np.asarray(x, dtype=float)[b] - np.asarray(x, dtype=float)[a]
            lateral = 1 if abs(d[0]) >= abs(d[1]) else 0
        return [(a, 0), (a, 1), (a, 2), (b, lateral), (b, 2), (c, 2)]
    if dim == 2:
        if len(support) < 2:
            raise ValueError(f'2D minimal contact needs 2 support vertices, got {support}')
        a, b = support[:2]
        coord = 1
        if x is not None:
            d = np.asarray(x, dtype=float)[b] - np.asarray(x, dtype=float)[a]
            coord = 1 if abs(d[0]) >= abs(d[1]) else 0
        return [(a, 0), (a, 1), (b, coord)]
    raise ValueError(f'dim must be 2 or 3, got {dim}')


def contact_matrix(support, n: int, dim: int, minimal: bool = True,
                   x: np.ndarray | None = None) -> np.ndarray:
    """Contact matrix C with ``C x_dot = 0`` (sec. 2.4.3); each row has a single 1.

    Parameters
    ----------
    support : sequence of int
        Support vertices (3D: feet a, b, c; 2D: the 2 fixed nodes a, b).
    n, dim : int
    minimal : bool
        True: the minimal set (3D: a xyz, b lateral+z, c z -> 6 rows; 2D: a xy, b vertical ->
        3 rows), so H = [R; C] is square for a minimally rigid framework. False: all
        coordinates of every support vertex (3D: 9 rows, 2D: 4 rows).
    x : ndarray, shape (n, dim), optional
        When given, the lateral axis of foot b is chosen robustly (see :func:`contact_coordinates`).

    Returns
    -------
    ndarray, shape (c, n*dim)
    """
    coords = contact_coordinates(support, dim, minimal, x)
    C = np.zeros((len(coords), n * dim))
    for r, (v, j) in enumerate(coords):
        C[r, v * dim + j] = 1.0
    return C


def H_matrix(x: np.ndarray, edges: np.ndarray, support, minimal: bool = True) -> np.ndarray:
    """H(x) = [R(x); C] (eq. 2.4); shape (m + c, n*dim)."""
    x = _as_x(x)
    R = rigidity_matrix(x, edges)
    C = contact_matrix(support, x.shape[0], x.shape[1], minimal=minimal, x=x)
    return np.vstack([R, C])


def numerical_rank(A: np.ndarray, rtol: float = 1e-9) -> int:
    """Rank of ``A`` from its singular values (relative tolerance ``rtol`` times the largest)."""
    if A.size == 0:
        return 0
    s = np.linalg.svd(A, compute_uv=False)
    if s.size == 0 or s[0] == 0.0:
        return 0
    return int(np.sum(s > rtol * s[0]))


def node_velocities(x: np.ndarray, edges: np.ndarray, support, L_dot: np.ndarray,
                    method: str = 'lstsq') -> np.ndarray:
    """Node velocities from edge rates with the support fixed (eq. 2.5).

    Square invertible H: ``x_dot = H^{-1} [L_dot; 0]``. Over-constrained H (more rows than
    columns): ``method='lstsq'`` gives the least-squares solution (exact for a compatible
    ``L_dot``, i.e. one with ``U_2^T [L_dot; 0] = 0``, eq. 2.8); ``method='master_slave'`` uses
    only the master rows (eq. 2.9) and ignores the slave rates.

    Parameters
    ----------
    x : ndarray, shape (n, dim)
    edges : ndarray of int, shape (m, 2)
    support : sequence of int
    L_dot : ndarray, shape (m,)
    method : {'lstsq', 'master_slave'}

    Returns
    -------
    ndarray, shape (n, dim)

    Raises
    ------
    numpy.linalg.LinAlgError
        When a square H is singular (the framework is not infinitesimally rigid with this support).
    """
    x = _as_x(x)
    n, dim = x.shape
    H = H_matrix(x, edges, support)
    m = len(edges)
    rhs = np.concatenate([np.asarray(L_dot, dtype=float).reshape(m), np.zeros(H.shape[0] - m)])
    if H.shape[0] == H.shape[1]:
        x_dot = np.linalg.solve(H, rhs)
    elif method == 'master_slave':
        ms = master_slave_split(H)
        x_dot = np.linalg.solve(H[ms.master], rhs[ms.master])
    elif method == 'lstsq':
        x_dot = np.linalg.lstsq(H, rhs, rcond=None)[0]
    else:
        raise ValueError(f"method must be 'lstsq' or 'master_slave', got {method!r}")
    return x_dot.reshape(n, dim)


def max_rigidity_rank(n: int, dim: int) -> int:
    """Rank of R for an infinitesimally rigid framework: ``dim n - dim(dim+1)/2`` for ``n >= dim``,
    else ``n(n-1)/2`` (a simplex)."""
    if n >= dim:
        return dim * n - dim * (dim + 1) // 2
    return n * (n - 1) // 2


def rigidity_rank(x: np.ndarray, edges: np.ndarray, rtol: float = 1e-9) -> int:
    """Numerical rank of R(x)."""
    return numerical_rank(rigidity_matrix(x, edges), rtol)


def is_infinitesimally_rigid(x: np.ndarray, edges: np.ndarray, dim: int | None = None,
                             rtol: float = 1e-9) -> bool:
    """True when R(x) has the maximal rank ``dim n - dim(dim+1)/2`` (sec. 2.4.1)."""
    x = _as_x(x)
    dim = x.shape[1] if dim is None else dim
    return rigidity_rank(x, edges, rtol) == max_rigidity_rank(x.shape[0], dim)


def is_minimally_rigid(x: np.ndarray, edges: np.ndarray, dim: int | None = None,
                       rtol: float = 1e-9) -> bool:
    """Infinitesimally rigid with exactly ``dim n - dim(dim+1)/2`` edges (no redundant edge)."""
    x = _as_x(x)
    dim = x.shape[1] if dim is None else dim
    return (len(edges) == max_rigidity_rank(x.shape[0], dim)
            and is_infinitesimally_rigid(x, edges, dim, rtol))


def internal_flexes(x: np.ndarray, edges: np.ndarray, rtol: float = 1e-9) -> int:
    """Internal degrees of freedom ``dim n - dim(dim+1)/2 - rank R``
    (0 when infinitesimally rigid)."""
    x = _as_x(x)
    return max_rigidity_rank(x.shape[0], x.shape[1]) - rigidity_rank(x, edges, rtol)


def _trivial_count(dim: int) -> int:
    return dim * (dim + 1) // 2


RIGIDITY_NORMALISATIONS = ('sum_sq', 'trace')
"""Denominators of the rigidity index (eq. 2.17): ``'sum_sq'`` = ``sum_k L_k^2`` as printed (the
default everywhere), ``'trace'`` = ``tr(R_u^T R_u) = 2 sum_k L_k^2`` (docs/errata.md)."""


def _normaliser(normalisation: str) -> float:
    """Factor of ``sum_k L_k^2`` in the denominator of the index."""
    if normalisation == 'sum_sq':
        return 1.0
    if normalisation == 'trace':
        return 2.0
    raise ValueError(f'normalisation must be one of {RIGIDITY_NORMALISATIONS}, got '
                     f'{normalisation!r}')


def rigidity_limit_sum_sq(limit: float, normalisation: str = 'sum_sq') -> float:
    """The limit on the default (``'sum_sq'``) index that is the same constraint as ``limit`` on
    the index with ``normalisation``: ``lambda / (c sum L^2) >= limit`` is
    ``lambda / sum L^2 >= c limit`` (``c`` = 1, or 2 for ``'trace'``: a limit twice as strict)."""
    return float(limit) * _normaliser(normalisation)


def rigidity_index(x: np.ndarray, edges: np.ndarray, normalisation: str = 'sum_sq') -> float:
    """Worst-case rigidity index (eq. 2.17, as corrected in docs/errata.md).

    ``lambda_{d(d+1)/2+1}(R_u^T R_u) / sum_k L_k^2`` with R_u the unscaled rigidity matrix and
    the eigenvalues ascending (the 7th in 3D, the 4th in 2D). The printed "tr = sum L^2" is off by
    2; the division is by sum L^2 as printed so that the 0.005 limit keeps its meaning.
    ``normalisation='trace'`` divides by ``tr(R_u^T R_u) = 2 sum_k L_k^2`` instead (half the
    value; see :data:`RIGIDITY_NORMALISATIONS`).

    Returns
    -------
    float
    """
    c = _normaliser(normalisation)
    x = _as_x(x)
    Ru = unscaled_rigidity_matrix(x, edges)
    lam = np.linalg.eigvalsh(Ru.T @ Ru)
    t = _trivial_count(x.shape[1])
    if lam.size <= t:
        return 0.0
    return float(max(lam[t], 0.0) / (c * np.sum(edge_lengths(x, edges) ** 2)))


def rigidity_index_gradient(x: np.ndarray, edges: np.ndarray,
                            normalisation: str = 'sum_sq') -> tuple[float, np.ndarray]:
    """Worst-case rigidity index (eq. 2.17) and its gradient with respect to ``x``.

    With ``v`` the unit eigenvector of the eigenvalue ``lambda`` of ``R_u^T R_u``,
    ``lambda = ||R_u v||^2`` and ``d lambda/d p_i = sum_{k=(i,j)} 2 (R_u v)_k (v_i - v_j)`` (the
    eigenvalue must be simple: generic configurations; symmetric shapes such as the regular
    octahedron or the nominal K5 have a repeated eigenvalue, where the index is not differentiable
    and the gradient returned is that of one eigenvector of the cluster). ``S = sum L^2`` has
    ``dS/dp_i = sum_{k=(i,j)} 2 (p_i - p_j)``; the index is ``lambda / S`` (``lambda / (2 S)``
    with ``normalisation='trace'``).

    Returns
    -------
    rho : float
    grad : ndarray, shape (n, dim)
    """
    c = _normaliser(normalisation)
    x = _as_x(x)
    n, dim = x.shape
    edges = np.asarray(edges, dtype=int)
    Ru = unscaled_rigidity_matrix(x, edges)
    lam, V = np.linalg.eigh(Ru.T @ Ru)
    t = _trivial_count(dim)
    d = x[edges[:, 0]] - x[edges[:, 1]]
    S = float(np.sum(d * d))
    if lam.size <= t:
        return 0.0, np.zeros_like(x)
    lt = float(lam[t])
    v = V[:, t].reshape(n, dim)
    dv = v[edges[:, 0]] - v[edges[:, 1]]
    w = np.sum(d * dv, axis=1)                      # (R_u v)_k
    g_edge = 2.0 * w[:, None] * dv                  # d lambda / d p_i for edge (i, j)
    dlam = np.zeros((n, dim))
    np.add.at(dlam, edges[:, 0], g_edge)
    np.add.at(dlam, edges[:, 1], -g_edge)
    dS = np.zeros((n, dim))
    np.add.at(dS, edges[:, 0], 2.0 * d)
    np.add.at(dS, edges[:, 1], -2.0 * d)
    rho = lt / S
    return rho / c, (dlam * S - lt * dS) / (c * S * S)


#: Gap floor of the second-order sum in :func:`rigidity_eigen_rows`, relative to ``sum L^2``.
CLUSTER_GAP = 1e-9


def rigidity_eigen_rows(x: np.ndarray, edges: np.ndarray, k: int = 1, hessian: bool = False
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The ``k`` smallest non-trivial eigenvalues of ``R_u^T R_u`` over ``S = sum L^2``, with
    gradients and (optionally) Hessians; the first is the worst-case rigidity index (eq. 2.17).

    ``M = R_u^T R_u`` is quadratic in ``x`` (``R_u`` is linear), so for a simple eigenvalue
    ``lambda_e`` with unit eigenvector ``v_e`` and ``T_u = dR_u/dx u`` (``(T_u)_{k,(s,c)} =
    I_{ks} (u_i - u_j)_c`` for edge ``k = (i, j)``, ``I`` the incidence matrix):

    - ``d lambda_e = 2 T_e^T R_u v_e``;
    - ``d2 lambda_e = 2 T_e^T T_e + 2 sum_{f != e} g_f g_f^T / (lambda_e - lambda_f)`` with
      ``g_f = T_e^T R_u v_f + T_f^T R_u v_e`` (second-order perturbation theory);
    - ``rho_e = lambda_e / S``: ``d2 rho = d2 lambda / S - (d lambda dS^T + dS d lambda^T) / S^2
      + 2 lambda dS dS^T / S^3 - lambda d2 S / S^2``, ``d2 S = 2 (I^T I) kron I_dim``.

    Where two eigenvalues nearly coincide the second-order sum is not defined (the sorted
    eigenvalues are not differentiable at a crossing): a gap below ``CLUSTER_GAP * S`` is
    floored there, which leaves a very large curvature along the direction that splits the pair
    (in an SQP, whose Hessian model is made positive definite, a stiff damping of that
    direction; leaving the pair's term out instead made the 36-module robot's greedy steps at a
    double eigenvalue fail more often).

    Parameters
    ----------
    x : ndarray, shape (n, dim)
    edges : ndarray of int, shape (m, 2)
    k : int
        How many eigenvalues, from the first non-trivial one.
    hessian : bool

    Returns
    -------
    rho : ndarray, shape (k,)
    grad : ndarray, shape (k, n, dim)
    hess : ndarray, shape (k, n*dim, n*dim), or None without ``hessian``
    """
    x = _as_x(x)
    n, dim = x.shape
    E = np.asarray(edges, dtype=int)
    m, nd = len(E), n * dim
    Ru = unscaled_rigidity_matrix(x, E)
    lam, V = np.linalg.eigh(Ru.T @ Ru)
    t = _trivial_count(dim)
    if not 1 <= k <= nd - t:
        raise ValueError(f'k must be in [1, {nd - t}] for {n} vertices in {dim}D, got {k}')
    d = x[E[:, 0]] - x[E[:, 1]]
    S = float(np.sum(d * d))
    inc = np.zeros((m, n))
    inc[np.arange(m), E[:, 0]] = 1.0
    inc[np.arange(m), E[:, 1]] = -1.0
    dS = (2.0 * inc.T @ d).reshape(-1)

    def T(u):                                      # dR_u/dx applied to u: (m, nd)
        du = inc @ u.reshape(n, dim)
        return (inc[:, :, None] * du[:, None, :]).reshape(m, nd)

    rho, grad = np.zeros(k), np.zeros((k, nd))
    hess = np.zeros((k, nd, nd)) if hessian else None
    RV = Ru @ V                                    # R_u v_f for every eigenvector (m, nd)
    floor = CLUSTER_GAP * S
    if hessian:
        DV = inc @ V.reshape(n, dim, nd).reshape(n, dim * nd)   # (v_f,i - v_f,j) per edge
        DV = DV.reshape(m, dim, nd)
        d2S = 2.0 * np.kron(inc.T @ inc, np.eye(dim))
    for e in range(k):
        ie = t + e
        le = float(lam[ie])
        Te = T(V[:, ie])
        dlam = 2.0 * Te.T @ RV[:, ie]
        rho[e] = max(le, 0.0) / S
        grad[e] = (dlam * S - le * dS) / (S * S)
        if hessian:
            # g_f for every eigenvector f at once: T_e^T R_u v_f + T_f^T R_u v_e
            G = Te.T @ RV + np.einsum('ks,k,kcf->scf', inc, RV[:, ie], DV).reshape(nd, nd)
            gap = le - lam
            gap = np.where(np.abs(gap) >= floor, gap, np.copysign(floor, gap))
            others = np.arange(nd) != ie
            Gf = G[:, others]
            H = 2.0 * Te.T @ Te + 2.0 * (Gf / gap[others]) @ Gf.T
            hess[e] = (H / S - (np.outer(dlam, dS) + np.outer(dS, dlam)) / S ** 2
                       + 2.0 * le * np.outer(dS, dS) / S ** 3 - le * d2S / S ** 2)
    return rho, grad.reshape(k, n, dim), hess


@dataclass(frozen=True)
class MasterSlave:
    """Master/slave row split of an over-constrained H (eqs. 2.6-2.10).

    Attributes
    ----------
    master : ndarray of int
        Row indices of H kept in H_m (square and invertible when the framework is rigid).
    slave : ndarray of int
        Row indices moved to H_s (linearly dependent on earlier rows).
    """

    master: np.ndarray
    slave: np.ndarray

    def slave_rates(self, H: np.ndarray, rhs_master: np.ndarray) -> np.ndarray:
        """Slave rates ``L_s = H_s H_m^{-1} [L_m; 0]`` (eq. 2.10) from the master
        right-hand side."""
        Hm = H[self.master]
        return H[self.slave] @ np.linalg.lstsq(Hm, rhs_master, rcond=None)[0]


def master_slave_split(H: np.ndarray, rtol: float = 1e-9) -> MasterSlave:
    """Greedy split of the rows of H into master and slave groups (sec. 2.4.5).

    Walks the rows in order (edges first, then contacts): a row that is linearly dependent on the
    master rows kept so far goes to the slave group. Uses an incremental Gram-Schmidt basis
    (re-orthogonalised), so the cost is O(rows * rank * cols).

    Parameters
    ----------
    H : ndarray, shape (r, c)

    Returns
    -------
    MasterSlave
    """
    H = np.asarray(H, dtype=float)
    scale = max(np.abs(H).max(initial=0.0), 1e-300)
    basis = np.zeros((0, H.shape[1]))
    master, slave = [], []
    for r, row in enumerate(H):
        res = row - basis.T @ (basis @ row)
        res = res - basis.T @ (basis @ res)
        nr = np.linalg.norm(res)
        if nr > rtol * 1e3 * max(np.linalg.norm(row), scale):
            basis = np.vstack([basis, res / nr])
            master.append(r)
        else:
            slave.append(r)
    return MasterSlave(master=np.array(master, dtype=int), slave=np.array(slave, dtype=int))


def compatibility_matrix(H: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    """U_2^T of eq. 2.8: rows spanning the left null space of H, so that a right-hand side
    ``[L_dot; 0]`` is realisable iff ``U_2^T [L_dot; 0] = 0``. Shape (r - rank H, r)."""
    U, s, _ = np.linalg.svd(np.asarray(H, dtype=float), full_matrices=True)
    rank = int(np.sum(s > rtol * (s[0] if s.size else 0.0)))
    return U[:, rank:].T


def signed_volume(p1: np.ndarray, p2: np.ndarray, p3: np.ndarray, p4: np.ndarray) -> np.ndarray:
    """Signed volume of a 3-simplex ``V = (p4 - p1)^T (p3 - p1) x (p2 - p1)`` (eq. 2.18).

    Inputs may be (3,) or stacked (k, 3); the sign is the simplex orientation (Theorem 1).
    """
    p1, p2, p3, p4 = (np.asarray(p, dtype=float) for p in (p1, p2, p3, p4))
    return np.sum((p4 - p1) * np.cross(p3 - p1, p2 - p1), axis=-1)


def signed_volume_gradient(p1, p2, p3, p4) -> tuple[np.ndarray, np.ndarray]:
    """Signed volume (eq. 2.18) and its gradient with respect to (p1, p2, p3, p4).

    Returns
    -------
    V : ndarray, shape (...)
    grad : ndarray, shape (..., 4, 3)
    """
    p1, p2, p3, p4 = (np.asarray(p, dtype=float) for p in (p1, p2, p3, p4))
    a, b, c = p2 - p1, p3 - p1, p4 - p1          # V = c . (b x a)
    V = np.sum(c * np.cross(b, a), axis=-1)
    g2 = np.cross(c, b)                           # dV/da = c x b
    g3 = np.cross(a, c)                           # dV/db = a x c
    g4 = np.cross(b, a)                           # dV/dc
    g1 = -(g2 + g3 + g4)
    return V, np.stack([g1, g2, g3, g4], axis=-2)


def tetrahedra(edges, n: int | None = None) -> np.ndarray:
    """All complete 4-vertex subgraphs (3-simplices) of the graph, sorted vertex quadruples;
    shape (k, 4). Their orientations separate rigidity equivalence classes (Theorem 1)."""
    edges = np.asarray(edges, dtype=int)
    n = int(edges.max()) + 1 if n is None else n
    adj = np.zeros((n, n), dtype=bool)
    adj[edges[:, 0], edges[:, 1]] = adj[edges[:, 1], edges[:, 0]] = True
    out = []
    for a in range(n):
        for b in np.nonzero(adj[a, a + 1:])[0] + a + 1:
            common = np.nonzero(adj[a] & adj[b])[0]
            common = common[common > b]
            for i, c in enumerate(common):
                for d in common[i + 1:]:
                    if adj[c, d]:
                        out.append((a, int(b), int(c), int(d)))
    return np.array(out, dtype=int).reshape(-1, 4)


def simplex_orientations(x: np.ndarray, edges) -> tuple[np.ndarray, np.ndarray]:
    """Signed volumes (eq. 2.18) of every 3-simplex subgraph (3D frameworks).

    Returns
    -------
    tets : ndarray of int, shape (k, 4)
        Vertex quadruples (p1, p2, p3, p4 in eq. 2.18 order).
    V : ndarray, shape (k,)
        Signed volumes; a sign change between two minimally rigid frameworks means they lie in
        different rigidity equivalence classes (Theorem 1).
    """
    x = _as_x(x)
    tets = tetrahedra(edges, x.shape[0])
    if len(tets) == 0:
        return tets, np.zeros(0)
    return tets, signed_volume(x[tets[:, 0]], x[tets[:, 1]], x[tets[:, 2]], x[tets[:, 3]])
