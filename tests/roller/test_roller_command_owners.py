"""Only the planner commands a collective (truss_sim + one roller_node process per module): a
stranger's planner/task and planner/gait are dropped and counted, the same commands from the node
named truss_planner are obeyed. Child processes through truss_bringup.bringup.Collective."""
import os
import time

import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

rclpy = pytest.importorskip('rclpy')

from conftest import child_env  # noqa: E402
from roller_testkit import LiveCollective, hold_gait  # noqa: E402

RTF = float(os.environ.get('ROLLER_TEST_RTF', '0.4'))
V_COM = 0.02 * np.array([np.cos(np.pi / 6), -np.sin(np.pi / 6)])   # towards support edge 0-1
WINDOW = 4.0        # [s of sim time] planner and stranger both commanding
GAIT_NAME = 'stranger_gait'


def _task(kind, value, stamp, seq):
    from truss_msgs.msg import TaskCommand
    from roller_node.conversions import sec_to_time
    m = TaskCommand()
    m.header.stamp = sec_to_time(stamp)
    m.header.frame_id = 'world'
    m.sequence = seq
    m.kind = kind
    m.target = -1
    m.value.x, m.value.y = float(value[0]), float(value[1])
    return m


def _dropped(record, n, since):
    """Per module, the largest dropped_foreign of its statuses after wall time ``since``."""
    out = {}
    for s in record.status:
        if s[0] > since:
            out[s[1]] = max(out.get(s[1], 0), s[9])
    return out if len(out) == n else None


def test_a_stranger_cannot_command_the_collective_the_planner_can(tmp_path):
    """While the planner node (``truss_planner``, the default ``command_publishers``) commands a
    centre-of-mass velocity of 0.02 m/s towards support edge 0-1 for 4 s of sim time (every 1 s
    wall), a stranger node ``intruder`` answers each command at once with a newer sequence
    number: the opposite velocity and a planner HOLD in turn, and publishes a gait schedule
    three times. The collective behaves as if the stranger were absent: the centre of mass
    moves at the planner's velocity (each component within 30 % + 0.003 m/s over the last 60 %
    of the window, as tests/roller/test_roller_collective.py), no module ever holds for a
    planner hold, none accepts the stranger's gait; every module drops exactly the stranger's
    messages (ModuleStatus.dropped_foreign, from its value before the window) and logs them
    naming the topic and the node /intruder. Then the planner node sends a HOLD and the
    stranger's last gait message, unchanged: every module holds for a planner hold and accepts
    the gait."""
    from rclpy.node import Node
    from truss_msgs.msg import GaitSchedule, TaskCommand
    from truss_util import qos, topics
    with LiveCollective('octahedron', tmp_path / 'run', child_env(), rtf=RTF) as live:
        robot = live.robot
        n = robot.n_modules
        live.wait_running()
        stranger = Node('intruder', context=live.ctx)
        pubs = {who: (node.create_publisher(TaskCommand, topics.PLANNER_TASK, qos.QOS_COMMAND),
                      node.create_publisher(GaitSchedule, topics.PLANNER_GAIT, qos.QOS_EVENTS))
                for who, node in (('planner', live.planner), ('stranger', stranger))}
        assert live.spin(20.0, until=lambda: all(p.get_subscription_count() >= n
                                                 for pair in pubs.values() for p in pair))
        live.spin(1.0)
        t_first = time.monotonic()
        base = _dropped(live.record, n, t_first - 1.0)
        assert base is not None
        n0 = len(live.record.state)
        t0 = live.t_sim
        seq, sent, last, k = 0, 0, -10.0, 0
        gait = None
        while live.t_sim - t0 < WINDOW:
            if time.monotonic() - last > 1.0:
                last = time.monotonic()
                seq += 2
                pubs['planner'][0].publish(_task(TaskCommand.KIND_COM_VELOCITY, V_COM,
                                                 live.t_sim, seq))
                if k % 2 == 0:
                    bad = _task(TaskCommand.KIND_COM_VELOCITY, -V_COM, live.t_sim, seq + 1)
                else:
                    bad = _task(TaskCommand.KIND_HOLD, (0.0, 0.0), live.t_sim, seq + 1)
                pubs['stranger'][0].publish(bad)
                sent += 1
                if k < 3:
                    gait = hold_gait(robot, live.record.state[-1][2], live.t_sim, k + 1, GAIT_NAME)
                    pubs['stranger'][1].publish(gait)
                    sent += 1
                k += 1
            live.spin(0.05)
        t_last = time.monotonic()
        states = live.record.state[n0:]
        t = np.array([s[1] for s in states])
        com = np.array([s[6] for s in states])
        late = t >= t[0] + 0.4 * (t[-1] - t[0])
        vx = np.polyfit(t[late], com[late, 0], 1)[0]
        vy = np.polyfit(t[late], com[late, 1], 1)[0]
        print(f'planner {V_COM} m/s and a stranger: centre of mass at ({vx:+.4f}, {vy:+.4f}) '
              f'm/s; stranger sent {sent} messages')
        assert abs(vx - V_COM[0]) < 0.3 * abs(V_COM[0]) + 0.003, (vx, V_COM)
        assert abs(vy - V_COM[1]) < 0.3 * abs(V_COM[1]) + 0.003, (vy, V_COM)
        window = [s for s in live.record.status if t_first < s[0] < t_last]
        assert window and not [s for s in window if 'planner hold' in s[4]]
        # every module counts exactly the stranger's messages
        def counted():
            d = _dropped(live.record, n, t_last)
            return d is not None and all(d[j] - base[j] >= sent for j in d)
        assert live.spin(10.0, until=counted), (sent, base, _dropped(live.record, n, t_last))
        dropped = {j: d - base[j] for j, d in _dropped(live.record, n, t_last).items()}
        print(f'dropped_foreign per module: {dropped}')
        assert dropped == {j: sent for j in range(n)}, dropped
        for j in range(n):
            log = (live.col.run_dir / f'module_{j}.log').read_text()
            for tp in (topics.PLANNER_TASK, topics.PLANNER_GAIT):
                assert (f'dropped a message on /{tp} from publisher' in log
                        and '(node /intruder), which the ROS graph does not attribute to '
                            '/truss_planner (parameter command_publishers)' in log), (j, tp)
            assert f'gait {GAIT_NAME!r} accepted' not in log, j
        # the same commands from the planner node are obeyed
        t_on = time.monotonic()
        seq += 2
        pubs['planner'][0].publish(_task(TaskCommand.KIND_HOLD, (0.0, 0.0), live.t_sim, seq))
        pubs['planner'][1].publish(gait)
        holding = set()

        def obeyed():
            holding.update(s[1] for s in live.record.status
                           if s[0] > t_on and s[3] == 1 and 'planner hold' in s[4])
            return len(holding) == n and all(
                f'gait {GAIT_NAME!r} accepted (sequence {gait.sequence}' in
                (live.col.run_dir / f'module_{j}.log').read_text() for j in range(n))
        assert live.spin(15.0, until=obeyed), (sorted(holding), live.record.status[-n:])
    for name, p in live.col.procs.items():
        assert p.poll() is not None, f'{name} survived'
