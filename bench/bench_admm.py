"""Benchmarks of admm_node, each with a baseline measured in the same run.

1. 200 iterations of relative-position estimation (eq. 4.21) on the octahedron, in-process:
   vectorised harness (fused affine map) vs the per-agent loop of Agent objects (baseline).
   Dissertation: 0.071 s (MATLAB); target <= 5 ms.
2. 200 iterations of distance-based estimation (eq. 4.22): vectorised LM harness vs per-agent
   LM agents (baseline). Dissertation: 9.43 s; target <= 100 ms.
3. Synchronous ADMM iterations per second over ROS between 12 processes on the octahedron's module
   graph, one estimation agent per process (``Agent.fast_step``, as roller_node steps), the shared
   round machine (admm_node.rounds) over the shared transport (admm_node.exchange). Variants:
   SingleThreadedExecutor with the default Fast DDS settings (the baseline: a plain rclpy
   exchange), EventsExecutor, EventsExecutor with the shipped Fast DDS profile
   (src/truss_util/config/fastdds_admm.xml, what scripts/env.sh sets), and that with
   ``cpu_policy`` 'batch' (SCHED_BATCH, truss_util.cpu_policy) -- the configuration of a collective
   on one machine -- plus the exchange alone in that configuration (no ADMM step). This machine's
   speed drifts by 30-40 % within minutes, so the EventsExecutor variants run ``--repeat`` times
   interleaved (round-robin) and the medians are printed, with every run's rate. Printed: it/s, CPU
   per agent-iteration (all threads of the 12 processes), ratios to the baseline. A child that waits
   ``--stall`` s for one round reports the round and the missing neighbours instead of hanging.
   Target >= 400 it/s.
4. The middleware floor: CPU per received message (empty raw callback, EventsExecutor spun as the
   nodes spin it) and per publish to 3 readers, between 4 processes, and what that alone costs
   per round of the module graph.

Run: ``source scripts/env.sh && python bench/bench_admm.py [--skip-ros | --only-ros]
[--iterations 500] [--repeat 3] [--lease 0.5]``.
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
PROFILE = ROOT / 'src' / 'truss_util' / 'config' / 'fastdds_admm.xml'
for p in ('src/truss_util', 'src/truss_kinematics', 'src/truss_sim', 'src/admm_node'):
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
    r = load_robot(ROOT / 'src/truss_kinematics/config/robots/octahedron_lar.yaml')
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


class _EstRounds:
    """Round agent of the benchmark: ``k`` estimation rounds (eq. 4.21) of one
    admm_node.consensus.Agent stepped with ``fast_step`` as roller_node's ModuleAgent does on this
    module graph (the same iteration without per-round residuals)."""

    def __init__(self, agent, k: int) -> None:
        from admm_node.rounds import PHASE_ESTIMATION, PhaseSpec
        self.agent = agent
        self.phases = (PhaseSpec(PHASE_ESTIMATION, k),)

    def begin_phase(self, phase):
        return self.agent.x.copy()

    def step(self, phase, X):
        return self.agent.fast_step(X).copy()

    def finish(self, X):
        return None, True, ''


class _NullRounds(_EstRounds):
    """The same rounds without the ADMM step (x^{k+1} = x^k): what the exchange alone costs."""

    def step(self, phase, X):
        return self.agent.x


def _write(out: str, text: str) -> None:
    tmp = out + '.tmp'
    with open(tmp, 'w') as fh:
        fh.write(text)
    os.replace(tmp, out)


def child(agent: int, iterations: int, executor_kind: str, out: str, lease: float,
          stall: float, null: bool = False, cpu_policy: str = 'normal') -> None:
    """One process of the ROS benchmark: module agent ``agent`` of the octahedron, the shared
    round machine (admm_node.rounds) over the shared transport (admm_node.exchange).

    Writes ``t0 t1 cpu`` (perf_counter at the start and end of the timed cycle, process CPU
    seconds of all its threads) or ``STALL ...`` (the round it waited for, and from whom) to
    ``out`` *before* tearing ROS down: Fast DDS 2.14 can deadlock in participant destruction
    while the neighbours' participants leave at the same moment (main thread spinning in
    ``DomainParticipant::set_listener``, a discovery thread blocked in ``onWriterDiscovery``), so
    teardown runs under a watchdog that ends the process after 5 s.
    """
    import rclpy
    from rclpy.node import Node
    from truss_kinematics.model import load_robot

    from admm_node import estimation as est
    from admm_node.consensus import Agent
    from admm_node.exchange import AdmmExchange
    from truss_util.node_main import exit_watchdog
    from admm_node.graphs import module_graph
    from admm_node.rounds import RoundMachine
    from truss_util.cpu_policy import apply_cpu_policy
    from truss_util.topics import ROLLER_NODE
    from truss_util.executors import make_executor
    r = load_robot(ROOT / 'src/truss_kinematics/config/robots/octahedron.yaml')
    g = module_graph(r)
    meas = est.measure_relative_positions(g, r.x0, 0.02, np.random.default_rng(1))
    probs = est.relative_position_problems(g, meas, est.foot_anchors(r.support, r.x0, 3))
    rclpy.init()
    # the agent's node owns its topic (the exchange accepts only the owner's publishers)
    node = Node(ROLLER_NODE, namespace=f'/{g.names[agent]}')
    from rclpy.task import Future
    done = []
    cycle_end = [Future()]

    def on_done(d) -> None:
        done.append(d)
        cycle_end[0].set_result(True)
    machine = RoundMachine(agent, g.neighbours[agent], nv=g.nv, round_timeout=3600.0,
                           name=g.names.__getitem__)
    ex = AdmmExchange(node, g.names[agent], agent, {j: g.names[j] for j in g.neighbours[agent]},
                      machine, on_done, liveliness_lease=lease, now=time.monotonic)
    ag = Agent(probs[agent], g.degree(agent), est.ESTIMATION_PARAMS)
    executor = make_executor(executor_kind, 'bench --executor')   # as the nodes' main()
    apply_cpu_policy(cpu_policy, 'bench --cpu-policy')
    executor.add_node(node)
    result = 'STALL before the start: neighbours never matched'
    try:
        deadline = time.monotonic() + 90
        # start barrier: matched in both directions (volatile QoS: nothing sent before is kept)
        while time.monotonic() < deadline and not ex.matched():
            executor.spin_once(timeout_sec=0.05)
        if not ex.matched():
            raise TimeoutError
        t_settle = time.monotonic() + 1.0
        while time.monotonic() < t_settle:
            executor.spin_once(timeout_sec=0.05)
        # a warm-up cycle (discovery fully settled, caches warm), then the timed cycle; messages
        # of cycle 1 from faster neighbours are buffered by the machine
        for cycle, k in ((0, 50), (1, iterations)):
            done.clear()
            cycle_end[0] = Future()
            t0, c0 = time.perf_counter(), time.process_time()
            ex.start(cycle, (_NullRounds if null else _EstRounds)(ag, k))
            last, t_last = machine.key, time.monotonic()
            while not done:
                # as truss_util.executors.spin_until_shutdown: no return to Python per callback
                executor.spin_until_future_complete(cycle_end[0], timeout_sec=1.0)
                if machine.key != last:
                    last, t_last = machine.key, time.monotonic()
                elif time.monotonic() - t_last > stall:
                    miss = machine.buffer.missing(machine.key)
                    raise RuntimeError(f'STALL at round {tuple(machine.key)} (cycle/phase/'
                                       f'iteration) waiting {stall:.0f} s for '
                                       f'{", ".join(g.names[j] for j in miss)}; sent '
                                       f'{ex.stats.sent}, received {ex.stats.received}')
            t1, cpu = time.perf_counter(), time.process_time() - c0
            if done[0].reason:
                raise RuntimeError(f'cycle {cycle} failed: {done[0].reason}')
        result = f'{t0} {t1} {cpu}'
        # let the neighbours finish their last round
        t_end = time.monotonic() + 0.5
        while time.monotonic() < t_end:
            executor.spin_once(timeout_sec=0.05)
    except TimeoutError:
        pass
    except RuntimeError as exc:
        result = str(exc)
    _write(out, result + '\n')
    exit_watchdog(5.0)
    executor.shutdown(timeout_sec=1.0)
    node.destroy_node()
    rclpy.try_shutdown()
    os._exit(0)


def run_ros(iterations: int, kind: str, env_extra: dict, lease: float, stall: float,
            domain: int, null: bool = False, cpu_policy: str = 'normal') -> dict:
    """12 child processes, one variant; returns wall/CPU numbers (NaN rate when one failed)."""
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ)
        env.update(env_extra)
        env['ROS_DOMAIN_ID'] = str(domain)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        procs = [subprocess.Popen([sys.executable, __file__, '--child', str(a),
                                   '--iterations', str(iterations), '--executor', kind,
                                   '--lease', str(lease), '--stall', str(stall),
                                   '--cpu-policy', cpu_policy,
                                   '--out', f'{tmp}/{a}.txt'] + (['--null'] if null else []),
                                  env=env,
                                  stdout=subprocess.DEVNULL,
                                  stderr=open(f'{tmp}/{a}.err', 'w'))
                 for a in range(12)]
        deadline = time.monotonic() + 120 + stall + iterations * 0.05
        outs = {}
        while time.monotonic() < deadline and len(outs) < 12:
            for a in range(12):
                if a not in outs and os.path.exists(f'{tmp}/{a}.txt'):
                    outs[a] = open(f'{tmp}/{a}.txt').read().strip()
            for a, p in enumerate(procs):
                if a not in outs and p.poll() is not None:
                    err = open(f'{tmp}/{a}.err').read().strip().splitlines()
                    outs[a] = f'exited with {p.returncode}: {err[-1] if err else "?"}'
            time.sleep(0.2)
        t_wait = time.monotonic() + 10
        for p in procs:                      # children end themselves after writing; the rest
            while p.poll() is None and time.monotonic() < t_wait:
                time.sleep(0.1)
            if p.poll() is None:
                p.kill()                     # a child this run started and that hung
            p.wait()
    t0s, t1s, cpus, bad = [], [], [], {}
    for a in range(12):
        try:
            t0, t1, cpu = map(float, outs[a].split())
            t0s.append(t0), t1s.append(t1), cpus.append(cpu)
        except (KeyError, ValueError):
            bad[a] = outs.get(a, 'no result before the deadline (hung)')
    if bad:
        for a, why in sorted(bad.items()):
            print(f'[ROS] {kind} child module_{a}: {why}')
        return dict(rate=float('nan'), wall=float('nan'), cpu=float('nan'), cores=float('nan'))
    wall = max(t1s) - min(t0s)
    return dict(rate=iterations / wall, wall=wall, cpu=sum(cpus) / iterations / 12,
                cores=sum(cpus) / wall)


def floor_child(role: str, n: int, readers: int, out: str) -> None:
    """Per-message cost of the middleware: ``pub`` publishes ``n`` serialized AdmmExchange
    messages (18 doubles, 2 ms apart) to ``readers`` subscriber processes; ``sub`` takes them
    with an empty raw callback (EventsExecutor). Writes CPU seconds per message to ``out``."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from truss_msgs.msg import AdmmExchange as AdmmMsg

    from admm_node import wire
    from admm_node.exchange import publisher_qos
    from truss_util.node_main import exit_watchdog
    rclpy.init()
    node = Node(f'floor_{role}_{os.getpid()}')
    qos = publisher_qos(0.0)
    ex = EventsExecutor()
    result = 'nan'
    if role == 'pub':
        pub = node.create_publisher(AdmmMsg, '/floor/admm', qos)
        ex.add_node(node)
        t_end = time.monotonic() + 60
        while pub.get_subscription_count() < readers and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
        time.sleep(1.0)
        enc, x = wire.Encoder('module_1', 1), np.random.default_rng(0).standard_normal(18)
        spent = 0.0
        for i in range(n):
            c0 = time.process_time()
            pub.publish(enc.encode(0, 0, i, x))
            spent += time.process_time() - c0
            time.sleep(0.002)
        result = f'{spent / n}'
        time.sleep(1.0)
    else:
        from rclpy.task import Future
        got, first, last = [0], Future(), Future()

        def on_raw(raw: bytes) -> None:
            got[0] += 1
            if got[0] == 1:
                first.set_result(True)
            if got[0] >= n:
                last.set_result(True)
        node.create_subscription(AdmmMsg, '/floor/admm', on_raw, qos, raw=True)
        ex.add_node(node)
        ex.spin_until_future_complete(first, timeout_sec=60.0)
        k0, c0 = got[0], time.process_time()
        # as the nodes spin (truss_util.executors.spin_until_shutdown)
        ex.spin_until_future_complete(last, timeout_sec=60.0)
        if got[0] > k0:
            result = f'{(time.process_time() - c0) / (got[0] - k0)}'
    _write(out, result + '\n')
    exit_watchdog(5.0)
    node.destroy_node()
    rclpy.try_shutdown()
    os._exit(0)


def bench_floor(n: int = 2000) -> None:
    """What the middleware alone costs per synchronous round of the module graph."""
    import tempfile

    from truss_kinematics.model import load_robot

    from admm_node.graphs import module_graph
    g = module_graph(load_robot(ROOT / 'src/truss_kinematics/config/robots/octahedron.yaml'))
    deg = sum(g.degree(a) for a in range(g.N)) / g.N
    readers = 3
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ)
        env['ROS_DOMAIN_ID'] = str(85 + os.getpid() % 10)
        roles = ['sub'] * readers + ['pub']
        procs = [subprocess.Popen([sys.executable, __file__, '--floor-role', r, '--iterations',
                                   str(n), '--out', f'{tmp}/{k}.txt'], env=env,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                 for k, r in enumerate(roles)]
        for p in procs:
            try:
                p.wait(180)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        vals = []
        for k in range(len(roles)):
            try:
                vals.append(float(open(f'{tmp}/{k}.txt').read()))
            except (OSError, ValueError):
                vals.append(float('nan'))
    rx, tx = float(np.mean(vals[:readers])), vals[-1]
    per_round = g.N * (deg * rx + tx)
    print(f'[ROS floor] EventsExecutor, empty raw callback: {rx * 1e6:.0f} us CPU per received '
          f'message, {tx * 1e6:.0f} us per publish to {readers} readers -> a round of the module '
          f'graph ({g.N} agents, mean degree {deg:.2f}) costs {per_round * 1e3:.1f} ms CPU in the '
          f'middleware alone: at most {2.0 / per_round:.0f} it/s on 2 free cores')


def bench_ros(iterations: int, lease: float, stall: float, profile: str, repeat: int) -> None:
    base_domain = 20 + os.getpid() % 40
    off = {'FASTRTPS_DEFAULT_PROFILES_FILE': '', 'FASTDDS_DEFAULT_PROFILES_FILE': ''}
    on = {'FASTRTPS_DEFAULT_PROFILES_FILE': profile, 'FASTDDS_DEFAULT_PROFILES_FILE': profile}
    # key: (label, executor, Fast DDS env, cpu policy, exchange only)
    variants = {
        'single': ('SingleThreadedExecutor, default Fast DDS (baseline)', 'single', off,
                   'normal', False),
        'events': ('EventsExecutor, default Fast DDS', 'events', off, 'normal', False)}
    if profile:
        variants['profile'] = (f'EventsExecutor, Fast DDS profile {Path(profile).name}',
                               'events', on, 'normal', False)
        variants['profile+batch'] = (f'EventsExecutor, Fast DDS profile {Path(profile).name}, '
                                     'cpu_policy batch', 'events', on, 'batch', False)
    last = list(variants)[-1]
    variants['exchange-only'] = (f'exchange only (no ADMM step), as {last}', 'events',
                                 variants[last][2], variants[last][3], True)
    runs: dict = {k: [] for k in variants}
    order = ['single'] + [k for k in variants if k != 'single'] * max(1, repeat)
    for n, key in enumerate(order):
        label, kind, extra, policy, null = variants[key]
        r = run_ros(iterations, kind, extra, lease, stall, base_domain + n % 40, null=null,
                    cpu_policy=policy)
        runs[key].append(r)
        print(f'[ROS] run {n + 1}/{len(order)} {key}: {r["rate"]:.0f} it/s, '
              f'{r["cpu"] * 1e6:.0f} us CPU per agent-iteration', flush=True)
    med = {k: dict(rate=float(np.median([r['rate'] for r in v])),
                   cpu=float(np.median([r['cpu'] for r in v])),
                   cores=float(np.median([r['cores'] for r in v]))) for k, v in runs.items()}
    for key, (label, *_r) in variants.items():
        m, rates = med[key], ' '.join(f'{r["rate"]:.0f}' for r in runs[key])
        print(f'[ROS] {label}: {iterations} synchronous iterations between 12 processes -> '
              f'median {m["rate"]:.0f} it/s (runs: {rates}); CPU {m["cores"]:.2f} cores, '
              f'{m["cpu"] * 1e6:.0f} us per agent-iteration')
    b = med['single']
    for key in list(variants)[1:]:
        r = med[key]
        print(f'[ROS] {key} / SingleThreadedExecutor baseline: {r["rate"] / b["rate"]:.2f}x '
              f'it/s, {b["cpu"] / r["cpu"]:.2f}x less CPU per agent-iteration '
              f'(target >= 400 it/s)')
    if 'profile+batch' in med:
        e = med['events']
        for key in ('profile', 'profile+batch'):
            r = med[key]
            print(f'[ROS] {key} / EventsExecutor with default Fast DDS: '
                  f'{r["rate"] / e["rate"]:.2f}x it/s')
    print(f'[ROS] load average during the run: {os.getloadavg()[0]:.1f} (2 cores)')


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--skip-ros', action='store_true')
    ap.add_argument('--iterations', type=int, default=500)
    ap.add_argument('--child', type=int, default=-1)
    ap.add_argument('--executor', default='events')
    ap.add_argument('--out', default='')
    ap.add_argument('--lease', type=float, default=float(os.environ.get('BENCH_LEASE', 0.5)),
                    help='liveliness lease of the ADMM topics [s] (0: off); the nodes use 0.5')
    ap.add_argument('--stall', type=float, default=30.0,
                    help='a child waiting this long for one round reports it and gives up [s]')
    ap.add_argument('--profile', default=str(PROFILE) if PROFILE.exists() else '',
                    help='Fast DDS XML profile of the third ROS variant ("" to skip it)')
    ap.add_argument('--only-ros', action='store_true')
    ap.add_argument('--repeat', type=int, default=3,
                    help='interleaved runs of every EventsExecutor variant (medians printed)')
    ap.add_argument('--cpu-policy', default='normal', help=argparse.SUPPRESS)
    ap.add_argument('--null', action='store_true', help=argparse.SUPPRESS)
    ap.add_argument('--floor-role', default='', help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.floor_role:
        floor_child(a.floor_role, a.iterations, 3, a.out)
        return
    if a.child >= 0:
        child(a.child, a.iterations, a.executor, a.out, a.lease, a.stall, a.null, a.cpu_policy)
        return
    if not a.only_ros:
        bench_estimation()
    if not a.skip_ros:
        bench_ros(a.iterations, a.lease, a.stall, a.profile, a.repeat)
        bench_floor()


if __name__ == '__main__':
    main()
