"""Benchmark of the greedy one-step planner (sec. 2.6) against scipy SLSQP on the same problems.

For each robot a sequence of greedy step problems (x_prev, support, centre-of-mass target) is
recorded by driving the centre of mass along a path with the planner. The same problems are then
solved, in the same run and interleaved step by step, by

- ``sqp-osqp``: :class:`truss_planner.greedy.GreedyPlanner` (SQP, warm-started OSQP subproblems,
  compiled analytic derivatives, predictor start);
- ``slsqp``: scipy SLSQP on the same variables, objective, constraints, margins and *the same
  compiled callbacks*, from the same start (the strongest SLSQP baseline);
- ``slsqp-numpy``: scipy SLSQP with the numpy reference callbacks (what a plain scipy
  implementation of the problem costs).

Printed per robot: median and max wall time per step, median CPU (thread) time per step (robust to
other load on the machine), how many steps each method solved, agreement of the objective values,
and the ratios of the medians. Dissertation: 1893 solves, mean 63 ms, max 153 ms (MATLAB fmincon).
Target: <= 5 ms per K5 step and >= 20x faster than SLSQP with the same feasibility.

Run: ``source scripts/env.sh && python bench/bench_greedy.py [--steps 120] [--robots k5 octahedron_lar]``.
"""
from __future__ import annotations

import argparse
import sys
import time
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
        problems.append((run.configurations[j - 1], run.supports[j - 1], planner.com(run.pre_roll[j])[:2]))

    run = planner.follow(waypoints, max_steps=n_steps, progress=grab)
    return problems, run


def bench_robot(name: str, n_steps: int) -> dict:
    from truss_kinematics.model import load_robot
    from truss_planner.greedy import GreedyPlanner, slsqp_step

    robot = load_robot(ROOT / 'config' / 'robots' / f'{name}.yaml')
    com_step = 0.01 if robot.is_isoperimetric else 0.02
    problems, run = record_problems(robot, '2.28', n_steps, com_step)
    ours = GreedyPlanner(robot, '2.28', com_step=com_step, fallback=False)
    ref = GreedyPlanner(robot, '2.28', com_step=com_step)            # compiled callbacks for SLSQP
    ref_np = GreedyPlanner(robot, '2.28', com_step=com_step, compiled=False)
    # warm up (compiled kernels load from the numba cache; OSQP workspaces are set up)
    x0, s0, t0 = problems[0]
    ours.step(x0, s0, t0)
    slsqp_step(ref, x0, s0, t0)
    slsqp_step(ref_np, x0, s0, t0)
    ours = GreedyPlanner(robot, '2.28', com_step=com_step, fallback=False)
    rec = {k: {'wall': [], 'cpu': [], 'ok': 0, 'obj': []} for k in ('sqp-osqp', 'slsqp', 'slsqp-numpy')}
    for x_prev, support, target in problems:
        for key in rec:
            w0, c0 = time.perf_counter(), time.thread_time()
            if key == 'sqp-osqp':
                st = ours.step(x_prev, support, target)
            elif key == 'slsqp':
                st = slsqp_step(ref, x_prev, support, target)
            else:
                st = slsqp_step(ref_np, x_prev, support, target)
            rec[key]['wall'].append(time.perf_counter() - w0)
            rec[key]['cpu'].append(time.thread_time() - c0)
            rec[key]['ok'] += int(st.success)
            rec[key]['obj'].append(st.objective if st.success else np.nan)
    out = {'robot': name, 'steps': len(problems), 'path_steps': len(run.steps)}
    for key, r in rec.items():
        out[key] = {'median_ms': 1e3 * float(np.median(r['wall'])), 'max_ms': 1e3 * float(np.max(r['wall'])),
                    'cpu_median_ms': 1e3 * float(np.median(r['cpu'])), 'solved': r['ok'],
                    'obj': np.array(r['obj'])}
    a, b = out['sqp-osqp']['obj'], out['slsqp']['obj']
    both = np.isfinite(a) & np.isfinite(b)
    out['obj_rel_diff_max'] = float(np.max(np.abs(a[both] - b[both]) / np.maximum(np.abs(b[both]), 1e-12),
                                           initial=0.0))
    out['ours_lower_or_equal'] = int(np.sum(a[both] <= b[both] * (1 + 1e-6) + 1e-12))
    out['both'] = int(both.sum())
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--steps', type=int, default=120, help='greedy steps recorded per robot')
    ap.add_argument('--robots', nargs='+', default=['k5', 'octahedron_lar', 'octahedron'])
    args = ap.parse_args(argv)
    print(f'greedy step benchmark: {args.steps} recorded steps per robot (objective 2.28)')
    for name in args.robots:
        r = bench_robot(name, args.steps)
        print(f"\n{name}: {r['steps']} step problems")
        print(f"  {'method':<12} {'median ms':>10} {'max ms':>8} {'cpu med ms':>11} {'solved':>8}")
        for key in ('sqp-osqp', 'slsqp', 'slsqp-numpy'):
            m = r[key]
            print(f"  {key:<12} {m['median_ms']:>10.2f} {m['max_ms']:>8.2f} {m['cpu_median_ms']:>11.2f} "
                  f"{m['solved']:>4}/{r['steps']}")
        o = r['sqp-osqp']
        for key in ('slsqp', 'slsqp-numpy'):
            print(f"  ratio {key}/sqp-osqp: median wall {r[key]['median_ms'] / o['median_ms']:.1f}x, "
                  f"median cpu {r[key]['cpu_median_ms'] / o['cpu_median_ms']:.1f}x")
        print(f"  objective vs slsqp on {r['both']} steps both solved: max rel. diff {r['obj_rel_diff_max']:.2e}, "
              f"ours <= slsqp on {r['ours_lower_or_equal']}")


if __name__ == '__main__':
    main()
