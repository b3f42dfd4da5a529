"""The exact shape estimate from flooded measurements (eq. 4.21 solved centrally by every agent;
pure: no rclpy).

The estimation problem of eq. 4.21 is linear least squares in the stacked positions, and every
agent's share of it is small: the module at vertex ``i`` measured ``v_ij ~ p_j - p_i`` for the
two other ends of its tube edges, and it may hold the anchors of its vertex. Instead of running
consensus ADMM on the shares (which reaches the centralised optimum only in the limit, and after
a tip needs 50 rounds and more on the 36-module robot to follow it), every agent floods its share
over the known communication graph (:mod:`admm_node.flooding`, ``D`` rounds, ``D`` the graph's
diameter): round 0 is the agent's own packed share, round ``r`` forwards the shares of the
agents at distance ``r``. After the ``D`` rounds every agent holds every share, in the same
order and bit for bit the same, and solves the centralised problem (eqs. 4.3 and 4.21)::

    x_hat = argmin_x  sum_i ||D_i x + f_i||^2   s.t.  A x = b  (every agent's anchors)   (4.3)

itself. Every agent computes the same ``x_hat``: the same numbers through the same operations.
The estimate is then the centralised one every cycle (not a warm-started iterate lagging the
shape), and the estimation phase costs ``D`` rounds instead of ``est_iterations`` ADMM rounds
plus the agreement rounds.

The cost is a wider message: a share is ``m = k dim + 2 dim`` values (``k`` measurements of
``dim`` coordinates, then the anchor mask and values of the agent's vertex); flooding's round
``r`` carries ``W_r`` of them. On the 36-module robot that is 14 values per share and about
``N m`` = 500 values per agent over the 6 rounds, against 42-value ADMM vectors over 10 rounds.

Solving (4.3). With world-aligned relative positions the normal equations separate by axis: with
the incidence matrix ``B`` (one row per measurement, +1 at ``j``, -1 at ``i``) and the stacked
measurements ``V`` (rows ``v_ij``), every axis ``a`` solves ``M x_a = r_a``, ``M = B^T B`` (the
measurement graph's Laplacian, fixed by the robot file), ``r_a = B^T V[:, a]``, with the
anchored coordinates of that axis fixed at their values. The free coordinates' block ``M_ff`` is
singular when an axis holds no anchor (the translation along it is unobservable: 4.21 sees only
differences). Its translation is then taken from the last agreed estimate ``x_prev``: the
vertices that hold an anchor in another axis (feet in contact, whose height is anchored) keep
their mean position along it, since feet do not slide; without any such vertex the mean of all
vertices stays (the minimum-norm change, ``pinv(M)``). After a tip, when the foot that held the
horizontal anchor has lifted off, the pivot feet thereby stay where they were, rather than the
rolled body's centroid. An axis with an anchor is solved from the shares alone,
``x_f = M_ff^-1 (r_f - M_fa x_a)``, so ``x_prev`` cannot make the agents' results differ even
in the last bit (for an unanchored axis every agent must pass the same ``x_prev``: the last
agreed estimate). ``M_ff^-1`` (or the pseudo-inverse) depends only on which coordinates are
anchored, so it is computed once per anchor pattern, and the agents of one process sharing a
layout solve each table once.

Notation
--------
N, n, dim  agents, vertices, dimension; x is the stacked (n*dim,) position vector
k          measurement slots per share (the largest number of measured vertices of an agent)
m          values of one share: k*dim relative positions, dim anchor flags, dim anchor values
T          (N, m) every agent's share, in id order (a :class:`admm_node.flooding.Flood` table)
B          (E, n) incidence of the measurements (E = sum of the agents' measured vertices)
M          (n, n) B^T B;  r (n, dim) B^T V
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from .consensus import AdmmError
from .estimation import Anchor

__all__ = ['MeasurementLayout']


class MeasurementLayout:
    """How every agent packs its share of eq. 4.21, and the centralised solve from all shares.

    Every agent of a collective builds the same layout from the robot file.

    Parameters
    ----------
    n, dim : int
        Vertices and dimension.
    vertices : sequence of int, length N
        The vertex agent ``i`` sits at.
    targets : sequence of sequence of int, length N
        The vertices agent ``i`` measures, in its slot order (``v_ij`` for each ``j``).

    Raises
    ------
    ValueError
        No agent, a vertex out of range, an agent measuring its own vertex, or lengths that do
        not match.
    """

    def __init__(self, n: int, dim: int, vertices: Sequence[int],
                 targets: Sequence[Sequence[int]]) -> None:
        self.n, self.dim = int(n), int(dim)
        self.vertices = tuple(int(v) for v in vertices)
        self.targets = tuple(tuple(int(j) for j in t) for t in targets)
        N = len(self.vertices)
        if N == 0 or len(self.targets) != N:
            raise ValueError(f'measurement layout: {N} agent vertices and {len(self.targets)} '
                             'target lists (at least one agent, one list per agent)')
        for i, (v, ts) in enumerate(zip(self.vertices, self.targets)):
            if not 0 <= v < self.n or any(not 0 <= j < self.n for j in ts):
                raise ValueError(f'measurement layout: agent {i} has vertex {v} and targets '
                                 f'{list(ts)} (vertices 0..{self.n - 1})')
            if v in ts:
                raise ValueError(f'measurement layout: agent {i} measures its own vertex {v}')
        self.N = N
        self.k = max([len(t) for t in self.targets] + [1])
        # incidence B (E, n) and, per agent, which slots feed which measurement row
        a_idx, b_idx, src = [], [], []
        for i, (v, ts) in enumerate(zip(self.vertices, self.targets)):
            for s, j in enumerate(ts):
                a_idx.append(v)
                b_idx.append(j)
                src.append((i, s))
        self._a = np.asarray(a_idx, dtype=np.intp)
        self._b = np.asarray(b_idx, dtype=np.intp)
        self._src_agent = np.asarray([i for i, _ in src], dtype=np.intp)
        self._src_slot = np.asarray([s for _, s in src], dtype=np.intp)
        E = len(src)
        B = np.zeros((E, self.n))
        B[np.arange(E), self._b] += 1.0
        B[np.arange(E), self._a] -= 1.0
        self.B = B
        self.M = B.T @ B
        self._pinv: dict[bytes, tuple] = {}
        # the last solve: the agents of one process (an agent_container) share the layout and
        # hold the same table, so all but the first of them take its result
        self._last: tuple | None = None

    @property
    def m(self) -> int:
        """Values of one share: ``k*dim`` relative positions, ``dim`` anchor flags, ``dim``
        anchor values."""
        return (self.k + 2) * self.dim

    # ------------------------------------------------------------------------------------------
    def pack(self, agent: int, neighbour_vertices: Sequence[int], relative_positions: np.ndarray,
             anchors: Iterable[Anchor] = ()) -> np.ndarray:
        """Agent ``agent``'s share, shape ``(m,)``.

        Parameters
        ----------
        agent : int
        neighbour_vertices : sequence of int
            The measured vertices, in any order (the rows are put in the layout's slot order).
        relative_positions : ndarray, shape (len(neighbour_vertices), dim)
            Measured ``p_j - p_i`` [m].
        anchors : iterable of Anchor
            The anchors this agent holds (all at its own vertex).

        Raises
        ------
        AdmmError
            The measured vertices are not the layout's targets of this agent, a value is not
            finite, or an anchor is not at the agent's vertex.
        """
        dim = self.dim
        ts = self.targets[agent]
        nb = [int(j) for j in neighbour_vertices]
        V = np.asarray(relative_positions, dtype=float).reshape(len(nb), dim)
        if sorted(nb) != sorted(ts):
            raise AdmmError(f'agent {agent}: measured vertices {nb}, the layout expects '
                            f'{list(ts)}')
        if not np.all(np.isfinite(V)):
            raise AdmmError(f'agent {agent}: relative positions contain NaN or inf')
        out = np.zeros(self.m)
        used = [False] * len(nb)
        for s, j in enumerate(ts):
            r = next(q for q, u in enumerate(nb) if u == j and not used[q])
            used[r] = True
            out[s * dim:(s + 1) * dim] = V[r]
        base = self.k * dim
        for an in anchors:
            if an.vertex != self.vertices[agent] or not 0 <= an.axis < dim:
                raise AdmmError(f'agent {agent} at vertex {self.vertices[agent]} cannot hold the '
                                f'anchor {an}')
            if not np.isfinite(an.value):
                raise AdmmError(f'agent {agent}: anchor value {an.value} is not finite')
            out[base + an.axis] = 1.0
            out[base + dim + an.axis] = float(an.value)
        return out

    def unpack(self, T: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every agent's rows from the table of shares.

        Parameters
        ----------
        T : ndarray, shape (N, m)

        Returns
        -------
        V : ndarray, shape (E, dim)
            The measurements in the row order of ``B``.
        held : ndarray of bool, shape (n, dim)
            Anchored coordinates.
        value : ndarray, shape (n, dim)
            Their values (the mean where several agents anchor one coordinate; 0 elsewhere).

        Raises
        ------
        AdmmError
            ``T`` has another shape, or a value is not finite.
        """
        T = np.asarray(T, dtype=float)
        if T.shape != (self.N, self.m):
            raise AdmmError(f'measurement table of shape {T.shape}, {(self.N, self.m)} expected')
        if not np.all(np.isfinite(T)):
            raise AdmmError('measurement table contains NaN or inf')
        dim, base = self.dim, self.k * self.dim
        rel = T[:, :base].reshape(self.N, self.k, dim)
        V = rel[self._src_agent, self._src_slot]
        flags = T[:, base:base + dim] > 0.5
        vals = T[:, base + dim:base + 2 * dim]
        count = np.zeros((self.n, dim))
        total = np.zeros((self.n, dim))
        verts = np.asarray(self.vertices, dtype=np.intp)
        np.add.at(count, verts, flags.astype(float))
        np.add.at(total, verts, np.where(flags, vals, 0.0))
        held = count > 0
        value = np.where(held, total / np.maximum(count, 1.0), 0.0)
        return V, held, value

    def solve(self, T: np.ndarray, x_prev: np.ndarray) -> np.ndarray:
        """The centralised estimate (4.3) from every agent's share, shape ``(n*dim,)``.

        Parameters
        ----------
        T : ndarray, shape (N, m)
            Every agent's share (:meth:`pack`), in id order.
        x_prev : ndarray, shape (n*dim,)
            The last agreed estimate: the unobservable translation of an axis without anchors
            stays at its value (minimum-norm change, module docstring).

        Raises
        ------
        AdmmError
            See :meth:`unpack`; ``x_prev`` of another length or not finite.
        """
        n, dim = self.n, self.dim
        z = np.asarray(x_prev, dtype=float).reshape(-1)
        if z.size != n * dim or not np.all(np.isfinite(z)):
            raise AdmmError(f'previous estimate of {z.size} values or not finite '
                            f'({n * dim} finite expected)')
        T = np.asarray(T, dtype=float)
        key = (T.tobytes(), z.tobytes())
        if self._last is not None and self._last[0] == key:
            return self._last[1].copy()
        V, held, value = self.unpack(T)
        Z = z.reshape(n, dim).copy()
        Z[held] = value[held]
        BtV = self.B.T @ V                                     # (n, dim)
        for a in range(dim):
            free = ~held[:, a]
            if not free.any():
                continue
            P, anchored = self._free_inverse(free)
            if anchored:                                       # x_f = M_ff^-1 (r_f - M_fa x_a)
                rhs = BtV[free, a] - self.M[np.ix_(free, ~free)] @ Z[~free, a]
                Z[free, a] = P @ rhs
            else:                                  # translation: the feet stay (docstring)
                Z[:, a] += P @ (BtV[:, a] - self.M @ Z[:, a])
                feet = held.any(axis=1) & free
                if feet.any() and free.all():
                    Z[:, a] += float(np.mean(z.reshape(n, dim)[feet, a] - Z[feet, a]))
        x = Z.reshape(-1)
        self._last = (key, x.copy())
        return x

    def _free_inverse(self, free: np.ndarray) -> tuple[np.ndarray, bool]:
        """``(M_ff^-1, True)`` when the axis holds an anchor (the measurement graph is
        connected, so ``M_ff`` is then non-singular), else ``(pinv(M), False)``."""
        key = free.tobytes()
        hit = self._pinv.get(key)
        if hit is None:
            Mff = self.M[np.ix_(free, free)]
            anchored = not bool(free.all())
            if anchored and np.linalg.matrix_rank(Mff) == Mff.shape[0]:
                hit = (np.linalg.inv(Mff), True)
            else:
                hit = (np.linalg.pinv(Mff, rcond=1e-10), False)
                if anchored:                  # a disconnected measurement graph: min-norm
                    hit = (self._embed(hit[0], free), False)
            if len(self._pinv) >= 64:
                self._pinv.clear()
            self._pinv[key] = hit
        return hit

    def _embed(self, Pff: np.ndarray, free: np.ndarray) -> np.ndarray:
        P = np.zeros((self.n, self.n))
        P[np.ix_(free, free)] = Pff
        return P
