"""The recorder killed with SIGKILL mid-run (a crash, a power loss): its bag is recovered and
read with an indexed reader, and every message older than one second before the kill is there.

Real processes: the simulator ``truss_sim`` (octahedron, publishing its true state at 20 Hz) and
the installed ``recorder``, both children of a :class:`truss_bringup.bringup.Collective`; this
test's own subscriber receives the same reliable topics and is the independent record of what was
published. Then ``trussbot analyze`` (the analysis command line) analyses the recovered bag and
says it was cut short.
"""
from __future__ import annotations

import json
import signal
import time

import pytest

from conftest import child_env, spin_until

pytestmark = pytest.mark.ros
rclpy = pytest.importorskip('rclpy')

RUN_AFTER_MATCH = 4.0     # wall seconds of recording before the kill
SETTLE = 0.5              # wall seconds for the recorder's subscription to match the publisher


def test_sigkilled_recorder_leaves_a_recoverable_bag(ros_context, tmp_path, capsys):
    from mcap.reader import make_reader
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from truss_msgs.msg import TrussState
    from truss_bringup.analysis.run import main as analyze_main
    from truss_bringup.bag import schema_store, deserialize_cdr
    from truss_bringup.bag_recover import recover_bag
    from truss_bringup.bringup import Collective, ProcessSpec
    from truss_util import qos, topics
    from truss_util.data import params_file

    run = tmp_path / 'run'
    recorder = ProcessSpec.ros('truss_bringup', 'recorder', 'recorder',
                               params={'output': str(run / 'bag'), 'use_sim_time': True},
                               params_files=[params_file('truss_bringup', 'recorder')])
    col = Collective('octahedron', run_dir=run / 'logs', modules=[], env=child_env(),
                     sim_params={'state_every': 1}, extra=[recorder])
    state_topic, joint_topic = topics.fq(topics.TRUSS_STATE), topics.fq(topics.JOINT_STATES)
    node = Node('kill_test_listener', context=ros_context)
    got: dict[str, list[tuple[float, object]]] = {state_topic: [], joint_topic: []}
    node.create_subscription(TrussState, state_topic,
                             lambda m: got[state_topic].append((time.time(), m.step)),
                             qos.QOS_STATE)
    node.create_subscription(JointState, joint_topic,
                             lambda m: got[joint_topic].append((time.time(), tuple(m.position))),
                             qos.QOS_STATE)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    try:
        col.start()
        col.wait_until_up(60.0)
        # the recorder subscribed to both topics: two subscribers each (it and this node)
        assert spin_until(ex, lambda: all(node.count_subscribers(t) >= 2
                                          for t in got), 60.0), col.log_tail('recorder', 30)
        t_match = time.time()
        # record for RUN_AFTER_MATCH seconds and until enough messages flowed (a simulator slowed
        # by a loaded machine publishes fewer per second; the check below needs 20 per topic)
        spin_until(ex, lambda: time.time() - t_match >= RUN_AFTER_MATCH and all(
            sum(1 for t, _ in got[k] if t >= t_match + SETTLE) >= 45 for k in got), 90.0)
        t_kill = time.time()
        col.kill('recorder', signal.SIGKILL)
        assert col.procs['recorder'].wait(10.0) == -signal.SIGKILL
        spin_until(ex, lambda: False, 0.2)
    finally:
        col.shutdown()
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()

    bag = run / 'bag'
    assert not (bag / 'metadata.yaml').exists()      # killed: it never closed the bag
    rep = recover_bag(bag)
    assert rep.recovered and rep.messages > 0, rep.describe()

    # read the recovered bag with the indexed reader only (it needs the summary)
    in_bag: dict[str, list] = {state_topic: [], joint_topic: []}
    with open(next(bag.glob('*.mcap')), 'rb') as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.chunk_indexes
        store = schema_store(summary.schemas.values())
        for schema, channel, message in reader.iter_messages(topics=list(in_bag)):
            m = deserialize_cdr(store, message.data, schema.name)
            in_bag[channel.topic].append(m.step if channel.topic == state_topic
                                         else tuple(m.position))
    lost_tail = {}
    for topic, received in got.items():
        must = [v for t, v in received if t_match + SETTLE <= t <= t_kill - 1.0]
        assert len(must) >= 20, (topic, len(must))      # 20 Hz for 2.5 s
        have = set(in_bag[topic])
        missing = [v for v in must if v not in have]
        assert not missing, f'{topic}: {len(missing)} of {len(must)} messages older than 1 s ' \
                            f'before the kill are missing from the recovered bag'
        # nothing invented: from this node's first message on, what the bag holds was received
        # here too (the recorder may have subscribed earlier), in the same order
        if topic == state_topic:
            assert in_bag[topic] == sorted(in_bag[topic])
            first = received[0][1]
            assert {v for v in in_bag[topic] if v >= first} <= {v for _t, v in received}
        newest = max((t for t, v in received if v in have), default=t_match)
        lost_tail[topic] = t_kill - newest
    with capsys.disabled():
        print(f'\nrecovered {rep.messages} messages ({rep.span_s:.1f} s of sim time); newest '
              'message kept: ' + ', '.join(f'{t} {s:.2f} s' for t, s in lost_tail.items())
              + ' before the kill')

    # `trussbot analyze` analyses the recovered bag and says it was cut short
    assert analyze_main([str(run), '--robot', 'octahedron']) == 0
    out = capsys.readouterr().out
    assert 'CUT SHORT' in out, out
    s = json.loads((run / 'analysis' / 'summary.json').read_text())
    assert s['cut_short']['messages'] == rep.messages
    assert s['states'] == len(in_bag[state_topic])
