"""Optimising a gait primitive (eqs. 2.30-2.38, eq. 2.39 when periodic; sec. 2.7.2).

The NLP (:class:`~truss_planner.gait.nlp.PrimitiveNLP`) over all knots is solved by the S-l1-QP
of :mod:`truss_planner.gait.sl1qp`. The initial guess is a feasible tipping shape rolled rigidly
onto the next support and interpolated (docs/errata.md); multi-roll and periodic gaits start
from the stitched one-roll primitive.

Notation
--------
x0           symmetric configuration, ``(n, 3)``, support ``(a, b, c)`` on z = 0
X^j          knot j, j = 0..N (N = 40 per roll); ``K = N + 1`` knots
j*           tipping knots (20, 60, ...): centre of mass on the tipping edge (eq. 2.34)
X_t, X_r     tipping shape of the first roll and its rigid roll onto the next support
s            landing vertex of a roll
h, rho       placement of a roll: robot vertex i follows ``h(X^j[rho[i]])``
Q, t         rigid link of a periodic gait, ``x^N[i] = Q x^0[sigma[i]] + t`` (eq. 2.39)
J            cost of eq. 2.30, ``sum_j ||L(x^j) - L(x^{j-1})||^2``
"""
from __future__ import annotations

import math
import time
from dataclasses import replace
from collections.abc import Callable

import numpy as np

from .common import KNOTS_PER_ROLL, GaitError, _tube_edges, _tube_lengths
from .isometry import apply_iso2
from .nlp import PeriodicLink, PrimitiveNLP, TipSpec
from .placement import apply_primitive
from .primitive import GaitPrimitive, length_ratio
from .rolls import _roll_sequence, _support_triangle
from .sl1qp import SQPResult, solve_sl1qp
from .spec import GaitSpec

__all__ = ['build_problem', 'optimise_primitive']


def _rigid_roll(X: np.ndarray, c1: np.ndarray, c2: np.ndarray, s: int,
                towards: np.ndarray) -> np.ndarray:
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
    and its rigid roll onto the next support (the initial guess of docs/errata.md)."""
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
                       rigidity=spec.rigidity, move_max=1e3, tip_c=spec.tip_c,
                       landing_clearance=spec.landing_clearance)
    # only a starting guess: a loose stationarity test is enough (feasibility is still 1e-6)
    res = solve_sl1qp(nlp, max_iter=100, delta0=0.05, ftol_flat=1e-4)
    X = nlp.x_of(res.z)
    if progress:
        progress(f'  tipping shape: status {res.status}, viol {res.max_violation:.1e}, '
                 f'{res.iterations} it, {res.time_s:.2f} s')
    return X[1], X[2], res


def _stitched(one_step: GaitPrimitive, seq) -> list[np.ndarray]:
    """The one-step primitive placed on each roll of a canonical roll sequence (a feasible
    trajectory through the symmetric configurations), one ``(41, n, 3)`` array per roll."""
    out = []
    for rr in seq:
        Y, _, new_state = apply_primitive(one_step, rr['state_before'], tip_edge=tuple(rr['edge']))
        if not np.allclose(Y[-1], rr['state_after'].positions(one_step.x0), atol=1e-8):
            raise GaitError('stitched one-step primitive does not end in the expected '
                            'configuration')
        out.append(Y)
    return out


def build_problem(spec: GaitSpec, progress=None, one_step: GaitPrimitive | None = None):
    """Build the NLP (eqs. 2.30-2.38, or 2.39 when periodic) and its initial guess.

    Without ``one_step`` the guess is the feasible tipping shape rolled rigidly onto the next
    support and interpolated (docs/errata.md). With ``one_step``
    (the optimised one-roll primitive of the same gait) multi-roll and periodic problems start from
    the stitched one-step primitives, which are feasible for them.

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
            tips.append(TipSpec(r * kpr, tuple(seq[r]['edge']), s,
                                ph_tri[r + 1][list(ph_sup[r + 1]).index(s)]))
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
                piece = np.concatenate([Ys[r][half:], Ys[r + 1][1:half + 1]])  # 41 knots, tip first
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
            raise GaitError(f'{spec.name}: a periodic gait over {P} rolls needs the one-step '
                            'primitive as a guess')
        nlp = PrimitiveNLP(robot.edges, robot.mass, robot.limits, K, supports, triangles, {}, guess,
                           tips, _tube_edges(robot), _tube_lengths(robot), rigidity=spec.rigidity,
                           move_max=spec.move_max, tip_c=spec.tip_c, periodic=link,
                           landing_clearance=spec.landing_clearance)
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
        tips.append(TipSpec(tip_knots[r], tuple(rr['edge']), s,
                            tri_next[list(phase_sup[r + 1]).index(s)]))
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
                       rigidity=spec.rigidity, move_max=spec.move_max, tip_c=spec.tip_c,
                       landing_clearance=spec.landing_clearance)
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
        one_step = optimise_primitive(replace(spec, rolls=1, periodic=False,
                                              knots_per_roll=KNOTS_PER_ROLL,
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
