"""truss_bringup.analysis on a bag written from a known trajectory: every number of the summary is
checked against a closed form computed here from the same trajectory."""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import ROBOTS

pytestmark = pytest.mark.ros
rclpy = pytest.importorskip('rclpy')


def _stamp(msg, t):
    msg.header.stamp.sec = int(t)
    msg.header.stamp.nanosec = int(round((t - int(t)) * 1e9))


def _write_bag(path, robot, states, statuses, tips, admm=(), scale_last=None):
    from rclpy.serialization import serialize_message
    from truss_msgs.msg import AdmmExchange, ModuleStatus, TipEvent, TrussState
    from truss_kinematics.mass import center_of_mass
    from truss_bringup.bag import BagWriter
    from truss_util import topics

    with BagWriter(path) as bag:
        bag.add_topic(topics.fq(topics.TRUSS_STATE), 'truss_msgs/msg/TrussState')
        bag.add_topic(topics.fq(topics.TIP_EVENTS), 'truss_msgs/msg/TipEvent')
        for t, x, support in states:
            m = TrussState()
            _stamp(m, t)
            m.robot, m.dim = robot.name, robot.dim
            m.positions = x.reshape(-1).tolist()
            m.edges = robot.edges.reshape(-1).astype(int).tolist()
            L = np.linalg.norm(x[robot.edges[:, 0]] - x[robot.edges[:, 1]], axis=1)
            m.edge_lengths = L.tolist()
            m.tube_lengths = [tb.length for tb in robot.tubes]
            m.support = list(support)
            c = center_of_mass(x, robot)
            m.center_of_mass.x, m.center_of_mass.y, m.center_of_mass.z = map(float, c)
            bag.write(topics.fq(topics.TRUSS_STATE), int(t * 1e9), serialize_message(m))
        for t, old, new in tips:
            e = TipEvent()
            _stamp(e, t)
            e.old_support, e.new_support = old, new
            bag.write(topics.fq(topics.TIP_EVENTS), int(t * 1e9), serialize_message(e))
        for agent, t, cycle, state, reason, dis in statuses:
            topic = f'/{agent}/status'
            if topic not in bag.topics:
                bag.add_topic(topic, 'truss_msgs/msg/ModuleStatus')
            s = ModuleStatus()
            _stamp(s, t)
            s.agent, s.cycle, s.state, s.reason, s.disagreement = agent, cycle, state, reason, dis
            bag.write(topic, int(t * 1e9), serialize_message(s))
        for agent, cycle, phase, it, rp, *xv in admm:
            topic = f'/{agent}/admm'
            if topic not in bag.topics:
                bag.add_topic(topic, 'truss_msgs/msg/AdmmExchange')
            a = AdmmExchange()
            a.sender, a.cycle, a.phase, a.iteration, a.primal_residual = agent, cycle, phase, it, rp
            if xv:
                a.x = [float(v) for v in xv[0]]
            bag.write(topic, int(1e9 * cycle + it), serialize_message(a))


@pytest.fixture(scope='module')
def octa():
    from truss_kinematics.model import load_robot
    return load_robot(ROBOTS / 'octahedron.yaml')


def test_analyze_rigid_translation(octa, tmp_path):
    from truss_bringup.analysis import analyze_run, format_summary
    x0 = octa.x0
    T = 31
    states = [(0.5 * k, x0 + np.array([0.04 * k, 0.0, 0.0]), (0, 1, 2)) for k in range(T)]
    # a hold of module_2 in cycles 3..5, disagreement per cycle = max over agents
    rng = np.random.default_rng(3)
    dis = rng.uniform(1e-5, 1e-3, size=(10, 3))
    statuses = []
    for c in range(10):
        for a in range(3):
            hold = (a == 2 and 3 <= c <= 5)
            statuses.append((f'module_{a}', 0.1 * c, c, 1 if hold else 0,
                             'neighbour module_1 silent' if hold else '', float(dis[c, a])))
    admm = [('module_0', c, 1, i, 10.0 ** -i) for c in range(3) for i in range(6)]
    _write_bag(tmp_path / 'bag', octa, states, statuses, tips=[(5.0, [0, 1, 2], [1, 2, 3])],
               admm=admm)
    (tmp_path / 'run.json').write_text(json.dumps({'robot_file': str(ROBOTS / 'octahedron.yaml'),
                                                   'goal': [1.2, 0.0]}))
    s = analyze_run(tmp_path)
    # distance: rigid translation of 30 * 0.04 m in 15 s
    assert s['distance_m'] == pytest.approx(1.2, abs=1e-9)
    assert s['com_displacement'][0] == pytest.approx(1.2, abs=1e-9)
    assert s['sim_duration_s'] == pytest.approx(15.0)
    d = x0[:, None] - x0[None]
    bl = np.sqrt((d ** 2).sum(-1)).max()
    assert s['body_length_m'] == pytest.approx(bl)
    assert s['body_lengths_per_min'] == pytest.approx(1.2 / bl / 0.25)
    assert s['tips'] == 1
    # margins: rigid motion keeps every margin; lengths in closed form, ground = lowest z = 0
    L = np.linalg.norm(x0[octa.edges[:, 0]] - x0[octa.edges[:, 1]], axis=1)
    assert s['margins']['length_min']['margin'] == pytest.approx(L.min() - octa.limits.length_min)
    assert s['margins']['length_max']['margin'] == pytest.approx(octa.limits.length_max - L.max())
    # ground: lowest vertex not in contact is the top face, at the octahedron's height
    assert s['margins']['ground']['margin'] == pytest.approx(x0[3:, 2].min())
    # octahedron: two faces' angles are 60 deg, the square cross-sections' 90 deg -> min 60
    assert s['margins']['angle']['margin'] == pytest.approx(60.0 - octa.limits.angle_min_deg)
    assert s['margins']['tube_length']['margin'] == pytest.approx(0.0, abs=1e-12)
    assert s['violations'] == 0
    # ADMM disagreement per cycle = max over agents, then median / worst over cycles
    per_cycle = dis.max(axis=1)
    assert s['admm']['cycles'] == 10
    assert s['admm']['disagreement_median'] == pytest.approx(np.median(per_cycle))
    assert s['admm']['disagreement_worst'] == pytest.approx(per_cycle.max())
    assert s['holds'] == [{'agent': 'module_2', 'reason': 'neighbour module_1 silent',
                           't_start': pytest.approx(0.3), 't_end': pytest.approx(0.5),
                           'cycles': 3}]
    assert s['goal']['reached'] is True
    out = tmp_path / 'analysis'
    for name in ('com_path.png', 'constraints.png', 'admm.png', 'rollers.png', 'summary.json'):
        assert (out / name).stat().st_size > 1000, name
    on_disk = json.loads((out / 'summary.json').read_text())
    assert on_disk['distance_m'] == pytest.approx(1.2, abs=1e-9)
    text = format_summary(s)
    assert 'limit violations: 0' in text and 'module_2' in text and 'REACHED' in text


def test_analyze_detects_violation(octa, tmp_path):
    from truss_bringup.analysis import analyze_run
    x0 = octa.x0
    c = x0.mean(axis=0) * np.array([1, 1, 0])
    big = (x0 - c) * 2.6 + c          # edges 2.6 * 1.1333 = 2.947 m > length_max 2.84 m
    states = [(0.0, x0, (0, 1, 2)), (1.0, big, (0, 1, 2))]
    _write_bag(tmp_path / 'bag', octa, states, [], [])
    s = analyze_run(tmp_path, robot=str(ROBOTS / 'octahedron.yaml'), goal=[5.0, 0.0])
    L = np.linalg.norm(big[octa.edges[:, 0]] - big[octa.edges[:, 1]], axis=1)
    assert s['margins']['length_max']['margin'] == pytest.approx(octa.limits.length_max - L.max())
    assert s['margins']['length_max']['t'] == pytest.approx(1.0)
    kinds = {v['constraint'] for v in s['violation_list']}
    assert 'length_max' in kinds and 'tube_length' in kinds   # tubes 2.6x too long as well
    assert s['violations'] >= 2
    by = s['violations_by_limit']
    assert by['length_max']['states'] == 1 and by['length_max']['t_first'] == pytest.approx(1.0)
    assert by['length_max']['worst_margin'] == pytest.approx(octa.limits.length_max - L.max())
    assert s['goal']['reached'] is False


def test_analyze_rejects_bad_input(octa, tmp_path):
    from truss_bringup.analysis import analyze_run
    from truss_bringup.bag import BagError
    with pytest.raises(BagError, match='not a rosbag2 bag'):
        analyze_run(tmp_path)
    _write_bag(tmp_path / 'bag', octa, [], [], [])
    with pytest.raises(BagError, match='no /truss/state messages'):
        analyze_run(tmp_path, robot=str(ROBOTS / 'octahedron.yaml'))
    k5 = tmp_path / 'k5'
    _write_bag(k5 / 'bag', octa, [(0.0, octa.x0, (0, 1, 2))], [], [])
    with pytest.raises(BagError, match='6 vertices in 3D but robot'):
        analyze_run(k5, robot=str(ROBOTS / 'k5.yaml'))


def test_exchange_disagreement_closed_form(octa, tmp_path):
    """Disagreement from the recorded exchange: per cycle, max over physical-neighbour module
    pairs of the inf-norm difference of their last-iteration x (earlier iterations ignored)."""
    from truss_bringup.analysis import analyze_run
    rng = np.random.default_rng(11)
    n_mod = octa.n_modules
    admm, expected = [], []
    for c in range(4):
        final = rng.normal(size=(n_mod, 18)) * 10.0 ** -(c + 2)
        for mid in range(n_mod):
            admm.append((f'module_{mid}', c, 1, 0, 1.0, rng.normal(size=18)))   # early, ignored
            admm.append((f'module_{mid}', c, 1, 7, 1e-3, final[mid]))
        worst = max(np.abs(final[i] - final[j]).max()
                    for i in range(n_mod) for j in octa.module_neighbours(i))
        expected.append(worst)
    _write_bag(tmp_path / 'bag', octa, [(0.0, octa.x0, (0, 1, 2))], [], [], admm=admm)
    s = analyze_run(tmp_path, robot=str(ROBOTS / 'octahedron.yaml'))
    assert s['admm']['exchange_cycles'] == 4
    assert s['admm']['exchange_disagreement_worst'] == pytest.approx(max(expected))
    assert s['admm']['exchange_disagreement_median'] == pytest.approx(np.median(expected))


def test_state_coverage_closed_form():
    """Recorded / published states, with the sim publishing every k-th step."""
    from truss_bringup.analysis.consensus import _coverage
    assert _coverage(np.arange(0, 1000, 2)) == 1.0
    assert _coverage(np.arange(5, 500, 5)) == 1.0
    lost = np.r_[np.arange(0, 100, 2), np.arange(120, 200, 2)]   # steps 100..118 lost: 10 states
    assert _coverage(lost) == pytest.approx(90 / 100)
    assert _coverage(np.array([7])) == 1.0 and _coverage(np.array([], dtype=int)) is None
