"""``rerun_viewer`` node: live Rerun view of a running collective (same entities as the .rrd).

Subscribes to ``truss/state``, ``truss/tip_events``, ``planner/gait``, ``planner/goal`` and
every agent's ``status`` (and, with ``admm:=true``, its ``admm`` exchange), and feeds them to
:class:`truss_bringup.rerun_log.RerunLogger`.

Parameters
----------
robot : str (read-only)
    Robot file or library name (must match the simulated robot).
sink : str (read-only)
    ``spawn`` (start a native viewer), ``serve`` (gRPC server; connect with
    ``rerun --connect URL``), ``connect`` (stream to a viewer already listening at ``url``) or a
    path ending in ``.rrd``.
url : str (read-only)
    Viewer URL for ``connect`` (default ``rerun+http://127.0.0.1:9876/proxy``).
admm : bool (read-only)
    Also log every ADMM exchange (heavy: rounds x agents messages per cycle).
margins : bool (read-only)
    Log the constraint margins, recomputed from each state.
"""
from __future__ import annotations

from typing import Any

from rclpy.node import Node

from geometry_msgs.msg import PointStamped
from truss_msgs.msg import AdmmExchange, GaitSchedule, ModuleStatus, TipEvent, TrussState
from truss_util import qos, topics
from truss_util.node_main import run_node
from truss_util.params import Param, declare_parameters

__all__ = ['RerunViewerNode', 'main']


PARAMS = {
    'robot': Param('octahedron', 'robot file or library name', read_only=True),
    'sink': Param('spawn', "'spawn', 'serve', 'connect' or a path to an .rrd file", read_only=True),
    'url': Param('rerun+http://127.0.0.1:9876/proxy', "viewer URL for sink 'connect'",
                 read_only=True),
    'admm': Param(False, 'also log every ADMM exchange message', read_only=True),
    'margins': Param(True, 'log constraint margins recomputed from each state', read_only=True),
}


class RerunViewerNode(Node):
    """Streams the stack's topics to Rerun (see module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('rerun_viewer', **kwargs)
        p = declare_parameters(self, PARAMS)
        import rerun as rr
        from truss_kinematics.model import RobotModelError, load_robot
        from truss_bringup.rerun_log import RerunLogger, open_stream

        try:
            robot = load_robot(p['robot'])
        except RobotModelError as exc:
            raise ValueError(f'parameter robot: {exc}') from None
        sink = str(p['sink'])
        if sink == 'spawn':
            rec = open_stream('live', spawn=True)
        elif sink == 'serve':
            rec = open_stream('live', serve=True)
        elif sink == 'connect':
            rec = rr.RecordingStream('trussbot', recording_id='live')
            rr.connect_grpc(p['url'], recording=rec)
        elif sink.endswith('.rrd'):
            rec = open_stream('live', file=sink)
        else:
            raise ValueError(f"parameter sink: expected 'spawn', 'serve', 'connect' or a path "
                             f"ending in .rrd, got {sink!r}")
        self.rec = rec
        self.logger = RerunLogger(robot, rec, margins=bool(p['margins']))
        self._subs = []

        def sub(cls, topic, q):   # the logger knows the names of a collective at the root
            name = topics.fq(topic)
            self._subs.append(self.create_subscription(
                cls, topic, lambda m, t=name: self.logger.on_message(t, m), q))

        sub(TrussState, topics.TRUSS_STATE, qos.QOS_STATE)
        sub(TipEvent, topics.TIP_EVENTS, qos.QOS_EVENTS)
        sub(GaitSchedule, topics.PLANNER_GAIT, qos.QOS_EVENTS)
        sub(PointStamped, topics.PLANNER_GOAL, qos.QOS_COMMAND)
        agents = ([topics.module_name(m.id) for m in robot.modules] if robot.modules
                  else [topics.vertex_name(i) for i in range(robot.n)])
        for a in agents:
            sub(ModuleStatus, f'{a}/status', qos.QOS_STATUS)
            if p['admm']:
                sub(AdmmExchange, f'{a}/admm', qos.QOS_ADMM)
        self.get_logger().info(f'rerun_viewer: streaming {robot.name} to {sink}')

    def destroy_node(self) -> None:
        try:
            self.rec.flush()
        finally:
            super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Console script ``rerun_viewer``."""
    run_node(RerunViewerNode, 'rerun_viewer', args)


if __name__ == '__main__':
    main()
