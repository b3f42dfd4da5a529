"""Greedy planner figures (figs. 2.4-2.6), greedy vs two-tiered comparison (sec. 2.8, fig. 2.14).

Commands (``python -m truss_planner.study ...`` or ``./trussbot study ...``)::

    study [compare] [--trials 100] [--robots k5 octahedron_lar] [--seed 0] [--com-step 0.005]
                    [--rigidity-normalisation sum_sq|trace] [--rigidity-index-min R]
                    [--no-fallback] [--out runs/study]
        Random sequences of 5 waypoints in a 5 x 5 region; for each robot: greedy with (2.28),
        greedy with (2.29) and two-tiered (A* over the triangular grid with each stored gait
        primitive of the robot, ``config/gaits/``). Success rate and cost (2.40) per method:
        ``table.md``, ``results.json`` and ``fig2_14.png`` (cost distribution per method, success
        rates), progress on stderr. ``--rigidity-normalisation trace`` reads the robot's
        ``rigidity_index_min`` as a limit on the index normalised by ``tr(R_u^T R_u) = 2 sum L^2``
        instead of ``sum L^2`` (eq. 2.17, docs/errata.md): the greedy planner then enforces twice
        the limit on its (default) index. ``--rigidity-index-min`` replaces the robot files'
        limit (sec. 2.6.4: 0.005). ``--no-fallback``: a greedy trial fails at the first step the
        SQP does not solve (no SLSQP cross-check, a single local solver as in the text).
    study merge DIR... [--out runs/study]
        Merge the results of several runs (e.g. one process per robot) into one table and plot.
    study figs [--out runs/greedy_figs] [--com-step 0.005]
        Fig. 2.4 (seeded random 7-vertex robot, objective 2.28), fig. 2.5 (K5 centre of mass
        through the "S" waypoints with both objectives) and fig. 2.6 (their constraint
        histories), with the step counts and time per step in ``figs.json``.

Trial protocol (sec. 2.8): the robot starts in its library configuration translated so that its
horizontal centre of mass is at waypoint 0 and visits waypoints 1..4 in order. Greedy: each step
moves the centre of mass ``com_step`` towards the current waypoint; a trial succeeds when every
waypoint is reached with every step solved. Two-tiered: the robot stands on the grid triangle
containing waypoint 0 in the primitive's symmetric configuration; A* plans to the triangle
containing each next waypoint; it succeeds when every leg has a path. Cost (2.40):
``J = int_0^1 ||L_dot||^2 dt / d`` with the whole trajectory scaled to unit time (equal time per
interval) and ``d`` the summed straight-line distance between the waypoints. Greedy intervals
interpolate node positions linearly (:func:`truss_planner.greedy.trajectory_cost`; rolls are
rigid and instantaneous). A primitive is charged the same way, interval by interval with node
positions linear inside each interval and the roll of its tip interval taken out as a rigid motion
(:func:`primitive_interval_cost`, ``c_int``): with R moves of a K-knot primitive,
``J = R (K-1) * R c_int / d``. ``c_int`` is never below eq. 2.30's ``sum ||dL||^2`` (the stored
``cost``, Cauchy-Schwarz): 0.15 % above it for the K5 primitives, 0.09 % for the octahedron's.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from truss_kinematics.model import Robot, load_robot
from truss_kinematics.rigidity import (RIGIDITY_NORMALISATIONS, rigidity_index,
                                      rigidity_limit_sum_sq)

from .greedy import GreedyPlanner, trajectory_cost
from .greedy_figs import S_WAYPOINTS, greedy_figures

__all__ = ['S_WAYPOINTS', 'random_waypoints', 'greedy_trial', 'two_tiered_trial', 'TwoTieredMethod',
           'common_start', 'primitive_interval_cost', 'rigid_align',
           'load_two_tiered_methods', 'with_rigidity_normalisation', 'run_study', 'greedy_figures',
           'main']


def _progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def random_waypoints(rng: np.random.Generator, n: int = 5, size: float = 5.0) -> np.ndarray:
    """``n`` waypoints uniform in the ``size`` x ``size`` square ``[0, size]^2``; shape (n, 2)."""
    return rng.uniform(0.0, size, (n, 2))


def path_length(waypoints) -> float:
    """Sum of straight-line distances between consecutive waypoints (``d`` of eq. 2.40)."""
    w = np.asarray(waypoints, dtype=float)
    return float(np.sum(np.linalg.norm(np.diff(w, axis=0), axis=1)))


def placed_start(robot: Robot, com_xy) -> np.ndarray:
    """The robot's library configuration translated so its horizontal centre of mass is
    ``com_xy``."""
    w = np.asarray(robot.mass, dtype=float)
    w = w / w.sum()
    x = np.array(robot.x0, dtype=float)
    c = w @ x
    x[:, :2] += np.asarray(com_xy, dtype=float)[:2] - c[:2]
    return x


# ----------------------------------------------------------------------------------------------
# one trial per method

def greedy_trial(planner: GreedyPlanner, waypoints, progress=None) -> dict:
    """One greedy trial through ``waypoints`` (the robot starts at waypoint 0)."""
    robot = planner.robot
    w = np.asarray(waypoints, dtype=float)
    x0 = placed_start(robot, w[0])
    t0 = time.perf_counter()
    run = planner.follow(w[1:], x0=x0, support=robot.support, progress=progress)
    wall = time.perf_counter() - t0
    d = path_length(w)
    cost = (trajectory_cost(run.configurations, robot.edges, d, run.rolled, run.pre_roll)
            if run.success else float('nan'))
    times = run.solve_times
    # the smallest rigidity index (eq. 2.17, sum L^2 normalisation) along the run: how close the
    # trial came to the rigidity limit, whether or not the planner enforces it
    rho_min = min(rigidity_index(x, robot.edges) for x in run.configurations + run.pre_roll)
    return {'success': bool(run.success), 'cost': cost, 'steps': len(run.steps),
            'rigidity_index_min': float(rho_min),
            'rolls': len(run.rolls),
            'waypoints_reached': run.waypoints_reached, 'reason': run.reason, 'wall_s': wall,
            'fallback_steps': int(sum(s.fallback for s in run.steps)),
            'feasible_steps': int(sum(s.status == 'feasible' for s in run.steps)),
            'step_ms_mean': 1e3 * float(times.mean()) if times.size else float('nan'),
            'step_ms_max': 1e3 * float(times.max()) if times.size else float('nan')}


@dataclass
class TwoTieredMethod:
    """A gait primitive with its move model for A* (sec. 2.7)."""

    name: str
    prim: object
    model: object
    side: float

    @property
    def intervals(self) -> int:
        return int(self.prim.n_knots) - 1

    @property
    def interval_cost(self) -> float:
        """``sum_j int_0^1 ||dL/ds||^2 ds`` over the primitive's intervals with node positions
        interpolated linearly inside each interval and the roll of a tip interval taken out as
        a rigid motion: the same quantity :func:`truss_planner.greedy.trajectory_cost` charges
        a greedy interval (eq. 2.40 per unit time step). Close to eq. 2.30's ``sum ||dL||^2``
        (``prim.cost``), never below it (Cauchy-Schwarz)."""
        if '_interval_cost' not in self.__dict__:
            self.__dict__['_interval_cost'] = primitive_interval_cost(self.prim)
        return self.__dict__['_interval_cost']


def rigid_align(x: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``x`` moved by the proper rigid motion that best fits it onto ``ref`` (Kabsch), (n, dim)."""
    x = np.asarray(x, dtype=float)
    ref = np.asarray(ref, dtype=float)
    cx, cr = x.mean(axis=0), ref.mean(axis=0)
    U, _, Vt = np.linalg.svd((x - cx).T @ (ref - cr))
    D = np.eye(x.shape[1])
    D[-1, -1] = np.sign(np.linalg.det(U @ Vt))
    Rm = U @ D @ Vt                      # x_c @ Rm ~ ref_c
    return (x - cx) @ Rm + cr


def primitive_interval_cost(prim) -> float:
    """Eq. 2.40's integrand summed over one primitive, per unit time step (see
    :attr:`TwoTieredMethod.interval_cost`): the tip interval ``j* -> j*+1`` is the rigid roll
    (free, as a greedy roll) plus the shape change to the next knot rolled back onto ``x^{j*}``."""
    X = [np.asarray(x, dtype=float) for x in prim.configurations]
    rigid = [False] * len(X)
    pre = list(X)
    for j in prim.tip_knots:
        rigid[j + 1] = True
        pre[j + 1] = rigid_align(X[j + 1], X[j])
    N = len(X) - 1
    # trajectory_cost with d = 1 returns N * sum_j int_0^1 ||dL/ds||^2 ds (dt = 1/N)
    return trajectory_cost(X, prim.edges, 1.0, rigid, pre) / N


_GAIT_REPORTS = ('index.yaml', 'smoothing.yaml')


def load_two_tiered_methods(robot_name: str, gait_dir: Path | None = None) -> list[TwoTieredMethod]:
    """The stored single-roll, non-periodic primitives of ``robot_name`` in ``config/gaits/``.

    Returns an empty list when the gait modules or files are not available.
    """
    try:
        from .gait import gait_dir as _gait_dir, load_gait
        from .grid import MoveModel
    except ImportError:
        return []
    gdir = Path(gait_dir) if gait_dir is not None else _gait_dir()
    out = []
    # every yaml but the directory's two reports (gaits_cli's index, the smoothing study)
    for path in sorted(p for p in gdir.glob('*.yaml') if p.name not in _GAIT_REPORTS):
        try:
            prim = load_gait(path)
        except Exception as exc:                    # a broken file is reported, not fatal
            _progress(f'study: skipping gait {path.name}: {exc}')
            continue
        if prim.robot != robot_name or prim.periodic or prim.rolls != 1:
            continue
        tri = np.asarray(prim.triangles[0], dtype=float)
        side = float(np.linalg.norm(tri[1] - tri[0]))
        out.append(TwoTieredMethod(name=f'two-tiered {prim.name}', prim=prim,
                                   model=MoveModel.from_primitive(prim), side=side))
    return out


def two_tiered_trial(method: TwoTieredMethod, waypoints, region: float = 5.0,
                     margin: float = 3.0) -> dict:
    """One two-tiered trial: A* legs between the grid triangles of consecutive waypoints."""
    from .grid import TriangularGrid, astar

    w = np.asarray(waypoints, dtype=float)
    grid = TriangularGrid(method.side, (-margin, -margin, region + margin, region + margin))
    t0 = time.perf_counter()
    current = grid.triangle_at(w[0])
    rolls = 0
    for k, p in enumerate(w[1:], start=1):
        goal = grid.triangle_at(p)
        res = astar(grid, method.model, current, goal)
        if not res.found:
            return {'success': False, 'cost': float('nan'), 'rolls': rolls,
                    'waypoints_reached': k - 1,
                    'reason': f'leg {k}: {res.reason}', 'wall_s': time.perf_counter() - t0}
        rolls += len(res.moves) * method.prim.rolls
        current = res.path[-1]
    d = path_length(w)
    moves = rolls // max(method.prim.rolls, 1)
    n_int = moves * method.intervals
    # eq. 2.40 with the whole trajectory in unit time, n_int equal intervals (dt = 1 / n_int):
    # int ||L_dot||^2 dt = n_int * moves * (the primitive's summed per-interval integral)
    cost = (n_int * moves * method.interval_cost / d) if d > 0 else 0.0
    return {'success': True, 'cost': cost, 'rolls': rolls, 'moves': moves, 'intervals': n_int,
            'waypoints_reached': len(w) - 1, 'reason': '',
            'wall_s': time.perf_counter() - t0}


# ----------------------------------------------------------------------------------------------
# the study

def common_start(robot: Robot, methods: list[TwoTieredMethod]) -> tuple[Robot, str]:
    """The robot both planners compare on: with its start shape (and the nominal lengths l_N of
    2.29) the symmetric configuration the stored primitives start from, so the greedy and the
    two-tiered trials move the same robot of the same size (sec. 2.7.1: longest actuators of unit
    length). Without primitives, or when they disagree on the shape, the library robot.

    Returns
    -------
    robot : Robot
    label : str
        Where the start shape came from.
    """
    import dataclasses

    if not methods:
        return robot, 'library'
    x0 = np.asarray(methods[0].prim.x0, dtype=float)
    if x0.shape != robot.x0.shape or any(not np.allclose(m.prim.x0, x0, atol=1e-9)
                                         for m in methods[1:]):
        return robot, 'library'
    if tuple(int(v) for v in methods[0].prim.support[0]) != tuple(robot.support):
        return robot, 'library'
    return dataclasses.replace(robot, x0=x0.copy()), f'primitive ({methods[0].prim.name}) symmetric'


def with_rigidity_normalisation(robot: Robot, normalisation: str = 'sum_sq',
                                limit: float | None = None) -> Robot:
    """``robot`` with its ``rigidity_index_min`` (or ``limit`` in its place) read as a limit on
    the rigidity index normalised by ``normalisation``
    (:data:`truss_kinematics.rigidity.RIGIDITY_NORMALISATIONS`), expressed as the equivalent limit
    on the default index the planners evaluate (``'trace'``: twice the limit). Returns ``robot``
    itself when nothing changes."""
    import dataclasses

    lim = robot.limits
    base = lim.rigidity_index_min if limit is None else float(limit)
    new = rigidity_limit_sum_sq(base, normalisation)
    if new == lim.rigidity_index_min:
        return robot
    return dataclasses.replace(robot, limits=dataclasses.replace(lim, rigidity_index_min=new))


def run_study(robots=('k5', 'octahedron_lar'), trials: int = 100, seed: int = 0,
              com_step: float = 0.005,
              out: Path | str = 'runs/study', progress=_progress, first: int = 0,
              last: int | None = None, rigidity_normalisation: str = 'sum_sq',
              rigidity_index_min: float | None = None, fallback: bool = True) -> dict:
    """Run the comparison study (sec. 2.8) and write table, json and plot under ``out``.

    ``first``/``last`` run only the sequences ``first..last-1`` of the ``trials`` seeded ones
    (to split a study over processes; ``study merge`` joins the parts in order).
    ``rigidity_normalisation`` is the denominator the robots' rigidity limit refers to
    (:func:`with_rigidity_normalisation`; the greedy planners only: the gait primitives are the
    stored ones); ``rigidity_index_min`` replaces the robot files' limit; ``fallback=False`` turns
    off the greedy planners' SLSQP cross-check of failed steps."""
    rigidity_limit_sum_sq(1.0, rigidity_normalisation)          # validates the name
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    sequences = [random_waypoints(rng) for _ in range(trials)]
    last = trials if last is None else min(int(last), trials)
    if not 0 <= first < last:
        raise ValueError(f'need 0 <= first < last <= trials, got first={first}, last={last}, '
                         f'trials={trials}')
    sequences = sequences[first:last]
    trials = len(sequences)
    results: dict = {'trials': trials, 'seed': seed, 'com_step': com_step, 'first': first,
                     'rigidity_normalisation': rigidity_normalisation,
                     'rigidity_index_min': rigidity_index_min, 'fallback': bool(fallback),
                     'robots': {}}
    t_start = time.perf_counter()
    for name in robots:
        robot = load_robot(name)
        methods: dict = {}
        tt = load_two_tiered_methods(robot.name)
        if not tt:
            progress(f'study: no stored single-roll gait primitive for {robot.name} in '
                     'config/gaits/: two-tiered not run for this robot')
        robot, start = common_start(robot, tt)
        robot = with_rigidity_normalisation(robot, rigidity_normalisation, rigidity_index_min)
        results.setdefault('start_shape', {})[name] = start
        progress(f'study: {name}: greedy starts from the {start} configuration')
        planners = {'greedy 2.28': GreedyPlanner(robot, '2.28', com_step=com_step,
                                                 fallback=fallback),
                    'greedy 2.29': GreedyPlanner(robot, '2.29', com_step=com_step,
                                                 fallback=fallback)}
        for label in list(planners) + [m.name for m in tt]:
            methods[label] = []
        for i, wp in enumerate(sequences):
            for label, planner in planners.items():
                r = greedy_trial(planner, wp)
                methods[label].append(r)
            for m in tt:
                methods[m.name].append(two_tiered_trial(m, wp))
            elapsed = time.perf_counter() - t_start
            summary = ', '.join(f"{lab}: {sum(r['success'] for r in rs)}/{len(rs)}"
                                for lab, rs in methods.items())
            progress(f'[{name} {i + 1}/{trials} (sequence {first + i})] {summary}  '
                     f'({elapsed:.0f} s)')
            results['robots'][name] = methods
            if (i + 1) % 5 == 0:                      # partial results survive an interrupted run
                _write(results, out, partial=True)
        results['robots'][name] = methods
    results['wall_s'] = time.perf_counter() - t_start
    _write(results, out)
    return results


def _write(results: dict, out: Path, partial: bool = False) -> None:
    res = dict(results)
    if partial:
        res['partial'] = True
    (out / 'table.md').write_text(summarize(res))
    with open(out / 'results.json', 'w') as fh:
        json.dump(res, fh, indent=1, default=float)
    plot_study(res, out / 'fig2_14.png')


def merge_results(dirs, out: Path | str) -> dict:
    """Merge the ``results.json`` of several study runs (e.g. one process per robot)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    merged: dict = {'robots': {}}
    parts: dict = {}                       # robot -> [(first, methods, n)]
    for d in dirs:
        with open(Path(d) / 'results.json') as fh:
            r = json.load(fh)
        r.setdefault('rigidity_normalisation', 'sum_sq')     # results written before the options
        r.setdefault('rigidity_index_min', None)
        r.setdefault('fallback', True)
        for k in ('seed', 'com_step', 'rigidity_normalisation', 'rigidity_index_min', 'fallback'):
            if k in merged and merged[k] != r[k]:
                raise ValueError(f'{d}: {k} {r[k]} differs from {merged[k]}')
            merged[k] = r[k]
        if r.get('partial'):
            merged['partial'] = True
        for name, methods in r['robots'].items():
            n = min(len(v) for v in methods.values()) if methods else 0
            parts.setdefault(name, []).append((int(r.get('first', 0)), methods, n))
        for name, lab in r.get('start_shape', {}).items():
            merged.setdefault('start_shape', {})[name] = lab
        merged['wall_s'] = merged.get('wall_s', 0.0) + float(r.get('wall_s', 0.0))
    for name, plist in parts.items():
        plist.sort(key=lambda t: t[0])
        methods: dict = {}
        covered: list[int] = []
        for first, ms, n in plist:
            if covered and first < covered[-1] + 1:
                raise ValueError(f'{name}: parts overlap at sequence {first}')
            for lab, rs in ms.items():
                methods.setdefault(lab, []).extend(rs[:n])      # complete trials only
            covered.extend(range(first, first + n))
        merged['robots'][name] = methods
        merged.setdefault('sequences', {})[name] = covered
    counts = {len(rs) for ms in merged['robots'].values() for rs in ms.values()}
    merged['trials'] = max(counts) if counts else 0
    _write(merged, out, partial=bool(merged.get('partial')))
    return merged


def summarize(results: dict) -> str:
    """Markdown table: success rate, cost (2.40) median / mean / std over successful trials."""
    norm = results.get('rigidity_normalisation', 'sum_sq')
    lines = [f"Comparison study (sec. 2.8): {results['trials']} sequences of 5 random waypoints in "
             f"a 5 x 5 m region, seed {results['seed']}, greedy com_step "
             f"{results['com_step']} m, rigidity index normalised by "
             + ('sum L^2' if norm == 'sum_sq' else 'tr(R^T R) = 2 sum L^2')
             + (f", rigidity limit {results['rigidity_index_min']} (not the robot files')"
                if results.get('rigidity_index_min') is not None else '')
             + ('' if results.get('fallback', True) else ', no SLSQP fallback'), '',
             '| robot | method | success | cost median | cost mean | cost std | greedy steps '
             '(mean) | SLSQP fallback steps |',
             '| --- | --- | --- | --- | --- | --- | --- | --- |']
    for name, methods in results['robots'].items():
        cov = results.get('sequences', {}).get(name)
        if cov is not None and len(cov) != cov[-1] + 1:
            runs_, start = [], cov[0]
            for a, b in zip(cov, cov[1:] + [None]):
                if b != a + 1:
                    runs_.append(f'{start}-{a}')
                    start = b
            lines.insert(1, f'{name}: {len(cov)} sequences of the seeded list (indices '
                            f'{", ".join(runs_)})')
        for label, rs in methods.items():
            ok = [r for r in rs if r['success']]
            c = np.array([r['cost'] for r in ok], dtype=float)
            steps = np.array([r.get('steps', np.nan) for r in rs], dtype=float)
            lines.append(f"| {name} | {label} | {len(ok)}/{len(rs)} "
                         f"({100.0 * len(ok) / max(len(rs), 1):.0f} %) | "
                         + (f'{np.median(c):.4g} | {c.mean():.4g} | {c.std():.4g}' if c.size
                            else 'n/a | n/a | n/a')
                         + (f' | {np.nanmean(steps):.0f}' if np.isfinite(steps).any() else ' | -')
                         + (f" | {sum(r.get('fallback_steps', 0) for r in rs)} |"
                            if 'fallback_steps' in rs[0] else ' | - |'))
    for name, lab in results.get('start_shape', {}).items():
        lines.append(f'\n{name}: greedy trials start from the {lab} configuration (nominal lengths '
                     'of 2.29 from it)')
    lines += ['', 'Dissertation (fig. 2.14 and text): K5 greedy success 12 % (2.28) and 70 % '
                  '(2.29), octahedron 85 % and 75 %; the two-tiered planner always succeeds when a '
              'path exists and has the lowest cost.']
    return '\n'.join(lines) + '\n'


def plot_study(results: dict, path: Path) -> None:
    """Fig. 2.14: cost (2.40) per method and robot (box plots of successful trials) +
    success rates."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    names = list(results['robots'])
    fig, axes = plt.subplots(1, len(names), figsize=(6 * len(names), 4.5), squeeze=False)
    for ax, name in zip(axes[0], names):
        methods = results['robots'][name]
        labels, data, rates = [], [], []
        for label, rs in methods.items():
            c = [r['cost'] for r in rs if r['success']]
            labels.append(label.replace('two-tiered ', 'two-tiered\n'))
            data.append(c if c else [np.nan])
            rates.append(100.0 * len(c) / max(len(rs), 1))
        ax.boxplot(data, tick_labels=labels, showfliers=True)
        ax.set_yscale('log')
        ax.set_ylabel('cost (2.40) of successful trials')
        ax.set_title(f'{name}', pad=18)
        for k, rate in enumerate(rates):
            ax.text(k + 1, 1.02, f'{rate:.0f} %', transform=ax.get_xaxis_transform(), ha='center',
                    fontsize=9)
        ax.tick_params(axis='x', labelsize=8)
    fig.suptitle(f"greedy vs two-tiered, {results['trials']} random 5-waypoint sequences (success "
                 "rate above)",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``python -m truss_planner.study`` (see :func:`parse_args`)."""
    ap = argparse.ArgumentParser(prog='python -m truss_planner.study',
                                 description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest='cmd')
    c = sub.add_parser('compare', help='greedy vs two-tiered study (sec. 2.8, fig. 2.14)')
    f = sub.add_parser('figs', help='figs. 2.4-2.6 of the greedy planner')
    mg = sub.add_parser('merge', help='merge the results of several study runs')
    mg.add_argument('dirs', nargs='+')
    # the parent holds the defaults; a subcommand's copy of an option only overrides when given
    # (argparse lets a subparser's defaults overwrite what was parsed before the subcommand)
    hide = argparse.SUPPRESS
    for p in (ap, c):
        sup = p is not ap
        p.add_argument('--trials', type=int, default=hide if sup else 100,
                       help='random waypoint sequences (default 100)')
        p.add_argument('--robots', nargs='+', default=hide if sup else ['k5', 'octahedron_lar'],
                       help='library robots')
        p.add_argument('--seed', type=int, default=hide if sup else 0)
        p.add_argument('--first', type=int, default=hide if sup else 0,
                       help='run sequences first..last-1 only (split a study)')
        p.add_argument('--last', type=int, default=hide if sup else None)
        p.add_argument('--rigidity-normalisation', choices=RIGIDITY_NORMALISATIONS,
                       default=hide if sup else 'sum_sq',
                       help='denominator the rigidity limit refers to (eq. 2.17): sum_sq = sum '
                       'L^2 as printed (default), trace = tr(R^T R) = 2 sum L^2 (twice as strict)')
        p.add_argument('--rigidity-index-min', type=float, default=hide if sup else None,
                       help="rigidity limit in place of the robot files' (0.005)")
        p.add_argument('--no-fallback', dest='fallback', action='store_false',
                       default=hide if sup else True,
                       help='no SLSQP cross-check: a greedy trial fails at the first step the SQP '
                       'does not solve')
    for p in (ap, c, f, mg):
        sup = p is not ap
        p.add_argument('--out', default=hide if sup else None,
                       help='output folder (default runs/study; figs: runs/greedy_figs)')
        if p is not mg:
            p.add_argument('--com-step', type=float, default=hide if sup else 0.005,
                           help='greedy centre-of-mass step [m]')
    return ap


def parse_args(argv=None, parser: argparse.ArgumentParser | None = None) -> argparse.Namespace:
    """Command line of ``python -m truss_planner.study``. Options may come before or after the
    subcommand (``--out X figs`` and ``figs --out X`` are the same); without one, ``--out`` is
    ``runs/greedy_figs`` for ``figs`` and ``runs/study`` otherwise."""
    args = (parser or build_parser()).parse_args(argv)
    if args.out is None:
        args.out = 'runs/greedy_figs' if args.cmd == 'figs' else 'runs/study'
    return args


def main(argv=None) -> int:
    ap = build_parser()
    args = parse_args(argv, ap)
    if args.cmd == 'merge':
        res = merge_results(args.dirs, args.out)
        print(summarize(res))
        return 0
    if args.cmd == 'figs':
        if not args.com_step > 0:
            ap.error('--com-step must be positive')
        nums = greedy_figures(args.out, args.com_step)
        print(json.dumps(nums, indent=1, default=float))
        print(f'figures written to {args.out}/')
        return 0
    if args.trials < 1:
        ap.error('--trials must be at least 1')
    if not args.com_step > 0:
        ap.error('--com-step must be positive')
    if args.rigidity_index_min is not None and not 0.0 <= args.rigidity_index_min < 1.0:
        ap.error('--rigidity-index-min must be in [0, 1)')
    res = run_study(args.robots, args.trials, args.seed, args.com_step, args.out, first=args.first,
                    last=args.last, rigidity_normalisation=args.rigidity_normalisation,
                    rigidity_index_min=args.rigidity_index_min, fallback=args.fallback)
    print(summarize(res))
    print(f"written: {args.out}/table.md, results.json, fig2_14.png ({res['wall_s']:.0f} s)")
    return 0


if __name__ == '__main__':
    sys.exit(main())
