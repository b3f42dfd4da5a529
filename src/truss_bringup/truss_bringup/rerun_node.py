"""``rerun_viewer`` node: live Rerun view of a running collective (same entities as the .rrd).

Subscribes to ``/truss/state``, ``/truss/tip_events``, ``/planner/gait``, ``/planner/goal`` and
every agent's ``status`` (and, with ``admm:=true``, its ``admm`` exchange), and feeds them to
:class:`truss_bringup.rerun_log.RerunLogger`.

Parameters
----------
robot : str (read-only)
    Robot file or library name (must match the simulated robot).
sink : str (read-only)
    ``spawn`` (start a native viewer), ``serve`` (gRPC server; connect with ``rerun --connect URL``),
    ``connect`` (stream to a viewer already listening at ``url``) or a path ending in ``.rrd``.
url : str (read-only)
    Viewer URL for ``connect`` (default ``rerun+http://127.0.0.1:9876/proxy``).
admm : bool (read-only)
    Also log every ADMM exchange (heavy: rounds x agents messages per cycle).
margins : bool (read-only)
    Log the constraint margins, recomputed from each state.
"""
from __future__ import annotations

from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rcl_interfaces.msg import ParameterDescriptor

from geometry_msgs.msg import PointStamped
from truss_msgs.msg import AdmmExchange, GaitSchedule, ModuleStatus, TipEvent, TrussState
from truss_util import qos, topics

__all__ = ['RerunViewerNode', 'main']


class RerunViewerNode(Node):
    """Streams the stack's topics to Rerun (see module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('rerun_viewer', **kwargs)
        ro = dict(read_only=True)
        self.declare_parameter('robot', 'octahedron', ParameterDescriptor(
            description='robot file or library name', **ro))
        self.declare_parameter('sink', 'spawn', ParameterDescriptor(
            description="'spawn', 'serve', 'connect' or a path to an .rrd file", **ro))
        self.declare_parameter('url', 'rerun+http://127.0.0.1:9876/proxy', ParameterDescriptor(
            description="viewer URL for sink 'connect'", **ro))
        self.declare_parameter('admm', False, ParameterDescriptor(
            description='also log every ADMM exchange message', **ro))
        self.declare_parameter('margins', True, ParameterDescriptor(
            description='log constraint margins recomputed from each state', **ro))
        import rerun as rr
        from truss_kinematics.model import load_robot
        from truss_bringup.rerun_log import RerunLogger, open_stream

        robot = load_robot(self.get_parameter('robot').value)
        sink = str(self.get_parameter('sink').value)
        if sink == 'spawn':
            rec = open_stream('live', spawn=True)
        elif sink == 'serve':
            rec = open_stream('live', serve=True)
        elif sink == 'connect':
            rec = rr.RecordingStream('trussbot', recording_id='live')
            rr.connect_grpc(self.get_parameter('url').value, recording=rec)
        elif sink.endswith('.rrd'):
            rec = open_stream('live', file=sink)
        else:
            raise ValueError(f"rerun_viewer: parameter sink: expected 'spawn', 'serve', 'connect' "
                             f"or a path ending in .rrd, got {sink!r}")
        self.rec = rec
        self.logger = RerunLogger(robot, rec, margins=bool(self.get_parameter('margins').value))
        self._subs = []

        def sub(cls, topic, q):
            self._subs.append(self.create_subscription(
                cls, topic, lambda m, t=topic: self.logger.on_message(t, m), q))

        sub(TrussState, topics.TRUSS_STATE, qos.QOS_STATE)
        sub(TipEvent, topics.TIP_EVENTS, qos.QOS_EVENTS)
        sub(GaitSchedule, topics.PLANNER_GAIT, qos.QOS_EVENTS)
        sub(PointStamped, topics.PLANNER_GOAL, qos.QOS_COMMAND)
        agents = ([topics.module_name(m.id) for m in robot.modules] if robot.modules
                  else [topics.vertex_name(i) for i in range(robot.n)])
        for a in agents:
            sub(ModuleStatus, f'/{a}/status', qos.QOS_STATUS)
            if self.get_parameter('admm').value:
                sub(AdmmExchange, f'/{a}/admm', qos.QOS_ADMM)
        self.get_logger().info(f'rerun_viewer: streaming {robot.name} to {sink}')

    def destroy_node(self) -> None:
        try:
            self.rec.flush()
        finally:
            super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Console script ``rerun_viewer``."""
    rclpy.init(args=args)
    node = None
    try:
        node = RerunViewerNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
