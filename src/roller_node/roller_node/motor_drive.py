"""A roller module's motor command from its agreed rate: position reference and PID (pure).

Each cycle that moves, the module integrates its agreed roller rate ``s_dot`` (eq. 3.14, after
the common scale and the safety filter) into a position reference along its tube and runs its PID
(:mod:`roller_node.pid`) with ``s_dot`` as feed-forward::

    s_ref(t_k) = s_ref(t_{k-1}) + s_dot_{k-1} (t_k - t_{k-1})     (the previous moving cycle's rate)
    u_k        = PID(s_ref(t_k), s(t_k), s_dot_k)

The reference starts at the encoder on the first moving cycle after a stop, and every stop (a
hold, an agreed stop, an overrun) clears it and the PID, so the module resumes without a bump and
never pulls towards a position planned before the stop. With the node's default gains (all 0)
``u_k = s_dot_k``: why, in :mod:`roller_node.pid`.

Notation
--------
s        encoder position along the tube [m]
s_ref    position reference [m] (None: stopped)
s_dot    agreed roller rate [m/s]
u        motor command [m/s]
"""
from __future__ import annotations

from .pid import Pid, PidGains

__all__ = ['MotorDrive']


class MotorDrive:
    """Position reference and PID of one roller motor (module docstring).

    Parameters
    ----------
    gains : PidGains
    """

    def __init__(self, gains: PidGains) -> None:
        self.pid = Pid(gains)
        self.s_ref: float | None = None

    def advance(self, s_dot: float, dt: float) -> None:
        """Move the reference on by the rate ``s_dot`` [m/s] applied for ``dt`` [s] (no-op while
        stopped)."""
        if self.s_ref is not None:
            self.s_ref += s_dot * dt

    def command(self, s: float, s_dot: float, dt: float) -> float:
        """The motor command [m/s] for the encoder ``s`` [m] and the agreed rate ``s_dot``
        [m/s], ``dt`` [s] after the previous update (the reference starts at ``s`` after a
        stop).

        Raises
        ------
        ValueError
            A non-finite input or ``dt <= 0`` (:meth:`roller_node.pid.Pid.update`).
        """
        if self.s_ref is None:
            self.s_ref = s
            self.pid.reset()
        return self.pid.update(self.s_ref, s, dt, s_dot_ff=s_dot).u

    def stop(self) -> None:
        """Clear the reference and the PID (the motor is commanded 0)."""
        self.s_ref = None
        self.pid.reset()
