"""Quasistatic simulator core: the pure stepping code behind the ``truss_sim`` node (no rclpy).

Public API (stable; other packages build on it)::

    from truss_kinematics.model import load_robot
    from truss_sim.core import Simulator, SimConfig

    sim = Simulator(load_robot('octahedron'), SimConfig(support_mode='pinned'), seed=0)
    sim.motor_ids                 # (1, 2, 4, 5, 7, 8, 10, 11): active module ids (LAR: edge ids)
    sim.motor_kind                # 'roller' or 'linear_actuator'
    result = sim.step({3: 0.05}, dt=0.02)   # motor id -> velocity command [m/s]; missing -> 0
    result.accepted, result.reason, result.tips
    st = sim.state                # SimState snapshot: x, module_positions, support, motors, ...
    sim.measurements()            # [ModuleMeasurement] (isoperimetric) or [VertexMeasurement] (LAR)
    sim.reset()                   # back to the initial state (the clock keeps running)

What one :meth:`Simulator.step` does (secs. 2.4.3, 3.4):

1. Validate the commands (:class:`CommandError` names the motor and the problem: unknown id,
   passive module, NaN or infinite velocity). Missing motors are commanded 0.
2. Motors (:mod:`truss_sim.motors`): saturate at ``max_speed``, first-order lag, integrate.
   Rollers move their module positions ``s`` (so ``L = B^T s + c``, eq. 3.14: the edge behind a
   module grows by ``ds``, the one ahead shrinks, every tube keeps its length); linear actuators
   move their lengths ``L`` directly.
3. Geometry (:mod:`truss_sim.solver`): Newton, warm-started from the current shape moved by the
   previous step's displacement (when that is closer), finds the vertex positions that meet
   the new lengths to ``length_tolerance`` (relative) with the support held (``support_mode``).
4. Contact (:mod:`truss_kinematics.tipping`): a vertex may not go below the ground (3D and 2D
   ``plane: vertical`` robots: the last coordinate is the height); in 3D, when the centre of mass
   leaves the support triangle the body tips about the nearest support edge until the next vertex
   lands, repeated until it is inside. Each tip is a :class:`TipEvent` in the result.
5. When any of 2-4 fails the step is **refused**: the result says why, vertex positions, module
   positions / actuator lengths, support and tip count stay exactly as they were, and the motors
   stall (velocity 0: the truss blocks them). Time and the step counter advance either way.

2D robots move in their plane; their support vertices are the configured fixed vertices (pinned,
or vertex ``b`` sliding along ``b - a`` in ``'sliding'`` mode); they never tip. A ``plane:
vertical`` robot stands on the ground ``y = 0`` (its support level, no vertex below it; the
contact flags are the fixed vertices, as for every 2D robot); a ``plane: floor`` robot has no
ground.

Determinism: the dynamics use no randomness; sensor noise comes from
``numpy.random.default_rng(seed)`` (re-seeded by :meth:`Simulator.reset`), drawn in a fixed order.
The same seed, command sequence and sequence of ``measurements()`` calls give bit-identical results.

Notation
--------
x        vertex positions, shape (n, dim)
s        module positions along their tubes (encoder positions), shape (n_modules,); passive: 0
q        motor positions: ``s`` of the active modules, or the actuator lengths ``L`` of a LAR, (k,)
B        tube matrix (eq. 3.14), shape (n_modules, m); ``L = B^T s + c`` with ``c`` the tube length
         on each tube's last edge and the fixed length on edges outside every tube
L        edge lengths, shape (m,)
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields

import numpy as np
from truss_kinematics.isoperimetric import module_positions
from truss_kinematics.mass import center_of_mass
from truss_kinematics.model import Robot
from truss_kinematics.rigidity import edge_lengths

from truss_sim.layout import MOTOR_LINEAR_ACTUATOR, MOTOR_ROLLER, CommandError, MotorLayout
from truss_sim.motors import MotorParams, lag_step, quantise, saturate
from truss_sim.sensors import ModuleMeasurement, NoiseParams, VertexMeasurement
from truss_sim.solver import SUPPORT_MODES, NewtonSystem, newton_system, solve_positions
from truss_kinematics.tipping import TipEvent, TippingError, com_inside, settle, support_margins

__all__ = ['SimConfig', 'standing_shape', 'SimState', 'StepResult', 'Simulator', 'CommandError',
           'TipEvent', 'ModuleMeasurement', 'VertexMeasurement', 'MOTOR_ROLLER',
           'MOTOR_LINEAR_ACTUATOR']


@dataclass(frozen=True)
class SimConfig:
    """Simulator parameters (the ``truss_sim`` node declares one ROS parameter per field).

    Attributes
    ----------
    max_speed : float
        Motor saturation speed [m/s].
    motor_time_constant : float
        First-order motor lag [s] (0: none).
    encoder_resolution : float
        Encoder quantum [m] (0: none).
    encoder_noise : float
        Encoder / actuator-length noise standard deviation [m].
    relative_position_noise : float
        Relative position noise standard deviation per coordinate [m].
    contact_flip_probability : float
        Probability that a reported contact flag is wrong.
    support_mode : {'pinned', 'sliding'}
        Contact model of the support (:mod:`truss_sim.solver`).
    tipping : bool
        3D: tip over support edges (sec. 2.4.3). Ignored in 2D (never tips).
    length_tolerance : float
        Relative edge length accuracy the position solve must reach.
    strain_max : float
        Over-constrained trusses (more members than shape coordinates, e.g. K5): members are
        compliant and the position solve accepts the least-squares shape while no member is
        strained by more than this (relative; :mod:`truss_sim.solver`). 0: rigid members, the
        lengths must be consistent to ``length_tolerance``.
    max_newton_iterations : int
    rcond_min : float
        Refuse a configuration whose Newton matrix has a smaller reciprocal condition number.
    min_edge_length : float
        Refuse a step that would make an edge shorter than this [m].
    max_vertex_step : float
        Refuse a step in which a vertex would move farther than this [m] (branch jump).
    contact_tolerance : float
        A vertex this close to the ground counts as in contact [m].
    com_tolerance : float
        The centre of mass counts as inside the support within this margin [m].
    max_tips_per_step : int
        Refuse a step that does not come to rest within this many tips.
    """

    max_speed: float = 0.2
    motor_time_constant: float = 0.05
    encoder_resolution: float = 1e-4
    encoder_noise: float = 0.0
    relative_position_noise: float = 0.0
    contact_flip_probability: float = 0.0
    support_mode: str = 'pinned'
    tipping: bool = True
    length_tolerance: float = 1e-9
    strain_max: float = 2e-3
    max_newton_iterations: int = 30
    rcond_min: float = 1e-10
    min_edge_length: float = 0.05
    max_vertex_step: float = 0.25
    contact_tolerance: float = 1e-6
    com_tolerance: float = 1e-9
    max_tips_per_step: int = 10

    def __post_init__(self) -> None:
        # motors and noise validate their own fields (messages name the SimConfig field)
        try:
            self.motor_params()
            self.noise_params()
        except ValueError as exc:
            msg = str(exc)
            for old, new in (('MotorParams.time_constant', 'SimConfig.motor_time_constant'),
                             ('MotorParams.', 'SimConfig.'),
                             ('NoiseParams.encoder', 'SimConfig.encoder_noise'),
                             ('NoiseParams.relative_position', 'SimConfig.relative_position_noise'),
                             ('NoiseParams.', 'SimConfig.')):
                if old in msg:
                    msg = msg.replace(old, new, 1)
                    break
            raise ValueError(msg) from None
        if self.support_mode not in SUPPORT_MODES:
            raise ValueError(f'SimConfig.support_mode: expected one of {SUPPORT_MODES}, got '
                             f'{self.support_mode!r}')
        if not isinstance(self.tipping, bool):
            raise ValueError(f'SimConfig.tipping: expected a bool, got {self.tipping!r}')
        positive = ('length_tolerance', 'rcond_min', 'min_edge_length', 'max_vertex_step',
                    'contact_tolerance', 'com_tolerance')
        for name in positive:
            v = getattr(self, name)
            if (isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0.0
                or math.isnan(v)):
                raise ValueError(f'SimConfig.{name}: must be a positive number, got {v!r}')
        if (isinstance(self.strain_max, bool) or not isinstance(self.strain_max, (int, float))
                or not 0.0 <= self.strain_max < 0.1):
            raise ValueError('SimConfig.strain_max: must be a number in [0, 0.1), got '
                             f'{self.strain_max!r}')
        for name in ('max_newton_iterations', 'max_tips_per_step'):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f'SimConfig.{name}: must be a positive integer, got {v!r}')

    def motor_params(self) -> MotorParams:
        """The motor part of the configuration."""
        return MotorParams(max_speed=self.max_speed, time_constant=self.motor_time_constant,
                           encoder_resolution=self.encoder_resolution)

    def noise_params(self) -> NoiseParams:
        """The sensor noise part of the configuration."""
        return NoiseParams(encoder=self.encoder_noise,
                           relative_position=self.relative_position_noise,
                           contact_flip_probability=self.contact_flip_probability)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """Names of all fields (the node's parameter names)."""
        return tuple(f.name for f in fields(cls))


@dataclass(frozen=True)
class SimState:
    """Snapshot of the simulator state (copies; safe to keep).

    Attributes
    ----------
    time : float
        Sim time [s].
    step : int
        Steps taken (accepted or refused).
    x : ndarray, shape (n, dim)
        True vertex positions [m].
    module_positions : ndarray, shape (n_modules,)
        True module positions ``s`` along their tubes [m] (empty for a LAR).
    motor_positions : ndarray, shape (k,)
        ``s`` of the active modules, or actuator lengths of a LAR [m].
    motor_velocities : ndarray, shape (k,)
        Current (lagged) motor velocities [m/s].
    motor_commands : ndarray, shape (k,)
        Last saturated velocity commands [m/s].
    edge_lengths : ndarray, shape (m,)
        ``L(x)`` [m].
    tube_lengths : ndarray, shape (n_tubes,)
        Sum of ``L(x)`` over each tube's edges [m].
    support : tuple of int
    contact : ndarray of bool, shape (n,)
        Vertices touching the ground (3D) / fixed vertices (2D).
    center_of_mass : ndarray, shape (dim,)
    tip_count : int
        Tips since construction or the last reset.
    """

    time: float
    step: int
    x: np.ndarray
    module_positions: np.ndarray
    motor_positions: np.ndarray
    motor_velocities: np.ndarray
    motor_commands: np.ndarray
    edge_lengths: np.ndarray
    tube_lengths: np.ndarray
    support: tuple[int, ...]
    contact: np.ndarray
    center_of_mass: np.ndarray
    tip_count: int


@dataclass(frozen=True)
class StepResult:
    """Outcome of one :meth:`Simulator.step`.

    Attributes
    ----------
    accepted : bool
    reason : str
        Why the step was refused; empty when accepted.
    time : float
        Sim time after the step [s].
    step : int
        Step counter after the step.
    tips : tuple of TipEvent
        Tips during this step, in order.
    newton_iterations : int
    max_length_error : float
        ``max_k |L_k(x) - L*_k| / L*_k`` of the position solve.
    saturated : tuple of int
        Motor ids whose command exceeded ``max_speed``.
    """

    accepted: bool
    reason: str
    time: float
    step: int
    tips: tuple[TipEvent, ...] = ()
    newton_iterations: int = 0
    max_length_error: float = 0.0
    saturated: tuple[int, ...] = field(default=())


def standing_shape(robot: Robot) -> tuple[np.ndarray, float]:
    """The initial shape on the ground: ``robot.x0`` with the support exactly level.

    Parameters
    ----------
    robot : truss_kinematics.model.Robot

    Returns
    -------
    x : ndarray, shape (n, dim)
    ground : float
        Height of the ground: the support vertices' mean height (3D: z; 2D ``plane: vertical``:
        y); 0 for a 2D ``plane: floor`` robot (no ground).

    Raises
    ------
    ValueError
        3D and 2D vertical: the support vertices are not level, or a vertex is below them.
    """
    x = np.array(robot.x0, dtype=float)
    support = tuple(int(v) for v in robot.support)
    ground = 0.0
    if robot.has_ground:
        up = robot.dim - 1                                    # the height coordinate
        zs = x[list(support), up]
        ground = float(zs.mean())
        if float(np.ptp(zs)) > 1e-6:
            raise ValueError(f'{robot.source}: support: support vertices {support} are '
                             f'not level (heights {zs.tolist()}); the ground is horizontal')
        x[list(support), up] = ground
        low = np.flatnonzero(x[:, up] < ground - 1e-9)
        if low.size:
            raise ValueError(f'{robot.source}: nodes[{int(low[0])}]: vertex is below '
                             f'the ground (height {x[low[0], up]:.6g} < {ground:.6g})')
    return x, ground


class Simulator:
    """Quasistatic simulator of one robot (module docstring).

    Parameters
    ----------
    robot : truss_kinematics.model.Robot
    config : SimConfig, optional
    seed : int
        Seed of the sensor-noise generator.

    Raises
    ------
    ValueError
        The robot cannot be simulated: 3D support not level or a vertex below it, the initial
        shape singular (not infinitesimally rigid with this support), or an unstable initial shape
        that does not come to rest.
    """

    def __init__(self, robot: Robot, config: SimConfig | None = None, seed: int = 0) -> None:
        self.robot = robot
        self.config = SimConfig() if config is None else config
        self.seed = int(seed)
        self._motor = self.config.motor_params()
        self._noise = self.config.noise_params()
        self.dim = robot.dim
        self._edges = np.asarray(robot.edges, dtype=int)
        self.layout = MotorLayout(robot)
        self.motor_kind = self.layout.motor_kind
        self.motor_ids: tuple[int, ...] = self.layout.motor_ids
        self._index = self.layout.index
        self._system_cache: dict[tuple[int, ...], NewtonSystem] = {}

        x, self.ground = standing_shape(robot)
        support = tuple(int(v) for v in robot.support)
        self._up = self.dim - 1 if robot.has_ground else None     # the height coordinate
        L0 = edge_lengths(x, self._edges)
        check = solve_positions(x, self._edges, L0, support, self.config.support_mode,
                                tol=self.config.length_tolerance, rcond_min=self.config.rcond_min,
                                system=self._system(x, support))
        if not check.ok:
            raise ValueError(f'{robot.source}: cannot simulate robot {robot.name!r} with support '
                             f'{support}: {check.reason}')
        self.initial_tips: tuple[TipEvent, ...] = ()
        if self.dim == 3 and self.config.tipping:
            try:
                x, support, events = settle(x, support, robot.mass, self.ground,
                                            self.config.com_tolerance,
                                            self.config.max_tips_per_step, 0.0)
            except TippingError as exc:
                raise ValueError(f'{robot.source}: initial shape is unstable: {exc}') from None
            self.initial_tips = tuple(events)
        self._x0 = x.copy()
        self._support0 = support
        if robot.is_isoperimetric:
            self._q0 = module_positions(robot, x)[self.layout.active].copy()
        else:
            self._q0 = L0.copy()
        self._time = 0.0
        self._step = 0
        self.reset(keep_time=False)
        self._tip_count = len(self.initial_tips)

    # ------------------------------------------------------------------------------------------
    # helpers

    def _system(self, x: np.ndarray, support: tuple[int, ...]) -> NewtonSystem:
        key: tuple = support
        if self.config.support_mode == 'sliding':
            # foot b slides along the horizontal direction of b - a, which a tip can turn
            w = np.array(x[support[1]] - x[support[0]], dtype=float)
            if self.dim == 3:
                w[2] = 0.0
            key = (support, tuple(np.round(w / np.linalg.norm(w), 9)))
        system = self._system_cache.get(key)
        if system is None:
            system = newton_system(x, self._edges, support, self.config.support_mode)
            if len(self._system_cache) > 64:
                self._system_cache.clear()
            self._system_cache[key] = system
        return system

    def _support_joined(self) -> bool:
        """Every pair of support vertices is an edge (pinned feet then add no extra constraint)."""
        pairs = {frozenset(map(int, e)) for e in self._edges}
        sup = self._support
        return all(frozenset((a, b)) in pairs for i, a in enumerate(sup) for b in sup[i + 1:])

    def _contact(self, x: np.ndarray, support: tuple[int, ...]) -> np.ndarray:
        if self.dim == 3:
            flags = x[:, 2] - self.ground <= self.config.contact_tolerance
        else:                       # 2D: the fixed vertices (the support never changes)
            flags = np.zeros(x.shape[0], dtype=bool)
        flags[list(support)] = True
        return flags

    # ------------------------------------------------------------------------------------------
    # public API

    @property
    def time(self) -> float:
        """Sim time [s]."""
        return self._time

    @property
    def step_count(self) -> int:
        """Steps taken (accepted or refused)."""
        return self._step

    @property
    def support(self) -> tuple[int, ...]:
        """Current support vertices."""
        return self._support

    @property
    def x(self) -> np.ndarray:
        """True vertex positions (read-only view), shape (n, dim)."""
        v = self._x.view()
        v.setflags(write=False)
        return v

    @property
    def motor_positions(self) -> np.ndarray:
        """True motor positions ``q`` (read-only view), shape (k,), in ``motor_ids`` order."""
        v = self._q.view()
        v.setflags(write=False)
        return v

    def validate_command(self, motor_id: int, velocity: float) -> str | None:
        """Why a command would be rejected, or None when it is valid
        (:meth:`truss_sim.layout.MotorLayout.validate_command`)."""
        return self.layout.validate_command(motor_id, velocity)

    def step(self, commands: Mapping[int, float] | None, dt: float) -> StepResult:
        """Advance the simulation by ``dt`` (module docstring).

        Parameters
        ----------
        commands : mapping int -> float, optional
            Velocity command per motor id [m/s]; motors not listed are commanded 0.
        dt : float
            Step length [s], positive and finite.

        Returns
        -------
        StepResult

        Raises
        ------
        CommandError
            A command is for an unknown motor or a passive module, or is NaN / infinite.
        ValueError
            ``dt`` is not a positive finite number.
        """
        if (isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt)
            or dt <= 0.0):
            raise ValueError(f'dt: must be a positive finite number of seconds, got {dt!r}')
        u = self.layout.command_vector(commands)
        cfg = self.config
        u_sat = saturate(u, self._motor.max_speed)
        saturated = tuple(self.motor_ids[k]
                          for k in np.flatnonzero(np.abs(u) > self._motor.max_speed))
        v_next, dq = lag_step(self._v, u_sat, float(dt), self._motor.time_constant)
        q_new = self._q + dq
        self._time += float(dt)
        self._step += 1

        def refuse(reason: str, iterations: int = 0, err: float = 0.0) -> StepResult:
            self._v = np.zeros_like(self._v)                # the truss blocks the motors: stall
            self._u = u_sat
            self._dx_last = None
            return StepResult(False, reason, self._time, self._step, (), iterations, err, saturated)

        L_new = self.layout.lengths_from_q(q_new)
        short = np.flatnonzero(L_new < cfg.min_edge_length)
        if short.size:
            k = int(short[0])
            return refuse(f'edge {k} would be {L_new[k]:.4f} m long (< min_edge_length '
                          f'{cfg.min_edge_length} m)')
        sol = solve_positions(self._x, self._edges, L_new, self._support, cfg.support_mode,
                              tol=cfg.length_tolerance, max_iterations=cfg.max_newton_iterations,
                              rcond_min=cfg.rcond_min, max_vertex_step=cfg.max_vertex_step,
                              system=self._system(self._x, self._support),
                              x_guess=None if self._dx_last is None else self._x + self._dx_last,
                              strain_max=cfg.strain_max)
        if not sol.ok:
            reason = sol.reason
            if (cfg.support_mode == 'pinned' and 'inconsistent lengths' in reason
                and not self._support_joined()):
                reason += (f' (support {self._support} is not joined by edges on every side, '
                           'so pinned '
                           "feet over-constrain the truss; support_mode 'sliding' lets "
                           "feet slide)")
            return refuse(reason, sol.iterations, sol.max_relative_error)
        x_new = sol.x
        support = self._support
        tips: list[TipEvent] = []
        if self._up is not None:
            others = np.ones(self.robot.n, dtype=bool)
            others[list(support)] = False
            up = self._up
            low = np.flatnonzero(others & (x_new[:, up] < self.ground - cfg.contact_tolerance))
            if low.size:
                v = int(low[0])
                return refuse(f'vertex {v} would go {self.ground - x_new[v, up]:.4f} m below '
                              'the ground',
                              sol.iterations, sol.max_relative_error)
        if self.dim == 3 and cfg.tipping:
            try:
                x_new, support, tips = settle(x_new, support, self.robot.mass, self.ground,
                                              cfg.com_tolerance, cfg.max_tips_per_step,
                                              self._time)
            except TippingError as exc:
                return refuse(str(exc), sol.iterations, sol.max_relative_error)
        self._dx_last = sol.x - self._x if not tips else None   # predictor for the next warm start
        self._x = x_new
        self._q = q_new
        self._v = v_next
        self._u = u_sat
        self._support = tuple(int(v) for v in support)
        self._tip_count += len(tips)
        return StepResult(True, '', self._time, self._step, tuple(tips), sol.iterations,
                          sol.max_relative_error, saturated)

    @property
    def state(self) -> SimState:
        """Snapshot of the current state (:class:`SimState`)."""
        L = edge_lengths(self._x, self._edges)
        s = self.layout.s_full(self._q) if self.motor_kind == MOTOR_ROLLER else np.zeros(0)
        tubes = self.layout.tube_lengths(L)
        return SimState(time=self._time, step=self._step, x=self._x.copy(), module_positions=s,
                        motor_positions=self._q.copy(), motor_velocities=self._v.copy(),
                        motor_commands=self._u.copy(), edge_lengths=L, tube_lengths=tubes,
                        support=self._support, contact=self._contact(self._x, self._support),
                        center_of_mass=center_of_mass(self._x, self.robot.mass),
                        tip_count=self._tip_count)

    def encoder_positions(self) -> np.ndarray:
        """Noise-free encoder readings (quantised motor positions ``q``), shape (k,)."""
        return quantise(self._q, self._motor.encoder_resolution)

    def measurements(self) -> list[ModuleMeasurement] | list[VertexMeasurement]:
        """Sample every sensor once (:mod:`truss_sim.sensors`), consuming the noise generator.

        Returns
        -------
        list of ModuleMeasurement (isoperimetric, module id order) or of VertexMeasurement (LAR,
        vertex order)
        """
        contact = self._contact(self._x, self._support)
        return self.layout.measure(self._x, self._q, contact, self._motor.encoder_resolution,
                                   self._noise, self._rng, self._time)

    def com_inside_support(self) -> bool:
        """3D: the centre of mass projects inside the support triangle (2D: always True)."""
        if self.dim != 3:
            return True
        return com_inside(self._x, self._support, self.robot.mass, self.config.com_tolerance)

    def support_margins(self) -> np.ndarray:
        """3D: signed distances of the centre of mass to the support edges
        (positive outside), (3,)."""
        com = center_of_mass(self._x, self.robot.mass)
        return support_margins(self._x, self._support, com)[0]

    def reset(self, keep_time: bool = True) -> None:
        """Return to the initial state: shape, support, motors at rest, tip count 0,
        noise re-seeded.

        Parameters
        ----------
        keep_time : bool
            True (default): the clock and step counter keep running (sim time never jumps back).
        """
        self._x = self._x0.copy()
        self._q = self._q0.copy()
        self._v = np.zeros(len(self.motor_ids))
        self._u = np.zeros(len(self.motor_ids))
        self._support = self._support0
        self._dx_last = None
        self._tip_count = 0
        self._rng = np.random.default_rng(self.seed)
        if not keep_time:
            self._time = 0.0
            self._step = 0
