"""Benchmark: how many control cycles the modules' agreed estimate needs to catch up after a tip,
against the module graph's size (no ROS: the module agents and their cycle machines in-process).

After a tip the body has rolled rigidly by 10-15 deg while the warm-started estimate has not, and
the modules stop in agreement (the residual stop, ``roller_node.agent``) until every module's
measurements fit the agreed estimate again. Each cycle runs ``est_iterations`` ADMM rounds plus
the catch-up rounds the node adds after an agreed stop (``est_catchup_iterations``), then the
agreement rounds; an ADMM round only reaches the neighbours, so on a graph of larger diameter the
estimate needs more rounds, and so more cycles, to follow a change of the whole shape.

With ``--estimate flooded`` (roller_node's default ``estimate_method``) every module floods its
measurements and solves eq. 4.21 centrally (:mod:`admm_node.flooded_estimate`): the estimate is
the centralised one of each cycle, so it follows the roll in the first cycle after it on every
graph; ``--estimate admm`` (the default here, the method whose cost grows with the graph) runs
the ADMM rounds above.

Per robot: the agents first settle on the file's shape (``--settle`` cycles), then the true shape
rolls by ``--angle`` deg about the support edge (the two pivot feet stay, the third lifts), and
the cycles are counted until every module's measurement residual at the agreed estimate is below
``--resume`` (the residual stop's resume threshold, 0.5 x 0.06 m): the cycles the collective
stands still after a tip. Median over ``--seeds`` noise seeds (0.01 m per coordinate, the
simulator's default). The first robot is the baseline: every row prints its catch-up cycles as a
ratio to it.

Run: ``source scripts/env.sh && python bench/bench_tracking.py [--robots octahedron tetrakis]
[--estimate admm|flooded] [--est 4] [--catchup 12] [--angle 12] [--seeds 3]``.
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tests' / 'roller'))


def rolled(x: np.ndarray, b: int, c: int, angle_deg: float) -> np.ndarray:
    """``x`` rotated rigidly by ``angle_deg`` about the line through vertices ``b`` and ``c``."""
    u = x[c] - x[b]
    u = u / np.linalg.norm(u)
    th = np.radians(angle_deg)
    K = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    R = np.eye(3) + np.sin(th) * K + (1.0 - np.cos(th)) * (K @ K)
    return (x - x[b]) @ R.T + x[b]


def catch_up(name: str, est: int, catchup: int, angle: float, settle: int, max_cycles: int,
             resume: float, seed: int, estimate: str = 'admm') -> dict:
    """Cycles until every module's residual is below ``resume`` after the roll."""
    from admm_node.consensus import AdmmParams
    from admm_node.graphs import module_graph
    from roller_node.agent import AgentSettings, ModuleAgent
    from roller_node.cycle import CycleMachine
    from roller_testkit import run_network_cycle
    from truss_kinematics.model import load_robot
    robot = load_robot(name)
    s = AgentSettings(est_iterations=est, est=AdmmParams(alpha_p=1.0, alpha_r=10.0),
                      ctrl=AdmmParams(alpha_p=0.3, alpha_r=3.0),     # roller_node's defaults
                      estimate_method=estimate)
    vr = module_graph(robot).diameter()
    ms = [CycleMachine(ModuleAgent(robot, i, s), verdict_rounds=vr)
          for i in range(robot.n_modules)]
    rng = np.random.default_rng(seed)
    x0 = np.array(robot.x0, dtype=float)
    for c in range(settle):
        run_network_cycle(ms, robot, x0, c, rng=rng, noise=0.01)
    a, b, cc = robot.support
    x = rolled(x0, b, cc, angle)
    if x[a, 2] < 0.0:
        x = rolled(x0, b, cc, -angle)
    out = {'cycles': None, 'rounds_per_cycle': None, 'shape_error': None, 'D': vr}
    for k in range(max_cycles):
        fins = run_network_cycle(ms, robot, x, settle + k, rng=rng, noise=0.01,
                                 support=(b, cc), extra_est=catchup)
        res = [f.result for f in fins.values() if f.result is not None]
        if len(res) < robot.n_modules:
            raise RuntimeError(f'{name}: cycle {settle + k} aborted')
        out['rounds_per_cycle'] = fins[0].est_iterations + fins[0].ctrl_iterations
        if max(r.residual for r in res) < resume:
            out['cycles'] = k + 1
            out['shape_error'] = float(np.abs(res[0].x_hat - x).max())
            break
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--robots', nargs='+', default=['octahedron', 'tetrakis'])
    ap.add_argument('--estimate', default='admm', choices=('admm', 'flooded'),
                    help='estimate_method of the modules')
    ap.add_argument('--est', type=int, default=4, help='est_iterations (roller_node default 4)')
    ap.add_argument('--catchup', type=int, default=12,
                    help='est_catchup_iterations (roller_node default 12)')
    ap.add_argument('--angle', type=float, default=12.0, help='roll of the tip [deg]')
    ap.add_argument('--settle', type=int, default=10)
    ap.add_argument('--max-cycles', type=int, default=60)
    ap.add_argument('--resume', type=float, default=0.03,
                    help='residual below which every module moves again [m]')
    ap.add_argument('--seeds', type=int, default=3)
    a = ap.parse_args(argv)
    how = (f'est {a.est} + catch-up {a.catchup} ADMM rounds per cycle' if a.estimate == 'admm'
           else 'flooded estimate (diameter rounds per cycle)')
    print(f'catch-up after a {a.angle:g} deg roll: {how}, residual below {a.resume:g} m on every '
          f'module; {a.seeds} seeds')
    base = None
    for name in a.robots:
        runs = []
        for seed in range(a.seeds):
            r = catch_up(name, a.est, a.catchup, a.angle, a.settle, a.max_cycles, a.resume, seed,
                         a.estimate)
            runs.append(r)
            print(f'  {name} seed {seed}: {r["cycles"]} cycles', flush=True)
        done = [r['cycles'] for r in runs if r['cycles'] is not None]
        med = statistics.median(done) if len(done) == len(runs) else None
        if base is None and med is not None:
            base = med
        ratio = f'x{med / base:.2f}' if (med is not None and base) else '-'
        err = [r['shape_error'] for r in runs if r['shape_error'] is not None]
        print(f'{name:>11} D={runs[0]["D"]} rounds/cycle {runs[0]["rounds_per_cycle"]}: '
              f'catch-up median {med if med is not None else f"> {a.max_cycles}"} cycles '
              f'({ratio} baseline {a.robots[0]}), shape error then '
              f'{max(err) if err else float("nan"):.3f} m')
    return 0


if __name__ == '__main__':
    sys.exit(main())
