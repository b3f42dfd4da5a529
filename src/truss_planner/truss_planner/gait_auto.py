"""The rolling primitive of any robot file (sec. 2.7): its roll and node correspondence, derived.

A library gait spec (:func:`truss_planner.gait.gait_specs`) states by hand which vertex lands and
how the roles of the vertices change in one roll. :func:`derive_spec` finds both from the robot
file alone:

1. the start pose ``x0`` is the file's nodes on their support ``(a, b, c)`` (z = 0);
2. for each support edge ``(b, c)`` and each face ``(b, c, s)`` on it (``s`` joined to ``b`` and
   ``c``), roll ``x0`` rigidly about the line ``bc`` until ``s`` touches the ground on the far
   side: ``Y = Rot_bc(x0)``. The roll is *symmetric* when ``Y`` is the start pose again up to a
   relabelling, ``Y[i] = Refl_bc(x0[sigma[i]])`` (``Refl_bc``: reflection across the line ``bc``
   on the ground, fig. 2.7), with ``sigma`` a graph automorphism (edges onto edges). Then
   ``sigma`` is the one-roll node correspondence of :class:`~truss_planner.gait.GaitSpec`;
   ``sigma`` fixes ``b`` and ``c`` and maps the landing vertex ``s`` onto ``a``;
3. the planner places the primitive on the equilateral triangle grid in all six ways (sec. 2.7.3),
   so the support triangle must be equilateral and ``x0`` must have its symmetry: each of the six
   isometries of the triangle maps ``x0`` onto itself with a relabelling that keeps the edges
   (and tubes);
4. isoperimetric robots keep their tubes: a primitive must end with tubes on tubes (tube ``t``
   plays tube ``pi(t)``, of the same length), so it chains rolls along the straight strip until
   the composed correspondence ``pi`` does (the octahedron: tube face -> gap face -> tube face,
   two rolls, fig. 3.9C).

A robot without a symmetric roll (an irregular truss) has no rolling primitive in the sense of
sec. 2.7: :class:`AutoGaitError` says why in one line.

Notation
--------
x0          start pose, ``(n, 3)``, support ``(a, b, c)`` on z = 0; the roll is over ``(b, c)``
s           landing vertex: third vertex of the face ``(b, c, s)`` that lands
sigma       one-roll correspondence, ``X^N[i] = Refl_bc(x0[sigma[i]])``
pi          correspondence of the whole primitive (``node_correspondence``, ``rolls`` rolls)
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace
from collections.abc import Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from truss_kinematics.constraints import constraints
from truss_kinematics.model import Robot

from .gait import (KNOTS_PER_ROLL, GaitError, GaitPrimitive, GaitSpec, apply_iso2, iso2,
                   reflection_across)
from .gait.rolls import _roll_sequence

__all__ = ['AutoGaitError', 'RollDerivation', 'rigid_roll', 'roll_correspondence',
           'support_symmetries', 'derive_spec', 'knot_violations', 'tip_landings', 'MAX_ROLLS']

#: Most rolls chained to bring the tubes back onto tubes (isoperimetric robots).
MAX_ROLLS = 4


class AutoGaitError(GaitError):
    """The robot has no rolling primitive; the message says why (one line)."""


@dataclass
class RollDerivation:
    """A derived rolling primitive specification and how it was found.

    Attributes
    ----------
    spec : GaitSpec
        Ready for :func:`truss_planner.gait.optimise_primitive`; ``spec.robot.support`` is
        ``(a, b, c)`` with the roll over ``(b, c)`` (the file's support, possibly reordered).
    edge : tuple of int
        Pivot feet ``(b, c)``.
    landing : int
        Landing vertex ``s``.
    sigma : ndarray of int, shape (n,)
        One-roll correspondence.
    correspondence : ndarray of int, shape (n,)
        Correspondence of the whole primitive (``rolls`` rolls).
    symmetries : list of ndarray of int
        Relabellings of ``x0`` by the six isometries of its support triangle.
    scale : float
        Factor applied to the file's nodes (1, or 1 / longest edge with ``unit_edges``).
    """

    spec: GaitSpec
    edge: tuple
    landing: int
    sigma: np.ndarray
    correspondence: np.ndarray
    symmetries: list = field(default_factory=list)
    scale: float = 1.0

    def summary(self) -> str:
        """One line: roll, landing, correspondences, rolls."""
        a, b, c = self.spec.support
        return (f'roll over support edge ({b}, {c}) of ({a}, {b}, {c}) onto face ({b}, {c}, '
                f'{self.landing}); one-roll correspondence sigma = {self.sigma.tolist()}; '
                f'{self.spec.rolls} roll(s), end correspondence {self.correspondence.tolist()}; '
                f'rigidity (2.17) {"on" if self.spec.rigidity else "off (Theorem 2)"}')


def _edge_set(edges) -> set:
    return {frozenset((int(i), int(j))) for i, j in edges}


def _tube_sets(robot: Robot) -> list:
    return [frozenset(_edge_set(robot.edges[list(t.edge_ids)])) for t in robot.tubes]


def _keeps_edges(robot: Robot, p: np.ndarray) -> bool:
    """``p`` is a graph automorphism (maps the edges onto the edges)."""
    return _edge_set(p[robot.edges]) == _edge_set(robot.edges)


def _keeps_structure(robot: Robot, p: np.ndarray) -> bool:
    """``p`` maps edges onto edges and tubes onto tubes of the same length."""
    if not _keeps_edges(robot, p):
        return False
    if not robot.tubes:
        return True
    tubes = _tube_sets(robot)
    length_of = {ts: float(t.length) for ts, t in zip(tubes, robot.tubes)}
    for ts, t in zip(tubes, robot.tubes):
        img = frozenset(frozenset((int(p[i]), int(p[j]))) for i, j in (tuple(e) for e in ts))
        if img not in length_of:
            return False
        if abs(length_of[img] - float(t.length)) > 1e-6 * max(1.0, float(t.length)):
            return False
    return True


def _no_turning_face(robot: Robot) -> str:
    """'' when some triangle of the graph has three vertices of one degree; else why no start
    pose can have the six symmetries the grid needs (a relabelling turning a support triangle by
    120 deg is a graph automorphism, which keeps degrees)."""
    deg = np.bincount(robot.edges.reshape(-1), minlength=robot.n)
    E = _edge_set(robot.edges)
    kinds = set()
    for i, j in (tuple(int(v) for v in e) for e in robot.edges):
        for k in range(max(i, j) + 1, robot.n):
            if frozenset((i, k)) in E and frozenset((j, k)) in E:
                d = tuple(sorted((int(deg[i]), int(deg[j]), int(deg[k]))))
                if d[0] == d[2]:
                    return ''
                kinds.add(d)
    if not kinds:
        return ''
    return ('; nor can any other shape of it stand on one: every triangle of its graph joins '
            'vertices of different degrees (' + ', '.join(str(list(d)) for d in sorted(kinds))
            + '), so no relabelling turns a support triangle by 120 deg, and the grid places a '
            'primitive over every edge of the triangle')


def _tol(x: np.ndarray) -> float:
    """Geometric tolerance of the symmetry tests (as :func:`truss_planner.gait._match`)."""
    return 1e-6 * max(1.0, float(np.abs(x).max()))


def rigid_roll(x: np.ndarray, a: int, b: int, c: int, s: int) -> np.ndarray:
    """Rotate ``x`` about the ground line ``bc`` until ``s`` touches z = 0 away from ``a``.

    In the plane normal to ``bc`` each vertex has an angle ``theta_i`` from the outward ground
    direction (``a`` at pi); the roll turns every vertex by ``-theta_s``.

    Parameters
    ----------
    x : ndarray, shape (n, 3)
        Pose with ``a, b, c`` on z = 0.
    a, b, c, s : int

    Returns
    -------
    ndarray, shape (n, 3)
        The rolled pose (``b``, ``c`` unmoved, ``s`` on z = 0).
    """
    x = np.asarray(x, float)
    pb = x[b]
    u = x[c] - pb
    u /= np.linalg.norm(u)
    n_in = x[a] - pb
    n_in = n_in - u * (n_in @ u)
    n_in[2] = 0.0
    n_out = -n_in / np.linalg.norm(n_in)
    ez = np.array([0.0, 0.0, 1.0])
    w = x - pb
    t, al, be = w @ u, w @ n_out, w @ ez
    th = float(np.arctan2(be[s], al[s]))
    co, si = np.cos(th), np.sin(th)
    al2, be2 = co * al + si * be, -si * al + co * be
    return pb + np.outer(t, u) + np.outer(al2, n_out) + np.outer(be2, ez)


def roll_correspondence(robot: Robot, x: np.ndarray, a: int, b: int, c: int, s: int
                        ) -> tuple[np.ndarray | None, float, str]:
    """The one-roll correspondence of the rigid roll over ``(b, c)`` onto face ``(b, c, s)``.

    Returns
    -------
    sigma : ndarray of int, shape (n,), or None
        ``Y[i] = Refl_bc(x[sigma[i]])`` for the rolled pose ``Y`` (None when the roll is not
        symmetric).
    offset : float
        Largest vertex distance of the best relabelling [m] (0 for a symmetric roll).
    why : str
        Empty, or why the roll is not symmetric.
    """
    tol = _tol(x)
    Y = rigid_roll(x, a, b, c, s)
    if Y[:, 2].min() < -tol:
        v = int(np.argmin(Y[:, 2]))
        return None, float('inf'), (f'face ({b}, {c}, {s}) is not on the outside: vertex {v} '
                                    f'would go {-Y[v, 2]:.3f} m below the ground')
    R = apply_iso2(reflection_across(x[b], x[c]), x)
    D = np.linalg.norm(Y[:, None, :] - R[None, :, :], axis=2)
    rows, cols = linear_sum_assignment(D)
    sigma = np.empty(len(x), dtype=np.int64)
    sigma[rows] = cols
    off = float(D[rows, cols].max())
    if off > tol:
        return None, off, f'the rolled pose is not the start pose (vertices off by {off:.3g} m)'
    if not _keeps_edges(robot, sigma):            # tubes: after the whole primitive only
        return None, off, 'the relabelling of the rolled pose maps edges onto non-edges'
    if sigma[s] != a or sigma[b] != b or sigma[c] != c:
        return None, off, f'vertex {s} does not land where vertex {a} stood'
    return sigma, off, ''


def support_symmetries(robot: Robot, x: np.ndarray, support: Sequence[int]) -> list[np.ndarray]:
    """Relabellings ``p`` with ``x[i] = d(x[p[i]])`` for the isometries ``d`` of the support
    triangle onto itself that keep edges (and tubes), identity first.

    Parameters
    ----------
    robot : Robot
    x : ndarray, shape (n, 3)
    support : sequence of 3 int

    Returns
    -------
    list of ndarray of int, shape (n,)
    """
    tol = _tol(x)
    tri = x[list(support), :2]
    out = []
    for perm in itertools.permutations(range(3)):
        try:
            d = iso2(tri, tri[list(perm)])
        except GaitError:
            continue
        D = np.linalg.norm(x[:, None, :] - apply_iso2(d, x)[None, :, :], axis=2)
        rows, cols = linear_sum_assignment(D)
        if D[rows, cols].max() > tol:
            continue
        p = np.empty(len(x), dtype=np.int64)
        p[rows] = cols
        if _keeps_structure(robot, p):
            out.append(p)
    return out


def _ground_pose(robot: Robot) -> np.ndarray:
    """The file's nodes, checked to stand on their support (feet on z = 0, the rest above)."""
    x = np.asarray(robot.x0, float)
    tol = _tol(x)
    feet = list(robot.support)
    if np.max(np.abs(x[feet, 2])) > tol:
        raise AutoGaitError(f'{robot.name}: the support feet {feet} are not on the ground '
                            f'(z = {np.round(x[feet, 2], 6).tolist()})')
    if x[:, 2].min() < -tol:
        v = int(np.argmin(x[:, 2]))
        raise AutoGaitError(f'{robot.name}: vertex {v} is below the ground (z = {x[v, 2]:.4g})')
    return x


def _com_margin(robot: Robot, x: np.ndarray, support: Sequence[int]) -> float:
    """Signed distance of the centre of mass inside the support triangle [m] (> 0: inside)."""
    com = (robot.mass / robot.mass.sum()) @ x
    tri = x[list(support), :2]
    d = []
    for k in range(3):
        p, q, r = tri[k], tri[(k + 1) % 3], tri[(k + 2) % 3]
        e = q - p
        nrm = np.array([-e[1], e[0]]) / np.linalg.norm(e)
        if nrm @ (r - p) < 0:
            nrm = -nrm
        d.append(float(nrm @ (com[:2] - p)))
    return min(d)


def _knots_per_roll(robot: Robot, x: np.ndarray, support: Sequence[int], move_max: float) -> int:
    """Knot intervals per roll: 40 (sec. 2.7.2), more for a large robot.

    Before the tip the feet stay, so the centre of mass moves at most ``d_move`` times the free
    vertices' mass share per knot; it must reach the tipping edge ``(b, c)`` by the tipping knot
    ``j* = N / 2``. With a margin of 1.5 (the library octahedron has 1.5):
    ``N >= 2 * 1.5 * d / (d_move w_free)``, ``d`` the centre of mass's horizontal distance to the
    edge.
    """
    a, b, c = support
    w = robot.mass / robot.mass.sum()
    com = w @ x
    e = x[c, :2] - x[b, :2]
    nrm = np.array([-e[1], e[0]]) / np.linalg.norm(e)
    d = abs(float(nrm @ (com[:2] - x[b, :2])))
    free = 1.0 - float(w[list(support)].sum())
    half = int(np.ceil(1.5 * d / (move_max * max(free, 1e-9)) - 1e-9))
    return max(KNOTS_PER_ROLL, 2 * half)


def derive_spec(robot: Robot, name: str | None = None, unit_edges: bool = False,
                max_rolls: int = MAX_ROLLS, knots_per_roll: int | None = None) -> RollDerivation:
    """Derive the rolling primitive's spec of a robot (module docstring).

    Parameters
    ----------
    robot : Robot
        A validated 3D robot (:func:`truss_kinematics.model.load_robot`).
    name : str, optional
        Gait name (default ``<robot>_roll``).
    unit_edges : bool
        Scale the start pose so its longest edge is 1 (the normalisation of the library LAR gaits,
        sec. 2.7.1); default: the file's size, so the gait fits the robot as it stands.
    max_rolls : int
        Most rolls chained until the tubes land on tubes (isoperimetric robots).
    knots_per_roll : int, optional
        Knot intervals per roll (even; default 40, more for a large robot: :func:`_knots_per_roll`).

    Returns
    -------
    RollDerivation

    Raises
    ------
    AutoGaitError
        No symmetric roll, a support triangle the grid cannot tile, a start pose without the
        triangle's symmetry or infeasible, or tubes that never land on tubes.
    """
    nm = robot.name
    if robot.dim != 3:
        raise AutoGaitError(f'{nm}: a {robot.dim}D robot does not roll (gait primitives of sec. '
                            '2.7 are for 3D robots standing on a support triangle)')
    x = _ground_pose(robot)
    scale = 1.0
    if unit_edges:
        L = np.linalg.norm(x[robot.edges[:, 0]] - x[robot.edges[:, 1]], axis=1)
        scale = 1.0 / float(L.max())
        x = x * scale
    E = _edge_set(robot.edges)
    a0, b0, c0 = robot.support
    found = None
    tried = []
    for a, b, c in ((a0, b0, c0), (b0, c0, a0), (c0, a0, b0)):
        for s in range(robot.n):
            if s in (a, b, c) or frozenset((b, s)) not in E or frozenset((c, s)) not in E:
                continue
            sigma, off, why = roll_correspondence(robot, x, a, b, c, s)
            if sigma is not None:
                found = (a, b, c, s, sigma)
                break
            tried.append((off, b, c, s, why))
        if found:
            break
    if found is None:
        if not tried:
            raise AutoGaitError(f'{nm}: no symmetric roll: no support edge of '
                                f'{list(robot.support)} lies on another face (a third vertex '
                                'joined to both ends)')
        off, b, c, s, why = min(tried, key=lambda t: t[0])
        raise AutoGaitError(f'{nm}: no symmetric roll: rolling the start pose over a support edge '
                            'onto an adjacent face never gives the start pose again up to a '
                            f'relabelling that keeps the edges (closest: edge ({b}, {c}) onto face '
                            f'({b}, {c}, {s}): {why})')
    a, b, c, s, sigma = found
    tri = x[[a, b, c], :2]
    sides = np.linalg.norm(tri - np.roll(tri, 1, axis=0), axis=1)
    if sides.max() - sides.min() > _tol(x):
        raise AutoGaitError(f'{nm}: the support triangle ({a}, {b}, {c}) is not equilateral (sides '
                            f'{np.round(sides, 6).tolist()} m): the gait grid of sec. 2.7.3 tiles '
                            'the ground with equilateral triangles' + _no_turning_face(robot))
    syms = support_symmetries(robot, x, (a, b, c))
    if len(syms) < 6:
        raise AutoGaitError(f'{nm}: the start pose has {len(syms)} of the 6 symmetries of its '
                            'support triangle (rotations and mirrors keeping edges and tubes): '
                            'the grid planner places a primitive over every edge both ways '
                            '(sec. 2.7.3)')
    rigidity = not (len(E) == robot.n * (robot.n - 1) // 2 and robot.n >= 5)
    sup_robot = robot if tuple(robot.support) == (a, b, c) else replace(robot, support=(a, b, c))
    base = GaitSpec(name or f'{nm}_roll', sup_robot, x, sigma, rolls=1, rigidity=rigidity,
                    move_max=float(robot.limits.move_max))
    viol = [v for v in _start_violations(base)]
    if viol:
        raise AutoGaitError(f'{nm}: the start pose is infeasible: {viol[0]} (trussbot inspect '
                            'lists every violation)')
    margin = _com_margin(robot, x, (a, b, c))
    if margin <= 0.0:
        raise AutoGaitError(f'{nm}: the start pose tips over: its centre of mass lies '
                            f'{-margin:.3g} m outside the support triangle (eq. 2.32)')
    for rolls in range(1, max(1, int(max_rolls)) + 1):
        spec = replace(base, rolls=rolls)
        try:
            _, end = _roll_sequence(spec, rolls)
        except GaitError as exc:
            raise AutoGaitError(f'{nm}: roll {rolls} of the straight strip fails: {exc}') from None
        if _keeps_structure(robot, end.pi):
            break
    else:
        raise AutoGaitError(f'{nm}: after {max_rolls} rolls along the strip the tubes still do not '
                            'land on tubes of the same length, so tube lengths cannot be kept')
    if knots_per_roll is None:
        knots_per_roll = _knots_per_roll(robot, x, (a, b, c), spec.move_max)
    if int(knots_per_roll) < 4 or int(knots_per_roll) % 2:
        raise AutoGaitError(f'{nm}: knots per roll: expected an even number >= 4, got '
                            f'{knots_per_roll}')
    spec = replace(spec, knots_per_roll=int(knots_per_roll))
    kind = 'isoperimetric' if robot.is_isoperimetric else 'LAR'
    what = (f'{rolls} rolls (tube face -> ... -> tube face), tube lengths conserved'
            if robot.is_isoperimetric else f'{rolls} roll')
    spec = replace(spec, description=f'{nm} ({kind}) rolling gait derived from the robot file: '
                                     f'roll over ({b}, {c}) onto face ({b}, {c}, {s}), {what}')
    return RollDerivation(spec=spec, edge=(b, c), landing=s, sigma=sigma,
                          correspondence=np.asarray(end.pi, dtype=np.int64), symmetries=syms,
                          scale=scale)


def _start_violations(spec: GaitSpec) -> list[str]:
    cs = constraints(spec.robot, spec.x0, rigidity=spec.rigidity, jacobian=False)
    bad = np.nonzero(cs.g > 1e-9)[0]
    return [f'{cs.kind[r]} at {list(cs.where[r])} (value {cs.value[r]:.4g}, limit '
            f'{cs.limit[r]:.4g})' for r in bad]


def knot_violations(prim: GaitPrimitive, robot: Robot) -> tuple[np.ndarray, list[str]]:
    """Largest violation of every constraint of the primitive at each knot (eqs. 2.11-2.37).

    Checked from the stored knots alone: lengths (2.11), collision (2.12), angle (2.14), rigidity
    (2.17, when the gait enforces it), ground (2.25), node move (2.27, between knots that are not a
    tip), feet at their triangle's corners (2.31), centre of mass inside the support (2.32) and on
    the tipping edge at a tip (2.34), landing distances (2.35-2.36), edge-length change across a
    tip (2.37) and tube lengths.

    Parameters
    ----------
    prim : GaitPrimitive
    robot : Robot
        The robot the primitive was made for (same edges).

    Returns
    -------
    viol : ndarray, shape (K,)
        Largest violation per knot (0 when feasible) [m, or the constraint's unit].
    kind : list of str, length K
        Constraint family of that largest violation ('' when 0).
    """
    X = np.asarray(prim.configurations, float)
    K = X.shape[0]
    tips = set(int(t) for t in prim.tip_knots)
    rigid = bool(prim.info.get('rigidity', True))
    move = float(prim.info.get('move_max', robot.limits.move_max))
    c_tip = float(prim.info.get('tip_c', 0.01))
    mass = robot.mass / robot.mass.sum()
    phase = np.cumsum([0] + [1 if (k - 1) in tips else 0 for k in range(1, K)])
    lim = replace(robot.limits, move_max=move)
    rob = replace(robot, limits=lim)
    L = prim.lengths()
    viol = np.zeros(K)
    kind = [''] * K

    def put(k, v, what):
        if v > viol[k]:
            viol[k], kind[k] = v, what

    for k in range(K):
        x = X[k]
        prev = X[k - 1] if (k > 0 and (k - 1) not in tips) else None
        cs = constraints(rob, x, prev, rigidity=rigid, ground=True, jacobian=False)
        for r in np.nonzero(cs.g > 0.0)[0]:              # in physical units: |value - limit|
            put(k, abs(float(cs.value[r]) - float(cs.limit[r])), str(cs.kind[r]))
        sup = list(prim.support[k])
        tri = prim.triangles[phase[k]]
        put(k, float(np.max(np.linalg.norm(x[sup, :2] - tri, axis=1))), 'feet')
        put(k, float(np.max(np.abs(x[sup, 2]))), 'feet')
        com = mass @ x
        dist = []
        for e in range(3):
            p, q, r_ = tri[e], tri[(e + 1) % 3], tri[(e + 2) % 3]
            d = q - p
            nrm = np.array([-d[1], d[0]]) / np.linalg.norm(d)
            if nrm @ (r_ - p) < 0:
                nrm = -nrm
            dist.append(float(nrm @ (com[:2] - p)))
        put(k, -min(dist), 'com')
        if k in tips:
            put(k, min(abs(v) for v in dist), 'com_tip')
            piv = sorted(set(prim.support[k]) & set(prim.support[k + 1]))
            s = (set(prim.support[k + 1]) - set(piv)).pop()
            for cn in piv:
                d_tip = np.linalg.norm(x[s] - x[cn])
                d_ground = np.linalg.norm(X[k + 1, s] - X[k + 1, cn])
                put(k, abs(float(d_tip - d_ground)), 'tip_dist')
            put(k, float(np.max(np.abs(L[k + 1] - L[k]))) - c_tip, 'tip_len')
        for t in robot.tubes:
            put(k, abs(float(L[k, list(t.edge_ids)].sum()) - float(t.length)), 'tube')
    return viol, kind


def tip_landings(prim: GaitPrimitive, mass: np.ndarray, nudge: float = 1e-4) -> list[dict]:
    """How the body actually lands at each tip knot: the tip knot's shape rolled rigidly
    (:func:`truss_kinematics.tipping.settle`, as the simulator does) after its free vertices are
    nudged ``nudge`` m over the edge, against the planned next knot.

    The NLP's knot after a tip may differ from that rigid roll by the length change ``c`` of
    eq. 2.37, so the planned landing vertex (and ``GaitSpec.landing_clearance``) is not
    guaranteed for a frozen shape; ``clearance`` is how high the lowest other vertex stays.

    Returns
    -------
    list of dict
        Per tip knot ``k``: ``knot``, ``planned`` (sorted support of knot k+1), ``rigid``
        (sorted support after the rigid roll), ``clearance`` [m].
    """
    from truss_kinematics.tipping import TippingError, settle
    X = prim.configurations
    out = []
    for k in prim.tip_knots:
        sup = [int(v) for v in prim.support[k]]
        d = X[k + 1].mean(axis=0) - X[k].mean(axis=0)
        d[2] = 0.0
        d /= max(float(np.linalg.norm(d)), 1e-300)
        y = X[k].copy()
        free = np.ones(len(y), dtype=bool)
        free[sup] = False
        y[free, :2] += nudge * d[:2]
        try:
            xs, ss, _ = settle(y, tuple(sup), mass, tol=1e-12)
        except TippingError:
            xs, ss = y, tuple(sup)
        rest = [i for i in range(len(y)) if i not in ss]
        out.append({'knot': int(k), 'planned': tuple(sorted(int(v) for v in prim.support[k + 1])),
                    'rigid': tuple(sorted(int(v) for v in ss)),
                    'clearance': float(xs[rest, 2].min()) if rest else float('inf')})
    return out
