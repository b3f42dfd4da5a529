"""Benchmark of the greedy one-step planner (sec. 2.6) against scipy SLSQP on the same problems.

For each robot a sequence of greedy step problems (x_prev, support, centre-of-mass target) is
recorded by driving the centre of mass along a path with the planner. The same problems are then
solved, in the same run and interleaved step by step, by

- ``sqp-daqp``: :class:`truss_planner.greedy.GreedyPlanner` (SQP, dense active-set DAQP
  subproblems, compiled analytic derivatives, predictor start; the default);
- ``sqp-osqp``: the same SQP with warm-started OSQP subproblems (``SQPSettings.qp_solver``);
- ``slsqp``: scipy SLSQP on the same variables, objective, constraints, margins and *the same
  compiled callbacks*, from the same start (the strongest SLSQP baseline);
- ``slsqp-numpy``: the same SLSQP set-up with the numpy reference callbacks;
- ``plain-slsqp``: a straightforward scipy SLSQP formulation of 2.23-2.27 written the way one would
  without this package's machinery: all ``n*dim`` coordinates as variables, the support (2.24) and
  the centre-of-mass step as equality rows, ``truss_kinematics.constraints`` (lengths, collisions,
  angles, rigidity, ground, move; numpy, analytic Jacobians) as inequality rows, analytic objective
  gradient ``2 R^T (L - L_ref)``, start ``x^{j-1}`` (the issue's ~110-130 ms per K5 step baseline);
- ``plain-slsqp-fd``: the same with scipy's default finite-difference gradients (no ``jac``).

The plain baselines have no interior margin, so their points are accepted with a 1e-9 tolerance
(``truss_kinematics.constraints.is_feasible``'s default) plus the same centre-of-mass check; ours
and the SLSQP fed our callbacks must pass the strict check (no violation at all).

Printed per robot: median and max wall time per step, median CPU (thread) time per step (robust to
other load on the machine), how many steps each method solved, agreement of the objective values,
and the ratios of the medians. Dissertation: 1893 solves, mean 63 ms, max 153 ms (MATLAB fmincon).
Target: <= 5 ms per K5 step and >= 20x faster than SLSQP with the same feasibility.

Run: ``source scripts/env.sh && python bench/bench_greedy.py [--steps 120] [--robots k5
octahedron_lar] [--no-fd]``.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for p in ('src/truss_kinematics', 'src/truss_planner'):
    sys.path.insert(0, str(ROOT / p))


def record_problems(robot, objective: str, n_steps: int, com_step: float):
    """Greedy step problems along a path: (x_prev, support, target, x_start) per step."""
    from truss_planner.greedy import GreedyPlanner

    planner = GreedyPlanner(robot, objective, com_step=com_step, fallback=False)
    waypoints = [[1.5, 0.0], [1.5, 1.0], [0.0, 1.0], [0.0, 2.0], [1.5, 2.0]]
    problems = []

    def grab(k, run):
        j = len(run.configurations) - 1
        problems.append((run.configurations[j - 1], run.supports[j - 1],
                         planner.com(run.pre_roll[j])[:2]))

    run = planner.follow(waypoints, max_steps=n_steps, progress=grab)
    return problems, run


def plain_slsqp_step(robot, x_prev, support, target, L_ref, rigidity: bool, jac: bool = True,
                     maxiter: int = 200, ftol: float = 1e-10):
    """A plain scipy SLSQP formulation of the greedy step (2.23-2.27), independent of the planner.

    Variables: all coordinates ``x.reshape(-1)``. Objective ``||L(x) - L_ref||^2`` (2.28/2.29) with
    gradient ``2 R(x)^T (L - L_ref)`` (R the scaled rigidity matrix, eq. 2.3). Equalities: support
    vertices fixed (2.24) and the horizontal centre of mass at ``target`` (2.21). Inequalities:
    ``-g(x) >= 0`` with ``g`` from :func:`truss_kinematics.constraints.constraints` (2.11, 2.12,
    2.14, 2.17 when ``rigidity``, ground 2.25, move 2.27). ``jac=False``: scipy's finite
    differences.

    Returns (success, x_new, objective, max_violation, com_error, nit).
    """
    from scipy.optimize import minimize
    from truss_kinematics.constraints import constraints
    from truss_kinematics.mass import mass_matrix

    n, dim = robot.n, robot.dim
    E = np.asarray(robot.edges)
    x_prev = np.asarray(x_prev, dtype=float)
    Mh = mass_matrix(robot)[:dim - 1]
    sup_cols = (np.asarray(support)[:, None] * dim + np.arange(dim)).reshape(-1)
    b_sup = x_prev.reshape(-1)[sup_cols]

    def f(z):
        x = z.reshape(n, dim)
        r = np.linalg.norm(x[E[:, 0]] - x[E[:, 1]], axis=1) - L_ref
        return float(r @ r)

    def df(z):
        x = z.reshape(n, dim)
        d = x[E[:, 0]] - x[E[:, 1]]
        L = np.linalg.norm(d, axis=1)
        w = (2.0 * (L - L_ref) / L)[:, None] * d
        g = np.zeros((n, dim))
        np.add.at(g, E[:, 0], w)
        np.add.at(g, E[:, 1], -w)
        return g.reshape(-1)

    def g_ineq(z):
        return -constraints(robot, z.reshape(n, dim), x_prev, rigidity=rigidity, jacobian=False).g

    def dg_ineq(z):
        return -constraints(robot, z.reshape(n, dim), x_prev, rigidity=rigidity).J

    def h_eq(z):
        return np.concatenate([z[sup_cols] - b_sup, Mh @ z - target])

    A_eq = np.vstack([np.eye(n * dim)[sup_cols], Mh])
    cons = [{'type': 'ineq', 'fun': g_ineq}, {'type': 'eq', 'fun': h_eq}]
    if jac:
        cons[0]['jac'] = dg_ineq
        cons[1]['jac'] = lambda z: A_eq
    res = minimize(f, x_prev.reshape(-1), jac=df if jac else None, method='SLSQP', constraints=cons,
                   options={'maxiter': maxiter, 'ftol': ftol})
    x_new = res.x.reshape(n, dim)
    cs = constraints(robot, x_new, x_prev, rigidity=rigidity, jacobian=False)
    viol = max(cs.max_violation(), float(np.max(np.abs(res.x[sup_cols] - b_sup), initial=0.0)))
    com_err = float(np.max(np.abs(Mh @ res.x - target), initial=0.0))
    ok = bool(res.success) and viol <= 1e-9 and com_err <= 1e-7
    return ok, x_new, float(res.fun), viol, com_err, int(res.nit)


METHODS = ('sqp-daqp', 'sqp-osqp', 'slsqp', 'slsqp-numpy', 'plain-slsqp', 'plain-slsqp-fd')


def bench_robot(name: str, n_steps: int, fd: bool = True) -> dict:
    from truss_kinematics.model import load_robot
    from truss_planner.greedy import GreedyPlanner, slsqp_step

    robot = load_robot(ROOT / 'src' / 'truss_kinematics' / 'config' / 'robots' / f'{name}.yaml')
    com_step = 0.01 if robot.is_isoperimetric else 0.02
    problems, run = record_problems(robot, '2.28', n_steps, com_step)
    ours = GreedyPlanner(robot, '2.28', com_step=com_step, fallback=False)
    osqp_settings = replace(ours.settings, qp_solver='osqp')
    ours_osqp = GreedyPlanner(robot, '2.28', com_step=com_step, fallback=False,
                              settings=osqp_settings)
    ref = GreedyPlanner(robot, '2.28', com_step=com_step)            # compiled callbacks for SLSQP
    ref_np = GreedyPlanner(robot, '2.28', com_step=com_step, compiled=False)
    rig = ours.rows.enforce_rigidity
    methods = [k for k in METHODS if fd or k != 'plain-slsqp-fd']
    if robot.is_isoperimetric:             # the plain formulation has no tube-length rows
        methods = [k for k in methods if not k.startswith('plain')]

    def solve(key, x_prev, support, target):
        if key == 'sqp-daqp':
            st = ours.step(x_prev, support, target)
            return st.success, st.objective
        if key == 'sqp-osqp':
            st = ours_osqp.step(x_prev, support, target)
            return st.success, st.objective
        if key == 'slsqp':
            st = slsqp_step(ref, x_prev, support, target)
            return st.success, st.objective
        if key == 'slsqp-numpy':
            st = slsqp_step(ref_np, x_prev, support, target)
            return st.success, st.objective
        L_ref = ours.reference_lengths(x_prev)
        ok, _, obj, *_ = plain_slsqp_step(robot, x_prev, support, target, L_ref, rig,
                                          jac=(key == 'plain-slsqp'))
        return ok, obj

    # warm up (compiled kernels load from the numba cache; OSQP workspaces are set up)
    x0, s0, t0 = problems[0]
    for key in methods:
        solve(key, x0, s0, t0)
    ours = GreedyPlanner(robot, '2.28', com_step=com_step, fallback=False)
    ours_osqp = GreedyPlanner(robot, '2.28', com_step=com_step, fallback=False,
                              settings=osqp_settings)
    rec = {k: {'wall': [], 'cpu': [], 'ok': 0, 'obj': []} for k in methods}
    for x_prev, support, target in problems:
        for key in methods:                 # interleaved: every method sees the same load
            w0, c0 = time.perf_counter(), time.thread_time()
            ok, obj = solve(key, x_prev, support, target)
            rec[key]['wall'].append(time.perf_counter() - w0)
            rec[key]['cpu'].append(time.thread_time() - c0)
            rec[key]['ok'] += int(ok)
            rec[key]['obj'].append(obj if ok else np.nan)
    out = {'robot': name, 'steps': len(problems), 'path_steps': len(run.steps), 'methods': methods}
    for key, r in rec.items():
        out[key] = {'median_ms': 1e3 * float(np.median(r['wall'])),
                    'max_ms': 1e3 * float(np.max(r['wall'])),
                    'cpu_median_ms': 1e3 * float(np.median(r['cpu'])),
                    'cpu_max_ms': 1e3 * float(np.max(r['cpu'])),
                    'solved': r['ok'], 'obj': np.array(r['obj'])}
    a = out['sqp-daqp']['obj']
    out['agree'] = {}
    for key in methods[1:]:
        b = out[key]['obj']
        both = np.isfinite(a) & np.isfinite(b)
        rel = np.abs(a[both] - b[both]) / np.maximum(np.abs(b[both]), 1e-12)
        out['agree'][key] = (int(both.sum()), float(np.max(rel, initial=0.0)),
                             int(np.sum(a[both] <= b[both] * (1 + 1e-6) + 1e-12)))
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--steps', type=int, default=120, help='greedy steps recorded per robot')
    ap.add_argument('--robots', nargs='+', default=['k5', 'octahedron_lar', 'octahedron'])
    ap.add_argument('--no-fd', action='store_true',
                    help='skip the finite-difference SLSQP baseline (slow)')
    args = ap.parse_args(argv)
    print(f'greedy step benchmark: {args.steps} recorded steps per robot (objective 2.28); '
          f'all methods interleaved step by step in this process')
    for name in args.robots:
        r = bench_robot(name, args.steps, fd=not args.no_fd)
        print(f"\n{name}: {r['steps']} step problems")
        print(f"  {'method':<15} {'median ms':>10} {'max ms':>8} {'cpu med ms':>11} "
              f"{'cpu max ms':>11} {'solved':>8}")
        for key in r['methods']:
            m = r[key]
            print(f"  {key:<15} {m['median_ms']:>10.2f} {m['max_ms']:>8.2f} "
                  f"{m['cpu_median_ms']:>11.2f} {m['cpu_max_ms']:>11.2f} "
                  f"{m['solved']:>4}/{r['steps']}")
        o = r['sqp-daqp']
        for key in r['methods'][1:]:
            nb, rel, le = r['agree'][key]
            print(f"  {key:>15}/sqp-daqp: median wall "
                  f"{r[key]['median_ms'] / o['median_ms']:6.1f}x, median cpu "
                  f"{r[key]['cpu_median_ms'] / o['cpu_median_ms']:6.1f}x, "
                  f"max wall {r[key]['max_ms'] / o['max_ms']:5.1f}x; objective on {nb} steps both "
                  f"solved: max rel. diff {rel:.1e}, ours <= it on {le}")


if __name__ == '__main__':
    main()
