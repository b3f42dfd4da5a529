"""Benchmark: synchronous rounds to agreement on recorded control cycles, plain ADMM against the
current scheme (ADMM rounds + finite-time agreement rounds), in the same run.

    python bench/bench_convergence.py RUN [--cycles 40] [--first C] [--warmup 3] [--tol 1e-4]
                                          [--max-rounds 400]

``RUN`` is a run folder with a bag (``trussbot demo --run-dir RUN``). N consecutive recorded cycles
are replayed in this process with the 12 roller ModuleAgents (:mod:`roller_node.agent`): every
module gets the measurement it had at its recorded cycle start (from the bag), the cycle's
commands and gait reference (:mod:`roller_node.replay`), the true supports (its contact sensor).
Each variant carries its own warm start from cycle to cycle (estimate moved along its own applied
motion, multipliers kept, as the node does); both start from the recorded agreed estimate and
motion of the cycle before the first, with zero multipliers (``--warmup`` cycles are not counted).

- (a) plain ADMM as before the agreement rounds: ``AgentSettings(agreement=False)``, estimation
  and control penalties alpha_p 0.3 / alpha_r 3, rounds until every module's copy is within
  ``--tol`` of every other and no copy moves by more than ``--tol`` in a round (estimation [m],
  then control from the agreed estimates [m/s]); capped at ``--max-rounds``;
- (b) the current scheme, roller_node's defaults (``PARAMS``): its ADMM rounds, then the
  finite-time averaging rounds after which the copies agree to rounding; rounds = ADMM rounds +
  agreement rounds (checked: spread <= ``--tol`` at the end).

Printed and written to ``runs/bench_convergence/bench_convergence.json`` and ``.png``: rounds per
phase (median, p90, max), the ratio (b)/(a) of the medians, wall time per round of the in-process
step (all 12 agents, one process) and per phase, each as a ratio (b)/(a); and for context how far
each variant's agreed vector is from the centralised optimum of the problems the modules hold
(:func:`admm_node.centralized.solve_quadratic`; up to directions the problems leave free, such as a
translation no anchor fixes) and the estimate from the true positions. Not a
timed test: the ratio within one run is what counts (load average printed).
"""
from __future__ import annotations

import os

for _v in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_v, '1')

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
for _p in ('src/truss_kinematics', 'src/truss_util', 'src/truss_sim', 'src/truss_bringup',
           'src/admm_node', 'src/roller_node'):
    sys.path.insert(0, str(ROOT / _p))

from admm_node.consensus import AdmmError, AdmmParams  # noqa: E402
from admm_node.centralized import solve_quadratic  # noqa: E402
from roller_node import replay as rp  # noqa: E402
from roller_node.agent import Measurement, ModuleAgent  # noqa: E402
from truss_bringup.analysis import convergence as cv  # noqa: E402
from truss_bringup.analysis.cycle_log import PHASE_CONTROL, PHASE_ESTIMATION, read_cycle_log  # noqa: E402

VARIANTS = ('a', 'b')
LABEL = {'a': '(a) plain ADMM', 'b': '(b) current'}


def _measurement(rows, t):
    """The module's latest measurement at or before ``t`` (None: none yet)."""
    k = int(np.searchsorted([r.stamp for r in rows], t, side='right')) - 1
    if k < 0:
        return None
    r = rows[k]
    return Measurement(r.stamp, r.encoder, r.neighbour_vertices, r.relative_positions, r.contact)


def _centralised(problems):
    try:
        return solve_quadratic(problems)
    except (AdmmError, np.linalg.LinAlgError):
        return None


def _distance(problems, x, x_c) -> float:
    """``||x - x_c||_inf`` up to the directions the problems leave free (the null space of the
    stacked cost and equality rows: e.g. a translation no anchor fixes in a cycle, where the
    centralised least squares picks the minimum-norm point); NaN without ``x_c``."""
    if x_c is None:
        return math.nan
    from scipy.linalg import null_space
    M = np.vstack([np.vstack([p.D for p in problems]), np.vstack([p.A for p in problems])])
    d = np.asarray(x, dtype=float) - x_c
    N = null_space(M, rcond=1e-9)
    if N.size:
        d = d - N @ (N.T @ d)
    return float(np.abs(d).max())


class Replay:
    """One variant's 12 agents, stepped through recorded cycles."""

    def __init__(self, robot, settings, budget: bool, tol: float, max_rounds: int,
                 params: dict) -> None:
        self.robot = robot
        self.agents = [ModuleAgent(robot, i, settings) for i in range(robot.n_modules)]
        self.nbrs = [list(a.neighbours) for a in self.agents]
        self.budget, self.tol, self.max_rounds = budget, tol, max_rounds
        self.normal = rp.control_settings(params, False)
        self.tracking = rp.control_settings(params, True)
        self.applied = None          # (n, dim) the motion applied in the previous cycle
        self.prev_start = None

    def seed(self, x_hat, x_dot, start):
        for a in self.agents:
            rp.seed_agent(a, x_hat, x_dot)
        self.applied, self.prev_start = x_dot, start

    def cycle(self, meas, starts, commands, refs, lead, held) -> dict:
        """One cycle; ``meas[i]``, ``starts[i]``, ``commands[i]``, ``refs[i]`` per module."""
        ag = self.agents
        t0 = float(np.median(starts))
        for a in ag:
            if self.applied is not None and self.prev_start is not None and t0 > self.prev_start:
                a.predict(self.applied, t0 - self.prev_start)
            else:
                a.forget_motion()
        self.prev_start = t0
        Y0 = np.stack([a.begin_estimation(meas[i], starts[i] + lead) for i, a in enumerate(ag)])
        s = ag[0].settings
        K = ag[0].agreement_rounds
        est = rp.synchronous_phase(lambda i, X: ag[i].estimation_step(X), Y0, self.nbrs,
                                   self.tol, self.max_rounds,
                                   budget=s.est_iterations + K if self.budget else None)
        est_problems = [a.est.problem for a in ag]
        tracking = any(r is not None for r in refs)
        for a in ag:
            ctrl = self.tracking if tracking else self.normal
            if a.settings.control is not ctrl:
                a.settings = replace(a.settings, control=ctrl)
        Y0 = np.stack([a.begin_control(commands[i], refs[i]) for i, a in enumerate(ag)])
        ctl = rp.synchronous_phase(lambda i, X: ag[i].control_step(X), Y0, self.nbrs,
                                   self.tol, self.max_rounds,
                                   budget=s.ctrl_iterations + K if self.budget else None)
        res = [a.finish(ctl.Y[self.nbrs[i]]) for i, a in enumerate(ag)]
        scale = min(r.scale for r in res)
        x_dot = ctl.Y.mean(axis=0).reshape(self.robot.n, self.robot.dim)
        self.applied = None if held else scale * x_dot
        x_est = est.Y.mean(axis=0)
        ctrl_problems = [a.ctrl.problem for a in ag]
        ce = _centralised(est_problems)
        cc = _centralised(ctrl_problems)
        return {'est_rounds': est.rounds, 'ctrl_rounds': ctl.rounds,
                'est_rounds_run': est.rounds_run, 'ctrl_rounds_run': ctl.rounds_run,
                'est_wall_per_round': est.wall_per_round,
                'ctrl_wall_per_round': ctl.wall_per_round,
                'est_spread': est.spreads[-1], 'ctrl_spread': ctl.spreads[-1],
                'est_vs_centralised': _distance(est_problems, x_est, ce),
                'ctrl_vs_centralised': _distance(ctrl_problems, ctl.Y.mean(axis=0), cc),
                'x_est': x_est, 'scale': scale}


def _pick_cycles(log, robot, first, count, min_start) -> list[int]:
    """``count`` consecutive cycles from ``first`` (default: the first one starting at or after
    ``min_start`` s) whose every module's measurement and start are recorded."""
    starts = cv.cycle_starts(log, robot)
    ok = sorted(c for c in log.cycles()
                if all((m, c) in starts for m in range(robot.n_modules)))
    if first is None:
        late = [c for c in ok if min(starts[(m, c)] for m in range(robot.n_modules)) >= min_start]
        if not late:
            raise SystemExit(f'bench_convergence: no cycle starts after {min_start} s')
        first = late[0]
    run = [c for c in ok if first <= c < first + count]
    if len(run) < 2:
        raise SystemExit(f'bench_convergence: fewer than 2 recorded cycles from cycle {first}')
    return run


def _rounds(r: dict, ph: str) -> str:
    n = r[f'{ph}_rounds']
    return str(n) if n is not None else f'>{r[ph + "_rounds_run"]}'


def _stat(v):
    v = [x for x in v if x is not None and math.isfinite(x)]
    if not v:
        return {'median': None, 'p90': None, 'max': None}
    return {'median': float(np.median(v)), 'p90': float(np.percentile(v, 90)),
            'max': float(np.max(v))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('run', help='run folder holding bag/ (or the bag directory)')
    ap.add_argument('--cycles', type=int, default=40, help='consecutive recorded cycles')
    ap.add_argument('--first', type=int, default=None, help='first cycle (default: see --after)')
    ap.add_argument('--after', type=float, default=10.0,
                    help='default first cycle: the first one starting after this sim time [s]')
    ap.add_argument('--warmup', type=int, default=3, help='cycles not counted (zero multipliers)')
    ap.add_argument('--tol', type=float, default=1e-4, help='agreement: copies within this')
    ap.add_argument('--max-rounds', type=int, default=400, help='cap of the plain ADMM rounds')
    ap.add_argument('--robot', help='robot file (default: run.json, else the recorded name)')
    ap.add_argument('--out', default=str(ROOT / 'runs' / 'bench_convergence'))
    a = ap.parse_args(argv)
    from truss_bringup.analysis.run import resolve_robot
    run = Path(a.run)
    t_read = time.perf_counter()
    log = read_cycle_log(run)
    run_dir = run if (run / 'bag').is_dir() else run.parent
    robot = resolve_robot(run_dir, a.robot, log.robot_name)
    params = rp.node_parameters(cv.run_module_params(run), strict=False)
    cycles = _pick_cycles(log, robot, a.first, a.cycles + a.warmup, a.after)
    print(f'bench_convergence: {run} ({robot.name}, {robot.n_modules} modules), cycles '
          f'{cycles[0]}..{cycles[-1]} ({len(cycles)}, first {a.warmup} not counted), '
          f'tol {a.tol:g}; '
          f'bag read in {time.perf_counter() - t_read:.1f} s', flush=True)
    agents = [f'module_{i}' for i in range(robot.n_modules)]
    starts = cv.cycle_starts(log, robot)
    estimates, moved = {}, {}
    for (ph, c), rec in log.phases.items():
        if ph == PHASE_ESTIMATION:
            x, _, _ = cv.agreed_vector(rec.final, agents)
            if x is not None:
                estimates[c] = x
    by = log.by_cycle()
    for s in log.status:
        if not s.held and s.agent.startswith('module_'):
            moved[(int(s.agent[7:]), s.cycle)] = s.scale if math.isfinite(s.scale) else 1.0
    active = rp.replay_commands(robot, log, params, starts, estimates, moved)
    lead = rp.lead_time(params)
    sb = rp.agent_settings(params)
    pa = AdmmParams(alpha_p=0.3, alpha_r=3.0)
    settings = {'a': replace(sb, agreement=False, est=pa, ctrl=pa), 'b': sb}
    variants = {v: Replay(robot, settings[v], v == 'b', a.tol, a.max_rounds, params)
                for v in VARIANTS}
    print(f'  (a) plain ADMM: alpha 0.3/3, until agreed (cap {a.max_rounds}); (b) current: '
          f'{sb.est_iterations}+{variants["b"].agents[0].agreement_rounds} estimation, '
          f'{sb.ctrl_iterations}+{variants["b"].agents[0].agreement_rounds} control rounds, '
          f'alpha est {sb.est.alpha_p}/{sb.est.alpha_r}, ctrl {sb.ctrl.alpha_p}/{sb.ctrl.alpha_r}',
          flush=True)
    # both start from the recorded agreed estimate and applied motion of the cycle before
    c_prev = cycles[0] - 1
    x_prev = estimates.get(c_prev)
    if x_prev is None:
        x_prev = estimates.get(cycles[0], robot.x0.reshape(-1))
    rec = log.phases.get((PHASE_CONTROL, c_prev))
    xd_prev = cv.agreed_vector(rec.final, agents)[0] if rec is not None else None
    sc_prev = min([s.scale for s in by.get(c_prev, []) if not s.held
                   and math.isfinite(s.scale)] or [0.0])
    t_prev = float(np.median([starts[(m, c_prev)] for m in range(robot.n_modules)
                              if (m, c_prev) in starts] or [math.nan]))
    for v in VARIANTS:
        variants[v].seed(np.asarray(x_prev).reshape(robot.n, robot.dim),
                         None if xd_prev is None else
                         sc_prev * np.asarray(xd_prev).reshape(robot.n, robot.dim),
                         t_prev if math.isfinite(t_prev) else None)
    rows = {v: [] for v in VARIANTS}
    for k, c in enumerate(cycles):
        st = [starts[(m, c)] for m in range(robot.n_modules)]
        meas = [_measurement(log.measurements.get(m, []), st[m]) for m in range(robot.n_modules)]
        if any(m is None for m in meas):
            print(f'  cycle {c}: a module has no measurement yet: skipped', flush=True)
            continue
        cmds = [active[(m, c)].commands if (m, c) in active else ()
                for m in range(robot.n_modules)]
        st_rows = {int(s.agent[7:]): s for s in by.get(c, []) if s.agent.startswith('module_')}
        if log.has_x_dot_ref:
            refs = [st_rows[m].x_dot_ref if m in st_rows else None
                    for m in range(robot.n_modules)]
        else:
            refs = [active[(m, c)].x_dot_ref if (m, c) in active else None
                    for m in range(robot.n_modules)]
        held = bool(st_rows) and all(s.held for s in st_rows.values())
        state = log.state_at(float(np.median(st)) + lead)
        line = [f'  cycle {c}{" (warm-up)" if k < a.warmup else ""}:']
        for v in VARIANTS:
            r = variants[v].cycle(meas, st, cmds, refs, lead, held)
            r['est_vs_true'] = (float(np.abs(r.pop('x_est') - state[0].reshape(-1)).max())
                                if state is not None else math.nan)
            r['cycle'] = c
            if k >= a.warmup:
                rows[v].append(r)
            line.append(f'{v} est {_rounds(r, "est")} ctrl {_rounds(r, "ctrl")} rounds;')
        print(' '.join(line), flush=True)
    res = {'run': str(run), 'robot': robot.name, 'cycles': [r['cycle'] for r in rows['b']],
           'tol': a.tol, 'max_rounds': a.max_rounds, 'warmup': a.warmup,
           'settings': {v: {'agreement': settings[v].agreement,
                            'est_iterations': settings[v].est_iterations,
                            'ctrl_iterations': settings[v].ctrl_iterations,
                            'agreement_rounds': variants[v].agents[0].agreement_rounds,
                            'est_alpha': [settings[v].est.alpha_p, settings[v].est.alpha_r],
                            'ctrl_alpha': [settings[v].ctrl.alpha_p, settings[v].ctrl.alpha_r]}
                        for v in VARIANTS},
           'per_cycle': rows}
    summ = {}
    for v in VARIANTS:
        rr = rows[v]
        summ[v] = {k: _stat([r[k] for r in rr]) for k in (
            'est_wall_per_round', 'ctrl_wall_per_round', 'est_vs_centralised',
            'ctrl_vs_centralised', 'est_vs_true', 'est_spread', 'ctrl_spread')}
        for ph in ('est', 'ctrl'):       # a cycle not agreed within the cap counts with the cap
            summ[v][f'{ph}_rounds'] = _stat([r[f'{ph}_rounds'] if r[f'{ph}_rounds'] is not None
                                             else r[f'{ph}_rounds_run'] for r in rr])
        summ[v]['est_not_agreed'] = sum(r['est_rounds'] is None for r in rr)
        summ[v]['ctrl_not_agreed'] = sum(r['ctrl_rounds'] is None for r in rr)
        for ph in ('est', 'ctrl'):       # wall per phase: rounds run x wall per round
            summ[v][f'{ph}_wall_per_phase'] = _stat(
                [r[f'{ph}_rounds_run'] * r[f'{ph}_wall_per_round'] for r in rr])
    res['summary'] = summ

    def med(v, key):
        return summ[v][key]['median']

    def ratio(key):
        x, y = med('b', key), med('a', key)
        return None if x is None or not y else x / y

    res['ratios_b_over_a'] = {k: ratio(k) for k in (
        'est_rounds', 'ctrl_rounds', 'est_wall_per_round', 'ctrl_wall_per_round',
        'est_wall_per_phase', 'ctrl_wall_per_phase')}
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = math.nan
    res['load'] = load

    def f(x, fmt):
        return 'n/a' if x is None else format(x, fmt)

    n = len(rows['b'])
    print(f'\nrounds to agreement within {a.tol:g} on {n} recorded cycles (median / p90 / max; '
          f'wall times of the in-process step, 12 agents, one process; load {load:.1f}):')
    print(f'  {"":34s} {LABEL["a"]:>22s} {LABEL["b"]:>22s} {"(b)/(a)":>9s}')
    for key, what, scale_, fmt in (
            ('est_rounds', 'estimation rounds', 1.0, '.0f'),
            ('ctrl_rounds', 'control rounds', 1.0, '.0f'),
            ('est_wall_per_round', 'estimation wall per round [ms]', 1e3, '.3f'),
            ('ctrl_wall_per_round', 'control wall per round [ms]', 1e3, '.3f'),
            ('est_wall_per_phase', 'estimation wall per phase [ms]', 1e3, '.2f'),
            ('ctrl_wall_per_phase', 'control wall per phase [ms]', 1e3, '.2f')):
        cells = []
        for v in VARIANTS:
            s = summ[v][key]
            cells.append('/'.join(f(None if s[q] is None else s[q] * scale_, fmt)
                                  for q in ('median', 'p90', 'max')))
        r = res['ratios_b_over_a'][key]
        print(f'  {what:34s} {cells[0]:>22s} {cells[1]:>22s} {f(r, ".3f"):>9s}')
    for v in VARIANTS:
        s = summ[v]
        print(f'  {LABEL[v]}: not agreed within the cap (counted with the cap above): estimation '
              f'{s["est_not_agreed"]}, control {s["ctrl_not_agreed"]} of {n} cycles')
    print('  distance of the agreed vector (mean of the copies) from the centralised optimum of '
          'the modules\' problems, median / max:')
    for v in VARIANTS:
        s = summ[v]
        print(f'    {LABEL[v]}: estimation {f(s["est_vs_centralised"]["median"], ".2e")} / '
              f'{f(s["est_vs_centralised"]["max"], ".2e")} m, control '
              f'{f(s["ctrl_vs_centralised"]["median"], ".2e")} / '
              f'{f(s["ctrl_vs_centralised"]["max"], ".2e")} m/s; estimate - true positions '
              f'{f(s["est_vs_true"]["median"], ".2e")} m')
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / 'bench_convergence.json').write_text(json.dumps(res, indent=1, default=float))
    try:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(1, 3, figsize=(15, 4))
        for j, (ph, unit) in enumerate((('est', 'estimation [m]'), ('ctrl', 'control [m/s]'))):
            for v, mk in (('a', 'o'), ('b', 's')):
                cyc = np.array([r['cycle'] for r in rows[v]])
                y = np.array([r[f'{ph}_rounds_run'] for r in rows[v]], dtype=float)
                capped = np.array([r[f'{ph}_rounds'] is None for r in rows[v]], dtype=bool)
                ax[j].plot(cyc[~capped], y[~capped], mk, ms=4, label=LABEL[v])
                if capped.any():
                    ax[j].plot(cyc[capped], y[capped], 'x', ms=6, color='tab:red',
                               label=f'{LABEL[v]}: not agreed within the cap')
            ax[j].set_yscale('log')
            ax[j].set_xlabel('recorded cycle')
            ax[j].set_ylabel('synchronous rounds to agreement')
            ax[j].set_title(f'{unit}: copies within {a.tol:g}', fontsize=9)
            ax[j].grid(alpha=0.3, which='both')
            ax[j].legend(fontsize=8)
        for v, mk in (('a', 'o'), ('b', 's')):
            cyc = [r['cycle'] for r in rows[v]]
            for key, lab, ls in (('est_vs_centralised', 'estimate [m]', '-'),
                                 ('ctrl_vs_centralised', 'motion [m/s]', ':')):
                ax[2].semilogy(cyc, [max(r[key], 1e-17) for r in rows[v]], mk, ls=ls, ms=3,
                               lw=0.8, label=f'{LABEL[v]}: {lab}')
        ax[2].set_xlabel('recorded cycle')
        ax[2].set_ylabel('|agreed - centralised optimum|_inf')
        ax[2].set_title("agreed vector against the centralised optimum of the modules' problems",
                        fontsize=9)
        ax[2].grid(alpha=0.3, which='both')
        ax[2].legend(fontsize=7)
        fig.suptitle(f'{robot.name}: rounds to agreement on recorded cycles ({run.name}); '
                     'median ratio (b)/(a): estimation '
                     f'{f(res["ratios_b_over_a"]["est_rounds"], ".3f")}, control '
                     f'{f(res["ratios_b_over_a"]["ctrl_rounds"], ".3f")}', fontsize=9)
        fig.tight_layout()
        fig.savefig(out / 'bench_convergence.png', dpi=100)
        print(f'  json and plot: {out / "bench_convergence.json"}, {out / "bench_convergence.png"}')
    except ImportError:
        print(f'  json: {out / "bench_convergence.json"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
