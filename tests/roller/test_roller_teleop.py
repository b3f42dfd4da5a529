"""Keyboard teleop: key bindings, the teleop_keyboard executable under a pseudo-terminal, the
non-terminal refusal, and the one-call script helper."""
import os
import pty
import subprocess
import threading
import time

import pytest

from conftest import child_env, spin_until
from roller_node.teleop_keys import TeleopState


def test_key_bindings():
    s = TeleopState(speed=0.05, max_speed=0.1)
    assert s.key('i') and s.linear == (0.05, 0.0, 0.0)
    assert s.key(',') and s.linear == (-0.05, 0.0, 0.0)
    assert s.key('j') and s.linear == (0.0, 0.05, 0.0)
    assert s.key('l') and s.linear == (0.0, -0.05, 0.0)
    assert s.key('t') and s.linear == (0.0, 0.0, 0.05)
    assert s.key('b') and s.linear == (0.0, 0.0, -0.05)
    assert s.key('k') and s.linear == (0.0, 0.0, 0.0)
    assert not s.key(' ')                        # already stopped: no change
    s.key('i')
    s.key('q')
    assert s.linear[0] == pytest.approx(0.055)
    for _ in range(20):
        s.key('q')
    assert s.speed == pytest.approx(0.1)         # capped at max_speed
    s.key('z')
    assert s.speed == pytest.approx(0.1 / 1.1)
    s.key('x')                                   # unknown key stops
    assert s.linear == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match=r'speed: must be in \(0, max_speed=0.1\]'):
        TeleopState(speed=0.5, max_speed=0.1)


def _subscribe(ctx, module):
    from rclpy.node import Node
    from geometry_msgs.msg import Twist
    from truss_util import qos, topics
    node = Node('teleop_test_listener', context=ctx)
    got = []
    node.create_subscription(Twist, topics.module_topic(module, 'cmd_vel'),
                             lambda m: got.append((m.linear.x, m.linear.y, m.linear.z)),
                             qos.QOS_COMMAND)
    return node, got


@pytest.mark.ros
def test_teleop_keyboard_executable_in_a_terminal(ros_context, ros_executor):
    from truss_bringup.bringup import executable_path
    node, got = _subscribe(ros_context, 2)
    ros_executor.add_node(node)
    master, slave = pty.openpty()
    proc = subprocess.Popen([str(executable_path('roller_node', 'teleop_keyboard')), '--module',
                             '2'],
                            stdin=slave, stdout=slave, stderr=slave, env=child_env(),
                            close_fds=True)
    os.close(slave)
    try:
        assert spin_until(ros_executor, lambda: len(got) > 0, 30.0), 'no Twist from teleop_keyboard'
        assert got[-1] == (0.0, 0.0, 0.0)           # publishes zero until a key is pressed
        os.write(master, b'i')
        assert spin_until(ros_executor, lambda: got[-1] == (0.05, 0.0, 0.0), 10.0), got[-3:]
        n = len(got)
        spin_until(ros_executor, lambda: len(got) > n + 5, 5.0)   # repeated at its rate
        assert got[-1] == (0.05, 0.0, 0.0)
        os.write(master, b'q')
        assert spin_until(ros_executor, lambda: abs(got[-1][0] - 0.055) < 1e-9, 10.0), got[-3:]
        os.write(master, b'k')
        assert spin_until(ros_executor, lambda: got[-1] == (0.0, 0.0, 0.0), 10.0)
        os.write(master, b'j')
        assert spin_until(ros_executor, lambda: got[-1][1] > 0.0, 10.0)
        os.write(master, b'\x03')                    # Ctrl-C: exit with a final zero Twist
        proc.wait(timeout=20)
        assert spin_until(ros_executor, lambda: got[-1] == (0.0, 0.0, 0.0), 10.0)
        assert proc.returncode == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(master)


@pytest.mark.ros
def test_teleop_keyboard_refuses_without_a_terminal():
    from truss_bringup.bringup import executable_path
    r = subprocess.run([str(executable_path('roller_node', 'teleop_keyboard')), '--module', '1'],
                       stdin=subprocess.DEVNULL, capture_output=True, text=True, env=child_env(),
                       timeout=60)
    assert r.returncode == 2
    assert 'stdin is not a terminal' in r.stderr and 'send_vertex_velocity' in r.stderr


@pytest.mark.ros
def test_send_vertex_velocity_from_a_script(ros_context, ros_executor):
    from roller_node.teleop import send_vertex_velocity
    node, got = _subscribe(ros_context, 4)
    ros_executor.add_node(node)
    result = {}
    th = threading.Thread(target=lambda: result.setdefault(
        'n', send_vertex_velocity(4, (0.05, 0.0, 0.0), 1.0, rate=10.0)))
    th.start()
    t0 = time.monotonic()
    while th.is_alive() and time.monotonic() - t0 < 30:
        ros_executor.spin_once(timeout_sec=0.02)
    th.join(timeout=5)
    spin_until(ros_executor, lambda: got and got[-1] == (0.0, 0.0, 0.0), 5.0)
    assert result['n'] >= 8                           # ~10 Hz for 1 s
    assert got.count((0.05, 0.0, 0.0)) >= 5
    assert got[-1] == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match='velocity: expected 3 components'):
        send_vertex_velocity(4, (0.05, 0.0), 1.0)
