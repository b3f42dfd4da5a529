"""Message <-> plain-value conversions of roller_node (the only place that touches message fields;
the ADMM exchange itself goes through the serialized codec :mod:`admm_node.wire`)."""
from __future__ import annotations

import math

import numpy as np

from geometry_msgs.msg import Twist
from truss_msgs.msg import GaitSchedule, ModuleMeasurement, ModuleStatus, MotorCommand, TaskCommand

from truss_util.stamps import from_sec as sec_to_time
from truss_util.stamps import to_sec as time_to_sec

from .agent import Measurement

__all__ = ['time_to_sec', 'sec_to_time', 'measurement_from_msg', 'twist_components',
           'task_fields', 'gait_fields', 'motor_msg', 'status_msg', 'MeasurementError']


class MeasurementError(ValueError):
    """A ModuleMeasurement does not fit this module (wrong id, vertex, neighbours, NaN)."""


def measurement_from_msg(msg: ModuleMeasurement, module_id: int, vertex: int,
                         neighbour_vertices: tuple, dim: int, topic: str) -> Measurement:
    """Validate and convert a ModuleMeasurement.

    Raises
    ------
    MeasurementError
        Wrong module id or vertex, unexpected neighbour vertices, wrong vector count, NaN/inf.
    """
    if msg.module_id != module_id:
        raise MeasurementError(f'{topic}: module_id {msg.module_id} is not {module_id}')
    if msg.vertex != vertex:
        raise MeasurementError(f'{topic}: vertex {msg.vertex} is not this module\'s vertex '
                               f'{vertex}')
    nb = tuple(int(v) for v in msg.neighbour_vertices)
    if sorted(nb) != sorted(neighbour_vertices):
        raise MeasurementError(f'{topic}: neighbour_vertices {list(nb)} are not the ends of this '
                               f'module\'s tube edges {list(neighbour_vertices)}')
    if len(msg.relative_positions) != len(nb):
        raise MeasurementError(f'{topic}: {len(msg.relative_positions)} relative positions for '
                               f'{len(nb)} neighbour vertices')
    rel = np.array([[p.x, p.y, p.z] for p in msg.relative_positions],
                   dtype=float).reshape(len(nb), 3)
    enc = float(msg.encoder_position)
    if not np.all(np.isfinite(rel)) or not np.isfinite(enc):
        raise MeasurementError(f'{topic}: NaN or infinite value in the measurement')
    return Measurement(stamp=time_to_sec(msg.header.stamp), encoder=enc, neighbour_vertices=nb,
                       relative_positions=rel[:, :dim].copy(), contact=bool(msg.contact))


def twist_components(msg: Twist) -> tuple[list[float], list[float]]:
    """(linear, angular) of a Twist as lists."""
    return ([msg.linear.x, msg.linear.y, msg.linear.z],
            [msg.angular.x, msg.angular.y, msg.angular.z])


def task_fields(msg: TaskCommand) -> dict:
    """Keyword arguments of :func:`roller_node.safety.validate_task` from a TaskCommand."""
    return dict(kind=int(msg.kind), target=int(msg.target),
                value=[msg.value.x, msg.value.y, msg.value.z], stamp=time_to_sec(msg.header.stamp),
                duration=float(msg.duration), sequence=int(msg.sequence))


def gait_fields(msg: GaitSchedule) -> dict:
    """Keyword arguments of :func:`roller_node.safety.validate_gait` from a GaitSchedule."""
    return dict(name=msg.name, sequence=int(msg.sequence), start=time_to_sec(msg.header.stamp),
                dim=int(msg.dim), n_vertices=int(msg.n_vertices), n_knots=int(msg.n_knots),
                configurations=list(msg.configurations), times=list(msg.times))


def motor_msg(module_id: int, velocity: float, stamp: float, hold: bool,
              reason: str, apply_at: float | None = None) -> MotorCommand:
    """A roller MotorCommand; ``apply_at`` [s, node clock]: when the motor takes it (None: on
    arrival)."""
    m = MotorCommand()
    m.header.stamp = sec_to_time(stamp)
    if apply_at is not None:
        m.apply_at = sec_to_time(apply_at)
    m.kind = MotorCommand.KIND_ROLLER
    m.motor_id = int(module_id)
    m.velocity = float(velocity)
    m.hold = bool(hold)
    m.reason = reason
    return m


def status_msg(agent: str, stamp: float, cycle: int, hold_reason: str, est_it: int, ctrl_it: int,
               disagreement: float, primal: float, cycle_time: float,
               admm_disagreement: float = math.nan, est_disagreement: float = math.nan,
               scale: float = math.nan, x_dot_ref=None, residual: float = math.nan,
               dropped_foreign: int = 0, dropped_faulty: int = 0) -> ModuleStatus:
    """A ModuleStatus (STATE_HOLD when ``hold_reason`` is not empty; -1 for unknown values)."""
    m = ModuleStatus()
    m.header.stamp = sec_to_time(stamp)
    m.agent = agent
    m.cycle = int(max(cycle, 0))
    m.state = ModuleStatus.STATE_HOLD if hold_reason else ModuleStatus.STATE_RUNNING
    m.reason = hold_reason
    m.estimation_iterations = int(est_it)
    m.control_iterations = int(ctrl_it)
    m.disagreement = float(disagreement) if np.isfinite(disagreement) else -1.0
    m.primal_residual = float(primal) if np.isfinite(primal) else -1.0
    m.cycle_time = float(cycle_time)
    m.admm_disagreement = float(admm_disagreement) if np.isfinite(admm_disagreement) else -1.0
    m.estimation_disagreement = float(est_disagreement) if np.isfinite(est_disagreement) else -1.0
    m.scale = float(scale) if np.isfinite(scale) else -1.0
    if x_dot_ref is not None:
        m.x_dot_ref = [float(v) for v in np.asarray(x_dot_ref, dtype=float).reshape(-1)]
    m.residual = float(residual) if np.isfinite(residual) else -1.0
    m.dropped_foreign = int(dropped_foreign)
    m.dropped_faulty = int(dropped_faulty)
    return m
