"""Conversions between the simulator's pure data classes and ROS 2 messages (the only place).

Times are sim seconds as floats in the core and ``builtin_interfaces/Time`` on the wire (rounded
to the nanosecond). 2D vectors travel as ``geometry_msgs/Vector3`` / ``Point`` with ``z = 0``.

Functions
---------
time_to_msg, time_from_msg        float seconds <-> builtin_interfaces/Time (truss_util.stamps)
clock_msg                         rosgraph_msgs/Clock
module_measurement_to_msg / _from_msg    truss_sim.sensors.ModuleMeasurement <->
                                         truss_msgs/ModuleMeasurement
vertex_measurement_to_msg / _from_msg    truss_sim.sensors.VertexMeasurement <->
                                         truss_msgs/VertexMeasurement
truss_state_to_msg, truss_state_from_msg truss_sim.core.SimState <->
truss_msgs/TrussState (dict back)
joint_state_msg                   sensor_msgs/JointState of every roller (or actuator)
tip_event_to_msg                  truss_kinematics.tipping.TipEvent -> truss_msgs/TipEvent
markers_msg                       visualization_msgs/MarkerArray of edges, vertices, COM, support
"""
from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point, Vector3
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Header
from truss_msgs.msg import ModuleMeasurement as ModuleMeasurementMsg
from truss_msgs.msg import TipEvent as TipEventMsg
from truss_msgs.msg import TrussState
from truss_msgs.msg import VertexMeasurement as VertexMeasurementMsg
from visualization_msgs.msg import Marker, MarkerArray

from truss_sim.core import SimState
from truss_sim.sensors import ModuleMeasurement, VertexMeasurement
from truss_kinematics.tipping import TipEvent
from truss_util.stamps import from_sec as time_to_msg
from truss_util.stamps import to_sec as time_from_msg

FRAME_ID = 'world'


def clock_msg(t: float) -> Clock:
    """``rosgraph_msgs/Clock`` at sim time ``t``."""
    return Clock(clock=time_to_msg(t))


def _header(t: float, frame_id: str = FRAME_ID) -> Header:
    return Header(stamp=time_to_msg(t), frame_id=frame_id)


def _vec3(p) -> Vector3:
    p = np.asarray(p, dtype=float)
    return Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2]) if p.shape[0] > 2 else 0.0)


def _point(p) -> Point:
    p = np.asarray(p, dtype=float)
    return Point(x=float(p[0]), y=float(p[1]), z=float(p[2]) if p.shape[0] > 2 else 0.0)


def _rows3(a: np.ndarray) -> list[list[float]]:
    """Rows of an (k, 2|3) array as Python [x, y, z] lists (z = 0 in 2D), converted in one go."""
    a = np.asarray(a, dtype=float)
    if a.shape[1] == 2:
        a = np.hstack([a, np.zeros((a.shape[0], 1))])
    return a.tolist()


def _vec3s(a: np.ndarray) -> list[Vector3]:
    return [Vector3(x=u, y=v, z=w) for u, v, w in _rows3(a)]


def _points(a: np.ndarray) -> list[Point]:
    return [Point(x=u, y=v, z=w) for u, v, w in _rows3(a)]


def _from_vec3(v: Vector3, dim: int) -> np.ndarray:
    return np.array([v.x, v.y, v.z][:dim])


def module_measurement_to_msg(meas: ModuleMeasurement,
                              frame_id: str = FRAME_ID) -> ModuleMeasurementMsg:
    """Pure module sample -> ``truss_msgs/ModuleMeasurement``."""
    return ModuleMeasurementMsg(
        header=_header(meas.time, frame_id), module_id=int(meas.module_id), vertex=int(meas.vertex),
        encoder_position=float(meas.encoder_position),
        neighbour_vertices=[int(v) for v in meas.neighbour_vertices],
        relative_positions=_vec3s(meas.relative_positions), contact=bool(meas.contact))


def module_measurement_from_msg(msg: ModuleMeasurementMsg, dim: int) -> ModuleMeasurement:
    """``truss_msgs/ModuleMeasurement`` -> pure sample (relative positions shape (k, dim))."""
    rel = np.array([_from_vec3(v, dim) for v in msg.relative_positions]).reshape(-1, dim)
    return ModuleMeasurement(time=time_from_msg(msg.header.stamp), module_id=int(msg.module_id),
                             vertex=int(msg.vertex), encoder_position=float(msg.encoder_position),
                             neighbour_vertices=tuple(int(v) for v in msg.neighbour_vertices),
                             relative_positions=rel, contact=bool(msg.contact))


def vertex_measurement_to_msg(meas: VertexMeasurement,
                              frame_id: str = FRAME_ID) -> VertexMeasurementMsg:
    """Pure LAR vertex sample -> ``truss_msgs/VertexMeasurement``."""
    return VertexMeasurementMsg(
        header=_header(meas.time, frame_id), vertex=int(meas.vertex),
        edge_ids=[int(k) for k in meas.edge_ids],
        actuator_lengths=[float(v) for v in meas.actuator_lengths],
        neighbour_vertices=[int(v) for v in meas.neighbour_vertices],
        relative_positions=_vec3s(meas.relative_positions), contact=bool(meas.contact))


def vertex_measurement_from_msg(msg: VertexMeasurementMsg, dim: int) -> VertexMeasurement:
    """``truss_msgs/VertexMeasurement`` -> pure sample."""
    rel = np.array([_from_vec3(v, dim) for v in msg.relative_positions]).reshape(-1, dim)
    return VertexMeasurement(time=time_from_msg(msg.header.stamp), vertex=int(msg.vertex),
                             edge_ids=tuple(int(k) for k in msg.edge_ids),
                             actuator_lengths=np.array(msg.actuator_lengths, dtype=float),
                             neighbour_vertices=tuple(int(v) for v in msg.neighbour_vertices),
                             relative_positions=rel, contact=bool(msg.contact))


def truss_state_to_msg(state: SimState, robot_name: str, edges: np.ndarray,
                       frame_id: str = FRAME_ID) -> TrussState:
    """Simulator snapshot -> ``truss_msgs/TrussState`` (positions row-major n*dim)."""
    return TrussState(
        header=_header(state.time, frame_id), robot=robot_name, step=int(state.step),
        dim=int(state.x.shape[1]), positions=state.x.reshape(-1).tolist(),
        edges=[int(v) for v in np.asarray(edges).reshape(-1)],
        edge_lengths=state.edge_lengths.tolist(),
        module_positions=state.module_positions.tolist(), tube_lengths=state.tube_lengths.tolist(),
        support=[int(v) for v in state.support], center_of_mass=_point(state.center_of_mass),
        tip_count=int(state.tip_count))


def truss_state_from_msg(msg: TrussState) -> dict:
    """``truss_msgs/TrussState`` -> dict with arrays: time, step, x (n, dim), edges (m, 2),
    edge_lengths, module_positions, tube_lengths, support, center_of_mass (dim,), tip_count."""
    dim = int(msg.dim)
    com = np.array([msg.center_of_mass.x, msg.center_of_mass.y, msg.center_of_mass.z][:dim])
    return {
        'time': time_from_msg(msg.header.stamp), 'step': int(msg.step), 'robot': msg.robot,
        'x': np.array(msg.positions, dtype=float).reshape(-1, dim),
        'edges': np.array(msg.edges, dtype=int).reshape(-1, 2),
        'edge_lengths': np.array(msg.edge_lengths, dtype=float),
        'module_positions': np.array(msg.module_positions, dtype=float),
        'tube_lengths': np.array(msg.tube_lengths, dtype=float),
        'support': tuple(int(v) for v in msg.support), 'center_of_mass': com,
        'tip_count': int(msg.tip_count),
    }


def joint_state_msg(t: float, names: list[str], positions: np.ndarray,
                    velocities: np.ndarray) -> JointState:
    """``sensor_msgs/JointState`` (positions [m] along the tube or actuator lengths,
    velocities [m/s])."""
    return JointState(header=_header(t, ''), name=list(names),
                      position=[float(v) for v in positions],
                      velocity=[float(v) for v in velocities],
                      effort=[])


def tip_event_to_msg(event: TipEvent) -> TipEventMsg:
    """Pure tip event -> ``truss_msgs/TipEvent``."""
    return TipEventMsg(header=_header(event.time), old_support=[int(v) for v in event.old_support],
                       new_support=[int(v) for v in event.new_support],
                       pivot=[int(v) for v in event.pivot], angle=float(event.angle),
                       center_of_mass=_point(event.center_of_mass))


def _color(r: float, g: float, b: float, a: float = 1.0) -> ColorRGBA:
    return ColorRGBA(r=float(r), g=float(g), b=float(b), a=float(a))


def markers_msg(state: SimState, edges: np.ndarray, frame_id: str = FRAME_ID,
                ns_prefix: str = 'truss') -> MarkerArray:
    """``visualization_msgs/MarkerArray``: edges (LINE_LIST), vertices (SPHERE_LIST; support green),
    centre of mass (SPHERE, red) and the support polygon on the ground (LINE_STRIP, 3D)."""
    header = _header(state.time, frame_id)
    keep = Duration(sec=0, nanosec=0)
    x = state.x
    edge_m = Marker(header=header, ns=f'{ns_prefix}/edges', id=0, type=Marker.LINE_LIST,
                    action=Marker.ADD, lifetime=keep)
    edge_m.pose.orientation.w = 1.0
    edge_m.scale.x = 0.03
    edge_m.color = _color(0.2, 0.4, 0.9)
    edge_m.points = _points(x[np.asarray(edges).reshape(-1)])
    vert_m = Marker(header=header, ns=f'{ns_prefix}/vertices', id=1, type=Marker.SPHERE_LIST,
                    action=Marker.ADD, lifetime=keep)
    vert_m.pose.orientation.w = 1.0
    vert_m.scale.x = vert_m.scale.y = vert_m.scale.z = 0.08
    vert_m.color = _color(0.6, 0.6, 0.6)
    support = set(state.support)
    vert_m.points = _points(x)
    green, grey = _color(0.1, 0.8, 0.2), _color(0.6, 0.6, 0.6)
    vert_m.colors = [green if i in support else grey for i in range(x.shape[0])]
    com_m = Marker(header=header, ns=f'{ns_prefix}/com', id=2, type=Marker.SPHERE,
                   action=Marker.ADD,
                   lifetime=keep)
    com_m.pose.position = _point(state.center_of_mass)
    com_m.pose.orientation.w = 1.0
    com_m.scale.x = com_m.scale.y = com_m.scale.z = 0.1
    com_m.color = _color(0.9, 0.1, 0.1)
    out = [edge_m, vert_m, com_m]
    if x.shape[1] == 3:
        poly = Marker(header=header, ns=f'{ns_prefix}/support', id=3, type=Marker.LINE_STRIP,
                      action=Marker.ADD, lifetime=keep)
        poly.pose.orientation.w = 1.0
        poly.scale.x = 0.02
        poly.color = _color(0.1, 0.8, 0.2)
        sup = list(state.support)
        poly.points = _points(x[sup + sup[:1]])
        out.append(poly)
    return MarkerArray(markers=out)
