"""The largest safe scale of an agreed motion (pure: no rclpy).

Every agent ends a control cycle with the same agreed ``x_dot`` (finite-time averaging of the ADMM
copies, :mod:`admm_node.finite_time`). That mean need not satisfy an agent's own barrier rows
``G_i x_dot <= h_i`` (each ADMM copy satisfies its own rows). Because every barrier bound is
``h_i >= 0`` (:func:`admm_node.control.barrier_rows`), standing still always satisfies them, and the
feasible scales ``t`` of ``t x_dot`` form an interval ``[0, t_max]``; each agent reports its
``t_max`` (and the limit of its own actuator speed) with the verdict, the verdict rounds flood the
minimum (:mod:`admm_node.rounds`), and every agent applies ``t_min x_dot``: one common slow-down
instead of a failed consensus. Used by both agent kinds (roller modules and vertex agents).

:class:`StaleEstimateStop` is the other reason for a zero scale that both kinds share: an
estimate that does not explain this cycle's measurements (residual above ``residual_stop``), or
that predates a tip (the agent's own contact flag changed since its last cycle).
"""
from __future__ import annotations

import numpy as np

__all__ = ['HOLD_FRACTION', 'ROW_TOLERANCE', 'NOISE_SIGMAS', 'RESUME_FALSE_HOLD',
           'StaleEstimateStop', 'feasible_scale', 'hold_gamma', 'limiting_row', 'resume_fraction',
           'speed_scale']


#: A row counts as met when ``G x`` exceeds its bound by at most this (the units of the row per
#: second): the local QPs meet their rows to OSQP's 1e-9 and the agreed mean of copies that all
#: meet a row meets it to rounding, so a zero bound (inside a buffer band) is not read as
#: "approaching" by 1e-12 and the whole motion stopped.
ROW_TOLERANCE = 1e-8


def feasible_scale(G: np.ndarray, h: np.ndarray, x: np.ndarray,
                   tol: float = ROW_TOLERANCE) -> float:
    """Largest ``t`` in [0, 1] with ``G (t x) <= h`` (to ``tol``) for the rows with ``h >= 0``
    (for those, ``t = 0`` is feasible and the feasible ``t`` form an interval ``[0, t_max]``).

    Rows with ``h < 0`` (the motion must leave a violated region) cannot be met by scaling and
    are left to the barrier of the next cycle. Shapes: G (g, nv), h (g,), x (nv,).
    """
    return limiting_row(G, h, x, tol)[0]


def limiting_row(G: np.ndarray, h: np.ndarray, x: np.ndarray,
                 tol: float = ROW_TOLERANCE) -> tuple[float, int]:
    """:func:`feasible_scale` and the index of the row that sets it (the smallest ``h / G x``
    among the violated rows with ``h >= 0``): ``(t, k)``, ``k = -1`` when no row limits
    (``t = 1``)."""
    if G.shape[0] == 0:
        return 1.0, -1
    Gx = G @ x
    viol = np.flatnonzero((Gx > h + tol) & (h >= 0.0))
    if not len(viol):
        return 1.0, -1
    ratio = h[viol] / Gx[viol]
    k = int(np.argmin(ratio))
    return float(max(0.0, min(1.0, ratio[k]))), int(viol[k])


#: ``residual_stop`` in standard deviations of the relative-position noise (0.06 m against the
#: simulator's default 0.01 m per coordinate).
NOISE_SIGMAS = 6.0
#: Probability that noise alone keeps a collective with an exact estimate stopped for one more
#: cycle (the largest of its residuals above the resume threshold).
RESUME_FALSE_HOLD = 0.01


def resume_fraction(n_values: int, sigmas: float = NOISE_SIGMAS,
                    false_hold: float = RESUME_FALSE_HOLD, floor: float = 0.5,
                    ceiling: float = 0.9) -> float:
    """Resume threshold of :class:`StaleEstimateStop` as a fraction of ``residual_stop`` for a
    collective whose agents compare ``n_values`` measured coordinates in all with the agreed
    estimate.

    The collective moves again only when *every* agent is under the resume threshold, so that
    threshold is on the largest of ``n_values`` residuals. With Gaussian noise of standard
    deviation ``sigma = residual_stop / sigmas`` and an exact estimate, the largest exceeds
    ``z sigma`` with probability ``1 - (1 - 2 Phi(-z))^n ~ 2 n Phi(-z)``; the fraction is
    ``z / sigmas`` for ``2 n Phi(-z) = false_hold``, clipped to ``[floor, ceiling]``. A fixed
    half (3 sigma) held a 36-module collective (216 coordinates) at rest in 44 % of its cycles
    on noise alone; this gives 0.64 (3.8 sigma) for the octahedron's 72 coordinates and 0.68
    for the 36-module robot's 216.

    Raises
    ------
    ValueError
        ``n_values`` < 1 or ``false_hold`` outside (0, 1).
    """
    from scipy.special import ndtri
    if int(n_values) < 1:
        raise ValueError(f'n_values must be >= 1, got {n_values}')
    if not 0.0 < false_hold < 1.0:
        raise ValueError(f'false_hold must be in (0, 1), got {false_hold}')
    z = float(-ndtri(false_hold / (2.0 * int(n_values))))
    return float(min(ceiling, max(floor, z / sigmas)))


#: The most of its distance to the buffered level one held motion may cover, to first order.
HOLD_FRACTION = 0.5


def hold_gamma(gamma: float, intervals, fraction: float = HOLD_FRACTION, cap: float = 1.0,
               quantum: float = 0.05) -> float:
    """Barrier rate for cycles whose motions stay applied for ``intervals``.

    A row ``J_g x_dot <= max(-gamma (g + b), 0)`` lets ``g`` cover ``gamma dT`` of its distance
    to the buffered level while a motion is applied for ``dT`` (to first order), and a motion
    stays applied until the next cycle's command: for the interval between cycle starts. At
    10 Hz (``dT`` = 0.1 s, ``gamma`` = 2) that is a fifth; a collective slower than its rate
    holds each motion longer, and at 0.5 s intervals (the 36-module robot) one motion covered
    the whole distance and the true shape crossed the rigidity limit. The rate returned is
    ``min(gamma, fraction / dT)``, ``dT`` the longest of the recent ``intervals`` [s], at most
    ``cap`` (the motor driver stops a motor whose command is that old), rounded up to a
    multiple of ``quantum`` s (a few distinct problems, not one per cycle). Non-finite or
    non-positive intervals are ignored; without any, ``gamma``.

    Raises
    ------
    ValueError
        ``fraction`` outside (0, 1] or ``cap`` / ``quantum`` not positive.
    """
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f'fraction must be in (0, 1], got {fraction}')
    if not (cap > 0.0 and quantum > 0.0):
        raise ValueError(f'cap and quantum must be positive, got {cap} and {quantum}')
    top = max((float(v) for v in intervals if v > 0.0 and np.isfinite(v)), default=0.0)
    if top <= 0.0:
        return float(gamma)
    dT = quantum * np.ceil(min(top, cap) / quantum - 1e-9)
    return float(min(gamma, fraction / dT))


def speed_scale(t: float, rates: np.ndarray, limit: float) -> float:
    """``t`` lowered so that ``t |rates| <= limit`` (actuator speed limit, ``limit`` in the units
    of ``rates``); ``rates`` shape (k,), any k >= 0."""
    r = np.asarray(rates, dtype=float).reshape(-1)
    top = float(np.max(np.abs(r))) if r.size else 0.0
    if top * t > limit:
        return limit / top
    return t


class StaleEstimateStop:
    """Per-agent check that this cycle's agreed estimate is current; a stop means scale 0.

    Parameters
    ----------
    residual_stop : float
        Largest measurement residual at the agreed estimate that still moves [m] (``inf``: off).
    resume_fraction : float
        Hysteresis in (0, 1]: once stopped, the agent moves again only below
        ``resume_fraction * residual_stop`` (1: no hysteresis). A tip leaves the estimate off for
        several cycles, and one cycle just under the threshold can move the shape on a stale
        estimate.
    """

    def __init__(self, residual_stop: float, resume_fraction: float = 1.0) -> None:
        if not 0.0 < resume_fraction <= 1.0:
            raise ValueError(f'resume_fraction must be in (0, 1], got {resume_fraction}')
        self.residual_stop = float(residual_stop)
        self.resume_fraction = float(resume_fraction)
        self.stopped = False
        self._last_contact: bool | None = None

    def check(self, residual: float, contact: bool) -> str:
        """The stop reason of this cycle ('' to move), updating the hysteresis and contact state.

        Parameters
        ----------
        residual : float
            This cycle's measurement residual at the agreed estimate [m].
        contact : bool
            This agent's own ground-contact flag of this cycle's measurement.
        """
        limit = self.residual_stop * (self.resume_fraction if self.stopped else 1.0)
        touched = self._last_contact is not None and contact != self._last_contact
        self._last_contact = contact
        if residual > limit:
            self.stopped = True
            return (f'measurement residual {residual:.3f} m > {limit:.3f} m: the estimate has '
                    'not caught up')
        if touched:
            # a touch-down or lift-off: the body is rolling; this cycle's estimate predates it
            # (K5 in greedy mode moved on such an estimate in the cycle after a tip and crossed
            # a collision limit by 1.1 mm)
            self.stopped = True
            return 'contact changed (a tip): the estimate has not caught up'
        self.stopped = False
        return ''
