"""Isoperimetric kinematics in the presence of offsets (sec. 3.4.1, eqs. 3.16-3.20, fig. 3.7).

On the hardware the tubes do not meet at the joints: each roller module pinches its tube between
two roller pairs whose centres (points B and D) sit beside the joint (point A) that the module
shares with the other module(s) at that vertex. The state is therefore the position of every
joint A (the vertices of the idealised model) plus B and D of every module, and six constraints
per module (3D; four in 2D) make the structure rigid again:

- ``R_node``: the triangle A-B-D of a module is rigid (three length rows, the form of eq. 2.3);
- ``R_bisect`` (eq. 3.16): the angle CBD equals the angle EDB (geared guide arms), where C is the
  far end of the tube segment that leaves the module at B and E the far end of the one at D;
- ``R_planar`` (eqs. 3.17, 3.18, 3D only): A stays in the plane of B, C, D and in the plane of
  C, B, E (the guide rings); together the module's points and both of its tube segments
  are coplanar.

With ``R_tube`` (the scaled length rows of the tube segments) and the contact matrix C on the feet
(joints A of the support vertices) the matrix of eq. 3.19 is square, and eq. 3.20 gives
``x_dot = H_full^{-1} [B^T r theta_dot; 0] = J_theta_full theta_dot``, the same tube matrix B as
the idealised model (a module feeding its tube forward lengthens the segment behind it).

Printed-equation note: eq. 3.16's right-hand side is printed as
``(x_e - x_c)^T (x_b - x_c) / (||x_e - x_c|| ||x_b - x_c||)`` (the angle at C), while the text says
"the angle CBD is equal to the angle EDB"; the angle at D, ``(x_e - x_d)^T (x_b - x_d) / (...)``,
is implemented. Eqs. 3.17 and 3.18 are implemented as printed.

In docs/conventions.md terms: module ``i`` at stop k of its tube; ``C_i = D_p`` and ``E_i = B_q``
with p, q the modules at stops k-1 and k+1 of the same tube, so tube edge k is the segment
``D_(stop k) -> B_(stop k+1)``. Edges outside every tube stay joint-to-joint bars A-A.

Notation
--------
n, M         number of joints (vertices) and of modules
X            (n + 2M, dim) offset state: rows ``0..n-1`` joints A, row ``n + 2i`` B_i,
             row ``n + 2i + 1`` D_i (``X.reshape(-1)`` row-major, like x)
delta        |A B| = |A D| of every module [m]
gap          |B D| of every module [m] (``< 2 delta``)
R_tube       (m, (n+2M) dim) scaled length rows of the tube segments (and of A-A bars)
R_node       (3M, ...) length rows of A-B, A-D, B-D per module
R_bisect     (M, ...) gradient of eq. 3.16, ``cos(CBD) - cos(EDB)``
R_planar     (2M, ...) gradients of eqs. 3.17 and 3.18 (3D)
C            contact rows on the support joints (sec. 2.4.3)
H_full       [R_tube; R_node; R_bisect; R_planar; C] (eq. 3.19), square
B_a          rows of the tube matrix B (eq. 3.14) of the active modules
J_theta_full ((n+2M) dim, n_active) = H_full^{-1} [B_a^T; 0] r_roller (eq. 3.20)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .isoperimetric import B_active
from .model import Robot
from .rigidity import contact_matrix

__all__ = ['OffsetModel', 'offset_model', 'offset_configuration', 'constraint_values',
           'R_tube', 'R_node', 'R_bisect', 'R_planar', 'H_full', 'J_theta_full',
           'segment_lengths', 'joint_velocities', 'motor_torques_full', 'offset_flexes']


@dataclass(frozen=True, eq=False)
class OffsetModel:
    """Index structure of the offset model of one isoperimetric robot.

    Attributes
    ----------
    robot : Robot
    delta, gap : float
        Module triangle: ``|AB| = |AD| = delta``, ``|BD| = gap`` [m].
    n_points : int
        ``n + 2 M``.
    seg : ndarray of int, shape (m, 2)
        Point indices of robot edge k: ``(D of stop k, B of stop k+1)`` for tube edges, the two
        joints for bars.
    node : ndarray of int, shape (3M, 2)
        Point pairs of the module triangles (A-B, A-D, B-D per module).
    node_length : ndarray, shape (3M,)
        Their lengths (delta, delta, gap).
    bisect : ndarray of int, shape (M, 4)
        ``(B, D, C, E)`` per module (eq. 3.16).
    planar : ndarray of int, shape (2M, 4)
        ``(O, P, Q, R)`` of ``g = (P-O).((Q-O) x (R-O)) / (|R-O| |(Q-O) x (R-O)|)``: eq. 3.17
        ``(B, A, C, D)`` and eq. 3.18 ``(C, A, B, E)`` per module (empty in 2D).
    """

    robot: Robot
    delta: float
    gap: float
    n_points: int
    seg: np.ndarray
    node: np.ndarray
    node_length: np.ndarray
    bisect: np.ndarray
    planar: np.ndarray

    @property
    def dim(self) -> int:
        return self.robot.dim

    def B_index(self, module_id: int) -> int:
        """Row of B_i in X."""
        return self.robot.n + 2 * int(module_id)

    def D_index(self, module_id: int) -> int:
        """Row of D_i in X."""
        return self.robot.n + 2 * int(module_id) + 1


def offset_model(robot: Robot, delta: float = 0.05, gap: float | None = None) -> OffsetModel:
    """Build the index structure of the offset model.

    Parameters
    ----------
    robot : Robot
        An isoperimetric robot (at least one tube).
    delta : float
        ``|AB| = |AD|`` [m], > 0.
    gap : float, optional
        ``|BD|`` [m], ``0 < gap < 2 delta`` (default ``delta``: an equilateral module triangle).

    Returns
    -------
    OffsetModel

    Raises
    ------
    ValueError
        For a robot without tubes or an impossible module triangle.
    """
    if not robot.is_isoperimetric:
        raise ValueError(f'{robot.source}: the offset model needs an isoperimetric robot (tubes), '
                         f'{robot.name} has none')
    delta = float(delta)
    if not (np.isfinite(delta) and delta > 0.0):
        raise ValueError(f'delta must be a finite length > 0 m, got {delta}')
    gap = delta if gap is None else float(gap)
    if not (np.isfinite(gap) and 0.0 < gap < 2.0 * delta):
        raise ValueError(f'gap must satisfy 0 < gap < 2 delta = {2.0 * delta} m, got {gap}')
    n, M = robot.n, robot.n_modules
    B = lambda i: n + 2 * i          # noqa: E731
    D = lambda i: n + 2 * i + 1      # noqa: E731
    seg = np.array(robot.edges, dtype=int).copy()          # bars: joint to joint
    bisect, planar, node, node_len = [], [], [], []
    first = 0
    for tube in robot.tubes:
        N = len(tube.stops)
        for k, e in enumerate(tube.edge_ids):
            seg[e] = (D(first + k), B(first + (k + 1) % N))
        for k in range(N):
            i, p, q = first + k, first + (k - 1) % N, first + (k + 1) % N
            A = robot.modules[i].vertex
            node += [(A, B(i)), (A, D(i)), (B(i), D(i))]
            node_len += [delta, delta, gap]
            bisect.append((B(i), D(i), D(p), B(q)))                      # (B, D, C, E)
            if robot.dim == 3:
                planar.append((B(i), A, D(p), D(i)))  # eq. 3.17: O=B, P=A, Q=C, R=D
                planar.append((D(p), A, B(i), B(q)))  # eq. 3.18: O=C, P=A, Q=B, R=E
        first += N
    return OffsetModel(robot=robot, delta=delta, gap=gap, n_points=n + 2 * M, seg=seg,
                       node=np.array(node, dtype=int).reshape(-1, 2),
                       node_length=np.array(node_len, dtype=float),
                       bisect=np.array(bisect, dtype=int).reshape(-1, 4),
                       planar=np.array(planar, dtype=int).reshape(-1, 4))


# ----------------------------------------------------------------------------------------------
# constraint functions and their gradients

def _check_X(model: OffsetModel, X: np.ndarray) -> np.ndarray:
    X = np.asarray(X, dtype=float)
    if X.shape != (model.n_points, model.dim):
        raise ValueError(f'X must have shape ({model.n_points}, {model.dim}) (joints, then B and D '
                         f'of every module), got {X.shape}')
    if not np.all(np.isfinite(X)):
        raise ValueError('X contains NaN or inf')
    return X


def _length_rows(X: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """Scaled length rows (eq. 2.3 form) of point pairs; shape (len(pairs), N*dim)."""
    N, dim = X.shape
    d = X[pairs[:, 0]] - X[pairs[:, 1]]
    u = d / np.linalg.norm(d, axis=1)[:, None]
    out = np.zeros((len(pairs), N, dim))
    r = np.arange(len(pairs))
    out[r, pairs[:, 0]] += u
    out[r, pairs[:, 1]] -= u
    return out.reshape(len(pairs), N * dim)


def _cos_angle(O, P, Q):
    """cos of the angle at O between P-O and Q-O and its gradients w.r.t. O, P, Q (row-wise)."""
    u, w = P - O, Q - O
    nu, nw = np.linalg.norm(u, axis=1), np.linalg.norm(w, axis=1)
    c = np.einsum('ij,ij->i', u, w) / (nu * nw)
    dP = w / (nu * nw)[:, None] - c[:, None] * u / (nu ** 2)[:, None]
    dQ = u / (nu * nw)[:, None] - c[:, None] * w / (nw ** 2)[:, None]
    return c, -(dP + dQ), dP, dQ


def _planar(O, P, Q, R):
    """``g = u.(v x w) / (|w| |v x w|)`` with u = P-O, v = Q-O, w = R-O (eqs. 3.17, 3.18) and its
    gradients w.r.t. O, P, Q, R (row-wise)."""
    u, v, w = P - O, Q - O, R - O
    n = np.cross(v, w)
    Nn, nw = np.linalg.norm(n, axis=1), np.linalg.norm(w, axis=1)
    s = np.einsum('ij,ij->i', u, n)
    den = nw * Nn
    g = s / den
    gu = n / den[:, None]
    gv = np.cross(w, u) / den[:, None] - g[:, None] * np.cross(w, n) / (Nn ** 2)[:, None]
    gw = (np.cross(u, v) / den[:, None]
          - g[:, None] * (w / (nw ** 2)[:, None] + np.cross(n, v) / (Nn ** 2)[:, None]))
    return g, -(gu + gv + gw), gu, gv, gw


def _scatter(N: int, dim: int, idx: np.ndarray, grads) -> np.ndarray:
    """Rows with ``grads[a][r]`` in the columns of point ``idx[r, a]``; shape (rows, N*dim)."""
    rows = idx.shape[0]
    out = np.zeros((rows, N, dim))
    r = np.arange(rows)
    for a, G in enumerate(grads):
        np.add.at(out, (r, idx[:, a]), G)
    return out.reshape(rows, N * dim)


def constraint_values(model: OffsetModel, X: np.ndarray) -> dict[str, np.ndarray]:
    """Values of the offset constraints at X (all zero on the constraint manifold).

    Returns
    -------
    dict
        ``'node'`` (3M,) length errors of the module triangles, ``'bisect'`` (M,)
        ``cos(CBD) - cos(EDB)`` (eq. 3.16), ``'planar'`` (2M,) eqs. 3.17/3.18 (empty in 2D),
        ``'segments'`` (m,) segment lengths (not a constraint: they are what the rollers set).
    """
    X = _check_X(model, X)
    nd = X[model.node[:, 0]] - X[model.node[:, 1]]
    b = model.bisect
    c1 = _cos_angle(X[b[:, 0]], X[b[:, 1]], X[b[:, 2]])[0]
    c2 = _cos_angle(X[b[:, 1]], X[b[:, 0]], X[b[:, 3]])[0]
    p = model.planar
    planar = (_planar(X[p[:, 0]], X[p[:, 1]], X[p[:, 2]], X[p[:, 3]])[0] if len(p)
              else np.zeros(0))
    return {'node': np.linalg.norm(nd, axis=1) - model.node_length, 'bisect': c1 - c2,
            'planar': planar, 'segments': segment_lengths(model, X)}


def segment_lengths(model: OffsetModel, X: np.ndarray) -> np.ndarray:
    """Lengths of the tube segments (and bars), robot edge order; shape (m,)."""
    X = np.asarray(X, dtype=float)
    return np.linalg.norm(X[model.seg[:, 0]] - X[model.seg[:, 1]], axis=1)


def R_tube(model: OffsetModel, X: np.ndarray) -> np.ndarray:
    """Scaled length rows of the tube segments, ``L_dot = R_tube X_dot``; shape (m, N*dim)."""
    return _length_rows(_check_X(model, X), model.seg)


def R_node(model: OffsetModel, X: np.ndarray) -> np.ndarray:
    """Length rows of the rigid module triangles A-B, A-D, B-D; shape (3M, N*dim)."""
    return _length_rows(_check_X(model, X), model.node)


def R_bisect(model: OffsetModel, X: np.ndarray) -> np.ndarray:
    """Gradient of ``cos(CBD) - cos(EDB)`` (eq. 3.16) per module; shape (M, N*dim)."""
    X = _check_X(model, X)
    b = model.bisect
    _, gB1, gD1, gC = _cos_angle(X[b[:, 0]], X[b[:, 1]], X[b[:, 2]])     # angle at B: D, C
    _, gD2, gB2, gE = _cos_angle(X[b[:, 1]], X[b[:, 0]], X[b[:, 3]])     # angle at D: B, E
    return _scatter(model.n_points, model.dim, b, (gB1 - gB2, gD1 - gD2, gC, -gE))


def R_planar(model: OffsetModel, X: np.ndarray) -> np.ndarray:
    """Gradients of eqs. 3.17 and 3.18 per module (3D); shape (2M, N*dim), (0, N*dim) in 2D."""
    X = _check_X(model, X)
    p = model.planar
    if len(p) == 0:
        return np.zeros((0, model.n_points * model.dim))
    _, gO, gP, gQ, gR = _planar(X[p[:, 0]], X[p[:, 1]], X[p[:, 2]], X[p[:, 3]])
    return _scatter(model.n_points, model.dim, p, (gO, gP, gQ, gR))


def H_full(model: OffsetModel, X: np.ndarray, support=None) -> np.ndarray:
    """The matrix of eq. 3.19, ``[R_tube; R_node; R_bisect; R_planar; C]``.

    Parameters
    ----------
    model : OffsetModel
    X : ndarray, shape (n + 2M, dim)
    support : sequence of int, optional
        Support vertices (their joints A touch the ground); default ``robot.support``.

    Returns
    -------
    ndarray, shape (m + 6M + c, (n + 2M) dim) in 3D (``m + 4M + c`` rows in 2D); square for a
    minimally rigid robot with minimal contact.
    """
    X = _check_X(model, X)
    support = model.robot.support if support is None else support
    C = contact_matrix(support, model.n_points, model.dim, x=X)
    return np.vstack([R_tube(model, X), R_node(model, X), R_bisect(model, X),
                      R_planar(model, X), C])


def J_theta_full(model: OffsetModel, X: np.ndarray, r_roller: float = 1.0,
                 support=None, rcond: float = 1e-10) -> np.ndarray:
    """Roller Jacobian with offsets (eq. 3.20), passive modules removed.

    Parameters
    ----------
    model : OffsetModel
    X : ndarray, shape (n + 2M, dim)
        An assembled state (:func:`offset_configuration`).
    r_roller : float
        ``s_dot = r_roller theta_dot`` (1.0: Jacobian w.r.t. the module rates).
    support : sequence of int, optional
    rcond : float
        Singular values of H_full below ``rcond`` times the largest count as zero.

    Returns
    -------
    ndarray, shape ((n + 2M) dim, n_active)
        Exact ``H_full^{-1} [B_a^T; 0] r`` when H_full has full rank; when it has first-order
        flexes (:func:`offset_flexes`, e.g. the symmetric octahedron) the minimum-norm solution,
        which gives the flexes no velocity (the joints' velocities are unique either way).

    Raises
    ------
    numpy.linalg.LinAlgError
        When H_full is not square, or singular with roller rates it cannot realise.
    """
    H = H_full(model, X, support)
    if H.shape[0] != H.shape[1]:
        raise np.linalg.LinAlgError(f'H_full is {H.shape[0]} x {H.shape[1]}: the offset '
                                    'model needs a minimally rigid robot with minimal contact')
    Ba = B_active(model.robot)
    rhs = np.zeros((H.shape[0], Ba.shape[0]))
    rhs[:model.robot.m] = Ba.T * float(r_roller)
    U, sv, Vt = np.linalg.svd(H)
    keep = sv > rcond * sv[0]
    # minimum-norm solution: exact inverse when H_full has full rank; otherwise the first-order
    # flexes (out-of-plane module motions of flat tubes, see offset_flexes) get no velocity
    J = Vt[keep].T @ ((U[:, keep].T @ rhs) / sv[keep][:, None])
    if not keep.all():
        residual = np.abs(H @ J - rhs).max()
        if residual > 1e-6 * max(1.0, np.abs(rhs).max()):
            raise np.linalg.LinAlgError(
                f'{model.robot.name}: H_full is singular (rank {int(keep.sum())} of {H.shape[0]}) '
                f'and the roller rates are not realisable (residual {residual:.3g})')
    return J


def offset_flexes(model: OffsetModel, X: np.ndarray, support=None,
                  rcond: float = 1e-10) -> np.ndarray:
    """First-order flexes of the offset structure: the null space of H_full (eq. 3.19).

    In the library octahedron's symmetric start shape (four flat triangular tubes, regular
    geometry) there is one per module: the coplanarity conditions (3.17, 3.18) hold to first order
    for out-of-plane motions of the roller points, so they are only second-order rigid there (like
    a flat framework); the joints A never move along these flexes. Generic shapes have none.

    Returns
    -------
    ndarray, shape (k, (n + 2M) dim)
        Orthonormal basis of the flexes (k = 0 when H_full has full rank).
    """
    H = H_full(model, X, support)
    _, sv, Vt = np.linalg.svd(H)
    sv = np.concatenate([sv, np.zeros(H.shape[1] - sv.size)])
    return Vt[sv <= rcond * sv[0]]


def joint_velocities(model: OffsetModel, X: np.ndarray, s_dot: np.ndarray,
                     support=None) -> np.ndarray:
    """Velocities of the joints A for active-module rates ``s_dot``; shape (n, dim)."""
    X_dot = J_theta_full(model, X, 1.0, support) @ np.asarray(s_dot, dtype=float)
    return X_dot.reshape(model.n_points, model.dim)[:model.robot.n]


def motor_torques_full(model: OffsetModel, X: np.ndarray, F: np.ndarray, r_roller: float = 1.0,
                       support=None) -> np.ndarray:
    """Roller torques balancing external forces, ``tau = J_theta_full^T F`` (sec. 3.4.1).

    Parameters
    ----------
    F : ndarray, shape (n, dim) or (n + 2M, dim)
        Forces on the joints (loads act at the joints) or on every point [N].

    Returns
    -------
    ndarray, shape (n_active,) [N m] (per unit roller radius when ``r_roller = 1``)
    """
    F = np.asarray(F, dtype=float)
    if F.shape == (model.robot.n, model.dim):
        F = np.vstack([F, np.zeros((model.n_points - model.robot.n, model.dim))])
    if F.shape != (model.n_points, model.dim):
        raise ValueError(f'F must have shape ({model.robot.n}, {model.dim}) or '
                         f'({model.n_points}, {model.dim}), got {F.shape}')
    return J_theta_full(model, X, r_roller, support).T @ F.reshape(-1)


# ----------------------------------------------------------------------------------------------
# assembling a state

def _guess(model: OffsetModel, x: np.ndarray) -> np.ndarray:
    """B and D in the plane of the module's two tube edges, turned halfway from the edges
    towards the interior bisector, at distance delta from the joint."""
    r = model.robot
    X = np.zeros((model.n_points, model.dim))
    X[:r.n] = x
    first = 0
    for tube in r.tubes:
        N = len(tube.stops)
        for k in range(N):
            v, u, w = tube.stops[k], tube.stops[(k - 1) % N], tube.stops[(k + 1) % N]
            eu = (x[u] - x[v]) / np.linalg.norm(x[u] - x[v])
            ew = (x[w] - x[v]) / np.linalg.norm(x[w] - x[v])
            b = eu + ew
            if np.linalg.norm(b) < 1e-6:                 # straight tube: bend to one side
                b = np.roll(eu, 1) - (np.roll(eu, 1) @ eu) * eu
            b = b / np.linalg.norm(b)
            dB, dD = eu + b, ew + b
            X[model.B_index(first + k)] = x[v] + model.delta * dB / np.linalg.norm(dB)
            X[model.D_index(first + k)] = x[v] + model.delta * dD / np.linalg.norm(dD)
        first += N
    return X


def offset_configuration(robot: Robot, x: np.ndarray | None = None, delta: float = 0.05,
                         gap: float | None = None, tol: float = 1e-12, max_iterations: int = 50,
                         model: OffsetModel | None = None) -> tuple[OffsetModel, np.ndarray]:
    """Place B and D of every module for joints at ``x`` so that every offset constraint holds.

    Newton's method on the module points with the joints held: the unknowns are the 2M points
    B, D (``2 M dim`` numbers) and the equations R_node, R_bisect, R_planar (as many), started from
    B and D in the plane of the module's tube edges. The tube segments take whatever lengths
    result (they are what the rollers set).

    Parameters
    ----------
    robot : Robot
    x : ndarray, shape (n, dim), optional
        Joint positions (default ``robot.x0``).
    delta, gap : float
        Module triangle (:func:`offset_model`).
    tol : float
        Stop when every constraint is below ``tol`` (lengths in m, cosines and plane distances
        relative).
    max_iterations : int
    model : OffsetModel, optional
        Reuse an existing index structure (then delta and gap are ignored).

    Returns
    -------
    model : OffsetModel
    X : ndarray, shape (n + 2M, dim)

    Raises
    ------
    RuntimeError
        When Newton does not converge (module triangle too large for the robot's angles).
    """
    model = offset_model(robot, delta, gap) if model is None else model
    x = robot.x0 if x is None else np.asarray(x, dtype=float)
    if x.shape != (robot.n, robot.dim):
        raise ValueError(f'x must have shape ({robot.n}, {robot.dim}), got {x.shape}')
    X = _guess(model, x)
    free = np.arange(robot.n * robot.dim, model.n_points * robot.dim)
    worst = np.inf
    for _ in range(max_iterations):
        cv = constraint_values(model, X)
        F = np.concatenate([cv['node'], cv['bisect'], cv['planar']])
        worst = float(np.max(np.abs(F)))
        if worst <= tol:
            return model, X
        J = np.vstack([R_node(model, X), R_bisect(model, X), R_planar(model, X)])[:, free]
        step = np.linalg.lstsq(J, -F, rcond=None)[0]
        # halve the step until the residual falls (damped Newton)
        t, base = 1.0, float(F @ F)
        while t > 1e-4:
            Xt = X.copy()
            Xt.reshape(-1)[free] += t * step
            cvt = constraint_values(model, Xt)
            Ft = np.concatenate([cvt['node'], cvt['bisect'], cvt['planar']])
            if Ft @ Ft < base:
                break
            t *= 0.5
        X = Xt
    raise RuntimeError(f'{robot.name}: offset configuration did not converge (worst constraint '
                       f'{worst:.3g} after {max_iterations} iterations; delta={model.delta}, '
                       f'gap={model.gap})')
