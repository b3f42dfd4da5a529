"""PID controller for a roller module's position along its tube (dissertation sec. 3.4.2).

Each roller module drives its own position ``s`` along the tube towards a reference ``s_ref``; the
reference is the integral of the planned roller velocity ``s_dot_plan`` that the ADMM control agreed
on, and ``s_dot_plan`` is also fed forward. Semantics (all explicit, all tested in
``tests/roller/test_roller_pid.py``):

- **Law**: ``u = s_dot_ff + Kp e + Ki I - Kd d(s)/dt`` with ``e = s_ref - s``.
- **Derivative on measurement**: the D term differentiates the measured position, not the error, so
  a step in the reference never produces a derivative kick. It is low-pass filtered with time
  constant ``tau_d`` (0 = unfiltered) and is zero on the first update after construction or reset.
- **Output saturation**: ``u`` is clipped to ``[-u_max, u_max]`` (the motor's speed limit).
- **Anti-windup by conditional integration (clamping)**: the integral ``I`` accumulates ``e dt``
  only when the unclipped output is inside the limits, or when the error drives the output back
  towards the inside (``sign(e) != sign(u_unclipped)``). Additionally ``|Ki I| <= u_max``.
- **Reset**: clears ``I``, the derivative memory and the previous measurement (used when the module
  holds, so it resumes without a bump).

In the collective the node's default gains are ``Kp = Ki = Kd = 0``: the command is the agreed,
safety-filtered rate alone. The barrier rows (eq. 4.30) are checked on the vector of all the
modules' rates (:mod:`roller_node.safety_filter`), and only a common scale in ``[0, 1]`` of that
vector is sure to keep them (their set is convex and holds 0). A module's own correction
``Kp e + Ki I`` is a motion no row checked: with ``Kp = 2``, ``Ki = 0.5`` the 36-module robot
crossed its rigidity limit near it and stood beyond it, its vertices moving at up to 0.87 m/s
against the agreed 0.3 m/s. The collective's position loop is the estimate: every cycle plans
from the measured shape. Position gains are for a motor driven on its own (a test bench), where
no collective row is at stake.

Notation
--------
s        measured position of the module along its tube [m] (encoder)
s_ref    reference position [m]
e        tracking error ``s_ref - s`` [m]
I        integral of the error [m s]
u        commanded roller velocity ``ds/dt`` [m/s]
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ['PidGains', 'PidOutput', 'Pid']


@dataclass(frozen=True)
class PidGains:
    """Gains and limits of :class:`Pid`.

    Attributes
    ----------
    kp : float
        Proportional gain [1/s].
    ki : float
        Integral gain [1/s^2].
    kd : float
        Derivative gain [-] (applied to the measured velocity).
    u_max : float
        Output saturation [m/s], > 0.
    tau_d : float
        Derivative low-pass time constant [s], >= 0 (0: no filter).
    """

    kp: float = 2.0
    ki: float = 0.5
    kd: float = 0.0
    u_max: float = 0.1
    tau_d: float = 0.0

    def __post_init__(self) -> None:
        for name in ('kp', 'ki', 'kd', 'u_max', 'tau_d'):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise ValueError(f'PidGains.{name}: must be a finite number, got {v!r}')
            if v < 0.0:
                raise ValueError(f'PidGains.{name}: must not be negative, got {v!r}')
        if self.u_max <= 0.0:
            raise ValueError(f'PidGains.u_max: must be positive, got {self.u_max!r}')


@dataclass(frozen=True)
class PidOutput:
    """Result of one :meth:`Pid.update`.

    Attributes
    ----------
    u : float
        Saturated output [m/s].
    u_unsat : float
        Output before saturation [m/s].
    saturated : bool
        ``u != u_unsat``.
    p, i, d, ff : float
        The four terms of ``u_unsat`` [m/s].
    integrating : bool
        Whether the integral accumulated on this update (conditional integration).
    """

    u: float
    u_unsat: float
    saturated: bool
    p: float
    i: float
    d: float
    ff: float
    integrating: bool


class Pid:
    """Position PID with feed-forward, derivative on measurement, saturation and conditional
    integration (see the module docstring for the exact semantics).

    Parameters
    ----------
    gains : PidGains
    """

    def __init__(self, gains: PidGains | None = None) -> None:
        self.gains = gains if gains is not None else PidGains()
        self.reset()

    def reset(self) -> None:
        """Clear the integral, the derivative filter and the previous measurement."""
        self.integral = 0.0
        self._prev_s: float | None = None
        self._d_filt = 0.0

    def update(self, s_ref: float, s: float, dt: float, s_dot_ff: float = 0.0) -> PidOutput:
        """One controller step.

        Parameters
        ----------
        s_ref : float
            Reference position [m].
        s : float
            Measured position [m].
        dt : float
            Time since the previous update [s], > 0.
        s_dot_ff : float
            Feed-forward velocity (the planned roller velocity) [m/s].

        Returns
        -------
        PidOutput

        Raises
        ------
        ValueError
            If any input is not finite or ``dt <= 0``.
        """
        for name, v in (('s_ref', s_ref), ('s', s), ('dt', dt), ('s_dot_ff', s_dot_ff)):
            if not math.isfinite(v):
                raise ValueError(f'Pid.update: {name} is not finite ({v!r})')
        if dt <= 0.0:
            raise ValueError(f'Pid.update: dt must be positive, got {dt!r}')
        g = self.gains
        e = s_ref - s
        # derivative on measurement, filtered: d_filt <- d_filt + (ds/dt - d_filt) * dt/(tau+dt)
        if self._prev_s is None:
            d_raw = 0.0
            self._d_filt = 0.0
        else:
            d_raw = (s - self._prev_s) / dt
            alpha = dt / (g.tau_d + dt)
            self._d_filt += alpha * (d_raw - self._d_filt)
        self._prev_s = s
        p_term = g.kp * e
        d_term = -g.kd * self._d_filt
        # candidate integral; accept it only under the conditional-integration rule
        i_candidate = self.integral + e * dt
        if g.ki > 0.0:
            i_cap = g.u_max / g.ki
            i_candidate = min(max(i_candidate, -i_cap), i_cap)
        u_candidate = s_dot_ff + p_term + g.ki * i_candidate + d_term
        inside = -g.u_max <= u_candidate <= g.u_max
        unwinding = (e > 0.0 and u_candidate < 0.0) or (e < 0.0 and u_candidate > 0.0)
        integrating = inside or unwinding
        if integrating:
            self.integral = i_candidate
        i_term = g.ki * self.integral
        u_unsat = s_dot_ff + p_term + i_term + d_term
        u = min(max(u_unsat, -g.u_max), g.u_max)
        return PidOutput(u=u, u_unsat=u_unsat, saturated=(u != u_unsat), p=p_term, i=i_term,
                         d=d_term, ff=s_dot_ff, integrating=integrating)
