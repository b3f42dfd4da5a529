"""Exact agreement by flooding every agent's copy over a known graph (pure: no rclpy).

The alternative to the finite-time average of :mod:`admm_node.finite_time` for graphs whose
Laplacian has many distinct eigenvalues but a small diameter. Each agent forwards, round by round,
the copies it learned in the round before; after ``D`` rounds (``D`` = the graph's diameter) every
agent holds all ``N`` copies and takes their mean, in the same order, so every agent ends with the
same vector *bit for bit* -- not only up to rounding, as the finite-time average does.

Round ``r`` (``r = 0 .. D-1``): agent ``s`` sends the copies of the agents at distance exactly
``r`` from it, its frontier ``S_r(s)``, in ascending id order (``S_0(s) = {s}``: round 0 is the
ADMM copy itself, one vector of ``nv`` values). An agent at distance ``r + 1`` from ``i`` is at
distance ``r`` from one of ``i``'s neighbours, so after round ``r`` agent ``i`` holds every copy
within distance ``r + 1``, and after round ``D - 1`` all of them. Every agent computes every
frontier from the robot file, which fixes the graph, so a message carries no ids: round ``r``'s
message is ``W_r`` rows of ``nv`` values (``W_r`` = the largest frontier of any agent in that
round, the same for every sender, so the synchronous round machine can keep one ``(d, W_r nv)``
array per round; at least 2 after round 0, so only an agent's own copy has ``nv`` values), the
rows past the sender's own frontier zero.

Cost against the finite-time average: ``D`` rounds instead of ``K`` (the distinct non-zero
Laplacian eigenvalues), with wider messages, ``W_r nv`` values (sum over rounds about ``N nv``).
On the library's 36-module robot ``D = 6`` against ``K = 12``; on the 72-module robot 8 against
28; on the 12-module octahedron 3 against 4. :func:`choose` picks the method with fewer rounds.

Notation
--------
N          agents;  D  diameter of the graph
S_r(s)     ids at distance exactly r from agent s, ascending (its frontier of round r)
W_r        max_s |S_r(s)| (at least 2 for r >= 1): rows of every message of round r
nv         length of one copy
T          (N, nv) this agent's table of the copies it holds
"""
from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

__all__ = ['FloodPlan', 'Flood', 'flood_plan', 'choose', 'METHODS', 'METHOD_HELP']

METHODS = ('auto', 'laplacian', 'flooding')
#: Description of the agent nodes' ``agreement_method`` parameter (roller_node, admm_node).
METHOD_HELP = ("the agreement rounds: 'laplacian' (finite-time exact averaging, "
               "admm_node.finite_time), 'flooding' (every copy to everyone in diameter rounds, "
               "admm_node.flooding) or 'auto' (the one with fewer rounds on this graph); every "
               'agent of a collective must use the same')


class FloodPlan:
    """The frontiers of every agent of a connected graph (shared by its agents, read-only).

    Parameters
    ----------
    neighbours : sequence of sequence of int
        ``neighbours[i]``: the ids adjacent to agent ``i`` (symmetric).

    Raises
    ------
    ValueError
        The adjacency is not symmetric, names an unknown id, or the graph is not connected.
    """

    def __init__(self, neighbours: Sequence[Sequence[int]]) -> None:
        nbrs = [tuple(sorted(int(j) for j in nb)) for nb in neighbours]
        N = len(nbrs)
        if N == 0:
            raise ValueError('flooding: a graph needs at least one agent')
        for i, nb in enumerate(nbrs):
            for j in nb:
                if not 0 <= j < N or j == i:
                    raise ValueError(f'flooding: agent {i} has neighbour {j} (ids 0..{N - 1}, '
                                     'no self-loops)')
                if i not in nbrs[j]:
                    raise ValueError(f'flooding: {j} is a neighbour of {i} but not {i} of {j}')
        self.N = N
        self.neighbours = tuple(nbrs)
        # breadth-first distances from every agent
        dist = np.full((N, N), -1, dtype=int)
        for s in range(N):
            dist[s, s] = 0
            front = [s]
            r = 0
            while front:
                r += 1
                nxt = []
                for u in front:
                    for v in nbrs[u]:
                        if dist[s, v] < 0:
                            dist[s, v] = r
                            nxt.append(v)
                front = nxt
        if np.any(dist < 0):
            raise ValueError('flooding: the graph is not connected')
        self.dist = dist
        self.D = int(dist.max())
        #: frontier[s][r]: ids at distance r from s (ascending), r = 0 .. D
        self.frontier = tuple(tuple(np.flatnonzero(dist[s] == r) for r in range(self.D + 1))
                              for s in range(N))
        #: W[r]: rows of a round-r message (r = 0 .. D - 1); at least 2 from round 1 on, so that
        #: a message of one copy's length is always an agent's own copy (a recording tells the
        #: ADMM iterates from the flooding messages by their length)
        self.W = tuple(max([len(self.frontier[s][r]) for s in range(N)] + [1 if r == 0 else 2])
                       for r in range(self.D))

    @property
    def rounds(self) -> int:
        """Rounds until every agent holds every copy (the diameter; 0 for one agent)."""
        return self.D

    def lengths(self, nv: int) -> frozenset:
        """Every message length of a phase with copies of ``nv`` values (ADMM rounds: ``nv``)."""
        return frozenset([int(nv)] + [int(w) * int(nv) for w in self.W])


@functools.lru_cache(maxsize=32)
def _cached_plan(key: tuple) -> FloodPlan:
    return FloodPlan(key)


def flood_plan(neighbours: Sequence[Sequence[int]]) -> FloodPlan:
    """:class:`FloodPlan` of the graph ``neighbours`` (cached: every agent of a collective in one
    process shares one plan)."""
    return _cached_plan(tuple(tuple(sorted(int(j) for j in nb)) for nb in neighbours))


def choose(method: str, laplacian_rounds: int, plan: FloodPlan) -> str:
    """The agreement method to run: ``method`` itself, or for ``'auto'`` the one with fewer rounds
    (flooding when the diameter is below the number of distinct Laplacian eigenvalues).

    Raises
    ------
    ValueError
        ``method`` is none of :data:`METHODS`.
    """
    if method not in METHODS:
        raise ValueError(f'agreement method must be one of {", ".join(METHODS)}, got {method!r}')
    if method == 'auto':
        return 'flooding' if plan.rounds < laplacian_rounds else 'laplacian'
    return method


class Flood:
    """One agent's flooding state through a phase's agreement rounds.

    Parameters
    ----------
    plan : FloodPlan
    own_id : int
    neighbours : sequence of int
        This agent's neighbours in the order of the rows of the round matrices ``X``.
    nv : int
        Length of one copy.
    """

    def __init__(self, plan: FloodPlan, own_id: int, neighbours: Sequence[int], nv: int) -> None:
        self.plan = plan
        self.own_id = int(own_id)
        self.nv = int(nv)
        nbrs = tuple(int(j) for j in neighbours)
        if sorted(nbrs) != list(plan.neighbours[self.own_id]):
            raise ValueError(f'flooding: agent {own_id} has neighbours {sorted(nbrs)}, the graph '
                             f'says {list(plan.neighbours[self.own_id])}')
        self.neighbours = nbrs
        D = plan.D
        # for round r: which table rows the round fills (S_{r+1}(own)) and where each one is in
        # the (d * W_r, nv) stack of the neighbours' messages (the first neighbour that has it)
        self._fill: list[tuple[np.ndarray, np.ndarray]] = []
        for r in range(D):
            want = plan.frontier[self.own_id][r + 1]
            where = {}
            for a, s in enumerate(nbrs):
                for row, t in enumerate(plan.frontier[s][r]):
                    where.setdefault(int(t), a * plan.W[r] + row)
            self._fill.append((np.asarray(want, dtype=np.intp),
                               np.array([where[int(t)] for t in want], dtype=np.intp)))
        self.T = np.zeros((plan.N, self.nv))
        self._r = 0

    def begin(self, x_own: np.ndarray) -> None:
        """Start the agreement with this agent's copy (its ADMM ``x^K``, which it sent)."""
        self.T[:] = 0.0
        self.T[self.own_id] = x_own
        self._r = 0

    def merge(self, r: int, X: np.ndarray) -> None:
        """Take the neighbours' round-``r`` messages (rows in neighbour order, ``(d, W_r nv)``).

        Raises
        ------
        ValueError
            ``r`` is not the next round, or ``X`` has another shape than round ``r``'s.
        """
        if r != self._r:
            raise ValueError(f'flooding: round {r} merged, round {self._r} expected')
        W = self.plan.W[r]
        d = len(self.neighbours)
        if X.shape != (d, W * self.nv):
            raise ValueError(f'flooding round {r}: neighbour vectors of shape {X.shape}, '
                             f'{(d, W * self.nv)} expected')
        rows, pos = self._fill[r]
        self.T[rows] = X.reshape(d * W, self.nv)[pos]
        self._r = r + 1

    def message(self) -> np.ndarray:
        """This agent's message of the next round: its frontier's copies, padded to ``W_r`` rows,
        shape ``(W_r nv,)``."""
        r = self._r
        ids = self.plan.frontier[self.own_id][r]
        out = np.zeros((self.plan.W[r], self.nv))
        out[:len(ids)] = self.T[ids]
        return out.reshape(-1)

    def mean(self) -> np.ndarray:
        """The mean of all ``N`` copies (call after the last round), shape ``(nv,)``.

        Raises
        ------
        ValueError
            Not every round was merged.
        """
        if self._r != self.plan.D:
            raise ValueError(f'flooding: the mean after {self._r} of {self.plan.D} rounds')
        return self.T.mean(axis=0)
