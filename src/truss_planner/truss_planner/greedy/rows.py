"""Feasibility rows of the greedy step with analytic Jacobians; the constraint report (sec. 2.6).

The constraints ``f(x) <= 0`` of eq. 2.26 and the tube-length rows, vectorised over the rows,
with Jacobians with respect to ``x.reshape(-1)``; :func:`constraint_report` evaluates every
constraint of eqs. 2.24-2.27 at a configuration with the true limits.

Notation
--------
x, x_prev    (n, dim) vertex positions at steps j and j-1
L_k          length of edge k (2.1); rows on ``L_k^2`` in ``[L_min^2, L_max^2]`` (2.11)
d_ij^kl      distance between edges without a common vertex, ``>= d_min`` (2.12), count (2.13)
theta        angle between two edges at a vertex, ``cos theta <= cos theta_min`` (2.14, the angle
             stays above the minimum), count (2.15)
rho          worst-case rigidity index, ``>= rho_min`` (2.17)
d_move       move bound of (2.27)
"""
from __future__ import annotations

import math

import numpy as np

from truss_kinematics.constraints import segment_distance_gradient
from truss_kinematics.model import Robot
from truss_kinematics.rigidity import rigidity_eigen_rows

__all__ = ['RIGIDITY_ROWS', 'FeasibilityRows', 'constraint_report', 'is_complete_graph']

#: Rigidity rows of the greedy step: how many of the smallest non-trivial eigenvalues are
#: constrained (see :class:`FeasibilityRows`).
RIGIDITY_ROWS = 3


def is_complete_graph(robot: Robot) -> bool:
    """True for K_n (every pair of vertices joined)."""
    return robot.m == robot.n * (robot.n - 1) // 2


class FeasibilityRows:
    """The feasibility constraints f(x) <= 0 of eq. 2.26 and the tube-length rows, for one robot.

    Rows (all with analytic Jacobians with respect to ``x.reshape(-1)``):

    - ``length``:  L_k^2 in [L_min^2, L_max^2] (2.11), one row per edge;
    - ``distance``: d_ij^kl >= d_min (2.12), one row per pair of edges without a common vertex
      (count 2.13);
    - ``angle``: cos(theta) <= cos(theta_min) (2.14, angle stays above the minimum), one row per
      pair of edges at a vertex (count 2.15);
    - ``rigidity``: worst-case rigidity index >= its minimum (2.17), when enforced, as
      :data:`RIGIDITY_ROWS` rows: the smallest non-trivial eigenvalues of ``R_u^T R_u`` over
      ``sum L^2`` (:func:`truss_kinematics.rigidity.rigidity_eigen_rows`), each ``>=`` the
      minimum. Only the first is the index; the others are implied by it, but where the next
      eigenvalue comes down to the first the index is not differentiable, and its linearisation
      alone forbids what the other eigenvector allows: the greedy steps of the 36-module tetrakis
      robot along its rigidity limit failed in the SQP from the step where the second eigenvalue
      came within 3 % of the first;
    - ``tube``: sum of the tube's edge lengths = tube length (isoperimetric robots).

    Parameters
    ----------
    robot : Robot
    enforce_rigidity : bool, optional
        Default: enforced unless the graph is complete with n >= 5 (Theorem 2: collision
        avoidance already implies rigidity, as in sec. 2.6.4).
    """

    def __init__(self, robot: Robot, enforce_rigidity: bool | None = None) -> None:
        self.robot = robot
        self.n, self.dim = robot.n, robot.dim
        E = np.array(robot.edges, dtype=np.int64)          # writable copy (compiled kernels)
        self.edges = E
        lim = robot.limits
        self.limits = lim
        if enforce_rigidity is None:
            enforce_rigidity = not (is_complete_graph(robot) and robot.n >= 5)
        self.enforce_rigidity = bool(enforce_rigidity)
        t = robot.dim * (robot.dim + 1) // 2
        self.n_rigidity = (min(RIGIDITY_ROWS, robot.n * robot.dim - t)
                           if self.enforce_rigidity else 0)
        pairs = []
        for a in range(len(E)):
            for b in range(a + 1, len(E)):
                if len({*E[a], *E[b]}) == 4:
                    pairs.append((a, b))
        self.pairs = np.array(pairs, dtype=int).reshape(-1, 2)
        triples = []
        for i in range(robot.n):
            nb = robot.vertex_neighbours(i)
            for aj in range(len(nb)):
                for ak in range(aj + 1, len(nb)):
                    triples.append((i, nb[aj], nb[ak]))
        self.triples = np.array(triples, dtype=int).reshape(-1, 3)
        self.tubes = [np.array(t.edge_ids, dtype=int) for t in robot.tubes]
        self.tube_lengths = np.array([t.length for t in robot.tubes])
        self.cos_min = math.cos(math.radians(lim.angle_min_deg))
        # vertices touched by each row (to drop rows that only involve fixed vertices)
        vt = [E[k] for k in range(len(E))]
        vt += [np.concatenate([E[a], E[b]]) for a, b in self.pairs]
        vt += [t for t in self.triples]
        vt += [np.arange(robot.n)] * self.n_rigidity
        vt += [np.unique(E[ids].reshape(-1)) for ids in self.tubes]
        self.row_vertices = vt
        self.groups = (['length'] * len(E) + ['distance'] * len(self.pairs)
                       + ['angle'] * len(self.triples)
                       + ['rigidity'] * self.n_rigidity
                       + ['tube'] * len(self.tubes))
        self.groups = np.array(self.groups)
        lower = np.concatenate([
            np.full(len(E), lim.length_min ** 2), np.full(len(self.pairs), lim.collision_distance),
            np.full(len(self.triples), -np.inf),
            np.full(self.n_rigidity, lim.rigidity_index_min),
            self.tube_lengths])
        upper = np.concatenate([
            np.full(len(E), lim.length_max ** 2), np.full(len(self.pairs), np.inf),
            np.full(len(self.triples), self.cos_min), np.full(self.n_rigidity, np.inf),
            self.tube_lengths])
        self.lower, self.upper = lower, upper
        self.equality = self.groups == 'tube'
        self._build_structure()

    @property
    def n_rows(self) -> int:
        return len(self.groups)

    def kernel_args(self) -> tuple:
        """(pair_v, triples, n_rig, tube_ptr, tube_edges, n_rows) for :mod:`greedy_kernels`."""
        E = self.edges
        pair_v = (np.concatenate([E[self.pairs[:, 0]], E[self.pairs[:, 1]]], axis=1)
                  if len(self.pairs)
                  else np.zeros((0, 4), dtype=np.int64))
        tube_ptr = np.concatenate([[0], np.cumsum([len(t) for t in self.tubes])]).astype(np.int64)
        tube_edges = (np.concatenate(self.tubes) if self.tubes else np.zeros(0)).astype(np.int64)
        return (np.ascontiguousarray(pair_v, dtype=np.int64),
                np.ascontiguousarray(self.triples, dtype=np.int64),
                int(self.n_rigidity), tube_ptr, tube_edges, int(self.n_rows))

    def _build_structure(self) -> None:
        """Row and column of every Jacobian entry, in the order :meth:`evaluate_data` fills them."""
        n, dim = self.n, self.dim
        E = self.edges
        rows, verts = [], []
        r0 = 0
        blocks = [E,
                  np.concatenate([E[self.pairs[:, 0]], E[self.pairs[:, 1]]], axis=1)
                  if len(self.pairs) else np.zeros((0, 4), int),
                  self.triples]
        for blk in blocks:
            k, nv = blk.shape
            rows.append(np.repeat(np.arange(r0, r0 + k), nv))
            verts.append(blk.reshape(-1))
            r0 += k
        for _ in range(self.n_rigidity):
            rows.append(np.full(n, r0))
            verts.append(np.arange(n))
            r0 += 1
        for ids in self.tubes:
            rows.append(np.full(2 * len(ids), r0))
            verts.append(E[ids].reshape(-1))
            r0 += 1
        rv = np.concatenate(rows)
        vv = np.concatenate(verts)
        self.jac_rows = np.repeat(rv, dim)
        self.jac_vertex = np.repeat(vv, dim)
        self.jac_cols = (vv[:, None] * dim + np.arange(dim)[None, :]).reshape(-1)

    def evaluate_data(self, x: np.ndarray, jacobian: bool = True):
        """Row values (n_rows,) and the Jacobian entries at ``(jac_rows, jac_cols)``
        (duplicates add).

        Parameters
        ----------
        x : ndarray, shape (n, dim)

        Returns
        -------
        values : ndarray, shape (n_rows,)
        data : ndarray, shape (len(jac_rows),) or None
        """
        E = self.edges
        vals, data = [], []
        dvec = x[E[:, 0]] - x[E[:, 1]]
        L2 = np.einsum('ij,ij->i', dvec, dvec)
        vals.append(L2)                                              # (2.11)
        if jacobian:
            data.append(np.stack([2.0 * dvec, -2.0 * dvec], axis=1).reshape(-1))
        if len(self.pairs):                                          # (2.12)
            ea, eb = E[self.pairs[:, 0]], E[self.pairs[:, 1]]
            dist, g = segment_distance_gradient(x[ea[:, 0]], x[ea[:, 1]], x[eb[:, 0]], x[eb[:, 1]])
            vals.append(dist)
            if jacobian:
                data.append(g.reshape(-1))
        if len(self.triples):                                        # (2.14)
            T = self.triples
            a = x[T[:, 1]] - x[T[:, 0]]
            b = x[T[:, 2]] - x[T[:, 0]]
            na = np.sqrt(np.einsum('ij,ij->i', a, a))
            nb = np.sqrt(np.einsum('ij,ij->i', b, b))
            nab = na * nb
            cos = np.einsum('ij,ij->i', a, b) / nab
            vals.append(cos)
            if jacobian:
                ga = b / nab[:, None] - (cos / (na * na))[:, None] * a
                gb = a / nab[:, None] - (cos / (nb * nb))[:, None] * b
                data.append(np.stack([-(ga + gb), ga, gb], axis=1).reshape(-1))
        if self.n_rigidity:                                          # (2.17)
            rho, grad, _ = rigidity_eigen_rows(x, E, self.n_rigidity)
            vals.append(rho)
            if jacobian:
                data.append(grad.reshape(-1))
        if self.tubes:                                               # tube length (sec. 3.4)
            L = np.sqrt(L2)
            u = dvec / L[:, None]
            vals.append(np.array([L[ids].sum() for ids in self.tubes]))
            if jacobian:
                for ids in self.tubes:
                    data.append(np.stack([u[ids], -u[ids]], axis=1).reshape(-1))
        v = np.concatenate(vals)
        return v, (np.concatenate(data) if jacobian else None)

    def evaluate(self, x: np.ndarray, jacobian: bool = True):
        """Row values (n_rows,) and, when asked, the dense Jacobian (n_rows, n*dim) at ``x``
        (n, dim)."""
        x = np.asarray(x, dtype=float)
        v, data = self.evaluate_data(x, jacobian)
        if not jacobian:
            return v
        ncol = self.n * self.dim
        J = np.bincount(self.jac_rows * ncol + self.jac_cols, weights=data,
                        minlength=self.n_rows * ncol).reshape(self.n_rows, ncol)
        return v, J


def constraint_report(robot: Robot, x: np.ndarray, x_prev: np.ndarray | None, support,
                      rows: FeasibilityRows | None = None,
                      enforce_rigidity: bool | None = None) -> dict:
    """Evaluate every constraint of 2.24-2.27 at ``x`` with the true limits.

    Returns
    -------
    dict
        ``length_min``, ``length_max`` [m], ``distance_min`` [m], ``angle_min_deg``,
        ``rigidity_index``, ``move_max`` [m] (``nan`` without ``x_prev``), ``ground_min`` [m],
        ``support_shift`` [m] (how far support vertices moved), ``tube_error`` [m],
        ``max_violation`` (largest violation over all rows, in each row's unit) and ``worst``
        (name of the worst row group).
    """
    rows = rows or FeasibilityRows(robot, enforce_rigidity)
    x = np.asarray(x, dtype=float)
    lim = robot.limits
    v = rows.evaluate(x, jacobian=False)
    g = rows.groups
    L = np.sqrt(v[g == 'length'])
    out = {
        'length_min': float(L.min()), 'length_max': float(L.max()),
        'distance_min': float(v[g == 'distance'].min()) if np.any(g == 'distance') else np.inf,
        'angle_min_deg': float(np.degrees(np.arccos(np.clip(v[g == 'angle'].max(), -1, 1))))
        if np.any(g == 'angle') else 180.0,
        'rigidity_index': float(v[g == 'rigidity'][0]) if rows.enforce_rigidity else float('nan'),
        'ground_min': float(x[:, -1].min()),
        'tube_error':
            float(np.max(np.abs(v[g == 'tube'] - rows.tube_lengths))) if rows.tubes else 0.0,
    }
    viol = {
        'length': max(lim.length_min - out['length_min'], out['length_max'] - lim.length_max),
        'distance': lim.collision_distance - out['distance_min'],
        'angle': lim.angle_min_deg - out['angle_min_deg'],
        'rigidity':
            (lim.rigidity_index_min - out['rigidity_index']) if rows.enforce_rigidity else -np.inf,
        'ground': -out['ground_min'] if robot.has_ground else -np.inf,
        'tube': out['tube_error'] - 1e-8 * max(1.0, float(rows.tube_lengths.max(initial=1.0))),
    }
    if x_prev is not None:
        x_prev = np.asarray(x_prev, dtype=float)
        mv = np.linalg.norm(x - x_prev, axis=1)
        sup = list(support)
        out['move_max'] = float(mv.max())
        out['support_shift'] = float(mv[sup].max())
        viol['move'] = out['move_max'] - lim.move_max
        viol['support'] = out['support_shift'] - 1e-12
    else:
        out['move_max'] = float('nan')
        out['support_shift'] = 0.0
    worst = max(viol, key=viol.get)
    out['max_violation'] = float(max(viol[worst], 0.0))
    out['worst'] = worst if viol[worst] > 0.0 else ''
    return out
