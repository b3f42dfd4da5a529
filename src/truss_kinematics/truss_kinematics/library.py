"""Builders of the shipped library robots (``config/robots/*.yaml`` of this package), so the
geometry of every file is documented and reproducible:
``python -m truss_kinematics.library --write src/truss_kinematics/config/robots``.

- ``octahedron``: regular octahedron from four 3.4 m triangular tubes (sec. 3.5.2), standing on a
  tube face. The four tubes are one colour class of the octahedron's 2-colourable faces, so every
  edge is in exactly one tube and every vertex carries two modules (12 modules, 4 passive).
- ``octahedron_small``: the same isoperimetric octahedron from four 2.4 m tubes (another size, same
  roller modules: the same minimum edge and collision distance).
- ``octahedron_lar``: the same shape as a linear-actuator truss.
- ``k5``: regular unit tetrahedron standing on a face plus a centre vertex at its centroid
  (sec. 2.7, docs/errata.md), complete graph (10 edges).
- ``triangle3_2d``: three 3.4 m triangular tubes joined pairwise at revolute joints (sec. 3.5.1):
  6 vertices, 9 edges (the subdivided triangle without a centre tube), 9 modules (3 passive);
  ``plane: floor`` (it moves on casters on the floor).
- ``single_tube_2d``: the same graph routed by one 6.8 m tube along an Euler circuit, 9 stops:
  8 active + 1 passive modules (sec. 3.5.1); ``plane: floor``.
- ``truss_fig45_2d``: 6-vertex 9-edge 2D truss of fig. 4.5 (three bottom vertices, two middle,
  one top = "node 6" = index 5); support: bottom left (x, y fixed) and bottom centre (y fixed);
  ``plane: vertical`` (standing on the ground y = 0 under gravity).
- ``random7``: seeded random minimally rigid 7-vertex robot (sec. 2.6.4), see
  :mod:`truss_kinematics.random_robot`.
- ``tetrakis``: isoperimetric tetrakis hexahedron (a cube with a pyramid on every face) from twelve
  3.4 m triangular tubes, standing on a face: 14 vertices, 36 edges, 36 modules (12 passive).
- ``disdyakis``: isoperimetric disdyakis dodecahedron (the cube's barycentric subdivision) from
  twenty-four 3.4 m tubes: 26 vertices, 72 edges, 72 modules (24 passive); rigidity limit 0.001
  (its best worst-case index is 0.0024, under the octahedron's 0.005).
- ``icosahedron_lar``: regular icosahedron as a linear-actuator truss (edge as the octahedron's,
  30 actuators, 12 vertex agents); it has no isoperimetric form (every vertex has odd degree, see
  :mod:`truss_kinematics.polyhedra`).

Isoperimetric limits: minimum edge 0.28 m (fixed by the roller module, sec. 3.5.1), maximum edge =
tube length minus the minimum of the other edges of the tube, tube diameter 0.1 m as collision
distance.
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

__all__ = ['library_dicts', 'write_library', 'octahedron_nodes']

ISO_LMIN = 0.28


def _limits(length_min, length_max, collision, angle=10.0, rigidity=0.005, move=0.075):
    return {'length_min': float(length_min), 'length_max': float(length_max),
            'collision_distance': float(collision), 'angle_min_deg': float(angle),
            'rigidity_index_min': float(rigidity), 'move_max': float(move)}


def octahedron_nodes(a: float) -> np.ndarray:
    """Regular octahedron of edge ``a`` standing on a face: bottom 0, 1, 2 (z = 0), top 3, 4, 5."""
    r = a / math.sqrt(3.0)
    h = a * math.sqrt(2.0 / 3.0)
    bottom = [(-90.0, 0.0), (30.0, 0.0), (150.0, 0.0)]
    top = [(90.0, h), (210.0, h), (330.0, h)]
    return np.array([[r * math.cos(math.radians(t)), r * math.sin(math.radians(t)), z]
                     for t, z in bottom + top])


OCTA_EDGES = [[0, 1], [1, 2], [2, 0], [3, 4], [4, 5], [5, 3], [3, 1], [3, 2], [4, 2], [4, 0],
              [5, 0], [5, 1]]
OCTA_TUBES = [[0, 1, 2], [3, 4, 2], [4, 5, 0], [5, 3, 1]]
TRI_EDGES = [[0, 1], [1, 5], [5, 0], [2, 3], [3, 1], [1, 2], [4, 5], [5, 3], [3, 4]]


def _triforce_nodes(a: float) -> np.ndarray:
    s = math.sqrt(3.0) / 2.0
    return np.array([[0.0, 0.0], [a, 0.0], [2 * a, 0.0], [1.5 * a, s * a], [a, 2 * s * a],
                     [0.5 * a, s * a]])


def _round(x: np.ndarray) -> list:
    return [[float(round(v, 12)) for v in row] for row in np.asarray(x)]


def library_dicts() -> dict[str, dict]:
    """All library robots except ``random7`` as YAML-ready dicts keyed by name."""
    out = {}
    a = 3.4 / 3.0
    x = octahedron_nodes(a)
    out['octahedron'] = {
        'name': 'octahedron', 'dim': 3, 'nodes': _round(x), 'edges': OCTA_EDGES,
        'tubes': [{'stops': s, 'length': 3.4} for s in OCTA_TUBES],
        'support': [0, 1, 2],
        'limits': _limits(ISO_LMIN, 3.4 - 2 * ISO_LMIN, 0.1, move=0.05),
    }
    t_small = 2.4
    out['octahedron_small'] = {
        'name': 'octahedron_small', 'dim': 3, 'nodes': _round(octahedron_nodes(t_small / 3.0)),
        'edges': OCTA_EDGES, 'tubes': [{'stops': s, 'length': t_small} for s in OCTA_TUBES],
        'support': [0, 1, 2],
        'limits': _limits(ISO_LMIN, round(t_small - 2 * ISO_LMIN, 12), 0.1, move=0.05),
    }
    out['octahedron_lar'] = {
        'name': 'octahedron_lar', 'dim': 3, 'nodes': _round(x), 'edges': OCTA_EDGES,
        'support': [0, 1, 2],
        'limits': _limits(0.5, 4.0, 0.15),
    }
    r = 1.0 / math.sqrt(3.0)
    h = math.sqrt(2.0 / 3.0)
    base = [[r * math.cos(math.radians(t)), r * math.sin(math.radians(t)), 0.0]
            for t in (-90.0, 30.0, 150.0)]
    k5 = np.array(base + [[0.0, 0.0, h], [0.0, 0.0, h / 4.0]])
    out['k5'] = {
        'name': 'k5', 'dim': 3, 'nodes': _round(k5),
        'edges': [[i, j] for i in range(5) for j in range(i + 1, 5)], 'support': [0, 1, 2],
        'limits': _limits(0.5, 4.0, 0.15),
    }
    out['triangle3_2d'] = {
        'name': 'triangle3_2d', 'dim': 2, 'plane': 'floor', 'nodes': _round(_triforce_nodes(a)),
        'edges': TRI_EDGES,
        'tubes': [{'stops': [0, 1, 5], 'length': 3.4}, {'stops': [2, 3, 1], 'length': 3.4},
                  {'stops': [4, 5, 3], 'length': 3.4}],
        'support': [0, 1],
        'limits': _limits(ISO_LMIN, 3.4 - 2 * ISO_LMIN, 0.1, move=0.05),
    }
    out['single_tube_2d'] = {
        'name': 'single_tube_2d', 'dim': 2, 'plane': 'floor',
        'nodes': _round(_triforce_nodes(6.8 / 9.0)),
        'edges': TRI_EDGES,
        'tubes': [{'stops': [0, 1, 2, 3, 4, 5, 1, 3, 5], 'length': 6.8}],
        'support': [0, 1],
        'limits': _limits(ISO_LMIN, 6.8 - 8 * ISO_LMIN, 0.1, move=0.05),
    }
    s = math.sqrt(3.0) / 2.0
    out['truss_fig45_2d'] = {
        'name': 'truss_fig45_2d', 'dim': 2, 'plane': 'vertical',
        'nodes': _round([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [0.5, s], [1.5, s], [1.0, 2 * s]]),
        'edges': [[0, 1], [1, 2], [0, 3], [1, 3], [1, 4], [2, 4], [3, 4], [3, 5], [4, 5]],
        'support': [0, 1],
        'limits': _limits(0.5, 4.0, 0.15),
    }
    from .polyhedra import disdyakis_dodecahedron, icosahedron, polyhedron_robot, \
        tetrakis_hexahedron
    out['tetrakis'] = polyhedron_robot('tetrakis', tetrakis_hexahedron(), 3.4, tubes=True)
    out['disdyakis'] = polyhedron_robot('disdyakis', disdyakis_dodecahedron(), 3.4, tubes=True,
                                        rigidity_index_min=0.001)
    out['icosahedron_lar'] = polyhedron_robot('icosahedron_lar', icosahedron(), a, tubes=False)
    return out


def _dump(d: dict) -> str:
    """Compact YAML (flow lists per node/edge), floats always written with a decimal point."""
    def fl(v):
        t = repr(float(v))
        return t if ('.' in t or 'e' in t) else t + '.0'

    lines = [f"name: {d['name']}", f"dim: {d['dim']}"]
    if 'plane' in d:
        lines.append(f"plane: {d['plane']}")
    lines.append('nodes:')
    lines += ['  - [' + ', '.join(fl(v) for v in p) + ']' for p in d['nodes']]
    lines.append('edges:')
    lines += [f'  - [{i}, {j}]' for i, j in d['edges']]
    if d.get('tubes'):
        lines.append('tubes:')
        for t in d['tubes']:
            lines.append('  - stops: [' + ', '.join(str(v) for v in t['stops']) + ']')
            if 'length' in t:
                lines.append(f"    length: {fl(t['length'])}")
    lines.append('support: [' + ', '.join(str(v) for v in d['support']) + ']')
    if 'mass' in d:
        lines.append('mass: {per_node: [' + ', '.join(fl(v) for v in d['mass']['per_node']) + ']}')
    lines.append('limits:')
    lines += [f'  {k}: {fl(v)}' for k, v in d['limits'].items()]
    return '\n'.join(lines) + '\n'


def write_library(directory: str | Path, include_random: bool = True) -> list[Path]:
    """Write every library robot to ``directory`` (returns the paths written)."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    robots = library_dicts()
    if include_random:
        from .random_robot import random7_dict
        robots['random7'] = random7_dict()
    paths = []
    for name, d in robots.items():
        p = directory / f'{name}.yaml'
        header = (f'# {name}: generated by `python -m truss_kinematics.library --write` (see '
                  'truss_kinematics/library.py)\n')
        p.write_text(header + _dump(d))
        paths.append(p)
    return paths


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description='Write the library robots (config/robots/*.yaml).')
    ap.add_argument('--write', metavar='DIR', required=True,
                    help='output directory, e.g. src/truss_kinematics/config/robots')
    ap.add_argument('--no-random', action='store_true',
                    help='skip random7 (needs the constraint checks)')
    args = ap.parse_args(argv)
    for p in write_library(args.write, include_random=not args.no_random):
        print(p)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
