"""Gait primitives of the two-tiered planner (sec. 2.7): definition, optimisation, storage, placement.

A primitive moves the robot from its symmetric configuration on one support triangle to the same
configuration on a neighbouring triangle (``rolls`` = 1), or over several triangles (sec. 2.7.4,
fig. 3.9C punctuated rolling of the isoperimetric octahedron: ``rolls`` = 2), with the node
correspondences changed. It is stored as knot configurations in the *canonical frame*: knot 0 is
the robot's nominal shape ``x0`` on its support ``(a, b, c)``; the first roll is over edge
``(b, c)``.

Notation
--------
x0           symmetric (nominal) configuration, ``(n, 3)``, support ``(a, b, c)`` on z = 0
X^j          knot j, ``configurations[j]`` ``(n, 3)``, j = 0..N (N = 40 per roll)
j*           tipping knots (20, 60, ...): centre of mass on the tipping edge (eq. 2.34)
sigma        one-roll node correspondence: end vertex i plays role sigma[i] of the start,
             ``X^N[i] = Refl_bc(x0[sigma[i]])`` (fig. 2.7: reflection across line 23)
pi_end       ``node_correspondence`` of a stored primitive: ``X^N[i] = G_end(x0[pi_end[i]])`` with
             ``G_end`` the planar isometry ``end_isometry`` (3x3 homogeneous, acts on x, y)
h, rho       placement of a primitive on the grid: robot vertex i follows ``h(X^j[rho[i]])``

Cost is eq. 2.30, ``sum_j ||L(x^j) - L(x^{j-1})||^2``. Gait specs used by the dissertation
(sec. 2.7.2 and DESIGN.md): N = 40, j* = 20, d_move = 0.075, c = 0.01, limits of sec. 2.6.4, K5 a
regular unit tetrahedron on a face with the centre vertex at its centroid, the octahedron regular
with unit edges; the isoperimetric octahedron keeps its four 3.4 m tubes.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import yaml

from truss_kinematics.model import Robot, load_robot

from .nlp import PeriodicLink, PrimitiveNLP, SQPResult, TipSpec, solve_sl1qp

__all__ = [
    'GaitError', 'GaitSpec', 'GaitPrimitive', 'GridState', 'gait_specs', 'spec_by_name',
    'optimise_primitive', 'save_gait', 'load_gait', 'apply_primitive', 'identity_state',
    'length_ratio', 'iso2', 'apply_iso2', 'reflection_across', 'KNOTS_PER_ROLL',
    'DISSERTATION', 'repo_root', 'gait_dir', 'build_problem', 'chain_moves', 'Transition',
    'place_start_pose', 'transition_primitive',
]

KNOTS_PER_ROLL = 40

#: Values printed in sec. 2.7.2 (cost of eq. 2.30, longest/shortest actuator, MATLAB time [s]).
DISSERTATION = {
    'k5_roll': {'cost': 0.062, 'ratio': 2.85, 'time_s': 134.0},
    'k5_evert': {'cost': 0.198, 'ratio': 3.11, 'time_s': 127.0},
    'octahedron_roll': {'cost': 0.025, 'ratio': 1.58, 'time_s': 166.0},
}


class GaitError(ValueError):
    """A gait file or a gait request is invalid (the message names the file/field)."""


def repo_root() -> Path:
    """Repository root (three levels above this package's source directory, or the cwd)."""
    here = Path(__file__).resolve()
    for p in here.parents:
        if (p / 'config' / 'robots').is_dir():
            return p
    return Path.cwd()


def gait_dir() -> Path:
    """``config/gaits`` of the repository."""
    return repo_root() / 'config' / 'gaits'


# ---------------------------------------------------------------------------------------------
# planar isometries (3x3 homogeneous, acting on x, y; z is untouched)

def iso2(points_from: np.ndarray, points_to: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """Planar isometry mapping three points onto three congruent points (least squares, exact
    for congruent triangles).

    Parameters
    ----------
    points_from, points_to : ndarray, shape (3, 2)
    tol : float
        Largest fit residual, relative to ``max(1, |points_from|)``, of congruent triangles.

    Returns
    -------
    ndarray, shape (3, 3)
    """
    P = np.asarray(points_from, float)
    Qp = np.asarray(points_to, float)
    pc, qc = P.mean(0), Qp.mean(0)
    U, _, Vt = np.linalg.svd((P - pc).T @ (Qp - qc))
    # allow reflections: choose the orthogonal map that fits best
    best = None
    for D in (np.diag([1.0, 1.0]), np.diag([1.0, -1.0])):
        Rc = Vt.T @ D @ U.T
        err = np.linalg.norm((P - pc) @ Rc.T - (Qp - qc))
        if best is None or err < best[0]:
            best = (err, Rc)
    R = best[1]
    G = np.eye(3)
    G[:2, :2] = R
    G[:2, 2] = qc - R @ pc
    if best[0] > tol * max(1.0, np.abs(P).max()):
        raise GaitError(f'triangles are not congruent (residual {best[0]:.3g})')
    return G


def apply_iso2(G: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Apply a planar isometry to ``(..., 3)`` points (x, y transformed, z kept)."""
    X = np.asarray(X, float)
    out = X.copy()
    out[..., :2] = X[..., :2] @ G[:2, :2].T + G[:2, 2]
    return out


def reflection_across(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Planar reflection across the line through ``p`` and ``q`` (3x3 homogeneous)."""
    p, q = np.asarray(p, float)[:2], np.asarray(q, float)[:2]
    u = (q - p) / np.linalg.norm(q - p)
    R = 2.0 * np.outer(u, u) - np.eye(2)
    G = np.eye(3)
    G[:2, :2] = R
    G[:2, 2] = p - R @ p
    return G


def _match(A: np.ndarray, B: np.ndarray, tol: float) -> np.ndarray:
    """Permutation ``perm`` with ``A[i] ~= B[perm[i]]`` (raises when not unique)."""
    D = np.linalg.norm(A[:, None, :] - B[None, :, :], axis=2)
    perm = np.argmin(D, axis=1)
    if np.any(D[np.arange(len(A)), perm] > tol) or len(set(perm.tolist())) != len(A):
        raise GaitError('configurations do not match up to a relabelling')
    return perm


# ---------------------------------------------------------------------------------------------
# gait specifications

@dataclass
class GaitSpec:
    """What to optimise.

    Attributes
    ----------
    name : str
    robot : Robot
        Edges, tubes, masses and limits (from ``config/robots``).
    x0 : ndarray, shape (n, 3)
        Symmetric start configuration, support ``robot.support`` on z = 0.
    sigma : ndarray of int, shape (n,)
        One-roll node correspondence (``X^N[i] = Refl_bc(x0[sigma[i]])``).
    rolls : int
        Rolling events in the primitive (>= 1).
    periodic : bool
        Straight-line repeating gait (eq. 2.39): start and end are tipping configurations.
    rigidity : bool
        Enforce eq. 2.17 (not for K5, Theorem 2).
    move_max, tip_c : float
        ``d_move`` (2.27) and ``c`` (2.37).
    description : str
    knots_per_roll : int
        Knot intervals per roll (40: N_steps of sec. 2.7.2).
    pattern : {'straight', 'vertex'}
        Roll sequence: ``'straight'`` along a strip (the map between consecutive (triangle, tipping
        edge) pairs is a glide reflection); ``'vertex'``: the same first triangles, but the map is the
        rotation about the kept vertex, so the robot circles that vertex (only for comparisons).
    """

    name: str
    robot: Robot
    x0: np.ndarray
    sigma: np.ndarray
    rolls: int = 1
    periodic: bool = False
    rigidity: bool = True
    move_max: float = 0.075
    tip_c: float = 0.01
    description: str = ''
    knots_per_roll: int = KNOTS_PER_ROLL
    pattern: str = 'straight'

    @property
    def support(self) -> tuple:
        return tuple(int(v) for v in self.robot.support)


def _swap(n: int, i: int, j: int) -> np.ndarray:
    s = np.arange(n)
    s[i], s[j] = j, i
    return s


def _antipode(robot: Robot, a: int) -> int:
    nb = set(robot.vertex_neighbours(a)) | {a}
    rest = [v for v in range(robot.n) if v not in nb]
    if len(rest) != 1:
        raise GaitError(f'{robot.source}: vertex {a} has no unique antipode')
    return rest[0]


def gait_specs(robots_dir: str | Path | None = None) -> dict[str, GaitSpec]:
    """The library gaits: K5 rolling and everting, octahedron (LAR) rolling, isoperimetric
    octahedron punctuated rolling (two rolls, fig. 3.9C).

    Parameters
    ----------
    robots_dir : path, optional
        Directory with ``k5.yaml``, ``octahedron_lar.yaml``, ``octahedron.yaml``
        (default ``config/robots``).

    Returns
    -------
    dict of str -> GaitSpec
    """
    rd = Path(robots_dir) if robots_dir is not None else repo_root() / 'config' / 'robots'
    specs = {}
    k5 = load_robot(rd / 'k5.yaml')
    x = np.asarray(k5.x0, float)
    L = np.linalg.norm(x[k5.edges[:, 0]] - x[k5.edges[:, 1]], axis=1)
    x = x / L.max()                                  # longest actuators of unit length (sec. 2.7.1)
    a, b, c = k5.support
    free = [v for v in range(k5.n) if v not in k5.support]
    top = max(free, key=lambda v: x[v, 2])
    centre = min(free, key=lambda v: x[v, 2])
    specs['k5_roll'] = GaitSpec('k5_roll', k5, x, _swap(k5.n, a, top), rigidity=False,
                                description='K5 rolling gait: the centre vertex stays the centre (fig. 2.7B)')
    specs['k5_evert'] = GaitSpec('k5_evert', k5, x, _swap(k5.n, a, centre), rigidity=False,
                                 description='K5 everting gait: the centre vertex lands, the top stays (fig. 2.7C)')
    octl = load_robot(rd / 'octahedron_lar.yaml')
    x = np.asarray(octl.x0, float)
    L = np.linalg.norm(x[octl.edges[:, 0]] - x[octl.edges[:, 1]], axis=1)
    x = x / L.max()
    a = octl.support[0]
    specs['octahedron_roll'] = GaitSpec('octahedron_roll', octl, x, _swap(octl.n, a, _antipode(octl, a)),
                                        rigidity=True, description='octahedron rolling gait (fig. 2.8 bottom)')
    oct_iso = load_robot(rd / 'octahedron.yaml')
    x = np.asarray(oct_iso.x0, float)
    a = oct_iso.support[0]
    specs['octahedron_iso_roll'] = GaitSpec(
        'octahedron_iso_roll', oct_iso, x, _swap(oct_iso.n, a, _antipode(oct_iso, a)), rolls=2,
        rigidity=True, move_max=oct_iso.limits.move_max,
        description='isoperimetric octahedron punctuated rolling: tube face -> gap face -> tube face '
                    '(fig. 3.9C), tube lengths conserved')
    return specs


def spec_by_name(name: str, robots_dir=None) -> GaitSpec:
    """One library gait spec, optionally with a suffix ``@<rolls>`` or ``@periodic``."""
    base, _, mod = name.partition('@')
    specs = gait_specs(robots_dir)
    if base not in specs:
        raise GaitError(f'unknown gait {base!r}; known: {sorted(specs)}')
    s = specs[base]
    if mod == 'periodic':
        return replace(s, name=f'{base}_periodic', periodic=True, rolls=1)
    if mod:
        return replace(s, name=f'{base}_{int(mod)}roll', rolls=int(mod))
    return s


# ---------------------------------------------------------------------------------------------
# symmetric states and virtual rolls (node bookkeeping on the grid)

@dataclass
class GridState:
    """Robot in a symmetric configuration on the grid: vertex i sits at ``G(x0[pi[i]])``.

    Attributes
    ----------
    G : ndarray, shape (3, 3)
        Planar isometry from the canonical frame.
    pi : ndarray of int, shape (n,)
        Canonical role of each robot vertex.
    """

    G: np.ndarray
    pi: np.ndarray

    def positions(self, x0: np.ndarray) -> np.ndarray:
        return apply_iso2(self.G, np.asarray(x0)[self.pi])

    def support(self, canonical_support: Sequence[int]) -> tuple:
        inv = np.argsort(self.pi)
        return tuple(int(inv[k]) for k in canonical_support)


def identity_state(n: int) -> GridState:
    """The canonical state (robot labels = canonical roles, identity placement)."""
    return GridState(np.eye(3), np.arange(n))


def _virtual_roll(spec: GaitSpec, state: GridState, edge: tuple) -> tuple[GridState, np.ndarray, np.ndarray, int]:
    """Roll a symmetric state over its support edge ``edge`` (robot vertices) with the one-roll
    correspondence ``sigma``. Returns (new state, h, rho, landing vertex)."""
    x0 = spec.x0
    a, b, c = spec.support
    pos = state.positions(x0)
    sup = state.support(spec.support)
    u, v = edge
    if u not in sup or v not in sup or u == v:
        raise GaitError(f'edge {edge} is not a support edge of {sup}')
    w = [s for s in sup if s not in edge][0]
    h = iso2(x0[[a, b, c], :2], pos[[w, u, v], :2])
    rho = _match(pos, apply_iso2(h, x0), 1e-6 * max(1.0, np.abs(x0).max()))
    refl = reflection_across(x0[b], x0[c])
    newG = h @ refl
    newpi = spec.sigma[rho]
    landing = int(np.nonzero(newpi == a)[0][0])
    return GridState(newG, newpi), h, rho, landing


def _roll_sequence(spec: GaitSpec, rolls: int):
    """Canonical multi-roll bookkeeping: tipping edges, landing vertices, supports and the end
    state for the straight pattern (each roll keeps the newest vertex of the previous edge)."""
    state = identity_state(spec.robot.n)
    a, b, c = spec.support
    edge = (b, c)
    out = []
    for r in range(rolls):
        sup = state.support(spec.support)
        new_state, h, rho, s = _virtual_roll(spec, state, edge)
        out.append({'edge': edge, 'landing': s, 'support_before': sup, 'h': h, 'rho': rho,
                    'state_before': state, 'state_after': new_state})
        # next edge: the newest endpoint of this edge and the landing vertex, ordered (landing,
        # kept) so that the placement maps canonical b onto the landing vertex: then the map from
        # one (triangle, tipping edge) to the next is the glide reflection along the straight
        # strip (eq. 2.39), not the rotation about the kept vertex (which circles a vertex)
        keep = edge[0]
        edge = (s, keep) if spec.pattern == 'straight' else (keep, s)
        state = new_state
    return out, state


def _support_triangle(spec: GaitSpec, state: GridState, sup: tuple) -> np.ndarray:
    return state.positions(spec.x0)[list(sup), :2]


# ---------------------------------------------------------------------------------------------
# the primitive

@dataclass
class GaitPrimitive:
    """A stored gait primitive (canonical frame).

    Attributes
    ----------
    name, robot : str
    configurations : ndarray, shape (K, n, 3)
        Knot configurations; knot 0 is ``x0`` (or the tipping start of a periodic gait).
    support : ndarray of int, shape (K, 3)
        Feet in contact at each knot.
    tip_knots : list of int
        Knots ``j*`` after which the robot tips onto the next support.
    node_correspondence : ndarray of int, shape (n,)
        End vertex i plays the role of start vertex ``node_correspondence[i]``.
    end_isometry : ndarray, shape (3, 3)
        ``configurations[-1][i] = end_isometry(configurations[0][node_correspondence[i]])``.
    triangles : ndarray, shape (rolls + 1, 3, 2)
        Support triangles visited (corners in the order of the feet).
    cost : float
        Eq. 2.30.
    edges : ndarray of int, shape (m, 2)
    tubes : list of list of int
        Edge ids of each tube (empty for a LAR).
    x0 : ndarray, shape (n, 3)
        Symmetric configuration the primitive starts from (canonical).
    periodic : bool
    info : dict
        Solver status, iterations, time, violation, ratio, spec values.
    """

    name: str
    robot: str
    configurations: np.ndarray
    support: np.ndarray
    tip_knots: list
    node_correspondence: np.ndarray
    end_isometry: np.ndarray
    triangles: np.ndarray
    cost: float
    edges: np.ndarray
    tubes: list
    x0: np.ndarray
    periodic: bool = False
    info: dict = field(default_factory=dict)

    @property
    def n_knots(self) -> int:
        return int(self.configurations.shape[0])

    @property
    def rolls(self) -> int:
        return len(self.tip_knots)

    def lengths(self) -> np.ndarray:
        """Edge lengths at every knot, ``(K, m)``."""
        X = self.configurations
        return np.linalg.norm(X[:, self.edges[:, 0]] - X[:, self.edges[:, 1]], axis=2)

    def times(self, duration: float = 1.0) -> np.ndarray:
        """Knot times for executing the whole primitive in ``duration`` seconds (uniform)."""
        return np.linspace(0.0, duration, self.n_knots)


def length_ratio(prim: GaitPrimitive) -> float:
    """Longest over shortest actuator length over the whole primitive (sec. 2.7.2)."""
    L = prim.lengths()
    return float(L.max() / L.min())


def _rigid_roll(X: np.ndarray, c1: np.ndarray, c2: np.ndarray, s: int, towards: np.ndarray) -> np.ndarray:
    """Rotate ``X`` about the ground line c1-c2 until vertex ``s`` touches z = 0 on the side of
    ``towards`` (a ground point of the next triangle)."""
    u = np.asarray(c2, float) - np.asarray(c1, float)
    u /= np.linalg.norm(u)

    def rot(phi):
        K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
        return np.eye(3) + math.sin(phi) * K + (1 - math.cos(phi)) * K @ K

    w = X[s] - c1
    nout = np.asarray(towards, float) - c1
    nout -= u * (nout @ u)
    nout[2] = 0.0
    nout /= np.linalg.norm(nout)
    ang = math.atan2(w @ np.array([0, 0, 1.0]), w @ nout)
    best = None
    for phi in (ang, -ang):
        Y = (X - c1) @ rot(phi).T + c1
        score = abs(Y[s, 2]) - 1e-3 * ((Y[s] - c1) @ nout)
        if best is None or score < best[0]:
            best = (score, Y)
    return best[1]


def _tip_shape(spec: GaitSpec, progress=None) -> tuple[np.ndarray, np.ndarray, SQPResult]:
    """A feasible tipping configuration for the first roll, closest to ``x0`` in edge lengths,
    and its rigid roll onto the next support (the initial guess advised in DESIGN.md)."""
    robot, x0 = spec.robot, spec.x0
    a, b, c = spec.support
    seq, _ = _roll_sequence(spec, 1)
    s = seq[0]['landing']
    st1 = seq[0]['state_after']
    tri0 = x0[[a, b, c], :2]
    sup1 = st1.support(spec.support)
    tri1 = _support_triangle(spec, st1, sup1)
    land_xy = tri1[list(sup1).index(s)]
    Xt = x0.copy()
    free = [v for v in range(robot.n) if v not in spec.support]
    mid = 0.5 * (x0[b] + x0[c])
    mass = robot.mass / robot.mass.sum()
    com = mass @ x0
    shift = (mid - com) / max(mass[free].sum(), 1e-9)
    shift[2] = 0.0
    Xt[free] += shift
    Xt[s] = np.array([land_xy[0], land_xy[1], 0.0])
    Xt[s] = 0.5 * (Xt[s] + x0[s])
    Xr = _rigid_roll(Xt, x0[b], x0[c], s, np.r_[land_xy, 0.0])
    Xr[s] = np.r_[land_xy, 0.0]
    guess = np.stack([x0, Xt, Xr])
    nlp = PrimitiveNLP(robot.edges, robot.mass, robot.limits, 3,
                       [spec.support, spec.support, sup1], [tri0, tri0, tri1], {0: x0}, guess,
                       [TipSpec(1, (b, c), s, land_xy)], _tube_edges(robot), _tube_lengths(robot),
                       rigidity=spec.rigidity, move_max=1e3, tip_c=spec.tip_c)
    # only a starting guess: a loose stationarity test is enough (feasibility is still 1e-6)
    res = solve_sl1qp(nlp, max_iter=100, delta0=0.05, ftol_flat=1e-4)
    X = nlp.x_of(res.z)
    if progress:
        progress(f'  tipping shape: status {res.status}, viol {res.max_violation:.1e}, '
                 f'{res.iterations} it, {res.time_s:.2f} s')
    return X[1], X[2], res


def _tube_edges(robot: Robot) -> list:
    return [np.asarray(t.edge_ids, dtype=np.int64) for t in robot.tubes]


def _tube_lengths(robot: Robot) -> list:
    return [float(t.length) for t in robot.tubes]


def _stitched(one_step: GaitPrimitive, seq) -> list[np.ndarray]:
    """The one-step primitive placed on each roll of a canonical roll sequence (a feasible
    trajectory through the symmetric configurations), one ``(41, n, 3)`` array per roll."""
    out = []
    for rr in seq:
        Y, _, new_state = apply_primitive(one_step, rr['state_before'], tip_edge=tuple(rr['edge']))
        if not np.allclose(Y[-1], rr['state_after'].positions(one_step.x0), atol=1e-8):
            raise GaitError('stitched one-step primitive does not end in the expected configuration')
        out.append(Y)
    return out


def build_problem(spec: GaitSpec, progress=None, one_step: GaitPrimitive | None = None):
    """Build the NLP (eqs. 2.30-2.38, or 2.39 when periodic) and its initial guess.

    Without ``one_step`` the guess is the feasible tipping shape rolled rigidly onto the next
    support and interpolated (DESIGN.md). With ``one_step`` (the optimised one-roll primitive of
    the same gait) multi-roll and periodic problems start from the stitched one-step primitives,
    which are feasible for them.

    Returns
    -------
    nlp : PrimitiveNLP
    meta : dict
        Supports, triangles, tips, end isometry and correspondence.
    """
    robot, x0 = spec.robot, spec.x0
    a, b, c = spec.support
    n = robot.n
    Xt, Xr, tip_res = _tip_shape(spec, progress)
    if spec.periodic:
        # knot 0: tipping configuration over (b, c) on the start triangle; a roll after knot
        # r * kpr (r = 0..P-1); knot N = P * kpr: the same shape tipping over the edge after P
        # rolls, x^N[i] = h_P(x^0[rho_P[i]]) (eq. 2.39; P = 1: the glide reflection along the strip)
        P, kpr = spec.rolls, spec.knots_per_roll
        seq, _ = _roll_sequence(spec, P + 1)
        K = P * kpr + 1
        ph_sup = [tuple(seq[r]['support_before']) for r in range(P + 1)]
        ph_tri = [_support_triangle(spec, seq[r]['state_before'], ph_sup[r]) for r in range(P + 1)]
        phase = [0] + [(k - 1) // kpr + 1 for k in range(1, K)]
        supports = [ph_sup[q] for q in phase]
        triangles = [ph_tri[q] for q in phase]
        tips = []
        for r in range(P):
            s = seq[r]['landing']
            tips.append(TipSpec(r * kpr, tuple(seq[r]['edge']), s, ph_tri[r + 1][list(ph_sup[r + 1]).index(s)]))
        hP, rhoP = seq[P]['h'], seq[P]['rho']
        Q = np.eye(3)
        Q[:2, :2] = hP[:2, :2]
        link = PeriodicLink(Q, np.r_[hP[:2, 2], 0.0], rhoP.copy())
        guess = np.empty((K, n, 3))
        if one_step is not None:
            # tip-to-tip pieces of the stitched one-step primitives, resampled to kpr intervals
            Ys = _stitched(one_step, seq)
            half = (one_step.n_knots - 1) // 2
            for r in range(P):
                piece = np.concatenate([Ys[r][half:], Ys[r + 1][1:half + 1]])      # 41 knots, tip first
                guess[r * kpr] = piece[0]
                src = np.linspace(1.0, piece.shape[0] - 1.0, kpr)
                for q, t in enumerate(src):
                    i0 = min(int(np.floor(t)), piece.shape[0] - 2)
                    w = t - i0
                    guess[r * kpr + 1 + q] = (1 - w) * piece[i0] + w * piece[i0 + 1]
        elif P == 1:
            XN = apply_iso2(hP, Xt[rhoP])
            guess[0] = Xt
            for k in range(1, K):
                w = (k - 1) / (K - 2)
                guess[k] = (1 - w) * Xr + w * XN
        else:
            raise GaitError(f'{spec.name}: a periodic gait over {P} rolls needs the one-step primitive as a guess')
        nlp = PrimitiveNLP(robot.edges, robot.mass, robot.limits, K, supports, triangles, {}, guess,
                           tips, _tube_edges(robot), _tube_lengths(robot), rigidity=spec.rigidity,
                           move_max=spec.move_max, tip_c=spec.tip_c, periodic=link)
        meta = {'supports': supports, 'triangles': np.stack(ph_tri), 'tips': [t.knot for t in tips],
                'end_isometry': hP, 'correspondence': rhoP, 'tip_result': tip_res}
        return nlp, meta
    seq, end_state = _roll_sequence(spec, spec.rolls)
    P = spec.rolls
    kpr = spec.knots_per_roll
    K = kpr * P + 1
    tip_knots = [kpr // 2 + kpr * r for r in range(P)]
    xf = end_state.positions(x0)
    supports, triangles, tips = [], [], []
    phase_sup = [seq[r]['support_before'] for r in range(P)] + [end_state.support(spec.support)]
    phase_states = [seq[r]['state_before'] for r in range(P)] + [end_state]
    phase_tri = [_support_triangle(spec, st, sp_) for st, sp_ in zip(phase_states, phase_sup)]
    for k in range(K):
        ph = sum(1 for t in tip_knots if t < k)
        supports.append(phase_sup[ph])
        triangles.append(phase_tri[ph])
    anchors = {0: x0}
    for r in range(P):
        rr = seq[r]
        h, rho = rr['h'], rr['rho']
        # robot vertex i follows h(X[rho[i]]) for the canonical one-roll tipping shape
        anchors[tip_knots[r]] = apply_iso2(h, Xt[rho])
        anchors[tip_knots[r] + 1] = apply_iso2(h, Xr[rho])
        tri_next = phase_tri[r + 1]
        s = rr['landing']
        tips.append(TipSpec(tip_knots[r], tuple(rr['edge']), s, tri_next[list(phase_sup[r + 1]).index(s)]))
    anchors[K - 1] = xf
    keys = sorted(anchors)
    guess = np.empty((K, n, 3))
    for k0, k1 in zip(keys[:-1], keys[1:]):
        for k in range(k0, k1 + 1):
            w = (k - k0) / (k1 - k0)
            guess[k] = (1 - w) * anchors[k0] + w * anchors[k1]
    if one_step is not None and one_step.n_knots == kpr + 1:
        for r, Y in enumerate(_stitched(one_step, seq)):
            guess[kpr * r:kpr * (r + 1) + 1] = Y
    nlp = PrimitiveNLP(robot.edges, robot.mass, robot.limits, K, supports, triangles,
                       {0: x0, K - 1: xf}, guess, tips, _tube_edges(robot), _tube_lengths(robot),
                       rigidity=spec.rigidity, move_max=spec.move_max, tip_c=spec.tip_c)
    meta = {'supports': supports, 'triangles': np.stack(phase_tri), 'tips': tip_knots,
            'end_isometry': end_state.G, 'correspondence': end_state.pi, 'tip_result': tip_res}
    return nlp, meta


def optimise_primitive(spec: GaitSpec, progress: Callable[[str], None] | None = None,
                       max_iter: int = 300) -> GaitPrimitive:
    """Optimise a gait primitive (eqs. 2.30-2.38; eq. 2.39 for a periodic spec).

    Parameters
    ----------
    spec : GaitSpec
    progress : callable(str), optional
        Receives progress lines (solver iterations).
    max_iter : int

    Returns
    -------
    GaitPrimitive
        ``info`` holds status, iterations, time, max violation and the length ratio.
    """
    t0 = time.perf_counter()
    one_step = None
    if (spec.rolls > 1 or spec.periodic) and not spec.robot.is_isoperimetric:
        # start from the stitched one-step primitives (feasible for the longer problem)
        one_step = optimise_primitive(replace(spec, rolls=1, periodic=False, knots_per_roll=KNOTS_PER_ROLL,
                                              name=spec.name + '_1'), max_iter=max_iter)
    nlp, meta = build_problem(spec, progress, one_step)
    res = solve_sl1qp(nlp, max_iter=max_iter, progress=progress)
    X = nlp.x_of(res.z)
    prim = GaitPrimitive(
        name=spec.name, robot=spec.robot.name, configurations=X,
        support=np.array(meta['supports'], dtype=np.int64), tip_knots=list(meta['tips']),
        node_correspondence=np.asarray(meta['correspondence'], dtype=np.int64),
        end_isometry=np.asarray(meta['end_isometry'], float), triangles=meta['triangles'],
        cost=float(res.cost), edges=np.asarray(spec.robot.edges, dtype=np.int64),
        tubes=[list(map(int, t.edge_ids)) for t in spec.robot.tubes], x0=spec.x0.copy(),
        periodic=spec.periodic)
    prim.info = {
        'status': res.status, 'converged': bool(res.converged), 'iterations': int(res.iterations),
        'solve_time_s': float(res.time_s), 'total_time_s': float(time.perf_counter() - t0),
        'max_violation': float(res.max_violation), 'length_ratio': length_ratio(prim),
        'move_max': spec.move_max, 'tip_c': spec.tip_c, 'rigidity': spec.rigidity,
        'knots_per_roll': spec.knots_per_roll, 'description': spec.description,
        'tip_shape_status': meta['tip_result'].status,
    }
    return prim


# ---------------------------------------------------------------------------------------------
# storage

def _lst(a, nd=10):
    return np.round(np.asarray(a, float), nd).tolist()


def save_gait(prim: GaitPrimitive, path: str | Path) -> Path:
    """Write a primitive as YAML (all arrays as nested lists)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {
        'name': prim.name, 'robot': prim.robot, 'periodic': bool(prim.periodic),
        'n_knots': prim.n_knots, 'n_vertices': int(prim.configurations.shape[1]), 'dim': 3,
        'cost': float(prim.cost), 'tip_knots': [int(k) for k in prim.tip_knots],
        'node_correspondence': [int(v) for v in prim.node_correspondence],
        'end_isometry': _lst(prim.end_isometry, 12),
        'edges': prim.edges.tolist(), 'tubes': prim.tubes,
        'x0': _lst(prim.x0, 12),
        'triangles': _lst(prim.triangles, 12),
        'support': prim.support.tolist(),
        'info': {k: (float(v) if isinstance(v, (np.floating, float)) else v) for k, v in prim.info.items()},
        'configurations': _lst(prim.configurations, 10),
    }
    with open(path, 'w') as fh:
        fh.write(f'# gait primitive {prim.name} (dissertation sec. 2.7); written by '
                 f'`python -m truss_planner.gaits_cli`\n')
        yaml.safe_dump(data, fh, default_flow_style=None, sort_keys=False, width=120)
    return path


def load_gait(path: str | Path) -> GaitPrimitive:
    """Load a primitive written by :func:`save_gait`; every field is validated.

    Raises
    ------
    GaitError
        Naming the file and the field when something is missing or inconsistent.
    """
    path = Path(path)
    try:
        with open(path) as fh:
            d = yaml.safe_load(fh)
    except (OSError, yaml.YAMLError) as exc:
        raise GaitError(f'{path}: cannot read gait file: {exc}') from exc
    if not isinstance(d, dict):
        raise GaitError(f'{path}: expected a mapping at the top level')

    def need(key):
        if key not in d:
            raise GaitError(f'{path}: missing field {key!r}')
        return d[key]

    try:
        X = np.asarray(need('configurations'), float)
    except (TypeError, ValueError) as exc:
        raise GaitError(f'{path}: configurations: not a numeric array ({exc})') from exc
    if X.ndim != 3 or X.shape[2] != 3:
        raise GaitError(f'{path}: configurations: expected shape (K, n, 3), got {X.shape}')
    K, n, _ = X.shape
    if not np.all(np.isfinite(X)):
        raise GaitError(f'{path}: configurations: non-finite values')
    if int(need('n_knots')) != K or int(need('n_vertices')) != n:
        raise GaitError(f'{path}: n_knots/n_vertices do not match configurations {X.shape[:2]}')
    sup = np.asarray(need('support'), dtype=np.int64)
    if sup.shape != (K, 3) or sup.min() < 0 or sup.max() >= n:
        raise GaitError(f'{path}: support: expected (K, 3) vertex indices < {n}, got shape {sup.shape}')
    corr = np.asarray(need('node_correspondence'), dtype=np.int64)
    if corr.shape != (n,) or sorted(corr.tolist()) != list(range(n)):
        raise GaitError(f'{path}: node_correspondence: expected a permutation of 0..{n - 1}')
    tips = [int(k) for k in need('tip_knots')]
    if any(k < 0 or k >= K - 1 for k in tips):
        raise GaitError(f'{path}: tip_knots: indices must lie in 0..{K - 2}')
    edges = np.asarray(need('edges'), dtype=np.int64)
    if edges.ndim != 2 or edges.shape[1] != 2 or edges.max() >= n:
        raise GaitError(f'{path}: edges: expected (m, 2) vertex indices < {n}')
    G = np.asarray(need('end_isometry'), float)
    if G.shape != (3, 3):
        raise GaitError(f'{path}: end_isometry: expected a 3x3 matrix')
    tri = np.asarray(need('triangles'), float)
    if tri.ndim != 3 or tri.shape[1:] != (3, 2):
        raise GaitError(f'{path}: triangles: expected shape (rolls+1, 3, 2)')
    cost = float(need('cost'))
    return GaitPrimitive(
        name=str(need('name')), robot=str(need('robot')), configurations=X, support=sup,
        tip_knots=tips, node_correspondence=corr, end_isometry=G, triangles=tri, cost=cost,
        edges=edges, tubes=[list(map(int, t)) for t in d.get('tubes') or []],
        x0=np.asarray(need('x0'), float), periodic=bool(d.get('periodic', False)),
        info=dict(d.get('info') or {}))


# ---------------------------------------------------------------------------------------------
# placing a primitive on the grid

def _d3_elements(prim: GaitPrimitive) -> list[np.ndarray]:
    """The six planar isometries of the canonical start triangle onto itself."""
    tri = prim.triangles[0]
    out = []
    for perm in ((0, 1, 2), (1, 2, 0), (2, 0, 1), (0, 2, 1), (2, 1, 0), (1, 0, 2)):
        out.append(iso2(tri, tri[list(perm)]))
    return out


def apply_primitive(prim: GaitPrimitive, state: GridState, triangles: np.ndarray | None = None,
                    tip_edge: tuple | None = None, mirror: bool = False):
    """Map a primitive onto the grid for the next roll(s) (rigid transform + relabelling).

    The robot is in the symmetric configuration described by ``state`` (relative to the
    primitive's ``x0``). Choose the move either by the world triangles it must visit
    (``triangles``, shape (rolls+1, 3, 2) or (rolls+1, 2) centroids) or by the robot vertices of
    the first tipping edge (``tip_edge``) plus ``mirror`` for multi-roll primitives.

    Returns
    -------
    X : ndarray, shape (K, n, 3)
        Knot configurations in robot labels and world coordinates.
    support : ndarray of int, shape (K, 3)
        Feet (robot vertices) at each knot.
    new_state : GridState
        The symmetric state at the end.
    """
    X0 = prim.configurations
    n = X0.shape[1]
    pos = state.positions(prim.x0)
    tol = 1e-6 * max(1.0, float(np.abs(prim.x0).max()))
    want = None
    if triangles is not None:
        tr = np.asarray(triangles, float)
        want = tr.mean(axis=1) if tr.ndim == 3 else tr
        if want.shape[0] != prim.triangles.shape[0]:
            raise GaitError(f'primitive {prim.name} visits {prim.triangles.shape[0]} triangles, '
                            f'got {want.shape[0]}')
    cands = []
    for d in _d3_elements(prim):
        h = state.G @ d
        try:
            rho = _match(pos, apply_iso2(h, prim.x0), tol)
        except GaitError:
            continue
        cen = apply_iso2(h, np.concatenate([prim.triangles.mean(axis=1), np.zeros((prim.triangles.shape[0], 1))], 1))[:, :2]
        sup0 = prim.support[0]
        inv = np.argsort(rho)
        edge_nodes = {int(inv[prim.support[0][1]]), int(inv[prim.support[0][2]])}
        cands.append((h, rho, cen, edge_nodes, np.linalg.det(d[:2, :2]) < 0))
    chosen = None
    if want is not None:
        # the first placement whose triangles are the asked ones within a tenth of a side: a robot
        # placed within the start tolerance of the grid (feet a few mm off its corners, sec. 2.7.1)
        # still makes the move. Distinct grid triangles have centroids side/sqrt(3) apart, so this
        # picks the same triangles as an exact match would (the first of equals, as before).
        side = float(np.linalg.norm(prim.triangles[0][1] - prim.triangles[0][0]))
        errs = [float(np.max(np.linalg.norm(c[2] - want, axis=1))) for c in cands]
        if errs and min(errs) <= 0.1 * side:
            lim = min(errs) + 1e-6 * max(1.0, side)
            chosen = next((c[0], c[1]) for c, e in zip(cands, errs) if e <= lim)
    else:
        for h, rho, cen, edge_nodes, refl in cands:
            if tip_edge is not None and edge_nodes == set(tip_edge) and (prim.rolls == 1 or refl == mirror):
                chosen = (h, rho)
                break
    if chosen is None:
        raise GaitError(f'primitive {prim.name} cannot make the requested move from this state')
    h, rho = chosen
    inv = np.argsort(rho)
    Y = apply_iso2(h, X0[:, rho])
    sup = inv[prim.support]
    new_state = GridState(h @ prim.end_isometry, prim.node_correspondence[rho])
    return Y, sup, new_state


def chain_moves(prim: GaitPrimitive, state: GridState, moves: Sequence[np.ndarray]):
    """Stitch a primitive along a sequence of grid moves (e.g. the moves of an A* result).

    Parameters
    ----------
    prim : GaitPrimitive
    state : GridState
        Symmetric state of the robot before the first move.
    moves : sequence of ndarray
        Per move the triangles it visits, shape (rolls+1, 3, 2) corners or (rolls+1, 2) centroids.

    Returns
    -------
    X : ndarray, shape (K_tot, n, 3)
        Knots of the whole schedule (the shared knot between two moves appears once).
    support : ndarray of int, shape (K_tot, 3)
    tip_knots : list of int
        Knots after which the robot tips (indices into ``X``).
    state : GridState
        Symmetric state after the last move.
    cost : float
        Sum of the primitives' costs (eq. 2.30).
    """
    Xs, sups, tips = [], [], []
    offset = 0
    for c, tri in enumerate(moves):
        Y, sup, state = apply_primitive(prim, state, triangles=np.asarray(tri, float))
        if c > 0:
            Y, sup = Y[1:], sup[1:]
        Xs.append(Y)
        sups.append(sup)
        tips.extend(int(t) + offset for t in prim.tip_knots)
        offset += prim.n_knots - 1
    if not Xs:
        x = state.positions(prim.x0)
        return x[None], np.array([state.support(prim.support[0])]), [], state, 0.0
    return np.concatenate(Xs), np.concatenate(sups), tips, state, float(prim.cost) * len(moves)


# ---------------------------------------------------------------------------------------------
# transition from an arbitrary configuration to the gait's start pose (sec. 2.7.1)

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
        return bool(self.info.get('converged')) and float(self.info.get('max_violation', np.inf)) <= 1e-6


def _automorphisms(edges: np.ndarray, n: int, tubes: Sequence[Sequence[int]] = ()) -> list[np.ndarray]:
    """Vertex permutations ``p`` that map the edge set onto itself (and tubes onto tubes)."""
    import itertools
    E = {frozenset(map(int, e)) for e in edges}
    tube_sets = {frozenset(frozenset(map(int, edges[k])) for k in t) for t in tubes}
    out = []
    for p in itertools.permutations(range(n)):
        p = np.array(p)
        if {frozenset((int(p[a]), int(p[b]))) for a, b in edges} != E:
            continue
        if tube_sets and {frozenset(frozenset((int(p[edges[k][0]]), int(p[edges[k][1]]))) for k in t)
                          for t in tubes} != tube_sets:
            continue
        out.append(p)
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
        raise GaitError(f'support: the feet triangle (sides {np.round(have, 6).tolist()}) is not the gait '
                        f'{prim.name!r} support triangle (sides {np.round(side, 6).tolist()})')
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
        raise GaitError(f'no relabelling of gait {prim.name!r} puts its start pose on the feet {feet}')
    _, state, target = best
    return state, target, float(np.max(np.linalg.norm(target - x, axis=1)))


def transition_primitive(prim: GaitPrimitive, robot: Robot, x: np.ndarray, support: Sequence[int],
                         knots: int | None = None, progress: Callable[[str], None] | None = None,
                         max_iter: int = 300) -> Transition:
    """Transition primitive: from the current configuration to the gait's start pose, no tip.

    The same NLP machinery as the gait primitives (:class:`~truss_planner.gait_nlp.PrimitiveNLP`):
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
    cost, viol, status, conv, it = res.cost, res.max_violation, res.status, res.converged, res.iterations
    return Transition(configurations=X, support=np.array([feet] * K, dtype=np.int64), state=state, cost=float(cost),
                      info={'status': status, 'converged': bool(conv), 'max_violation': float(viol),
                            'iterations': int(it), 'knots': K, 'start_distance': dist,
                            'time_s': float(time.perf_counter() - t0)})


def start_transition(prim: GaitPrimitive, robot: Robot, x: np.ndarray, support: Sequence[int], grid=None,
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
    state, target, dist = place_start_pose(prim, x, support, [list(t.edge_ids) for t in robot.tubes],
                                           tol=tol)
    tri = None
    if grid is not None:
        feet = np.asarray(x, float)[list(support), :2]
        tri = grid.triangle_at(feet.mean(axis=0))
        corners = grid.corners(tri)
        dmin = np.min(np.linalg.norm(feet[:, None, :] - corners[None, :, :], axis=2), axis=1)
        if np.max(dmin) > max(1e-3 * max(1.0, grid.side), float(tol)):
            raise GaitError(f'support: the feet {list(support)} are not on the corners of a grid triangle '
                            f'(off by {np.max(dmin):.4f} m)')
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
    return _replace(plan, configurations=Xc, times=np.arange(Xc.shape[0]) * float(period), support=S,
                    tip_knots=[int(k) + off for k in plan.tip_knots], cost=float(plan.cost) + tr.cost)
