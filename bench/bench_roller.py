"""Benchmark: control-cycle rate and end-of-cycle disagreement of the octahedron roller collective.

Runs ``truss_sim`` + 12 ``roller_node`` processes (the installed executables, via
``truss_bringup.bringup.Collective``) with warm-started ADMM estimation and control every cycle, one
module teleoperated (so the control problem is not trivial), the cycle rate set high so the
modules run cycles back to back: the measured rate is what the collective sustains on this
machine. The disagreement is each module's ``max_j ||x_dot_i - x_dot_j||_inf`` over its neighbours
at the end of the control phase (ModuleStatus.disagreement); per cycle the maximum over modules.

Baseline in the same run: the same 12 ModuleAgents with the same round structure
(roller_node.cycle.CycleMachine) exchanging their vectors in-process (no ROS, no processes),
one Python process; the ratio ROS / in-process shows what the middleware costs.

Usage::

    python bench/bench_roller.py [--duration 30] [--est 1] [--ctrl 6] [--executor events|single]
                                 [--cpu-policy normal|batch]

Prints the numbers and writes ``runs/bench_roller/bench_roller.png`` and ``.json``.
Targets: >= 10 Hz with disagreement <= 1e-3 m/s.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tests' / 'roller'))


def in_process(est: int, ctrl: int, cycles: int, seed: int = 0, noise: float = 0.01) -> dict:
    """Baseline: the 12 module agents and their cycle machines in one process (same noise as the
    simulator's default, 0.01 m per relative-position coordinate)."""
    from admm_node.consensus import AdmmParams
    from roller_node.agent import AgentSettings, ModuleAgent
    from roller_node.control_problem import VertexCommand
    from roller_node.cycle import CycleMachine
    from truss_kinematics.model import load_robot
    from roller_testkit import run_network_cycle
    robot = load_robot('octahedron')
    p = AdmmParams(alpha_p=0.3, alpha_r=3.0)
    s = AgentSettings(est_iterations=est, ctrl_iterations=ctrl, est=p, ctrl=p)
    agents = [ModuleAgent(robot, i, s) for i in range(robot.n_modules)]
    ms = [CycleMachine(a) for a in agents]
    rng = np.random.default_rng(seed)
    cmds = {3: [VertexCommand('teleop', 3, np.array([0.05, 0.0, 0.0]))]}
    x = robot.x0.copy()
    dis = []
    t0 = time.perf_counter()
    for c in range(cycles):
        fins = run_network_cycle(ms, robot, x, c, cmds, rng, noise=noise)
        dis.append(max(f.result.disagreement for f in fins.values()))
        x_dot = np.mean([f.result.x_dot for f in fins.values()], axis=0)
        for i, f in fins.items():
            agents[i].predict(f.result.x_dot, 0.1)
        x = x + 0.1 * x_dot
    dt = time.perf_counter() - t0
    return {'rate_hz': cycles / dt, 'disagreement': dis}


def over_ros(est: int, ctrl: int, duration: float, rtf: float, cycle_rate: float,
             run_dir: Path, sim_params: dict | None = None, executor: str = 'single',
             cpu_policy: str = 'normal') -> dict:
    from geometry_msgs.msg import Twist
    from truss_util import qos, topics
    from roller_testkit import LiveCollective
    os.environ.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    mp = {'est_iterations': est, 'ctrl_iterations': ctrl, 'cycle_rate': cycle_rate,
          'executor': executor, 'cpu_policy': cpu_policy}
    sp = {'command_timeout': 0.5}
    sp.update(sim_params or {})
    with LiveCollective('octahedron', run_dir, dict(os.environ), rtf=rtf, module_params=mp,
                        sim_params=sp) as live:
        live.wait_running(120.0)
        pub = live.node.create_publisher(Twist, topics.module_topic(3, 'cmd_vel'), qos.QOS_COMMAND)
        msg = Twist()
        msg.linear.x = 0.02
        t_end = time.monotonic() + 3.0            # let the transient of the new command pass
        while time.monotonic() < t_end:
            pub.publish(msg)
            live.spin(0.05)
        n0 = len(live.record.status)
        s0 = live.t_sim
        w0 = time.monotonic()
        while time.monotonic() - w0 < duration:
            pub.publish(msg)
            live.spin(0.05)
        w1 = time.monotonic()
        s1 = live.t_sim
        pub.publish(Twist())
        st = live.record.status[n0:]
    by_cycle: dict[int, list] = {}
    for s in st:
        by_cycle.setdefault(s[2], []).append(s)
    full = {c: v for c, v in by_cycle.items() if len(v) == 12}
    running = [c for c, v in full.items() if all(s[3] == 0 for s in v)]
    dis = [max(s[5] for s in full[c]) for c in sorted(running)]
    per_module = len(st) / 12.0 / (w1 - w0)
    holds = [s[4] for s in st if s[3] == 1]
    return {'rate_hz': per_module, 'rate_sim_hz': per_module * (w1 - w0) / max(s1 - s0, 1e-9),
            'cycles': len(full), 'running_cycles': len(running), 'disagreement': dis,
            'holds': len(holds), 'hold_examples': sorted(set(h[:60] for h in holds))[:5],
            'cycle_time_median_s': float(np.median([s[8] for s in st])) if st else float('nan'),
            'wall_s': w1 - w0, 'sim_s': s1 - s0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--duration', type=float, default=30.0, help='measured wall seconds over ROS')
    ap.add_argument('--est', type=int, default=1, help='estimation rounds per cycle')
    ap.add_argument('--ctrl', type=int, default=6, help='control rounds per cycle')
    ap.add_argument('--rtf', type=float, default=1.0, help='simulator real-time factor')
    ap.add_argument('--cycle-rate', type=float, default=100.0,
                    help='requested cycle rate [Hz] (high: back to back, measures capacity)')
    ap.add_argument('--baseline-cycles', type=int, default=60)
    ap.add_argument('--executor', default='events', choices=('single', 'events'),
                    help='executor of the roller_node processes')
    ap.add_argument('--cpu-policy', default='normal', choices=('normal', 'batch'),
                    help='cpu_policy of the roller_node processes (truss_util.cpu_policy)')
    ap.add_argument('--sim-param', action='append', default=[], metavar='NAME=VALUE',
                    help='extra truss_sim parameter (e.g. step_rate=20)')
    a = ap.parse_args(argv)
    out = ROOT / 'runs' / 'bench_roller'
    out.mkdir(parents=True, exist_ok=True)
    print(f'bench_roller: octahedron, {a.est} estimation + {a.ctrl} control rounds per cycle, '
          f'{a.executor} executor, cpu_policy {a.cpu_policy}', flush=True)
    base = in_process(a.est, a.ctrl, a.baseline_cycles)
    print(f'  in-process baseline (12 agents, one process): {base["rate_hz"]:.1f} cycles/s',
          flush=True)
    from truss_bringup.bringup import _parse_params
    ros = over_ros(a.est, a.ctrl, a.duration, a.rtf, a.cycle_rate, out / 'logs',
                   _parse_params(a.sim_param, '--sim-param'), a.executor, a.cpu_policy)
    dis = np.array(ros['disagreement'])
    bd = np.array(base['disagreement'][a.baseline_cycles // 3:])
    ok = dis[dis >= 0]
    print(f'  over ROS (13 processes): {ros["rate_hz"]:.2f} cycles/s per module (wall), '
          f'{ros["rate_sim_hz"]:.2f} per sim second; median cycle time '
          f'{ros["cycle_time_median_s"] * 1e3:.0f} ms')
    print(f'  ratio ROS / in-process: {ros["rate_hz"] / base["rate_hz"]:.3f}')
    if ok.size:
        print(f'  end-of-cycle disagreement (max over modules) over {ok.size} running cycles: '
              f'median {np.median(ok):.2e}, 95th pct {np.percentile(ok, 95):.2e}, max '
              f'{ok.max():.2e} m/s; {np.mean(ok <= 1e-3) * 100:.0f} % of cycles <= 1e-3')
    print(f'  baseline disagreement after the transient: median {np.median(bd):.2e}, max '
          f'{bd.max():.2e}')
    print(f'  cycles held: {ros["holds"]} module-cycles {ros["hold_examples"]}')
    print(f'  targets: rate >= 10 Hz: {"MET" if ros["rate_hz"] >= 10 else "NOT MET"}; '
          'disagreement <= 1e-3: '
          f'{"MET" if ok.size and np.percentile(ok, 95) <= 1e-3 else "NOT MET"} (95th pct)')
    try:
        load = os.getloadavg()
        print(f'  load average during the run: {load[0]:.1f} (2 cores shared)')
    except OSError:
        load = (float('nan'),) * 3
    res = {'baseline': {'rate_hz': base['rate_hz'], 'disagreement_median': float(np.median(bd))},
           'ros': {k: v for k, v in ros.items() if k != 'disagreement'},
           'disagreement': ok.tolist(), 'ratio': ros['rate_hz'] / base['rate_hz'],
           'est': a.est, 'ctrl': a.ctrl, 'cpu_policy': a.cpu_policy, 'load': load[0]}
    (out / 'bench_roller.json').write_text(json.dumps(res, indent=1))
    try:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(1, 2, figsize=(10, 4))
        ax[0].semilogy(ok, '.', label='over ROS (max over modules)')
        ax[0].semilogy(np.array(base['disagreement']), '-', alpha=0.6, label='in-process baseline')
        ax[0].axhline(1e-3, color='r', ls='--', label='target 1e-3')
        ax[0].set_xlabel('cycle')
        ax[0].set_ylabel('end-of-cycle disagreement [m/s]')
        ax[0].legend()
        ax[1].bar(['in-process', 'ROS'], [base['rate_hz'], ros['rate_hz']])
        ax[1].axhline(10, color='r', ls='--', label='target 10 Hz')
        ax[1].set_ylabel('control cycles per second')
        ax[1].set_yscale('log')
        ax[1].legend()
        fig.suptitle(f'octahedron collective, {a.est}+{a.ctrl} ADMM rounds/cycle, load '
                     f'{load[0]:.1f}')
        fig.tight_layout()
        fig.savefig(out / 'bench_roller.png', dpi=100)
        print(f'  plot: {out / "bench_roller.png"}')
    except ImportError:
        pass
    return 0


if __name__ == '__main__':
    sys.exit(main())
