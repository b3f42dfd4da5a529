"""Benchmark of the quasistatic simulator (truss_sim): steps per second and real-time factor.

Usage: ``python bench/bench_sim.py [--steps N] [--node-seconds S] [--out DIR]``

For the isoperimetric octahedron and a 50-vertex random minimally rigid LAR
(``truss_sim.random_truss.random_lar``, 144 actuators) it measures, in the same run:

- ``Simulator.step`` per second (motors + Newton position solve + contact/tipping), and the real
  time factor this allows at a 50 Hz step rate (steps/s / 50);
- the position solve alone (``truss_sim.solver.solve_positions``: Newton with warm start) against
  the reference solve ``scipy.optimize.root`` (method ``hybr``, same parametrisation, same warm
  starts, same targets recorded from the simulation), printed as a ratio, with the largest position
  difference between the two as a check;
- the ``truss_sim`` node's achieved real-time factor at 50 Hz (``real_time_factor`` set very high,
  everything published, nobody subscribed) for the octahedron, when rclpy is available.

Numbers on a shared machine are noisy; the ratios against scipy measured in the same run are the
meaningful output. A PNG bar chart goes to ``--out`` (default ``runs/bench_sim``).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

# Small dense matrices: one BLAS thread. Multi-threaded OpenBLAS on a loaded 2-core machine made an
# LU of a 144 x 144 matrix take ~0.4 s instead of ~1 ms here.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
os.environ.setdefault('OMP_NUM_THREADS', '1')

import numpy as np  # noqa: E402
from scipy.optimize import root  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
for pkg in ('truss_util', 'truss_kinematics', 'truss_sim'):
    sys.path.insert(0, str(ROOT / 'src' / pkg))

from truss_kinematics.model import load_robot  # noqa: E402
from truss_kinematics.rigidity import edge_lengths  # noqa: E402

from truss_sim.core import SimConfig, Simulator  # noqa: E402
from truss_sim.random_truss import random_lar  # noqa: E402
from truss_sim.solver import displacement_basis, solve_positions  # noqa: E402


def command_sequence(sim: Simulator, steps: int, seed: int):
    """Smooth random commands that keep the shape near its start (homing term)."""
    rng = np.random.default_rng(seed)
    ids = list(sim.motor_ids)
    if sim.config.support_mode == 'pinned' and sim.motor_kind == 'roller':
        from truss_kinematics.isoperimetric import B_matrix
        B = B_matrix(sim.robot)
        sup = set(sim.support)
        support_edges = [k for k, (i, j) in enumerate(sim.robot.edges) if i in sup and j in sup]
        ids = [m for m in ids if not np.any(B[m, support_edges])]
    freq = rng.uniform(0.2, 1.0, len(ids))
    phase = rng.uniform(0, 2 * np.pi, len(ids))
    amp = 0.5 * sim.config.max_speed
    return ids, freq, phase, amp


def run_sim(sim: Simulator, steps: int, seed: int, dt: float = 0.02):
    """Step ``sim``; only ``Simulator.step`` is timed. Rollers get smooth sinusoidal commands (with
    a homing term); linear actuators get ``L_dot = R(x) x_dot`` for a vertex velocity field that
    makes the shape oscillate about its start, ``x(t) = x0 + A sin(w t) V + homing`` with a random
    field ``V`` (feet still): physically meaningful motions that stay away from singular shapes."""
    from truss_kinematics.rigidity import rigidity_matrix
    ids, freq, phase, amp = command_sequence(sim, steps, seed)
    rng = np.random.default_rng(seed)
    V = rng.normal(size=(sim.robot.n, sim.dim))             # oscillation mode of the LAR shape
    V[list(sim.support)] = 0.0
    V /= np.abs(V).max()
    x0 = sim.x.copy()
    q0 = sim.motor_positions.copy()
    index = {m: k for k, m in enumerate(sim.motor_ids)}
    problems = []
    accepted = 0
    elapsed = 0.0
    for k in range(steps):
        q = sim.motor_positions
        t = k * dt
        if sim.motor_kind == 'roller':
            cmd = {m: float(amp * np.sin(2 * np.pi * freq[i] * t + phase[i])
                            - (q[index[m]] - q0[index[m]]))
                   for i, m in enumerate(ids)}
        else:
            x = sim.x
            w = 2 * np.pi * 0.5
            x_dot = 0.02 * w * np.cos(w * t) * V - 1.0 * (x - x0 - 0.02 * np.sin(w * t) * V)
            x_dot[list(sim.support)] = 0.0
            L_dot = rigidity_matrix(x, sim.robot.edges) @ x_dot.reshape(-1)
            cmd = {int(e): float(v) for e, v in enumerate(L_dot)}
        x_before, support = sim.x.copy(), sim.support
        t0 = time.perf_counter()
        res = sim.step(cmd, dt)
        elapsed += time.perf_counter() - t0
        accepted += res.accepted
        if res.accepted and not res.tips:
            problems.append((x_before, edge_lengths(sim.x, sim.robot.edges), support))
    return steps / elapsed, accepted, problems


def time_solvers(robot, problems, mode, limit):
    problems = problems[:limit]
    t0 = time.perf_counter()
    ours = [solve_positions(x, robot.edges, L, sup, mode) for x, L, sup in problems]
    t_newton = (time.perf_counter() - t0) / len(problems)
    t0 = time.perf_counter()
    diffs = []
    for (x, L, sup), mine in zip(problems, ours):
        P = displacement_basis(x, sup, mode)
        n, dim = x.shape
        fixed = set(sup) if mode == 'pinned' else {sup[0]}
        active = np.array([not (i in fixed and j in fixed) for i, j in robot.edges])

        def fun(theta, x=x, L=L, P=P, active=active):
            return edge_lengths((x.reshape(-1) + P @ theta).reshape(n, dim),
                                robot.edges[active]) - L[active]
        sol = root(fun, np.zeros(P.shape[1]), method='hybr', options={'xtol': 1e-13})
        xs = (x.reshape(-1) + P @ sol.x).reshape(n, dim)
        diffs.append(float(np.abs(xs - mine.x).max()))
    t_scipy = (time.perf_counter() - t0) / len(problems)
    return t_newton, t_scipy, max(diffs), sum(r.ok for r in ours)


def node_rtf(seconds: float, executor: str = 'events') -> float | None:
    try:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.experimental import EventsExecutor
        from rclpy.parameter import Parameter
        from truss_sim.sim_node import TrussSimNode
    except ImportError:
        return None
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    node = TrussSimNode(context=ctx, parameter_overrides=[
        Parameter('robot', value='octahedron'), Parameter('step_rate', value=50.0),
        Parameter('real_time_factor', value=1000.0)])
    ex = (EventsExecutor if executor == 'events' else SingleThreadedExecutor)(context=ctx)
    ex.add_node(node)
    try:
        t_sim0, t0 = node.sim.time, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            ex.spin_once(timeout_sec=0.01)
        rtf = (node.sim.time - t_sim0) / (time.perf_counter() - t0)
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return rtf


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--steps', type=int, default=1000, help='simulator steps per robot')
    ap.add_argument('--solves', type=int, default=200, help='solves timed per solver')
    ap.add_argument('--node-seconds', type=float, default=5.0,
                    help='wall seconds of the node run (0: skip)')
    ap.add_argument('--out', default=str(ROOT / 'runs' / 'bench_sim'))
    args = ap.parse_args(argv)

    print('building robots ...', flush=True)
    cases = [('octahedron (isoperimetric, 12 modules)', load_robot('octahedron'), 'pinned', 0.2),
             ('random LAR n=50 (144 actuators)', random_lar(50, seed=1), 'sliding', 0.05)]
    rows = []
    for label, robot, mode, vmax in cases:
        sim = Simulator(robot, SimConfig(support_mode=mode, max_speed=vmax), seed=0)
        print(f'[{label}] stepping {args.steps} steps ...', flush=True)
        rate, accepted, problems = run_sim(sim, args.steps, seed=1)
        print(f'[{label}] timing {min(args.solves, len(problems))} solves: Newton vs '
              'scipy.optimize.root ...',
              flush=True)
        t_newton, t_scipy, diff, ok = time_solvers(robot, problems, mode, args.solves)
        rows.append((label, rate, accepted, t_newton, t_scipy, diff))
        print(f'[{label}] Simulator.step: {rate:8.0f} steps/s ({accepted}/{args.steps} accepted)  '
              f'-> real-time factor at 50 Hz: {rate / 50.0:7.1f}')
        print(f'[{label}] position solve: Newton {t_newton * 1e3:7.3f} ms, scipy.optimize.root '
              f'{t_scipy * 1e3:7.3f} ms  -> speed-up x{t_scipy / t_newton:5.1f} '
              f'(max |x_newton - x_scipy| = {diff:.1e} m, {ok} ok)', flush=True)
    for kind in ('events', 'single'):
        rtf = node_rtf(args.node_seconds, kind) if args.node_seconds > 0 else None
        if rtf is not None:
            print(f'[node] truss_sim node ({kind} executor), octahedron at 50 Hz, everything '
                  f'published: real-time factor {rtf:.1f} (pure core alone: '
                  f'{rows[0][1] / 50.0:.1f}; ratio node/core '
                  f'{rtf / (rows[0][1] / 50.0):.2f})', flush=True)
    try:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
        labels = [r[0].split(' (')[0] for r in rows]
        ax[0].bar(labels, [r[1] / 50.0 for r in rows], color='tab:blue')
        ax[0].set_ylabel('real-time factor at 50 Hz (core)')
        w = 0.35
        pos = np.arange(len(rows))
        ax[1].bar(pos - w / 2, [r[3] * 1e3 for r in rows], w, label='Newton (truss_sim)')
        ax[1].bar(pos + w / 2, [r[4] * 1e3 for r in rows], w, label='scipy.optimize.root')
        ax[1].set_xticks(pos, labels)
        ax[1].set_ylabel('position solve [ms]')
        ax[1].legend()
        fig.tight_layout()
        fig.savefig(out / 'bench_sim.png', dpi=100)
        print(f'plot: {out / "bench_sim.png"}')
    except ImportError:
        pass
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
