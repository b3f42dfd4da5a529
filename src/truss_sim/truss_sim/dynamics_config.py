"""Parameters of the dynamic backend (:mod:`truss_sim.dynamics`), importable without MuJoCo (the
node declares its parameters from them whichever backend it runs).

Backends (node parameter ``physics``): ``'quasistatic'`` (:mod:`truss_sim.core`, the default)
and ``'mujoco'`` (:mod:`truss_sim.dynamics`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

__all__ = ['DynamicsConfig', 'PHYSICS_BACKENDS']

PHYSICS_BACKENDS = ('quasistatic', 'mujoco')
# kd h / J above ~10 makes a drive joint (inertia J) oscillate against the soft edge equalities
# (measured on k5 and the octahedron: stable at 5, unstable from ~10 at small J)
_MAX_DAMPING_STEP = 5.0


@dataclass(frozen=True)
class DynamicsConfig:
    """Parameters of the dynamic backend (the node declares one ROS parameter per field).

    Attributes
    ----------
    physics_timestep : float
        MuJoCo time step ``h`` [s].
    total_mass : float
        Total mass of the robot [kg], distributed over the vertices like the robot file's masses;
        0: the file's masses as they are [kg].
    vertex_radius : float
        Radius of the vertex spheres touching the ground [m].
    friction : float
        Coulomb friction coefficient between vertices and ground.
    pid_kp, pid_ki, pid_kd : float
        Drive PID gains (eq. 2.41) [N/m], [N/(m s)], [N s/m].
    max_force : float
        Drive force limit [N].
    max_following_error : float
        A drive's reference stays within this distance of its true position [m].
    drive_inertia : float
        Inertia of each drive reflected to its motor coordinate [kg].
    edge_timeconst : float
        Time constant of the soft edge-length constraints [s].
    drive_rate : float
        Rate of the drives' reference and integral updates [Hz] (the proportional and damping
        terms act at every physics step); at most ``1 / physics_timestep``.
    contact_distance : float
        A vertex whose centre is this close to its resting height is in contact [m].
    settle_time : float
        The initial shape settles under gravity for this long before time 0 [s].
    """

    physics_timestep: float = 0.001
    total_mass: float = 29.0
    vertex_radius: float = 0.05
    friction: float = 0.8
    pid_kp: float = 50000.0
    pid_ki: float = 250000.0
    pid_kd: float = 5000.0
    max_force: float = 1000.0
    max_following_error: float = 0.05
    drive_inertia: float = 1.0
    edge_timeconst: float = 0.002
    drive_rate: float = 500.0
    contact_distance: float = 0.003
    settle_time: float = 1.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f'DynamicsConfig.{f.name}: expected a finite number, got {v!r}')
            zero_ok = f.name in ('total_mass', 'pid_ki', 'pid_kd', 'settle_time')
            if v < 0.0 or (v == 0.0 and not zero_ok):
                raise ValueError(f'DynamicsConfig.{f.name}: must be '
                                 f'{"non-negative" if zero_ok else "positive"}, got {v!r}')
        if self.pid_kd * self.physics_timestep > _MAX_DAMPING_STEP * self.drive_inertia:
            raise ValueError(f'DynamicsConfig.pid_kd: pid_kd * physics_timestep / drive_inertia '
                             f'must be at most {_MAX_DAMPING_STEP:g} (the drives go unstable '
                             f'against the soft edge constraints), got '
                             f'{self.pid_kd * self.physics_timestep / self.drive_inertia:.3g}: '
                             'lower pid_kd or physics_timestep, or raise drive_inertia')
        if self.drive_rate * self.physics_timestep > 1.0 + 1e-9:
            raise ValueError(f'DynamicsConfig.drive_rate: at most 1 / physics_timestep '
                             f'({1.0 / self.physics_timestep:g} Hz), got {self.drive_rate!r}')
        if self.edge_timeconst < 2.0 * self.physics_timestep:
            raise ValueError(f'DynamicsConfig.edge_timeconst: must be at least twice '
                             f'physics_timestep ({2.0 * self.physics_timestep:g} s), got '
                             f'{self.edge_timeconst!r}')

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """Names of all fields (the node's parameter names)."""
        return tuple(f.name for f in fields(cls))
