"""Benchmarks of admm_node, each with a baseline measured in the same run.

1. 200 iterations of relative-position estimation (eq. 4.21) on the octahedron, in-process:
   vectorised harness (fused affine map) vs the per-agent loop of Agent objects (baseline).
   Dissertation: 0.071 s (MATLAB); target <= 5 ms.
2. 200 iterations of distance-based estimation (eq. 4.22): vectorised LM harness vs per-agent
   LM agents (baseline). Dissertation: 9.43 s; target <= 100 ms.
3. Synchronous ADMM iterations per second over ROS between 12 processes on the octahedron's module
   graph (admm_node.exchange + PhaseRunner): EventsExecutor vs SingleThreadedExecutor (baseline,
   the plain rclpy exchange). Target >= 400 it/s.

Run: ``source scripts/env.sh && python bench/bench_admm.py [--skip-ros] [--iterations 500]``
(``BENCH_LEASE=0`` runs the ROS part without the liveliness lease; default 0.5 s as the node).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for p in ('src/truss_kinematics', 'src/truss_sim', 'src/admm_node'):
    sys.path.insert(0, str(ROOT / p))


def _best(fn, repeat=7):
    """Best wall time and best process CPU time of ``repeat`` runs (CPU time is the fairer
    number on a shared, overloaded machine; both are printed)."""
    ts, cs = [], []
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        fn()
        ts.append(time.perf_counter() - t)
        cs.append(time.process_time() - c)
    return min(ts), min(cs)


def bench_estimation() -> None:
    from truss_kinematics.model import load_robot

    from admm_node import estimation as est
    from admm_node.graphs import vertex_graph
    from admm_node.harness import Harness, make_agents, run_agents
    r = load_robot(ROOT / 'config/robots/octahedron_lar.yaml')
    g = vertex_graph(r)
    rng = np.random.default_rng(0)
    meas = est.measure_relative_positions(g, r.x0, 0.05, rng)
    anchors = est.foot_anchors(r.support, r.x0, 3)
    probs = est.relative_position_problems(g, meas, anchors)
    P = est.ESTIMATION_PARAMS

    h = Harness(probs, g, P)           # factorisations cached once per problem

    def fast():
        h.reset()
        h.run(200, residuals=False)

    def base():
        run_agents(make_agents(probs, g, P), g, 200)
    (tf, cf), (tb, cb) = _best(fast), _best(base, 3)
    print(f'[4.21] 200 iterations relative positions, octahedron: harness {tf * 1e3:.2f} ms wall '
          f'/ {cf * 1e3:.2f} ms CPU, per-agent baseline {tb * 1e3:.2f} ms wall / {cb * 1e3:.2f} ms '
          f'CPU, ratio {cb / cf:.1f}x CPU (target <= 5 ms; dissertation 71 ms)')
    dprobs = est.distance_problems(g, meas, anchors)
    x0 = r.x0.reshape(-1) + 0.05 * rng.standard_normal(18)
    D = est.DISTANCE_PARAMS

    hd = Harness(dprobs, g, D, lm_iterations=1)

    def dfast():
        hd.reset(x0)
        hd.run(200, residuals=False)

    def dbase():
        run_agents(make_agents(dprobs, g, D, x0=x0, lm_iterations=1), g, 200)
    (tf, cf), (tb, cb) = _best(dfast, 5), _best(dbase, 2)
    print(f'[4.22] 200 iterations distances, octahedron: harness {tf * 1e3:.1f} ms wall / '
          f'{cf * 1e3:.1f} ms CPU, per-agent baseline {tb * 1e3:.1f} ms wall / {cb * 1e3:.1f} ms '
          f'CPU, ratio {cb / cf:.1f}x CPU (target <= 100 ms; dissertation 9430 ms)')


def child(agent: int, iterations: int, executor_kind: str, out: str) -> None:
    """One process of the ROS benchmark: module agent ``agent`` of the octahedron."""
    import rclpy
    from rclpy.node import Node
    from truss_kinematics.model import load_robot

    from admm_node import estimation as est
    from admm_node.consensus import Agent
    from admm_node.exchange import PHASE_ESTIMATION, AdmmExchange, PhaseRunner
    from admm_node.graphs import module_graph
    r = load_robot(ROOT / 'config/robots/octahedron.yaml')
    g = module_graph(r)
    meas = est.measure_relative_positions(g, r.x0, 0.02, np.random.default_rng(1))
    probs = est.relative_position_problems(g, meas, est.foot_anchors(r.support, r.x0, 3))
    rclpy.init()
    node = Node(f'bench_{g.names[agent]}')
    ex = AdmmExchange(node, g.names[agent], agent, {j: g.names[j] for j in g.neighbours[agent]},
                      g.nv, timeout=30.0, liveliness_lease=float(os.environ.get('BENCH_LEASE', 0.5)))
    ag = Agent(probs[agent], g.degree(agent), est.ESTIMATION_PARAMS)
    done = {}
    runner = PhaseRunner(ex, PHASE_ESTIMATION, iterations,
                         lambda x: done.setdefault('t', time.perf_counter()),
                         lambda why, s: done.setdefault('fail', why))
    if executor_kind == 'events':
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor()
    else:
        from rclpy.executors import SingleThreadedExecutor
        executor = SingleThreadedExecutor()
    executor.add_node(node)
    deadline = time.monotonic() + 60
    # start barrier: matched in both directions (volatile QoS: nothing sent before is kept)
    while time.monotonic() < deadline and not (
            all(s.get_publisher_count() > 0 for s in ex.subscriptions)
            and ex.publisher.get_subscription_count() >= g.degree(agent)):
        executor.spin_once(timeout_sec=0.05)
    t_settle = time.monotonic() + 1.0
    while time.monotonic() < t_settle:
        executor.spin_once(timeout_sec=0.05)
    # a warm-up cycle (discovery fully settled), then the timed cycle
    for cycle in (0, 1):
        done.clear()
        t0 = time.perf_counter()
        c0 = time.process_time()
        runner.start(cycle, ag)
        while 't' not in done and 'fail' not in done and time.monotonic() < deadline + 120:
            executor.spin_once(timeout_sec=0.1)
        cpu = time.process_time() - c0
        # let the neighbours finish their last round
        t_end = time.monotonic() + 0.3
        while time.monotonic() < t_end:
            executor.spin_once(timeout_sec=0.05)
    if 'fail' in done:
        print(f'agent {agent}: {done["fail"]}', file=sys.stderr)
    with open(out, 'w') as fh:
        fh.write(f"{done.get('t', np.nan) - t0} {cpu}\n")
    node.destroy_node()
    rclpy.shutdown()


def bench_ros(iterations: int) -> None:
    import tempfile
    rates = {}
    for kind in ('single', 'events'):
        with tempfile.TemporaryDirectory() as tmp:
            env = dict(os.environ)
            env['ROS_DOMAIN_ID'] = str(20 + os.getpid() % 70)
            env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
            procs = [subprocess.Popen([sys.executable, __file__, '--child', str(a),
                                       '--iterations', str(iterations), '--executor', kind,
                                       '--out', f'{tmp}/{a}.txt'], env=env,
                                      stdout=subprocess.DEVNULL,
                                      stderr=open(f'{tmp}/{a}.err', 'w'))
                     for a in range(12)]
            for p in procs:
                p.wait(600)
            ts, cpus = [], []
            for a in range(12):
                try:
                    wall, cpu = map(float, open(f'{tmp}/{a}.txt').read().split())
                    ts.append(wall)
                    cpus.append(cpu)
                except (OSError, ValueError):
                    err = open(f'{tmp}/{a}.err').read().strip().splitlines()
                    print(f'[ROS] child {a} failed: {err[-1] if err else "?"}')
                    ts.append(np.nan)
        rates[kind] = iterations / max(ts)
        print(f'[ROS] {kind:6s} executor: {iterations} synchronous iterations between 12 '
              f'processes in {max(ts):.2f} s -> {rates[kind]:.0f} it/s; CPU of the 12 processes '
              f'{sum(cpus):.2f} s = {sum(cpus) / max(ts):.2f} cores, '
              f'{sum(cpus) / iterations / 12 * 1e6:.0f} us per agent-iteration')
    print(f'[ROS] EventsExecutor / SingleThreadedExecutor baseline: '
          f'{rates["events"] / rates["single"]:.1f}x (target >= 400 it/s; plain rclpy ~130 it/s)')


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--skip-ros', action='store_true')
    ap.add_argument('--iterations', type=int, default=500)
    ap.add_argument('--child', type=int, default=-1)
    ap.add_argument('--executor', default='events')
    ap.add_argument('--out', default='')
    a = ap.parse_args()
    if a.child >= 0:
        child(a.child, a.iterations, a.executor, a.out)
        return
    bench_estimation()
    if not a.skip_ros:
        bench_ros(a.iterations)


if __name__ == '__main__':
    main()
