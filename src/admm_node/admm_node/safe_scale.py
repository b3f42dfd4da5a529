"""The largest safe scale of an agreed motion (pure: no rclpy).

Every agent ends a control cycle with the same agreed ``x_dot`` (finite-time averaging of the ADMM
copies, :mod:`admm_node.finite_time`). That mean need not satisfy an agent's own barrier rows
``G_i x_dot <= h_i`` (each ADMM copy satisfies its own rows). Because every barrier bound is
``h_i >= 0`` (:func:`admm_node.control.barrier_rows`), standing still always satisfies them, and the
feasible scales ``t`` of ``t x_dot`` form an interval ``[0, t_max]``; each agent reports its
``t_max`` (and the limit of its own actuator speed) with the verdict, the verdict rounds flood the
minimum (:mod:`admm_node.rounds`), and every agent applies ``t_min x_dot``: one common slow-down
instead of a failed consensus. Used by both agent kinds (roller modules and vertex agents).
"""
from __future__ import annotations

import numpy as np

__all__ = ['ROW_TOLERANCE', 'feasible_scale', 'speed_scale']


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
    if G.shape[0] == 0:
        return 1.0
    Gx = G @ x
    viol = (Gx > h + tol) & (h >= 0.0)
    if not np.any(viol):
        return 1.0
    return float(max(0.0, min(1.0, np.min(h[viol] / Gx[viol]))))


def speed_scale(t: float, rates: np.ndarray, limit: float) -> float:
    """``t`` lowered so that ``t |rates| <= limit`` (actuator speed limit, ``limit`` in the units
    of ``rates``); ``rates`` shape (k,), any k >= 0."""
    r = np.asarray(rates, dtype=float).reshape(-1)
    top = float(np.max(np.abs(r))) if r.size else 0.0
    if top * t > limit:
        return limit / top
    return t
