"""``admm_node``: one consensus-ADMM agent per vertex of a linear-actuator truss (Algorithm 1).

Run: ``ros2 run admm_node admm_node --ros-args -r __ns:=/vertex_2 -p robot:=octahedron_lar
-p vertex:=2`` (without ros2cli: ``<install>/lib/admm_node/admm_node --ros-args ...``), one process
per vertex, each in its namespace ``vertex_<i>`` (the node is ``/vertex_<i>/vertex_agent``; its
own topics are relative, the neighbours' and the planner's lie in the parent namespace);
``./trussbot bringup --robot k5`` starts one per vertex with the simulator. Defaults:
``share/admm_node/config/admm_node.yaml`` (the declared defaults of :data:`PARAMS`).

Every control cycle (cycle ``c`` starts at ``c / rate`` on the node clock, the same numbering on
every agent, so ``use_sim_time`` works) the agent runs :class:`admm_node.vertex_agent.VertexCycle`
over the shared round machine (:mod:`admm_node.rounds`, transport :mod:`admm_node.exchange`),
the cycle a roller module runs:

1. take the latest measurement of this vertex (relative positions / lengths of its incident
   actuators, contact flag);
2. ``estimation_iterations`` synchronous ADMM rounds with the neighbours on the stacked positions
   (eq. 4.21, or 4.22 with ``estimation:=distances``; warm-started and predicted along the last
   agreed motion), then the finite-time averaging rounds: every agent holds the same estimate;
3. ``control_iterations`` rounds on the node velocities (eqs. 4.23/4.25 with the feet, the
   commands this agent received, the gait tracking term, the active barrier rows), then the
   averaging rounds: every agent holds the same motion;
4. ``verdict_rounds`` rounds flood the verdict and the smallest safe scale (barrier rows, actuator
   speed limit ``speed_margin * max_speed``, ``residual_stop``); every agent commands
   ``L_dot_k = t R_k(x_hat) x_dot`` for the edges it owns (``edges[k][0] == vertex``) or, when any
   agent failed, holds.

Between cycles the last agreed rates are re-sent every ``command_period`` s (motor commands
expire at the simulator), for at most ``command_max_age`` s; a cycle still running
``overrun_stop`` periods after its start stops the actuators (zero command) until it agrees. A
neighbour that falls silent (QoS liveliness lost, or a round waiting longer than ``timeout`` s),
a stale or invalid measurement, or a non-finite / too fast command makes the agent hold: zero
velocity with ``hold=true`` and the reason on every owned actuator, STATE_HOLD on its status; a
hold aborts the cycle of the neighbours too (abort markers carrying the root cause).

Topics (``i`` = vertex; a collective at the root namespace)
-----------------------------------------------------------
subscribes  /vertex_<i>/measurement  truss_msgs/VertexMeasurement  QOS_SENSOR
            /vertex_<j>/admm         truss_msgs/AdmmExchange       QOS_ADMM   (each neighbour j)
            /vertex_<i>/cmd_vel      geometry_msgs/Twist           QOS_COMMAND (teleop, own vertex)
            /planner/task            truss_msgs/TaskCommand        QOS_COMMAND
            /planner/gait            truss_msgs/GaitSchedule       QOS_EVENTS
publishes   /vertex_<i>/admm         truss_msgs/AdmmExchange       QOS_ADMM (+ liveliness lease)
            /vertex_<i>/actuator_cmd truss_msgs/MotorCommand       QOS_COMMAND (one per owned edge)
            /vertex_<i>/status       truss_msgs/ModuleStatus       QOS_STATUS (every cycle)

The ``admm`` topics are accepted only from the neighbours' own nodes, the commands only from the
nodes ``command_publishers`` / ``teleop_publishers`` name (:mod:`admm_node.command_topics`).
"""
from __future__ import annotations

import collections
import math
import time
from dataclasses import replace
from typing import Optional

import numpy as np
from geometry_msgs.msg import Twist
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from truss_msgs.msg import GaitSchedule, ModuleStatus, MotorCommand, TaskCommand, VertexMeasurement

from truss_kinematics.model import RobotModelError, shared_robot
from truss_util import qos, topics
from truss_util.stamps import from_sec, seconds_reader
from truss_util.throttle import ReasonThrottle
from truss_util.cpu_policy import CPU_POLICIES
from truss_util.executors import EXECUTOR_KINDS
from truss_util.node_main import run_node
from truss_util.params import Param, declare_parameters

from . import control as ctl
from . import estimation as est
from . import flooding
from .command_topics import COMMAND_PARAMS, SYNC_COMMAND_PARAMS, CommandTopics
from .consensus import AdmmParams
from .conversions import (MessageError, actuator_command, gait_fields, stamp_to_sec, status_msg,
                          task_from_msg, twist_components, vertex_measurement_from_msg)
from .exchange import AdmmExchange
from .gait_tracking import GaitRejected, validate_gait
from .graphs import vertex_graph
from .length_reference import LengthReference, is_over_constrained
from .owned_topics import OwnedTopics
from .rounds import SYNC_LEN, SYNC_NONE, SYNC_USER, Done, RoundMachine, apply_time
from .cycle_numbers import next_cycle
from .sender_faults import FaultMonitor, MessageCheck, clock_cycle
from .vertex_agent import BARRIER_SETTINGS, VertexAgent, VertexCycle, VertexSettings
from .vertex_commands import CommandRejected, VertexCommands, validate_velocity

__all__ = ['PARAMS', 'VertexAgentNode', 'VertexCycle', 'main']


PARAMS = {
    'robot': Param('octahedron_lar', 'robot file or library name (LAR)', read_only=True),
    'vertex': Param(0, 'vertex this agent sits at (0-based); the node runs in the namespace '
                    'vertex_<vertex>', (0, 100000), read_only=True),
    'rate': Param(10.0, 'control cycles per second on the node clock [Hz]', (0.01, 1000.0),
                  read_only=True),
    'estimation': Param('relative_positions', "'relative_positions' (eq. 4.21) or 'distances' "
                        '(eq. 4.22)', read_only=True, choices=('relative_positions', 'distances')),
    'estimation_iterations': Param(6, 'ADMM rounds of the estimation phase per cycle (before the '
                                   'agreement rounds)', (0, 100000), read_only=True),
    'control_iterations': Param(12, 'ADMM rounds of the control phase per cycle (before the '
                                'agreement rounds)', (1, 100000), read_only=True),
    'agreement': Param(True, 'end each ADMM phase with agreement rounds, so every agent '
                       'applies the same estimate and motion', read_only=True),
    'agreement_method': Param('auto', flooding.METHOD_HELP, read_only=True,
                              choices=flooding.METHODS),
    'verdict_rounds': Param(-1, 'rounds flooding the verdict and the common scale (-1: the vertex '
                            'graph diameter)', (-1, 1000), read_only=True),
    'consensus_tol': Param(2e-3, 'hold when the final disagreement with a neighbour exceeds this '
                           '[m/s]', (1e-12, 10.0)),
    'residual_stop': Param(0.06, 'stop the collective (common scale 0) while a measured relative '
                           'position differs from the agreed estimate by more than this [m]',
                           (1e-4, 100.0), read_only=True),
    'estimate_prior': Param(16.0, 'weight of the prior on the own vertex (the last agreed '
                            'estimate moved along the applied motion; eq. EP of '
                            'admm_node.estimation.with_prior; 0: each cycle from its '
                            'measurement alone)', (0.0, 1e6), read_only=True),
    'prior_gate': Param(0.05, 'leave the prior out of a cycle whose measured relative positions '
                        'differ from the prediction by more than this [m]', (1e-4, 100.0),
                        read_only=True),
    'max_speed': Param(0.1, 'actuator speed limit [m/s]', (1e-4, 10.0), read_only=True),
    'speed_margin': Param(0.9, 'the common scale keeps every actuator under speed_margin * '
                          'max_speed', (0.05, 1.0), read_only=True),
    'max_vertex_speed': Param(0.3, 'largest accepted teleop speed and gait tracking speed [m/s]',
                              (1e-4, 10.0), read_only=True),
    'teleop_timeout': Param(0.5, 'a teleop Twist is valid this long after it arrived [s]',
                            (0.01, 60.0), read_only=True),
    'command_accel': Param(0.05, 'acceleration limit (ramp) of commanded velocities [m/s^2]; 0: '
                           'none', (0.0, 100.0), read_only=True),
    'gait_gain': Param(1.0, 'gait position gain [1/s]', (0.0, 100.0), read_only=True),
    'anchor_mode': Param('one_foot', "estimation anchors: 'one_foot' (every foot's height, one "
                         "foot's horizontal position; 3D) or 'every_foot' "
                         '(admm_node.vertex_agent)', read_only=True,
                         choices=('one_foot', 'every_foot')),
    'estimate_lead': Param(1.0, 'the estimate targets the time the motion is applied: this many '
                           'cycle periods after the cycle start (measurements carried forward '
                           'along the agreed motion; 0: off)', (0.0, 10.0), read_only=True),
    'predict': Param(True, 'warm-start each estimation from the last estimate moved along the last '
                     'agreed motion for the time since the last cycle', read_only=True),
    'anchor_settle_cycles': Param(20, 'after a touch-down the foot is anchored in height only for '
                                  'this many cycles', (0, 100000), read_only=True),
    'est_alpha_p': Param(est.ESTIMATION_PARAMS.alpha_p, 'consensus penalty alpha_p of the '
                         'estimation (eq. 4.15)', (1e-9, 1e9), read_only=True),
    'est_alpha_r': Param(est.ESTIMATION_PARAMS.alpha_r, 'constraint penalty alpha_r of the '
                         'estimation (eq. 4.16)', (1e-9, 1e9), read_only=True),
    'ctl_alpha_p': Param(ctl.CONTROL_PARAMS.alpha_p, 'consensus penalty alpha_p of the control '
                         '(eq. 4.15)', (1e-9, 1e9), read_only=True),
    'ctl_alpha_r': Param(ctl.CONTROL_PARAMS.alpha_r, 'constraint penalty alpha_r of the control '
                         '(eq. 4.16)', (1e-9, 1e9), read_only=True),
    'cost': Param('rate', "control cost: 'rate' (eq. 4.23) or 'nominal' (eq. 4.25)",
                  read_only=True, choices=('rate', 'nominal')),
    'k': Param(1.0, 'gain k of eq. 4.25 [1/s]', (0.0, 1e6), read_only=True),
    'w_edge': Param(1.0, 'weight of ||R x_dot||^2 (eq. 4.23)', (0.0, 1e6), read_only=True),
    'w_edge_tracking': Param(0.01, 'weight of ||R x_dot||^2 while tracking a gait', (0.0, 1e6),
                             read_only=True),
    'w_track': Param(1.0, 'weight of the gait tracking term', (0.0, 1e6), read_only=True),
    'barrier_gamma': Param(2.0, 'feasibility barrier rate: J_g x_dot <= -gamma (g + b) [1/s]',
                           (0.0, 100.0), read_only=True),
    'feet': Param('pinned', "feet in the control problem: 'pinned' (every coordinate, feet do not "
                  "slide) or 'minimal' (sec. 2.4.3)", read_only=True,
                  choices=('pinned', 'minimal')),
    'timeout': Param(0.5, 'a neighbour silent this long in a round is lost [s, wall]',
                     (1e-3, 60.0)),
    'liveliness_lease': Param(0.5, 'QoS liveliness lease of the ADMM publisher [s] (0: off)',
                              (0.0, 60.0), read_only=True),
    'cycle_window': Param(5, 'cycle numbers derive from the node clock (floor(t / period)): a '
                          'neighbour message claiming a cycle more than 2 ahead of the clock, or '
                          'more than this many behind both the clock and the own cycle, is a '
                          'fault of its sender', (3, 1000), read_only=True),
    'fault_hold': Param(0.5, 'hold while a neighbour sent a faulty ADMM message (non-finite, '
                        'absurd, wrong length, far from the clock cycle, replayed) within this '
                        'long [s, wall]', (0.0, 60.0), read_only=True),
    **COMMAND_PARAMS,          # command_publishers, teleop_publishers (admm_node.command_topics)
    'measurement_timeout': Param(1.0, 'hold when the last measurement is older [s]',
                                 (1e-3, 60.0)),
    'max_rate': Param(0.5, 'hold instead of commanding |L_dot| above this [m/s]', (1e-6, 100.0)),
    'command_period': Param(0.1, 're-send the last agreed actuator rates this often while the '
                            'next cycle runs [s]', (1e-3, 60.0), read_only=True),
    **SYNC_COMMAND_PARAMS,     # sync_commands, command_lead (admm_node.command_topics)
    'overrun_stop': Param(2.0, 'stop the actuators (zero command) while a cycle has run longer '
                          'than this many periods; the next agreed cycle moves again',
                          (1.0, 1000.0), read_only=True),
    'executor': Param('events', "'events' (rclpy.experimental.EventsExecutor, about 3x the ADMM "
                      "rounds per second here) or 'single' (SingleThreadedExecutor)",
                      read_only=True, choices=EXECUTOR_KINDS),
    'cpu_policy': Param('normal', "Linux scheduling policy of the process: 'normal', 'batch' "
                        "or 'idle' (truss_util.cpu_policy)", read_only=True,
                        choices=tuple(CPU_POLICIES)),
    'length_reference': Param('auto', "owned actuator rates: 'rates' (L_dot_k = R_k(x_hat) "
                              "x_dot), 'shape' (driven to the member lengths of an agreed shape "
                              "memory, admm_node.length_reference) or 'auto' ('shape' for "
                              "over-constrained trusses such as K5, else 'rates')",
                              read_only=True, choices=('auto', 'rates', 'shape')),
    'length_gain': Param(2.0, "length_reference 'shape': length feedback gain k_q [1/s]",
                         (0.0, 100.0), read_only=True),
    'shape_blend': Param(0.05, "length_reference 'shape': blend of the shape memory towards the "
                         'estimate per cycle', (0.0, 1.0), read_only=True),
    'command_max_age': Param(3.0, 'hold when the last agreed rates are older than this [s] (cycle '
                             'too slow)', (1e-3, 600.0)),
}


class VertexAgentNode(Node):
    """One vertex agent (parameters: :data:`PARAMS`; cycle and topics: the module docstring)."""

    def __init__(self, node_name: str = topics.VERTEX_NODE, *, local_bus=None,
                 **kwargs) -> None:
        """``local_bus``: the process's :class:`admm_node.local_bus.LocalBus` (an
        ``agent_container`` gives one to all its nodes); ``kwargs`` go to ``rclpy.node.Node``."""
        super().__init__(node_name, **kwargs)
        self._clock_s = seconds_reader(self.get_clock())    # node clock [s], read per message
        # runs in the namespace vertex_<i> (-r __ns:=/vertex_<i>); its own topics are relative
        p = declare_parameters(self, PARAMS)
        try:
            self.robot = shared_robot(p['robot'])
        except (RobotModelError, OSError, ValueError) as exc:
            raise ValueError(f'parameter robot: {exc}') from None
        if self.robot.is_isoperimetric:
            raise ValueError(f'parameter robot: {self.robot.name} is isoperimetric; run '
                             'roller_node')
        self.vertex = int(p['vertex'])
        if not 0 <= self.vertex < self.robot.n:
            raise ValueError(f'parameter vertex: {self.vertex} outside 0..{self.robot.n - 1}')
        self.p = p
        self.name_ = topics.vertex_name(self.vertex)
        topics.check_agent_namespace(self.get_namespace(), self.name_, 'vertex')
        self.period = 1.0 / p['rate']
        self.graph = vertex_graph(self.robot)
        g = self.graph
        spec = ctl.control_spec(self.robot, cost=p['cost'], k=p['k'], feet=p['feet'],
                                w_edge=p['w_edge'], w_track=p['w_track'], eps=1e-6,
                                gamma=p['barrier_gamma'], **BARRIER_SETTINGS)
        est_default = est.DISTANCE_PARAMS if p['estimation'] == 'distances' else \
            est.ESTIMATION_PARAMS
        settings = VertexSettings(
            est_iterations=int(p['estimation_iterations']),
            ctrl_iterations=int(p['control_iterations']),
            est=replace(est_default, alpha_p=p['est_alpha_p'], alpha_r=p['est_alpha_r']),
            ctrl=AdmmParams(alpha_p=p['ctl_alpha_p'], alpha_r=p['ctl_alpha_r']),
            estimation=p['estimation'], agreement=bool(p['agreement']),
            agreement_method=p['agreement_method'],
            speed_limit=p['speed_margin'] * p['max_speed'], residual_stop=p['residual_stop'],
            anchor_settle_cycles=int(p['anchor_settle_cycles']), gait_gain=p['gait_gain'],
            v_max=p['max_vertex_speed'], anchor_mode=p['anchor_mode'],
            estimate_prior=p['estimate_prior'], prior_gate=p['prior_gate'])
        self.agent = VertexAgent(self.robot, self.vertex, spec, settings,
                                 tracking_spec=replace(spec, w_edge=p['w_edge_tracking']))
        self.owned = self.agent.owned
        mode = p['length_reference']
        if mode == 'auto':
            mode = 'shape' if is_over_constrained(self.robot.n, self.robot.dim,
                                                  len(self.robot.edges)) else 'rates'
        # the memory is kept out of the buffer bands of every row but the ground's (whose
        # feet only the simulator's contact knows): admm_node.length_reference, eq. MP
        band_spec = replace(spec, ground=False)
        self.length_ref = (LengthReference(
            self.robot.edges, self.owned, p['length_gain'], p['shape_blend'],
            rows_at=lambda x: ctl.barrier_rows(band_spec, x), gamma=spec.gamma)
            if mode == 'shape' else None)
        self.cmds = VertexCommands(vertex=self.vertex, teleop_timeout=p['teleop_timeout'],
                                   accel=p['command_accel'])
        # the shape memory's pull is scaled from every member's length (eq. LF): each agent
        # floods the lengths of its own actuators with the verdict, one slot per member
        m_edges = len(self.robot.edges)
        self.sync_len = (max(SYNC_LEN, SYNC_USER + m_edges) if self.length_ref is not None
                         else SYNC_LEN)
        vr = int(p['verdict_rounds'])
        self.verdict_rounds = g.diameter() if vr < 0 else vr
        # state
        self.cycle = -1
        self._apply_at = None          # apply_at of the last agreed command (None: on arrival)
        self.hold_reason = ''
        self.measurement: Optional[est.AgentMeasurement] = None
        self.measurement_time = None
        self.measurement_stamp: Optional[float] = None      # sample time (header, node clock)
        self.x_dot = np.zeros(g.nv)
        self.L_dot = np.zeros(len(self.owned))
        self.disagreement = 0.0
        self.cycle_start = 0.0                 # wall (perf_counter) start of the running cycle
        self._cycle_start_node = 0.0           # node-clock start of the running cycle
        self.cycles_done = 0
        self.overruns = 0
        self._ready = False
        self._prev_t: Optional[float] = None   # nominal time of the previous cycle
        self._prev_result = None               # scaled result of the previous cycle if it moved
        self._prev_scale = 1.0
        self._pending: collections.deque = collections.deque()
        self._draining = False
        self._stopped_cycle = -1
        self._last_task_seq: Optional[int] = None
        self._last_gait_seq: Optional[int] = None
        self._last_teleop_logged = None
        self._throttle = ReasonThrottle(1.0)
        self.last_done: Optional[Done] = None
        self._aborted = False      # the last cycle was aborted (cycle_numbers)
        self.last_result = None
        self.current: Optional[VertexCycle] = None
        # wiring
        nbrs = {j: topics.vertex_name(j) for j in g.neighbours[self.vertex]}
        self.rounds = RoundMachine(self.vertex, sorted(nbrs), nv=g.nv,
                                   lengths=self.agent.message_lengths(g.nv),
                                   round_timeout=p['timeout'],
                                   verdict_rounds=self.verdict_rounds, name=topics.vertex_name,
                                   agent_word='vertex', sync_len=self.sync_len)
        # only the owner speaks on its topic, what it says is checked, cycles against the clock
        self._cycle_window = int(p['cycle_window'])
        self.faults = FaultMonitor(p['fault_hold'])
        # and on the command topics, only the nodes the parameters name
        self.owned_topics = OwnedTopics(self)
        self.commands = CommandTopics(self.owned_topics, p['command_publishers'],
                                      p['teleop_publishers'], on_task=self._on_task,
                                      on_gait=self._on_gait, on_cmd_vel=self._on_cmd_vel,
                                      warn=self._warn, agent_name=self.name_)
        self._cmd_vel_topic = self.commands.cmd_vel_topic
        self._task_topic = self.commands.task_topic
        self.exchange = AdmmExchange(self, self.name_, self.vertex, nbrs, self.rounds,
                                     self._on_done, liveliness_lease=p['liveliness_lease'],
                                     now=time.monotonic, owner_node=topics.VERTEX_NODE,
                                     check=MessageCheck(g.nv, self.robot.n,
                                                        behind=self._cycle_window,
                                                        lengths=self.agent.message_lengths(g.nv),
                                                        sync_len=self.sync_len),
                                     cycle_clock=self._clock_cycle, on_fault=self._on_fault,
                                     on_foreign=self._on_foreign, owned=self.owned_topics,
                                     local_bus=local_bus)
        self.cmd_pub = self.create_publisher(MotorCommand, 'actuator_cmd', qos.QOS_COMMAND)
        self.status_pub = self.create_publisher(ModuleStatus, 'status', qos.QOS_STATUS)
        self._meas_topic = topics.fq('measurement', self.get_namespace())
        self.create_subscription(VertexMeasurement, 'measurement', self._on_measurement,
                                 qos.QOS_SENSOR)
        self.create_timer(self.period, self._on_tick)
        self.create_timer(min(0.05, p['timeout'] / 4.0), self._on_check,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.create_timer(p['command_period'], self._on_repeat)
        self.last_cmd_time = None
        self.get_logger().info(
            f'{self.name_}: robot {self.robot.name}, neighbours {sorted(nbrs)}, owns edges '
            f'{self.owned}, cycle {p["rate"]:g} Hz, ADMM {settings.est_iterations}+'
            f'{settings.ctrl_iterations} rounds, {self.agent.agreement_rounds} agreement rounds '
            f'per phase, {self.verdict_rounds} verdict rounds, {self.commands.describe()}')

    def destroy_node(self) -> None:
        """Also destroys the raw (GID) subscriptions, waitables rclpy's destroy_node leaves."""
        self.exchange.destroy()
        self.owned_topics.destroy()
        super().destroy_node()

    # -- inputs -------------------------------------------------------------------------------
    def _now(self) -> float:
        return self._clock_s()

    def _clock_cycle(self) -> Optional[int]:
        """The cycle the node clock is in (None before the clock runs: sim time at 0)."""
        now = self._now()
        return clock_cycle(now, self.period) if now > 0.0 else None

    def _on_foreign(self, j: int, gid: bytes) -> None:
        self._warn(self.exchange.foreign_text(j, gid))

    def _on_fault(self, j: int, reason: str) -> None:
        """A neighbour's own publisher sent a bad message: hold while it does."""
        now_wall = time.monotonic()
        self.faults.fault(j, reason, now_wall)
        self._warn(f'{self.name_}: faulty message from {topics.vertex_name(j)}: {reason}')
        if self.rounds.active:
            self.exchange.abort(self._fault_reason(now_wall), [j])

    def _fault_reason(self, now_wall: float) -> str:
        return self.faults.describe(now_wall, topics.vertex_name)

    def _warn(self, text: str) -> None:
        """Log a rejection; the same reason (up to its numbers) at most once per wall second."""
        if self._throttle(text):
            self.get_logger().warning(text)

    def _on_measurement(self, msg: VertexMeasurement) -> None:
        try:
            self.measurement = vertex_measurement_from_msg(msg, self._meas_topic, self.robot,
                                                           self.vertex)
            self.measurement_time = self.get_clock().now()
            stamp = stamp_to_sec(msg.header.stamp)
            self.measurement_stamp = stamp if stamp > 0.0 else self._now()
        except MessageError as exc:
            self._warn(str(exc))

    def _on_cmd_vel(self, msg: Twist) -> None:
        lin, ang = twist_components(msg)
        contact = bool(self.measurement.contact) if self.measurement is not None else False
        try:
            v = validate_velocity(lin, ang, self.robot.dim, self.p['max_vertex_speed'],
                                  what=self._cmd_vel_topic)
            self.cmds.set_teleop(v, self._now(), contact)
        except CommandRejected as exc:
            self._warn(str(exc))
            return
        key = tuple(np.round(v, 6))
        if key != self._last_teleop_logged:
            self._last_teleop_logged = key
            self.get_logger().info(f'teleop command received on {self._cmd_vel_topic}: vertex '
                                   f'{self.vertex} velocity {list(key)} m/s')

    def _on_task(self, msg: TaskCommand) -> None:
        try:
            cmds = task_from_msg(msg, self._task_topic, self.robot, self.vertex)
        except MessageError as exc:
            self._warn(str(exc))
            return
        stamp = stamp_to_sec(msg.header.stamp)
        if not stamp > 0.0:
            stamp = self._now()
        self.cmds.set_task(cmds, (int(msg.kind), int(msg.target)), stamp, float(msg.duration),
                           allow_tip=bool(getattr(msg, 'allow_tip', False)))

    def _on_gait(self, msg: GaitSchedule) -> None:
        try:
            g = validate_gait(**gait_fields(msg), robot_dim=self.robot.dim, robot_n=self.robot.n,
                              last_sequence=self._last_gait_seq)
        except GaitRejected as exc:
            self._warn(str(exc))
            return
        self._last_gait_seq = g.sequence
        self.cmds.set_gait(g)
        self.get_logger().info(f'gait {g.name!r} accepted (sequence {g.sequence}, '
                               f'{len(g.times)} knots)')

    def set_commands(self, commands: list) -> None:
        """Replace the commands this agent holds (research/test use; normally planner/task)."""
        self.cmds.set_commands(commands)

    @property
    def x_hat(self) -> np.ndarray:
        """The agreed shape estimate of the last control phase, shape (n, dim)."""
        return self.agent.x_hat

    # -- cycle --------------------------------------------------------------------------------
    @property
    def busy(self) -> bool:
        return self.rounds.active

    def _check_ready(self) -> bool:
        if not self._ready and self.measurement is not None and self.exchange.matched():
            self._ready = True
            self.get_logger().info(f'{self.name_}: all {len(self.exchange.neighbour_ids)} '
                                   f'neighbours present ({self.exchange.local_word()}), '
                                   'starting control cycles')
        return self._ready

    def _on_tick(self) -> None:
        if not self._check_ready():
            self._status(True, 'starting (waiting for neighbours and a measurement)')
            return
        if self.rounds.active:
            self.overruns += 1
            return
        self._maybe_start()

    def _maybe_start(self) -> None:
        if self.rounds.active or not self._ready:
            return
        now = self._now()
        # cycle numbers derive from the clock (cycle_numbers: every agent applies the same
        # rule, back on the clock after an aborted cycle)
        cycle = next_cycle(self.rounds.cycle, now, self.period, self.rounds.max_cycle_seen,
                           self._aborted)
        if cycle is None:
            return                  # early: wait for the clock
        # the prediction, the gait clock and the command ramps advance with the clock (a
        # collective slower than ``rate`` runs its cycles late, back to back); the agents start a
        # cycle within a message latency of each other
        t_cycle = now
        if self._prev_t is not None:
            dt = t_cycle - self._prev_t
            if dt > 0.0 and self._prev_result is not None:
                if self.p['predict']:
                    self.agent.predict(self._prev_result.x_dot, dt)
                if self._prev_scale < 1.0:
                    self.cmds.pause_gait((1.0 - self._prev_scale) * dt)
            elif dt > 0.0:
                self.cmds.pause_gait(dt)          # the previous cycle held: the schedule waits
                self.agent.forget_motion()
        self._prev_t = t_cycle
        reason, causes = '', None
        m = self.measurement
        age = (self.get_clock().now() - self.measurement_time).nanoseconds * 1e-9
        if age > self.p['measurement_timeout']:
            reason = f'measurement {age:.2f} s old'
        lost = self.exchange.not_alive()
        if not reason and lost:
            names = ', '.join(self.exchange.neighbour_names[j] for j in lost)
            reason, causes = f'neighbour silent: {names} (liveliness lost)', lost
        faulty = self.faults.faulty(time.monotonic())
        if not reason and faulty:
            reason, causes = self._fault_reason(time.monotonic()), sorted(faulty)
        active = self.cmds.active(t_cycle, bool(m.contact))
        self.cycle = cycle
        self.cycle_start = time.perf_counter()
        self._cycle_start_node = now
        lead = self.p['estimate_lead'] * self.period
        self.current = VertexCycle(self.agent, m, active.commands, active.gait,
                                   self.p['consensus_tol'], stamp=self.measurement_stamp,
                                   t_target=now + lead if lead > 0.0 else None,
                                   # no gait: keep the centre of mass over the feet, unless the
                                   # task is meant to tip the robot (greedy steps)
                                   support=active.gait is None and not active.allow_tip,
                                   t_start=now, clock=self._now,
                                   flood=self._flooded_lengths(m), sync_len=self.sync_len)
        # a hold of this agent starts the cycle only to abort it: the neighbours hold too
        self.exchange.start(cycle, self.current, hold_reason=reason, causes=causes)

    def _on_done(self, done: Done) -> None:
        self._pending.append(done)
        if self._draining:
            return                  # the loop below (further up the stack) takes it
        self._draining = True
        try:
            while self._pending:
                self._finish(self._pending.popleft())
                # a cycle that overran: start the due one now -- unless the clock has not moved
                # since this cycle started (the whole cycle ran inside one callback, as with
                # every agent in one process): then the cycle timer starts it once the executor
                # has taken the queued clock and measurement messages (roller_node._finish)
                if self._prev_t is None or self._now() > self._prev_t:
                    self._maybe_start()
        finally:
            self._draining = False

    def _finish(self, done: Done) -> None:
        self.last_done = done
        res = done.result
        if res is not None:
            self.disagreement = res.disagreement
        self._aborted = res is None
        if done.reason or res is None:
            # the rounds of an aborted cycle ended at different iterations on different agents:
            # start the next cycle cold (the estimate is kept)
            self.agent.reset()
            self._prev_result = None
            self._hold(done.reason or 'cycle aborted')
            return
        res = res.scaled(done.scale)
        self.last_result = res
        if done.scale <= 0.0:
            # an agreed stop (an agent's measurements contradict the estimate, or a barrier row
            # allows no motion): every agent stands still in the same cycle
            self._prev_result = None
            self._hold('collective stopped: ' + res.stop_reason if res.stop_reason
                       else 'collective stopped (common motion scale 0)', res, done.scale,
                       apply_at=self._cycle_apply_at(done))
            return
        L_dot = res.L_dot
        if self.length_ref is not None:
            L_dot = self._shape_rates(res, done)
        if len(L_dot) and np.max(np.abs(L_dot)) > self.p['max_rate']:
            self._prev_result = None
            self._hold(f'actuator command {np.max(np.abs(L_dot)):.3f} m/s above max_rate')
            return
        self._prev_result = res
        self._prev_scale = float(done.scale)
        if res.stop_reason:
            self._warn(f'{self.name_}: collective stopped: {res.stop_reason}')
        self.x_dot = res.x_dot.copy()
        self.L_dot = L_dot.copy()
        now = self.get_clock().now()
        self.last_cmd_time = now
        stamp = now.to_msg()
        self._apply_at = self._cycle_apply_at(done)
        for k, v in zip(self.owned, L_dot):
            self.cmd_pub.publish(actuator_command(k, v, stamp, apply_at=self._apply_at))
        if self.hold_reason:
            self.get_logger().info(f'{self.name_}: running again (was holding: '
                                   f'{self.hold_reason})')
        self.hold_reason = ''
        self.cycles_done += 1
        self._status(False, '', res, done.scale)

    def _flooded_lengths(self, m) -> Optional[np.ndarray]:
        """The measured lengths of the owned actuators in their members' slots (NaN elsewhere),
        flooded with the verdict (eq. LF); None without the shape memory."""
        if self.length_ref is None or m is None:
            return None
        out = np.full(len(self.robot.edges), np.nan)
        owned = {int(k) for k in self.owned}
        for e, L in zip(np.asarray(m.edge_ids, dtype=int), np.asarray(m.lengths, dtype=float)):
            if int(e) in owned:
                out[int(e)] = float(L)
        return out

    def _shape_rates(self, res, done: Done) -> np.ndarray:
        """Owned actuator rates towards the shape memory's member lengths
        (:class:`admm_node.length_reference.LengthReference`), the pull scaled from every
        member's flooded length (eq. LF); frozen edges stay at 0."""
        own = self._flooded_lengths(self.measurement)
        q = (own[np.asarray(self.owned, dtype=int)] if own is not None
             else np.full(len(self.owned), np.nan))
        q_members = None
        sync = done.sync
        m_edges = len(self.robot.edges)
        if sync is not None and len(sync) >= SYNC_USER + m_edges:
            flooded = np.asarray(sync[SYNC_USER:SYNC_USER + m_edges], dtype=float)
            q_members = np.where(flooded > 0.5 * SYNC_NONE, flooded, np.nan)
        L_dot = self.length_ref.rates(res.x_hat, res.x_dot, q, self.period, q_members)
        L_dot[np.array(self.agent.frozen(), dtype=bool)] = 0.0
        return L_dot

    def _on_repeat(self) -> None:
        """Keep the last agreed rates alive at the actuators while the next cycle runs (a motor
        command expires at the simulator after its ``command_timeout``), for at most
        ``command_max_age`` s; stop them while a cycle overruns ``overrun_stop`` periods."""
        if self.hold_reason or self.last_cmd_time is None:
            return
        now = self.get_clock().now()
        if self.rounds.active and self.rounds.cycle != self._stopped_cycle:
            late = now.nanoseconds * 1e-9 - self._cycle_start_node
            if late > self.p['overrun_stop'] * self.period:
                # the last rates were computed for a shape that has moved on since
                self._stopped_cycle = self.rounds.cycle
                self.last_cmd_time = None
                self.L_dot = np.zeros(len(self.owned))
                reason = (f'cycle {self.rounds.cycle} overran ({late:.2f} s): actuators stopped '
                          'until it agrees')
                stamp = now.to_msg()
                for k in self.owned:
                    self.cmd_pub.publish(actuator_command(k, 0.0, stamp, hold=True, reason=reason))
                self._warn(f'{self.name_}: {reason}')
                return
        age = (now - self.last_cmd_time).nanoseconds * 1e-9
        if age > self.p['command_max_age']:
            self.last_cmd_time = None
            self._hold(f'last agreed command {age:.1f} s old (control cycle too slow)')
            return
        stamp = now.to_msg()
        for k, v in zip(self.owned, self.L_dot):
            self.cmd_pub.publish(actuator_command(k, v, stamp, apply_at=self._apply_at))

    def _on_check(self) -> None:
        if self.rounds.active:
            self.exchange.check()
        elif self._ready:
            lost = self.exchange.not_alive()       # between cycles: QoS liveliness only
            if lost:
                names = ', '.join(self.exchange.neighbour_names[j] for j in lost)
                self._hold(f'neighbour silent: {names} (liveliness lost)')

    def _cycle_apply_at(self, done: Done):
        """``apply_at`` of the commands of the cycle ``done`` ended (``sync_commands``,
        :func:`admm_node.rounds.apply_time`, the same on every agent); None (on arrival) with
        ``sync_commands`` off, without the flooded times, or when that time has passed or is
        implausible."""
        if not self.p['sync_commands']:
            return None
        t = apply_time(done.sync, self.period, self.p['command_lead'], self._now())
        return from_sec(t) if t is not None else None

    def _hold(self, reason: str, res=None, scale: float = math.nan, apply_at=None) -> None:
        """Stop the owned actuators: at once, or from ``apply_at`` (an agreed stop of a
        cycle, which every agent applies at the cycle's end as it would a motion)."""
        self.last_cmd_time = None
        self._apply_at = None
        if reason != self.hold_reason:
            self.get_logger().warning(f'{self.name_}: hold: {reason}')
        self.hold_reason = reason
        self.x_dot = np.zeros(self.graph.nv)
        self.L_dot = np.zeros(len(self.owned))
        stamp = self.get_clock().now().to_msg()
        for k in self.owned:
            self.cmd_pub.publish(actuator_command(k, 0.0, stamp, hold=True, reason=reason,
                                                  apply_at=apply_at))
        self._status(True, reason, res, scale)

    def _status(self, hold: bool, reason: str, res=None, scale: float = math.nan) -> None:
        it = self.last_done.iterations if self.last_done is not None else (0, 0)
        it = tuple(it) + (0, 0)
        dis = res.disagreement if res is not None else math.nan
        self.status_pub.publish(status_msg(
            self.name_, max(self.cycle, 0), self.get_clock().now().to_msg(), hold, reason,
            it[0], it[1], dis, res.primal if res is not None else math.nan,
            time.perf_counter() - self.cycle_start if self.cycle_start else 0.0,
            res.admm_disagreement if res is not None else math.nan,
            res.est_disagreement if res is not None else math.nan, scale,
            self.agent.x_dot_ref if res is not None else None,
            res.residual if res is not None else math.nan, self.owned_topics.dropped,
            self.exchange.stats.faulty))


def main(args=None) -> None:
    """Entry point of the ``admm_node`` executable (run it in the namespace ``vertex_<i>``)."""
    run_node(VertexAgentNode, 'admm_node', args,
             teardown_watchdog=3.0)        # Fast DDS can deadlock in teardown


if __name__ == '__main__':
    main()
