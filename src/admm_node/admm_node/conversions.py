"""Message <-> pure-type conversions of admm_node, with validation at the boundary."""
from __future__ import annotations

from typing import Optional

import numpy as np
from geometry_msgs.msg import Vector3
from truss_msgs.msg import GaitSchedule, ModuleStatus, MotorCommand, TaskCommand, VertexMeasurement

from .control import ComVelocity, HoldCommand, NodeVelocity
from .estimation import AgentMeasurement

__all__ = ['MessageError', 'vertex_measurement_from_msg', 'vertex_measurement_to_msg',
           'task_from_msg', 'actuator_command', 'status_msg', 'stamp_to_sec', 'gait_fields',
           'twist_components']


class MessageError(ValueError):
    """A message failed validation; the text names the topic and the problem."""


def vertex_measurement_from_msg(msg: VertexMeasurement, topic: str, robot,
                                vertex: int) -> AgentMeasurement:
    """Validate a ``truss_msgs/VertexMeasurement`` of vertex ``vertex`` against the robot.

    Raises
    ------
    MessageError
        Wrong vertex, edges that are not the vertex's incident edges, wrong neighbour, NaN.
    """
    if int(msg.vertex) != vertex:
        raise MessageError(f'{topic}: vertex is {msg.vertex}, expected {vertex}')
    edge_ids = np.array(msg.edge_ids, dtype=int)
    nb = np.array(msg.neighbour_vertices, dtype=int)
    k = len(edge_ids)
    if len(nb) != k or len(msg.relative_positions) != k or len(msg.actuator_lengths) != k:
        raise MessageError(f'{topic}: edge_ids, neighbour_vertices, relative_positions and '
                           f'actuator_lengths must have the same length')
    incident = set(int(e) for e in robot.incident_edges(vertex))
    for e, j in zip(edge_ids, nb):
        if int(e) not in incident:
            raise MessageError(f'{topic}: edge {e} is not incident to vertex {vertex}')
        a, b = (int(v) for v in robot.edges[e])
        if j != (b if a == vertex else a):
            raise MessageError(f'{topic}: neighbour {j} is not the other end of edge {e}')
    dim = robot.dim
    rel = np.array([[v.x, v.y, v.z][:dim] for v in msg.relative_positions], dtype=float)
    lengths = np.array(msg.actuator_lengths, dtype=float)
    if not (np.all(np.isfinite(rel)) and np.all(np.isfinite(lengths))):
        raise MessageError(f'{topic}: NaN or inf in the measurement')
    return AgentMeasurement(vertex=vertex, neighbour_vertices=nb,
                            relative_positions=rel.reshape(k, dim), lengths=lengths,
                            edge_ids=edge_ids, contact=bool(msg.contact))


def vertex_measurement_to_msg(meas: AgentMeasurement, stamp=None) -> VertexMeasurement:
    """Pure measurement -> message (tests and tools)."""
    msg = VertexMeasurement()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.header.frame_id = 'world'
    msg.vertex = int(meas.vertex)
    msg.edge_ids = [int(e) for e in meas.edge_ids]
    msg.actuator_lengths = [float(v) for v in meas.lengths]
    msg.neighbour_vertices = [int(v) for v in meas.neighbour_vertices]
    rel = np.asarray(meas.relative_positions, dtype=float)
    msg.relative_positions = [Vector3(x=float(r[0]), y=float(r[1]),
                                      z=float(r[2]) if len(r) > 2 else 0.0) for r in rel]
    msg.contact = bool(meas.contact)
    return msg


def task_from_msg(msg: TaskCommand, topic: str, robot, vertex: int) -> Optional[list]:
    """``truss_msgs/TaskCommand`` -> the commands this vertex agent holds.

    A node-velocity command is held only by the agent of its target vertex (the others return
    ``[]``: they never learn it); a COM-velocity or hold command by every agent that received it.
    ``KIND_NODE_POSITION`` is not a velocity task and is rejected.
    """
    dim = robot.dim
    v = np.array([msg.value.x, msg.value.y, msg.value.z][:dim], dtype=float)
    if not np.all(np.isfinite(v)):
        raise MessageError(f'{topic}: value contains NaN or inf')
    if msg.kind == TaskCommand.KIND_NODE_VELOCITY:
        if not 0 <= msg.target < robot.n:
            raise MessageError(f'{topic}: target {msg.target} outside 0..{robot.n - 1}')
        return [NodeVelocity(int(msg.target), tuple(v))] if msg.target == vertex else []
    if msg.kind == TaskCommand.KIND_COM_VELOCITY:
        return [ComVelocity(tuple(v))]
    if msg.kind == TaskCommand.KIND_HOLD:
        return [HoldCommand()]
    raise MessageError(f'{topic}: task kind {msg.kind} is not supported by admm_node')


def actuator_command(edge: int, velocity: float, stamp, hold: bool = False,
                     reason: str = '', apply_at=None) -> MotorCommand:
    """``truss_msgs/MotorCommand`` (KIND_LINEAR_ACTUATOR) for one owned edge; ``apply_at``
    (``builtin_interfaces/Time``, optional): when the actuator takes it (None: on arrival)."""
    m = MotorCommand()
    m.header.stamp = stamp
    if apply_at is not None:
        m.apply_at = apply_at
    m.kind = MotorCommand.KIND_LINEAR_ACTUATOR
    m.motor_id = int(edge)
    m.velocity = 0.0 if hold else float(velocity)
    m.hold = bool(hold)
    m.reason = reason
    return m


def status_msg(agent: str, cycle: int, stamp, hold: bool, reason: str, est_iters: int,
               ctl_iters: int, disagreement: float, primal: float,
               cycle_time: float, admm_disagreement: float = -1.0,
               est_disagreement: float = -1.0, scale: float = -1.0, x_dot_ref=None,
               residual: float = -1.0, dropped_foreign: int = 0,
               dropped_faulty: int = 0) -> ModuleStatus:
    """``truss_msgs/ModuleStatus`` of a vertex agent (-1 for values not known)."""
    m = ModuleStatus()
    m.header.stamp = stamp
    m.agent = agent
    m.cycle = int(cycle)
    m.state = ModuleStatus.STATE_HOLD if hold else ModuleStatus.STATE_RUNNING
    m.reason = reason
    m.estimation_iterations = int(est_iters)
    m.control_iterations = int(ctl_iters)
    m.disagreement = float(disagreement)
    m.primal_residual = float(primal)
    m.cycle_time = float(cycle_time)
    for name, v in (('admm_disagreement', admm_disagreement),
                    ('estimation_disagreement', est_disagreement), ('scale', scale),
                    ('residual', residual)):
        setattr(m, name, float(v) if np.isfinite(v) else -1.0)
    if x_dot_ref is not None:
        m.x_dot_ref = [float(v) for v in np.asarray(x_dot_ref, dtype=float).reshape(-1)]
    m.dropped_foreign = int(dropped_foreign)
    m.dropped_faulty = int(dropped_faulty)
    return m


def stamp_to_sec(stamp) -> float:
    """``builtin_interfaces/Time`` -> seconds."""
    return stamp.sec + 1e-9 * stamp.nanosec


def gait_fields(msg: GaitSchedule) -> dict:
    """Keyword arguments of :func:`admm_node.gait_tracking.validate_gait` from a GaitSchedule."""
    return dict(name=msg.name, sequence=int(msg.sequence), start=stamp_to_sec(msg.header.stamp),
                dim=int(msg.dim), n_vertices=int(msg.n_vertices), n_knots=int(msg.n_knots),
                configurations=list(msg.configurations), times=list(msg.times))


def twist_components(msg) -> tuple[list[float], list[float]]:
    """(linear, angular) of a geometry_msgs/Twist as lists."""
    return ([msg.linear.x, msg.linear.y, msg.linear.z],
            [msg.angular.x, msg.angular.y, msg.angular.z])
