"""Motor layout of a simulated robot: which motors exist, what they move, how commands are checked
and what the sensors see (pure, no rclpy). Shared by both physics backends, the quasistatic core
(:mod:`truss_sim.core`) and the MuJoCo backend (:mod:`truss_sim.dynamics`).

- Isoperimetric robots: the motors are the active roller modules (``motor_ids`` = module ids);
  the motor position ``q`` is the module position ``s`` along its tube, and the edge lengths are
  ``L = B^T s + c`` (eq. 3.14 integrated): ``c`` is the tube length on each tube's last edge
  (``s_N``) and the fixed length on edges outside every tube.
- Linear-actuator robots (LAR): the motors are the edges (``motor_ids`` = edge ids), ``q = L``.

Notation
--------
s        module positions along their tubes, shape (n_modules,); passive modules: 0
q        motor positions: ``s`` of the active modules, or the actuator lengths ``L``, shape (k,)
B        tube matrix (eq. 3.14), shape (n_modules, m)
c        constant part of ``L = B^T s + c``, shape (m,)
L        edge lengths, shape (m,)
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from truss_kinematics.isoperimetric import B_matrix
from truss_kinematics.model import Robot
from truss_kinematics.rigidity import edge_lengths

from truss_sim.sensors import (ModuleMeasurement, NoiseParams, VertexMeasurement, measure_modules,
                               measure_vertices)

__all__ = ['MotorLayout', 'CommandError', 'MOTOR_ROLLER', 'MOTOR_LINEAR_ACTUATOR']

MOTOR_ROLLER = 'roller'
MOTOR_LINEAR_ACTUATOR = 'linear_actuator'


class CommandError(ValueError):
    """A motor command is invalid (unknown motor, passive module, NaN or infinite velocity)."""


class MotorLayout:
    """The motors of ``robot`` and the maps between motor positions, edge lengths and sensors.

    Parameters
    ----------
    robot : truss_kinematics.model.Robot

    Attributes
    ----------
    motor_kind : {'roller', 'linear_actuator'}
    motor_ids : tuple of int
        Active module ids (isoperimetric) or edge ids (LAR), in motor order.
    B : ndarray, shape (n_modules, m)
        Tube matrix (isoperimetric; empty for a LAR).
    c : ndarray, shape (m,)
        Constant part of ``L = B^T s + c`` (isoperimetric).
    tube_edges : list of ndarray of int
        Edge ids of each tube.
    """

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.edges = np.asarray(robot.edges, dtype=int)
        if robot.is_isoperimetric:
            self.motor_kind = MOTOR_ROLLER
            self.motor_ids: tuple[int, ...] = tuple(robot.active_modules)
            self.B = B_matrix(robot)
            self.c = edge_lengths(robot.x0, self.edges).copy()     # fixed edges keep L0
            for tube in robot.tubes:
                self.c[list(tube.edge_ids)] = 0.0
                self.c[tube.edge_ids[-1]] = tube.length            # s_N = tube length
            self.active = np.array(self.motor_ids, dtype=int)
            self.passive = np.array([mod.passive for mod in robot.modules], dtype=bool)
            self.module_vertex = np.array([mod.vertex for mod in robot.modules], dtype=int)
            nb = []
            for mod in robot.modules:
                stops = robot.tubes[mod.tube].stops
                N = len(stops)
                nb.append((stops[(mod.stop - 1) % N], stops[(mod.stop + 1) % N]))
            self.module_neighbours = np.array(nb, dtype=int).reshape(-1, 2)
            self.tube_edges = [np.array(t.edge_ids, dtype=int) for t in robot.tubes]
        else:
            self.motor_kind = MOTOR_LINEAR_ACTUATOR
            self.motor_ids = tuple(range(robot.m))
            self.B = np.zeros((0, robot.m))
            self.c = np.zeros(robot.m)
            self.active = np.zeros(0, dtype=int)
            self.tube_edges = []
        self.index = {mid: k for k, mid in enumerate(self.motor_ids)}
        self.incident = tuple(tuple(robot.incident_edges(i)) for i in range(robot.n))

    def validate_command(self, motor_id: int, velocity: float) -> str | None:
        """Why a command would be rejected, or None when it is valid.

        Parameters
        ----------
        motor_id : int
            Module id (isoperimetric) or edge id (LAR).
        velocity : float
            Commanded velocity [m/s].
        """
        robot = self.robot
        if isinstance(motor_id, bool) or not isinstance(motor_id, (int, np.integer)):
            return f'motor id {motor_id!r} is not an integer'
        mid = int(motor_id)
        if mid not in self.index:
            if self.motor_kind == MOTOR_ROLLER:
                if 0 <= mid < robot.n_modules:
                    return f'module {mid} is passive (no motor)'
                return (f'unknown module {mid} (robot {robot.name!r} has modules '
                        f'0..{robot.n_modules - 1})')
            return f'unknown actuator {mid} (robot {robot.name!r} has edges 0..{robot.m - 1})'
        try:
            v = float(velocity)
        except (TypeError, ValueError):
            return f'velocity {velocity!r} of motor {mid} is not a number'
        if math.isnan(v):
            return f'velocity of motor {mid} is NaN'
        if math.isinf(v):
            return f'velocity of motor {mid} is infinite'
        return None

    def command_vector(self, commands: Mapping[int, float] | None) -> np.ndarray:
        """Velocity commands in motor order, missing motors 0, shape (k,).

        Raises
        ------
        CommandError
            A command names an unknown motor or a passive module, or is NaN / infinite.
        """
        u = np.zeros(len(self.motor_ids))
        for mid, vel in (commands or {}).items():
            reason = self.validate_command(mid, vel)
            if reason is not None:
                raise CommandError(reason)
            u[self.index[int(mid)]] = float(vel)
        return u

    def s_full(self, q: np.ndarray) -> np.ndarray:
        """Module positions of every module (passive: 0) from the motor positions, (n_modules,)."""
        s = np.zeros(self.robot.n_modules)
        s[self.active] = q
        return s

    def lengths_from_q(self, q: np.ndarray) -> np.ndarray:
        """Edge lengths implied by the motor positions (eq. 3.14 integrated, or the actuators)."""
        if self.motor_kind == MOTOR_ROLLER:
            return self.B.T @ self.s_full(q) + self.c
        return np.array(q, dtype=float)

    def tube_lengths(self, L: np.ndarray) -> np.ndarray:
        """Sum of the edge lengths ``L`` over each tube, shape (n_tubes,)."""
        return np.array([L[e].sum() for e in self.tube_edges])

    def measure(self, x: np.ndarray, q: np.ndarray, contact: np.ndarray, resolution: float,
                noise: NoiseParams, rng: np.random.Generator,
                time: float) -> list[ModuleMeasurement] | list[VertexMeasurement]:
        """Sample every sensor once (:mod:`truss_sim.sensors`), consuming ``rng``.

        Parameters
        ----------
        x : ndarray, shape (n, dim)
            True vertex positions.
        q : ndarray, shape (k,)
            True motor positions.
        contact : ndarray of bool, shape (n,)
            True contact flags.
        resolution : float
            Encoder resolution [m].
        noise : NoiseParams
        rng : numpy.random.Generator
        time : float

        Returns
        -------
        list of ModuleMeasurement (isoperimetric, module id order) or of VertexMeasurement (LAR,
        vertex order)
        """
        if self.motor_kind == MOTOR_ROLLER:
            return measure_modules(self.module_vertex, self.module_neighbours, self.passive, x,
                                   self.s_full(q), contact, resolution, noise, rng, time)
        return measure_vertices(self.incident, self.edges, x, q, contact, resolution, noise, rng,
                                time)
