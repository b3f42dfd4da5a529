"""Motor model of the simulator: saturation, first-order lag, encoder quantisation (pure, no rclpy).

Every motor of the simulated robot (the active roller modules of an isoperimetric robot, or the
linear actuators of a LAR) is a velocity-controlled drive:

1. the velocity command ``u`` is saturated at the maximum speed: ``u_sat = clip(u, -v_max, v_max)``;
2. the motor velocity ``v`` follows ``u_sat`` with a first-order lag of time constant ``tau``:
   ``tau v_dot = u_sat - v``;
3. the motor position ``q`` (module position along its tube ``s``, or actuator length ``L``)
   integrates ``v``; the encoder reports ``q`` quantised to the resolution ``delta``.

Over one step of length ``dt`` with ``u_sat`` held constant the lag is integrated exactly::

    a       = exp(-dt / tau)                                  (a = 0 when tau = 0)
    v_next  = u_sat + (v - u_sat) a
    dq      = u_sat dt + (v - u_sat) tau (1 - a)

so the result does not depend on how a time span is cut into steps (for a constant command).

Notation
--------
u       commanded velocity [m/s], shape (k,)
v_max   maximum motor speed [m/s]
tau     motor time constant [s] (0: no lag)
v       motor velocity [m/s], shape (k,)
q       motor position [m] (``s`` for rollers, ``L`` for linear actuators), shape (k,)
delta   encoder resolution [m] (0: no quantisation)
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ['MotorParams', 'saturate', 'lag_step', 'quantise']


@dataclass(frozen=True)
class MotorParams:
    """Parameters shared by all motors of a simulated robot.

    Attributes
    ----------
    max_speed : float
        Saturation speed ``v_max`` [m/s], > 0.
    time_constant : float
        First-order lag ``tau`` [s], >= 0 (0: the motor follows the command instantly).
    encoder_resolution : float
        Encoder quantum ``delta`` [m], >= 0 (0: no quantisation).
    """

    max_speed: float = 0.2
    time_constant: float = 0.05
    encoder_resolution: float = 1e-4

    def __post_init__(self) -> None:
        for name in ('max_speed', 'time_constant', 'encoder_resolution'):
            value = getattr(self, name)
            if (not isinstance(value, (int, float)) or isinstance(value, bool)
                or not math.isfinite(value)):
                raise ValueError(f'MotorParams.{name}: expected a finite number, got {value!r}')
        if self.max_speed <= 0.0:
            raise ValueError(f'MotorParams.max_speed: must be positive, got {self.max_speed}')
        if self.time_constant < 0.0:
            raise ValueError('MotorParams.time_constant: must not be negative, got '
                             f'{self.time_constant}')
        if self.encoder_resolution < 0.0:
            raise ValueError(
                'MotorParams.encoder_resolution: must not be negative, got '
                f'{self.encoder_resolution}')


def saturate(u: np.ndarray, max_speed: float) -> np.ndarray:
    """Saturate velocity commands at ``+-max_speed``.

    Parameters
    ----------
    u : ndarray, shape (k,)
        Commanded velocities [m/s]; must be finite.
    max_speed : float

    Returns
    -------
    ndarray, shape (k,)
    """
    return np.clip(np.asarray(u, dtype=float), -max_speed, max_speed)


def lag_step(v: np.ndarray, u_sat: np.ndarray, dt: float,
             tau: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact step of the first-order lag ``tau v_dot = u_sat - v`` over ``dt`` (module docstring).

    Parameters
    ----------
    v : ndarray, shape (k,)
        Motor velocities at the start of the step [m/s].
    u_sat : ndarray, shape (k,)
        Saturated commands, held constant over the step [m/s].
    dt : float
        Step length [s], > 0.
    tau : float
        Time constant [s], >= 0.

    Returns
    -------
    v_next : ndarray, shape (k,)
        Velocities at the end of the step.
    dq : ndarray, shape (k,)
        Position change over the step (integral of the velocity) [m].
    """
    v = np.asarray(v, dtype=float)
    u_sat = np.asarray(u_sat, dtype=float)
    if tau <= 0.0:
        return u_sat.copy(), u_sat * dt
    a = math.exp(-dt / tau)
    v_next = u_sat + (v - u_sat) * a
    dq = u_sat * dt + (v - u_sat) * (tau * (1.0 - a))
    return v_next, dq


def quantise(q: np.ndarray, resolution: float) -> np.ndarray:
    """Encoder reading: ``q`` rounded to the nearest multiple of ``resolution`` (0: unchanged).

    Parameters
    ----------
    q : ndarray, shape (k,)
    resolution : float

    Returns
    -------
    ndarray, shape (k,)
    """
    q = np.asarray(q, dtype=float)
    if resolution <= 0.0:
        return q.copy()
    return np.round(q / resolution) * resolution
