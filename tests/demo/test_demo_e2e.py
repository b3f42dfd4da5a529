"""CI's short version of the demo: the collective (sim + 12 module nodes packed into one process
per core + planner + recorder)
rolls a couple of times; the analyser runs on its bag. Asserts on the bag's topic list and message
counts, a non-trivial centre-of-mass displacement in the roll direction, and zero limit violations
computed from the recorded true state (independently of the analyser, with truss_kinematics)."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import REPO_ROOT, ROBOTS, child_env
from truss_util.topics import fq  # the names of a collective at the root namespace

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROLLS = int(os.environ.get('TRUSSBOT_DEMO_ROLLS', '2'))
SIM_TIME = float(os.environ.get('TRUSSBOT_DEMO_SIM_TIME', '240'))


def _need(pkg, exe):
    path = REPO_ROOT / 'install' / pkg / 'lib' / pkg / exe
    if not path.exists():
        pytest.skip(f'{pkg}/{exe} is not built yet ({path})')


@pytest.fixture(scope='module')
def demo_run(tmp_path_factory):
    # without truss_planner/planner_node the demo falls back to mode 'com' (it says so)
    for pkg, exe in (('truss_sim', 'truss_sim'), ('truss_bringup', 'recorder'),
                     ('roller_node', 'roller_node')):
        _need(pkg, exe)
    run = tmp_path_factory.mktemp('demo') / 'run'
    cmd = [sys.executable, '-m', 'truss_bringup.demo', '--rolls', str(ROLLS), '--sim-time',
           str(SIM_TIME), '--run-dir', str(run)]
    proc = subprocess.run(cmd, env=child_env(MPLBACKEND='Agg'), cwd=str(REPO_ROOT),
                          capture_output=True, text=True, timeout=1800)
    return run, proc


def test_demo_exits_ok_and_prints_summary(demo_run):
    run, proc = demo_run
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-6000:]
    for needle in ('distance travelled', 'body lengths/min', 'tips:', 'smallest margin',
                   'ADMM disagreement', 'holds:', 'limit violations: 0', 'demo: OK'):
        assert needle in out, needle
    for path in ('bag/metadata.yaml', 'recording.rrd', 'analysis/summary.json',
                 'analysis/com_path.png', 'analysis/constraints.png', 'analysis/admm.png',
                 'analysis/rollers.png', 'run.json'):
        assert (run / path).is_file(), path


def test_bag_topics_and_counts(demo_run):
    from truss_kinematics.model import load_robot
    from truss_util import topics
    from truss_bringup.bag import bag_topics
    run, proc = demo_run
    # the demo ran to its end (0: success, 1: goal/limits/rolls failed, judged in the tests);
    # 2 would be a start-up failure
    assert proc.returncode in (0, 1) and (run / 'analysis' / 'summary.json').is_file(), \
        (proc.stdout + proc.stderr)[-4000:]
    robot = load_robot(ROBOTS / 'octahedron.yaml')
    info = bag_topics(run)
    expected = {topics.CLOCK: 'rosgraph_msgs/msg/Clock',
                fq(topics.TRUSS_STATE): 'truss_msgs/msg/TrussState',
                fq(topics.JOINT_STATES): 'sensor_msgs/msg/JointState',
                fq(topics.TIP_EVENTS): 'truss_msgs/msg/TipEvent'}
    for m in robot.modules:
        expected[fq(topics.module_topic(m.id, 'measurement'))] = 'truss_msgs/msg/ModuleMeasurement'
        expected[fq(topics.module_topic(m.id, 'status'))] = 'truss_msgs/msg/ModuleStatus'
        expected[fq(topics.module_topic(m.id, 'admm'))] = 'truss_msgs/msg/AdmmExchange'
        if not m.passive:
            expected[fq(topics.module_topic(m.id, 'motor_cmd'))] = 'truss_msgs/msg/MotorCommand'
    for topic, msgtype in expected.items():
        assert topic in info, f'{topic} not recorded; bag has {sorted(info)}'
        assert info[topic].msgtype == msgtype, topic
        assert info[topic].count > 0, topic
    assert fq(topics.PLANNER_GAIT) in info or fq(topics.PLANNER_TASK) in info
    # the sim publishes state and joint states together, and every module is measured
    n_state = info[fq(topics.TRUSS_STATE)].count
    assert n_state > 100
    assert abs(info[fq(topics.JOINT_STATES)].count - n_state) <= 0.05 * n_state + 5
    # the recorder kept up: the recorded true states cover the sim steps they span
    summary = json.loads((run / 'analysis' / 'summary.json').read_text())
    assert summary['state_coverage'] > 0.95, summary['state_coverage']
    # the mcap library sees the same channels and counts as the rosbags reader
    from mcap.reader import make_reader
    with open(next((run / 'bag').glob('*.mcap')), 'rb') as f:
        sm = make_reader(f).get_summary()
    mc = {ch.topic: sm.statistics.channel_message_counts.get(cid, 0)
          for cid, ch in sm.channels.items()}
    assert mc == {t: i.count for t, i in bag_topics(run, engine='rosbags').items()}
    assert all(sc.encoding == 'ros2msg' for sc in sm.schemas.values())
    statuses = [info[fq(topics.module_topic(m.id, 'status'))].count for m in robot.modules]
    assert min(statuses) > 0.5 * max(statuses)   # every module ran its control cycle


def test_roll_displacement_and_no_violation_from_true_state(demo_run):
    from truss_kinematics.constraints import constraints
    from truss_kinematics.mass import center_of_mass
    from truss_kinematics.model import load_robot
    from truss_util import topics
    from truss_bringup.bag import read_messages
    run, proc = demo_run
    # the demo ran to its end (0: success, 1: goal/limits/rolls failed, judged in the tests);
    # 2 would be a start-up failure
    assert proc.returncode in (0, 1) and (run / 'analysis' / 'summary.json').is_file(), \
        (proc.stdout + proc.stderr)[-4000:]
    robot = load_robot(ROBOTS / 'octahedron.yaml')
    goal = np.array(json.loads((run / 'run.json').read_text())['goal'][:2])
    xs = []
    worst = -np.inf
    for bm in read_messages(run / 'bag', [fq(topics.TRUSS_STATE)]):
        x = np.asarray(bm.msg.positions).reshape(-1, 3)
        xs.append(x)
        cs = constraints(robot, x, jacobian=False)
        feet = set(int(v) for v in bm.msg.support)
        g = cs.g.copy()
        worst = max(worst, float(g.max()))
        # tubes keep their length: sum of each tube's edge lengths
        L = np.linalg.norm(x[robot.edges[:, 0]] - x[robot.edges[:, 1]], axis=1)
        for tube in robot.tubes:
            assert abs(L[list(tube.edge_ids)].sum() - tube.length) < 1e-6
        assert feet, 'empty support'
    tips = sum(1 for _ in read_messages(run / 'bag', [fq(topics.TIP_EVENTS)]))
    assert tips >= ROLLS, f'{tips} tip events recorded, {ROLLS} rolls asked for'
    assert worst <= 1e-6, f'a feasibility constraint was violated: max g = {worst}'
    c0 = center_of_mass(xs[0], robot)[:2]
    c1 = center_of_mass(xs[-1], robot)[:2]
    direction = (goal - c0) / np.linalg.norm(goal - c0)
    progress = float((c1 - c0) @ direction)
    # one roll of the octahedron moves the centre of mass by about a third of an edge or more
    edge = float(np.median(np.linalg.norm(robot.x0[robot.edges[:, 0]] -
                                          robot.x0[robot.edges[:, 1]], axis=1)))
    assert progress > 0.3 * edge * ROLLS, (progress, c0, c1)
    summary = json.loads((run / 'analysis' / 'summary.json').read_text())
    assert summary['violations'] == 0
    assert summary['tips'] >= ROLLS
    assert summary['distance_m'] == pytest.approx(float(np.linalg.norm(
        [summary['com_displacement'][0], summary['com_displacement'][1]])))
