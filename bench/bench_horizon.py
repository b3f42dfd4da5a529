"""Benchmark of whole greedy planning horizons (the planner node's unit of work) towards a goal.

From the robot's start, plans a horizon with :func:`truss_planner.greedy.schedule.greedy_horizon`
(the planner node's tightened limits and fallback margins, objective 2.29), continues from its
last knot (the rolled configuration: no tracking error), and repeats for ``--horizons`` horizons
or until the goal. The same chain is planned, in the same run, with the SQP's subproblems solved
by DAQP (the default) and by OSQP (``SQPSettings.qp_solver``), horizon by horizon interleaved so
both see the same machine load, each from the *DAQP chain's* start of that horizon (the chains
would otherwise diverge after the first difference).

Printed per horizon: greedy steps, rolls, CPU seconds (thread time) for each solver, SLSQP
fallbacks, and why the horizon ended; then the totals and their ratio.

Run: ``source scripts/env.sh && python bench/bench_horizon.py [--robot tetrakis]
[--goal 2.5 0.0] [--horizons 4]``.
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


def planners(robot, qp_solver: str, com_step: float):
    """The planner node's greedy planner and its fallbacks (session.PlannerSession), with
    ``qp_solver`` for the SQP subproblems."""
    from truss_planner.greedy import GreedyPlanner
    from truss_planner.greedy.schedule import default_margins, scaled_margins, tightened_robot
    from truss_planner.session import RELAXED_MARGIN_FACTORS

    m = default_margins(robot)

    def make(r):
        base = GreedyPlanner(r, '2.29', com_step=com_step)
        return GreedyPlanner(r, '2.29', com_step=com_step,
                             settings=replace(base.settings, qp_solver=qp_solver))

    return (make(tightened_robot(robot, m)),
            [make(tightened_robot(robot, scaled_margins(m, f))) for f in RELAXED_MARGIN_FACTORS])


def main(argv=None) -> None:
    from truss_kinematics.model import library_path, load_robot
    from truss_planner.greedy.schedule import greedy_horizon

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--robot', default='tetrakis')
    ap.add_argument('--goal', nargs=2, type=float, default=(2.5, 0.0))
    ap.add_argument('--horizons', type=int, default=4)
    ap.add_argument('--horizon', type=int, default=60, help='greedy steps per horizon')
    ap.add_argument('--com-step', type=float, default=0.01)
    a = ap.parse_args(argv)
    robot = load_robot(library_path(a.robot))
    goal = np.array(a.goal)
    solvers = ('daqp', 'osqp')
    pl = {s: planners(robot, s, a.com_step) for s in solvers}
    x, support = robot.x0.copy(), tuple(robot.support)
    # warm-up: compiled kernels from the numba cache, solver set-up
    for s in solvers:
        pl[s][0].step(x, support, pl[s][0].com(x)[:2])
    print(f'greedy horizons of {a.robot} towards ({goal[0]:g}, {goal[1]:g}): up to {a.horizon} '
          f'steps each, objective 2.29, planner-node margins; CPU s per horizon (thread time)')
    print(f"  {'#':>2} {'steps':>5} {'rolls':>5} {'daqp s':>8} {'osqp s':>8} {'ratio':>6} "
          f"{'fallbacks d/o':>13}  end")
    tot = {s: 0.0 for s in solvers}
    for h in range(a.horizons):
        out = {}
        for s in solvers:
            main_pl, fb = pl[s]
            f0 = main_pl.fallbacks + sum(p.fallbacks for p in fb)
            c0 = time.thread_time()
            hz = greedy_horizon(main_pl, x, support, goal, a.horizon, limits=robot, fallbacks=fb)
            dt = time.thread_time() - c0
            out[s] = (hz, dt, main_pl.fallbacks + sum(p.fallbacks for p in fb) - f0)
            tot[s] += dt
        hz, dd, fd = out['daqp']
        _, do, fo = out['osqp']
        print(f'  {h:>2} {hz.n_steps:>5} {len(hz.tip_knots):>5} {dd:>8.2f} {do:>8.2f} '
              f'{do / max(dd, 1e-9):>6.1f} {fd:>6}/{fo:<6}  {hz.run.reason[:70]}', flush=True)
        if hz.n_steps == 0 or hz.reaches_goal:
            break
        x = hz.configurations[-1]
        support = tuple(int(v) for v in hz.support[-1] if v >= 0)
    print(f"  total: daqp {tot['daqp']:.2f} s, osqp {tot['osqp']:.2f} s "
          f"(osqp/daqp {tot['osqp'] / max(tot['daqp'], 1e-9):.1f}x)")


if __name__ == '__main__':
    main()
