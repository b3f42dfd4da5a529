"""truss_bringup.rerun_log: a run's bag becomes a valid .rrd holding every entity, one row per
recorded message; checked with the rerun CLI (``rerun rrd verify`` / ``rerun rrd print``)."""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from collections import Counter

import numpy as np
import pytest

from conftest import ROBOTS, spin_until

pytestmark = pytest.mark.ros
rclpy = pytest.importorskip('rclpy')


def _rerun_cli():
    exe = shutil.which('rerun')
    if exe is None:
        pytest.skip('rerun CLI not on PATH')
    env = dict(os.environ, RERUN_ANALYTICS='0')
    return exe, env


def _rows_per_entity(rrd) -> Counter:
    exe, env = _rerun_cli()
    out = subprocess.run([exe, 'rrd', 'print', str(rrd)], env=env, capture_output=True,
                         text=True, timeout=120, check=True).stdout
    rows: Counter = Counter()
    for m in re.finditer(r'with (\d+) rows .*? - (/\S+) - data columns', out):
        rows[m.group(2)] += int(m.group(1))
    return rows


def test_bag_to_rrd(tmp_path):
    from test_demo_analyze import _write_bag
    from truss_kinematics.model import load_robot
    from truss_bringup.rerun_log import bag_to_rrd

    octa = load_robot(ROBOTS / 'octahedron.yaml')
    T = 12
    states = [(0.25 * k, octa.x0 + np.array([0.05 * k, 0.01 * k, 0.0]),
               (0, 1, 2) if k < 6 else (1, 2, 3)) for k in range(T)]
    statuses = [(f'module_{a}', 0.1 * c, c, 1 if (a == 4 and c == 2) else 0,
                 'stale measurement' if (a == 4 and c == 2) else '', 1e-4) for c in range(5)
                for a in range(12)]
    # module_0 and its neighbour module_1 exchange iterates; diff = 10^-i in one coordinate
    admm = [(a, c, 1, i, 10.0 ** -i, np.r_[np.zeros(17), (10.0 ** -i) * (a == 'module_1')])
            for c in range(2) for i in range(4) for a in ('module_0', 'module_1')]
    _write_bag(tmp_path / 'bag', octa, states, statuses, tips=[(1.5, [0, 1, 2], [1, 2, 3])],
               admm=admm)
    (tmp_path / 'run.json').write_text(json.dumps({'robot_file': str(ROBOTS / 'octahedron.yaml'),
                                                   'goal': [2.0, 0.0]}))
    out = bag_to_rrd(tmp_path)
    assert out == tmp_path / 'recording.rrd' and out.stat().st_size > 10_000
    exe, env = _rerun_cli()
    subprocess.run([exe, 'rrd', 'verify', str(out)], env=env, check=True, timeout=120,
                   capture_output=True)
    rows = _rows_per_entity(out)
    for entity in ('/world/truss/edges', '/world/truss/vertices', '/world/truss/modules',
                   '/world/com'):
        assert rows[entity] == T, (entity, rows)
    for kind in ('length_min', 'length_max', 'collision', 'angle', 'rigidity', 'ground'):
        assert rows[f'/margins/{kind}'] == T, kind
    assert rows['/world/support'] == 2            # logged when the support changes
    assert rows['/world/goal'] == 1 and rows['/world/grid'] == 1
    assert rows['/world/com_trail'] >= 2
    for a in range(12):
        assert rows[f'/admm/disagreement/module_{a}'] == 5
    assert rows['/admm/residual/control/module_0'] == 8
    # module_0 published first: no neighbour iterate yet; module_1 sees module_0's of each round
    assert rows['/admm/neighbour_diff/control/module_1'] == 8
    assert rows['/admm/neighbour_diff/control/module_0'] == 0
    assert rows['/events'] == 1 + 2                # one tip, one hold, one resume


def test_live_viewer_node_logs_published_state(ros_context, tmp_path):
    """The live node (sink = .rrd file here; spawn/serve need a display/port) logs what the
    simulator topics carry."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from truss_msgs.msg import ModuleStatus, TrussState
    from truss_kinematics.model import load_robot
    from truss_kinematics.mass import center_of_mass
    from truss_util import qos, topics
    from truss_bringup.rerun_node import RerunViewerNode

    octa = load_robot(ROBOTS / 'octahedron.yaml')
    rrd = tmp_path / 'live.rrd'
    viewer = RerunViewerNode(context=ros_context, parameter_overrides=[
        Parameter('robot', value=str(ROBOTS / 'octahedron.yaml')),
        Parameter('sink', value=str(rrd))])
    pub_node = Node('live_pub', context=ros_context)
    pub = pub_node.create_publisher(TrussState, topics.TRUSS_STATE, qos.QOS_STATE)
    spub = pub_node.create_publisher(ModuleStatus, topics.module_topic(5, 'status'),
                                     qos.QOS_STATUS)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(viewer)
    ex.add_node(pub_node)
    received = []
    orig = viewer.logger.on_message
    viewer.logger.on_message = lambda t, m: (received.append(t), orig(t, m))
    try:
        assert spin_until(ex, lambda: pub.get_subscription_count() > 0
                          and spub.get_subscription_count() > 0, 20.0)
        for k in range(5):
            m = TrussState()
            m.header.stamp.sec = k
            m.robot, m.dim = 'octahedron', 3
            x = octa.x0 + [0.1 * k, 0.0, 0.0]
            m.positions = x.reshape(-1).tolist()
            m.support = [0, 1, 2]
            c = center_of_mass(x, octa)
            m.center_of_mass.x, m.center_of_mass.y, m.center_of_mass.z = map(float, c)
            pub.publish(m)
            s = ModuleStatus()
            s.agent, s.cycle, s.disagreement = 'module_5', k, 1e-4
            spub.publish(s)
        assert spin_until(ex, lambda: len(received) == 10, 10.0), received
    finally:
        viewer.destroy_node()
        pub_node.destroy_node()
        ex.shutdown(timeout_sec=1.0)
    rows = _rows_per_entity(rrd)
    assert rows['/world/com'] == 5 and rows['/world/truss/edges'] == 5
    assert rows['/admm/disagreement/module_5'] == 5


def test_bag_to_rrd_with_precomputed_margins(tmp_path):
    """The demo passes the analyser's margin history instead of recomputing it: same rows."""
    from test_demo_analyze import _write_bag
    from truss_kinematics.model import load_robot
    from truss_bringup.analysis import analyze_run
    from truss_bringup.rerun_log import bag_to_rrd
    octa = load_robot(ROBOTS / 'octahedron.yaml')
    T = 9
    states = [(0.5 * k, octa.x0 + np.array([0.03 * k, 0.0, 0.0]), (0, 1, 2)) for k in range(T)]
    _write_bag(tmp_path / 'bag', octa, states, [], [])
    s = analyze_run(tmp_path, robot=str(ROBOTS / 'octahedron.yaml'), plots=False)
    out = bag_to_rrd(tmp_path, robot=str(ROBOTS / 'octahedron.yaml'),
                     margin_history=s['_history'])
    rows = _rows_per_entity(out)
    for kind in ('length_min', 'length_max', 'collision', 'angle', 'rigidity', 'ground',
                 'tube_length'):
        assert rows[f'/margins/{kind}'] == T, (kind, rows)
    assert rows['/world/com'] == T
