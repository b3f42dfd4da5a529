"""Benchmark: how the collective's cost grows with the number of modules, one process per module
against modules packed into a few ``agent_container`` processes, in the same run.

    python bench/bench_scaling.py [--robots octahedron tetrakis disdyakis] [--processes 0 2 2dds]
        [--sim-time 25] [--warmup 5] [--cycle-rate 10] [--estimate flooded|admm] [--est 4]
        [--ctrl 10] [--rtf 1]

For each robot and each packing (``0``: one process per module; ``K``: K containers, co-located
agents handing their ADMM rounds over in-process, :mod:`admm_node.local_bus`; ``Kdds``: K
containers with every round through DDS, as between processes), the
simulator and the agents are brought up (:class:`truss_bringup.bringup.Collective`, the
collective's ``bringup.yaml``, ``cpu_policy: batch`` as in the demo, no planner: the collective
holds its shape, which costs the same rounds as moving), and after ``--warmup`` s of sim time the
agents' statuses and the CPU time of their processes (``/proc/<pid>/stat``, user + system) are
measured for ``--sim-time`` s of sim time:

- control-cycle rate [Hz]: cycles that every module completed without a hold, per second of sim
  time and per wall second (a held cycle aborts its rounds early: it is not a control cycle);
- rounds/s: per completed cycle the phases' iterations from the statuses (the estimate: ``D``
  flooding rounds with the default ``estimate_method`` flooded, ``est + A`` with admm; the motion
  ``ctrl + A``: ADMM rounds plus A agreement rounds; with the default ``agreement_method`` auto,
  A = min(K, D), K = distinct non-zero Laplacian eigenvalues of the module graph for finite-time
  averaging, D = the graph's diameter for flooding), one final exchange and ``D`` verdict rounds;
- CPU per agent-round [us] = agent CPU time / (running statuses x rounds per cycle), and CPU per
  cycle [ms] (agent CPU time / control cycles);
- end-of-cycle disagreement (``ModuleStatus.disagreement``, median and max over moving cycles);
- held agent-cycles (statuses with ``state = HOLD`` over all statuses).

The baseline is the first robot with one process per module; every row prints its CPU per
agent-round as a ratio to it. Then a least-squares fit of the CPU per round (all agents) against
the modules N (and the messages per round M, the sum of module-graph degrees), and of the CPU per
cycle against the agent-rounds per cycle. Written to ``runs/bench_scaling/bench_scaling.json``
and, with ``--plot PNG``, a plot of each quantity against the module count. Not a timed test:
the machine is shared; the load average is printed.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

TICK = os.sysconf('SC_CLK_TCK')


def _cpu_seconds(pids) -> float:
    total = 0
    for pid in pids:
        try:
            fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
        except OSError:
            continue
        total += int(fields[11]) + int(fields[12])          # utime, stime
    return total / TICK


def graph_numbers(robot_name: str) -> dict:
    """Modules N, messages per round M, finite-time rounds K, diameter D and the default
    agreement rounds A (``agreement_method`` auto: the fewer of K and D) of a robot."""
    from admm_node.finite_time import laplacian_steps
    from admm_node.graphs import module_graph
    from truss_kinematics.model import load_robot
    g = module_graph(load_robot(robot_name))
    a = np.asarray(g.adjacency(), dtype=float)
    K, D = len(laplacian_steps(a)), g.diameter()
    return {'N': int(g.N), 'M': int(a.sum()), 'K': K, 'D': D, 'A': min(K, D)}


def parse_packing(text: str) -> tuple[int, bool]:
    """``'0'`` -> (0, True), ``'2'`` -> (2, True), ``'2dds'`` -> (2, False): containers and
    whether their agents use the in-process bus."""
    t = text.strip().lower()
    bus = not t.endswith('dds')
    digits = t[:-3] if not bus else t
    if not digits.isdigit():
        raise argparse.ArgumentTypeError(f'{text!r}: expected K or Kdds (K containers, 0: one '
                                         'process per module)')
    return int(digits), bus


def label(r: dict) -> str:
    """``'12'``, ``'2'`` or ``'2 dds'``: a row's processes (and no bus)."""
    return f"{r['processes']}{'' if r.get('bus', False) or r['processes'] >= r['N'] else ' dds'}"


def measure(robot: str, packing: tuple[int, bool], a) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock as ClockMsg
    from truss_msgs.msg import ModuleStatus

    from truss_bringup.bringup import BringupError, Collective
    from truss_util import qos, topics

    processes, bus = packing
    gn = graph_numbers(robot)
    mp = {'cycle_rate': a.cycle_rate, 'est_iterations': a.est, 'ctrl_iterations': a.ctrl,
          'cpu_policy': 'batch', 'estimate_method': a.estimate}
    run_dir = Path('runs/bench_scaling') / f'{robot}_p{processes}{"" if bus else "dds"}'
    col = Collective(robot, run_dir=run_dir, module_params=mp,
                     sim_params={'real_time_factor': a.rtf},
                     processes=processes if processes > 0 else None, local_bus=bus)
    ctx = rclpy.context.Context()
    dom = os.environ.get('ROS_DOMAIN_ID')
    rclpy.init(context=ctx, domain_id=int(dom) if dom else None)
    node = rclpy.create_node('bench_scaling', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    clock = [0.0]
    window = {'on': False}
    st: list[tuple] = []

    def on_clock(msg):
        clock[0] = msg.clock.sec + msg.clock.nanosec * 1e-9

    def on_status(msg):
        if window['on'] and msg.cycle >= 0:
            st.append((msg.agent, int(msg.cycle), int(msg.state), int(msg.estimation_iterations),
                       int(msg.control_iterations), float(msg.disagreement)))

    node.create_subscription(ClockMsg, topics.CLOCK, on_clock, qos.QOS_CLOCK)
    for i in range(gn['N']):
        node.create_subscription(ModuleStatus, topics.module_topic(i, 'status'), on_status,
                                 qos.QOS_STATUS)
    try:
        col.start()
        try:
            col.wait_until_up(a.startup_timeout)
        except BringupError as exc:
            missing = str(exc).split(': ', 1)[-1].split(', ')
            return {'robot': robot, 'processes': processes if processes > 0 else gn['N'], **gn,
                    'bus': bus and processes > 0, 'up': False, 'missing_nodes': len(missing),
                    'error': str(exc)[:300]}
        agents = [p.pid for n, p in col.procs.items() if n != 'truss_sim']
        sim_pid = [p.pid for n, p in col.procs.items() if n == 'truss_sim']

        def spin_to(t_sim, limit):
            w0 = time.monotonic()
            while clock[0] < t_sim and time.monotonic() - w0 < limit:
                ex.spin_once(timeout_sec=0.05)
                if col.poll():
                    raise RuntimeError(f'{robot}: a process died: {col.dead}')

        spin_to(clock[0] + a.warmup, 600.0)
        t0, w0 = clock[0], time.monotonic()
        c0, s0 = _cpu_seconds(agents), _cpu_seconds(sim_pid)
        window['on'] = True
        spin_to(t0 + a.sim_time, 600.0)
        window['on'] = False
        t1, w1 = clock[0], time.monotonic()
        c1, s1 = _cpu_seconds(agents), _cpu_seconds(sim_pid)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        col.shutdown()
    held_cycles = {c for _, c, state, *_ in st if state != 0}
    cycles = sorted({c for _, c, *_ in st} - held_cycles)     # every module ran all rounds
    moving = [r for r in st if r[2] == 0]
    per_cycle_admm = [r[3] + r[4] for r in moving]
    phases = (statistics.median(per_cycle_admm) if per_cycle_admm
              else (gn['D'] if a.estimate == 'flooded' else a.est + gn.get('A', gn['K']))
              + a.ctrl + gn.get('A', gn['K']))
    rounds_per_cycle = phases + 1 + gn['D']
    n_cycles = len(cycles)
    sim_s, wall_s, cpu = t1 - t0, w1 - w0, c1 - c0
    agent_rounds = len(moving) * rounds_per_cycle
    dis = [r[5] for r in moving if math.isfinite(r[5])]
    return {
        'robot': robot, 'processes': processes if processes > 0 else gn['N'], **gn,
        'bus': bus and processes > 0, 'up': True,
        'sim_s': sim_s, 'wall_s': wall_s, 'cycles': n_cycles,
        'rate_sim_hz': n_cycles / sim_s if sim_s > 0 else math.nan,
        'rate_wall_hz': n_cycles / wall_s,
        'rounds_per_cycle': rounds_per_cycle,
        'rounds_per_s_wall': n_cycles * rounds_per_cycle / wall_s,
        'cpu_agents_s': cpu, 'cpu_sim_s': s1 - s0, 'cpu_share': cpu / wall_s,
        'cpu_per_agent_round_us': 1e6 * cpu / agent_rounds if agent_rounds else math.nan,
        'cpu_per_cycle_ms': 1e3 * cpu / n_cycles if n_cycles else math.nan,
        'disagreement_median': statistics.median(dis) if dis else math.nan,
        'disagreement_max': max(dis) if dis else math.nan,
        'held_fraction': (len(st) - len(moving)) / len(st) if st else math.nan,
        'statuses': len(st),
    }


def fit(rows: list[dict]) -> dict:
    """Least squares through the origin, per packing kind (one process per module, packed with
    the in-process bus, packed through DDS), over the rows whose agent-cycles mostly ran
    (held < 50 %: a collective that mostly holds spends its CPU on aborted rounds, which says
    nothing of a round's cost): CPU per round (all agents) [ms] ~ c_N N and ~ c_M M (M =
    messages per round: N times the mean degree, so the two fits differ only by the degree); CPU
    per cycle [ms] ~ c_N N x rounds per cycle."""
    out = {}
    for kind in ('one', 'bus', 'dds'):
        ok = [r for r in rows if r['up'] and r['cycles'] > 0 and _kind(r) == kind
              and r['held_fraction'] < 0.5]
        if not ok:
            continue
        per_round = np.array([r['cpu_per_cycle_ms'] / r['rounds_per_cycle'] for r in ok])
        n = np.array([r['N'] for r in ok], dtype=float)
        m = np.array([r['M'] for r in ok], dtype=float)
        c_n = float(n @ per_round / (n @ n))
        c_m = float(m @ per_round / (m @ m))
        ar = n * np.array([r['rounds_per_cycle'] for r in ok], dtype=float)
        per_cycle = np.array([r['cpu_per_cycle_ms'] for r in ok])
        out[kind] = {'round_ms_per_module': c_n, 'round_ms_per_message': c_m,
                     'per_round_residual_ms': float(np.max(np.abs(n * c_n - per_round))),
                     'per_cycle_residual_ms': float(np.max(np.abs(ar * c_n - per_cycle))),
                     'rows_fitted': [f"{r['robot']}/{label(r)}" for r in ok]}
    return out


def print_fit(f: dict, estimate: str = 'flooded') -> None:
    est = 'D' if estimate == 'flooded' else 'est + A'
    for kind, k in f.items():
        print(f"fit ({KIND_NAMES[kind]}) over {', '.join(k['rows_fitted'])}: CPU per round = "
              f"{k['round_ms_per_module']:.3f} ms x N = {k['round_ms_per_message']:.3f} ms x M "
              f"(max residual {k['per_round_residual_ms']:.2f} ms); CPU per cycle = "
              f"{k['round_ms_per_module']:.3f} ms x N x rounds, rounds = {est} + ctrl + A + 1 "
              f"+ D, A = min(K, D) (max residual {k['per_cycle_residual_ms']:.1f} ms)")


KIND_NAMES = {'one': '1 process / module', 'bus': 'packed', 'dds': 'packed, rounds through DDS'}


def _kind(r: dict) -> str:
    if r['processes'] >= r['N']:
        return 'one'
    return 'bus' if r.get('bus', False) else 'dds'


def plot(rows: list[dict], path: str) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    keys = [('rate_sim_hz', 'control cycles per sim second [Hz]'),
            ('rounds_per_s_wall', 'rounds per wall second'),
            ('cpu_per_agent_round_us', 'CPU per agent-round [us] (rows < 50 % held)'),
            ('disagreement_max', 'end-of-cycle disagreement, max [m/s]'),
            ('held_fraction', 'held agent-cycles [fraction]')]
    fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.6))
    for ax, (k, title) in zip(axes, keys):
        for kind, style in (('one', 'o-'), ('bus', 's--'), ('dds', 'x:')):
            name = KIND_NAMES[kind]
            pts = sorted((r['N'], r[k]) for r in rows if r['up'] and _kind(r) == kind
                         and (k != 'cpu_per_agent_round_us' or r['held_fraction'] < 0.5))
            if pts:
                ax.plot(*zip(*pts), style, label=name)
        ax.set_xlabel('modules')
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--robots', nargs='+', default=['octahedron', 'tetrakis', 'disdyakis'])
    ap.add_argument('--processes', nargs='+', type=parse_packing, default=[(0, True), (2, True)],
                    help='0: one process per module; K: K agent_container processes; Kdds: the '
                         'same with every ADMM round through DDS (no in-process bus)')
    ap.add_argument('--sim-time', type=float, default=25.0)
    ap.add_argument('--warmup', type=float, default=5.0)
    ap.add_argument('--cycle-rate', type=float, default=10.0)
    ap.add_argument('--estimate', default='flooded', choices=('flooded', 'admm'),
                    help='the modules\' estimate_method (roller_node default flooded)')
    ap.add_argument('--est', type=int, default=4, help='ADMM estimation rounds (--estimate admm)')
    ap.add_argument('--ctrl', type=int, default=10)
    ap.add_argument('--rtf', type=float, default=1.0)
    ap.add_argument('--startup-timeout', type=float, default=120.0,
                    help='wall seconds for every node to appear in the ROS graph')
    ap.add_argument('--plot', default=None, metavar='PNG')
    ap.add_argument('--replot', default=None, metavar='JSON',
                    help='no runs: fit and plot the rows of an earlier bench_scaling.json')
    a = ap.parse_args(argv)
    if a.replot:
        rows = json.loads(Path(a.replot).read_text())['rows']
        f = fit(rows)
        print_fit(f, a.estimate)
        if a.plot:
            plot(rows, a.plot)
        return 0
    print(f'load average {os.getloadavg()}, {os.cpu_count()} cores; cycle_rate {a.cycle_rate} '
          f"Hz, estimate {a.estimate}{f' ({a.est} ADMM rounds)' if a.estimate == 'admm' else ''}, "
          f'control ADMM {a.ctrl} rounds', flush=True)
    rows = []
    for robot in a.robots:
        for p in a.processes:
            r = measure(robot, p, a)
            rows.append(r)
            if not r['up']:
                print(f"{robot:>11} N={r['N']:3d} procs={label(r):>5}: did not come up: "
                      f"{r['missing_nodes']} nodes missing from the ROS graph after "
                      f"{a.startup_timeout:.0f} s", flush=True)
                continue
            base = rows[0]['cpu_per_agent_round_us']
            print(f"{robot:>11} N={r['N']:3d} K={r['K']:2d} D={r['D']} procs={label(r):>5}: "
                  f"{r['rate_sim_hz']:5.2f} Hz sim ({r['rate_wall_hz']:5.2f} wall), "
                  f"{r['rounds_per_cycle']} rounds/cycle, {r['rounds_per_s_wall']:6.1f} rounds/s, "
                  f"CPU {r['cpu_per_agent_round_us']:6.0f} us/agent-round "
                  f"(x{r['cpu_per_agent_round_us'] / base:.2f} baseline), "
                  f"{r['cpu_per_cycle_ms']:7.1f} ms/cycle, disagreement max "
                  f"{r['disagreement_max']:.1e}, held {100 * r['held_fraction']:.1f} %",
                  flush=True)
    f = fit(rows)
    if not f:
        print('fit: no row ran control cycles with less than half of them held')
    print_fit(f, a.estimate)
    out = Path('runs/bench_scaling')
    out.mkdir(parents=True, exist_ok=True)
    (out / 'bench_scaling.json').write_text(json.dumps({'rows': rows, 'fit': f,
                                                        'args': vars(a)}, indent=1))
    if a.plot:
        plot(rows, a.plot)
        print(f'plot: {a.plot}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
