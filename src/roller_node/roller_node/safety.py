"""Input validation and hold logic of a roller module (pure: no rclpy).

A roller module never moves on a bad input. This module decides, from plain Python values (the
node converts messages in ``conversions.py``):

- whether an incoming command is acceptable: :func:`validate_vertex_velocity` (teleop Twist),
  :func:`validate_task` (planner TaskCommand), :func:`validate_gait` (planner GaitSchedule). A
  rejected command raises :class:`CommandRejected` whose message is the logged reason;
- whether the module must hold (zero motor command) this cycle: :class:`HoldMonitor` combines stale
  measurements, silent neighbours, a failed consensus and a planner hold into one reason string.

Times are seconds on the node clock (sim time with ``use_sim_time``) unless a name says ``wall``.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from admm_node.gait_tracking import GaitReference, GaitRejected
from admm_node.gait_tracking import validate_gait as _validate_gait

__all__ = [
    'CommandRejected', 'validate_vertex_velocity', 'TaskData', 'validate_task', 'GaitData',
    'validate_gait', 'HoldMonitor', 'TASK_COM_VELOCITY', 'TASK_NODE_VELOCITY', 'TASK_NODE_POSITION',
    'TASK_HOLD',
]

# TaskCommand.KIND_* (truss_msgs/TaskCommand.msg), repeated here so pure code needs no
# message import
TASK_COM_VELOCITY = 0
TASK_NODE_VELOCITY = 1
TASK_NODE_POSITION = 2
TASK_HOLD = 3
_TASK_KINDS = {TASK_COM_VELOCITY: 'COM_VELOCITY', TASK_NODE_VELOCITY: 'NODE_VELOCITY',
               TASK_NODE_POSITION: 'NODE_POSITION', TASK_HOLD: 'HOLD'}


class CommandRejected(ValueError):
    """An input command is invalid; the message says which field and why (it is logged)."""


def _finite_vector(values: Sequence[float], what: str) -> np.ndarray:
    v = np.asarray(values, dtype=float).reshape(-1)
    bad = ~np.isfinite(v)
    if bad.any():
        raise CommandRejected(f'{what}: component {int(np.flatnonzero(bad)[0])} is not finite '
                              f'({v[bad][0]!r}); command rejected')
    return v


def validate_vertex_velocity(linear: Sequence[float], angular: Sequence[float], dim: int,
                             v_max: float, what: str = 'cmd_vel') -> np.ndarray:
    """Validate a teleop Twist for this module's vertex.

    Parameters
    ----------
    linear, angular : sequence of 3 float
        Twist components [m/s], [rad/s] (world frame). ``angular`` is unused but must be finite.
    dim : int
        Robot dimension; for ``dim == 2`` the z component must be 0.
    v_max : float
        Largest accepted speed (norm of the linear part) [m/s].
    what : str
        Name used in the reason (the topic).

    Returns
    -------
    ndarray, shape (dim,)
        The vertex velocity [m/s].

    Raises
    ------
    CommandRejected
        NaN or infinite components, speed above ``v_max``, non-zero z for a 2D robot.
    """
    lin = _finite_vector(linear, f'{what}.linear')
    _finite_vector(angular, f'{what}.angular')
    if lin.shape != (3,):
        raise CommandRejected(f'{what}.linear: expected 3 components, got {lin.size}')
    if dim == 2 and lin[2] != 0.0:
        raise CommandRejected(f'{what}.linear.z: must be 0 for a 2D robot (got {lin[2]!r}); '
                              'command rejected')
    speed = float(np.linalg.norm(lin))
    if speed > v_max:
        raise CommandRejected(f'{what}.linear: speed {speed:.4g} m/s exceeds the limit '
                              f'{v_max:.4g} m/s; command rejected')
    return lin[:dim].copy()


@dataclass(frozen=True)
class TaskData:
    """A validated planner task (plain values of truss_msgs/TaskCommand).

    Attributes
    ----------
    kind : int
        One of the ``TASK_*`` constants.
    target : int
        Vertex for node commands, -1 otherwise.
    value : ndarray, shape (dim,)
        Velocity [m/s] or position [m].
    stamp : float
        Issue time [s] (node clock).
    duration : float
        Validity [s] from ``stamp``; 0 = until replaced.
    sequence : int
    """

    kind: int
    target: int
    value: np.ndarray
    stamp: float
    duration: float
    sequence: int

    def expired(self, now: float) -> bool:
        """True once ``duration > 0`` has elapsed since ``stamp``."""
        return self.duration > 0.0 and now > self.stamp + self.duration

    @property
    def kind_name(self) -> str:
        return _TASK_KINDS[self.kind]


def validate_task(kind: int, target: int, value: Sequence[float], stamp: float, duration: float,
                  sequence: int, *, n_vertices: int, dim: int, v_max: float, now: float,
                  max_age: float, last_sequence: int | None,
                  what: str = '/planner/task') -> TaskData:
    """Validate a planner TaskCommand.

    Parameters
    ----------
    kind, target, value, stamp, duration, sequence
        The message fields (``stamp`` in seconds on the node clock).
    n_vertices, dim : int
        Robot size.
    v_max : float
        Largest accepted velocity norm [m/s] (velocity kinds).
    now : float
        Node clock [s].
    max_age : float
        A command stamped more than ``max_age`` s before ``now`` is stale.
    last_sequence : int or None
        Sequence of the last accepted command; older or equal sequences are rejected.

    Returns
    -------
    TaskData

    Raises
    ------
    CommandRejected
        Unknown kind, bad target, non-finite value or duration, too fast, negative duration,
        stale stamp, stamp in the future by more than ``max_age``, non-increasing sequence, or a
        non-zero z for a 2D robot.
    """
    if kind not in _TASK_KINDS:
        raise CommandRejected(f'{what}.kind: unknown kind {kind} (known: '
                              f'{", ".join(f"{k}={n}" for k, n in _TASK_KINDS.items())}); command '
                              'rejected')
    name = _TASK_KINDS[kind]
    if last_sequence is not None and sequence <= last_sequence:
        raise CommandRejected(f'{what}.sequence: {sequence} is not newer than the last accepted '
                              f'{last_sequence} (duplicate or out of order); command rejected')
    if not math.isfinite(stamp):
        raise CommandRejected(f'{what}.header.stamp: not finite; command rejected')
    age = now - stamp
    if age > max_age:
        raise CommandRejected(f'{what}: stale {name} command (stamped {age:.3f} s ago, limit '
                              f'{max_age:.3f} s); command rejected')
    if age < -max_age:
        raise CommandRejected(f'{what}: {name} command stamped {-age:.3f} s in the future; '
                              'command rejected')
    if not math.isfinite(duration) or duration < 0.0:
        raise CommandRejected(f'{what}.duration: must be finite and >= 0 (got {duration!r}); '
                              'command rejected')
    val = _finite_vector(value, f'{what}.value')
    if dim == 2 and val[2] != 0.0:
        raise CommandRejected(f'{what}.value.z: must be 0 for a 2D robot (got {val[2]!r}); '
                              'command rejected')
    if kind in (TASK_NODE_VELOCITY, TASK_NODE_POSITION):
        if not 0 <= target < n_vertices:
            raise CommandRejected(f'{what}.target: vertex {target} does not exist (vertices are '
                                  f'0..{n_vertices - 1}); command rejected')
    elif target != -1:
        raise CommandRejected(f'{what}.target: must be -1 for {name} (got {target}); '
                              'command rejected')
    if kind in (TASK_COM_VELOCITY, TASK_NODE_VELOCITY):
        speed = float(np.linalg.norm(val))
        if speed > v_max:
            raise CommandRejected(f'{what}.value: {name} speed {speed:.4g} m/s exceeds the limit '
                                  f'{v_max:.4g} m/s; command rejected')
    if kind == TASK_NODE_POSITION and duration <= 0.0:
        raise CommandRejected(f'{what}.duration: NODE_POSITION needs a positive duration; '
                              'command rejected')
    return TaskData(kind=kind, target=int(target), value=val[:dim].copy(), stamp=float(stamp),
                    duration=float(duration), sequence=int(sequence))


#: A validated gait schedule: the reference both agent kinds track (one implementation,
#: :class:`admm_node.gait_tracking.GaitReference`: name, sequence, start, times,
#: configurations, ``end``, ``reference(now)``).
GaitData = GaitReference


def validate_gait(name: str, sequence: int, start: float, dim: int, n_vertices: int,
                  n_knots: int, configurations: Sequence[float], times: Sequence[float], *,
                  robot_dim: int, robot_n: int, last_sequence: int | None,
                  what: str = '/planner/gait') -> GaitData:
    """Validate a planner GaitSchedule.

    Raises
    ------
    CommandRejected
        Wrong dimension or vertex count, inconsistent array sizes, non-finite values, knot times
        not strictly increasing or negative, or a non-increasing sequence.
    """
    try:        # one validation for both agent kinds (admm_node.gait_tracking)
        g = _validate_gait(name, sequence, start, dim, n_vertices, n_knots, configurations,
                           times, robot_dim=robot_dim, robot_n=robot_n,
                           last_sequence=last_sequence, what=what)
    except GaitRejected as exc:
        raise CommandRejected(str(exc)) from None
    return g


@dataclass
class HoldMonitor:
    """Decides whether a module must hold this cycle, and why.

    Attributes
    ----------
    measurement_timeout : float
        A measurement older than this (node clock) is stale [s].
    neighbour_timeout_wall : float
        A neighbour whose last ADMM message is older than this (wall clock) is silent [s]; the
        age counts from the start of the own running cycle at the earliest
        (:meth:`cycle_started`): between two cycles nobody sends, so at a cycle rate slower than
        ``1 / neighbour_timeout_wall`` every neighbour would otherwise look silent until its
        first round of the next cycle arrives.
    disagreement_tol : float
        Largest accepted disagreement with the neighbours at the end of the control phase [m/s].
    """

    measurement_timeout: float = 0.5
    neighbour_timeout_wall: float = 0.5
    disagreement_tol: float = 1e-3
    neighbours: tuple[int, ...] = ()
    last_measurement_stamp: float | None = None
    last_heard_wall: dict = field(default_factory=dict)
    cycle_start_wall: float = -math.inf

    def __post_init__(self) -> None:
        for name in ('measurement_timeout', 'neighbour_timeout_wall', 'disagreement_tol'):
            v = getattr(self, name)
            if not math.isfinite(v) or v <= 0.0:
                raise ValueError(f'HoldMonitor.{name}: must be finite and positive, got {v!r}')

    def start(self, now_wall: float) -> None:
        """Treat every neighbour as heard at ``now_wall`` (grace period after start-up)."""
        for j in self.neighbours:
            self.last_heard_wall[j] = now_wall

    def measurement(self, stamp: float) -> None:
        """Record the stamp of a new measurement [s, node clock]."""
        self.last_measurement_stamp = stamp

    def cycle_started(self, now_wall: float) -> None:
        """The own cycle started at ``now_wall``: silence counts from here at the earliest."""
        self.cycle_start_wall = now_wall

    def heard(self, neighbour: int, now_wall: float) -> None:
        """Record an ADMM message from ``neighbour`` at wall time ``now_wall``."""
        self.last_heard_wall[neighbour] = now_wall

    def silent_neighbours(self, now_wall: float) -> list[int]:
        """Neighbours not heard from within ``neighbour_timeout_wall``."""
        since = self.cycle_start_wall
        return [j for j in self.neighbours
                if now_wall - max(self.last_heard_wall.get(j, -math.inf), since)
                > self.neighbour_timeout_wall]

    def measurement_reason(self, now: float) -> str:
        """'' if the last measurement is fresh, else the reason."""
        if self.last_measurement_stamp is None:
            return 'no measurement received yet'
        age = now - self.last_measurement_stamp
        if age > self.measurement_timeout:
            return (f'stale measurement ({age:.3f} s old, limit {self.measurement_timeout:.3f} s)')
        return ''

    def neighbour_reason(self, now_wall: float) -> str:
        """'' if every neighbour was heard recently, else the reason naming the silent ones."""
        silent = self.silent_neighbours(now_wall)
        if not silent:
            return ''
        return 'silent neighbour ' + ', '.join(f'module_{j}' for j in silent)

    def consensus_reason(self, disagreement: float, completed: bool) -> str:
        """'' if the control consensus completed and agrees within tolerance, else the reason."""
        if not completed:
            return 'consensus incomplete (rounds did not finish)'
        if not math.isfinite(disagreement):
            return 'consensus failed (non-finite disagreement)'
        if disagreement > self.disagreement_tol:
            return (f'consensus failed (disagreement {disagreement:.3g} > tolerance '
                    f'{self.disagreement_tol:.3g})')
        return ''
