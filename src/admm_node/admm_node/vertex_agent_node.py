"""``admm_node``: one consensus-ADMM agent per vertex of a linear-actuator truss (Algorithm 1).

Run: ``ros2 run admm_node admm_node --ros-args -r __ns:=/vertex_2 -p robot:=octahedron_lar
-p vertex:=2`` (without ros2cli: ``<install>/lib/admm_node/admm_node --ros-args ...``), one process
per vertex, each in its namespace ``vertex_<i>`` (the node is ``/vertex_<i>/vertex_agent``; its
own topics are relative, the neighbours' and ``planner/task`` lie in the parent namespace).
Defaults: ``share/admm_node/config/admm_node.yaml``.

Every control cycle (timer at ``rate`` Hz, cycles tagged and re-synchronised from the neighbours'
messages):

1. take the latest measurement of this vertex (relative positions / lengths of its incident
   actuators, contact flag);
2. ``estimation_iterations`` synchronous ADMM rounds with the neighbours on the stacked positions
   (eq. 4.21, or 4.22 with ``estimation:=distances``), anchors held only when in contact;
3. ``control_iterations`` rounds on the node velocities (eqs. 4.23/4.25 with the feet, the
   commands this agent received, the active length/ground inequalities);
4. command ``L_dot_k = R_k(x_hat) x_dot`` for the edges it owns (``edges[k][0] == vertex``).

Rounds are synchronous (:mod:`admm_node.rounds`, the same machine as roller_node's, over the
transport :mod:`admm_node.exchange`): a hold of one agent aborts the cycle of its neighbours too
(abort markers carrying the root cause), so the whole truss holds together.

Between cycles the last agreed rates are re-sent every ``command_period`` s (motor commands
expire at the simulator), for at most ``command_max_age`` s. A neighbour that falls silent (no
message for ``timeout`` s, or QoS liveliness lost), a stale or invalid measurement, or a non-finite
/ too fast command makes the agent hold: zero velocity with ``hold=true`` and the reason on every
owned actuator, STATE_HOLD on its status.

Topics (``i`` = vertex)
-----------------------
subscribes  /vertex_<i>/measurement  truss_msgs/VertexMeasurement  QOS_SENSOR
            /vertex_<j>/admm         truss_msgs/AdmmExchange       QOS_ADMM   (each neighbour j)
            /planner/task            truss_msgs/TaskCommand        QOS_COMMAND
publishes   /vertex_<i>/admm         truss_msgs/AdmmExchange       QOS_ADMM (+ liveliness lease)
            /vertex_<i>/actuator_cmd truss_msgs/MotorCommand       QOS_COMMAND (one per owned edge)
            /vertex_<i>/status       truss_msgs/ModuleStatus       QOS_STATUS (every cycle)
"""
from __future__ import annotations

import time
from typing import Optional

import numpy as np
from rclpy.node import Node
from truss_msgs.msg import ModuleStatus, MotorCommand, TaskCommand, VertexMeasurement

from truss_kinematics.model import RobotModelError, load_robot
from truss_util import qos, topics
from truss_util.cpu_policy import CPU_POLICIES
from truss_util.executors import EXECUTOR_KINDS
from truss_util.node_main import run_node
from truss_util.params import Param, declare_parameters

from . import control as ctl
from . import estimation as est
from .consensus import AdmmError, AdmmParams, Agent
from .conversions import (MessageError, actuator_command, status_msg, task_from_msg,
                          vertex_measurement_from_msg)
from .exchange import AdmmExchange
from .graphs import vertex_graph
from .rounds import PHASE_CONTROL, PHASE_ESTIMATION, CycleAbort, Done, PhaseSpec, RoundMachine

__all__ = ['VertexAgentNode', 'VertexCycle', 'main']


class VertexCycle:
    """One control cycle of a vertex agent for :class:`admm_node.rounds.RoundMachine` (the
    round agent protocol): estimation rounds (eq. 4.21/4.22), then control rounds (4.23/4.25)
    whose final ``x_dot`` is exchanged once more for the agreement check."""

    def __init__(self, node: VertexAgentNode, measurement, commands) -> None:
        self.node = node
        self.measurement = measurement
        self.commands = list(commands)
        p = node.p
        self.phases = (PhaseSpec(PHASE_ESTIMATION, p['estimation_iterations']),
                       PhaseSpec(PHASE_CONTROL, p['control_iterations'], True))
        self.disagreement = 0.0
        self.last_result = None

    def begin_phase(self, phase: int) -> np.ndarray:
        nd = self.node
        m = self.measurement
        if phase == PHASE_ESTIMATION:
            n, dim = nd.robot.n, nd.robot.dim
            anchors = nd.anchors if m.contact else []
            try:
                if nd.p['estimation'] == 'relative_positions':
                    prob = est.relative_position_problem(n, dim, nd.vertex, m.neighbour_vertices,
                                                         m.relative_positions, anchors)
                    solver = None
                else:
                    prob = est.distance_problem(n, dim, nd.vertex, m.neighbour_vertices,
                                                m.lengths, anchors)
                    solver = est.LMLocalSolver(max_iter=1)
                if nd.est_agent is None or solver is not None and nd.est_agent.local_solver is None:
                    nd.est_agent = Agent(prob, nd.graph.degree(nd.vertex), nd.est_params,
                                         x0=nd.x_hat.reshape(-1), local_solver=solver)
                else:
                    nd.est_agent.set_problem(prob)                     # warm start
            except AdmmError as exc:
                raise CycleAbort(f'estimation problem: {exc}') from None
            return nd.est_agent.x.copy()
        nd.x_hat = nd.est_agent.x.reshape(nd.robot.n, nd.robot.dim).copy()
        try:
            prob = ctl.agent_control_problem(
                nd.spec, nd.graph, nd.vertex, nd.x_hat, support=nd.robot.support,
                contact=bool(m.contact), commands=self.commands)
            if nd.ctl_agent is None:
                nd.ctl_agent = Agent(prob, nd.graph.degree(nd.vertex), nd.ctl_params)
            else:
                nd.ctl_agent.set_problem(prob)                         # warm start
        except AdmmError as exc:
            raise CycleAbort(f'control problem: {exc}') from None
        return nd.ctl_agent.x.copy()

    def step(self, phase: int, X: np.ndarray):
        agent = self.node.est_agent if phase == PHASE_ESTIMATION else self.node.ctl_agent
        # max |x_i^k - x_j^k| over the neighbours, before the step (ModuleStatus.disagreement)
        self.disagreement = float(np.max(np.abs(X - agent.x)))
        try:
            res = agent.step(X)
        except AdmmError as exc:
            raise CycleAbort(f'local step: {exc}') from None
        if phase == PHASE_CONTROL:
            self.last_result = res
        return agent.x.copy(), res.primal, res.dual, res.converged

    def finish(self, X_final: np.ndarray):
        x_dot = self.node.ctl_agent.x.copy()
        self.disagreement = float(np.max(np.abs(X_final - x_dot)))
        return x_dot, True, ''


PARAMS = {
    'robot': Param('octahedron_lar', 'robot file or library name (LAR)', read_only=True),
    'vertex': Param(0, 'vertex this agent sits at (0-based); the node runs in the '
                    'namespace vertex_<vertex>', (0, 100000), read_only=True),
    'rate': Param(5.0, 'control cycles per second [Hz]', (0.01, 1000.0)),
    'estimation': Param('relative_positions', "'relative_positions' (eq. 4.21) or "
                        "'distances' (eq. 4.22)", choices=('relative_positions',
                                                          'distances'), read_only=True),
    'estimation_iterations': Param(200, 'ADMM rounds of the estimation phase',
                                   (1, 100000), read_only=True),
    'control_iterations': Param(300, 'ADMM rounds of the control phase', (1, 100000),
                                read_only=True),
    'est_alpha_p': Param(est.ESTIMATION_PARAMS.alpha_p, 'consensus penalty alpha_p of the '
                         'estimation (eq. 4.15)', (1e-9, 1e9), read_only=True),
    'est_alpha_r': Param(est.ESTIMATION_PARAMS.alpha_r, 'constraint penalty alpha_r of '
                         'the estimation (eq. 4.16)', (1e-9, 1e9), read_only=True),
    'ctl_alpha_p': Param(ctl.CONTROL_PARAMS.alpha_p, 'consensus penalty alpha_p of the '
                         'control (eq. 4.15)', (1e-9, 1e9), read_only=True),
    'ctl_alpha_r': Param(ctl.CONTROL_PARAMS.alpha_r, 'constraint penalty alpha_r of the '
                         'control (eq. 4.16)', (1e-9, 1e9), read_only=True),
    'cost': Param('rate', "control cost: 'rate' (eq. 4.23) or 'nominal' (eq. 4.25)",
                  choices=('rate', 'nominal'), read_only=True),
    'k': Param(1.0, 'gain k of eq. 4.25 [1/s]', (0.0, 1e6), read_only=True),
    'feet': Param('pinned', "feet in the control problem: 'pinned' (every coordinate, "
                  "feet do not slide) or 'minimal' (sec. 2.4.3)",
                  choices=('pinned', 'minimal'), read_only=True),
    'timeout': Param(0.5, 'a neighbour silent this long in a round is lost [s]',
                     (1e-3, 60.0)),
    'liveliness_lease': Param(0.5, 'QoS liveliness lease of the ADMM publisher [s] '
                              '(0: off)', (0.0, 60.0), read_only=True),
    'measurement_timeout': Param(1.0, 'hold when the last measurement is older [s]',
                                 (1e-3, 60.0)),
    'max_rate': Param(0.5, 'hold instead of commanding |L_dot| above this [m/s]',
                      (1e-6, 100.0)),
    'command_period': Param(0.1, 're-send the last agreed actuator rates this often '
                            'while the next cycle runs [s]', (1e-3, 60.0), read_only=True),
    'executor': Param('events', "'events' (rclpy.experimental.EventsExecutor, about 3x "
                      "the ADMM rounds per second here) or 'single' "
                      "(SingleThreadedExecutor)", choices=EXECUTOR_KINDS, read_only=True),
    'cpu_policy': Param('normal', "Linux scheduling policy of the process: 'normal' or "
                        "'batch' (truss_util.cpu_policy)", choices=tuple(CPU_POLICIES),
                        read_only=True),
    'command_max_age': Param(3.0, 'hold when the last agreed rates are older than this '
                             '[s] (cycle too slow)', (1e-3, 600.0)),
}


class VertexAgentNode(Node):
    """One vertex agent. Parameters are declared in :meth:`_declare`; see the module docstring."""

    def __init__(self, node_name: str = topics.VERTEX_NODE, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        # runs in the namespace vertex_<i> (-r __ns:=/vertex_<i>); its own topics are relative
        p = self._declare()
        try:
            self.robot = load_robot(p['robot'])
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
        self.graph = vertex_graph(self.robot)
        g = self.graph
        self.owned = [k for k in range(self.robot.m) if self.robot.edge_owner(k) == self.vertex]
        self.anchors = est.anchors_at(
            est.foot_anchors(self.robot.support, self.robot.x0, self.robot.dim), self.vertex)
        self.spec = ctl.control_spec(self.robot, cost=p['cost'], k=p['k'], feet=p['feet'])
        sup = set(int(v) for v in self.robot.support)
        # an actuator between two pinned feet cannot change length: command exactly 0
        self.frozen = [k in self.owned and p['feet'] == 'pinned' and
                       int(self.robot.edges[k, 0]) in sup and int(self.robot.edges[k, 1]) in sup
                       for k in range(self.robot.m)]
        self.est_params = AdmmParams(alpha_p=p['est_alpha_p'], alpha_r=p['est_alpha_r'],
                                     iterations=p['estimation_iterations'])
        self.ctl_params = AdmmParams(alpha_p=p['ctl_alpha_p'], alpha_r=p['ctl_alpha_r'],
                                     iterations=p['control_iterations'])
        # state
        self.cycle = -1
        self.hold_reason = ''
        self.measurement: Optional[est.AgentMeasurement] = None
        self.measurement_time = None
        self.commands: list = []
        self.commands_expire = None
        self.x_hat = np.asarray(self.robot.x0, dtype=float).copy()
        self.x_dot = np.zeros(g.nv)
        self.L_dot = np.zeros(len(self.owned))
        self.cycle_start = 0.0
        self.cycles_done = 0
        self.est_agent: Optional[Agent] = None
        self.ctl_agent: Optional[Agent] = None
        # wiring
        nbrs = {j: topics.vertex_name(j) for j in g.neighbours[self.vertex]}
        self.rounds = RoundMachine(self.vertex, sorted(nbrs), nv=g.nv, round_timeout=p['timeout'],
                                   name=topics.vertex_name, agent_word='vertex')
        self.exchange = AdmmExchange(self, self.name_, self.vertex, nbrs, self.rounds,
                                     self._on_cycle_done, liveliness_lease=p['liveliness_lease'])
        self.current: Optional[VertexCycle] = None
        self.last_done: Optional[Done] = None
        self.disagreement = 0.0
        self.cmd_pub = self.create_publisher(MotorCommand, 'actuator_cmd', qos.QOS_COMMAND)
        self.status_pub = self.create_publisher(ModuleStatus, 'status', qos.QOS_STATUS)
        self._meas_topic = topics.fq('measurement', self.get_namespace())
        self.create_subscription(VertexMeasurement, 'measurement', self._on_measurement,
                                 qos.QOS_SENSOR)
        self._task_topic = topics.fq(topics.PLANNER_TASK,
                                     topics.collective_namespace(self.get_namespace()))
        self.create_subscription(TaskCommand, self._task_topic, self._on_task, qos.QOS_COMMAND)
        self.create_timer(1.0 / p['rate'], self._on_tick)
        self.create_timer(min(0.05, p['timeout'] / 4.0), self._on_check)
        self.create_timer(p['command_period'], self._on_repeat)
        self.last_cmd_time = None
        self.get_logger().info(
            f'{self.name_}: robot {self.robot.name}, neighbours {sorted(nbrs)}, owns edges '
            f'{self.owned}, anchors {[(a.vertex, a.axis) for a in self.anchors]}')

    # -- parameters ---------------------------------------------------------------------------
    def _declare(self) -> dict:
        return declare_parameters(self, PARAMS)

    # -- inputs -------------------------------------------------------------------------------
    def _on_measurement(self, msg: VertexMeasurement) -> None:
        try:
            self.measurement = vertex_measurement_from_msg(msg, self._meas_topic, self.robot,
                                                           self.vertex)
            self.measurement_time = self.get_clock().now()
        except MessageError as exc:
            self.get_logger().warning(str(exc), throttle_duration_sec=2.0)

    def _on_task(self, msg: TaskCommand) -> None:
        try:
            cmds = task_from_msg(msg, self._task_topic, self.robot, self.vertex)
        except MessageError as exc:
            self.get_logger().warning(str(exc), throttle_duration_sec=2.0)
            return
        self.commands = cmds
        self.commands_expire = (self.get_clock().now().nanoseconds * 1e-9 + msg.duration
                                if msg.duration > 0 else None)

    def set_commands(self, commands: list) -> None:
        """Replace the commands this agent holds (research/test use; normally /planner/task)."""
        self.commands = list(commands)
        self.commands_expire = None

    # -- cycle --------------------------------------------------------------------------------
    def _on_tick(self) -> None:
        if self.rounds.active:
            return
        now = self.get_clock().now()
        reason = ''
        if self.measurement is None:
            reason = 'no measurement yet'
        else:
            age = (now - self.measurement_time).nanoseconds * 1e-9
            if age > self.p['measurement_timeout']:
                reason = f'measurement {age:.2f} s old'
        causes = None
        lost = self.exchange.not_alive()
        if not reason and lost:
            names = ', '.join(self.exchange.neighbour_names[j] for j in lost)
            reason, causes = f'neighbour silent: {names} (liveliness lost)', lost
        if self.commands_expire is not None and now.nanoseconds * 1e-9 > self.commands_expire:
            self.commands, self.commands_expire = [], None
        # never reuse a cycle number; join neighbours that are already further
        cycle = max(self.rounds.cycle + 1, self.rounds.max_cycle_seen)
        self.cycle = cycle
        self.cycle_start = time.perf_counter()
        self.current = VertexCycle(self, self.measurement, self.commands)
        # a hold of this agent starts the cycle only to abort it: the neighbours hold too
        self.exchange.start(cycle, self.current, hold_reason=reason, causes=causes)

    @property
    def busy(self) -> bool:
        return self.rounds.active

    def _on_cycle_done(self, done: Done) -> None:
        self.last_done = done
        if self.current is not None:
            self.disagreement = self.current.disagreement
        if done.reason or done.result is None:
            # the multipliers of an aborted phase are meaningless: start the next cycle cold
            self.est_agent = None
            self.ctl_agent = None
            self._hold(done.reason)
            return
        x_dot = done.result
        self.x_dot = x_dot.copy()
        L_dot = ctl.actuator_rates(self.x_hat, self.robot.edges, x_dot, self.owned)
        L_dot[[self.frozen[k] for k in self.owned]] = 0.0
        if not np.all(np.isfinite(L_dot)):
            self._hold('non-finite actuator command')
            return
        if len(L_dot) and np.max(np.abs(L_dot)) > self.p['max_rate']:
            self._hold(f'actuator command {np.max(np.abs(L_dot)):.3f} m/s above max_rate')
            return
        self.L_dot = L_dot
        now = self.get_clock().now()
        self.last_cmd_time = now
        stamp = now.to_msg()
        for k, v in zip(self.owned, L_dot):
            self.cmd_pub.publish(actuator_command(k, v, stamp))
        self.hold_reason = ''
        self.cycles_done += 1
        self._status(False, '')

    def _on_repeat(self) -> None:
        """Keep the last agreed rates alive at the actuators while the next cycle runs (a motor
        command expires at the simulator after its ``command_timeout``), for at most
        ``command_max_age`` s."""
        if self.hold_reason or self.last_cmd_time is None:
            return
        now = self.get_clock().now()
        age = (now - self.last_cmd_time).nanoseconds * 1e-9
        if age > self.p['command_max_age']:
            self.last_cmd_time = None
            self._hold(f'last agreed command {age:.1f} s old (control cycle too slow)')
            return
        stamp = now.to_msg()
        for k, v in zip(self.owned, self.L_dot):
            self.cmd_pub.publish(actuator_command(k, v, stamp))

    def _on_check(self) -> None:
        if self.rounds.active:
            self.exchange.check()
        else:
            lost = self.exchange.not_alive()       # between cycles: QoS liveliness only
            if lost:
                names = ', '.join(self.exchange.neighbour_names[j] for j in lost)
                self._hold(f'neighbour silent: {names} (liveliness lost)')

    def _hold(self, reason: str) -> None:
        self.last_cmd_time = None
        if reason != self.hold_reason:
            self.get_logger().warning(f'{self.name_}: hold: {reason}')
        self.hold_reason = reason
        self.L_dot = np.zeros(len(self.owned))
        stamp = self.get_clock().now().to_msg()
        for k in self.owned:
            self.cmd_pub.publish(actuator_command(k, 0.0, stamp, hold=True, reason=reason))
        self._status(True, reason)

    def _status(self, hold: bool, reason: str) -> None:
        res = self.current.last_result if self.current is not None else None
        it = self.last_done.iterations if self.last_done is not None else (0, 0)
        self.status_pub.publish(status_msg(
            self.name_, max(self.cycle, 0), self.get_clock().now().to_msg(), hold, reason,
            it[0], it[1], self.disagreement, 0.0 if res is None else res.primal,
            time.perf_counter() - self.cycle_start if self.cycle_start else 0.0))


def main(args=None) -> None:
    """Entry point of the ``admm_node`` executable (run it in the namespace ``vertex_<i>``)."""
    run_node(VertexAgentNode, 'admm_node', args,
             teardown_watchdog=3.0)        # Fast DDS can deadlock in teardown


if __name__ == '__main__':
    main()
