"""The commands a vertex agent holds in a control cycle: teleop, planner task, gait (pure).

:class:`VertexCommands` keeps the latest validated inputs of one vertex agent and turns them, at
the start of a control cycle, into the commands of its control problem (sec. 4.5: only the agent
that received a command holds it) and the gait reference it tracks. The rules are those of a roller
module (roller_node.commands), for one agent per vertex:

- teleop (``/vertex_<i>/cmd_vel``, geometry_msgs/Twist): ``x_dot_v = v`` for the own vertex, valid
  for ``teleop_timeout`` s after it arrived (teleop repeats its command); rejected while the vertex
  is a foot (a foot cannot move: the command would contradict ``x_dot_v = 0``);
- planner task (``/planner/task``): node velocity (held by the target vertex's agent only),
  centre-of-mass velocity or hold (``x_dot = 0``; held by every agent), each until its duration
  ends (0: until replaced);
- gait (``/planner/gait``): the reference ``(x_ref(t), x_dot_ref(t))`` of
  :mod:`admm_node.gait_tracking` at the schedule's clock, which stops while the collective holds
  (:meth:`VertexCommands.pause_gait`); the agent turns it into its tracking velocity with the
  agreed estimate of the cycle (:class:`admm_node.vertex_agent.VertexAgent`).

Velocity commands are ramped with the acceleration limit ``accel`` [m/s^2]: teleop up and down
(its agent alone holds it); a task up from the stamp of the first command of its series (same kind
and target, not expired in between), deterministically, so every agent that received it holds the
same value in the same cycle (up to the agents' start-time jitter).

Times are seconds on the agents' shared clock (sim time with ``use_sim_time``); the node passes
the start time of the cycle (the agents start a cycle within a message latency of each other).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional
from collections.abc import Sequence

import numpy as np

from .control import ComVelocity, HoldCommand, NodeVelocity
from .gait_tracking import GaitReference

__all__ = ['CommandRejected', 'validate_velocity', 'ActiveCommands', 'VertexCommands', 'TeleopRamp']


class CommandRejected(ValueError):
    """An input command is invalid; the message says which field and why (it is logged)."""


def validate_velocity(linear: Sequence[float], angular: Sequence[float], dim: int, v_max: float,
                      what: str = 'cmd_vel') -> np.ndarray:
    """Validate a teleop Twist for the agent's own vertex.

    Parameters
    ----------
    linear, angular : sequence of 3 float
        Twist components [m/s], [rad/s] (world frame); ``angular`` is unused but must be finite.
    dim : int
        Robot dimension; for ``dim == 2`` the z component must be 0.
    v_max : float
        Largest accepted speed [m/s].
    what : str
        Topic name used in the reason.

    Returns
    -------
    ndarray, shape (dim,)

    Raises
    ------
    CommandRejected
        NaN or infinite components, speed above ``v_max``, non-zero z for a 2D robot.
    """
    for part, vals in (('linear', linear), ('angular', angular)):
        v = np.asarray(vals, dtype=float).reshape(-1)
        if v.shape != (3,):
            raise CommandRejected(f'{what}.{part}: expected 3 components, got {v.size}')
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise CommandRejected(f'{what}.{part}: component {int(bad[0])} is not finite '
                                  f'({v[bad[0]]!r}); command rejected')
    lin = np.asarray(linear, dtype=float).reshape(3)
    if dim == 2 and lin[2] != 0.0:
        raise CommandRejected(f'{what}.linear.z: must be 0 for a 2D robot (got {lin[2]!r}); '
                              'command rejected')
    speed = float(np.linalg.norm(lin))
    if speed > v_max:
        raise CommandRejected(f'{what}.linear: speed {speed:.4g} m/s exceeds the limit '
                              f'{v_max:.4g} m/s; command rejected')
    return lin[:dim].copy()



@dataclass
class TeleopRamp:
    """The teleop velocity actually applied, ramped towards the commanded one at ``accel``
    [m/s^2] (and back to zero when the command expires); one implementation for roller modules
    and vertex agents. A vertex in contact is never teleoperated."""

    applied: Optional[np.ndarray] = None
    applied_t: float = 0.0

    def step(self, target: Optional[np.ndarray], now: float, contact: bool,
             accel: float) -> Optional[np.ndarray]:
        """The velocity to apply at ``now`` for ``target`` (None: no active command)."""
        prev = self.applied
        if target is None and prev is None:
            return None
        if contact:
            self.applied = None
            return None
        goal = np.zeros_like(prev) if target is None else target
        if prev is None:
            prev = np.zeros_like(goal)
            self.applied_t = now
        if accel > 0.0:
            dv = goal - prev
            lim = accel * max(0.0, now - self.applied_t)
            n = float(np.linalg.norm(dv))
            new = goal if n <= lim else prev + dv * (lim / n)
        else:
            new = goal.copy()
        self.applied_t = now
        if target is None and not np.any(new):
            self.applied = None
            return None
        self.applied = new
        return new.copy()

@dataclass
class ActiveCommands:
    """What the agent holds this cycle.

    Attributes
    ----------
    commands : list
        :class:`~admm_node.control.NodeVelocity` / ``ComVelocity`` / ``HoldCommand``.
    gait : tuple of ndarray or None
        ``(x_ref, x_dot_ref)``, shapes (n, dim), of the gait schedule at this cycle.
    sources : list of str
        Where the commands came from (logs).
    allow_tip : bool
        A task meant to tip the robot is active (greedy steps): the agents do not keep the
        centre of mass over the feet.
    """

    commands: list
    gait: Optional[tuple]
    sources: list
    allow_tip: bool = False


@dataclass
class VertexCommands:
    """Latest teleop, task and gait of one vertex agent (module docstring).

    Attributes
    ----------
    vertex : int
    teleop_timeout : float
        Seconds a teleop command stays valid [s].
    accel : float
        Acceleration limit of the velocity commands [m/s^2] (0: no ramp).
    """

    vertex: int
    teleop_timeout: float = 0.5
    accel: float = 0.05
    teleop: Optional[np.ndarray] = None
    teleop_time: float = -math.inf
    gait: Optional[GaitReference] = None
    gait_delay: float = 0.0
    _teleop_ramp: TeleopRamp = field(default_factory=TeleopRamp)
    _task: list = field(default_factory=list)
    _task_key: Optional[tuple] = None
    _task_stamp: float = 0.0
    _task_expire: Optional[float] = None
    _ramp_start: Optional[float] = None
    _allow_tip: bool = False

    # -- inputs ---------------------------------------------------------------------------------
    def set_teleop(self, v: np.ndarray, now: float, contact: bool) -> None:
        """Accept a validated teleop velocity (:func:`validate_velocity`) for the own vertex.

        Raises
        ------
        CommandRejected
            When the vertex is a foot and ``v`` is not zero.
        """
        if contact and np.any(np.asarray(v) != 0.0):
            raise CommandRejected(f'cmd_vel: vertex {self.vertex} is a foot (in ground contact) '
                                  'and cannot move; command rejected')
        self.teleop = np.asarray(v, dtype=float).copy()
        self.teleop_time = float(now)

    def set_task(self, commands: Sequence, key: tuple, stamp: float, duration: float,
                 allow_tip: bool = False) -> None:
        """Hold ``commands`` (this agent's share of one planner task, possibly empty) from
        ``stamp`` for ``duration`` s (0: until replaced); ``key`` = (kind, target) names the
        series for the ramp; ``allow_tip``: the task is meant to tip the robot."""
        expired = self._task_expire is not None and stamp > self._task_expire
        if key != self._task_key or expired or self._ramp_start is None:
            self._ramp_start = float(stamp)
        self._task = list(commands)
        self._task_key = key
        self._task_stamp = float(stamp)
        self._task_expire = float(stamp) + float(duration) if duration > 0.0 else None
        self._allow_tip = bool(allow_tip)

    def set_commands(self, commands: Sequence) -> None:
        """Hold ``commands`` until replaced, without ramp (research and test use)."""
        self._task = list(commands)
        self._task_key = None
        self._task_expire = None
        self._ramp_start = None

    def set_gait(self, gait: GaitReference) -> None:
        self.gait = gait
        self.gait_delay = 0.0

    def pause_gait(self, dt: float) -> None:
        """The collective moved only a fraction (or nothing) of the planned motion for ``dt``
        seconds: the gait schedule's clock waits as long (it is a function of time, and a robot
        behind it would be asked for ever larger velocities). Every agent applies the same common
        scale in the same cycles (the verdict rounds), so their schedule clocks agree."""
        if self.gait is not None and dt > 0.0:
            self.gait_delay += float(dt)

    def teleop_active(self, now: float) -> bool:
        return self.teleop is not None and now - self.teleop_time <= self.teleop_timeout

    # -- the cycle ------------------------------------------------------------------------------
    def _ramp(self, v: np.ndarray, now: float) -> float:
        speed = float(np.linalg.norm(v))
        if self.accel <= 0.0 or speed == 0.0 or self._ramp_start is None:
            return 1.0
        return float(min(1.0, max(0.0, now - self._ramp_start) * self.accel / speed))

    def _teleop_value(self, now: float, contact: bool) -> Optional[np.ndarray]:
        target = self.teleop if (self.teleop_active(now) and not contact) else None
        return self._teleop_ramp.step(target, now, contact, self.accel)

    def active(self, now: float, contact: bool) -> ActiveCommands:
        """The commands to hold in the cycle starting at ``now``, and the gait reference."""
        cmds: list = []
        sources: list[str] = []
        tv = self._teleop_value(now, contact)
        if tv is not None:
            cmds.append(NodeVelocity(self.vertex, tuple(float(v) for v in tv)))
            sources.append('teleop')
        if self._task_expire is not None and now > self._task_expire:
            self._task = []                   # the expiry stays: a later task starts a new series
        for c in self._task:
            if isinstance(c, (NodeVelocity, ComVelocity)):
                v = np.asarray(c.velocity, dtype=float)
                val = tuple(float(u) for u in v * self._ramp(v, now))
                cmds.append(NodeVelocity(c.vertex, val) if isinstance(c, NodeVelocity)
                            else ComVelocity(val))
                sources.append(f'task {type(c).__name__}')
            elif isinstance(c, HoldCommand):
                cmds.append(c)
                sources.append('task hold')
            else:
                cmds.append(c)
        gait = None
        if self.gait is not None:
            gait = self.gait.reference(now - self.gait_delay)
            sources.append(f'gait {self.gait.name}')
        return ActiveCommands(cmds, gait, sources, bool(self._task) and self._allow_tip)
