"""The stored gait primitive: fields, length ratio, YAML storage (sec. 2.7).

A primitive is stored as knot configurations in the *canonical frame*: knot 0 is the robot's
nominal shape ``x0`` on its support ``(a, b, c)``; the first roll is over edge ``(b, c)``.

Notation
--------
X^j          knot j, ``configurations[j]`` ``(n, 3)``, j = 0..N (N = 40 per roll)
j*           tipping knots (20, 60, ...): centre of mass on the tipping edge (eq. 2.34)
pi_end       ``node_correspondence``: ``X^N[i] = G_end(x0[pi_end[i]])`` with ``G_end`` the planar
             isometry ``end_isometry`` (3x3 homogeneous, acts on x, y)
J            ``cost``: eq. 2.30, ``sum_j ||L(x^j) - L(x^{j-1})||^2``
L_max/L_min  :func:`length_ratio`, longest over shortest actuator length (sec. 2.7.2)
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from .common import GaitError

__all__ = ['GaitPrimitive', 'length_ratio', 'save_gait', 'load_gait']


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
        'info': {k: (float(v) if isinstance(v, (np.floating, float)) else v)
                 for k, v in prim.info.items()},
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
        raise GaitError(f'{path}: support: expected (K, 3) vertex indices < {n}, got shape '
                        f'{sup.shape}')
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
