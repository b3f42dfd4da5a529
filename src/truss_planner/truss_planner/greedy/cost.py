"""Trajectory cost of a greedy run (eq. 2.40), the measure of the comparison study (sec. 2.8).

Notation
--------
x(t)         node positions, linear inside each interval, the trajectory scaled to unit time
L_dot        edge-length rates, ``L_dot = R(x(t)) (x^j - x^{j-1}) / dt`` (R the scaled rigidity
             matrix, 2.3)
d            sum of straight-line distances between the waypoints
J            ``int_0^1 ||L_dot(x(t))||^2 dt / d`` (2.40)
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ['trajectory_cost']


def trajectory_cost(configurations: Sequence[np.ndarray], edges: np.ndarray, distance: float,
                    rigid_intervals: Sequence[bool] | None = None,
                    pre_roll: Sequence[np.ndarray] | None = None,
                    n_gauss: int = 3) -> float:
    """Cost (2.40): ``J = int_0^1 ||L_dot(x(t))||^2 dt / d``.

    The trajectory is scaled to take unit time with equal time per interval, and node positions
    are interpolated linearly inside an interval (``L_dot = R(x(t)) (x^{j} - x^{j-1}) / dt``,
    integrated with ``n_gauss``-point Gauss-Legendre quadrature). A quasistatic roll is a rigid
    rotation with no length change and takes no time: for an interval that ends in a roll, the
    shape change is the step to ``pre_roll[j]`` (the configuration before rolling).

    Parameters
    ----------
    configurations : sequence of ndarray, shape (n, dim)
    edges : ndarray, shape (m, 2)
    distance : float
        ``d``, the sum of straight-line distances between the waypoints.
    rigid_intervals, pre_roll : optional
        ``rigid_intervals[j]`` (j >= 1): interval j-1 -> j ends in a roll; then ``pre_roll[j]``
        is used as its end.

    Returns
    -------
    float
    """
    X = [np.asarray(x, dtype=float) for x in configurations]
    N = len(X) - 1
    if N <= 0 or distance <= 0.0:
        return 0.0
    E = np.asarray(edges, dtype=int)
    gx, gw = np.polynomial.legendre.leggauss(n_gauss)
    s_nodes, s_w = 0.5 * (gx + 1.0), 0.5 * gw
    dt = 1.0 / N
    total = 0.0
    for j in range(1, N + 1):
        a = X[j - 1]
        b = pre_roll[j] if (rigid_intervals is not None and rigid_intervals[j]) else X[j]
        b = np.asarray(b, dtype=float)
        dx = (b - a)
        for s, w in zip(s_nodes, s_w):
            xs = a + s * dx
            dv = xs[E[:, 0]] - xs[E[:, 1]]
            L = np.linalg.norm(dv, axis=1)
            Ldot = np.einsum('ij,ij->i', dv, dx[E[:, 0]] - dx[E[:, 1]]) / L / dt
            total += w * dt * float(Ldot @ Ldot)
    return total / distance
