"""Dynamic simulator on MuJoCo (sec. 2.9): the same interface as the quasistatic core (no rclpy).

Public API (the ``truss_sim`` node uses either backend through it; ``physics:=mujoco``)::

    from truss_sim.dynamics import DynamicsConfig, DynamicSimulator
    sim = DynamicSimulator(load_robot('octahedron'), SimConfig(), DynamicsConfig(), seed=0)
    result = sim.step({3: 0.05}, dt=0.02)   # motor id -> velocity command [m/s], as the core
    sim.state, sim.measurements(), sim.reset(), sim.motor_ids, sim.motor_kind, ...
    sim.step_reference(q_target, dt)        # position references instead (the sec. 2.9 study)

The model is :mod:`truss_sim.mujoco_model` (point-mass vertices, edge tendons, rollers on
constant-length tubes or linear actuators, ground contact with friction, gravity). What one
:meth:`DynamicSimulator.step` of length ``dt`` does, in ``ceil(dt / physics_timestep)`` physics
steps of length ``h``:

1. Commands are validated and saturated at ``max_speed`` exactly as in the core.
2. Each motor is a velocity-controlled drive: the saturated command, through the first-order lag
   of :mod:`truss_sim.motors` (``motor_time_constant``), is integrated into the drive's position
   reference ``q_ref`` (``v_ref`` its rate), kept within ``max_following_error`` of the true
   ``q`` (a drive stalled by the structure does not wind up).
3. The drive's own PID (eq. 2.41) turns the reference into a force on its motor coordinate
   (roller position ``s`` along the tube, or actuator length ``L``)::

       e   = q_ref - q
       I  += e h_d                                (|ki I| <= max_force: anti-windup)
       tau = clip(kp e + kd (v_ref - q_dot) + ki I, -max_force, max_force)

   The proportional and damping terms act inside MuJoCo at every physics step (the damping
   implicitly, :mod:`truss_sim.mujoco_model`); the reference and the integral are updated at
   ``drive_rate`` (every ``h_d = 1 / drive_rate`` s, a digital servo loop), the reference
   evaluated at the end of each update period.
4. MuJoCo advances the vertices under the motor forces, the tube constraints, gravity and the
   ground contacts (eq. 2.42 for a LAR). Nothing is imposed on the shape: tips happen by
   themselves when the centre of mass leaves the support.
5. Contacts and support: a vertex is in contact when its centre is within ``contact_distance``
   of its resting height. The support is the last three vertices in contact together; when a
   different triple is in contact the robot has tipped and a :class:`TipEvent` is reported
   (pivot: the vertices the two supports share, angle: the tilt of the old support triangle).
6. A step whose physics diverges (non-finite state) is **refused**: the state before it is
   restored and the drives stall, as in the core.

Sensors and noise are exactly the core's (:mod:`truss_sim.sensors` through
:class:`~truss_sim.layout.MotorLayout`): encoders read the true ``q`` (quantised, noisy),
relative positions the true vertex positions, contact flags the contacts above. Of
:class:`~truss_sim.core.SimConfig` the dynamic backend uses the motor and noise fields; the
position-solve and tipping fields (``support_mode``, ``tipping``, ``length_tolerance``, ...)
belong to the quasistatic model and are ignored. Only 3D robots.

The initial state is the robot file's shape left to settle under gravity for ``settle_time`` s
with the drives holding their positions; :meth:`DynamicSimulator.reset` returns to it.

Notation
--------
q, q_dot     motor coordinates (``s`` of the active modules or the actuator lengths ``L``) and
             rates, shape (k,)
q_ref, v_ref drive position reference and its rate, shape (k,)
e, I         tracking error ``q_ref - q`` and its integral, shape (k,)
kp, ki, kd   PID gains of eq. 2.41 [N/m, N/(m s), N s/m]
h            physics time step [s]
h_d          drive update period ``1 / drive_rate`` [s]
"""
from __future__ import annotations

import itertools
import math
from collections.abc import Mapping

import mujoco
import numpy as np
from truss_kinematics.isoperimetric import module_positions
from truss_kinematics.mass import center_of_mass
from truss_kinematics.model import Robot
from truss_kinematics.rigidity import edge_lengths

from truss_sim.core import SimConfig, SimState, StepResult, standing_shape
from truss_sim.dynamics_config import PHYSICS_BACKENDS, DynamicsConfig
from truss_sim.layout import MOTOR_LINEAR_ACTUATOR, MOTOR_ROLLER, MotorLayout
from truss_sim.motors import quantise, saturate
from truss_sim.mujoco_model import GRAVITY, ModelParams, build_model
from truss_sim.sensors import ModuleMeasurement, VertexMeasurement
from truss_kinematics.tipping import TipEvent, com_inside, support_margins

__all__ = ['DynamicsConfig', 'DynamicSimulator', 'PHYSICS_BACKENDS', 'model_params', 'MOTOR_ROLLER',
           'MOTOR_LINEAR_ACTUATOR', 'GRAVITY']

_DIVERGED_SPEED = 1e3            # m/s: a vertex faster than this means the integration blew up


def model_params(cfg: DynamicsConfig) -> ModelParams:
    """The model part of a :class:`DynamicsConfig` (:class:`truss_sim.mujoco_model.ModelParams`)."""
    return ModelParams(timestep=cfg.physics_timestep, vertex_radius=cfg.vertex_radius,
                       friction=cfg.friction, kp=cfg.pid_kp, kd=max(cfg.pid_kd, 1e-12),
                       max_force=cfg.max_force, drive_inertia=cfg.drive_inertia,
                       edge_timeconst=cfg.edge_timeconst)


def _triangle_area(x: np.ndarray, tri: tuple[int, ...]) -> float:
    a, b, c = x[list(tri), :2]
    return 0.5 * abs((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))


class DynamicSimulator:
    """MuJoCo simulator of one 3D robot with the interface of :class:`truss_sim.core.Simulator`.

    Parameters
    ----------
    robot : truss_kinematics.model.Robot
        A 3D robot.
    config : SimConfig, optional
        Motor and noise parameters (module docstring).
    dynamics : DynamicsConfig, optional
    seed : int
        Seed of the sensor-noise generator.
    masses : ndarray, shape (n,), optional
        Vertex masses [kg]; overrides ``dynamics.total_mass`` and the file's masses.

    Raises
    ------
    ValueError
        A 2D robot, a support that is not level, a vertex below the ground, or bad masses.
    """

    def __init__(self, robot: Robot, config: SimConfig | None = None,
                 dynamics: DynamicsConfig | None = None, seed: int = 0,
                 masses: np.ndarray | None = None) -> None:
        if robot.dim != 3:
            raise ValueError(f"{robot.source}: dim: physics 'mujoco' simulates 3D robots, "
                             f'{robot.name!r} is {robot.dim}D')
        self.robot = robot
        self.config = SimConfig() if config is None else config
        self.dynamics = DynamicsConfig() if dynamics is None else dynamics
        self.seed = int(seed)
        self.dim = 3
        self._motor = self.config.motor_params()
        self._noise = self.config.noise_params()
        self.layout = MotorLayout(robot)
        self.motor_kind = self.layout.motor_kind
        self.motor_ids: tuple[int, ...] = self.layout.motor_ids
        self._edges = self.layout.edges
        x, self.ground = standing_shape(robot)
        if masses is None:
            w = np.asarray(robot.mass, dtype=float)
            total = self.dynamics.total_mass
            masses = w if total == 0.0 else w * (total / w.sum())
        masses = np.asarray(masses, dtype=float)
        if masses.shape != (robot.n,) or not np.all(np.isfinite(masses)) or np.any(masses < 0):
            raise ValueError(f'masses: expected {robot.n} finite non-negative vertex masses')
        self.model_info = build_model(robot, x, masses, model_params(self.dynamics),
                                      self.ground)
        self.model = self.model_info.model
        self.data = mujoco.MjData(self.model)
        self.masses = self.model_info.masses
        self._h = float(self.model.opt.timestep)
        self._chunk = max(1, int(round(1.0 / (self.dynamics.drive_rate * self._h))))
        self._qv = self.data.actuator_length          # views into MjData (its buffers stay put)
        self._ctrl = self.data.ctrl
        self._vq = self.model_info.vertex_qpos
        self._vd = self.model_info.vertex_dof
        d = self.dynamics
        self._kp, self._ki, self._kd = d.pid_kp, d.pid_ki, d.pid_kd
        self._imax = d.max_force / d.pid_ki if d.pid_ki > 0.0 else 0.0
        self._support = tuple(int(v) for v in robot.support)
        self.initial_tips: tuple[TipEvent, ...] = ()
        mujoco.mj_forward(self.model, self.data)
        self._q_ref = self._q().copy()
        self._v_ref = np.zeros(len(self.motor_ids))
        self._integ = np.zeros(len(self.motor_ids))
        self._u = np.zeros(len(self.motor_ids))
        self._time = 0.0
        self._step = 0
        self._tip_count = 0
        n_settle = int(round(d.settle_time / self._h))
        if n_settle:
            self._advance(n_settle * self._h, self._q_ref.copy(), self._u)
        self.data.time = 0.0
        self._initial = self._snapshot()
        self.reset(keep_time=False)

    # ------------------------------------------------------------------------------------------
    # internals

    def _q(self) -> np.ndarray:
        return self._qv

    def _x(self) -> np.ndarray:
        return self.data.qpos[self._vq]

    def _snapshot(self) -> tuple:
        dd = self.data
        return (dd.qpos.copy(), dd.qvel.copy(), dd.act.copy(), dd.qacc_warmstart.copy(),
                self._q_ref.copy(), self._v_ref.copy(), self._integ.copy(), self._support)

    def _restore(self, snap: tuple) -> None:
        dd = self.data
        qpos, qvel, act, warm, q_ref, v_ref, integ, support = snap
        dd.qpos[:] = qpos
        dd.qvel[:] = qvel
        dd.act[:] = act
        dd.qacc_warmstart[:] = warm
        self._q_ref, self._v_ref, self._integ = q_ref.copy(), v_ref.copy(), integ.copy()
        self._support = support
        mujoco.mj_forward(self.model, self.data)

    def _clamp(self) -> None:
        """Reference within ``max_following_error`` of ``q``, ``|ki I| <= max_force``."""
        q = self._qv
        emax = self.dynamics.max_following_error
        np.minimum(np.maximum(self._q_ref, q - emax), q + emax, out=self._q_ref)
        np.minimum(np.maximum(self._integ, -self._imax), self._imax, out=self._integ)

    def _substeps(self, dt: float) -> tuple[int, float]:
        n = max(1, int(math.ceil(dt / self._h - 1e-9)))
        return n, dt / n

    def _contact(self, x: np.ndarray) -> np.ndarray:
        return x[:, 2] - self.ground <= self.dynamics.contact_distance

    def _update_support(self, x: np.ndarray) -> list[TipEvent]:
        """New support when a different triple of vertices is in contact (module docstring)."""
        contact = set(np.flatnonzero(self._contact(x)).tolist())
        old = self._support
        if set(old) <= contact or len(contact) < 3:
            return []
        com = center_of_mass(x, self.masses)
        best, best_key = None, None
        for tri in itertools.combinations(sorted(contact), 3):
            if _triangle_area(x, tri) < 1e-4:
                continue
            margin = float(-support_margins(x, tri, com)[0].max())
            key = (len(set(tri) & set(old)), margin)
            if best_key is None or key > best_key:
                best, best_key = tri, key
        if best is None:
            return []
        pivot = tuple(v for v in old if v in best)
        if len(pivot) != 2:
            pivot = tuple(best[:2])
        a, b, c = x[list(old)]
        n = np.cross(b - a, c - a)
        angle = float(math.acos(min(1.0, abs(n[2]) / max(np.linalg.norm(n), 1e-300))))
        self._support = tuple(int(v) for v in best)
        return [TipEvent(time=self._time, old_support=tuple(old), new_support=self._support,
                         pivot=(int(pivot[0]), int(pivot[1])), angle=angle,
                         center_of_mass=com.copy())]

    def _advance(self, dt: float, q_target: np.ndarray | None, u_sat: np.ndarray) -> StepResult:
        """Run the physics for ``dt``: velocity drives (``q_target`` None) or position ramps."""
        snap = self._snapshot()
        n, h = self._substeps(dt)
        self.model.opt.timestep = h
        # drive updates at the end of every chunk of `c` physics steps (the last may be shorter)
        c = min(self._chunk, n)
        counts = np.full(n // c, c)
        if n % c:
            counts = np.append(counts, n % c)
        tau_k = np.cumsum(counts) * h                       # (nd,) time into the step [s]
        q0, v0 = self._q_ref, self._v_ref
        if q_target is None:                                # motors.lag_step, closed form
            tau = self._motor.time_constant
            if tau > 0.0:
                decay = np.exp(-tau_k / tau)[:, None]
                V = u_sat + (v0 - u_sat) * decay
                Q = q0 + u_sat * tau_k[:, None] + (v0 - u_sat) * (tau * (1.0 - decay))
            else:
                V = np.broadcast_to(u_sat, (len(counts), len(u_sat)))
                Q = q0 + u_sat * tau_k[:, None]
        else:                                               # a linear ramp to q_target
            slope = (q_target - q0) / dt
            V = np.broadcast_to(slope, (len(counts), len(slope)))
            Q = q0 + slope * tau_k[:, None]
        kd_kp, ki_kp = self._kd / self._kp, self._ki / self._kp
        C = Q + kd_kp * V                                   # (nd, k)
        hc = counts * h
        q, ctrl, integ = self._qv, self._ctrl, self._integ
        model, data, step = self.model, self.data, mujoco.mj_step
        # eq. 2.41: u = q_ref + (kd v_ref + ki I) / kp; MuJoCo adds -q - kd/kp q_dot (times kp)
        for i, cnt in enumerate(counts.tolist()):
            if ki_kp:
                integ += (Q[i] - q) * hc[i]
                ctrl[:] = C[i] + ki_kp * integ
            else:
                ctrl[:] = C[i]
            step(model, data, cnt)
        self._q_ref, self._v_ref = Q[-1].copy(), V[-1].copy()
        self._clamp()
        self.model.opt.timestep = self._h
        self._time += float(dt)
        self._step += 1
        self._u = u_sat
        dd = self.data
        finite = bool(np.all(np.isfinite(dd.qpos)) and np.all(np.isfinite(dd.qvel)))
        if not finite or float(np.abs(dd.qvel[self._vd]).max()) > _DIVERGED_SPEED:
            self._restore(snap)
            dd.qvel[:] = 0.0
            self._v_ref[:] = 0.0
            self._q_ref = self._q().copy()
            return StepResult(False, 'physics diverged (non-finite or runaway state): step '
                              'undone, drives stalled', self._time, self._step)
        self.data.time = self._time
        tips = self._update_support(self._x())
        self._tip_count += len(tips)
        return StepResult(True, '', self._time, self._step, tuple(tips), n,
                          self.constraint_error())

    # ------------------------------------------------------------------------------------------
    # public API (as truss_sim.core.Simulator)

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
        """Current support: the last three vertices in contact together."""
        return self._support

    @property
    def x(self) -> np.ndarray:
        """True vertex positions, shape (n, 3) (a copy)."""
        return self._x().copy()

    @property
    def vertex_velocities(self) -> np.ndarray:
        """True vertex velocities [m/s], shape (n, 3)."""
        return self.data.qvel[self._vd].copy()

    @property
    def motor_positions(self) -> np.ndarray:
        """True motor positions ``q``, shape (k,), in ``motor_ids`` order (a copy)."""
        return self._q().copy()

    @property
    def motor_forces(self) -> np.ndarray:
        """Drive forces ``tau`` [N], shape (k,)."""
        return self.data.actuator_force.copy()

    @property
    def motor_references(self) -> np.ndarray:
        """Drive position references ``q_ref``, shape (k,)."""
        return self._q_ref.copy()

    def validate_command(self, motor_id: int, velocity: float) -> str | None:
        """Why a command would be rejected, or None (as the core)."""
        return self.layout.validate_command(motor_id, velocity)

    def step(self, commands: Mapping[int, float] | None, dt: float) -> StepResult:
        """Advance by ``dt`` with velocity commands (module docstring; as the core's ``step``).

        Parameters
        ----------
        commands : mapping int -> float, optional
            Velocity command per motor id [m/s]; motors not listed are commanded 0.
        dt : float
            Step length [s], positive and finite.

        Returns
        -------
        StepResult
            ``newton_iterations`` holds the number of physics steps, ``max_length_error`` the
            relative yield of the members (:meth:`constraint_error`).

        Raises
        ------
        CommandError
            As the core.
        ValueError
            ``dt`` is not a positive finite number.
        """
        _check_dt(dt)
        u = self.layout.command_vector(commands)
        u_sat = saturate(u, self._motor.max_speed)
        saturated = tuple(self.motor_ids[k]
                          for k in np.flatnonzero(np.abs(u) > self._motor.max_speed))
        res = self._advance(float(dt), None, u_sat)
        if saturated:
            res = StepResult(res.accepted, res.reason, res.time, res.step, res.tips,
                             res.newton_iterations, res.max_length_error, saturated)
        return res

    def step_reference(self, q_target: np.ndarray, dt: float) -> StepResult:
        """Advance by ``dt`` with the drive references ramping linearly to ``q_target``.

        The velocity command path (saturation, lag) is bypassed: the drives track the given
        position references with their PID (eq. 2.41), ``v_ref`` the ramp's slope. Used to run a
        planned length trajectory ``L_d(t)`` as in sec. 2.9.

        Parameters
        ----------
        q_target : ndarray, shape (k,)
            References at the end of the step (module positions ``s`` or actuator lengths) [m].
        dt : float
        """
        _check_dt(dt)
        q_target = np.asarray(q_target, dtype=float)
        if q_target.shape != (len(self.motor_ids),) or not np.all(np.isfinite(q_target)):
            raise ValueError(f'q_target: expected {len(self.motor_ids)} finite motor positions, '
                             f'got shape {q_target.shape}')
        return self._advance(float(dt), q_target, np.zeros(len(self.motor_ids)))

    def set_vertex_state(self, x: np.ndarray, v: np.ndarray | None = None) -> None:
        """Place the vertices at ``x`` with velocities ``v`` (tests, experiments).

        The drives' references are set to the resulting motor positions and their integrals
        cleared, so the drives hold the new shape; the support is not changed.

        Parameters
        ----------
        x : ndarray, shape (n, 3)
        v : ndarray, shape (n, 3), optional (default 0)
        """
        x = np.asarray(x, dtype=float)
        if x.shape != (self.robot.n, 3) or not np.all(np.isfinite(x)):
            raise ValueError(f'x: expected finite positions of shape ({self.robot.n}, 3)')
        v = np.zeros_like(x) if v is None else np.asarray(v, dtype=float)
        if v.shape != x.shape or not np.all(np.isfinite(v)):
            raise ValueError(f'v: expected finite velocities of shape ({self.robot.n}, 3)')
        dd = self.data
        dd.qpos[self._vq] = x
        dd.qvel[:] = 0.0
        dd.qvel[self._vd] = v
        if self.motor_kind == MOTOR_ROLLER:
            dd.qpos[self.model_info.motor_qpos] = module_positions(self.robot, x)[
                self.layout.active]
        else:
            dd.qpos[self.model_info.motor_qpos] = edge_lengths(x, self._edges)
        mujoco.mj_forward(self.model, dd)
        self._q_ref = self._q().copy()
        self._v_ref = np.zeros(len(self.motor_ids))
        self._integ = np.zeros(len(self.motor_ids))

    def constraint_error(self) -> float:
        """Relative yield of the members: ``max_k |L_k(x) - L_k(q)| / L_k`` with ``L(q) = B^T s
        + c`` (rollers) or ``q`` (linear actuators)."""
        L = edge_lengths(self._x(), self._edges)
        return float(np.max(np.abs(L - self.layout.lengths_from_q(self._q())) / L))

    @property
    def state(self) -> SimState:
        """Snapshot of the current state (:class:`truss_sim.core.SimState`)."""
        x = self._x().copy()
        q = self._q().copy()
        L = edge_lengths(x, self._edges)
        s = self.layout.s_full(q) if self.motor_kind == MOTOR_ROLLER else np.zeros(0)
        return SimState(time=self._time, step=self._step, x=x, module_positions=s,
                        motor_positions=q, motor_velocities=self.data.actuator_velocity.copy(),
                        motor_commands=self._u.copy(), edge_lengths=L,
                        tube_lengths=self.layout.tube_lengths(L), support=self._support,
                        contact=self._contact(x), center_of_mass=center_of_mass(x, self.masses),
                        tip_count=self._tip_count)

    def encoder_positions(self) -> np.ndarray:
        """Noise-free encoder readings (quantised true motor positions), shape (k,)."""
        return quantise(self._q(), self._motor.encoder_resolution)

    def measurements(self) -> list[ModuleMeasurement] | list[VertexMeasurement]:
        """Sample every sensor once, consuming the noise generator (as the core)."""
        x = self._x()
        return self.layout.measure(x, self._q(), self._contact(x),
                                   self._motor.encoder_resolution, self._noise, self._rng,
                                   self._time)

    def com_inside_support(self) -> bool:
        """The centre of mass projects inside the support triangle."""
        return com_inside(self._x(), self._support, self.masses, 0.0)

    def support_margins(self) -> np.ndarray:
        """Signed distances of the centre of mass to the support edges (positive outside), (3,)."""
        x = self._x()
        return support_margins(x, self._support, center_of_mass(x, self.masses))[0]

    def energy(self) -> tuple[float, float]:
        """(kinetic, gravitational potential) energy of the vertices and drives [J].

        Potential energy is ``sum_i m_i g (z_i - ground)``.
        """
        v = self.data.qvel[self._vd]
        kin = 0.5 * float(self.masses @ (v * v).sum(axis=1))
        dofs = self.model_info.motor_dof
        kin += 0.5 * float(self.model.dof_armature[dofs] @ self.data.qvel[dofs] ** 2)
        pot = GRAVITY * float(self.masses @ (self._x()[:, 2] - self.ground))
        return kin, pot

    def reset(self, keep_time: bool = True) -> None:
        """Back to the settled initial state; noise re-seeded, tip count 0.

        Parameters
        ----------
        keep_time : bool
            True (default): the clock and step counter keep running.
        """
        self._restore(self._initial)
        self._u = np.zeros(len(self.motor_ids))
        self._tip_count = 0
        self._rng = np.random.default_rng(self.seed)
        if not keep_time:
            self._time = 0.0
            self._step = 0
        self.data.time = self._time


def _check_dt(dt: float) -> None:
    if (isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt)
            or dt <= 0.0):
        raise ValueError(f'dt: must be a positive finite number of seconds, got {dt!r}')
