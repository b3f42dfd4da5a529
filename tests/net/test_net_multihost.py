"""The octahedron collective spread over network namespaces, with packet loss and a partition.

Every process runs in its own network namespace (``ip netns``) as if on its own host: the
simulator, each of the 12 ``roller_node`` processes, and the observer that teleoperates module 3
and records what the collective does (``net_observer.py``). The namespaces are joined by veth
pairs on one bridge, addresses on one subnet; DDS runs over UDP between them (discovery range
``SUBNET``, multicast discovery over the bridge, the UDP-only Fast DDS profile
``truss_util/config/fastdds_udp.xml`` so no sample takes the shared-memory shortcut). Faults on
module 4, a neighbour of the teleoperated module:

1. 5 % random UDP loss in and out (nftables in its namespace): the teleop target is reached;
2. 20 % loss: the collective holds or moves, and never violates a feasibility limit;
3. its link down for 3 s (a partition): every other module holds within 1 s, and all twelve run
   again within 2 s of the link coming back.

The figures are printed (``-s``). Needs root; skips with the reason otherwise. CPU heavy: 14 ROS
processes on the shared cores, the simulator at ``RTF`` times real time.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import child_env
from netns_kit import NetLab, ensure_nft, why_not_available

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.netns]
rclpy = pytest.importorskip('rclpy')

HERE = Path(__file__).resolve().parent
RTF = float(os.environ.get('ROLLER_TEST_RTF', '0.4'))   # sim seconds per wall second
TELEOP, FAULTY = 3, 4          # teleoperated module; the module whose link is faulted
SPEED = 0.05                   # teleop speed [m/s]
TARGET = 0.15                  # teleop target: vertex 3 moved this far in +x [m]
PARTITION = 3.0                # wall seconds with the faulty module's link down


@pytest.fixture
def lab():
    why = why_not_available()
    if why:
        pytest.skip(f'multi-host test in network namespaces: {why}')
    why = ensure_nft()
    if why:
        pytest.skip(f'multi-host test: nftables needed for the loss faults: {why}')
    with NetLab() as net:
        yield net


class ObserverLog:
    """The observer's JSON lines, read as they grow."""

    def __init__(self, path: Path, dim: int) -> None:
        self.path, self.dim = path, dim
        self.status: list[tuple[float, int, int, int, str]] = []   # wall, module, cycle, st, why
        self.motor: list[tuple[float, int, float, bool]] = []       # wall, module, v, hold
        self.state: list[tuple[float, float, np.ndarray, np.ndarray]] = []   # wall, t, x, L
        self._pos = 0

    def update(self) -> None:
        if not self.path.exists():
            return
        with open(self.path) as fh:
            fh.seek(self._pos)
            while True:
                line = fh.readline()
                if not line.endswith('\n'):
                    break
                self._pos = fh.tell()
                r = json.loads(line)
                if r['k'] == 'status':
                    self.status.append((r['w'], r['m'], r['c'], r['s'], r['r']))
                elif r['k'] == 'motor':
                    self.motor.append((r['w'], r['m'], r['v'], r['h']))
                else:
                    self.state.append((r['w'], r['t'], np.array(r['x']).reshape(-1, self.dim),
                                       np.array(r['L'])))

    def all_running(self, n: int, since: float = 0.0, k: int = 3) -> bool:
        last: dict[int, list[int]] = {}
        for w, m, _c, s, _r in self.status:
            if w >= since:
                last.setdefault(m, []).append(s)
        return len(last) == n and all(len(v) >= k and not any(v[-k:]) for v in last.values())


def _wait(log: ObserverLog, col, pred, timeout: float, what: str) -> None:
    t_end = time.time() + timeout
    while time.time() < t_end:
        log.update()
        if pred():
            return
        dead = col.poll()
        assert not dead, f'died while waiting for {what}: {dead}'
        time.sleep(0.05)
    raise AssertionError(f'{what}: not within {timeout:.0f} s; last statuses '
                         f'{log.status[-12:]}')


def _violations(robot, states) -> list:
    from truss_kinematics.constraints import violations
    out = []
    for st in states:
        out += violations(robot, st[2], tol=1e-9)
    return out


def test_collective_across_namespaces_with_loss_and_partition(lab, tmp_path):
    from truss_bringup.bringup import Collective, ProcessSpec
    from truss_kinematics.model import load_robot
    from truss_util.data import fastdds_profile

    robot = load_robot('octahedron')
    env = child_env(ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET',
                    FASTRTPS_DEFAULT_PROFILES_FILE=str(fastdds_profile(udp_only=True)))
    for name in ('ROS_LOCALHOST_ONLY', 'FASTDDS_DEFAULT_PROFILES_FILE', 'ROS_STATIC_PEERS'):
        env.pop(name, None)
    col = Collective('octahedron', run_dir=tmp_path / 'logs', env=env,
                     sim_params={'real_time_factor': RTF})
    wrapped = []
    for spec in col.specs:            # the same command lines, each in its own namespace
        lab.add_host(spec.name)
        wrapped.append(ProcessSpec(spec.name, lab.prefix(spec.name) + spec.argv, None,
                                   dict(spec.env)))
    col.specs = wrapped
    lab.add_host('observer')
    out = tmp_path / 'observer.jsonl'
    log = ObserverLog(out, robot.dim)
    observer = None
    n = robot.n_modules
    try:
        col.start()
        observer = subprocess.Popen(
            lab.prefix('observer') + [sys.executable, str(HERE / 'net_observer.py'), str(out),
                                      '--teleop-module', str(TELEOP)],
            stdin=subprocess.PIPE, stdout=open(tmp_path / 'logs' / 'observer.log', 'wb'),
            stderr=subprocess.STDOUT, env=env, text=True, start_new_session=True)

        def twist(vx: float) -> None:
            observer.stdin.write(f'{vx} 0 0\n')
            observer.stdin.flush()

        _wait(log, col, lambda: log.all_running(n) and log.state, 150.0, 'the collective runs')
        pk0 = lab.packets(f'module_{FAULTY}')

        # 1. 5 % UDP loss on module 4: the teleop target is reached
        lab.set_udp_loss(f'module_{FAULTY}', 5)
        i0 = len(log.state)
        x0 = log.state[-1][2].copy()
        t_sim0, t_wall0 = log.state[-1][1], time.time()
        twist(SPEED)
        _wait(log, col, lambda: log.state[-1][2][TELEOP, 0] - x0[TELEOP, 0] >= TARGET, 90.0,
              f'vertex {TELEOP} moved {TARGET} m with 5 % loss')
        reach_sim, reach_wall = log.state[-1][1] - t_sim0, time.time() - t_wall0
        twist(0.0)
        time.sleep(1.0)
        log.update()
        drop5 = lab.dropped(f'module_{FAULTY}')
        lateral5 = float(np.abs(log.state[-1][2][TELEOP, 1:] - x0[TELEOP, 1:]).max())
        phase1 = log.state[i0:]

        # 2. 20 % loss: holds or moves (back towards the start), never violates a limit
        lab.set_udp_loss(f'module_{FAULTY}', 20)
        i1, s1, m1 = len(log.state), len(log.status), len(log.motor)
        x1 = log.state[-1][2].copy()
        twist(-SPEED)
        t_end = time.time() + 6.0 / RTF
        while time.time() < t_end:
            assert not col.poll(), col.poll()
            time.sleep(0.2)
        twist(0.0)
        time.sleep(0.5)
        log.update()
        drop20 = lab.dropped(f'module_{FAULTY}')
        lab.set_udp_loss(f'module_{FAULTY}', 0)
        phase2, st2, mot2 = log.state[i1:], log.status[s1:], log.motor[m1:]
        moved20 = float(x1[TELEOP, 0] - log.state[-1][2][TELEOP, 0])
        running20 = sum(1 for s in st2 if s[3] == 0) / max(len(st2), 1)
        assert all(math.isfinite(m[2]) for m in mot2)
        assert all(m[2] == 0.0 for m in mot2 if m[3]), 'a holding module commanded motion'

        # 3. a 3 s partition of module 4 while the collective moves
        t_ok = time.time()
        _wait(log, col, lambda: log.all_running(n, since=t_ok), 60.0,
              'the collective runs again after the loss')
        twist(SPEED)
        time.sleep(1.0 / RTF)
        t_down = time.time()
        lab.link(f'module_{FAULTY}', up=False)
        time.sleep(PARTITION)
        t_up = time.time()
        lab.link(f'module_{FAULTY}', up=True)
        _wait(log, col, lambda: log.all_running(n, since=t_up, k=1), 30.0,
              'every module runs again after the partition')
        time.sleep(2.0)
        twist(0.0)
        time.sleep(0.5)
        log.update()
        pk1 = lab.packets(f'module_{FAULTY}')
    finally:
        if observer is not None:
            observer.terminate()
            try:
                observer.wait(10.0)
            except subprocess.TimeoutExpired:
                observer.kill()
                observer.wait()
        col.shutdown()

    # the figures of the partition, from the statuses the observer received
    others = [j for j in range(n) if j != FAULTY]
    held, resumed, reasons = {}, {}, set()
    for j in others:
        h = [s for s in log.status if s[1] == j and t_down < s[0] and s[3] == 1]
        assert h, f'module_{j} never held during the partition'
        held[j] = h[0][0] - t_down
        reasons.add(h[0][4])
        # held through the partition (after the first second) until the link came back
        assert all(s[3] == 1 for s in log.status
                   if s[1] == j and t_down + 1.0 <= s[0] <= t_up), f'module_{j} ran partitioned'
    for j in range(n):
        r = [s for s in log.status if s[1] == j and s[0] > t_up and s[3] == 0]
        assert r, f'module_{j} never ran again after the partition'
        resumed[j] = r[0][0] - t_up
    hold_latency, resume_latency = max(held.values()), max(resumed.values())
    states = log.state
    viol = _violations(robot, states)
    rx, tx = pk1[0] - pk0[0], pk1[1] - pk0[1]
    print(f'\nmultihost (octahedron, 14 namespaces, rtf {RTF}): '
          f'5 % loss on module_{FAULTY}: teleop target {TARGET} m reached in {reach_sim:.1f} s '
          f'sim ({reach_wall:.1f} s wall), lateral {lateral5 * 1e3:.1f} mm, {drop5} packets '
          f'dropped; 20 % loss: vertex {TELEOP} moved {moved20:.3f} m back, {running20:.0%} of '
          f'{len(st2)} statuses running, {drop20} packets dropped; partition {PARTITION:.0f} s: '
          f'every other module held after {hold_latency:.2f} s, all ran again '
          f'{resume_latency:.2f} s after the link came back; module_{FAULTY} link: {rx} packets '
          f'in, {tx} out; limit violations {len(viol)} over {len(states)} states; first hold '
          f'reasons: {sorted(reasons)[:3]}')
    # DDS really went through the faulty module's link, and the rules dropped packets
    assert rx > 1000 and tx > 1000
    assert drop5 > 0 and drop20 > 0
    assert len(phase1) > 10 and _violations(robot, phase1) == []
    assert lateral5 < 0.02
    assert _violations(robot, phase2) == []
    assert viol == []
    assert hold_latency < 1.0, held
    assert resume_latency < 2.0, resumed
