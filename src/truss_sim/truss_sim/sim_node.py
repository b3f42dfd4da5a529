"""``truss_sim`` node: steps the simulator on a wall timer and closes the loop.

The simulator is the quasistatic core :class:`truss_sim.core.Simulator` (``physics:=quasistatic``,
the default) or the MuJoCo backend :class:`truss_sim.dynamics.DynamicSimulator`
(``physics:=mujoco``); both have the same interface, so topics, messages, QoS, sensors and noise
are the same.

Run: ``ros2 run truss_sim truss_sim --ros-args -p robot:=octahedron`` (without ros2cli:
``<install>/lib/truss_sim/truss_sim --ros-args -p robot:=octahedron``).

Timing. A steady (wall) timer fires at ``step_rate * real_time_factor`` Hz; each tick advances sim
time by ``1 / step_rate`` s and (when ``publish_clock``) publishes it on ``/clock``, so nodes with
``use_sim_time:=true`` follow the simulator. Every stamp the node publishes is sim time. The node's
own ``use_sim_time`` is ignored: the sim is the clock.

Interfaces (names from :mod:`truss_util.topics`, relative: under the node's namespace, ``/`` by
default; QoS from :mod:`truss_util.qos`)::

    publishes   /clock                  rosgraph_msgs/Clock     QOS_CLOCK    every step
                module_<i>/measurement  ModuleMeasurement       QOS_SENSOR   every measurement_every
                vertex_<i>/measurement  VertexMeasurement       QOS_SENSOR   (LAR robots instead)
                truss/joint_states      sensor_msgs/JointState  QOS_STATE    every state_every
                truss/state             TrussState              QOS_STATE    every state_every
                truss/tip_events        TipEvent                QOS_EVENTS   on every tip
                truss/markers           visualization_msgs/     QOS_STATE    every markers_every
                                        MarkerArray
    subscribes  module_<i>/motor_cmd    MotorCommand            QOS_COMMAND  KIND_ROLLER
                vertex_<i>/actuator_cmd MotorCommand            QOS_COMMAND  LAR: KIND_LINEAR_ACT.,
                                                                             edges of vertex i
    service     truss_sim/reset         std_srvs/Trigger                     to the initial shape

(``/clock`` only with ``publish_clock``; ``*_every`` in steps; unqualified types are
truss_msgs.)

Default parameters: ``share/truss_sim/config/truss_sim.yaml`` (``--ros-args --params-file``).

Commands. The latest valid command of each motor is applied until it goes stale: a command is
rejected (and logged with the reason) when its velocity is NaN or infinite, its kind or motor id
does not match the topic, the motor is unknown or passive, or its header stamp is older than
``command_timeout`` s of sim time; a motor whose last command arrived more than ``command_timeout``
s of sim time ago is commanded 0 (logged once). A stale command also stops its motor at once:
it is the sender's newest decision, so the command the motor runs (and any waiting one) is
superseded too, though it is not stale yet; a 36-module collective whose cycles ran late kept
running the previous cycle's rates for up to ``command_timeout`` that way and crossed its
rigidity limit. ``hold: true`` means velocity 0.
A command with a future ``apply_at`` waits until the first step that starts at or after it (less
half a step), so the commands that the agents of one control cycle compute at slightly
different times (all with the same ``apply_at``) switch their motors in the same step. A newer
command of a motor is its sender's intent from its own apply time on: it replaces the waiting
ones due at that time or later and leaves those due earlier; one without ``apply_at`` (a hold)
takes effect at once and replaces all. ``apply_at`` more than ``command_timeout`` ahead is
rejected; it is ignored (on arrival) when the header stamp is that far ahead, the sender then not
being on the simulator's clock (``publish_clock`` off). Without ``apply_at``, two agents whose
commands straddle a step boundary would drive their motors a step apart with the old and the new
rates, a motion no cycle commanded (a K5 in greedy mode, its actuators reversing at 0.1 m/s
between cycles, crossed its collision limit by 2.8 mm that way at 20 steps/s).
Refused simulator steps (:mod:`truss_sim.core`) are logged with their reason.
"""
from __future__ import annotations

import math
import os

# The simulator's matrices are small: one BLAS thread. A multi-threaded OpenBLAS competing for a few
# shared cores made one 144 x 144 LU take ~0.4 s instead of ~1 ms (only effective when this module
# is imported before numpy, as in the console script).
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
from collections import deque
from dataclasses import fields

import numpy as np  # noqa: E402
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from truss_kinematics.model import RobotModelError, load_robot
from truss_msgs.msg import ModuleMeasurement as ModuleMeasurementMsg
from truss_msgs.msg import MotorCommand, TipEvent, TrussState, VertexMeasurement
from visualization_msgs.msg import MarkerArray

from truss_sim import conversions as conv
from truss_util import qos, topics
from truss_util.executors import EXECUTOR_KINDS
from truss_util.node_main import run_node
from truss_util.params import Param, declare_parameters
from truss_sim.core import MOTOR_ROLLER, SimConfig, Simulator
from truss_sim.dynamics_config import PHYSICS_BACKENDS, DynamicsConfig

# (description, float range or None) of the SimConfig fields exposed as parameters
_CONFIG_DOC = {
    'max_speed': ('motor saturation speed [m/s]', (1e-6, 100.0)),
    'motor_time_constant': ('first-order motor lag time constant [s] (0: none)', (0.0, 100.0)),
    'encoder_resolution': ('encoder quantum [m] (0: no quantisation)', (0.0, 1.0)),
    'encoder_noise': ('encoder / actuator length noise std [m]', (0.0, 10.0)),
    'relative_position_noise': ('relative position noise std per coordinate [m] '
                                '(dissertation: 0.01, 0.25, 0.5)', (0.0, 10.0)),
    'contact_flip_probability': ('probability that a contact flag is reported wrong', (0.0, 1.0)),
    'support_mode': ("'pinned': support feet never move (edges between feet keep their length); "
                     "'sliding': minimal contact of sec. 2.4.3 (feet b, c may slide)", None),
    'tipping': ('3D: tip over support edges when the centre of mass leaves the support', None),
    'length_tolerance': ('relative edge length accuracy of the position solve', (1e-15, 1e-3)),
    'strain_max': ('over-constrained trusses: accept the least-squares shape while no member is '
                   'strained by more than this (relative; 0: rigid members)', (0.0, 0.0999)),
    'max_newton_iterations': ('Newton iterations per step', None),
    'rcond_min': ('refuse configurations with a smaller reciprocal condition number',
                  (1e-300, 1.0)),
    'min_edge_length': ('refuse steps that make an edge shorter than this [m]', (1e-9, 100.0)),
    'max_vertex_step': ('refuse steps that move a vertex farther than this [m]', (1e-9, 1000.0)),
    'contact_tolerance': ('a vertex this close to the ground is in contact [m]', (1e-12, 1.0)),
    'com_tolerance': ('centre of mass inside the support within this margin [m]', (1e-15, 1.0)),
    'max_tips_per_step': ('refuse a step that does not settle within this many tips', None),
}

_NODE_DEFAULTS = {'relative_position_noise': 0.01}   # the node's default differs from SimConfig's

# (description, range) of the DynamicsConfig fields: parameters of physics 'mujoco'
_DYNAMICS_DOC = {
    'physics_timestep': ('mujoco: physics time step [s]', (1e-5, 0.01)),
    'total_mass': ('mujoco: total robot mass [kg], distributed like the robot file masses; '
                   '0: the file masses as they are', (0.0, 1e6)),
    'vertex_radius': ('mujoco: radius of the vertex spheres that touch the ground [m]',
                      (1e-4, 1.0)),
    'friction': ('mujoco: Coulomb friction coefficient vertex-ground', (1e-6, 10.0)),
    'pid_kp': ('mujoco: drive PID proportional gain (eq. 2.41) [N/m]', (1e-6, 1e9)),
    'pid_ki': ('mujoco: drive PID integral gain [N/(m s)] (0: none)', (0.0, 1e10)),
    'pid_kd': ('mujoco: drive PID derivative gain [N s/m]', (0.0, 1e8)),
    'max_force': ('mujoco: drive force limit [N]', (1e-6, 1e7)),
    'max_following_error': ('mujoco: a drive reference stays this close to its true position '
                            '[m]', (1e-6, 10.0)),
    'drive_inertia': ('mujoco: inertia of each drive reflected to its motor coordinate [kg]',
                      (1e-6, 1e4)),
    'edge_timeconst': ('mujoco: time constant of the soft edge-length constraints [s]',
                       (1e-5, 1.0)),
    'drive_rate': ('mujoco: rate of the drives\' reference and integral updates [Hz]',
                   (0.1, 1e5)),
    'contact_distance': ('mujoco: a vertex this close to its resting height is in contact [m]',
                         (1e-6, 1.0)),
    'settle_time': ('mujoco: the initial shape settles under gravity this long before time 0 '
                    '[s]', (0.0, 100.0)),
}


def _parameters() -> dict[str, Param]:
    """The node's parameters (defaults, descriptions, ranges)."""
    spec = {
        'robot': Param('octahedron', 'robot description: a YAML file or a library name '
                       '(share/truss_kinematics/config/robots/<name>.yaml)', read_only=True),
        'robot_file': Param('', 'robot description YAML file; when set it overrides robot',
                            read_only=True),
        'step_rate': Param(50.0, 'simulation steps per second of sim time [Hz]',
                           (0.1, 10000.0), read_only=True),
        'real_time_factor': Param(1.0, 'sim seconds per wall second (> 1: faster than real '
                                  'time)', (0.001, 1000.0)),
        'publish_clock': Param(True, 'publish /clock for use_sim_time nodes', read_only=True),
        'seed': Param(0, 'seed of the sensor noise generator', (0, 2**31 - 1), read_only=True),
        'command_timeout': Param(0.5, 'a motor command older than this [s of sim time] is '
                                 'stale (motor target 0)', (1e-6, 1e6)),
        'measurement_every': Param(1, 'publish measurements every k steps', (1, 100000),
                                   read_only=True),
        'state_every': Param(1, 'publish truss/state and truss/joint_states every k steps',
                             (1, 100000), read_only=True),
        'markers_every': Param(5, 'publish truss/markers every k steps', (1, 100000),
                               read_only=True),
        'frame_id': Param(conv.FRAME_ID, 'frame of positions and markers', read_only=True),
        'executor': Param('events', "executor of main(): 'events' "
                          "(rclpy.experimental.EventsExecutor, ~1.4x the step rate of 'single' "
                          "here) or 'single' (SingleThreadedExecutor)", read_only=True,
                          choices=EXECUTOR_KINDS),
        'physics': Param('quasistatic', "physics backend: 'quasistatic' (truss_sim.core: shape "
                         "from the kinematics, rigid tips) or 'mujoco' (truss_sim.dynamics: "
                         'inertia, gravity, compliance, contact with friction; 3D robots)',
                         read_only=True, choices=PHYSICS_BACKENDS),
    }
    defaults = SimConfig()
    for f in fields(SimConfig):
        text, frange = _CONFIG_DOC[f.name]
        value = _NODE_DEFAULTS.get(f.name, getattr(defaults, f.name))
        if isinstance(value, int) and not isinstance(value, bool):
            frange = (1, 10000)
        choices = ('pinned', 'sliding') if f.name == 'support_mode' else None
        spec[f.name] = Param(value, text, frange, read_only=True, choices=choices)
    dyn = DynamicsConfig()
    for f in fields(DynamicsConfig):
        text, frange = _DYNAMICS_DOC[f.name]
        spec[f.name] = Param(float(getattr(dyn, f.name)), text, frange, read_only=True)
    return spec


PARAMS = _parameters()


class TrussSimNode(Node):
    """The simulator node (module docstring). Parameters are declared in :meth:`_declare`."""

    def __init__(self, **kwargs) -> None:
        super().__init__(topics.SIM_NODE, **kwargs)
        self._declare()
        p = self._params()
        which = 'robot_file' if p['robot_file'] else 'robot'
        try:
            self.robot = load_robot(p[which])
        except RobotModelError as exc:
            raise ValueError(f'parameter {which}: {exc}') from None
        cfg = SimConfig(**{f.name: p[f.name] for f in fields(SimConfig)})
        self.physics = p['physics']
        if self.physics == 'mujoco':
            self.sim = self._dynamic_simulator(p, cfg, which)
        else:
            self.sim = Simulator(self.robot, cfg, seed=p['seed'])
        self.dt = 1.0 / p['step_rate']
        self.step_rate = p['step_rate']
        self.command_timeout = p['command_timeout']
        self.publish_clock = p['publish_clock']
        self.every = {k: p[f'{k}_every'] for k in ('measurement', 'state', 'markers')}
        self.frame_id = p['frame_id']
        if self.get_parameter('use_sim_time').value:
            self.get_logger().warning('use_sim_time is true on the simulator: ignored, the '
                                      'simulator is the clock (stamps are sim time)')
        # latest valid command per motor id: (velocity, sim time received)
        self._commands: dict[int, tuple[float, float]] = {}
        # motor -> [(apply_at, velocity), ...] in apply_at order: commands waiting for their time
        self._pending: dict[int, list[tuple[float, float]]] = {}
        self._stale_logged: set[int] = set()
        self._last_log: dict[str, float] = {}
        self.rejections: deque[tuple[str, str]] = deque(maxlen=200)   # (topic, reason), for tests
        self.refusals: deque[tuple[float, str]] = deque(maxlen=200)
        self.last_result = None
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)

        lar = self.sim.motor_kind != MOTOR_ROLLER
        self._clock_pub = (self.create_publisher(ClockMsg, topics.CLOCK, qos.QOS_CLOCK)
                           if self.publish_clock else None)
        self._state_pub = self.create_publisher(TrussState, topics.TRUSS_STATE, qos.QOS_STATE)
        self._joint_pub = self.create_publisher(JointState, topics.JOINT_STATES, qos.QOS_STATE)
        self._marker_pub = self.create_publisher(MarkerArray, topics.MARKERS, qos.QOS_STATE)
        self._tip_pub = self.create_publisher(TipEvent, topics.TIP_EVENTS, qos.QOS_EVENTS)
        self._meas_pubs = []
        self._subs = []
        if not lar:
            self._joint_names = [topics.module_name(i) for i in range(self.robot.n_modules)]
            for i in range(self.robot.n_modules):
                self._meas_pubs.append(self.create_publisher(
                    ModuleMeasurementMsg, topics.module_topic(i, 'measurement'), qos.QOS_SENSOR))
                name = topics.module_topic(i, 'motor_cmd')
                topic = topics.fq(name, self.get_namespace())      # for the log messages
                self._subs.append(self.create_subscription(
                    MotorCommand, name, lambda msg, i=i, t=topic: self._on_module_cmd(msg, i, t),
                    qos.QOS_COMMAND))
        else:
            self._joint_names = [f'edge_{k}' for k in range(self.robot.m)]
            for v in range(self.robot.n):
                self._meas_pubs.append(self.create_publisher(
                    VertexMeasurement, topics.vertex_topic(v, 'measurement'), qos.QOS_SENSOR))
                name = topics.vertex_topic(v, 'actuator_cmd')
                topic = topics.fq(name, self.get_namespace())      # for the log messages
                self._subs.append(self.create_subscription(
                    MotorCommand, name, lambda msg, v=v, t=topic: self._on_actuator_cmd(msg, v, t),
                    qos.QOS_COMMAND))
        self._reset_srv = self.create_service(Trigger, topics.SIM_RESET, self._on_reset)
        self._rtf = p['real_time_factor']
        self._timer = self.create_timer(1.0 / (self.step_rate * self._rtf), self._on_timer,
                                        clock=self._wall)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        for event in self.sim.initial_tips:
            self._tip_pub.publish(conv.tip_event_to_msg(event))
        self._publish(force=True)
        self.get_logger().info(
            f'simulating {self.robot.name!r} ({self.robot.source}): {len(self.sim.motor_ids)} '
            f'{self.sim.motor_kind} motors, {self.step_rate:g} Hz x {self._rtf:g} real time, '
            f'physics {self.physics}'
            + (f' (support_mode {cfg.support_mode})' if self.physics == 'quasistatic' else
               f' ({self.sim.masses.sum():g} kg, {cfg.max_speed:g} m/s drives)')
            + f', clock {"on" if self.publish_clock else "off"}')

    def _dynamic_simulator(self, p: dict, cfg: SimConfig, which: str):
        """The MuJoCo backend (imported only when chosen); bad values name the parameter."""
        try:
            dyn = DynamicsConfig(**{f.name: p[f.name] for f in fields(DynamicsConfig)})
        except ValueError as exc:
            raise ValueError(str(exc).replace('DynamicsConfig.', 'parameter ', 1)) from None
        from truss_sim.dynamics import DynamicSimulator
        try:
            return DynamicSimulator(self.robot, cfg, dyn, seed=p['seed'])
        except ValueError as exc:
            raise ValueError(f'parameter {which}: {exc}') from None

    # ------------------------------------------------------------------------------------------
    # parameters

    def _declare(self) -> None:
        self._p = declare_parameters(self, PARAMS)

    def _params(self) -> dict:
        return dict(self._p)

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        for prm in params:
            if prm.name == 'real_time_factor':
                rtf = float(prm.value)
                if not (math.isfinite(rtf) and rtf > 0.0):
                    return SetParametersResult(successful=False,
                                               reason='real_time_factor must be > 0')
                self._rtf = rtf
                self._timer.timer_period_ns = int(round(1e9 / (self.step_rate * rtf)))
            elif prm.name == 'command_timeout':
                self.command_timeout = float(prm.value)
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------------------------------
    # commands

    def _log_throttled(self, key: str, text: str, period: float = 1.0) -> None:
        """Warn at most once per ``period`` wall seconds per ``key``
        (each reason is still logged)."""
        now = self._wall.now().nanoseconds * 1e-9
        if now - self._last_log.get(key, -math.inf) >= period:
            self._last_log[key] = now
            self.get_logger().warning(text)

    def _reject(self, topic: str, reason: str) -> None:
        self.rejections.append((topic, reason))
        key = f'{topic}:{reason.split(" ")[0]}:{reason[-12:]}'
        self._log_throttled(key, f'rejected command on {topic}: {reason}')

    def _accept(self, motor_id: int, msg: MotorCommand, topic: str) -> None:
        velocity = 0.0 if msg.hold else msg.velocity          # hold: the sender stands still
        reason = self.sim.validate_command(motor_id, velocity)
        if reason is not None:
            self._reject(topic, reason)
            return
        velocity = float(velocity)
        now = self.sim.time
        stamp = conv.time_from_msg(msg.header.stamp)
        if stamp > 0.0 and stamp < now - self.command_timeout:
            self._reject(topic, f'stale: stamped {stamp:.3f} s, sim time {now:.3f} s '
                                f'(command_timeout {self.command_timeout} s)')
            # the sender has decided anew, too late to apply: its previous command (computed on
            # an older state still) is superseded as well, and the motor stops
            self._pending.pop(motor_id, None)
            if motor_id in self._commands:
                self._commands[motor_id] = (0.0, now)
            return
        apply_at = conv.time_from_msg(msg.apply_at)
        if apply_at > 0.0 and stamp > now + self.command_timeout:
            # the sender's clock is not this simulator's (publish_clock off, the sender on
            # system time): its apply_at cannot be placed on the sim clock, so on arrival
            self._log_throttled(f'{topic}:clock', f'{topic}: command stamped {stamp:.3f} s, '
                                f'{stamp - now:.3f} s ahead of sim time: the sender is not on '
                                'the simulator clock; apply_at ignored', period=60.0)
            apply_at = 0.0
        if apply_at > now + self.command_timeout:
            self._reject(topic, f'apply_at {apply_at:.3f} s is more than command_timeout '
                                f'{self.command_timeout} s ahead of sim time {now:.3f} s')
            return
        # the newest command is the sender's intent from its apply time on: it replaces what
        # waits for that time or later, and leaves what is due earlier
        waiting = [(a, v) for a, v in self._pending.get(motor_id, []) if a < apply_at]
        if apply_at > now + 0.5 * self.dt:
            self._pending[motor_id] = waiting + [(apply_at, velocity)]
            return
        self._pending.pop(motor_id, None)
        self._commands[motor_id] = (velocity, now)
        self._stale_logged.discard(motor_id)

    def _on_module_cmd(self, msg: MotorCommand, module_id: int, topic: str) -> None:
        if msg.kind != MotorCommand.KIND_ROLLER:
            self._reject(topic, f'kind {msg.kind} is not KIND_ROLLER ({MotorCommand.KIND_ROLLER})')
            return
        if msg.motor_id != module_id:
            if msg.motor_id >= self.robot.n_modules:
                self._reject(topic, f'unknown module {msg.motor_id} (robot {self.robot.name!r} has '
                                    f'modules 0..{self.robot.n_modules - 1})')
            else:
                self._reject(topic, f'motor_id {msg.motor_id} on the topic of module {module_id}')
            return
        self._accept(module_id, msg, topic)

    def _on_actuator_cmd(self, msg: MotorCommand, vertex: int, topic: str) -> None:
        if msg.kind != MotorCommand.KIND_LINEAR_ACTUATOR:
            self._reject(topic, f'kind {msg.kind} is not KIND_LINEAR_ACTUATOR '
                                f'({MotorCommand.KIND_LINEAR_ACTUATOR})')
            return
        k = int(msg.motor_id)
        if k >= self.robot.m:
            self._reject(topic, f'unknown actuator {k} (robot {self.robot.name!r} has edges '
                                f'0..{self.robot.m - 1})')
            return
        if self.robot.edge_owner(k) != vertex:
            self._reject(topic, f'edge {k} is owned by vertex {self.robot.edge_owner(k)}, not '
                                f'{vertex}')
            return
        self._accept(k, msg, topic)

    def _targets(self) -> dict[int, float]:
        now = self.sim.time
        for mid in list(self._pending):
            queue = self._pending[mid]
            due = [(a, v) for a, v in queue if a <= now + 0.5 * self.dt]
            if due:
                at, vel = due[-1]                   # the latest due one is in force now
                self._commands[mid] = (vel, at)
                self._stale_logged.discard(mid)
                rest = queue[len(due):]
                if rest:
                    self._pending[mid] = rest
                else:
                    del self._pending[mid]
        out = {}
        for mid, (vel, received) in self._commands.items():
            if now - received > self.command_timeout + 1e-9:
                if mid not in self._stale_logged and vel != 0.0:
                    self._stale_logged.add(mid)
                    self.get_logger().warning(
                        f'command for motor {mid} is stale (last received {now - received:.3f} '
                        f's of sim time ago > command_timeout {self.command_timeout} s): motor '
                        'target 0')
                continue
            out[mid] = vel
        return out

    # ------------------------------------------------------------------------------------------
    # stepping and publishing

    def _on_timer(self) -> None:
        if not self.context.ok():
            return
        try:
            self.step_once()
        except Exception:                                   # noqa: BLE001
            if self.context.ok():
                raise                                       # a real error
            # shutting down (Ctrl-C): publishing on an invalidated context fails; stop quietly

    def step_once(self):
        """One simulator step with the current commands, then publish (also used by tests)."""
        result = self.sim.step(self._targets(), self.dt)
        self.last_result = result
        if not result.accepted:
            self.refusals.append((result.time, result.reason))
            self._log_throttled(f'refused:{result.reason[:40]}',
                                f'step {result.step} refused: {result.reason}')
        for event in result.tips:
            self._tip_pub.publish(conv.tip_event_to_msg(event))
            self.get_logger().info(f'tipped over edge {event.pivot} by '
                                   f'{math.degrees(event.angle):.1f} deg: support '
                                   f'{event.old_support} -> {event.new_support}')
        self._publish()
        return result

    def _publish(self, force: bool = False) -> None:
        step = self.sim.step_count
        if self._clock_pub is not None:
            self._clock_pub.publish(conv.clock_msg(self.sim.time))
        if force or step % self.every['measurement'] == 0:
            if self.sim.motor_kind == MOTOR_ROLLER:
                for pub, meas in zip(self._meas_pubs, self.sim.measurements()):
                    pub.publish(conv.module_measurement_to_msg(meas, self.frame_id))
            else:
                for pub, meas in zip(self._meas_pubs, self.sim.measurements()):
                    pub.publish(conv.vertex_measurement_to_msg(meas, self.frame_id))
        need_state = force or step % self.every['state'] == 0
        need_markers = force or step % self.every['markers'] == 0
        if not (need_state or need_markers):
            return
        state = self.sim.state
        if need_state:
            self._state_pub.publish(conv.truss_state_to_msg(state, self.robot.name,
                                                            self.robot.edges,
                                                            self.frame_id))
            if self.sim.motor_kind == MOTOR_ROLLER:
                vel = np.zeros(self.robot.n_modules)
                vel[list(self.sim.motor_ids)] = state.motor_velocities
                self._joint_pub.publish(conv.joint_state_msg(state.time, self._joint_names,
                                                             state.module_positions, vel))
            else:
                self._joint_pub.publish(conv.joint_state_msg(state.time, self._joint_names,
                                                             state.motor_positions,
                                                             state.motor_velocities))
        if need_markers:
            self._marker_pub.publish(conv.markers_msg(state, self.robot.edges, self.frame_id))

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.sim.reset(keep_time=True)
        self._commands.clear()
        self._pending.clear()
        self._stale_logged.clear()
        self._publish(force=True)
        response.success = True
        response.message = (f'reset {self.robot.name!r} to its initial shape at sim time '
                            f'{self.sim.time:.3f} s')
        self.get_logger().info(response.message)
        return response


def main(args=None) -> None:
    """Entry point of the ``truss_sim`` executable."""
    run_node(TrussSimNode, 'truss_sim', args)


if __name__ == '__main__':
    main()
