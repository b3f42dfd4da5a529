"""Benchmark of the MuJoCo dynamic backend against the quasistatic core, in the same run.

Usage: ``python bench/bench_dynamics.py [--seconds S] [--robots octahedron octahedron_lar]``

For each robot both backends get the same command sequence for ``S`` seconds of sim time
(default 20) at the node's 50 Hz step: smooth sinusoidal velocities on the motors that change no
edge between two feet (the shape breathes about its start, no tip), exactly what the ``truss_sim``
node does per step (``step`` + ``state`` + ``measurements``). Printed per backend: wall time,
steps per second and the real-time factor (sim seconds per wall second; the target for the
dynamic backend is at least 10), and the ratio of the two backends' wall times. Numbers on a
shared machine are noisy; the ratio measured in the same run is the meaningful output.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
os.environ.setdefault('OMP_NUM_THREADS', '1')

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
for pkg in ('truss_util', 'truss_kinematics', 'truss_sim'):
    sys.path.insert(0, str(ROOT / 'src' / pkg))

from truss_kinematics.model import load_robot  # noqa: E402

from truss_sim.core import SimConfig, Simulator  # noqa: E402
from truss_sim.dynamics import DynamicsConfig, DynamicSimulator  # noqa: E402

DT = 0.02


def commands(robot, steps: int, seed: int = 0) -> list[dict[int, float]]:
    """Smooth sinusoidal velocity commands (0.05 m/s amplitude) on the motors off the support."""
    if robot.is_isoperimetric:
        sup = {k for k, (a, b) in enumerate(robot.edges)
               if a in robot.support and b in robot.support}
        ids = [m for m in robot.active_modules if not set(robot.module_edge_ids(m)) & sup]
    else:
        ids = [k for k, (a, b) in enumerate(robot.edges)
               if not (a in robot.support and b in robot.support)]
    rng = np.random.default_rng(seed)
    freq = rng.uniform(0.2, 0.6, len(ids))
    phase = rng.uniform(0.0, 2 * np.pi, len(ids))
    return [{m: float(0.05 * np.cos(2 * np.pi * f * k * DT + p))
             for m, f, p in zip(ids, freq, phase)} for k in range(steps)]


def run(sim, cmds) -> tuple[float, int]:
    """Wall time of the node's per-step work over ``cmds``; number of accepted steps."""
    accepted = 0
    t0 = time.perf_counter()
    for cmd in cmds:
        accepted += bool(sim.step(cmd, DT).accepted)
        _ = sim.state
        sim.measurements()
    return time.perf_counter() - t0, accepted


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seconds', type=float, default=20.0, help='sim seconds per backend')
    ap.add_argument('--robots', nargs='+', default=['octahedron', 'octahedron_lar'])
    a = ap.parse_args(argv)
    steps = int(round(a.seconds / DT))
    print(f'{a.seconds:g} s of sim time at {1 / DT:g} Hz ({steps} steps) per backend; '
          'step + state + measurements per step')
    print(f'{"robot":16s} {"backend":12s} {"wall [s]":>9s} {"steps/s":>9s} {"x real time":>12s}')
    for name in a.robots:
        robot = load_robot(name)
        cmds = commands(robot, steps)
        qs = Simulator(robot, SimConfig(support_mode='pinned', relative_position_noise=0.01))
        t_build = time.perf_counter()
        dyn = DynamicSimulator(robot, SimConfig(relative_position_noise=0.01), DynamicsConfig())
        t_build = time.perf_counter() - t_build
        w_q, ok_q = run(qs, cmds)
        w_d, ok_d = run(dyn, cmds)
        for label, w, ok in (('quasistatic', w_q, ok_q), ('mujoco', w_d, ok_d)):
            print(f'{name:16s} {label:12s} {w:9.3f} {steps / w:9.0f} {a.seconds / w:12.1f}'
                  + ('' if ok == steps else f'   ({steps - ok} steps refused)'))
        n_phys = int(round(DT / dyn.dynamics.physics_timestep))
        print(f'{name:16s} ratio mujoco / quasistatic wall time: {w_d / w_q:.2f} '
              f'({n_phys} physics steps of {dyn.dynamics.physics_timestep * 1e3:g} ms per step; '
              f'model build + settle {t_build:.2f} s); dynamic backend '
              f'{a.seconds / w_d:.1f} x real time (target >= 10)')
        d = np.linalg.norm(dyn.x - qs.x, axis=1).max()
        print(f'{name:16s} check: largest vertex distance between the backends at the end '
              f'{d * 1e3:.2f} mm')
    return 0


if __name__ == '__main__':
    sys.exit(main())
