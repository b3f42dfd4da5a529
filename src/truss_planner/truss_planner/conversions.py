"""Message <-> numpy conversions of the planner node (the only truss_planner module, besides the
node, that touches ROS message types). Every ``*_from_msg`` validates and raises ``ValueError``
naming the topic and what is wrong.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ['state_from_msg', 'goal_from_msg', 'support_from_tip', 'com_velocity_msg', 'hold_msg',
           'gait_schedule_msg', 'waypoints_from_param']


def state_from_msg(msg, n: int, dim: int, topic: str = '/truss/state') -> tuple[np.ndarray, tuple]:
    """(x (n, dim), support) from a truss_msgs/TrussState."""
    if int(msg.dim) != dim:
        raise ValueError(f'{topic}: dim {msg.dim} does not match the robot (dim {dim})')
    pos = np.asarray(msg.positions, dtype=float)
    if pos.size != n * dim:
        raise ValueError(f'{topic}: positions holds {pos.size} values, expected n*dim = {n * dim}')
    if not np.all(np.isfinite(pos)):
        raise ValueError(f'{topic}: positions contain NaN or inf')
    sup = tuple(int(v) for v in msg.support)
    if len(sup) < dim or any(v >= n for v in sup):
        raise ValueError(f'{topic}: support {list(sup)} is not {dim} vertices of 0..{n - 1}')
    return pos.reshape(n, dim), sup[:dim]


def goal_from_msg(msg, topic: str = '/planner/goal') -> np.ndarray:
    """Horizontal goal (2,) from a geometry_msgs/PointStamped (frame ``world`` or empty)."""
    frame = msg.header.frame_id
    if frame not in ('', 'world'):
        raise ValueError(f"{topic}: frame_id {frame!r} is not 'world'")
    p = np.array([msg.point.x, msg.point.y], dtype=float)
    if not np.all(np.isfinite(p)):
        raise ValueError(f'{topic}: goal point is not finite')
    return p


def support_from_tip(msg, n: int, topic: str = '/truss/tip_events') -> tuple:
    """New support from a truss_msgs/TipEvent."""
    sup = tuple(int(v) for v in msg.new_support)
    if len(sup) < 3 or any(v >= n for v in sup):
        raise ValueError(f'{topic}: new_support {list(sup)} is not 3 vertices of 0..{n - 1}')
    return sup


def com_velocity_msg(stamp, sequence: int, v: np.ndarray, duration: float,
                     allow_tip: bool = True):
    """truss_msgs/TaskCommand KIND_COM_VELOCITY (refuses non-finite values); ``allow_tip``:
    the greedy planner's steps are meant to tip the robot when they leave the support."""
    from truss_msgs.msg import TaskCommand

    v = np.asarray(v, dtype=float).reshape(-1)
    if v.size != 3 or not np.all(np.isfinite(v)) or not math.isfinite(duration) or duration < 0.0:
        raise ValueError(f'refusing to send a non-finite task command (v={v.tolist()}, '
                         f'duration={duration})')
    m = TaskCommand()
    m.header.stamp = stamp
    m.header.frame_id = 'world'
    m.sequence = int(sequence)
    m.kind = TaskCommand.KIND_COM_VELOCITY
    m.target = -1
    m.value.x, m.value.y, m.value.z = (float(c) for c in v)
    m.duration = float(duration)
    m.allow_tip = bool(allow_tip)
    return m


def hold_msg(stamp, sequence: int):
    """truss_msgs/TaskCommand KIND_HOLD."""
    from truss_msgs.msg import TaskCommand

    m = TaskCommand()
    m.header.stamp = stamp
    m.header.frame_id = 'world'
    m.sequence = int(sequence)
    m.kind = TaskCommand.KIND_HOLD
    m.target = -1
    return m


def gait_schedule_msg(stamp, sequence: int, plan):
    """truss_msgs/GaitSchedule from a :class:`truss_planner.session.GaitPlan`."""
    from truss_msgs.msg import GaitSchedule

    X = np.asarray(plan.configurations, dtype=float)
    K, n, dim = X.shape
    if not np.all(np.isfinite(X)):
        raise ValueError('refusing to send a gait schedule with non-finite configurations')
    m = GaitSchedule()
    m.header.stamp = stamp
    m.header.frame_id = 'world'
    m.name = str(plan.name)
    m.sequence = int(sequence)
    m.dim = dim
    m.n_vertices = n
    m.n_knots = K
    m.configurations = X.reshape(-1).tolist()
    m.times = [float(t) for t in plan.times]
    m.support_size = int(plan.support.shape[1])
    m.support = [int(v) for v in np.asarray(plan.support).reshape(-1)]
    m.tip_knots = [int(k) for k in plan.tip_knots]
    m.node_correspondence = [int(v) for v in plan.node_correspondence]
    m.cost = float(plan.cost)
    return m


def waypoints_from_param(values, name: str = 'waypoints') -> list[np.ndarray]:
    """Waypoints from a flat double-array parameter ``[x0, y0, x1, y1, ...]``."""
    v = np.asarray(list(values), dtype=float)
    if v.size % 2:
        raise ValueError(f'parameter {name}: expected pairs x, y (got {v.size} values)')
    if not np.all(np.isfinite(v)):
        raise ValueError(f'parameter {name}: values must be finite')
    return [v[i:i + 2].copy() for i in range(0, v.size, 2)]
