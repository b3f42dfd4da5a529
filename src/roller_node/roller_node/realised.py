"""The motion the rollers make of an agreed motion (pure: no rclpy).

A collective agrees on node velocities ``x_dot`` (consensus ADMM, eqs. 4.28-4.30), but what it
applies is one roller rate per module: the least-squares ``s_dot`` of ``B_a^T s_dot = R x_dot``
(eq. 3.14, :func:`admm_node.control.module_rates`). The shape then moves with the edge rates
those rollers make, ``L_dot = B_a^T s_dot``, and the feet held (eq. 2.5, the minimal contact of
sec. 2.4.3)::

    x_real = H(x_hat)^+ [B_a^T s_dot ; 0]                                         (2.5)

which is the first-order step of the simulator's quasistatic solve (``truss_sim.solver``: the
same ``H``, least squares with compliant members). ``x_real = x_dot`` only for an agreed motion
that keeps every tube length and is realisable by the rollers; ADMM's agreed motion after a
finite number of rounds is neither, and on the 36-module robot the two differed by as much as the
motion itself (0.2-0.26 m/s against 0.14-0.27 m/s, a recorded demo run near its rigidity limit).
A barrier row met by ``x_dot`` can then be crossed by ``x_real``: that run crossed its rigidity
limit with every module's safe scale at 1. So the safe scale (:mod:`admm_node.safe_scale`)
judges ``x_real``, and caps its vertex speed: near a flat (barely rigid) shape a small roller
rate moves the vertices fast (``H`` is ill-conditioned there), and a fast motion leaves the
first-order barrier's prediction sooner when a cycle runs late.

Each module applies its component of this least-squares ``s_dot``, the rates ``x_real`` is made
of. (Before, each module walked its tube from the passive module, ``s_dot_k = sum_{j<k}
L_dot_j``, :func:`roller_node.control_problem.module_rate`: the same for a motion that keeps
the tube lengths, but for ADMM's inexact one the last edge of each tube took the whole error.)

The feet are the vertices whose estimated height is below ``foot_height_tol`` (the estimate
anchors every foot's height at 0), in vertex order: foot ``a`` (lowest id) is held in every
coordinate, ``b`` slides along ``b - a``, ``c`` is held vertically (sec. 2.4.3). Which foot is
``a`` changes only the rigid part of ``x_real``, which no length, angle, collision or rigidity
row sees. Every module computes ``x_real`` from the same agreed ``x_hat`` and ``x_dot``, so every
module gets the same numbers; the modules of one process share the result of the first
(:func:`realised_motion` keeps the last one).

Notation
--------
n, dim       vertices and dimension; m edges
x_hat        (n, dim) agreed estimate;  x_dot (n, dim) agreed node velocities [m/s]
s_dot        (n_modules,) roller rates [m/s] (passive modules 0)
B_a          (n_active, m) tube incidence of the active modules (eq. 3.12)
H            ([m + contacts], n*dim) rigidity matrix with the minimal contact rows (eq. 2.4)
x_real       (n, dim) node velocities the rollers' edge rates make with the feet held [m/s]
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from admm_node.control import module_rates
from truss_kinematics.isoperimetric import B_active
from truss_kinematics.model import Robot
from truss_kinematics.rigidity import node_velocities

__all__ = ['Realised', 'realised_motion', 'vertex_speed_scale']


class Realised(NamedTuple):
    """``s_dot`` (n_modules,) every module's roller rate [m/s]; ``x_real`` (n, dim) the motion
    they make [m/s]; ``feet`` the vertices held."""

    s_dot: np.ndarray
    x_real: np.ndarray
    feet: tuple


_LAST: list = []        # [(key, Realised)]: the last call (the modules of one process share it)


def realised_motion(robot: Robot, x_hat: np.ndarray, x_dot: np.ndarray,
                    foot_height_tol: float) -> Realised:
    """The roller rates of an agreed motion and the node velocities they make (eq. 2.5).

    Parameters
    ----------
    robot : Robot
        An isoperimetric robot.
    x_hat, x_dot : ndarray, shape (n, dim)
        Agreed estimate and agreed node velocities.
    foot_height_tol : float
        A vertex with ``|z_hat| <`` this [m] is a foot (3D; 2D robots: the support of the robot
        file is not re-estimated and the lowest vertices within the tolerance are taken).

    Returns
    -------
    Realised
        When the estimate has too few feet for the minimal contact (3D: 3; 2D: 2; a tip) or ``H``
        is singular at ``x_hat`` (not infinitesimally rigid with those feet), ``x_real`` is
        ``x_dot`` itself: the barrier rows then judge the agreed motion.
    """
    xh = np.asarray(x_hat, dtype=float).reshape(robot.n, robot.dim)
    xd = np.asarray(x_dot, dtype=float).reshape(robot.n, robot.dim)
    key = (id(robot), float(foot_height_tol), xh.tobytes(), xd.tobytes())
    if _LAST and _LAST[0][0] == key:
        return _LAST[0][1]
    s_dot = module_rates(robot, xh, xd)
    height = xh[:, -1] - (0.0 if robot.dim == 3 else float(xh[:, -1].min()))
    feet = tuple(int(v) for v in np.flatnonzero(np.abs(height) < foot_height_tol))
    L_dot = B_active(robot).T @ s_dot[list(robot.active_modules)]
    try:
        x_real = node_velocities(xh, robot.edges, feet, L_dot)
        if not np.all(np.isfinite(x_real)):
            raise np.linalg.LinAlgError('non-finite node velocities')
    except (np.linalg.LinAlgError, ValueError):     # singular H, or too few feet (mid-tip)
        x_real = xd.copy()
    out = Realised(s_dot, x_real, feet)
    _LAST[:] = [(key, out)]
    return out


def vertex_speed_scale(x_real: np.ndarray, v_max: float) -> float:
    """Largest ``t`` in [0, 1] with every vertex of ``t x_real`` at most ``v_max`` [m/s] fast
    (Euclidean norm per vertex; ``v_max = inf``: 1)."""
    v = float(np.max(np.linalg.norm(np.asarray(x_real, dtype=float), axis=-1), initial=0.0))
    if not np.isfinite(v_max) or v <= v_max:
        return 1.0
    return float(v_max / v)

