"""``trussbot inspect ROBOT.yaml [--json]``: check a robot design file.

Prints rigidity (infinitesimal, minimal, over-constrained, internal flexes, worst-case rigidity
index), the number of independent inputs and the mobility, the modules (isoperimetric robots),
the tube lengths and every violated feasibility constraint. ``--json`` prints one JSON object
(keys in :func:`truss_kinematics.design.analyze`).

Exit status: 0 for a valid file whatever it finds (also when infeasible or not rigid), 2 for an
invalid file, with the message on stderr (no traceback).
"""
from __future__ import annotations

import argparse
import json
import sys

from .design import analyze
from .model import RobotModelError, load_robot


def _human(rep: dict) -> str:
    def yes(b):
        return 'yes' if b else 'no'
    lines = [f"robot {rep['name']} ({rep['dim']}D) from {rep['source']}",
             f"  vertices {rep['vertices']}, edges {rep['edges']}"]
    if rep['n_modules']:
        lines.append(f"  modules {rep['n_modules']} ({rep['active_modules']} active, "
                     f"{rep['passive_modules']} passive)")
        for m in rep['modules']:
            lines.append(f"    module {m['id']}: vertex {m['vertex']}, tube {m['tube']} stop "
                         f"{m['stop']}"
                         + (' (passive)' if m['passive'] else ''))
        lines.append('  tube lengths ' + ', '.join(f'{v:.4f}' for v in rep['tube_lengths']) + ' m')
    lines += [
        f"  infinitesimally rigid: {yes(rep['infinitesimally_rigid'])}"
        f" (rank R {rep['rigidity_rank']}, internal flexes {rep['internal_flexes']})",
        f"  minimally rigid: {yes(rep['minimally_rigid'])}; over-constrained: "
        f"{yes(rep['over_constrained'])}",
        f"  worst-case rigidity index (eq. 2.17): {rep['rigidity_index']:.5f}",
        f"  independent inputs: {rep['inputs']}; mobility: "
        + ('n/a (H singular)' if rep['mobility'] is None else str(rep['mobility'])),
        f"  constraints: {rep['collision_pairs']} collision pairs (eq. 2.13), "
        f"{rep['angle_triples']} angle triples (eq. 2.15)",
        f"  feasible: {yes(rep['feasible'])}",
    ]
    for v in rep['violations']:
        lines.append(f"    violated {v['constraint']} at {v['where']}: value {v['value']:.5g}, "
                     f"limit {v['limit']:.5g}")
    return '\n'.join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='trussbot inspect',
                                 description='Check a robot description file.')
    ap.add_argument('robot', help='robot YAML file (or the name of a library robot, e.g. '
                                  'octahedron)')
    ap.add_argument('--json', action='store_true', help='print one JSON object')
    args = ap.parse_args(argv)
    try:
        robot = load_robot(args.robot)
    except RobotModelError as exc:
        print(f'invalid robot file: {exc}', file=sys.stderr)
        return 2
    rep = analyze(robot)
    print(json.dumps(rep, indent=2) if args.json else _human(rep))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
