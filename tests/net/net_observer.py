"""Observer and teleop of the multi-host test, run as a child process in its own namespace.

``python net_observer.py OUT.jsonl --robot octahedron --teleop-module 3``: records every
module's status and motor command and the true state as JSON lines in OUT (wall time ``w`` of
reception, ``time.time()``, the same clock in every namespace of the host) and publishes the
teleop twist on ``module_<i>/cmd_vel`` at 20 Hz. Each line on standard input ``vx vy vz`` sets
the twist [m/s]; the twist starts at zero.
"""
from __future__ import annotations

import argparse
import json
import sys
import threading
import time


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('out')
    ap.add_argument('--robot', default='octahedron')
    ap.add_argument('--teleop-module', type=int, default=3)
    a = ap.parse_args(argv)

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from geometry_msgs.msg import Twist
    from truss_msgs.msg import ModuleStatus, MotorCommand, TrussState
    from truss_kinematics.model import load_robot
    from truss_util import qos, topics

    robot = load_robot(a.robot)
    out = open(a.out, 'a', buffering=1)
    lock = threading.Lock()
    twist = [0.0, 0.0, 0.0]

    def emit(rec: dict) -> None:
        rec['w'] = time.time()
        out.write(json.dumps(rec) + '\n')

    def read_stdin() -> None:
        for line in sys.stdin:
            parts = line.split()
            if len(parts) == 3:
                with lock:
                    twist[:] = [float(v) for v in parts]

    rclpy.init()
    node = Node('net_observer')
    for i in range(robot.n_modules):
        node.create_subscription(
            ModuleStatus, topics.module_topic(i, 'status'),
            lambda m, i=i: emit({'k': 'status', 'm': i, 'c': int(m.cycle), 's': int(m.state),
                                 'r': m.reason}), qos.QOS_STATUS)
        node.create_subscription(
            MotorCommand, topics.module_topic(i, 'motor_cmd'),
            lambda m, i=i: emit({'k': 'motor', 'm': i, 'v': float(m.velocity),
                                 'h': bool(m.hold)}), qos.QOS_COMMAND)
    node.create_subscription(
        TrussState, topics.TRUSS_STATE,
        lambda m: emit({'k': 'state', 't': m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec,
                        'x': list(m.positions), 'L': list(m.tube_lengths),
                        'sup': [int(v) for v in m.support]}), qos.QOS_STATE)
    pub = node.create_publisher(Twist, topics.module_topic(a.teleop_module, 'cmd_vel'),
                                qos.QOS_COMMAND)

    def publish() -> None:
        msg = Twist()
        with lock:
            msg.linear.x, msg.linear.y, msg.linear.z = twist
        pub.publish(msg)

    node.create_timer(0.05, publish)
    threading.Thread(target=read_stdin, daemon=True).start()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    from rclpy.executors import ExternalShutdownException
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        out.close()
    return 0


if __name__ == '__main__':
    sys.exit(main())
