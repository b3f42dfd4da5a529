"""Keyboard teleop of one roller module's vertex, and the one-call way to do the same from a script.

Executable ``teleop_keyboard`` (``ros2 run roller_node teleop_keyboard --ros-args -p module_id:=3``,
or ``./trussbot teleop --module 3``): reads keys (bindings in :mod:`roller_node.teleop_keys`) and
publishes ``geometry_msgs/Twist`` on ``module_<i>/cmd_vel`` at ``rate`` Hz (the module forgets a
teleop command after its ``teleop_timeout``, so the command is repeated), and a zero Twist on exit.

From a Python script (blocks for ``duration`` seconds of wall time, then sends a zero Twist)::

    from roller_node.teleop import send_vertex_velocity
    send_vertex_velocity(3, (0.05, 0.0, 0.0), 5.0)

Only module ``i`` receives the command; the ADMM control makes the whole collective obey it.
"""
from __future__ import annotations

import argparse
import os
import select
import sys
import time
from collections.abc import Sequence

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from geometry_msgs.msg import Twist

from truss_util import qos, topics
from truss_util.executors import spin_until_shutdown
from truss_util.node_main import run_node
from truss_util.params import Param, declare_parameters

from .teleop_keys import HELP, TeleopState

__all__ = ['TeleopKeyboard', 'send_vertex_velocity', 'main']


def _twist(linear: Sequence[float]) -> Twist:
    msg = Twist()
    msg.linear.x, msg.linear.y, msg.linear.z = (float(v) for v in linear)
    return msg


class TeleopKeyboard(Node):
    """Publishes the keyboard's vertex velocity for one module.

    Parameters (ROS)
    ----------------
    module_id : int
        Module whose ``cmd_vel`` topic is driven (read-only).
    speed, max_speed : float
        Initial and largest speed [m/s].
    rate : float
        Publish rate [Hz].
    """

    def __init__(self, *, read_keys: bool = True, **kwargs) -> None:
        super().__init__('teleop_keyboard', **kwargs)
        p = declare_parameters(self, {
            'module_id': Param(0, 'module whose module_<i>/cmd_vel is driven', (0, 10000),
                               read_only=True),
            'speed': Param(0.05, 'initial speed [m/s]', (0.001, 1.0)),
            'max_speed': Param(0.1, 'largest speed [m/s] (roller_node rejects faster commands)',
                               (0.001, 1.0)),
            'rate': Param(10.0, 'publish rate [Hz]', (1.0, 100.0)),
        })
        module_id = p['module_id']
        self.state = TeleopState(speed=p['speed'], max_speed=p['max_speed'])
        self.pub = self.create_publisher(Twist, topics.module_topic(module_id, 'cmd_vel'),
                                         qos.QOS_COMMAND)
        self.topic = self.pub.topic_name
        self._read_keys = read_keys
        self.create_timer(1.0 / p['rate'], self._tick)
        self.get_logger().info(f'teleop on {self.topic}')

    def _tick(self) -> None:
        if self._read_keys:
            fd = sys.stdin.fileno()
            while select.select([fd], [], [], 0.0)[0]:
                ch = os.read(fd, 1).decode(errors='ignore')
                if ch == '\x03':
                    raise KeyboardInterrupt
                if self.state.key(ch):
                    lin = self.state.linear
                    print(f'\rspeed {self.state.speed:.3f} m/s  v = ({lin[0]:+.3f}, {lin[1]:+.3f}, '
                          f'{lin[2]:+.3f})   ', end='', flush=True)
        self.pub.publish(_twist(self.state.linear))

    def stop(self) -> None:
        """Publish one zero Twist."""
        from rclpy.duration import Duration
        self.state.direction = (0.0, 0.0, 0.0)
        self.pub.publish(_twist((0.0, 0.0, 0.0)))
        self.pub.wait_for_all_acked(Duration(seconds=1.0))


def send_vertex_velocity(module_id: int, velocity: Sequence[float], duration: float,
                         rate: float = 10.0, discovery_timeout: float = 5.0) -> int:
    """Publish the Twist ``velocity`` on ``/module_<module_id>/cmd_vel`` for ``duration`` s (wall).

    Waits (up to ``discovery_timeout`` s) until the module subscribes, repeats the command at
    ``rate`` Hz, then publishes a zero Twist. Uses its own rclpy context (safe inside other code).

    Returns
    -------
    int
        Number of non-zero Twists published.
    """
    if len(velocity) != 3:
        raise ValueError(f'velocity: expected 3 components (x, y, z), got {len(velocity)}')
    context = rclpy.context.Context()
    rclpy.init(context=context)
    node = Node('teleop_script', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    pub = node.create_publisher(Twist, topics.module_topic(module_id, 'cmd_vel'), qos.QOS_COMMAND)
    sent = [0]
    msg = _twist(velocity)

    def tick() -> None:
        pub.publish(msg)
        sent[0] += 1

    try:
        t0 = time.monotonic()
        while pub.get_subscription_count() == 0 and time.monotonic() - t0 < discovery_timeout:
            executor.spin_once(timeout_sec=0.05)
        node.create_timer(1.0 / rate, tick)
        tick()
        t0 = time.monotonic()
        while time.monotonic() - t0 < duration:
            executor.spin_once(timeout_sec=0.02)
        pub.publish(_twist((0.0, 0.0, 0.0)))
        from rclpy.duration import Duration
        pub.wait_for_all_acked(Duration(seconds=2.0))   # the reliable zero command must arrive
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return sent[0]


def main(args: list[str] | None = None) -> None:
    """Entry point of ``teleop_keyboard``; ``--module N`` is a shortcut for ``-p module_id:=N``."""
    argv = list(sys.argv[1:] if args is None else args)
    parser = argparse.ArgumentParser(prog='teleop_keyboard', add_help=True,
                                     description='Keyboard teleop of one module vertex '
                                                 '(/module_<i>/cmd_vel).')
    parser.add_argument('--module', type=int, default=None,
                        help='module id (same as -p module_id:=N)')
    parser.add_argument('--speed', type=float, default=None, help='initial speed [m/s]')
    ours, ros_args = parser.parse_known_args(argv)
    extra = []
    if ours.module is not None:
        extra += ['-p', f'module_id:={ours.module}']
    if ours.speed is not None:
        extra += ['-p', f'speed:={ours.speed}']
    if extra:
        ros_args = (ros_args + ['--ros-args'] if '--ros-args' not in ros_args else ros_args) + extra
    if not sys.stdin.isatty():
        print('teleop_keyboard: stdin is not a terminal; to command from a script use\n'
              '  python -c "from roller_node.teleop import send_vertex_velocity; '
              'send_vertex_velocity(3, (0.05, 0.0, 0.0), 5.0)"', file=sys.stderr)
        sys.exit(2)
    import termios
    import tty
    fd = sys.stdin.fileno()
    saved = termios.tcgetattr(fd)

    def spin(executor, node) -> None:
        print(HELP)
        try:
            spin_until_shutdown(executor)
        finally:
            termios.tcsetattr(fd, termios.TCSADRAIN, saved)
            try:
                node.stop()
            except Exception:  # noqa: BLE001 - context may already be shut down
                pass
            print()

    try:
        tty.setcbreak(fd)
        attrs = termios.tcgetattr(fd)
        attrs[3] &= ~termios.ISIG            # Ctrl-C arrives as a key (handled in _tick)
        termios.tcsetattr(fd, termios.TCSADRAIN, attrs)
        run_node(TeleopKeyboard, 'teleop_keyboard', ['teleop_keyboard'] + ros_args, spin=spin)
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)


if __name__ == '__main__':
    main()
