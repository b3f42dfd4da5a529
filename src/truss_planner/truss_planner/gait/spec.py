"""What to optimise: gait specifications and the library gaits (secs. 2.7.2, 2.7.4).

Gait specs used by the dissertation (sec. 2.7.2 and docs/errata.md): N = 40 knot intervals per
roll, j* = 20, d_move = 0.075, c = 0.01, limits of sec. 2.6.4, K5 a regular unit tetrahedron on a
face with the centre vertex at its centroid, the octahedron regular with unit edges; the
isoperimetric octahedron keeps its four 3.4 m tubes and rolls twice (fig. 3.9C punctuated
rolling).

Notation
--------
x0           symmetric (nominal) configuration, ``(n, 3)``, support ``(a, b, c)`` on z = 0
sigma        one-roll node correspondence: end vertex i plays role sigma[i] of the start,
             ``X^N[i] = Refl_bc(x0[sigma[i]])`` (fig. 2.7: reflection across line 23)
d_move, c    node move bound (eq. 2.27) and edge-length change bound across a tip (eq. 2.37)
periodic     straight-line repeating gait (eq. 2.39)
rigidity     enforce eq. 2.17 (not for K5, Theorem 2)
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from truss_kinematics.model import Robot, library_dir, load_robot

from .common import KNOTS_PER_ROLL, GaitError

__all__ = ['GaitSpec', 'gait_specs', 'spec_by_name']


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
    landing_clearance : float
        Height [m] every vertex but the new feet keeps above the ground at the knot after each
        tip (0: eq. 2.25 alone). A landing where a fourth vertex nearly touches too (the stored
        ``k5_roll``: 2.6 cm) lands on either vertex under a centimetre of shape error; a
        clearance makes the landing vertex unambiguous for a tracked, noisy execution.
    description : str
    knots_per_roll : int
        Knot intervals per roll (40: N_steps of sec. 2.7.2).
    pattern : {'straight', 'vertex'}
        Roll sequence: ``'straight'`` along a strip (the map between consecutive (triangle, tipping
        edge) pairs is a glide reflection); ``'vertex'``: the same first triangles, but the map is
        the rotation about the kept vertex, so the robot circles that vertex (only for comparisons).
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
    landing_clearance: float = 0.0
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
        (default: the installed robot library, :func:`truss_kinematics.model.library_dir`).

    Returns
    -------
    dict of str -> GaitSpec
    """
    rd = Path(robots_dir) if robots_dir is not None else library_dir()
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
                                description='K5 rolling gait: the centre vertex stays the centre '
                                            '(fig. 2.7B)')
    specs['k5_evert'] = GaitSpec('k5_evert', k5, x, _swap(k5.n, a, centre), rigidity=False,
                                 description='K5 everting gait: the centre vertex lands, the top '
                                             'stays (fig. 2.7C)')
    octl = load_robot(rd / 'octahedron_lar.yaml')
    x = np.asarray(octl.x0, float)
    L = np.linalg.norm(x[octl.edges[:, 0]] - x[octl.edges[:, 1]], axis=1)
    x = x / L.max()
    a = octl.support[0]
    specs['octahedron_roll'] = GaitSpec('octahedron_roll', octl, x,
                                        _swap(octl.n, a, _antipode(octl, a)),
                                        rigidity=True,
                                        description='octahedron rolling gait (fig. 2.8 bottom)')
    oct_iso = load_robot(rd / 'octahedron.yaml')
    x = np.asarray(oct_iso.x0, float)
    a = oct_iso.support[0]
    specs['octahedron_iso_roll'] = GaitSpec(
        'octahedron_iso_roll', oct_iso, x, _swap(oct_iso.n, a, _antipode(oct_iso, a)), rolls=2,
        rigidity=True, move_max=oct_iso.limits.move_max,
        description='isoperimetric octahedron punctuated rolling: tube face -> gap face -> '
                    'tube face (fig. 3.9C), tube lengths conserved')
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
