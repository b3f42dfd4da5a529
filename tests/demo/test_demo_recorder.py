"""Integration tests of the recorder node: real publishers (the stack's QoS profiles), in-process
and as a child process stopped with SIGINT; the bag is read back with the rosbags reader."""
from __future__ import annotations

import signal
import subprocess
import sys

import numpy as np
import pytest

from conftest import REPO_ROOT, child_env, spin_until
from truss_util.topics import fq  # the names of a collective at the root namespace

pytestmark = pytest.mark.ros


def _publisher_node(context, name='rec_test_pub'):
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from truss_msgs.msg import ModuleMeasurement, TipEvent, TrussState
    from truss_util import qos, topics

    node = Node(name, context=context)
    pubs = {
        fq(topics.TRUSS_STATE): (node.create_publisher(TrussState, fq(topics.TRUSS_STATE),
                                                       qos.QOS_STATE), TrussState),
        fq(topics.JOINT_STATES): (node.create_publisher(JointState, fq(topics.JOINT_STATES),
                                                        qos.QOS_STATE), JointState),
        fq(topics.module_topic(3, 'measurement')): (
            node.create_publisher(ModuleMeasurement, fq(topics.module_topic(3, 'measurement')),
                                  qos.QOS_SENSOR), ModuleMeasurement),
    }
    tip_pub = node.create_publisher(TipEvent, fq(topics.TIP_EVENTS), qos.QOS_EVENTS)
    return node, pubs, tip_pub


def _make(cls, k: int):
    msg = cls()
    msg.header.stamp.sec = k
    if hasattr(msg, 'step'):
        msg.step = k
        msg.positions = [float(k), 0.5 * k, -1.0]
        msg.robot = 'octahedron'
    elif hasattr(msg, 'encoder_position'):
        msg.module_id = 3
        msg.encoder_position = 0.01 * k
    else:
        msg.name = ['module_1']
        msg.position = [0.1 * k]
    return msg


def test_recorder_records_every_topic_in_process(ros_context, tmp_path):
    from rclpy.executors import SingleThreadedExecutor
    from truss_msgs.msg import TipEvent
    from truss_util import topics
    from truss_bringup.bag import bag_topics, read_messages
    from truss_bringup.recorder_node import RecorderNode
    from rclpy.parameter import Parameter

    pub_node, pubs, tip_pub = _publisher_node(ros_context)
    # latched event published before the recorder exists: must still be recorded
    tip = TipEvent()
    tip.old_support, tip.new_support, tip.pivot, tip.angle = [0, 1, 2], [1, 2, 4], [1, 2], 1.23
    tip_pub.publish(tip)

    bag = tmp_path / 'bag'
    rec = RecorderNode(context=ros_context, parameter_overrides=[
        Parameter('output', value=str(bag)), Parameter('discovery_period', value=0.05)])
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(pub_node)
    ex.add_node(rec)
    try:
        assert spin_until(ex, lambda: set(pubs) | {fq(topics.TIP_EVENTS)} <= set(rec._subs), 20.0)
        # let the subscriptions match before publishing (discovery is asynchronous)
        assert spin_until(ex, lambda: all(p.get_subscription_count() > 0
                                          for p, _ in pubs.values()), 10.0)
        n = 20
        sent = {t: [] for t in pubs}
        k = 0
        while k < n:
            for topic, (pub, cls) in pubs.items():
                msg = _make(cls, k)
                pub.publish(msg)
                sent[topic].append(msg)
            k += 1
            ex.spin_once(timeout_sec=0.005)
        reliable = [fq(topics.TRUSS_STATE), fq(topics.JOINT_STATES)]
        assert spin_until(ex, lambda: all(rec.counts.get(t, 0) == n for t in reliable)
                          and rec.counts.get(fq(topics.TIP_EVENTS), 0) == 1, 10.0), rec.counts
        spin_until(ex, lambda: False, 0.2)
        counts = rec.counts
    finally:
        rec.destroy_node()
        pub_node.destroy_node()
        ex.shutdown(timeout_sec=1.0)

    info = bag_topics(bag)
    for topic in pubs:
        assert info[topic].msgtype == {
            fq(topics.TRUSS_STATE): 'truss_msgs/msg/TrussState',
            fq(topics.JOINT_STATES): 'sensor_msgs/msg/JointState'}.get(
                topic, 'truss_msgs/msg/ModuleMeasurement')
        assert info[topic].count == counts[topic]
    assert info[fq(topics.TIP_EVENTS)].count == 1
    assert '/rosout' in info            # all topics, not a fixed list
    assert '/parameter_events' not in info   # excluded by default
    # reliable topics: exactly what was sent, in order; best-effort sensor topic: a subset, in order
    got = {t: [m.msg for m in read_messages(bag, [t])] for t in pubs}
    states = got[fq(topics.TRUSS_STATE)]
    assert [m.step for m in states] == list(range(n))
    assert np.allclose(states[7].positions, [7.0, 3.5, -1.0]) and states[7].robot == 'octahedron'
    assert [round(m.position[0], 9) for m in got[fq(topics.JOINT_STATES)]] == [
        round(0.1 * k, 9) for k in range(n)]
    meas = [m.header.stamp.sec for m in got[fq(topics.module_topic(3, 'measurement'))]]
    assert meas == sorted(meas) and set(meas) <= set(range(n)) and len(meas) >= 1
    tips = [m.msg for m in read_messages(bag, [fq(topics.TIP_EVENTS)])]
    assert list(tips[0].new_support) == [1, 2, 4] and tips[0].angle == pytest.approx(1.23)
    # QoS offered by the publishers is stored (latched topic -> transient_local)
    import yaml
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    qos_by_topic = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
                    for t in meta['topics_with_message_count']}
    assert 'transient_local' in str(qos_by_topic[fq(topics.TIP_EVENTS)])
    assert 'best_effort' in str(qos_by_topic[fq(topics.module_topic(3, 'measurement'))])


def test_recorder_process_closes_bag_on_sigint(ros_context, tmp_path):
    """The installed ``recorder`` executable, stopped with SIGINT, leaves a complete bag."""
    from rclpy.executors import SingleThreadedExecutor
    from truss_util import topics
    from truss_bringup.bag import bag_topics

    exe = REPO_ROOT / 'install' / 'truss_bringup' / 'lib' / 'truss_bringup' / 'recorder'
    cmd = [str(exe)] if exe.exists() else [sys.executable, '-m', 'truss_bringup.recorder_node']
    bag = tmp_path / 'bag'
    proc = subprocess.Popen(cmd + ['--ros-args', '-p', f'output:={bag}'], env=child_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    pub_node, pubs, _tip = _publisher_node(ros_context, 'rec_test_pub2')
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(pub_node)
    try:
        pub, cls = pubs[fq(topics.TRUSS_STATE)]
        assert spin_until(ex, lambda: pub.get_subscription_count() > 0, 30.0)
        for k in range(10):
            pub.publish(_make(cls, k))
            ex.spin_once(timeout_sec=0.01)
        spin_until(ex, lambda: False, 1.0)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        pub_node.destroy_node()
        ex.shutdown(timeout_sec=1.0)
    assert proc.returncode == 0, out
    assert 'bag closed' in out
    info = bag_topics(bag)
    assert info[fq(topics.TRUSS_STATE)].count == 10, out
