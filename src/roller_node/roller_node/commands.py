"""The commands a module holds this cycle, from teleop, planner task and gait (pure).

:class:`CommandState` keeps the latest validated inputs and turns them, at the start of a control
cycle, into the velocity equalities this module holds (:class:`VertexCommand`), an optional
reference velocity for the tracking cost (gait schedules), and a hold reason (planner HOLD).

- teleop (``/module_<i>/cmd_vel``): ``x_dot_v = v`` for this module's own vertex, valid for
  ``teleop_timeout`` s after it arrived (teleop repeats its command); rejected while the vertex is
  a foot (a foot cannot move, the command would contradict ``x_dot_v = 0``);
- planner task: COM_VELOCITY -> ``M_com x_dot = v``; NODE_VELOCITY -> ``x_dot_target = v``;
  NODE_POSITION -> ``x_dot_target = (p - x_hat_target) / remaining``, capped at ``v_max``; HOLD ->
  hold; each until its duration ends (0 = until replaced);
- gait: ``x_dot_ref = dx_ref/dt + k_gait (x_ref(t) - x_hat)`` (piecewise-linear knots), each
  vertex's reference speed capped at ``v_max``, the reference moved rigidly in the ground plane
  onto the estimate's feet first (``admm_node.gait_tracking.anchor_to_feet``).

Velocity commands are ramped with the acceleration limit ``accel`` (m/s^2): a step of the
commanded velocity would change the consensus problem abruptly, and the warm-started ADMM needs
several cycles to agree again (the modules hold meanwhile); a ramp keeps the agents in agreement.
Teleop ramps up and down (its module alone holds it); a planner task ramps up from the stamp of
the first command of its series (same kind and target, not expired in between; the value may be
steered meanwhile), deterministically, so every module that received it holds the same value; a
task that ends or is replaced by another kind is dropped at once (that change makes the
collective hold until it agrees).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from admm_node.gait_tracking import ANCHOR_FOOT_HEIGHT, anchor_to_feet, tracking_velocity
from admm_node.vertex_commands import TeleopRamp

from .control_problem import VertexCommand
from .safety import (TASK_COM_VELOCITY, TASK_HOLD, TASK_NODE_POSITION, TASK_NODE_VELOCITY,
                     CommandRejected, GaitData, TaskData)

#: A vertex of the estimate this close to the ground is a foot [m] (the height tolerance of
#: :func:`admm_node.support_polygon.support_polygon`).
FOOT_TOL = 0.02

__all__ = ['CommandState', 'ActiveCommands']


@dataclass
class ActiveCommands:
    """What the module holds this cycle."""

    commands: list
    x_dot_ref: np.ndarray | None
    hold_reason: str
    sources: list


@dataclass
class CommandState:
    """Latest teleop, task and gait of one module.

    Attributes
    ----------
    vertex : int
        This module's vertex.
    teleop_timeout : float
        Seconds a teleop command stays valid [s].
    v_max : float
        Largest commanded vertex speed [m/s].
    gait_gain : float
        Position gain of the gait tracking reference [1/s].
    accel : float
        Acceleration limit of the velocity commands [m/s^2] (0: no ramp).
    foot_height : float or None
        The gait reference is anchored to the estimate's feet (vertices below this height [m]
        in both, :func:`admm_node.gait_tracking.anchor_to_feet`); None: tracked in world
        coordinates.
    """

    vertex: int
    teleop_timeout: float = 0.5
    v_max: float = 0.1
    gait_gain: float = 1.0
    accel: float = 0.05
    foot_height: float | None = ANCHOR_FOOT_HEIGHT
    teleop: np.ndarray | None = None
    _teleop_ramp: TeleopRamp = field(default_factory=TeleopRamp)
    _task_ramp_start: float | None = None
    teleop_time: float = -np.inf
    task: TaskData | None = None
    gait: GaitData | None = None
    gait_delay: float = 0.0
    _gait_waiting: bool = False

    def gait_finished(self, now: float) -> bool:
        """Whether the gait schedule is past its last knot at ``now`` (on the schedule's clock,
        ``now - gait_delay``): its reference is then the final shape, held still."""
        return self.gait is not None and now - self.gait_delay >= self.gait.end

    def pause_gait(self, dt: float) -> None:
        """The collective held for ``dt`` seconds: the gait schedule waits for it.

        A schedule is a function of time; a robot that held still (a hold, a failed consensus)
        is behind it, and chasing a reference that ran on would ask for ever larger velocities.
        So the schedule's clock stops while the collective holds: the reference is evaluated at
        ``now - gait_delay``. All modules hold in the same cycles (the verdict rounds), so their
        delays agree to within a cycle; the position gain absorbs the rest.
        """
        if self.gait is not None and dt > 0.0:
            self.gait_delay += float(dt)

    def gait_sync(self, now: float) -> np.ndarray | None:
        """``[sequence, -sequence, -s]`` of the schedule being tracked, ``s`` its clock at
        ``now`` (``now - start - gait_delay``): flooded by their maximum with the verdict, so
        every module learns the largest and smallest sequence and the slowest clock of the
        collective (:meth:`sync_gait_clock`); None without a gait."""
        g = self.gait
        if g is None:
            return None
        return np.array([float(g.sequence), -float(g.sequence), -(now - g.start - self.gait_delay)])

    def sync_gait_clock(self, flooded: np.ndarray | None, cycle_start: float) -> None:
        """One schedule clock for the collective: ``flooded`` is the maximum of every module's
        :meth:`gait_sync` over the cycle that started at ``cycle_start``. When every module
        tracks this schedule, the clock is set back to the slowest module's (start-up holds and
        the schedule's arrival leave the modules' clocks up to a few cycles apart; their
        references then differ). It is never moved forward."""
        g = self.gait
        if g is None or flooded is None:
            return
        seq_max, seq_min, s_min = float(flooded[0]), -float(flooded[1]), -float(flooded[2])
        if not (seq_max == seq_min == float(g.sequence) and np.isfinite(s_min)):
            return
        s_own = cycle_start - g.start - self.gait_delay
        if s_min < s_own:
            self.gait_delay += s_own - s_min

    def wait_for_robot(self, waiting: bool) -> None:
        """``waiting``: the schedule's clock stands still this cycle for a robot behind it
        (:meth:`gait_lag`); its reference is then the position feedback towards the
        schedule's point alone, without the schedule's own velocity (which would carry the
        robot on along the path while its clock stands)."""
        self._gait_waiting = bool(waiting)

    def gait_rolled(self, x_hat: np.ndarray) -> bool:
        """Whether the robot stands on the schedule's final feet: every vertex on the ground
        (below ``foot_height``) in the last knot is a foot of ``x_hat`` (n, 3; height within
        ``FOOT_TOL``, the support polygon's tolerance of :mod:`admm_node.support_polygon`); True
        without a gait, in 2D or without ``foot_height``.

        A greedy horizon ends with its roll. A schedule whose clock ran out before the robot
        rolled (it fell behind) is not done: the node keeps tracking it towards the roll
        (its support rows follow the reference) instead of holding its final shape over the
        old feet, where the reference pushed the centre of mass against the support edge and
        the collective stopped at common scale 0 until the planner gave up on the horizon
        (the 36-module robot, 20-25 s per horizon).
        """
        g = self.gait
        if g is None or self.foot_height is None or g.configurations.shape[2] != 3:
            return True
        final = np.flatnonzero(g.configurations[-1][:, 2] < self.foot_height)
        xh = np.asarray(x_hat, dtype=float).reshape(g.configurations.shape[1:])
        return bool(np.all(np.abs(xh[final, 2]) < FOOT_TOL))

    def gait_lag(self, now: float, x_hat: np.ndarray) -> float:
        """How far the robot is behind the gait schedule at ``now``: the horizontal distance
        [m] of the estimate's centre of mass ``c_hat`` from the reference's ``c_ref``, with the
        reference anchored to the estimate's feet (eq. FA) as in :meth:`active`; 0 without a
        gait or once it is finished.

        ``c = mean of the vertices`` (every vertex of an isoperimetric robot carries one
        roller's mass). :meth:`pause_gait` stops the schedule's clock while this exceeds the
        module's ``gait_lag_tol``, so a schedule waits for a robot that cannot keep up (a
        common scale below 1 for part of each cycle, tracking error) instead of running out
        before the robot reached its roll.
        """
        if self.gait is None or self.gait_finished(now):
            return 0.0
        x_ref, _ = self._gait_reference(now, x_hat)
        xh = np.asarray(x_hat, dtype=float).reshape(x_ref.shape)
        d = x_ref.mean(axis=0)[:2] - xh.mean(axis=0)[:2]
        return float(np.hypot(d[0], d[1]))

    def _gait_reference(self, now: float, x_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(x_ref, x_dot_ref)`` (n, dim) of the schedule at ``now`` on its own clock
        (``now - gait_delay``), moved onto the estimate's feet (eq. FA) with ``foot_height``."""
        x_ref, xd_ref = self.gait.reference(now - self.gait_delay)
        if self.foot_height is not None:
            x_ref, xd_ref = anchor_to_feet(x_ref, xd_ref, x_hat, self.foot_height)
        return x_ref, xd_ref

    def set_teleop(self, v: np.ndarray, now: float, contact: bool) -> None:
        """Accept a validated teleop velocity for the own vertex.

        Raises
        ------
        CommandRejected
            When the vertex is a foot and ``v`` is not zero.
        """
        if contact and np.any(np.asarray(v) != 0.0):
            raise CommandRejected(f'cmd_vel: vertex {self.vertex} is a foot (in ground contact) '
                                  'and cannot move; command rejected')
        self.teleop = np.asarray(v, dtype=float).copy()
        self.teleop_time = now

    def set_task(self, task: TaskData) -> None:
        prev = self.task
        # the ramp restarts only when a new series of commands begins (other kind or target, or
        # the previous one had expired); a planner steering its velocity every few 100 ms keeps
        # its ramp
        same = (prev is not None and (prev.kind, prev.target) == (task.kind, task.target)
                and not prev.expired(task.stamp))
        if not same:
            self._task_ramp_start = task.stamp
        self.task = task

    def _ramp_factor(self, v: np.ndarray, now: float) -> float:
        speed = float(np.linalg.norm(v))
        if self.accel <= 0.0 or speed == 0.0 or self._task_ramp_start is None:
            return 1.0
        return float(min(1.0, max(0.0, now - self._task_ramp_start) * self.accel / speed))

    def _teleop_value(self, now: float, contact: bool) -> np.ndarray | None:
        target = self.teleop if (self.teleop_active(now) and not contact) else None
        return self._teleop_ramp.step(target, now, contact, self.accel)

    def set_gait(self, gait: GaitData) -> None:
        self.gait = gait
        self.gait_delay = 0.0
        self._gait_waiting = False

    def teleop_active(self, now: float) -> bool:
        return self.teleop is not None and now - self.teleop_time <= self.teleop_timeout

    def active(self, now: float, x_hat: np.ndarray, contact: bool) -> ActiveCommands:
        """The commands to hold in the cycle starting at ``now`` (node clock, seconds)."""
        cmds: list[VertexCommand] = []
        sources: list[str] = []
        tv = self._teleop_value(now, contact)
        if tv is not None:
            cmds.append(VertexCommand('teleop', self.vertex, tv))
            sources.append('teleop')
        hold = ''
        t = self.task
        if t is not None and t.expired(now):
            self.task = t = None
        if t is not None:
            if t.kind == TASK_HOLD:
                hold = f'planner hold (task sequence {t.sequence})'
            elif t.kind == TASK_COM_VELOCITY:
                cmds.append(VertexCommand('com', -1, t.value * self._ramp_factor(t.value, now)))
                sources.append('task COM_VELOCITY')
            elif t.kind == TASK_NODE_VELOCITY:
                cmds.append(VertexCommand('node', t.target,
                                          t.value * self._ramp_factor(t.value, now)))
                sources.append(f'task NODE_VELOCITY {t.target}')
            elif t.kind == TASK_NODE_POSITION:
                remaining = max(t.stamp + t.duration - now, 1e-3)
                v = (t.value - np.asarray(x_hat)[t.target]) / remaining
                speed = float(np.linalg.norm(v))
                if speed > self.v_max:
                    v = v * (self.v_max / speed)
                cmds.append(VertexCommand('node', t.target, v))
                sources.append(f'task NODE_POSITION {t.target}')
        x_dot_ref = None
        if self.gait is not None:
            x_ref, xd_ref = self._gait_reference(now, x_hat)    # anchored to the feet (eq. FA)
            if self._gait_waiting:
                xd_ref = np.zeros_like(xd_ref)
            # eq. (GT) of admm_node.gait_tracking: position feedback, each vertex's reference
            # speed capped at v_max
            x_dot_ref = tracking_velocity(x_ref, xd_ref, x_hat, self.gait_gain, self.v_max)
            sources.append(f'gait {self.gait.name}')
        return ActiveCommands(cmds, x_dot_ref, hold, sources)
