"""``roller_node``: one ROS 2 node per roller module of an isoperimetric robot (chapters 3-4).

Run one per module, in the namespace ``module_<i>`` (``ros2 run roller_node roller_node --ros-args
-r __ns:=/module_<i> -p robot_file:=<yaml> -p module_id:=<i>``, defaults in
``share/roller_node/config/roller_node.yaml``); the node is ``/module_<i>/roller_node``. Its own
topics are relative (``status`` is ``/module_<i>/status``); the neighbours' and the planner's lie
in the parent namespace. Each control cycle (on the node clock, so ``use_sim_time`` works) the
module:

1. reads its latest ``/module_<i>/measurement`` (encoder, relative positions of the vertices at the
   other ends of its two tube edges, contact);
2. runs ``est_iterations`` rounds of consensus ADMM estimation of the whole shape (eq. 4.21) with
   its physical neighbours over ``/module_<j>/admm`` (warm-started and predicted from the
   last cycle);
3. runs ``ctrl_iterations`` rounds of consensus ADMM on the vertex velocities ``x_dot`` (eqs.
   4.23, 4.26-4.30, warm-started), holding only its own constraints and the commands it received;
4. converts the agreed ``x_dot`` into its own roller velocity ``s_dot`` (eq. 3.14), integrates it
   into a position reference along the tube and runs the PID (:mod:`roller_node.pid`) with ``s_dot``
   as feed-forward (the default gains are 0: the agreed rate alone, see :mod:`roller_node.pid`);
5. publishes ``/module_<i>/motor_cmd`` (active modules only; passive modules never command a
   motor) and ``/module_<i>/status``.

It holds (zero motor command, ``hold = true``, reason in the command and the status) when its
measurement is stale, a neighbour is silent, a round does not complete, a neighbour aborted the
cycle, the consensus disagrees by more than ``consensus_tol``, or the planner says HOLD. A hold
aborts the cycle for the neighbours too, so the collective holds together. Bad inputs (NaN, inf,
out of range, stale) are rejected with a logged reason and never move the robot.

Subscribes: ``/module_<i>/measurement``, ``/module_<j>/admm`` (neighbours), ``/module_<i>/cmd_vel``
(geometry_msgs/Twist, this vertex's world velocity), ``/planner/task``, ``/planner/gait``; the
``admm`` topics only from the neighbours' own nodes, the commands only from the nodes
``command_publishers`` / ``teleop_publishers`` name (:mod:`admm_node.command_topics`).
Publishes: ``/module_<i>/admm``, ``/module_<i>/motor_cmd``, ``/module_<i>/status``.
"""
from __future__ import annotations

import collections
import math
from dataclasses import replace
import time

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from geometry_msgs.msg import Twist
from truss_msgs.msg import GaitSchedule, ModuleMeasurement, ModuleStatus, MotorCommand, TaskCommand

from admm_node.command_topics import (
    COMMAND_PARAMS,
    SYNC_COMMAND_PARAMS,
    CommandInbox,
    CommandTopics,
)
from admm_node import flooding
from admm_node.exchange import AdmmExchange
from admm_node.owned_topics import OwnedTopics
from admm_node.rounds import SYNC_USER, apply_time
from admm_node.cycle_numbers import next_cycle
from admm_node.sender_faults import FaultMonitor, MessageCheck, clock_cycle
from truss_kinematics.model import RobotModelError, shared_robot
from truss_util import qos, topics
from truss_util.throttle import ReasonThrottle
from truss_util.cpu_policy import CPU_POLICIES
from truss_util.executors import EXECUTOR_KINDS
from truss_util.node_main import run_node
from truss_util.params import Param, declare_parameters
from truss_util.stamps import seconds_reader

from . import conversions as cv
from .agent import (ESTIMATE_METHODS, ModuleAgent, catch_up_rounds,
                    measured_vertices)
from .command_intake import CommandIntake
from .commands import CommandState
from .cycle import CycleMachine, Finished, Out
from .motor_drive import MotorDrive
from .pid import PidGains
from .settings import ControlModes, agent_settings
from .safety import CommandRejected, HoldMonitor

__all__ = ['RollerNode', 'main']

#: Cycle-start intervals the barrier rate looks back on (admm_node.safe_scale.hold_gamma).
HOLD_WINDOW = 5


PARAMS = {
    'robot_file': Param('', 'robot description YAML (or library name)', read_only=True),
    'module_id': Param(0, 'this module id (tube by tube, stop by stop); the node runs in the '
                       'namespace module_<id>', (0, 100000), read_only=True),
    'cycle_rate': Param(10.0, 'control cycle rate on the node clock [Hz]', (0.1, 200.0)),
    'estimate_method': Param('flooded', "the shape estimate: 'flooded' (every module floods its "
                             'measurements over the module graph and solves eq. 4.21 centrally, '
                             'the same on every module: admm_node.flooded_estimate) or '
                             "'admm' (consensus ADMM on eq. 4.21, then the agreement rounds); "
                             'every module of a collective must use the same', read_only=True,
                             choices=ESTIMATE_METHODS),
    'est_iterations': Param(4, "ADMM estimation rounds per cycle (before the agreement rounds; "
                            "estimate_method 'admm')", (0, 1000)),
    'est_catchup_iterations': Param(12, 'extra ADMM estimation rounds in a cycle after a cycle '
                                    'the collective agreed to stop (common scale 0, e.g. the '
                                    'estimate lagging a tip): the motion is 0 anyway, so the '
                                    'cycle spends its time on the estimate (-1: from the module '
                                    "graph's diameter, roller_node.agent.catch_up_rounds: 12 on "
                                    "the octahedron, 48 on the 36-module robot; "
                                    "estimate_method 'admm' only)", (-1, 1000)),
    'ctrl_iterations': Param(10, 'ADMM control rounds per cycle (before the agreement rounds)',
                             (1, 1000)),
    'agreement': Param(True, 'end each ADMM phase with agreement rounds, so every module '
                       'applies the same estimate and motion', read_only=True),
    'agreement_method': Param('auto', flooding.METHOD_HELP, read_only=True,
                              choices=flooding.METHODS),
    'estimate_lead': Param(1.0, 'the estimate targets the time the motion is applied: this many '
                           'cycle periods after the cycle start (measurements carried forward '
                           'along the agreed motion; 0: off)', (0.0, 10.0)),
    'residual_stop': Param(0.06, 'stop the collective (common scale 0) while a measured relative '
                           'position differs from the agreed estimate by more than this [m]; '
                           'about 6 sigma of the default sensor noise', (1e-4, 100.0)),
    'speed_margin': Param(0.9, 'the common motion scale keeps every roller under speed_margin * '
                          'max_speed', (0.05, 1.0)),
    'est_alpha_p': Param(1.0, 'estimation consensus penalty alpha_p', (1e-6, 1e6)),
    'est_alpha_r': Param(10.0, 'estimation constraint penalty alpha_r', (1e-6, 1e6)),
    'ctrl_alpha_p': Param(0.3, 'control consensus penalty alpha_p', (1e-6, 1e6)),
    'ctrl_alpha_r': Param(3.0, 'control constraint penalty alpha_r', (1e-6, 1e6)),
    'consensus_tol': Param(2e-3, 'hold when the final disagreement with a neighbour exceeds this '
                           '[m/s]', (1e-9, 10.0)),
    'verdict_rounds': Param(-1, 'rounds flooding the agreement verdict so all modules move or hold '
                            'together (-1: the module graph diameter)', (-1, 1000)),
    'pid_kp': Param(0.0, 'PID proportional gain [1/s] (0: the agreed rate alone, which keeps '
                    'every barrier row; a position correction is a motion no row checked)',
                    (0.0, 1e3)),
    'pid_ki': Param(0.0, 'PID integral gain [1/s^2] (0: see pid_kp)', (0.0, 1e3)),
    'pid_kd': Param(0.0, 'PID derivative gain (on measurement) [-]', (0.0, 1e3)),
    'pid_tau_d': Param(0.0, 'PID derivative filter time constant [s]', (0.0, 10.0)),
    'max_speed': Param(0.1, 'roller speed limit (PID output saturation) [m/s]', (1e-4, 10.0)),
    'max_vertex_speed': Param(0.3, 'largest accepted commanded vertex / COM speed [m/s]; the '
                              'common motion scale also keeps every vertex of the realised '
                              'motion under it (roller_node.realised)', (1e-4, 10.0)),
    'teleop_timeout': Param(0.5, 'a teleop Twist is valid this long after it arrived [s, node '
                            'clock]', (0.01, 60.0)),
    'command_max_age': Param(1.0, 'planner commands stamped longer ago are stale [s, node clock]',
                             (0.01, 3600.0)),
    'measurement_timeout': Param(0.5, 'hold when the measurement is older than this [s, node '
                                 'clock]', (0.01, 60.0)),
    'measurement_timeout_wall': Param(2.0, 'hold when no measurement arrived for this long [s, '
                                      'wall] (catches a stalled sensor or simulator clock)',
                                      (0.01, 600.0)),
    'neighbour_timeout': Param(0.5, 'a neighbour not heard for this long is silent [s, wall]',
                               (0.01, 60.0)),
    **SYNC_COMMAND_PARAMS,     # sync_commands, command_lead (admm_node.command_topics)
    'overrun_stop': Param(2.0, 'stop the motor (zero command) while a cycle has run longer than '
                          'this many periods on the node clock; the next agreed cycle moves again',
                          (1.0, 1000.0)),
    'round_timeout': Param(0.5, 'abort the cycle when a round waits longer than this [s, wall]',
                           (0.01, 60.0)),
    'cycle_window': Param(5, 'cycle numbers derive from the node clock (floor(t / period)): a '
                          'neighbour message claiming a cycle more than 2 ahead of the clock, or '
                          'more than this many behind both the clock and the own cycle, is a '
                          'fault of its sender', (3, 1000), read_only=True),
    'fault_hold': Param(0.5, 'hold while a neighbour sent a faulty ADMM message (non-finite, '
                        'absurd, wrong length, far from the clock cycle, replayed) within this '
                        'long [s, wall]', (0.0, 60.0), read_only=True),
    **COMMAND_PARAMS,          # command_publishers, teleop_publishers (admm_node.command_topics)
    'w_edge': Param(1.0, 'weight of ||R x_dot||^2 (eq. 4.23)', (0.0, 1e6)),
    'w_edge_tracking': Param(0.01, 'weight of ||R x_dot||^2 while tracking a gait', (0.0, 1e6)),
    'w_track': Param(1.0, 'weight of the gait tracking term', (0.0, 1e6)),
    'command_accel': Param(0.05, 'acceleration limit (ramp) of commanded velocities [m/s^2]; 0: '
                           'none', (0.0, 100.0)),
    'gait_gain': Param(1.0, 'gait position gain [1/s]', (0.0, 100.0)),
    'gait_lag_tol': Param(0.1, 'the gait schedule waits (its clock stops) while the centre '
                          'of mass of the estimate is further than this from the '
                          "schedule's [m]; 0: the schedule runs on regardless", (0.0, 10.0)),
    'executor': Param('events', "'events' (rclpy.experimental.EventsExecutor, about 2x the cycle "
                      "rate here) or 'single' (SingleThreadedExecutor)", read_only=True,
                      choices=EXECUTOR_KINDS),
    'cpu_policy': Param('normal', "Linux scheduling policy of the process: 'normal', 'batch' or "
                        "'idle' (SCHED_BATCH: more ADMM rounds per second when a whole "
                        "collective shares a small machine; truss_util.cpu_policy)", read_only=True,
                        choices=tuple(CPU_POLICIES)),
    'safety_filter': Param(True, 'filter the agreed motion onto every barrier row of the '
                           'collective in the roller rates, the same on every module, before '
                           'the common scale (roller_node.safety_filter)'),
    'barrier_gamma': Param(2.0, 'feasibility barrier rate: J_g x_dot <= -gamma g [1/s]',
                           (0.0, 100.0)),
    'buffer_rigidity': Param(0.006, 'rigidity barrier buffer: how far above the rigidity '
                             'index limit the barrier aims (the common scale enforces half); it '
                             "covers the estimate's error in the index (0.0035 let the 36-module "
                             'robot cross the limit)', (0.0, 1.0)),
}


class RollerNode(Node):
    """One roller module (see the module docstring for the cycle and the topics)."""

    def __init__(self, node_name: str = topics.ROLLER_NODE, *, local_bus=None, io_node=None,
                 external_tick: bool = False, **kwargs) -> None:
        """``local_bus``: the process's :class:`admm_node.local_bus.LocalBus` (an
        ``agent_container`` gives one to all its nodes); ``io_node``: a node spun in another
        thread that takes this node's measurement and command subscriptions (the container's
        :class:`truss_bringup.container.ClockThread`); ``external_tick``: no cycle timer of its
        own, the container calls :meth:`cycle_tick` of all its modules at once
        (:class:`truss_bringup.container.CycleTicker`); ``kwargs`` go to ``rclpy.node.Node``."""
        super().__init__(node_name, **kwargs)
        self.external_tick = bool(external_tick)
        params = declare_parameters(self, PARAMS)
        self._clock_s = seconds_reader(self.get_clock())    # node clock [s], read per message
        gp = params.__getitem__
        robot_file = gp('robot_file')
        if not robot_file:
            raise ValueError('parameter robot_file: empty (give -p robot_file:=<yaml>)')
        try:
            self.robot = shared_robot(robot_file)
        except RobotModelError as exc:
            raise ValueError(f'parameter robot_file: {exc}') from None
        if not self.robot.is_isoperimetric:
            raise ValueError(f'parameter robot_file: {robot_file} has no tubes (roller_node runs '
                             'isoperimetric robots)')
        self.module_id = int(gp('module_id'))
        if not 0 <= self.module_id < self.robot.n_modules:
            raise ValueError(f'parameter module_id: {self.module_id} out of range 0..'
                             f'{self.robot.n_modules - 1} for {robot_file}')
        self.agent_name = topics.module_name(self.module_id)
        topics.check_agent_namespace(self.get_namespace(), self.agent_name, 'module_id')
        self.module = self.robot.modules[self.module_id]
        self.period = 1.0 / gp('cycle_rate')
        self.modes = ControlModes.from_params(params)      # roller_node.settings
        settings = agent_settings(params)
        self.agent = ModuleAgent(self.robot, self.module_id, settings)
        vr = int(gp('verdict_rounds'))
        if vr < 0:
            from admm_node.graphs import module_graph
            vr = module_graph(self.robot).diameter()       # structure, known from the robot file
        self.machine = CycleMachine(self.agent, round_timeout=gp('round_timeout'),
                                    consensus_tol=gp('consensus_tol'), verdict_rounds=vr)
        self.monitor = HoldMonitor(measurement_timeout=gp('measurement_timeout'),
                                   neighbour_timeout_wall=gp('neighbour_timeout'),
                                   disagreement_tol=gp('consensus_tol'),
                                   neighbours=self.agent.neighbours)
        self.cmds = CommandState(vertex=self.module.vertex, teleop_timeout=gp('teleop_timeout'),
                                 v_max=gp('max_vertex_speed'), gait_gain=gp('gait_gain'),
                                 accel=gp('command_accel'))
        self.drive = MotorDrive(PidGains(kp=gp('pid_kp'), ki=gp('pid_ki'), kd=gp('pid_kd'),
                                         u_max=gp('max_speed'), tau_d=gp('pid_tau_d')))
        self._gait_lag_tol = gp('gait_lag_tol')
        # neighbour vertices this module measures (other ends of its two tube edges)
        v = self.module.vertex
        self._nb_vertices = measured_vertices(self.robot, self.module_id)
        # recent cycle-start intervals [s]
        self._intervals: collections.deque = collections.deque(maxlen=HOLD_WINDOW)
        # state
        self.meas = None
        self._ready = False
        self._prev_start: float | None = None      # node-clock start of the previous cycle
        # finished cycles not handled yet: _finish starts the next due cycle, which may finish at
        # once (a hold), so they are handled in a loop, not by recursion (a node many cycles
        # behind the clock would otherwise exceed the recursion limit)
        self._pending: collections.deque[Finished] = collections.deque()
        self._draining = False
        self._prev_result = None                   # CycleResult of the previous cycle if it moved
        self._prev_scale = 1.0                     # the common scale applied in that cycle
        self._cycle_start_wall = 0.0
        self._cycle_start = 0.0
        self._cycle_meas = None
        self._cycle_x_dot_ref = None
        self._hold_reason = 'starting (waiting for neighbours and a measurement)'
        self._logged_reason = None
        self._hold_logged = False      # the hold of _logged_reason was logged (_logs_hold)
        self._last_teleop_logged = None
        self._throttle = ReasonThrottle(1.0)
        self._meas_wall = -math.inf
        self._meas_timeout_wall = gp('measurement_timeout_wall')
        self._overrun_stop = gp('overrun_stop') * self.period
        self._lead = gp('estimate_lead') * self.period
        self._sync_commands = bool(gp('sync_commands'))
        self._command_lead = float(gp('command_lead'))
        self._catchup_iterations = int(gp('est_catchup_iterations'))
        if self._catchup_iterations < 0:
            from admm_node.graphs import module_graph
            self._catchup_iterations = catch_up_rounds(module_graph(self.robot).diameter())
        self._catchup = False      # the last cycle completed with the agreed scale 0
        self._aborted = False      # the last cycle was aborted (admm_node.cycle_numbers)
        self._stopped_cycle = -1                   # cycle whose overrun stopped the motor
        self._stall_hold_wall = -math.inf
        self.cycles_run = 0
        self.cycles_held = 0
        self.overruns = 0
        # wiring
        self.pub_status = self.create_publisher(ModuleStatus, 'status', qos.QOS_STATUS)
        self.pub_motor = None
        if not self.module.passive:
            self.pub_motor = self.create_publisher(MotorCommand, 'motor_cmd', qos.QOS_COMMAND)
        self._meas_topic = topics.fq('measurement', self.get_namespace())
        # in a container the measurements arrive in its I/O thread (io_node: the container's
        # truss_bringup.container.ClockThread), not behind the control cycles of its executor
        (self if io_node is None else io_node).create_subscription(
            ModuleMeasurement, self.resolve_topic_name('measurement'), self._on_measurement,
            qos.QOS_SENSOR)
        # the shared synchronous exchange (admm_node.exchange over admm_node.rounds): raw CDR,
        # round timeouts on the wall clock, every accepted message feeds the silence monitor
        # only the owner speaks on its topic (publisher GIDs of the graph), and what it says is
        # checked (admm_node.sender_faults); cycle numbers are judged against the node clock
        self._cycle_window = int(gp('cycle_window'))
        self.faults = FaultMonitor(gp('fault_hold'))
        # and on the command topics, only the nodes the parameters name
        self.owned_topics = OwnedTopics(self)
        # in a container they too arrive in its I/O thread, and wait in the inbox for this
        # node's next timer callback (admm_node.command_topics says why)
        self.inbox = CommandInbox()
        on = (lambda f: f) if io_node is None else self.inbox.wrap
        self._command_topics = self.owned_topics if io_node is None else OwnedTopics(io_node)
        self.commands = CommandTopics(self._command_topics, gp('command_publishers'),
                                      gp('teleop_publishers'), on_task=on(self._on_task),
                                      on_gait=on(self._on_gait), on_cmd_vel=on(self._on_cmd_vel),
                                      warn=on(self._warn_once_per_second),
                                      agent_name=self.agent_name, agent_node=self)
        self.intake = CommandIntake(self.robot, self.cmds, gp('max_vertex_speed'),
                                    gp('command_max_age'),
                                    self.commands.cmd_vel_topic)
        self.exchange = AdmmExchange(
            self, self.agent_name, self.module_id,
            {j: topics.module_name(j) for j in self.agent.neighbours}, self.machine.rounds,
            lambda d: self._handle([], [CycleMachine.finished(d)]), liveliness_lease=0.0,
            now=time.monotonic, on_heard=lambda j: self.monitor.heard(j, time.monotonic()),
            owner_node=topics.ROLLER_NODE,
            check=MessageCheck(self.agent.nv, self.robot.n_modules, behind=self._cycle_window,
                               lengths=self.agent.message_lengths(self.agent.nv)),
            cycle_clock=self._clock_cycle, on_fault=self._on_fault, on_foreign=self._on_foreign,
            owned=self.owned_topics, local_bus=local_bus)
        self.pub_admm = self.exchange.publisher
        if not self.external_tick:
            self.create_timer(self.period, self._on_cycle_timer)
        self.create_timer(0.05, self._on_watchdog, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f'{self.agent_name}: vertex {v}, tube {self.module.tube} stop {self.module.stop}'
            f'{" (passive)" if self.module.passive else ""}, neighbours '
            f'{[f"module_{j}" for j in self.agent.neighbours]}, cycle {1.0 / self.period:g} Hz, '
            f'estimate {settings.estimate_method} ({self.agent.estimation_rounds} rounds), '
            f'control ADMM {settings.ctrl_iterations} rounds, '
            f'{self.agent.agreement_rounds} agreement rounds per phase, {vr} verdict rounds, '
            f'{self.commands.describe()}')

    def destroy_node(self) -> None:
        """Also destroys the raw (GID) subscriptions, waitables rclpy's destroy_node leaves."""
        self.exchange.destroy()
        self.owned_topics.destroy()
        if self._command_topics is not self.owned_topics:
            self._command_topics.destroy()
        super().destroy_node()

    # ------------------------------------------------------------------------------------------
    def _now(self) -> float:
        return self._clock_s()

    def _clock_cycle(self) -> int | None:
        """The cycle the node clock is in (None before the clock runs: sim time at 0)."""
        now = self._now()
        return clock_cycle(now, self.period) if now > 0.0 else None

    def _on_foreign(self, j: int, gid: bytes) -> None:
        self._warn_once_per_second(self.exchange.foreign_text(j, gid))

    def _dropped(self) -> int:
        """Foreign messages dropped on every owned topic (ModuleStatus.dropped_foreign)."""
        n = self.owned_topics.dropped
        if self._command_topics is not self.owned_topics:
            n += self._command_topics.dropped
        return n

    def _on_fault(self, j: int, reason: str) -> None:
        """A neighbour's own publisher sent a bad message: hold while it does."""
        now_wall = time.monotonic()
        self.faults.fault(j, reason, now_wall)
        self._warn_once_per_second(f'{self.agent_name}: faulty message from '
                                   f'{topics.module_name(j)}: {reason}')
        if self.machine.active:
            self._handle(*self.machine.abort(self._fault_reason(now_wall), [j]))

    def _fault_reason(self, now_wall: float) -> str:
        return self.faults.describe(now_wall, topics.module_name)

    def _handle(self, outs: list[Out], fins: list[Finished]) -> None:
        self.exchange.send(outs)
        self._pending.extend(fins)
        if self._draining:
            return                      # the loop below (further up the stack) takes them
        self._draining = True
        try:
            while self._pending:
                self._finish(self._pending.popleft())
        finally:
            self._draining = False

    # -- inputs --------------------------------------------------------------------------------
    def _on_measurement(self, msg: ModuleMeasurement) -> None:
        try:
            m = cv.measurement_from_msg(msg, self.module_id, self.module.vertex, self._nb_vertices,
                                        self.robot.dim, self._meas_topic)
        except cv.MeasurementError as exc:
            self._warn_once_per_second(f'measurement rejected: {exc}')
            return
        self.meas = m
        self.monitor.measurement(m.stamp)
        self._meas_wall = time.monotonic()

    def _on_cmd_vel(self, msg: Twist) -> None:
        lin, ang = cv.twist_components(msg)
        contact = bool(self.meas.contact) if self.meas is not None else False
        try:
            v = self.intake.take_teleop(lin, ang, self._now(), contact)
        except CommandRejected as exc:
            self._warn_once_per_second(str(exc))
            return
        key = tuple(np.round(v, 6))
        if key != self._last_teleop_logged:
            self._last_teleop_logged = key
            self.get_logger().info(f'teleop command received on {self.intake.cmd_vel_topic}: '
                                   f'vertex {self.module.vertex} velocity {list(key)} m/s')

    def _warn_once_per_second(self, text: str) -> None:
        """Log a rejection; the same reason (up to its numbers) at most once per wall second."""
        if self._throttle(text):
            self.get_logger().warning(text)

    def _on_task(self, msg: TaskCommand) -> None:
        try:
            changed = self.intake.take_task(cv.task_fields(msg), self._now(),
                                            bool(getattr(msg, 'allow_tip', False)))
        except CommandRejected as exc:
            self._warn_once_per_second(str(exc))
            return
        if changed:
            t = self.cmds.task
            self.get_logger().info(f'task {t.kind_name} accepted (sequence {t.sequence}, target '
                                   f'{t.target}, value {np.round(t.value, 4).tolist()})')

    def _on_gait(self, msg: GaitSchedule) -> None:
        try:
            g = self.intake.take_gait(cv.gait_fields(msg))
        except CommandRejected as exc:
            self._warn_once_per_second(str(exc))
            return
        self.get_logger().info(f'gait {g.name!r} accepted (sequence {g.sequence}, '
                               f'{len(g.times)} knots)')

    # -- cycle ---------------------------------------------------------------------------------
    def _check_ready(self, now_wall: float) -> bool:
        if self._ready:
            return True
        if self.meas is not None and self.exchange.matched():
            self._ready = True
            self.monitor.start(now_wall)
            self.get_logger().info(f'{self.agent_name}: all {len(self.agent.neighbours)} '
                                   f'neighbours present ({self.exchange.local_word()}), '
                                   'starting control cycles')
        return self._ready

    def _on_cycle_timer(self) -> None:
        self.cycle_tick(self._now(), time.monotonic())

    def cycle_tick(self, now: float, now_wall: float) -> None:
        """The cycle timer: start the cycle that is due at node clock ``now`` [s] unless one
        is running (``now_wall``: ``time.monotonic()``). A container of modules calls it for
        all of them with one clock reading, so that they number their cycles alike."""
        if not self._check_ready(now_wall):
            self._status(now, -1, self._hold_reason, 0, 0, math.nan, math.nan, 0.0)
            return
        if self.machine.active:
            self.overruns += 1
            return
        self._maybe_start(now, now_wall)

    def _maybe_start(self, now: float, now_wall: float) -> None:
        if self.machine.active:
            return
        # cycle numbers derive from the clock (admm_node.cycle_numbers: every module applies
        # the same rule, back on the clock after an aborted cycle)
        cycle = next_cycle(self.machine.cycle, now, self.period,
                           max(self.machine.buffer.latest_cycle.values(), default=-1),
                           self._aborted)
        if cycle is None:
            return                  # early: wait for the clock
        self.inbox.drain()          # commands taken in the container's I/O thread
        # advance the reference and the estimate by the time since the previous cycle start
        if self._prev_start is not None:
            dt = now - self._prev_start
            self._intervals.append(dt)
            if dt > 0.0 and self._prev_result is not None:
                self.agent.predict(self._prev_result.motion, dt)    # what the shape did
                self.drive.advance(self._prev_result.s_dot, dt)
                # the collective moved at this fraction of the planned motion: the gait
                # schedule's clock advances by as much, and not at all for a robot behind it
                pause = dt if self._behind_gait(now) else (1.0 - self._prev_scale) * dt
                if pause > 0.0:
                    self.cmds.pause_gait(pause)
            elif dt > 0.0:
                self.cmds.pause_gait(dt)      # the previous cycle held: the schedule waits
                self.agent.forget_motion()
                self._behind_gait(now)        # and its reference knows whether it waits
        meas = self.meas
        contact = bool(meas.contact) if meas is not None else False
        reason = self.monitor.measurement_reason(now)
        causes = None
        active = self.cmds.active(now, self.agent.x_hat, contact)
        faulty = self.faults.faulty(now_wall)
        if not reason and faulty:
            reason, causes = self._fault_reason(now_wall), sorted(faulty)
        if not reason:
            reason = active.hold_reason
        # a finished schedule is held once the robot has rolled as it planned
        # (CommandState.gait_rolled); before, it is still tracked towards the roll
        ref = active.x_dot_ref is not None
        done = ref and self.cmds.gait_finished(now) and self.cmds.gait_rolled(self.agent.x_hat)
        tip = self.cmds.task is not None and self.intake.task_allow_tip
        ctrl = self.modes.slowed(self.modes.select(reference=ref, finished=done, tipping_task=tip),
                                 self._intervals)
        if self.agent.settings.control is not ctrl:
            self.agent.settings = replace(self.agent.settings, control=ctrl)
        self._cycle_start = now
        self._cycle_start_wall = now_wall
        self._cycle_meas = meas
        self._cycle_x_dot_ref = active.x_dot_ref
        # after a cycle the collective agreed to stop (scale 0: the same on every module), the
        # next one runs est_catchup_iterations more estimation rounds on every module
        extra = self._catchup_iterations if self._catchup else 0
        self.monitor.cycle_started(now_wall)
        self.exchange.begin_cycle()
        self._handle(*self.machine.start(cycle, meas, now_wall, active.commands, active.x_dot_ref,
                                         hold_reason=reason, causes=causes,
                                         t_target=now + self._lead if self._lead > 0.0 else None,
                                         sync=self.cmds.gait_sync(now), extra_est=extra,
                                         t_start=now, clock=self._now))

    def _behind_gait(self, now: float) -> bool:
        """Whether the estimate is more than ``gait_lag_tol`` behind the gait schedule at
        ``now`` (:meth:`CommandState.gait_lag`); the schedule's reference this cycle waits for the
        robot if so (:meth:`CommandState.wait_for_robot`)."""
        behind = self._gait_lag_tol > 0.0 and \
            self.cmds.gait_lag(now, self.agent.x_hat) > self._gait_lag_tol
        self.cmds.wait_for_robot(behind)
        return behind

    def _finish(self, f: Finished) -> None:
        now = self._now()
        dt_wall = time.monotonic() - self._cycle_start_wall
        res = f.result
        reason = f.reason
        if res is not None and not reason:
            reason = self.monitor.consensus_reason(res.disagreement, True)
        if res is not None and not reason and f.scale <= 0.0:
            # an agreed stop (a module's measurements contradict the estimate, or a barrier row
            # allows no motion): the motor stops, the PID does not pull towards a stale reference
            reason = ('collective stopped: ' + res.stop_reason if res.stop_reason
                      else 'collective stopped (common motion scale 0)')
            if not res.stop_reason and res.scale <= 0.0 and res.limiting:
                reason += f'; here: {res.limiting}'     # this module's row that allows none
        prev_start = self._prev_start
        self._prev_start = self._cycle_start
        self.cmds.sync_gait_clock(None if f.sync is None else f.sync[SYNC_USER:SYNC_USER + 3],
                                  self._cycle_start)      # ModuleCycle.finish, verdict_sync
        self._catchup = res is not None and f.scale <= 0.0
        self._aborted = res is None
        if res is None:
            # the rounds of an aborted cycle ended at different iterations on different modules:
            # the next cycle starts both ADMM agents cold (the estimate is kept; AgreedPhases.reset)
            self.agent.reset()
        apply_at = self._apply_at(f, now)
        if reason:
            # an agreed stop waits for the cycle's apply_at like a motion; any other hold is at once
            self._hold(now, reason, apply_at if res is not None and f.scale <= 0.0 else None)
            self._prev_result = None
            dis = res.disagreement if res is not None else math.nan
            prim = res.primal if res is not None else math.nan
            self._status(now, f.cycle, reason, f.est_iterations, f.ctrl_iterations, dis, prim,
                         dt_wall)
            self.cycles_held += 1
        else:
            self._prev_result = res
            self._prev_scale = f.scale
            if res.stop_reason:
                self._warn_once_per_second(
                    f'{self.agent_name}: collective stopped: {res.stop_reason}')
            u = 0.0
            if self.pub_motor is not None:
                dt = self._cycle_start - prev_start if prev_start is not None else self.period
                u = self.drive.command(self._cycle_meas.encoder, res.s_dot,
                                       dt if dt > 0.0 else self.period)
                self.pub_motor.publish(cv.motor_msg(self.module_id, u, now, False, '',
                                                    apply_at))
            if self._logged_reason is not None:
                if self._hold_logged:
                    self.get_logger().info(f'{self.agent_name}: running again (was holding: '
                                           f'{self._logged_reason})')
                self._logged_reason = None
            self._status(now, f.cycle, '', f.est_iterations, f.ctrl_iterations, res.disagreement,
                         res.primal, dt_wall, res.admm_disagreement, res.est_disagreement, f.scale,
                         self._cycle_x_dot_ref, res.residual)
            self.cycles_run += 1
        # a cycle that overran: start the one that is due right away -- unless no clock or
        # measurement message was taken since this cycle started (the whole cycle ran inside
        # one callback, as with every agent in one process: the sim clock did not move, no new
        # measurement came). Then the cycle timer starts the next one once the executor has
        # taken them. Chained here, a collective whose cycle numbers lag its clock ran every
        # lagging cycle back to back in one callback on a frozen clock: nothing else in the
        # container ran for up to 93 s, and the simulator refused every motor command as stale
        # With an external tick, an aborted cycle is followed by the container's next tick,
        # which starts the modules' next cycles with one clock reading (after an abort the
        # modules of one process, which ended it one after another, read clocks a period apart
        # and restarted in different cycles) -- unless a neighbour is already in a later cycle
        # (one of another process, or one that joined it): then this module joins it at once
        # (admm_node.cycle_numbers); waiting for the tick, the modules of two containers met
        # each other one cycle apart for 65 s (the 12-module demo in two containers). After a
        # completed cycle the next number does not depend on the clock (last + 1), and it
        # starts as without the tick (an overdue sim-time tick fires only at the next /clock
        # message: waiting for it, the 36-module container ran 6.7 cycles per second, not 9.9)
        chain = now > self._cycle_start and self.meas is not self._cycle_meas
        if self.external_tick and self._aborted:
            ahead = max(self.machine.buffer.latest_cycle.values(), default=-1)
            chain = ahead > f.cycle
        if chain:
            self._maybe_start(now, time.monotonic())

    def _apply_at(self, f: Finished, now: float) -> float | None:
        """``apply_at`` of the commands of the cycle ``f`` (``sync_commands``,
        :func:`admm_node.rounds.apply_time`, the same on every module); None (on arrival) when
        off, without the flooded times, or when that time has passed or is implausible."""
        if not self._sync_commands:
            return None
        return apply_time(f.sync, self.period, self._command_lead, now)

    def _hold(self, now: float, reason: str, apply_at: float | None = None) -> None:
        self.drive.stop()
        if self.pub_motor is not None:
            self.pub_motor.publish(cv.motor_msg(self.module_id, 0.0, now, True, reason, apply_at))
        if reason != self._logged_reason:
            self._logged_reason = reason
            self._hold_logged = self._logs_hold(reason)
            if self._hold_logged:
                self.get_logger().warning(f'{self.agent_name}: HOLD: {reason}')

    def _logs_hold(self, reason: str) -> bool:
        """Whether this module logs a hold: an agreed stop of the whole collective (the same on
        every module) is logged by module 0 only, so that one event is one line; any other hold
        by the module that holds."""
        return self.module_id == 0 or not reason.startswith('collective stopped')

    def _status(self, now, cycle, reason, est_it, ctrl_it, dis, prim, dt_wall,
                admm_dis=math.nan, est_dis=math.nan, scale=math.nan, x_dot_ref=None,
                residual=math.nan) -> None:
        st = self.exchange.stats
        self.pub_status.publish(cv.status_msg(self.agent_name, now, cycle, reason, est_it, ctrl_it,
                                              dis, prim, dt_wall, admm_dis, est_dis, scale,
                                              x_dot_ref, residual, self._dropped(),
                                              st.faulty))

    def _on_watchdog(self) -> None:
        self.inbox.drain()          # also while no cycle starts
        if not self._ready:
            return
        now_wall = time.monotonic()
        age = now_wall - self._meas_wall
        if age > self._meas_timeout_wall:
            # stalled sensor or simulator: with use_sim_time the node clock (and the cycle timer)
            # may have stopped, so this check runs on the wall clock
            reason = (f'no measurement for {age:.1f} s (wall clock, limit '
                      f'{self._meas_timeout_wall:.1f} s)')
            if self.machine.active:
                self._handle(*self.machine.abort(reason, [self.module_id]))
            elif now_wall - self._stall_hold_wall > 1.0:
                self._stall_hold_wall = now_wall
                now = self._now()
                self._hold(now, reason)
                self._status(now, self.machine.cycle, reason, 0, 0, math.nan, math.nan, 0.0)
            return
        silent = self.monitor.silent_neighbours(now_wall)
        self._handle(*self.machine.check_timeout(now_wall, silent))
        self._check_overrun()

    def _check_overrun(self) -> None:
        """A cycle still agreeing long after its start: the last motor command was computed for
        a shape that has moved on since, so the motor stops until the next cycle agrees."""
        if not self.machine.active or self.machine.cycle == self._stopped_cycle:
            return
        now = self._now()
        late = now - self._cycle_start
        if late > self._overrun_stop and self.pub_motor is not None:
            self._stopped_cycle = self.machine.cycle
            self.drive.stop()
            reason = (f'cycle {self.machine.cycle} overran ({late:.2f} s > '
                      f'{self._overrun_stop:.2f} s): motor stopped until it agrees')
            self.pub_motor.publish(cv.motor_msg(self.module_id, 0.0, now, True, reason))
            self._warn_once_per_second(f'{self.agent_name}: {reason}')


def main(args: list[str] | None = None) -> None:
    """Entry point of the ``roller_node`` executable (run it in the namespace ``module_<id>``)."""
    run_node(RollerNode, 'roller_node', args,
             teardown_watchdog=3.0)        # Fast DDS can deadlock in teardown


if __name__ == '__main__':
    main()
