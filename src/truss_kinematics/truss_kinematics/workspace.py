"""``trussbot workspace``: the workspace comparison of fig. 3.14 (sec. 3.6.1).

Three 2D triangle robots; node 0 is pinned at the origin, the reachable positions of the top node
(node 2, "Node 2" of fig. 3.14) are compared (upper half plane, the triangle keeps its orientation):

A  isoperimetric triangle, one tube of perimeter 3 m (the maximum perimeter of the truss robots),
   two active roller modules (nodes 1 and 2) and a passive one (node 0); every edge >= 0.5 m.
   Minimal 2D contact: node 0 fixed, node 1 slides along the ground (x).
B  truss with linear actuators on the two edges 0-2 and 1-2 (0.5 m to 1 m), nodes 0 and 1 pinned
   1 m apart (so its maximum perimeter is also 3 m).
C  truss with a linear actuator on every edge (0.5 m to 1 m), same contact as A.

For a top-node position p = (x, y), A is reachable iff the tube closes with all edges >= 0.5:
with ``L1 = |p|``, ``S = 3 - L1``, the base length solving ``L3 + |p - (L3, 0)| = S`` is
``L3 = (S^2 - L1^2) / (2 (S - x))`` (unique: the left side increases with L3), and
``L2 = S - L3``. C is reachable iff some base length L3 in [0.5, 1] puts ``|p - (L3, 0)|`` in
[0.5, 1] (``|p|`` in [0.5, 1]); B iff ``|p|`` and ``|p - (1, 0)|`` are in [0.5, 1].

Manipulability (Yoshikawa, sec. 3.6.1) of node 2: ``sqrt(det(J_p J_p^T))`` with J_p the node-2
rows of the input Jacobian: A ``J_theta`` (eq. 3.15, unit roller rates ``s_dot``), B and C
``J_L`` (eq. 3.12, unit actuator rates); for C the redundant base length is chosen to maximise
it, as the text does. The dissertation reports A/C = 3.4 and A/B = 6.8.
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ['WorkspaceResult', 'compute_workspaces', 'annulus_intersection_area', 'triangle_robots',
           'manipulability_A', 'manipulability_truss']

L_MIN = 0.5
L_MAX = 1.0
PERIMETER = 3.0
BASE_B = 1.0


@dataclass
class WorkspaceResult:
    """Grids, masks, areas and manipulability fields of the three robots.

    Attributes
    ----------
    xs, ys : ndarray
        Grid cell centres [m].
    masks : dict of str -> ndarray of bool, shape (len(ys), len(xs))
    areas : dict of str -> float
        Workspace areas [m^2] (upper half plane).
    mu : dict of str -> ndarray
        Manipulability of node 2 (NaN outside the workspace).
    h : float
        Grid spacing [m].
    """

    xs: np.ndarray
    ys: np.ndarray
    masks: dict
    areas: dict
    mu: dict
    h: float

    @property
    def ratios(self) -> dict:
        return {'A/C': self.areas['A'] / self.areas['C'], 'A/B': self.areas['A'] / self.areas['B'],
                'C/B': self.areas['C'] / self.areas['B']}


def _lens(r1: float, r2: float, d: float) -> float:
    """Area of the intersection of two discs of radii r1, r2 at centre distance d."""
    if d >= r1 + r2:
        return 0.0
    if d <= abs(r1 - r2):
        return float(np.pi * min(r1, r2) ** 2)
    a1 = r1 * r1 * np.arccos((d * d + r1 * r1 - r2 * r2) / (2 * d * r1))
    a2 = r2 * r2 * np.arccos((d * d + r2 * r2 - r1 * r1) / (2 * d * r2))
    k = 0.5 * np.sqrt((-d + r1 + r2) * (d + r1 - r2) * (d - r1 + r2) * (d + r1 + r2))
    return float(a1 + a2 - k)


def annulus_intersection_area(r_in: float, r_out: float, d: float) -> float:
    """Exact area of the intersection of two equal annuli ``r_in <= |p - c_i| <= r_out`` whose
    centres are ``d`` apart (inclusion-exclusion over disc lenses): robot B's full workspace."""
    return (_lens(r_out, r_out, d) - 2 * _lens(r_out, r_in, d) + _lens(r_in, r_in, d))


def _mask_A(X, Y):
    L1 = np.hypot(X, Y)
    S = PERIMETER - L1
    with np.errstate(divide='ignore', invalid='ignore'):
        L3 = (S * S - L1 * L1) / (2.0 * (S - X))
    L2 = S - L3
    ok = (L1 >= L_MIN) & (S > X) & (L3 >= L_MIN) & (L2 >= L_MIN)
    return ok, L3


def _annulus(X, Y, cx):
    d = np.hypot(X - cx, Y)
    return (d >= L_MIN) & (d <= L_MAX)


def triangle_robots():
    """The three robots as :class:`~truss_kinematics.model.Robot` objects in a nominal shape
    (used to cross-check the batched Jacobians against the library)."""
    from .model import robot_from_dict
    s3 = np.sqrt(3.0) / 2.0
    lim = {'length_min': L_MIN, 'length_max': 2.0}
    a = robot_from_dict({'name': 'fig314_A', 'dim': 2, 'plane': 'floor',
                         'nodes': [[0.0, 0.0], [1.0, 0.0], [0.5, s3]],
                         'edges': [[0, 1], [1, 2], [2, 0]],
                         'tubes': [{'stops': [0, 1, 2], 'length': 3.0}],
                         'support': [0, 1], 'limits': lim}, '<fig 3.14 A>')
    b = robot_from_dict({'name': 'fig314_B', 'dim': 2, 'plane': 'floor',
                         'nodes': [[0.0, 0.0], [1.0, 0.0], [0.5, s3]],
                         'edges': [[0, 2], [1, 2]], 'support': [0, 1], 'limits': lim},
                        '<fig 3.14 B>')
    c = robot_from_dict({'name': 'fig314_C', 'dim': 2, 'plane': 'floor',
                         'nodes': [[0.0, 0.0], [1.0, 0.0], [0.5, s3]],
                         'edges': [[0, 1], [1, 2], [2, 0]], 'support': [0, 1], 'limits': lim},
                        '<fig 3.14 C>')
    return a, b, c


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def manipulability_A(p: np.ndarray, L3: np.ndarray) -> np.ndarray:
    """Node-2 manipulability of robot A, batched over positions ``p`` (k, 2) with base ``L3`` (k,).

    Edges (tube order, stop 0 = passive node 0): e0 = 0->1, e1 = 1->2, e2 = 2->0. Active modules:
    stop 1 (node 1), stop 2 (node 2). Unknowns: x_dot of node 1 (x only: y fixed) and node 2.
    Rows: L_dot = R x_dot restricted to the free coordinates; J = R_free^{-1} B_a^T.
    """
    p = np.atleast_2d(p)
    k = p.shape[0]
    b = np.stack([L3, np.zeros(k)], axis=1)
    u01 = _unit(b)                     # direction 0->1
    u12 = _unit(p - b)                 # 1->2
    u20 = _unit(-p)                    # 2->0
    # free coordinates: [b_x, p_x, p_y]
    Rf = np.zeros((k, 3, 3))
    Rf[:, 0, 0] = u01[:, 0]            # L01_dot = u01 . b_dot
    Rf[:, 1, 0] = -u12[:, 0]           # L12_dot = u12 . (p_dot - b_dot)
    Rf[:, 1, 1:] = u12
    Rf[:, 2, 1:] = -u20                # L20_dot = u20 . (0 - p_dot)
    # B^T columns of the active modules (stop 1, stop 2): edge k has -1 at stop k, +1 at stop k+1
    BaT = np.array([[1.0, 0.0], [-1.0, 1.0], [0.0, -1.0]])
    J = np.linalg.solve(Rf, np.broadcast_to(BaT, (k, 3, 2)))
    Jp = J[:, 1:, :]
    return np.sqrt(np.clip(np.linalg.det(Jp @ np.swapaxes(Jp, 1, 2)), 0.0, None))


def manipulability_truss(p: np.ndarray, L3: np.ndarray, base_actuated: bool) -> np.ndarray:
    """Node-2 manipulability of the truss robots, batched.

    ``base_actuated=False`` (B): base pinned at length ``L3``, inputs the two edge rates;
    J_p = [u02^T; u12^T]^{-1}. ``True`` (C): node 1 slides on x, three inputs.
    """
    p = np.atleast_2d(p)
    k = p.shape[0]
    b = np.stack([L3, np.zeros(k)], axis=1)
    u02 = _unit(p)
    u12 = _unit(p - b)
    if not base_actuated:
        M = np.stack([u02, u12], axis=1)                       # L_dot = M p_dot
        return np.abs(1.0 / np.linalg.det(M))
    u01 = _unit(b)
    Rf = np.zeros((k, 3, 3))                                   # free: [b_x, p_x, p_y]
    Rf[:, 0, 0] = u01[:, 0]
    Rf[:, 1, 0] = -u12[:, 0]
    Rf[:, 1, 1:] = u12
    Rf[:, 2, 1:] = u02
    J = np.linalg.inv(Rf)                                      # x_free_dot = J L_dot
    Jp = J[:, 1:, :]
    return np.sqrt(np.clip(np.linalg.det(Jp @ np.swapaxes(Jp, 1, 2)), 0.0, None))


def compute_workspaces(h: float = 0.005, n_base: int = 101, progress=None) -> WorkspaceResult:
    """Masks, areas and manipulability of the three robots on a grid of spacing ``h``.

    Parameters
    ----------
    h : float
        Grid spacing [m]; areas converge as O(h).
    n_base : int
        Samples of robot C's free base length in [0.5, 1] m.
    progress : callable, optional
        Called with a short text per stage.
    """
    xs = np.arange(-2.5, 3.0, h) + h / 2            # A reaches |p| <= 2 (two edges >= 0.5)
    ys = np.arange(0.0, 2.0, h) + h / 2
    X, Y = np.meshgrid(xs, ys)
    say = progress or (lambda s: None)
    say('robot A (isoperimetric)')
    mA, L3A = _mask_A(X, Y)
    say('robot B (two actuators, pinned)')
    mB = _annulus(X, Y, 0.0) & _annulus(X, Y, BASE_B)
    say('robot C (three actuators)')
    mC = np.zeros_like(mA)
    muC = np.full(X.shape, -np.inf)
    r0 = _annulus(X, Y, 0.0)
    for i, l3 in enumerate(np.linspace(L_MIN, L_MAX, n_base)):
        ok = r0 & _annulus(X, Y, l3)
        if ok.any():
            pts = np.stack([X[ok], Y[ok]], axis=1)
            mu = manipulability_truss(pts, np.full(len(pts), l3), True)
            cur = muC[ok]
            muC[ok] = np.maximum(cur, mu)
        mC |= ok
        if i % 25 == 0:
            say(f'  base length {l3:.3f} m ({i + 1}/{n_base})')
    muC[~mC] = np.nan
    say('manipulability A and B')
    muA = np.full(X.shape, np.nan)
    pts = np.stack([X[mA], Y[mA]], axis=1)
    muA[mA] = manipulability_A(pts, L3A[mA])
    muB = np.full(X.shape, np.nan)
    pts = np.stack([X[mB], Y[mB]], axis=1)
    muB[mB] = manipulability_truss(pts, np.full(len(pts), BASE_B), False)
    cell = h * h
    areas = {'A': float(mA.sum() * cell), 'B': float(mB.sum() * cell), 'C': float(mC.sum() * cell)}
    return WorkspaceResult(xs=xs, ys=ys, masks={'A': mA, 'B': mB, 'C': mC}, areas=areas,
                           mu={'A': muA, 'B': muB, 'C': muC}, h=h)


def plot(res: WorkspaceResult, out: Path) -> Path:
    """PNG: the three workspaces (outlines over each other) and manipulability maps of A, B, C."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    ext = [res.xs[0] - res.h / 2, res.xs[-1] + res.h / 2, res.ys[0] - res.h / 2,
           res.ys[-1] + res.h / 2]
    fig, axes = plt.subplots(2, 2, figsize=(12, 7.5), constrained_layout=True)
    ax = axes[0, 0]
    colours = {'A': 'tab:blue', 'C': 'tab:orange', 'B': 'tab:green'}
    for key in ('A', 'C', 'B'):
        ax.contourf(res.xs, res.ys, res.masks[key].astype(float), levels=[0.5, 1.5],
                    colors=[colours[key]], alpha=0.45)
        ax.contour(res.xs, res.ys, res.masks[key].astype(float), levels=[0.5],
                   colors=[colours[key]])
    ax.plot([0, BASE_B], [0, 0], 'k^', ms=8)
    ax.set_title('workspace of node 2: A {:.3f}, C {:.3f}, B {:.3f} m$^2$\nA/C = {:.2f}, A/B = '
                 '{:.2f} (text: 3.4, 6.8)'.format(
        res.areas['A'], res.areas['C'], res.areas['B'], res.ratios['A/C'], res.ratios['A/B']))
    ax.set_aspect('equal')
    ax.set_xlim(-1.2, 1.7)
    ax.set_ylim(-0.05, 1.3)
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    from matplotlib.colors import LogNorm
    allmu = np.concatenate([res.mu[k][np.isfinite(res.mu[k])] for k in 'ABC'])
    norm = LogNorm(vmin=max(np.nanpercentile(allmu, 1), 1e-3), vmax=np.nanpercentile(allmu, 97))
    for ax, key, title in ((axes[0, 1], 'A', 'A: isoperimetric (J_theta, unit s_dot)'),
                           (axes[1, 0], 'B', 'B: two actuators, pinned base'),
                           (axes[1, 1], 'C', 'C: three actuators (max over base length)')):
        im = ax.imshow(res.mu[key], origin='lower', extent=ext, norm=norm, cmap='viridis')
        ax.set_xlim(-1.2, 1.7)
        ax.set_ylim(0.0, 1.3)
        ax.set_title(f'manipulability of node 2, {title}')
        ax.set_aspect('equal')
        ax.set_xlabel('x [m]')
        fig.colorbar(im, ax=ax, shrink=0.8, label='mu (log scale)')
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='trussbot workspace',
                                 description='Workspace comparison of fig. 3.14: areas, ratios '
                                             'and a PNG.')
    ap.add_argument('--out', type=Path, default=Path('runs') / 'workspace' / 'fig3_14.png',
                    help='PNG path')
    ap.add_argument('--grid', type=float, default=0.005, help='grid spacing [m] (default 0.005)')
    ap.add_argument('--json', action='store_true', help='print the numbers as JSON')
    ap.add_argument('--no-plot', action='store_true')
    args = ap.parse_args(argv)
    if not 1e-4 <= args.grid <= 0.1:
        print('workspace: --grid must be in [1e-4, 0.1] m', file=sys.stderr)
        return 2
    res = compute_workspaces(args.grid,
                             progress=lambda s: print(f'[workspace] {s}', file=sys.stderr))
    exact_B = annulus_intersection_area(L_MIN, L_MAX, BASE_B) / 2.0
    out = None if args.no_plot else plot(res, args.out)
    rep = {'areas_m2': res.areas, 'ratios': res.ratios, 'exact_area_B_m2': exact_B,
           'grid_m': args.grid,
           'reported_ratios': {'A/C': 3.4, 'A/B': 6.8}, 'png': None if out is None else str(out),
           'mu_median': {k: float(np.nanmedian(res.mu[k])) for k in 'ABC'}}
    if args.json:
        print(json.dumps(rep, indent=2))
    else:
        print(f"workspace areas of node 2 (grid {args.grid} m): A (isoperimetric) "
              f"{res.areas['A']:.4f} m^2, C (3 actuators) {res.areas['C']:.4f} m^2, B (2 "
              f"actuators) {res.areas['B']:.4f} m^2 "
              f"(exact {exact_B:.4f})")
        print(f"ratios: A/C = {res.ratios['A/C']:.2f} (dissertation 3.4), A/B = "
              f"{res.ratios['A/B']:.2f} (dissertation 6.8), C/B = {res.ratios['C/B']:.2f}")
        if out is not None:
            print(f'plot: {out}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
