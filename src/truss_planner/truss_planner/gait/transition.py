"""Transition from an arbitrary configuration into the gait's start pose (sec. 2.7.1).

"A path between the initial configuration and the symmetric configuration must be computed and
executed": the start pose is placed on the robot's current feet (over the graph automorphisms),
then the same NLP machinery as the gait primitives moves the robot into it without a tip.

Notation
--------
x            current configuration, ``(n, 3)``, feet on z = 0
x0           the primitive's symmetric start configuration (canonical)
G, pi        start pose placed on the feet: robot vertex i goes to ``G(x0[pi[i]])``, with ``pi``
             a graph automorphism (maps the edge set, and the tubes, onto themselves)
K            knots of the transition (knot 0 = x, knot K-1 = the start pose)
d_move       node move bound between consecutive knots (eq. 2.27)
J            cost of eq. 2.30 along the transition
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from collections.abc import Callable, Sequence

import numpy as np

from truss_kinematics.model import Robot

from .common import GaitError, _tube_edges, _tube_lengths
from .isometry import apply_iso2, iso2
from .nlp import PrimitiveNLP
from .primitive import GaitPrimitive
from .rolls import GridState
from .sl1qp import solve_sl1qp

__all__ = ['Transition', 'place_start_pose', 'transition_primitive', 'start_transition',
           'prepend_transition']


@dataclass
class Transition:
    """A path from the robot's current configuration into the primitive's start pose on the same
    support (sec. 2.7.1: "a path between the initial configuration and the symmetric configuration
    must be computed and executed").

    Attributes
    ----------
    configurations : ndarray, shape (K, n, 3)
        Knots in robot labels and world coordinates; knot 0 is the current configuration, knot
        K-1 the start pose ``state.positions(x0)``.
    support : ndarray of int, shape (K, 3)
        The feet (the same at every knot: no tip).
    state : GridState
        The symmetric state reached (robot vertex i plays the canonical role ``state.pi[i]``).
    cost : float
        Eq. 2.30 along the transition.
    info : dict
        Solver status, iterations, time, max violation, knots, start distance.
    """

    configurations: np.ndarray
    support: np.ndarray
    state: GridState
    cost: float
    info: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return (bool(self.info.get('converged')) and float(self.info.get('max_violation', np.inf))
                <= 1e-6)


def _automorphisms(edges: np.ndarray, n: int,
                   tubes: Sequence[Sequence[int]] = ()) -> list[np.ndarray]:
    """Vertex permutations ``p`` that map the edge set onto itself (and tubes onto tubes), in
    lexicographic order.

    Backtracking over the vertices in breadth-first order: vertex ``v`` may go to ``w`` only if
    their degrees match and, for every vertex ``u`` placed before, ``u ~ v`` exactly when
    ``p[u] ~ w``. A complete assignment then preserves adjacency both ways, so it is an
    automorphism (120 of the icosahedron's 12! orderings; the enumeration of all permutations it
    replaces never finished on a 12-vertex robot).
    """
    adj = [set() for _ in range(n)]
    for a, b in np.asarray(edges, dtype=int).reshape(-1, 2):
        adj[int(a)].add(int(b))
        adj[int(b)].add(int(a))
    deg = [len(s) for s in adj]
    order: list[int] = []
    seen = [False] * n
    for root in range(n):                                 # every component, breadth first
        if seen[root]:
            continue
        seen[root] = True
        queue = [root]
        while queue:
            v = queue.pop(0)
            order.append(v)
            for u in sorted(adj[v]):
                if not seen[u]:
                    seen[u] = True
                    queue.append(u)
    tube_sets = {frozenset(frozenset(map(int, edges[k])) for k in t) for t in tubes}
    p = [-1] * n
    used = [False] * n
    out: list[np.ndarray] = []

    def extend(k: int) -> None:
        if k == n:
            q = np.array(p)
            if tube_sets and {frozenset(frozenset((int(q[edges[j][0]]), int(q[edges[j][1]])))
                                        for j in t)
                              for t in tubes} != tube_sets:
                return
            out.append(q)
            return
        v = order[k]
        for w in range(n):
            if used[w] or deg[w] != deg[v]:
                continue
            if any((u in adj[v]) != (p[u] in adj[w]) for u in order[:k]):
                continue
            p[v], used[w] = w, True
            extend(k + 1)
            p[v], used[w] = -1, False

    extend(0)
    out.sort(key=lambda q: tuple(q))
    return out


def place_start_pose(prim: GaitPrimitive, x: np.ndarray, support: Sequence[int],
                     tubes: Sequence[Sequence[int]] | None = None, tol: float = 1e-6):
    """The primitive's start pose placed on the robot's current support.

    The feet cannot slide, so the pose must put canonical support roles onto the current feet: over
    the graph automorphisms ``pi`` that map the feet onto the canonical support (and tubes onto
    tubes), the planar isometry ``G`` carries ``x0[pi[feet]]`` onto the feet; the candidate whose
    edge lengths are closest to the current ones (eq. 2.30 measure) is returned.

    Parameters
    ----------
    prim : GaitPrimitive
    x : ndarray, shape (n, 3)
        Current configuration (feet on z = 0).
    support : sequence of 3 int
        Current feet (robot vertices).
    tubes : sequence of sequence of int, optional
        Edge ids of each tube (default ``prim.tubes``).
    tol : float
        Congruence tolerance of the feet triangle against the gait's support triangle [m].

    Returns
    -------
    state : GridState
    target : ndarray, shape (n, 3)
        ``state.positions(prim.x0)``.
    distance : float
        Largest vertex distance between ``x`` and ``target`` [m].

    Raises
    ------
    GaitError
        When the feet do not form the gait's support triangle or no automorphism fits.
    """
    x = np.asarray(x, float)
    tol = max(float(tol), 1e-6)
    n = prim.x0.shape[0]
    if x.shape != (n, 3) or not np.all(np.isfinite(x)):
        raise GaitError(f'configuration: expected a finite ({n}, 3) array, got shape {x.shape}')
    feet = [int(v) for v in support]
    if len(set(feet)) != 3 or min(feet) < 0 or max(feet) >= n:
        raise GaitError(f'support: expected 3 distinct vertices < {n}, got {list(support)}')
    if np.max(np.abs(x[feet, 2])) > tol:
        raise GaitError(f'support: feet {feet} are not on the ground (z = {x[feet, 2].tolist()})')
    tri = prim.triangles[0]
    side = np.sort(np.linalg.norm(tri - np.roll(tri, 1, axis=0), axis=1))
    have = np.sort(np.linalg.norm(x[feet, :2] - np.roll(x[feet, :2], 1, axis=0), axis=1))
    if np.max(np.abs(side - have)) > tol:
        raise GaitError(f'support: the feet triangle (sides {np.round(have, 6).tolist()}) is not '
                        f'the gait {prim.name!r} support triangle (sides '
                        f'{np.round(side, 6).tolist()})')
    canon = set(int(v) for v in prim.support[0])
    tubes = prim.tubes if tubes is None else tubes
    L = np.linalg.norm(x[prim.edges[:, 0]] - x[prim.edges[:, 1]], axis=1)
    best = None
    for p in _automorphisms(prim.edges, n, tubes):
        if {int(p[f]) for f in feet} != canon:
            continue
        try:
            G = iso2(prim.x0[p[feet], :2], x[feet, :2], tol=2.0 * tol)
        except GaitError:
            continue
        target = apply_iso2(G, prim.x0[p])
        target[feet] = x[feet]                          # exactly the feet (within tol anyway)
        Lt = np.linalg.norm(target[prim.edges[:, 0]] - target[prim.edges[:, 1]], axis=1)
        score = float(np.sum((Lt - L) ** 2))
        if best is None or score < best[0] - 1e-12:
            best = (score, GridState(G, p.copy()), target)
    if best is None:
        raise GaitError(f'no relabelling of gait {prim.name!r} puts its start pose on the '
                        f'feet {feet}')
    _, state, target = best
    return state, target, float(np.max(np.linalg.norm(target - x, axis=1)))


def transition_primitive(prim: GaitPrimitive, robot: Robot, x: np.ndarray, support: Sequence[int],
                         knots: int | None = None, progress: Callable[[str], None] | None = None,
                         max_iter: int = 300) -> Transition:
    """Transition primitive: from the current configuration to the gait's start pose, no tip.

    The same NLP machinery as the gait primitives (:class:`~truss_planner.gait.nlp.PrimitiveNLP`):
    knot 0 fixed to ``x``, the last knot fixed to the start pose placed on the current support
    (:func:`place_start_pose`), the feet held on the ground at every knot (2.31), and every limit of
    the robot at every knot in between (lengths 2.11, collision 2.12, angle 2.14, rigidity 2.17
    when the gait enforces it, ground 2.25, centre of mass inside the support 2.32, tube lengths,
    node move bound 2.27 between consecutive knots); cost eq. 2.30.

    Parameters
    ----------
    prim : GaitPrimitive
    robot : Robot
        Edges, tubes, masses and limits (edges must be the primitive's).
    x : ndarray, shape (n, 3)
        Current configuration (assumed feasible).
    support : sequence of 3 int
        Current feet.
    knots : int, optional
        Knot intervals (default: enough for the node move bound, at least 8).
    progress : callable(str), optional
    max_iter : int

    Returns
    -------
    Transition
        ``ok`` tells whether the solver converged to a feasible path.
    """
    t0 = time.perf_counter()
    if not np.array_equal(np.asarray(robot.edges), prim.edges):
        raise GaitError(f'robot {robot.name!r} and gait {prim.name!r} have different edges')
    x = np.asarray(x, float)
    feet = tuple(int(v) for v in support)
    state, target, dist = place_start_pose(prim, x, feet, [list(t.edge_ids) for t in robot.tubes])
    move = float(prim.info.get('move_max', robot.limits.move_max))
    rigid = bool(prim.info.get('rigidity', True))
    N = int(knots) if knots is not None else max(8, int(math.ceil(1.5 * dist / move)))
    if N < 2:
        raise GaitError(f'knots: expected >= 2 intervals, got {N}')
    K = N + 1
    w = np.linspace(0.0, 1.0, K)[:, None, None]
    guess = (1.0 - w) * x[None] + w * target[None]
    tri = x[list(feet), :2]
    nlp = PrimitiveNLP(robot.edges, robot.mass, robot.limits, K, [feet] * K, [tri] * K,
                       {0: x, K - 1: target}, guess, [], _tube_edges(robot), _tube_lengths(robot),
                       rigidity=rigid, move_max=move, tip_c=1.0)
    res = solve_sl1qp(nlp, max_iter=max_iter, progress=progress)
    X = nlp.x_of(res.z)
    cost, viol, status, conv, it = (res.cost, res.max_violation, res.status, res.converged,
                                    res.iterations)
    return Transition(configurations=X, support=np.array([feet] * K, dtype=np.int64), state=state,
                      cost=float(cost),
                      info={'status': status, 'converged': bool(conv), 'max_violation': float(viol),
                            'iterations': int(it), 'knots': K, 'start_distance': dist,
                            'time_s': float(time.perf_counter() - t0)})


def start_transition(prim: GaitPrimitive, robot: Robot, x: np.ndarray, support: Sequence[int],
                     grid=None,
                     tol: float = 1e-2, progress: Callable[[str], None] | None = None):
    """What the robot must do before the first roll of a gait, from its measured state.

    Parameters
    ----------
    prim : GaitPrimitive
    robot : Robot
    x : ndarray, shape (n, 3)
    support : sequence of 3 int
    grid : truss_planner.grid.TriangularGrid, optional
        When given, the feet must sit on the corners of one of its triangles.
    tol : float
        Largest vertex distance [m] from the start pose that counts as being in it. The feet
        triangle may differ from the gait's by as much (and the feet from the grid corners by
        ``max(tol, 1e-3 side)``): a robot that settled a millimetre away from the pose is in it,
        and its schedule starts from this placement (:func:`apply_primitive` accepts it).
        (The demo's collective is usually just outside: with the simulator's sliding feet its feet
        are about 1 cm off the grid corners by the first plan, and the planner node then assumes
        the start pose; some runs settle within ``tol`` and plan from the placement.)
        A transition keeps the feet where they are, so it needs feet congruent to the gait's
        triangle within 1e-6 m (:func:`transition_primitive` raises GaitError otherwise).

    Returns
    -------
    state : GridState
        The symmetric state the gait starts from.
    transition : Transition or None
        None when the robot is already within ``tol`` of the start pose.
    triangle : grid.Tri or None
        The grid triangle under the feet (None without ``grid``).

    Raises
    ------
    GaitError
        Feet not on the gait's support triangle / the grid, or no feasible transition found.
    """
    state, target, dist = place_start_pose(prim, x, support,
                                           [list(t.edge_ids) for t in robot.tubes],
                                           tol=tol)
    tri = None
    if grid is not None:
        feet = np.asarray(x, float)[list(support), :2]
        tri = grid.triangle_at(feet.mean(axis=0))
        corners = grid.corners(tri)
        dmin = np.min(np.linalg.norm(feet[:, None, :] - corners[None, :, :], axis=2), axis=1)
        if np.max(dmin) > max(1e-3 * max(1.0, grid.side), float(tol)):
            raise GaitError(f'support: the feet {list(support)} are not on the corners of a grid '
                            f'triangle (off by {np.max(dmin):.4f} m)')
    if dist <= tol:
        return state, None, tri
    tr = transition_primitive(prim, robot, x, support, progress=progress)
    if not tr.ok:
        raise GaitError(f'no feasible transition into the start pose of {prim.name!r}: '
                        f'{tr.info["status"]}, violation {tr.info["max_violation"]:.2e}')
    return tr.state, tr, tri


def prepend_transition(plan, tr: Transition, period: float):
    """A gait plan (``truss_planner.session.GaitPlan``) preceded by a transition: knots, times,
    supports and tip knots joined (the plan's first knot is the transition's last)."""
    from dataclasses import replace as _replace
    X = np.asarray(plan.configurations, float)
    if not np.allclose(X[0], tr.configurations[-1], atol=1e-6):
        raise GaitError('the gait plan does not start where the transition ends')
    off = tr.configurations.shape[0] - 1
    Xc = np.concatenate([tr.configurations, X[1:]])
    S = np.concatenate([tr.support, np.asarray(plan.support)[1:]])
    return _replace(plan, configurations=Xc, times=np.arange(Xc.shape[0]) * float(period),
                    support=S,
                    tip_knots=[int(k) + off for k in plan.tip_knots],
                    cost=float(plan.cost) + tr.cost)
