"""Issue 2: the built workspace exchanges truss_msgs messages between real nodes.

Two nodes in one process (private context), and a publisher in a child process.
"""
from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from conftest import child_env, spin_until

pytestmark = pytest.mark.ros

msg = pytest.importorskip('truss_msgs.msg')


def test_all_message_types_import_and_carry_their_constants():
    names = ['AdmmExchange', 'GaitSchedule', 'ModuleMeasurement', 'ModuleStatus', 'MotorCommand',
             'TaskCommand', 'TipEvent', 'TrussState', 'VertexMeasurement']
    for name in names:
        assert hasattr(msg, name), name
        getattr(msg, name)()
    assert msg.AdmmExchange.PHASE_CONTROL == 1
    assert msg.TaskCommand.KIND_HOLD == 3
    assert msg.MotorCommand.KIND_LINEAR_ACTUATOR == 1


def test_two_nodes_in_one_process_exchange_admm_message(ros_context, ros_executor):
    from rclpy.node import Node
    from truss_util.qos import QOS_ADMM

    talker = Node('talker', context=ros_context)
    listener = Node('listener', context=ros_context)
    ros_executor.add_node(talker)
    ros_executor.add_node(listener)
    received = []
    listener.create_subscription(msg.AdmmExchange, '/module_3/admm', received.append, QOS_ADMM)
    pub = talker.create_publisher(msg.AdmmExchange, '/module_3/admm', QOS_ADMM)

    out = msg.AdmmExchange(sender='module_3', sender_id=3, cycle=7,
                           phase=msg.AdmmExchange.PHASE_CONTROL, iteration=12,
                           x=[0.5, -1.25, 2.0], primal_residual=1e-4, dual_residual=2e-5,
                           converged=True)
    out.stamp = talker.get_clock().now().to_msg()

    def delivered():
        if not received:
            pub.publish(out)
        return bool(received)

    assert spin_until(ros_executor, delivered, timeout=10.0)
    got = received[0]
    assert (got.sender, got.sender_id, got.cycle, got.phase, got.iteration) == \
        ('module_3', 3, 7, msg.AdmmExchange.PHASE_CONTROL, 12)
    assert list(got.x) == [0.5, -1.25, 2.0]
    assert got.primal_residual == pytest.approx(1e-4)
    assert got.converged is True
    talker.destroy_node()
    listener.destroy_node()


CHILD_PUBLISHER = textwrap.dedent('''
    import rclpy
    from rclpy.node import Node
    from geometry_msgs.msg import Vector3
    from truss_msgs.msg import ModuleMeasurement
    from truss_util.qos import QOS_COMMAND

    rclpy.init()
    node = Node('child_publisher')
    pub = node.create_publisher(ModuleMeasurement, '/module_5/measurement', QOS_COMMAND)

    def tick():
        m = ModuleMeasurement(module_id=5, vertex=2, encoder_position=1.125,
                              neighbour_vertices=[0, 4], contact=True)
        m.header.frame_id = 'world'
        m.relative_positions = [Vector3(x=1.0, y=0.0, z=0.5), Vector3(x=-0.5, y=2.0, z=0.0)]
        pub.publish(m)

    node.create_timer(0.05, tick)
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
''')


def test_publisher_in_child_process(ros_context, ros_executor):
    from rclpy.node import Node
    from truss_util.qos import QOS_COMMAND

    listener = Node('listener', context=ros_context)
    ros_executor.add_node(listener)
    received = []
    listener.create_subscription(msg.ModuleMeasurement, '/module_5/measurement',
                                 received.append, QOS_COMMAND)
    child = subprocess.Popen([sys.executable, '-c', CHILD_PUBLISHER], env=child_env(),
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        ok = spin_until(ros_executor, lambda: bool(received) or child.poll() is not None,
                        timeout=20.0)
        assert ok and received, f'no message from the child (exit {child.poll()})'
    finally:
        child.terminate()
        try:
            out, _ = child.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            child.kill()
            out, _ = child.communicate()
    got = received[0]
    assert (got.module_id, got.vertex, got.contact) == (5, 2, True)
    assert got.encoder_position == pytest.approx(1.125)
    assert list(got.neighbour_vertices) == [0, 4]
    assert [(v.x, v.y, v.z) for v in got.relative_positions] == [(1.0, 0.0, 0.5), (-0.5, 2.0, 0.0)]
    assert got.header.frame_id == 'world'
    listener.destroy_node()
