"""A collective no stray publisher can stall (truss_sim + one roller_node process per module):
forged ADMM traffic from a participant that is not the topic's owner changes nothing, a faulty
owner makes the collective hold naming it and resume when it behaves, and a killed module that
is restarted rejoins. Child processes through truss_bringup.bringup.Collective."""
import collections
import os
import time

import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

rclpy = pytest.importorskip('rclpy')

from conftest import KILL_STALL, child_env  # noqa: E402
from roller_testkit import LiveCollective  # noqa: E402

RTF = float(os.environ.get('ROLLER_TEST_RTF', '0.4'))
VICTIM = 4          # the module whose topic is forged (an active module with three neighbours)
TELEOP = 3          # the teleoperated module (its vertex moves at 0.05 m/s in +x)
FORGED = ('non-finite', 'absurd', 'wrong length', 'replay', 'ahead', 'behind')


def _forge(kind: str, decoded, raw: bytes, rng):
    """Serialized AdmmExchange of class ``kind`` with the metadata of the real round
    ``decoded`` (admm_node.wire.Decoded; ``raw`` its bytes)."""
    from admm_node import wire
    d = decoded
    x = np.array(d.x, dtype=float)
    cycle = d.cycle
    if kind == 'replay':
        return raw                                     # the real message, a second time
    if kind == 'non-finite':
        x = np.full_like(x, np.nan) if len(x) else np.array([np.nan])
    elif kind == 'absurd':
        x = 1e6 * (1.0 + rng.random(max(len(x), 1)))
    elif kind == 'wrong length':
        x = np.r_[x, 0.0]
    elif kind == 'ahead':
        cycle = d.cycle + 500
    elif kind == 'behind':
        cycle = max(d.cycle - 500, 0)
    return wire.encode(d.sender, d.sender_id, cycle, d.phase, d.iteration, x)


class Forger:
    """Republishes every real message of module VICTIM, forged as ``kind``, on its topic from
    ``node`` (created in the observer's context)."""

    def __init__(self, live, node):
        from truss_msgs.msg import AdmmExchange as AdmmMsg
        from truss_util import topics
        from truss_util.qos import QOS_ADMM
        topic = topics.fq(topics.module_topic(VICTIM, 'admm'))   # absolute: any node namespace
        self.node = node
        self.pub = node.create_publisher(AdmmMsg, topic, QOS_ADMM)
        self.kind = None
        self.sent = dict.fromkeys(FORGED, 0)
        self.rng = np.random.default_rng(7)
        self.ours: set = set()             # what we published (it comes back): skip it
        self._order: collections.deque = collections.deque()
        self.sub = live.node.create_subscription(AdmmMsg, topic, self._on_real, QOS_ADMM,
                                                 raw=True)

    def _on_real(self, raw: bytes) -> None:
        from admm_node import wire
        if self.kind is None or raw in self.ours:
            return
        d = wire.decode(raw)
        out = _forge(self.kind, d, raw, self.rng)
        self.ours.add(out)
        self._order.append(out)
        if len(self._order) > 4096:
            self.ours.discard(self._order.popleft())
        self.pub.publish(out)
        self.sent[self.kind] += 1


def _teleop(live, pub, seconds: float, vx: float = 0.05) -> list:
    """Teleop vertex TELEOP at ``vx`` m/s in x for ``seconds`` of sim time; the states
    recorded."""
    from geometry_msgs.msg import Twist
    msg = Twist()
    msg.linear.x = vx
    n0 = len(live.record.state)
    t0 = live.t_sim
    while live.t_sim - t0 < seconds:
        pub.publish(msg)
        live.spin(0.05)
    return live.record.state[n0:]


def _tracking(robot, states) -> tuple:
    """(velocity of vertex TELEOP in x over the last 40 % of ``states``, lateral drift, foot
    drift)."""
    t0 = states[0][1]
    T = states[-1][1] - t0
    mid = [s for s in states if s[1] >= t0 + 0.6 * T]
    v = (mid[-1][2][TELEOP, 0] - mid[0][2][TELEOP, 0]) / (mid[-1][1] - mid[0][1])
    lateral = max(abs(s[2][TELEOP, 1] - states[0][2][TELEOP, 1]) for s in states)
    feet = list(robot.support)
    foot = max(np.abs(s[2][feet] - states[0][2][feet]).max() for s in states)
    return v, lateral, foot


def _violations(robot, states):
    from truss_kinematics.constraints import violations
    return [v for st in states for v in violations(robot, st[2], tol=1e-9)]


def _all_hold_since(record, n, t, text=None):
    """Per module, the first status after wall time ``t`` holding (with ``text`` in the
    reason); None when some module did not."""
    first = {}
    for s in record.status:
        if s[0] > t and s[3] == 1 and (text is None or text in s[4]) and s[1] not in first:
            first[s[1]] = s[0]
    return first if len(first) == n else None


def _all_running_since(record, n, t):
    first = {}
    for s in record.status:
        if s[0] > t and s[3] == 0 and s[1] not in first:
            first[s[1]] = s[0]
    return first if len(first) == n else None


def test_forged_traffic_changes_nothing_and_a_faulty_owner_is_named(tmp_path):
    """During a teleoperated run (vertex 3 at 0.05 m/s +x), a participant that is not module 4's
    node republishes every real message of module 4 on /module_4/admm, forged: non-finite values,
    absurd values (1e6), one value too many, the real bytes again (replay), the cycle 500 ahead
    and 500 behind, one class after the other, 4 s of sim time each while vertex 3 goes +x and
    -x in turn (so it stays near its start). The robot moves as without it: vertex 3 at
    +-0.05 +- 0.015 m/s over the last 40 % of each window (the command ramps at 0.05 m/s^2),
    lateral drift below 0.02 m, feet within 2 mm, no limit violated, no module ever holds;
    module 4's neighbours count the dropped messages (ModuleStatus.dropped_foreign) and log
    them.

    Then a node posing as module 4 (its node name and namespace, which the graph attributes to
    the owner) sends the same classes of garbage, 2 s (wall) each: every module holds within
    1 s naming module_4, and runs again within 2 s after it stops."""
    from rclpy.node import Node
    from truss_util import topics
    with LiveCollective('octahedron', tmp_path / 'run', child_env(), rtf=RTF) as live:
        robot = live.robot
        n = robot.n_modules
        live.wait_running()
        pub = live.teleop_publisher(TELEOP)
        stranger = Forger(live, Node('intruder', context=live.ctx))
        live.spin(1.0)
        _teleop(live, pub, 1.0, -0.05)          # half a window's travel back first
        t_first = time.monotonic()
        for k, kind in enumerate(FORGED):
            stranger.kind = kind
            vx = 0.05 if k % 2 == 0 else -0.05
            states = _teleop(live, pub, 4.0, vx)
            v, lateral, foot = _tracking(robot, states)
            print(f'stranger {kind:>12}: {stranger.sent[kind]} forged messages, vertex '
                  f'{TELEOP} at {v:+.4f} m/s (commanded {vx:+.2f}), lateral drift '
                  f'{lateral:.4f} m, feet {foot:.1e} m')
            assert stranger.sent[kind] > 20, stranger.sent
            assert abs(v - vx) < 0.015, (kind, v)
            assert lateral < 0.02 and foot < 2e-3, (kind, lateral, foot)
            assert _violations(robot, states) == [], kind
        stranger.kind = None
        t_last = time.monotonic()
        window = [s for s in live.record.status if t_first < s[0] < t_last]
        held = [s for s in window if s[3] == 1]
        assert window and held == [], held[:5]
        dropped = {j: max(s[9] for s in live.record.status if s[1] == j)
                   for j in robot.module_neighbours(VICTIM)}
        print(f'dropped_foreign of module {VICTIM}\'s neighbours: {dropped}; forged '
              f'{sum(stranger.sent.values())}')
        assert all(d >= sum(stranger.sent.values()) * 0.9 for d in dropped.values()), dropped
        for j in robot.module_neighbours(VICTIM):
            log = (live.col.run_dir / f'module_{j}.log').read_text()
            assert f'which the ROS graph does not attribute to /module_{VICTIM}/roller_node' in log
        # a faulty owner: the graph attributes this node's publisher to module 4
        live.spin(1.0)
        owner = Forger(live, Node(topics.ROLLER_NODE, namespace=f'/module_{VICTIM}',
                                  context=live.ctx))
        live.spin(1.0)
        expect = {'non-finite': 'non-finite values', 'absurd': 'absurd',
                  'wrong length': 'values in a', 'replay': 'replayed round',
                  'ahead': 'cycles ahead of the clock', 'behind': 'cycles behind the clock'}
        for kind in FORGED:
            assert live.spin(30.0, until=lambda: _all_running_since(
                live.record, n, time.monotonic() - 0.5)), f'not running before {kind}'
            owner.kind = kind
            t_on = time.monotonic()
            live.spin(2.0)
            owner.kind = None
            t_off = time.monotonic()
            held = _all_hold_since(live.record, n, t_on, f'module_{VICTIM}')
            assert held, (kind, [s[4] for s in live.record.status if s[0] > t_on][-n:])
            t_hold = max(held.values()) - t_on
            named = [s[4] for s in live.record.status
                     if t_on < s[0] < t_off and s[1] in robot.module_neighbours(VICTIM)
                     and s[3] == 1]
            assert any(expect[kind] in r for r in named), (kind, named[:3])
            assert live.spin(10.0, until=lambda: _all_running_since(live.record, n, t_off))
            t_run = max(_all_running_since(live.record, n, t_off).values()) - t_off
            print(f'faulty owner {kind:>12}: {owner.sent[kind]} messages, all held after '
                  f'{t_hold:.2f} s naming module_{VICTIM}, all running {t_run:.2f} s after it '
                  'stopped')
            assert owner.sent[kind] > 5
            assert t_hold < 1.0, (kind, t_hold)
            assert t_run < 2.0, (kind, t_run)
        faulty = {j: max(s[10] for s in live.record.status if s[1] == j)
                  for j in robot.module_neighbours(VICTIM)}
        assert all(f > 0 for f in faulty.values()), faulty
        assert {m[1] for m in live.record.motor} <= set(robot.active_modules)
    for name, p in live.col.procs.items():
        assert p.poll() is not None, f'{name} survived'


def test_killed_module_restarted_the_collective_runs_again(tmp_path):
    """SIGKILL module 4 during a teleoperated run: every other module holds within 1.5 s (its
    neighbours notice the silence after neighbour_timeout, 0.5 s, the others hear their abort
    markers; as tests/roller/test_roller_collective.py); start it
    again (a new process, new publisher GIDs): all twelve run again within 8 s of the restart
    (process start-up, discovery, the graph attributing the new publishers to module_4)."""
    from geometry_msgs.msg import Twist
    with LiveCollective('octahedron', tmp_path / 'run', child_env(), rtf=RTF) as live:
        robot = live.robot
        n = robot.n_modules
        live.wait_running()
        pub = live.teleop_publisher(TELEOP)
        _teleop(live, pub, 2.0)
        name = f'module_{VICTIM}'
        live.col.kill(name)
        t_kill = time.monotonic()
        others = n - 1
        assert live.spin(1.5 + KILL_STALL,
                         until=lambda: _held_others(live.record, n, t_kill, VICTIM) is not None)
        held = _held_others(live.record, n, t_kill, VICTIM)
        t_hold = max(held.values()) - t_kill
        assert live.col.poll() == {name: -9}
        spec = next(s for s in live.col.specs if s.name == name)
        live.col.start_process(spec)
        t_restart = time.monotonic()
        msg = Twist()
        msg.linear.x = 0.05
        ok = live.spin(30.0, until=lambda: (pub.publish(msg), _all_running_since(
            live.record, n, t_restart))[1] is not None)
        assert ok, [s[4] for s in live.record.status[-n:]]
        t_run = max(_all_running_since(live.record, n, t_restart).values()) - t_restart
        print(f'kill and restart of {name}: the other {others} held after {t_hold:.2f} s, all '
              f'{n} running {t_run:.2f} s after the restart')
        # plus the middleware stall after a SIGKILL that every participant of a host sometimes
        # shares (conftest.KILL_STALL)
        assert t_hold < 1.5 + KILL_STALL, t_hold
        assert t_run < 8.0, t_run
        states = _teleop(live, pub, 3.0)
        assert _violations(robot, states) == []
        assert np.ptp([s[2][TELEOP, 0] for s in states]) > 0.05      # it moves again
    for p in live.col.procs.values():
        assert p.poll() is not None


def _held_others(record, n, t, dead):
    first = {}
    for s in record.status:
        if s[0] > t and s[3] == 1 and s[1] != dead and s[1] not in first:
            first[s[1]] = s[0]
    return first if len(first) == n - 1 else None
