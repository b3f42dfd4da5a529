"""Triangular grid of candidate support polygons, obstacles and A* (sec. 2.7.3, fig. 2.9).

The robot rolls from support triangle to support triangle; the triangles tile the plane with side
``side`` (the edge of the gait's symmetric support polygon). A move is one gait primitive: it
visits ``rolls + 1`` triangles and sweeps a planar footprint, the convex hull of every vertex of
every knot (the gait's maximum extent), which must stay clear of all obstacles (axis-aligned
boxes, inflated by a clearance) and inside the grid's bounds.

Notation
--------
e1, e2       lattice vectors ``(side, 0)``, ``(side/2, side*sqrt(3)/2)``; vertex
             ``v(i, j) = i e1 + j e2``
Tri(i,j,0)   "up" triangle ``v(i,j), v(i+1,j), v(i,j+1)``
Tri(i,j,1)   "down" triangle ``v(i+1,j), v(i+1,j+1), v(i,j+1)``
g, h         A* cost so far (sum of primitive costs, eq. 2.30) and admissible heuristic
"""
from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field
from collections.abc import Iterable, Sequence
from typing import NamedTuple

import numpy as np

__all__ = ['Tri', 'TriangularGrid', 'MoveModel', 'PlanResult', 'astar', 'polygon_hits_box',
           'convex_hull', 'plot_search']


class Tri(NamedTuple):
    """Grid triangle: lattice cell ``(i, j)``, ``down`` = 0 (up triangle) or 1 (down triangle)."""

    i: int
    j: int
    down: int


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Convex hull (Andrew's monotone chain), counter-clockwise, shape (h, 2)."""
    P = np.unique(np.round(np.asarray(points, float), 12), axis=0)
    if len(P) <= 2:
        return P
    P = P[np.lexsort((P[:, 1], P[:, 0]))]

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in P:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in P[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def polygon_hits_box(poly: np.ndarray, box: Sequence[float], clearance: float = 0.0) -> bool:
    """Whether a convex polygon overlaps an axis-aligned box ``(xmin, ymin, xmax, ymax)`` grown by
    ``clearance`` (separating-axis test)."""
    poly = np.asarray(poly, float)
    x0, y0, x1, y1 = box
    x0, y0, x1, y1 = x0 - clearance, y0 - clearance, x1 + clearance, y1 + clearance
    if (poly[:, 0].max() < x0 or poly[:, 0].min() > x1 or poly[:, 1].max() < y0
        or poly[:, 1].min() > y1):
        return False
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    k = len(poly)
    for e in range(k):
        d = poly[(e + 1) % k] - poly[e]
        nrm = np.array([-d[1], d[0]])
        if not np.any(nrm):
            continue
        pp = poly @ nrm
        pc = corners @ nrm
        if pp.max() < pc.min() or pc.max() < pp.min():
            return False
    return True


class TriangularGrid:
    """Triangular grid of support polygons inside a rectangle, with box obstacles.

    Parameters
    ----------
    side : float
        Triangle side [m].
    bounds : (xmin, ymin, xmax, ymax)
        Region the robot (footprints) must stay in.
    obstacles : sequence of (xmin, ymin, xmax, ymax)
        Axis-aligned boxes (black boxes of fig. 2.9).
    clearance : float
        Added around obstacles (e.g. half the tube/actuator diameter) [m].
    origin : (x, y)
        Position of lattice vertex ``v(0, 0)``.
    """

    def __init__(self, side: float, bounds: Sequence[float],
                 obstacles: Iterable[Sequence[float]] = (),
                 clearance: float = 0.0, origin: Sequence[float] = (0.0, 0.0)):
        if not side > 0.0:
            raise ValueError(f'grid side must be positive (got {side})')
        b = [float(v) for v in bounds]
        if len(b) != 4 or b[2] <= b[0] or b[3] <= b[1]:
            raise ValueError('bounds must be (xmin, ymin, xmax, ymax) with xmax > xmin, ymax > '
                             f'ymin (got {bounds})')
        self.side = float(side)
        self.bounds = tuple(b)
        self.obstacles = [tuple(float(v) for v in o) for o in obstacles]
        for o in self.obstacles:
            if len(o) != 4 or o[2] < o[0] or o[3] < o[1]:
                raise ValueError(f'obstacle must be (xmin, ymin, xmax, ymax) (got {o})')
        self.clearance = float(clearance)
        self.origin = np.asarray(origin, float)
        self.e1 = np.array([self.side, 0.0])
        self.e2 = np.array([0.5 * self.side, 0.5 * math.sqrt(3.0) * self.side])

    @classmethod
    def aligned_with(cls, triangle: np.ndarray, bounds: Sequence[float], obstacles=(),
                     clearance: float = 0.0):
        """Grid whose lattice contains the given support triangle (e.g. a primitive's
        ``triangles[0]``, where the robot stands in its symmetric configuration)."""
        tri = np.asarray(triangle, float)
        side = float(np.linalg.norm(tri[1] - tri[0]))
        for a, b in ((0, 1), (1, 2), (2, 0)):
            ang = math.degrees(math.atan2(*(tri[b] - tri[a])[::-1])) % 60.0
            if min(ang, 60.0 - ang) > 1e-6:
                raise ValueError('triangle edges must run at multiples of 60 degrees to the x axis')
        return cls(side, bounds, obstacles, clearance, origin=tri[0])

    # geometry ------------------------------------------------------------------------------
    def vertex(self, i: int, j: int) -> np.ndarray:
        return self.origin + i * self.e1 + j * self.e2

    def corners(self, t: Tri) -> np.ndarray:
        """Corner positions, shape (3, 2)."""
        i, j, dn = t
        if dn:
            return np.array([self.vertex(i + 1, j), self.vertex(i + 1, j + 1),
                             self.vertex(i, j + 1)])
        return np.array([self.vertex(i, j), self.vertex(i + 1, j), self.vertex(i, j + 1)])

    def centroid(self, t: Tri) -> np.ndarray:
        return self.corners(t).mean(axis=0)

    def triangle_at(self, p: Sequence[float]) -> Tri:
        """Triangle containing the point ``p``."""
        q = np.asarray(p, float)[:2] - self.origin
        b = q[1] / self.e2[1]
        a = (q[0] - b * self.e2[0]) / self.side
        i, j = math.floor(a + 1e-12), math.floor(b + 1e-12)
        return Tri(i, j, int((a - i) + (b - j) > 1.0 + 1e-12))

    def neighbours(self, t: Tri) -> list[Tri]:
        """The three triangles sharing an edge with ``t``."""
        i, j, dn = t
        if dn:
            return [Tri(i, j, 0), Tri(i + 1, j, 0), Tri(i, j + 1, 0)]
        return [Tri(i, j, 1), Tri(i - 1, j, 1), Tri(i, j - 1, 1)]

    def inside(self, pts: np.ndarray) -> bool:
        x0, y0, x1, y1 = self.bounds
        pts = np.asarray(pts, float)
        return bool(np.all((pts[:, 0] >= x0 - 1e-9) & (pts[:, 0] <= x1 + 1e-9)
                           & (pts[:, 1] >= y0 - 1e-9) & (pts[:, 1] <= y1 + 1e-9)))

    def footprint_free(self, poly: np.ndarray) -> bool:
        """Polygon inside the bounds and clear of every obstacle."""
        return self.inside(poly) and not any(polygon_hits_box(poly, o, self.clearance)
                                             for o in self.obstacles)

    def triangle_free(self, t: Tri) -> bool:
        return self.footprint_free(self.corners(t))

    def triangles(self) -> list[Tri]:
        """All triangles inside the bounds."""
        x0, y0, x1, y1 = self.bounds
        jmax = int(math.ceil((y1 - self.origin[1]) / self.e2[1])) + 1
        jmin = int(math.floor((y0 - self.origin[1]) / self.e2[1])) - 1
        out = []
        for j in range(jmin, jmax + 1):
            shift = j * self.e2[0]
            imin = int(math.floor((x0 - self.origin[0] - shift) / self.side)) - 1
            imax = int(math.ceil((x1 - self.origin[0] - shift) / self.side)) + 1
            for i in range(imin, imax + 1):
                for dn in (0, 1):
                    t = Tri(i, j, dn)
                    if self.inside(self.corners(t)):
                        out.append(t)
        return out


def _iso_onto(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Planar isometry (2x3) mapping three points onto three congruent points."""
    P, Q = np.asarray(src, float), np.asarray(dst, float)
    pc, qc = P.mean(0), Q.mean(0)
    U, _, Vt = np.linalg.svd((P - pc).T @ (Q - qc))
    best = None
    for D in (np.diag([1.0, 1.0]), np.diag([1.0, -1.0])):
        R = Vt.T @ D @ U.T
        err = np.linalg.norm((P - pc) @ R.T - (Q - qc))
        if best is None or err < best[0]:
            best = (err, R)
    R = best[1]
    return np.hstack([R, (qc - R @ pc)[:, None]])


@dataclass
class MoveModel:
    """The moves a gait primitive offers on a grid.

    Attributes
    ----------
    triangles : ndarray, shape (rolls + 1, 3, 2)
        Support triangles the primitive visits, canonical frame.
    footprint : ndarray, shape (h, 2)
        Convex hull of every vertex of every knot, canonical frame (the gait's maximum extent).
    cost : float
        Cost of one move (eq. 2.30 of the primitive).
    name : str
    """

    triangles: np.ndarray
    footprint: np.ndarray
    cost: float
    name: str = 'gait'

    @classmethod
    def from_primitive(cls, prim) -> MoveModel:
        pts = np.asarray(prim.configurations, float)[:, :, :2].reshape(-1, 2)
        return cls(np.asarray(prim.triangles, float), convex_hull(pts), float(prim.cost), prim.name)

    @classmethod
    def single_roll(cls, side: float, cost: float = 1.0) -> MoveModel:
        """A bare one-roll move (footprint = the two triangles), e.g. for tests."""
        h = 0.5 * math.sqrt(3.0) * side
        t0 = np.array([[0.0, 0.0], [side, 0.0], [0.5 * side, h]])
        t1 = np.array([[side, 0.0], [0.5 * side, h], [1.5 * side, h]])
        return cls(np.stack([t0, t1]), convex_hull(np.vstack([t0, t1])), cost, 'single_roll')

    @property
    def rolls(self) -> int:
        return self.triangles.shape[0] - 1

    def moves(self, grid: TriangularGrid, t: Tri) -> list[tuple[tuple, np.ndarray]]:
        """Moves from triangle ``t``: list of (visited triangles, world footprint hull). Moves that
        visit the same triangles (mirror variants) are merged, their footprints united. Computed
        once per triangle orientation and translated along the lattice."""
        key = (grid.side, tuple(grid.origin), t.down)
        cache = self.__dict__.setdefault('_cache', {})
        if key not in cache:
            base = Tri(0, 0, t.down)
            o = grid.vertex(0, 0)
            cache[key] = [(tuple((v.i, v.j, v.down) for v in vis), fp - o)
                          for vis, fp in self._moves_exact(grid, base)]
        off = grid.vertex(t.i, t.j)
        return [(tuple(Tri(i + t.i, j + t.j, d) for i, j, d in vis), fp + off)
                for vis, fp in cache[key]]

    def _moves_exact(self, grid: TriangularGrid, t: Tri) -> list[tuple[tuple, np.ndarray]]:
        C = grid.corners(t)
        groups: dict[tuple, list] = {}
        for perm in ((0, 1, 2), (1, 2, 0), (2, 0, 1), (0, 2, 1), (2, 1, 0), (1, 0, 2)):
            A = _iso_onto(self.triangles[0], C[list(perm)])
            cen = self.triangles.mean(axis=1) @ A[:, :2].T + A[:, 2]
            vis = tuple(grid.triangle_at(c) for c in cen)
            if vis[0] != t:
                continue
            fp = self.footprint @ A[:, :2].T + A[:, 2]
            groups.setdefault(vis, []).append(fp)
        return [(vis, convex_hull(np.vstack(fps))) for vis, fps in groups.items()]

    def max_step(self) -> float:
        """Largest centroid displacement of one move (for the A* heuristic)."""
        c = self.triangles.mean(axis=1)
        return float(np.linalg.norm(c[-1] - c[0]))


@dataclass
class PlanResult:
    """Outcome of :func:`astar`.

    Attributes
    ----------
    found : bool
    path : list of Tri
        Every triangle the robot stands on, start first (intermediate triangles of multi-roll
        moves included).
    moves : list of tuple of Tri
        The triangles visited by each move.
    cost : float
        Sum of move costs.
    closed, open : list of Tri
        A*'s closed set and the open set left at termination (fig. 2.9).
    reason : str
        Why no path was found (empty when found).
    """

    found: bool
    path: list
    moves: list
    cost: float
    closed: list = field(default_factory=list)
    open: list = field(default_factory=list)
    reason: str = ''


def astar(grid: TriangularGrid, model: MoveModel, start: Tri, goal,
          max_expansions: int = 200000) -> PlanResult:
    """A* over support triangles with the moves of a gait primitive.

    Parameters
    ----------
    grid : TriangularGrid
    model : MoveModel
    start : Tri
        Triangle the robot stands on (symmetric configuration).
    goal : Tri, or iterable of Tri, or callable(Tri) -> bool
        Goal region.
    max_expansions : int

    Returns
    -------
    PlanResult
        ``found`` is False with a ``reason`` when the start is blocked or no collision-free sequence
        of moves reaches the goal (A* is complete on the finite grid).
    """
    if callable(goal):
        is_goal = goal
        goal_pts = None
    else:
        gs = {goal} if isinstance(goal, Tri) else set(goal)
        is_goal = gs.__contains__
        goal_pts = np.array([grid.centroid(g) for g in gs])
    if not grid.triangle_free(start):
        return PlanResult(False, [], [], math.inf,
                          reason=f'start triangle {tuple(start)} is blocked or outside the grid')
    step = max(model.max_step(), 1e-12)
    cost_per_m = model.cost / step

    def heur(t):
        if goal_pts is None:
            return 0.0
        d = float(np.min(np.linalg.norm(goal_pts - grid.centroid(t), axis=1)))
        return cost_per_m * max(d - 1e-9, 0.0)

    move_cache: dict = {}
    gbest = {start: 0.0}
    parent: dict = {start: None}
    heap = [(heur(start), 0.0, 0, start)]
    closed = set()
    counter = 1
    while heap:
        f, g, _, t = heapq.heappop(heap)
        if t in closed or g > gbest.get(t, math.inf) + 1e-12:
            continue
        if is_goal(t):
            moves = []
            node = t
            while parent[node] is not None:
                prev, vis = parent[node]
                moves.append(vis)
                node = prev
            moves.reverse()
            path = [start] + [v for vis in moves for v in vis[1:]]
            open_set = [e[3] for e in heap if e[3] not in closed and e[3] != t]
            return PlanResult(True, path, moves, g, sorted(closed), sorted(set(open_set)))
        closed.add(t)
        if len(closed) > max_expansions:
            break
        if t not in move_cache:
            move_cache[t] = [(vis, grid.footprint_free(fp)) for vis, fp in model.moves(grid, t)]
        for vis, ok in move_cache[t]:
            if not ok:
                continue
            nxt = vis[-1]
            if nxt in closed:
                continue
            ng = g + model.cost
            if ng < gbest.get(nxt, math.inf) - 1e-12:
                gbest[nxt] = ng
                parent[nxt] = (t, vis)
                heapq.heappush(heap, (ng + heur(nxt), ng, counter, nxt))
                counter += 1
    return PlanResult(False, [], [], math.inf, sorted(closed), [],
                      reason='no collision-free sequence of support polygons reaches the goal')


def plot_search(grid: TriangularGrid, result: PlanResult, path_png, start: Tri | None = None,
                goal=None, title: str = '') -> None:
    """Fig. 2.9: obstacles (black), closed set (red), open set (green), path (blue)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon, Rectangle

    fig, ax = plt.subplots(figsize=(7, 7))
    for t in grid.triangles():
        ax.add_patch(Polygon(grid.corners(t), closed=True, fill=False, lw=0.3, ec='0.75'))
    for t in result.closed:
        ax.add_patch(Polygon(grid.corners(t), closed=True, fc=(0.9, 0.3, 0.3, 0.55), ec='0.5',
                             lw=0.3))
    for t in result.open:
        ax.add_patch(Polygon(grid.corners(t), closed=True, fc=(0.3, 0.8, 0.3, 0.55), ec='0.5',
                             lw=0.3))
    for o in grid.obstacles:
        ax.add_patch(Rectangle((o[0], o[1]), o[2] - o[0], o[3] - o[1], fc='k'))
    if result.path:
        c = np.array([grid.centroid(t) for t in result.path])
        ax.plot(c[:, 0], c[:, 1], '-o', color='tab:blue', ms=3, lw=1.5,
                label=f'path, cost {result.cost:.3f}')
    if start is not None:
        ax.add_patch(Polygon(grid.corners(start), closed=True, fc='tab:blue', alpha=0.8))
    if goal is not None and isinstance(goal, Tri):
        ax.add_patch(Polygon(grid.corners(goal), closed=True, fc='gold', alpha=0.9))
    x0, y0, x1, y1 = grid.bounds
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect('equal')
    ax.set_title(title or 'A* over support polygons (red: closed, green: open)')
    if result.path:
        ax.legend(loc='upper right', fontsize=8)
    fig.tight_layout()
    fig.savefig(path_png, dpi=120)
    plt.close(fig)
