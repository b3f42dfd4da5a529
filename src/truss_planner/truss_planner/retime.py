"""Time parameterisation of a gait schedule from the actuators' speed and acceleration limits.

A gait primitive is a sequence of knot configurations ``X_0 .. X_K`` (sec. 2.7); the modules track
the piecewise-linear interpolation between knots (``roller_node.safety.GaitData.reference``), so
on knot interval ``k`` of duration ``T_k`` every actuator moves at the constant rate
``q_dot_k = (q(X_{k+1}) - q(X_k)) / T_k``, where ``q`` are the actuator coordinates: the modules'
positions along their tubes ``s`` (isoperimetric robots, eq. 3.14) or the member lengths ``L``
(LAR trusses). Each interval gets the shortest duration that keeps

- every actuator rate within ``margin * v_max``  (speed),
- every vertex speed within ``margin * v_vertex`` (the modules' accepted reference speed), except
  on tip intervals (``tip_knots``: the body rolls about its support edge under gravity there,
  a rigid motion no actuator makes),
- every rate change at a knot, from rest at the start and to rest at the end, within
  ``a_max * (T_{k-1} + T_k) / 2`` (acceleration: the change is spread over the two half
  intervals around the knot),
- ``T_k >= t_min``;
- on the ``approach_knots`` intervals before a tip interval, ``approach_factor`` times the speed
  limits (a slow approach to the tipping shape).

The speed bound alone gives each interval its duration in closed form; the acceleration bound
couples neighbouring intervals and is met by lengthening both intervals around a violating knot
(by the square root of the violation ratio, which at least halves it) until none is left: every
lengthening lowers both rates, so the passes converge. The result is feasible, not time-optimal
(that would be a TOPP problem); the ``margin`` leaves the feedback (position gain, PID) room to
correct tracking errors without saturating the rollers.

Notation
--------
X        (K+1, n, dim) knot configurations [m]
q        actuator coordinates of a configuration: module positions s [m] or member lengths L [m]
T_k      duration of knot interval k [s]; times = cumsum([0, T_0, ..., T_{K-1}])
v_max    actuator speed limit [m/s]; v_vertex vertex speed limit [m/s]; a_max [m/s^2]
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from truss_kinematics.isoperimetric import module_positions
from truss_kinematics.model import Robot
from truss_kinematics.rigidity import edge_lengths

__all__ = ['SpeedLimits', 'actuator_coordinates', 'knot_durations', 'knot_times',
           'speed_bound_duration']


@dataclass(frozen=True)
class SpeedLimits:
    """Limits a schedule is timed for.

    Attributes
    ----------
    v_max : float
        Actuator speed limit [m/s] (roller speed along the tube, or member length rate).
    v_vertex : float
        Vertex speed limit [m/s] (inf: none).
    a_max : float
        Actuator acceleration limit [m/s^2] (inf: none).
    margin : float
        Fraction of the limits the schedule uses, in (0, 1].
    t_min : float
        Shortest knot interval [s].
    approach_knots : int
        The last ``approach_knots`` intervals before each tip interval ...
    approach_factor : float
        ... use only this fraction of the speed limits (in (0, 1]). The robot tips when its
        *true* centre of mass crosses the edge: the tracked shape must be at the tip knot then,
        and a slower approach leaves the tracking (and the estimate's lag) less error there.
        For a robot whose landing is close to ambiguous (K5: a fourth vertex a few cm above the
        ground after the roll) that error decides which vertex lands.
    """

    v_max: float = 0.1
    v_vertex: float = 0.3
    a_max: float = 0.1
    margin: float = 0.8
    t_min: float = 0.1
    approach_knots: int = 0
    approach_factor: float = 1.0

    def __post_init__(self) -> None:
        for name in ('v_max', 'v_vertex', 'a_max'):
            v = getattr(self, name)
            if not v > 0.0:
                raise ValueError(f'{name} must be positive, got {v}')
        if not 0.0 < self.margin <= 1.0:
            raise ValueError(f'margin must be in (0, 1], got {self.margin}')
        if not (np.isfinite(self.t_min) and self.t_min > 0.0):
            raise ValueError(f't_min must be positive, got {self.t_min}')
        if int(self.approach_knots) != self.approach_knots or self.approach_knots < 0:
            raise ValueError(f'approach_knots must be an integer >= 0, got {self.approach_knots}')
        if not 0.0 < self.approach_factor <= 1.0:
            raise ValueError(f'approach_factor must be in (0, 1], got {self.approach_factor}')


def actuator_coordinates(robot: Robot, X: np.ndarray) -> np.ndarray:
    """``q`` of every knot: module positions (isoperimetric) or member lengths (LAR).

    Parameters
    ----------
    robot : Robot
    X : ndarray, shape (K+1, n, dim)

    Returns
    -------
    ndarray, shape (K+1, n_actuators)
    """
    X = np.asarray(X, dtype=float)
    if robot.is_isoperimetric:
        return np.array([module_positions(robot, x) for x in X])
    return np.array([edge_lengths(x, robot.edges) for x in X])


def _deltas(robot: Robot, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    q = actuator_coordinates(robot, X)
    dq = np.abs(np.diff(q, axis=0))                                  # (K, n_act)
    dp = np.linalg.norm(np.diff(np.asarray(X, float), axis=0), axis=2)   # (K, n)
    return np.diff(q, axis=0), np.maximum(dq.max(axis=1, initial=0.0), 0.0), dp.max(axis=1)


def speed_bound_duration(robot: Robot, X: np.ndarray, v_max: float) -> float:
    """The schedule's duration with every interval at the actuator speed limit itself (no
    margin, no acceleration limit, no vertex limit): the bound no timing can beat [s]."""
    _, dq_max, _ = _deltas(robot, X)
    return float(np.sum(dq_max) / v_max)


def knot_durations(robot: Robot, X: np.ndarray, limits: SpeedLimits = SpeedLimits(),
                   tip_knots=(), max_passes: int = 200) -> np.ndarray:
    """Shortest interval durations within ``limits`` (module docstring); shape (K,).

    Parameters
    ----------
    robot : Robot
    X : ndarray, shape (K+1, n, dim)
        Knot configurations.
    limits : SpeedLimits
    tip_knots : sequence of int
        Intervals ``k -> k+1`` that contain a tip (exempt from the vertex speed limit).
    max_passes : int
        Passes of the acceleration repair (each at least halves every violation it touches).
    """
    X = np.asarray(X, dtype=float)
    if X.ndim != 3 or X.shape[0] < 1:
        raise ValueError(f'knot configurations must have shape (K+1, n, dim), got {X.shape}')
    if X.shape[0] == 1:
        return np.zeros(0)
    m = limits.margin
    Dq, dq_max, dp_max = _deltas(robot, X)
    tips = [int(k) for k in tip_knots if 0 <= int(k) < len(dp_max)]
    dp_max[tips] = 0.0
    slow = np.ones(len(dq_max))                        # speed fraction per interval
    for k in tips:
        slow[max(0, k - int(limits.approach_knots)):k] = limits.approach_factor
    T = np.maximum.reduce([dq_max / (m * slow * limits.v_max),
                           dp_max / (m * slow * limits.v_vertex),
                           np.full(len(dq_max), limits.t_min)])
    a = m * limits.a_max
    if not np.isfinite(a):
        return T
    for _ in range(max_passes):
        V = Dq / T[:, None]                                           # (K, n_act) rates
        Vp = np.vstack([np.zeros((1, V.shape[1])), V, np.zeros((1, V.shape[1]))])
        jump = np.abs(np.diff(Vp, axis=0)).max(axis=1)                 # (K+1,) per knot
        Tp = np.concatenate([[0.0], T, [0.0]])
        allowed = a * 0.5 * (Tp[:-1] + Tp[1:])                         # (K+1,)
        ratio = jump / np.maximum(allowed, 1e-300)
        bad = ratio > 1.0 + 1e-9
        if not np.any(bad):
            return T
        f = np.ones(len(T))
        for k in np.flatnonzero(bad):
            g = np.sqrt(ratio[k])
            if k - 1 >= 0:
                f[k - 1] = max(f[k - 1], g)
            if k < len(T):
                f[k] = max(f[k], g)
        T = T * f
    raise RuntimeError(f'knot_durations: acceleration repair did not converge in {max_passes} '
                       'passes')


def knot_times(robot: Robot, X: np.ndarray, limits: SpeedLimits = SpeedLimits(),
               tip_knots=()) -> np.ndarray:
    """Knot times ``[0, T_0, T_0 + T_1, ...]`` of :func:`knot_durations`; shape (K+1,)."""
    return np.concatenate([[0.0], np.cumsum(knot_durations(robot, X, limits, tip_knots))])
