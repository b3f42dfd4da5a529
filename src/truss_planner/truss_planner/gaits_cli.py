"""Recompute the stored gait primitives (sec. 2.7) and their plots (``truss_planner.gaits_cli``).

Writes ``config/gaits/<name>.yaml`` (loadable with :func:`truss_planner.gait.load_gait`) and
``config/gaits/index.yaml`` (cost, length ratio, solve time, dissertation values), and PNG plots
(fig. 2.8-style snapshots, edge lengths per knot) under ``runs/gaits/``. With ``--smoothing`` it
also runs sec. 2.7.4 (primitives over 1 to 4 rolls, fig. 2.12; the repeating straight-line gait,
eq. 2.39) through :mod:`truss_planner.smoothing`.

``--robot FILE_OR_NAME`` makes the rolling primitive of any 3D robot file instead
(:mod:`truss_planner.gait_auto` derives its roll and node correspondence), checks it at every knot
and writes it to ``runs/gaits/<robot>/`` (``--out DIR``; ``--library``: ``config/gaits`` and its
index, where the demo finds it by the robot name).
"""
from __future__ import annotations

import os

for _v in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_v, '1')   # tiny dense kernels: threads only add contention

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import yaml  # noqa: E402

from truss_util.data import runs_dir  # noqa: E402

from .gait import (DISSERTATION, GaitPrimitive, gait_dir, gait_specs, length_ratio,  # noqa: E402
                   optimise_primitive, save_gait)

LIBRARY = ('octahedron_iso_roll', 'k5_roll', 'k5_evert', 'octahedron_roll')



def plot_primitive(prim: GaitPrimitive, path_png: str | Path) -> None:
    """Snapshots of the primitive (fig. 2.8 style) and its edge lengths per knot."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    X = prim.configurations
    K = X.shape[0]
    tips = list(prim.tip_knots)
    picks = sorted({0, K - 1, *tips, *[t + 1 for t in tips],
                    *(np.linspace(0, K - 1, 5).astype(int).tolist())})
    ncol = len(picks)
    fig = plt.figure(figsize=(2.6 * ncol, 6.2))
    lo = X.reshape(-1, 3).min(axis=0)
    hi = X.reshape(-1, 3).max(axis=0)
    span = float((hi - lo).max())
    for c, k in enumerate(picks):
        ax = fig.add_subplot(2, ncol, c + 1, projection='3d')
        for e in prim.edges:
            p = X[k, e]
            ax.plot(p[:, 0], p[:, 1], p[:, 2], color='tab:blue', lw=1.2)
        sup = prim.support[k]
        ax.scatter(X[k, sup, 0], X[k, sup, 1], X[k, sup, 2], color='k', s=12)
        for tri in prim.triangles:
            t = np.vstack([tri, tri[:1]])
            ax.plot(t[:, 0], t[:, 1], 0 * t[:, 0], color='0.6', lw=0.6)
        ctr = 0.5 * (lo + hi)
        ax.set_xlim(ctr[0] - span / 2, ctr[0] + span / 2)
        ax.set_ylim(ctr[1] - span / 2, ctr[1] + span / 2)
        ax.set_zlim(0, span)
        ax.set_title(f'knot {k}' + (' (tip)' if k in tips else ''), fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_zticks([])
    ax = fig.add_subplot(2, 1, 2)
    L = prim.lengths()
    ax.plot(np.arange(K), L, lw=1.0)
    for t in tips:
        ax.axvline(t + 0.5, color='k', ls=':', lw=0.8)
    ax.set_xlabel('knot')
    ax.set_ylabel('edge length [m]')
    ax.set_title(f'{prim.name}: cost {prim.cost:.4f} (eq. 2.30), longest/shortest '
                 f'{length_ratio(prim):.2f}')
    fig.tight_layout()
    fig.savefig(path_png, dpi=110)
    plt.close(fig)


FIG29_OBSTACLES = [(2.0, -1.5, 2.4, 3.2), (4.4, 2.6, 4.8, 7.5), (6.3, -1.5, 7.5, 0.6)]


def astar_demo(prim: GaitPrimitive, path_png, log=print):
    """Fig. 2.9: A* over the support triangles of a 9 m x 9 m region (in units of the triangle side)
    with box obstacles, moves collision-checked with the primitive's maximum extent
    (convex hull of all knots)."""
    from .grid import MoveModel, TriangularGrid, astar, plot_search

    side = float(np.linalg.norm(prim.triangles[0][0] - prim.triangles[0][1]))
    obst = [tuple(side * v for v in o) for o in FIG29_OBSTACLES]
    grid = TriangularGrid(side, tuple(side * v for v in (-1.5, -1.5, 7.5, 7.5)), obstacles=obst,
                          clearance=0.05)
    model = MoveModel.from_primitive(prim)
    start, goal = (grid.triangle_at((0.4 * side, 0.4 * side)),
                   grid.triangle_at((6.2 * side, 5.8 * side)))
    t0 = time.perf_counter()
    res = astar(grid, model, start, goal)
    dt = time.perf_counter() - t0
    if not res.found and model.rolls > 1:
        # two-roll moves reach every other triangle only: accept a neighbour of the goal
        goal = set(grid.neighbours(goal)) | {goal}
        res = astar(grid, model, start, goal)
    log(f'  A* ({prim.name}): found {res.found}, {len(res.moves)} moves, '
        f'{len(res.path) - 1 if res.path else 0} rolls, cost {res.cost:.4f}, {len(res.closed)} '
        f'closed, {len(res.open)} open, {dt * 1e3:.1f} ms -> {path_png}')
    plot_search(grid, res, path_png, start, goal if not isinstance(goal, set) else None,
                title=f'A* over support polygons with {prim.name} (red closed, green open)')
    return res


#: ``(margins, landing clearance)`` tried in turn by ``--robot`` when neither ``--margins`` nor
#: ``--landing-clearance`` is given; the first feasible primitive is kept. ``None`` margins stand
#: for :func:`truss_planner.greedy.schedule.default_margins` (the agents' barrier buffers plus a
#: little), ``'buffers'`` for the buffers alone (:func:`~truss_planner.greedy.schedule.
#: agent_buffers`): a cramped tip (K5's, whose inner vertex must stay inside the landing face)
#: has no room for both the extra margin and a 2 cm landing clearance.
DEFAULT_ATTEMPTS = ((None, 0.02), ('buffers', 0.02), ('buffers', 0.015), ('buffers', 0.01))


def _attempts(robot, margins, landing_clearance) -> list:
    """The ``(PlanMargins, clearance)`` pairs ``--robot`` tries (see :data:`DEFAULT_ATTEMPTS`)."""
    from .greedy.schedule import PlanMargins, agent_buffers, default_margins
    if margins is not None or landing_clearance is not None:
        mg = default_margins(robot) if margins is None else PlanMargins(*(float(v)
                                                                        for v in margins))
        return [(mg, 0.02 if landing_clearance is None else float(landing_clearance))]
    table = {None: default_margins(robot), 'buffers': agent_buffers(robot)}
    return [(table[m], lc) for m, lc in DEFAULT_ATTEMPTS]


def _row(prim: GaitPrimitive) -> dict:
    ref = DISSERTATION.get(prim.name, {})
    row = {'file': f'{prim.name}.yaml', 'robot': prim.robot, 'rolls': prim.rolls,
           'knots': prim.n_knots,
           'cost': round(float(prim.cost), 6), 'length_ratio': round(length_ratio(prim), 4),
           'status': prim.info.get('status'), 'iterations': prim.info.get('iterations'),
           'time_s': round(float(prim.info.get('total_time_s', 0.0)), 3),
           'max_violation': float(prim.info.get('max_violation', 0.0))}
    if ref:
        row['dissertation'] = dict(ref)
        row['cost_diff_percent'] = round(100.0 * (prim.cost - ref['cost']) / ref['cost'], 2)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='truss_planner.gaits_cli',
                                 description=__doc__.splitlines()[0])
    ap.add_argument('--only', nargs='*', default=None,
                    help=f'gait names (default: {" ".join(LIBRARY)})')
    ap.add_argument('--out', default=None,
                    help='gait directory (default: the installed one, share/truss_planner/config/'
                    'gaits; with a symlink install its files are the sources)')
    ap.add_argument('--plots', default=None, help='plot directory (default runs/gaits)')
    ap.add_argument('--smoothing', action='store_true',
                    help='also run sec. 2.7.4 (multi-roll and periodic)')
    ap.add_argument('--quiet', action='store_true', help='no per-iteration progress')
    ap.add_argument('--robot', default=None, metavar='FILE_OR_NAME',
                    help='make the rolling primitive of this robot (a file the inspector accepts, '
                    'or a library name): roll and node correspondence derived from the file; '
                    'written to --out (default runs/gaits/<robot>/)')
    ap.add_argument('--name', default=None, help='with --robot: gait name (default <robot>_roll)')
    ap.add_argument('--library', action='store_true',
                    help='with --robot: write into config/gaits and its index.yaml (the demo and '
                    'planner then find the gait by the robot name)')
    ap.add_argument('--unit-edges', action='store_true',
                    help='with --robot: scale the start pose to a longest edge of 1 (sec. 2.7.1); '
                    'default the file\'s size, which the demo needs')
    ap.add_argument('--knots-per-roll', type=int, default=None, metavar='N',
                    help='with --robot: knot intervals per roll (even; default 40, more for a '
                    'large robot)')
    ap.add_argument('--landing-clearance', type=float, default=None, metavar='M',
                    help='with --robot: every vertex but the new feet at least this high [m] '
                    'at the knot after each tip and after the rigid roll of each tip knot\'s '
                    'frozen shape (eq. RL of truss_planner.gait.nlp), so that the landing vertex '
                    'is unambiguous under shape error (0: eq. 2.25 alone; default: the first '
                    'feasible of the ladder in truss_planner.gaits_cli.DEFAULT_ATTEMPTS)')
    ap.add_argument('--margins', type=float, nargs=4, default=None,
                    metavar=('LENGTH', 'COLLISION', 'ANGLE', 'RIGIDITY'),
                    help='with --robot: optimise on the limits moved inward by these (length [m], '
                    'collision [m], angle [deg], rigidity index), at least the barrier buffers '
                    'of the agents that run the robot, so that no barrier row stops the tracked '
                    'gait short of a knot (default: truss_planner.greedy.schedule.'
                    'default_margins by robot kind, then the agents\' buffers alone, see '
                    'DEFAULT_ATTEMPTS; 0 0 0 0: the limits themselves)')
    ap.add_argument('--no-plot', action='store_true', help='with --robot: no PNG of the primitive')
    args = ap.parse_args(argv)
    if args.robot is not None:
        return robot_main(args)
    out = Path(args.out) if args.out else gait_dir()
    plots = Path(args.plots) if args.plots else runs_dir() / 'gaits'
    out.mkdir(parents=True, exist_ok=True)
    plots.mkdir(parents=True, exist_ok=True)
    specs = gait_specs()
    names = args.only or list(LIBRARY)
    for nm in names:
        if nm not in specs:
            print(f'unknown gait {nm!r}; known: {sorted(specs)}', file=sys.stderr)
            return 2
    index_path = out / 'index.yaml'
    index = {}
    if index_path.exists():
        index = yaml.safe_load(index_path.read_text()) or {}
    t_all = time.perf_counter()
    for c, nm in enumerate(names):
        print(f'[{c + 1}/{len(names)}] optimising {nm}: {specs[nm].description}', flush=True)
        prog = None if args.quiet else (lambda s: print(s, flush=True))
        prim = optimise_primitive(specs[nm], progress=prog)
        p = save_gait(prim, out / f'{nm}.yaml')
        plot_primitive(prim, plots / f'{nm}.png')
        row = _row(prim)
        index[nm] = row
        ref = row.get('dissertation')
        refs = (f"  (dissertation: cost {ref['cost']}, ratio {ref['ratio']}, {ref['time_s']:.0f} s "
                f"MATLAB; cost {row['cost_diff_percent']:+.2f} %)") if ref else ''
        print(f'  -> {p}: cost {prim.cost:.5f}, longest/shortest {row["length_ratio"]:.3f}, '
              f'{row["iterations"]} it, {row["time_s"]:.2f} s, status {row["status"]}{refs}',
              flush=True)
        index_path.write_text('# gait primitives in this directory (written by '
                              'truss_planner.gaits_cli)\n'
                              + yaml.safe_dump(index, sort_keys=False))
    for nm in ('k5_roll', 'octahedron_iso_roll'):
        p = out / f'{nm}.yaml'
        if p.exists():
            from .gait import load_gait
            astar_demo(load_gait(p), plots / f'astar_fig2_9_{nm}.png')
    if args.smoothing:
        from . import smoothing
        smoothing.main(['--out', str(out), '--plots', str(plots)]
                       + (['--quiet'] if args.quiet else []))
    print(f'done in {time.perf_counter() - t_all:.1f} s; index {index_path}')
    return 0


def robot_main(args) -> int:
    """``--robot``: derive, optimise, check and store the rolling primitive of one robot.

    Exit status 0 when a feasible primitive was written, 2 when the robot file is invalid or has no
    rolling primitive (the reason in one line on stderr), 1 when the optimiser found no feasible
    primitive (nothing written).
    """
    from truss_kinematics.model import RobotModelError, load_robot

    from .gait import GaitError
    from .gait_auto import derive_spec, knot_violations, tip_landings

    t_all = time.perf_counter()
    try:
        robot = load_robot(args.robot)
    except RobotModelError as exc:
        print(f'invalid robot file: {exc}', file=sys.stderr)
        return 2
    kind = f'{len(robot.tubes)} tubes' if robot.tubes else 'LAR'
    print(f'[1/4] deriving the roll of {robot.name} ({robot.source}): {robot.n} vertices, '
          f'{robot.m} edges, {kind}', flush=True)
    try:
        der = derive_spec(robot, name=args.name, unit_edges=args.unit_edges,
                          knots_per_roll=args.knots_per_roll)
    except GaitError as exc:
        print(f'gaits: no rolling primitive: {exc}', file=sys.stderr)
        return 2
    if args.landing_clearance is not None and not (np.isfinite(args.landing_clearance)
                                                   and args.landing_clearance >= 0.0):
        print(f'gaits: --landing-clearance must be >= 0, got {args.landing_clearance}',
              file=sys.stderr)
        return 2
    from .greedy.schedule import tightened_robot
    try:
        attempts = _attempts(robot, args.margins, args.landing_clearance)
        specs = [replace(der.spec, landing_clearance=lc, robot=tightened_robot(der.spec.robot, mg))
                 for mg, lc in attempts]
    except ValueError as exc:
        print(f'gaits: --margins: {exc}', file=sys.stderr)
        return 2
    print(f'  {der.summary()}', flush=True)
    spec = specs[0]
    if args.library:
        out = Path(args.out) if args.out else gait_dir()
    else:
        out = Path(args.out) if args.out else runs_dir() / 'gaits' / robot.name
    plots = Path(args.plots) if args.plots else out
    target = out / f'{spec.name}.yaml'
    if target.exists():
        old = yaml.safe_load(target.read_text()) or {}
        if isinstance(old, dict) and old.get('robot') not in (None, robot.name):
            print(f'gaits: {target} holds a gait of robot {old.get("robot")!r}; choose another '
                  '--name or --out', file=sys.stderr)
            return 2
    knots = spec.rolls * spec.knots_per_roll + 1

    def prog(line: str) -> None:            # --quiet: the stage lines, not every SQP iteration
        if not (args.quiet and line.lstrip().startswith('it ')):
            print(line, flush=True)

    for q, ((mg, lc), spec) in enumerate(zip(attempts, specs)):
        what = (f'margins {mg.length:g} m / {mg.collision:g} m / {mg.angle:g} deg / '
                f'{mg.rigidity:g}, landing clearance {lc:g} m')
        print(f'[2/4] optimising {spec.name}: {spec.rolls} roll(s), {knots} knots, eqs. '
              f'2.30-2.38 (S-l1-QP); {what}'
              + (f' (attempt {q + 1} of {len(attempts)})' if len(attempts) > 1 else ''),
              flush=True)
        prim = optimise_primitive(spec, progress=prog)
        print(f'  status {prim.info["status"]}, {prim.info["iterations"]} it, solve '
              f'{prim.info["solve_time_s"]:.2f} s (total {prim.info["total_time_s"]:.2f} s), cost '
              f'{prim.cost:.6f} (eq. 2.30), longest/shortest {length_ratio(prim):.3f}', flush=True)
        print('[3/4] checking every knot against the constraints (truss_kinematics.constraints, '
              'eqs. 2.11-2.37, tube lengths)', flush=True)
        viol, kind = knot_violations(prim, spec.robot)
        worst = int(np.argmax(viol))
        ok = bool(prim.info['converged']) and float(viol.max()) <= 1e-6
        print(f'  max violation {viol.max():.2e} at knot {worst} ({kind[worst] or "none"}), '
              f'{int(np.sum(viol > 1e-6))} of {viol.size} knots above 1e-6: '
              + ('feasible at every knot' if ok else 'NOT feasible'), flush=True)
        for land in tip_landings(prim, spec.robot.mass):
            same = land['rigid'] == land['planned']
            print(f"  tip knot {land['knot']}: the frozen shape rolled rigidly lands on "
                  f"{land['rigid']} ({'as planned' if same else 'planned ' + str(land['planned'])}"
                  f"), the next vertex {land['clearance']:.3f} m above the ground"
                  + ('' if same and land['clearance'] >= 0.01 else
                     ': WARNING, shape error at the tip can land it on another vertex'),
                  flush=True)
        if ok:
            break
    prim.info['knot_max_violation'] = [float(f'{v:.3g}') for v in viol]
    prim.info['derived'] = {'edge': list(der.edge), 'landing': int(der.landing),
                            'sigma': der.sigma.tolist(), 'scale': float(der.scale)}
    prim.info['margins'] = {'length': mg.length, 'collision': mg.collision, 'angle_deg': mg.angle,
                            'rigidity': mg.rigidity}
    prim.info['landing_clearance'] = float(lc)
    if not ok:
        print(f'gaits: {spec.name}: the optimiser found no feasible primitive (status '
              f'{prim.info["status"]}); nothing written', file=sys.stderr)
        return 1
    print(f'[4/4] writing {target}', flush=True)
    out.mkdir(parents=True, exist_ok=True)
    save_gait(prim, target)
    if not args.no_plot:
        plots.mkdir(parents=True, exist_ok=True)
        plot_primitive(prim, plots / f'{spec.name}.png')
    index_path = out / 'index.yaml'
    index = (yaml.safe_load(index_path.read_text()) or {}) if index_path.exists() else {}
    index[spec.name] = _row(prim)
    index_path.write_text('# gait primitives in this directory (written by '
                          'truss_planner.gaits_cli)\n' + yaml.safe_dump(index, sort_keys=False))
    hint = (f'; demo: ./trussbot demo --robot {args.robot} --gait {target}'
            if der.scale == 1.0 else '')
    print(f'done in {time.perf_counter() - t_all:.1f} s: {target} (cost {prim.cost:.6f}, max '
          f'violation {viol.max():.1e}){hint}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
