"""Communication graphs of the collective and what each agent physically knows (sec. 4.2).

Two kinds of agents share one API:

- **vertex agents** of a linear-actuator truss (LAR): agent ``i`` sits at vertex ``i``, measures
  every incident edge (its length and the relative position of the vertex at the other end) and
  talks to the vertices joined to it by an edge;
- **module agents** of an isoperimetric robot: agent ``m`` is roller module ``m`` (numbered tube by
  tube, stop by stop, docs/conventions.md), sits at ``modules[m].vertex``, measures its two tube
  edges (behind, ahead) and talks to its physical neighbours (modules at the same vertex and at
  the other ends of its two tube edges).

Notation
--------
N          number of agents
n, dim     number of vertices, dimension; the global vector has nv = n*dim entries
vertex_of  vertex each agent sits at, shape (N,)
edges_of   edges each agent measures (the rows of eqs. 4.21/4.22 it holds)
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ['AgentGraph', 'vertex_graph', 'module_graph', 'agent_graph', 'other_end']


@dataclass(frozen=True)
class AgentGraph:
    """Who the agents are, whom they talk to and which edges/vertices they know.

    Attributes
    ----------
    kind : str
        ``'vertex'`` (LAR) or ``'module'`` (isoperimetric).
    n, dim : int
        Vertices and dimension of the robot; ``nv = n*dim``.
    neighbours : tuple of tuple of int
        Communication neighbours of each agent (sorted, symmetric).
    vertex_of : tuple of int
        Vertex each agent sits at.
    edges_of : tuple of tuple of int
        Edges each agent measures.
    names : tuple of str
        Node names (``vertex_<i>`` / ``module_<i>``).
    edges : ndarray of int, shape (m, 2)
        The robot's edges (copied for convenience).
    tube_of : tuple of int
        Tube of each module agent (-1 for vertex agents).
    """

    kind: str
    n: int
    dim: int
    neighbours: tuple
    vertex_of: tuple
    edges_of: tuple
    names: tuple
    edges: np.ndarray
    tube_of: tuple = ()

    @property
    def N(self) -> int:
        """Number of agents."""
        return len(self.neighbours)

    @property
    def nv(self) -> int:
        """Length of the global vector ``n*dim``."""
        return self.n * self.dim

    def degree(self, agent: int) -> int:
        """Number of neighbours of ``agent``."""
        return len(self.neighbours[agent])

    def degrees(self) -> np.ndarray:
        """Degrees of all agents, shape (N,)."""
        return np.array([len(nb) for nb in self.neighbours], dtype=int)

    def adjacency(self) -> np.ndarray:
        """Symmetric 0/1 adjacency matrix, shape (N, N)."""
        W = np.zeros((self.N, self.N))
        for i, nb in enumerate(self.neighbours):
            W[i, list(nb)] = 1.0
        return W

    def agents_at_vertex(self, v: int) -> tuple:
        """Agents sitting at vertex ``v``."""
        return tuple(a for a, u in enumerate(self.vertex_of) if u == v)

    def edge_holders(self) -> np.ndarray:
        """How many agents measure each edge, shape (m,) (2 for both graph kinds)."""
        cnt = np.zeros(len(self.edges), dtype=int)
        for es in self.edges_of:
            for e in es:
                cnt[e] += 1
        return cnt

    def vertex_holders(self) -> np.ndarray:
        """How many agents sit at each vertex, shape (n,)."""
        return np.bincount(np.asarray(self.vertex_of, dtype=int), minlength=self.n)

    def is_connected(self) -> bool:
        seen = {0}
        todo = [0]
        while todo:
            a = todo.pop()
            for b in self.neighbours[a]:
                if b not in seen:
                    seen.add(b)
                    todo.append(b)
        return len(seen) == self.N

    def diameter(self) -> int:
        """Longest shortest path (hops) between two agents."""
        best = 0
        for s in range(self.N):
            dist = {s: 0}
            frontier = [s]
            while frontier:
                nxt = []
                for a in frontier:
                    for b in self.neighbours[a]:
                        if b not in dist:
                            dist[b] = dist[a] + 1
                            nxt.append(b)
                frontier = nxt
            best = max(best, max(dist.values()))
        return best


def other_end(edges: np.ndarray, e: int, v: int) -> int:
    """The vertex of edge ``e`` that is not ``v``."""
    a, b = int(edges[e, 0]), int(edges[e, 1])
    if v == a:
        return b
    if v == b:
        return a
    raise ValueError(f'edge {e} ({a}, {b}) is not incident to vertex {v}')


def vertex_graph(robot) -> AgentGraph:
    """One agent per vertex of a LAR truss; neighbours are the vertices joined by an edge."""
    n = robot.n
    return AgentGraph(
        kind='vertex', n=n, dim=robot.dim,
        neighbours=tuple(tuple(int(j) for j in robot.vertex_neighbours(i)) for i in range(n)),
        vertex_of=tuple(range(n)),
        edges_of=tuple(tuple(int(e) for e in robot.incident_edges(i)) for i in range(n)),
        names=tuple(f'vertex_{i}' for i in range(n)),
        edges=np.asarray(robot.edges, dtype=int).copy(),
        tube_of=tuple(-1 for _ in range(n)))


def module_graph(robot) -> AgentGraph:
    """One agent per roller module of an isoperimetric robot (module graph: docs/conventions.md)."""
    if not robot.is_isoperimetric:
        raise ValueError(f'{robot.source}: robot {robot.name!r} has no tubes, so no module graph')
    mods = robot.modules
    return AgentGraph(
        kind='module', n=robot.n, dim=robot.dim,
        neighbours=tuple(tuple(int(j) for j in robot.module_neighbours(m.id)) for m in mods),
        vertex_of=tuple(int(m.vertex) for m in mods),
        edges_of=tuple(tuple(int(e) for e in robot.module_edge_ids(m.id)) for m in mods),
        names=tuple(f'module_{m.id}' for m in mods),
        edges=np.asarray(robot.edges, dtype=int).copy(),
        tube_of=tuple(int(m.tube) for m in mods))


def agent_graph(robot) -> AgentGraph:
    """Module graph for an isoperimetric robot, vertex graph for a LAR."""
    return module_graph(robot) if robot.is_isoperimetric else vertex_graph(robot)


def graph_from_lists(kind: str, n: int, dim: int, edges: Sequence, neighbours: Sequence,
                     vertex_of: Sequence, edges_of: Sequence) -> AgentGraph:
    """Build an :class:`AgentGraph` from plain lists (tests, research use)."""
    nb = tuple(tuple(sorted(int(j) for j in s)) for s in neighbours)
    for i, s in enumerate(nb):
        for j in s:
            if i not in nb[j]:
                raise ValueError(f'neighbour lists are not symmetric: {i} -> {j}')
    return AgentGraph(kind=kind, n=int(n), dim=int(dim), neighbours=nb,
                      vertex_of=tuple(int(v) for v in vertex_of),
                      edges_of=tuple(tuple(int(e) for e in s) for s in edges_of),
                      names=tuple(f'{kind}_{i}' for i in range(len(nb))),
                      edges=np.asarray(edges, dtype=int).reshape(-1, 2),
                      tube_of=tuple(-1 for _ in range(len(nb))))
