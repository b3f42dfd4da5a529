"""The inputs a roller module accepts: validated, in sequence, into its command state (pure).

The node's topic callbacks (:mod:`roller_node.roller_node`) and the replay of recorded runs
(:mod:`roller_node.replay`) take planner tasks, gait schedules and teleop velocities through one
:class:`CommandIntake`, so a replay holds what the node held:

- a planner task (``planner/task``) is checked by :func:`roller_node.safety.validate_task` (kind,
  target, finite value under ``v_max``, not older than ``max_age``, sequence increasing);
- a gait schedule (``planner/gait``) by :func:`roller_node.safety.validate_gait` (sizes, finite
  knots, increasing times and sequence);
- a teleop Twist (``cmd_vel``) by :func:`roller_node.safety.validate_vertex_velocity` (finite,
  under ``v_max``, no z in 2D), and refused while the module's vertex is a foot
  (:meth:`roller_node.commands.CommandState.set_teleop`).

A rejected input raises :class:`roller_node.safety.CommandRejected` naming the topic and the
field, and changes nothing: the command state keeps what it held.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from truss_kinematics.model import Robot

from .commands import CommandState
from .safety import GaitData, validate_gait, validate_task, validate_vertex_velocity

__all__ = ['CommandIntake']


class CommandIntake:
    """Validated inputs of one module (module docstring).

    Parameters
    ----------
    robot : Robot
    state : CommandState
        The module's command state the accepted inputs go to.
    v_max : float
        Largest accepted commanded vertex / COM speed [m/s].
    max_age : float
        A task stamped longer ago than this is stale [s, node clock].
    cmd_vel_topic : str
        The teleop topic, named in rejections.

    Attributes
    ----------
    last_task_seq, last_gait_seq : int or None
        Sequence numbers of the last accepted task and gait schedule.
    task_allow_tip : bool
        The last accepted task may tip the robot (a greedy step).
    """

    def __init__(self, robot: Robot, state: CommandState, v_max: float, max_age: float,
                 cmd_vel_topic: str = 'cmd_vel') -> None:
        self.robot, self.state = robot, state
        self.v_max, self.max_age = float(v_max), float(max_age)
        self.cmd_vel_topic = cmd_vel_topic
        self.last_task_seq: int | None = None
        self.last_gait_seq: int | None = None
        self.task_allow_tip = False

    def take_task(self, fields: Mapping, now: float, allow_tip: bool = False) -> bool:
        """Accept a planner task (``fields``: :func:`roller_node.conversions.task_fields`) at
        node clock ``now`` [s]; ``allow_tip``: it may tip the robot. Returns whether it differs
        from the task held before (another kind, target or value).

        Raises
        ------
        CommandRejected
        """
        t = validate_task(**fields, n_vertices=self.robot.n, dim=self.robot.dim,
                          v_max=self.v_max, now=now, max_age=self.max_age,
                          last_sequence=self.last_task_seq)
        self.last_task_seq = t.sequence
        self.task_allow_tip = bool(allow_tip)
        prev = self.state.task
        self.state.set_task(t)
        return (prev is None or (prev.kind, prev.target) != (t.kind, t.target)
                or not np.allclose(prev.value, t.value))

    def take_gait(self, fields: Mapping) -> GaitData:
        """Accept a gait schedule (``fields``: :func:`roller_node.conversions.gait_fields`).

        Raises
        ------
        CommandRejected
        """
        g = validate_gait(**fields, robot_dim=self.robot.dim, robot_n=self.robot.n,
                          last_sequence=self.last_gait_seq)
        self.last_gait_seq = g.sequence
        self.state.set_gait(g)
        return g

    def take_teleop(self, linear: Sequence[float], angular: Sequence[float], now: float,
                    contact: bool) -> np.ndarray:
        """Accept a teleop velocity of the module's vertex at node clock ``now`` [s];
        ``contact``: the vertex is a foot. Returns the velocity (dim,) [m/s].

        Raises
        ------
        CommandRejected
        """
        v = validate_vertex_velocity(linear, angular, self.robot.dim, self.v_max,
                                     what=self.cmd_vel_topic)
        self.state.set_teleop(v, now, contact)
        return v
