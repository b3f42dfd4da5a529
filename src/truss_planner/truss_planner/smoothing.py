"""Smoothing between primitives (sec. 2.7.4): ``python -m truss_planner.smoothing``.

Two studies, both with the optimiser of :mod:`truss_planner.gait` (40 knots per roll):

- primitives over 1 to 4 rolls along the straight pattern of support polygons (each roll keeps the
  newest vertex of the previous tipping edge), from the symmetric configuration to the symmetric
  configuration: cost per roll falls with the number of rolls (fig. 2.12);
- the repeating straight-line gait: start and end are tipping configurations, the start shape is
  optimised too and the end is its image under the glide reflection that maps a triangle and its
  tipping edge onto the next ones, with the node correspondence (eq. 2.39 replaces 2.38). Its cost
  per roll is reported as a fraction of the one-step primitive's (dissertation: octahedron 76 %,
  K5 everting 51 %, K5 rolling 46 %). As a check of the symmetry the same gait is also optimised
  with a two-roll period whose end is the start translated along the strip (every glide-symmetric
  one-roll solution is feasible for it): equal cost per roll means the glide symmetry costs
  nothing.

Notation
--------
J_p        cost (eq. 2.30) of a primitive over p rolls; J_p / p is the cost per roll (fig. 2.12)
J_rep      cost of one period (one roll) of the repeating gait (eq. 2.39)
fraction   J_rep / J_1
"""
from __future__ import annotations

import os

for _v in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_v, '1')

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from dataclasses import replace  # noqa: E402

import yaml  # noqa: E402

from truss_util.data import runs_dir  # noqa: E402

from .gait import (GaitPrimitive, build_problem, gait_dir, optimise_primitive,  # noqa: E402
                   save_gait, spec_by_name)
from .gait.sl1qp import solve_sl1qp  # noqa: E402

__all__ = ['multi_roll', 'repeating_gait', 'smoothing_study', 'formulation_checks',
           'DISSERTATION_FRACTION',
           'main']

#: Sec. 2.7.4: cost of the repeating gait as a fraction of the one-step primitive.
DISSERTATION_FRACTION = {'octahedron_roll': 0.76, 'k5_evert': 0.51, 'k5_roll': 0.46}


def multi_roll(base: str, rolls: int, progress=None) -> GaitPrimitive:
    """Primitive over ``rolls`` rolls (symmetric start and end), straight pattern."""
    spec = spec_by_name(f'{base}@{int(rolls)}') if rolls > 1 else spec_by_name(base)
    return optimise_primitive(spec, progress=progress)


def repeating_gait(base: str, progress=None, rolls: int = 1) -> GaitPrimitive:
    """Repeating straight-line gait (eq. 2.39): one period = ``rolls`` rolls (40 knots each),
    tipping start and end. ``rolls=1``: the end is the glide-reflected start; ``rolls=2``: the end
    is the start translated by one triangle side along the strip (a wider search space that holds
    every glide-symmetric solution)."""
    spec = spec_by_name(f'{base}@periodic')
    if rolls != 1:
        spec = replace(spec, rolls=int(rolls), name=f'{base}_periodic{int(rolls)}')
    return optimise_primitive(spec, progress=progress)


def smoothing_study(bases=('k5_roll', 'k5_evert', 'octahedron_roll'), max_rolls: int = 4,
                    progress=None,
                    log=print) -> dict:
    """Run both studies; returns ``{base: {'per_roll': [J_p/p], 'times': [...], 'repeating': J_rep,
    'fraction': J_rep/J_1, ...}}`` and the primitives under the key ``'_primitives'``."""
    out = {}
    prims = {}
    for base in bases:
        per_roll, times, status = [], [], []
        for p in range(1, max_rolls + 1):
            t0 = time.perf_counter()
            prim = multi_roll(base, p, progress)
            per_roll.append(prim.cost / p)
            times.append(time.perf_counter() - t0)
            status.append(prim.info['status'])
            prims[(base, p)] = prim
            log(f'  {base}: {p} roll(s): cost {prim.cost:.5f}, per roll {prim.cost / p:.5f}, '
                f'{prim.info["iterations"]} it, {times[-1]:.2f} s, {prim.info["status"]}')
        t0 = time.perf_counter()
        rep = repeating_gait(base, progress)
        prims[(base, 'repeating')] = rep
        frac = rep.cost / per_roll[0]
        log(f'  {base}: repeating gait (eq. 2.39): cost per roll {rep.cost:.5f} = '
            f'{100 * frac:.1f} % of the one-step primitive (dissertation '
            f'{100 * DISSERTATION_FRACTION.get(base, float("nan")):.0f} %), '
            f'{rep.info["iterations"]} it, {time.perf_counter() - t0:.2f} s, {rep.info["status"]}')
        t0 = time.perf_counter()
        rep2 = repeating_gait(base, progress, rolls=2)
        log(f'  {base}: two-roll period (translation along the strip): cost per roll '
            f'{rep2.cost / 2:.5f} = {100 * rep2.cost / 2 / per_roll[0]:.1f} %, '
            f'{rep2.info["iterations"]} it, '
            f'{time.perf_counter() - t0:.2f} s, {rep2.info["status"]}')
        out[base] = {'per_roll': [round(float(v), 6) for v in per_roll],
                     'times_s': [round(t, 3) for t in times],
                     'status': status, 'repeating_cost': round(float(rep.cost), 6),
                     'repeating_status': rep.info['status'], 'fraction': round(float(frac), 4),
                     'two_roll_period_cost_per_roll': round(float(rep2.cost / 2), 6),
                     'two_roll_period_status': rep2.info['status'],
                     'dissertation_fraction': DISSERTATION_FRACTION.get(base)}
    out['_primitives'] = prims
    return out


def formulation_checks(bases=('k5_roll', 'k5_evert', 'octahedron_roll'), log=print) -> dict:
    """Variants of the repeating gait that a reading of sec. 2.7.4 could mean, each as a fraction of
    the one-step primitive (``python -m truss_planner.smoothing --variants``).

    - ``glide``: ours (one roll per period, 40 intervals, glide reflection along the strip);
    - ``vertex_rotation``: eq. 2.39 with the rotation about the kept vertex (circles a vertex);
    - ``two_tips_40``: tipping start/end *and* the tip at j* = 20 kept (two rolls in 40 intervals);
    - ``one_roll_20``: one roll in 20 intervals;
    - ``start_<p>roll``: ours from the tip-to-tip piece of the p-roll primitive
      (other local optima?);
    - ``start_tip_shape``: ours from the interpolated tipping shape instead of the
      stitched primitives;
    - ``c_<c>``: ours and the one-step primitive with the tip length change bound c of eq. 2.37.

    Returns ``{base: {variant: {'cost_per_roll', 'fraction', 'status'}}}``.
    """
    out = {}
    for base in bases:
        one = optimise_primitive(spec_by_name(base))
        rep = spec_by_name(f'{base}@periodic')
        res = {}

        def run(label, spec, guess=one, z0=None, J1=one.cost):
            nlp, _ = build_problem(spec, None, guess)
            r = solve_sl1qp(nlp, z0=None if z0 is None else z0(nlp), max_iter=300)
            per = r.cost / spec.rolls
            ok = r.converged and r.max_violation <= 1e-6
            res[label] = {'cost_per_roll': round(float(per), 6),
                          'fraction': round(float(per / J1), 4),
                          'status': r.status if ok else f'{r.status} (violation '
                                                        f'{r.max_violation:.1e})'}
            log(f'  {base}: {label:18s} cost per roll {per:.5f} = {100 * per / J1:5.1f} % of the '
                f'one-step primitive  [{res[label]["status"]}]')

        run('glide', rep)
        run('vertex_rotation', replace(rep, pattern='vertex'))
        run('two_tips_40', replace(rep, rolls=2, knots_per_roll=20))
        run('one_roll_20', replace(rep, knots_per_roll=20))
        for p in (2, 3, 4):
            P = multi_roll(base, p)
            half = P.tip_knots[0]
            run(f'start_{p}roll', rep, z0=lambda nlp, P=P,
                half=half: nlp.z_of(P.configurations[half:half + 41]))
        try:
            run('start_tip_shape', rep, guess=None)
        except Exception as exc:  # the interpolated guess may not even give a solvable start
            res['start_tip_shape'] = {'status': f'failed: {exc}'}
        for c in (0.005, 0.02):
            one_c = optimise_primitive(replace(spec_by_name(base), tip_c=c))
            run(f'c_{c}', replace(rep, tip_c=c), guess=one_c, J1=one_c.cost)
        out[base] = res
    return out


def plot_study(res: dict, path_png) -> None:
    """Fig. 2.12: cost per roll against the number of rolls, the repeating gait dashed."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for c, (base, r) in enumerate((k, v) for k, v in res.items() if not k.startswith('_')):
        col = f'C{c}'
        p = list(range(1, len(r['per_roll']) + 1))
        ax.plot(p, r['per_roll'], 'o-', color=col, label=f'{base}')
        ax.axhline(r['repeating_cost'], color=col, ls='--', lw=0.9,
                   label=f'{base} repeating ({100 * r["fraction"]:.0f} %)')
    ax.set_xlabel('rolls optimised together')
    ax.set_ylabel('cost per roll (eq. 2.30)')
    ax.set_xticks(range(1, 5))
    ax.set_title('Smoothing over multiple support polygons (fig. 2.12)')
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path_png, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='truss_planner.smoothing',
                                 description=__doc__.splitlines()[0])
    ap.add_argument('--out', default=None,
                    help='gait directory (default: the installed one, share/truss_planner/config/'
                    'gaits; with a symlink install its files are the sources)')
    ap.add_argument('--plots', default=None, help='plot directory (default runs/gaits)')
    ap.add_argument('--bases', nargs='*', default=['k5_roll', 'k5_evert', 'octahedron_roll'])
    ap.add_argument('--max-rolls', type=int, default=4)
    ap.add_argument('--quiet', action='store_true')
    ap.add_argument('--variants', action='store_true',
                    help='only the formulation checks of the repeating gait (writes '
                         'runs/gaits/smoothing_variants.yaml)')
    args = ap.parse_args(argv)
    if args.variants:
        plots = Path(args.plots) if args.plots else runs_dir() / 'gaits'
        plots.mkdir(parents=True, exist_ok=True)
        print('repeating gait (eq. 2.39): formulation variants', flush=True)
        res = formulation_checks(args.bases, log=lambda s: print(s, flush=True))
        (plots / 'smoothing_variants.yaml').write_text(yaml.safe_dump(res, sort_keys=False))
        print(f'wrote {plots / "smoothing_variants.yaml"}')
        return 0
    out = Path(args.out) if args.out else gait_dir()
    plots = Path(args.plots) if args.plots else runs_dir() / 'gaits'
    out.mkdir(parents=True, exist_ok=True)
    plots.mkdir(parents=True, exist_ok=True)
    print('smoothing study (sec. 2.7.4)', flush=True)
    prog = None if args.quiet else (lambda s: print(s, flush=True))
    res = smoothing_study(args.bases, args.max_rolls, progress=prog,
                          log=lambda s: print(s, flush=True))
    prims = res.pop('_primitives')
    for (base, key), prim in prims.items():
        if key == 'repeating':
            save_gait(prim, out / f'{base}_repeating.yaml')
        else:
            save_gait(prim, plots / f'{base}_{key}roll.yaml')
    (out / 'smoothing.yaml').write_text('# sec. 2.7.4 smoothing study (truss_planner.smoothing)\n'
                                        + yaml.safe_dump(res, sort_keys=False))
    plot_study(res, plots / 'smoothing_fig2_12.png')
    print(f'wrote {out / "smoothing.yaml"} and {plots / "smoothing_fig2_12.png"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
