"""Gait primitives of the two-tiered planner (sec. 2.7): specs, optimisation, storage, placement.

A primitive moves the robot from its symmetric configuration on one support triangle to the same
configuration on a neighbouring triangle (``rolls`` = 1), or over several triangles (sec. 2.7.4,
fig. 3.9C punctuated rolling of the isoperimetric octahedron: ``rolls`` = 2), with the node
correspondences changed. It is stored as knot configurations in the *canonical frame*: knot 0 is
the robot's nominal shape ``x0`` on its support ``(a, b, c)``; the first roll is over edge
``(b, c)``.

Modules (one concern each; shared helpers in :mod:`~truss_planner.gait.common` and
:mod:`~truss_planner.gait.isometry`):

=============  ===============================================================================
common         constants, :class:`GaitError`, file locations, tube helpers
isometry       planar isometries (3x3 homogeneous), relabelling match
spec           :class:`GaitSpec` and the library gaits (secs. 2.7.2, 2.7.4)
rolls          :class:`GridState`, virtual rolls (node bookkeeping on the grid)
primitive      :class:`GaitPrimitive`, length ratio, YAML storage
nlp            the sparse NLP over all knots (eqs. 2.30-2.39)
sl1qp          its trust-region S-l1-QP solver
optimise       initial guess, :func:`build_problem`, :func:`optimise_primitive`
placement      :func:`apply_primitive`, :func:`chain_moves` (sec. 2.7.3)
transition     from the current configuration into the start pose (sec. 2.7.1)
=============  ===============================================================================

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
(sec. 2.7.2 and docs/errata.md): N = 40, j* = 20, d_move = 0.075, c = 0.01, limits of sec. 2.6.4,
K5 a regular unit tetrahedron on a face with the centre vertex at its centroid, the octahedron
regular with unit edges; the isoperimetric octahedron keeps its four 3.4 m tubes.
"""
from .common import DISSERTATION, KNOTS_PER_ROLL, GaitError, gait_dir
from .isometry import apply_iso2, iso2, reflection_across
from .optimise import build_problem, optimise_primitive
from .placement import apply_primitive, chain_moves
from .primitive import GaitPrimitive, length_ratio, load_gait, save_gait
from .rolls import GridState, identity_state
from .spec import GaitSpec, gait_specs, spec_by_name
from .transition import (Transition, place_start_pose, prepend_transition, start_transition,
                         transition_primitive)

__all__ = [
    'GaitError', 'GaitSpec', 'GaitPrimitive', 'GridState', 'gait_specs', 'spec_by_name',
    'optimise_primitive', 'save_gait', 'load_gait', 'apply_primitive', 'identity_state',
    'length_ratio', 'iso2', 'apply_iso2', 'reflection_across', 'KNOTS_PER_ROLL',
    'DISSERTATION', 'gait_dir', 'build_problem', 'chain_moves', 'Transition',
    'place_start_pose', 'transition_primitive', 'start_transition', 'prepend_transition',
]
