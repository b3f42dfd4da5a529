"""truss_bringup.rerun_log: a run's bag becomes a valid .rrd holding every entity, one row per
recorded message, written in one chunk per entity, with the default blueprint; checked with the
rerun CLI (``rerun rrd verify`` / ``rerun rrd print`` / ``rerun rrd stats``)."""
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


_CHUNK_RE = r'with (\d+) rows .*? - (/\S+) - data columns: \[([^\]]*)\]'
#: Entities of the blueprint store and the recording's properties (not data).
_NOT_DATA = ('/view', '/container', '/viewport', '/time_panel', '/blueprint_panel',
             '/selection_panel', '/__properties')


def _rrd(*args, rrd) -> str:
    exe, env = _rerun_cli()
    return subprocess.run([exe, 'rrd', *args, str(rrd)], env=env, capture_output=True,
                          text=True, timeout=120, check=True).stdout


def _rows_per_entity(rrd) -> Counter:
    rows: Counter = Counter()
    for m in re.finditer(_CHUNK_RE, _rrd('print', rrd=rrd)):
        rows[m.group(2)] += int(m.group(1))
    return rows


def _data_chunks_per_entity(rrd) -> Counter:
    chunks: Counter = Counter()
    for m in re.finditer(_CHUNK_RE, _rrd('print', rrd=rrd)):
        if not m.group(2).startswith(_NOT_DATA):
            chunks[m.group(2)] += 1
    return chunks


def _optimization_check(rrd) -> tuple[int, int, str]:
    """``rerun rrd stats``' chunk analysis of the recording: (lower bound, effective, text)."""
    out = _rrd('stats', rrd=rrd)
    text = out[out.index('Optimization check'):]
    number = r'([\d\s\u00a0\u202f]+) chunks'
    bound, effective = (int(re.sub(r'\D', '', re.search(label + number, text).group(1)))
                        for label in (r'theoretical lower bound:', r'effective:'))
    return bound, effective, text


def _short_run(tmp_path, T=12):
    """A short recorded run (bag + run.json): T states, a tip, a hold, ADMM exchanges."""
    from test_demo_analyze import _write_bag
    from truss_kinematics.model import load_robot

    octa = load_robot(ROBOTS / 'octahedron.yaml')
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
    return tmp_path


def test_bag_to_rrd(tmp_path):
    from truss_bringup.rerun_log import bag_to_rrd

    T = 12
    out = bag_to_rrd(_short_run(tmp_path, T))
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


def test_bag_to_rrd_one_chunk_per_entity(tmp_path, monkeypatch):
    """Each entity's series is sent as columns: one chunk per entity even with an SDK batcher
    that flushes after every row (what converting a long run amounts to: it flushes every few
    milliseconds of wall time), and ``rerun rrd stats`` finds no chunk left to merge."""
    from truss_bringup.rerun_log import bag_to_rrd

    monkeypatch.setenv('RERUN_FLUSH_NUM_ROWS', '1')
    out = bag_to_rrd(_short_run(tmp_path))
    _rrd('verify', rrd=out)
    chunks = _data_chunks_per_entity(out)
    assert len(chunks) >= 40 and set(chunks.values()) == {1}, chunks
    bound, effective, text = _optimization_check(out)
    assert effective == bound <= len(chunks), text
    assert 'unoptimized' not in text, text
    # the same through rerun's reader: every temporal data chunk holds its entity's whole series
    from rerun.chunk import RrdReader
    rows = _rows_per_entity(out)
    temporal = [c for c in RrdReader(str(out)).stream() if not c.is_static]
    assert len(temporal) == effective
    assert all(c.num_rows == rows[c.entity_path] for c in temporal)


def test_rrd_blueprint_frames_and_follows_the_robot(tmp_path):
    """The recording carries the default blueprint: a 3D view whose eye starts beside the robot
    and tracks the truss, time series of the margins and the ADMM disagreement, the event log,
    the time panel on sim_time; vertex and module labels are drawn only when asked for."""
    from rerun.chunk import RrdReader
    from truss_bringup.rerun_log import TRACKED_ENTITY, bag_to_rrd

    out = bag_to_rrd(_short_run(tmp_path))
    reader = RrdReader(str(out))
    assert len(reader.blueprints()) == 1
    blueprint = {}
    for chunk in reader.stream(store=reader.blueprints()[0]):
        batch = chunk.to_record_batch()
        blueprint[chunk.entity_path] = {n: batch.column(n).to_pylist()[-1]
                                        for n in batch.schema.names if ':' in n}
    views = {v['ViewBlueprint:space_origin'][0]: v['ViewBlueprint:class_identifier'][0]
             for v in blueprint.values() if 'ViewBlueprint:class_identifier' in v}
    assert views == {'/world': '3D', '/margins': 'TimeSeries', '/admm/disagreement': 'TimeSeries',
                     '/admm/neighbour_diff': 'TimeSeries', '/events': 'TextLog'}
    assert blueprint['/time_panel']['TimePanelBlueprint:timeline'] == ['sim_time']
    (eye,) = [v for e, v in blueprint.items() if e.endswith('/EyeControls3D')]
    assert eye['EyeControls3D:tracking_entity'] == [TRACKED_ENTITY]
    # the eye starts at a few robot radii from the first recorded state, above it
    from truss_kinematics.model import load_robot
    x0 = load_robot(ROBOTS / 'octahedron.yaml').x0
    position = np.array(eye['EyeControls3D:position'][0])
    target = np.array(eye['EyeControls3D:look_target'][0])
    radius = 0.5 * np.linalg.norm(np.ptp(x0, axis=0))
    assert np.allclose(target, 0.5 * (x0.min(axis=0) + x0.max(axis=0)), atol=1e-5)
    assert 2.0 * radius < np.linalg.norm(position - target) < 5.0 * radius
    assert position[2] > target[2]
    # labels: in the data, not drawn by default
    shown = {c.entity_path: c.to_record_batch().column('Points3D:show_labels').to_pylist()
             for c in reader.stream()
             if c.entity_path in ('/world/truss/vertices', '/world/truss/modules')}
    assert len(shown) == 2 and all(v == [[False]] * 12 for v in shown.values()), shown
    out = bag_to_rrd(tmp_path, out=tmp_path / 'labels.rrd', labels=True)
    shown = [c.to_record_batch().column('Points3D:show_labels').to_pylist()
             for c in RrdReader(str(out)).stream() if c.entity_path == '/world/truss/vertices']
    assert shown == [[[True]] * 12]


def test_eye_pose_looks_across_the_heading():
    """The eye starts behind-right of the heading and above the robot's bounding box centre, so
    the robot crosses the view from left to right."""
    from truss_bringup.rerun_log import eye_pose

    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    for heading in ([1.0, 0.0], [0.0, 2.0], [-1.0, 1.0]):
        position, target = eye_pose(x, heading, distance=3.0)
        u = np.r_[heading, 0.0] / np.linalg.norm(heading)
        offset = position - target
        assert np.allclose(target, [0.5, 0.5, 0.5])
        assert np.isclose(np.linalg.norm(offset), 3.0 * 0.5 * np.sqrt(3.0))
        assert offset[2] > 0 and offset @ u < 0                  # above, behind
        assert np.cross(u, offset)[2] < 0                          # right of the heading
        right = np.cross(-offset, [0.0, 0.0, 1.0])                 # the view's right
        assert right @ u > 0


def test_column_buffer_sorts_splits_and_checks_rows(tmp_path):
    """Rows come out sorted by their first timeline, in equal row ranges of about chunk_bytes,
    with batches of any length; a row with other fields than the entity's first is refused."""
    import rerun as rr
    from rerun.chunk import RrdReader
    from truss_bringup.rerun_columns import ColumnBuffer

    rec = rr.RecordingStream('trussbot_test', recording_id='columns')
    rr.set_sinks(rr.FileSink(str(tmp_path / 'c.rrd')), recording=rec)
    buf = ColumnBuffer(rec, chunk_bytes=2_000)
    rng = np.random.default_rng(0)
    times = rng.permutation(100) * 0.1
    for k, t in enumerate(times):
        buf.add('pts', rr.Points3D, (('sim_time', 'duration', t), ('it', 'sequence', k)),
                {'positions': rng.normal(size=(1 + k % 3, 3)), 'radii': 0.1})
        buf.add('s', rr.Scalars, (('sim_time', 'duration', t),), {'scalars': float(k)})
    with pytest.raises(ValueError, match='same archetype, fields'):
        buf.add('s', rr.Scalars, (('sim_time', 'duration', 0.0),), {'scalars': 1.0, 'x': 2})
    assert len(buf) == 200
    buf.send()
    rec.disconnect()                                   # closes the file
    assert len(buf) == 0
    chunks = [c for c in RrdReader(str(tmp_path / 'c.rrd')).stream() if not c.is_static]
    pts = [c for c in chunks if c.entity_path == '/pts']
    assert len(pts) > 1 and sum(c.num_rows for c in pts) == 100
    assert [c.num_rows for c in chunks if c.entity_path == '/s'] == [100]
    (s,) = [c.to_record_batch() for c in chunks if c.entity_path == '/s']
    order = np.argsort(times, kind='stable')
    assert [v[0] for v in s.column('Scalars:scalars').to_pylist()] == [float(k) for k in order]
    n_points = sum(len(p) for c in pts
                   for p in c.to_record_batch().column('Points3D:positions').to_pylist())
    assert n_points == sum(1 + k % 3 for k in range(100))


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
