"""A realisable safety filter on the roller rates, the same on every module (pure: no rclpy).

The common safe scale (:mod:`admm_node.safe_scale`) can only slow an agreed motion down. Inside a
barrier row's buffer band (``h_safe = 0``: the row may not approach its limit at all) the motion
the rollers make of ADMM's inexact agreed motion (:mod:`roller_node.realised`) breaks the row
by a little in most cycles, and the scale is 0: the 36-module robot held at common scale 0 in
68 % of its cycles that way, with its rigidity index in the band, while the tracked reference
pushed into it. Nothing moved it out again.

Every module holds the same agreed estimate ``x_hat`` (the flooded estimate) and the same agreed
motion (the agreement rounds), and the barrier rows are functions of ``x_hat`` and the robot
file only. So every module can solve the same small problem in the roller rates itself, and
apply its own component::

    s_f = argmin_s ||M (s - s_0)||^2 + mu ||s - s_0||^2
          s.t.  G M s <= h_safe          (every barrier row of the collective, eq. 4.30)
                |s_k| <= s_max           (the roller speed limit)

with ``M = H^+ [B_a^T; 0]`` (eq. 2.5: the realised motion of roller rates ``s``) and ``s_0`` the
rates of the agreed motion. ``s = 0`` is always feasible (every ``h_safe >= 0``), so the filter
never fails; the realised motion ``M s_f`` keeps every row, and ``M s_0`` when that already
does. The solve is a dense QP of ``n_active`` variables (24 on the 36-module robot), by DAQP.
The support-polygon rows (module 0's, :mod:`admm_node.support_polygon`) stay with the common
scale: they follow the reference being tracked, not the shape alone. The filter's barrier rate
is the configured one (``AgentSettings.filter_gamma``), not the one a module lowers for its own
slow cycles (:func:`admm_node.safe_scale.hold_gamma`, which may differ between modules): deep in
a band (``h_safe = 0`` at any rate) the filtered motion meets the module's own rows too, and
elsewhere the common scale still applies the lower rate.

Notation
--------
n_a          active modules;  s, s_0 (n_a,) roller rates [m/s]
M            (n*dim, n_a) realised node velocities per unit roller rate (eq. 2.5)
G, h_safe    (g, n*dim), (g,) barrier rows at ``x_hat`` (:func:`admm_node.control.barrier_rows`)
mu           relative Tikhonov weight (``MU`` times the largest diagonal of ``M^T M``)
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from admm_node.control import barrier_rows
from truss_kinematics.isoperimetric import B_active
from truss_kinematics.model import Robot
from truss_kinematics.rigidity import H_matrix

__all__ = ['FilterResult', 'realisation_matrix', 'safety_filter', 'MU']

#: Relative weight of ``||s - s_0||^2``: makes the QP strictly convex where ``M`` has a null space.
MU = 1e-6
#: A row counts as met to this (its units per second), as in :mod:`admm_node.safe_scale`.
ROW_TOLERANCE = 1e-8
_LAST: list = []        # [(key, FilterResult)]: the last call


class FilterResult(NamedTuple):
    """``s`` (n_modules,) the filtered roller rates [m/s] (passive modules 0); ``x_real``
    (n, dim) the motion they make; ``changed`` whether the filter moved ``s_0``; ``status``
    DAQP's exit flag (1 or 2: optimal; ``s = 0`` is used otherwise)."""

    s: np.ndarray
    x_real: np.ndarray
    changed: bool
    status: int


def realisation_matrix(robot: Robot, x_hat: np.ndarray, feet) -> np.ndarray:
    """``M = H^+ [B_a^T; 0]``, shape (n*dim, n_active): column k is the realised motion of a unit
    rate of active module k with ``feet`` held (eq. 2.5, least squares like
    :func:`truss_kinematics.rigidity.node_velocities`).

    Raises
    ------
    ValueError
        Too few feet for the minimal contact (3D: 3, 2D: 2).
    """
    x = np.asarray(x_hat, dtype=float).reshape(robot.n, robot.dim)
    H = H_matrix(x, robot.edges, feet)
    rhs = np.zeros((H.shape[0], len(robot.active_modules)))
    rhs[:robot.m] = B_active(robot).T
    return np.linalg.lstsq(H, rhs, rcond=None)[0]


def safety_filter(robot: Robot, spec, x_hat: np.ndarray, s_0: np.ndarray, feet,
                  s_max: float = np.inf) -> FilterResult:
    """The filtered roller rates (module docstring).

    Parameters
    ----------
    robot : Robot
    spec : admm_node.control.ControlSpec
        The modules' control spec (limits, margins, buffers, barrier rate).
    x_hat : ndarray, shape (n, dim)
        Agreed estimate.
    s_0 : ndarray, shape (n_modules,)
        Rates of the agreed motion (passive modules 0).
    feet : sequence of int
        The feet held (:func:`roller_node.realised.realised_motion`).
    s_max : float
        Roller speed limit [m/s].

    Returns
    -------
    FilterResult

    Raises
    ------
    ValueError
        Too few feet for the minimal contact (the caller keeps the agreed motion then).
    """
    import daqp

    x = np.asarray(x_hat, dtype=float).reshape(robot.n, robot.dim)
    key = (id(robot), id(spec), x.tobytes(), np.asarray(s_0, dtype=float).tobytes(),
           tuple(int(v) for v in feet), float(s_max))
    if _LAST and _LAST[0][0] == key:                # the modules of one process share it
        return _LAST[0][1]
    act = list(robot.active_modules)
    s0 = np.asarray(s_0, dtype=float)[act]
    M = realisation_matrix(robot, x, feet)
    rows = barrier_rows(spec, x, feet)
    G = (np.array([r.J for r in rows]) @ M) if rows else np.zeros((0, len(act)))
    h = np.array([r.h_safe for r in rows], dtype=float)
    out = np.zeros(robot.n_modules)
    feasible = (np.all(G @ s0 <= h + ROW_TOLERANCE) and np.all(np.abs(s0) <= s_max))
    if feasible:
        out[act] = s0
        res = FilterResult(out, (M @ s0).reshape(robot.n, robot.dim), False, 1)
        _LAST[:] = [(key, res)]
        return res
    MtM = M.T @ M
    Hq = 2.0 * (MtM + MU * max(float(np.max(np.diag(MtM))), 1e-12) * np.eye(len(act)))
    f = -Hq @ s0
    lim = float(s_max) if np.isfinite(s_max) else 1e30
    bu = np.concatenate([np.full(len(act), lim), h])
    bl = np.concatenate([np.full(len(act), -lim), np.full(len(h), -1e30)])
    sense = np.zeros(len(bu), dtype=np.int32)
    s, _, status, _ = daqp.solve(np.ascontiguousarray(Hq), np.ascontiguousarray(f),
                                 np.ascontiguousarray(G), np.ascontiguousarray(bu),
                                 np.ascontiguousarray(bl), sense)
    s = np.asarray(s, dtype=float)
    if status not in (1, 2) or not np.all(np.isfinite(s)):
        s = np.zeros(len(act))                     # standing still meets every row
    out[act] = s
    res = FilterResult(out, (M @ s).reshape(robot.n, robot.dim), True, int(status))
    _LAST[:] = [(key, res)]
    return res
