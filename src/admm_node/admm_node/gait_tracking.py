"""Tracking a timed gait schedule (dissertation sec. 2.7 as a reference for sec. 4.5; pure).

A gait schedule (truss_msgs/GaitSchedule) is a sequence of knot configurations ``X_k`` at knot
times ``t_k`` (relative to the schedule's start). Between knots the reference is the
piecewise-linear interpolation::

    x_ref(t)     = (1 - a) X_k + a X_{k+1},   a = (t - t_k) / (t_{k+1} - t_k)
    x_dot_ref(t) = (X_{k+1} - X_k) / (t_{k+1} - t_k)                      (0 outside [t_0, t_K])

and the velocity an agent tracks (the tracking term of the control cost, admm_node.control) is

    v_ref = x_dot_ref(t) + k_gait (x_ref(t) - x_hat),                       (GT)

each vertex's ``v_ref`` capped at ``v_max``: after a hold or a tip the position error (and the
estimate's lag) can ask for several times the gait's own speed, and a fast motion carries the true
shape further than the barrier rows' first-order prediction in one period.

Foot anchoring (3D). The schedule places every knot in the world, feet included, but feet in
contact do not move (pinned), and after a tip the landing vertex touches down where the executed
roll put it, a few centimetres from its planned grid point. Tracked in world coordinates, every
later knot then asks the body to reach positions offset from its real feet, the shape distorts
to chase them, the next tip lands further off, and the error grows tip after tip (K5 measured
2.5, 6.8, 10 cm at its first three tips). :func:`anchor_to_feet` therefore moves the reference
rigidly in the ground plane (rotation about the vertical and a horizontal translation, least
squares, eq. (FA))::

    (Q, c) = argmin sum_{i in F} || Q x_ref_i + c - x_hat_i ||^2  over the xy coordinates   (FA)

with ``F`` the vertices on the ground in both the reference and the estimate, and the gait
tracks ``Q x_ref + c`` and ``Q x_dot_ref``: the body's shape relative to its actual feet.

Shared by both agent kinds: roller_node's ``safety.GaitData`` and ``commands.CommandState`` use
:func:`interpolate` and :func:`tracking_velocity`; the vertex agents (:mod:`admm_node.vertex_agent`)
use :class:`GaitReference`, which :func:`validate_gait` builds from the message fields.

Notation
--------
K+1       knots;  n, dim  vertices and dimension
X         (K+1, n, dim) knot configurations [m];  t_k  (K+1,) knot times [s]
k_gait    position gain [1/s];  v_max  cap of each vertex's reference speed [m/s]
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from collections.abc import Sequence

import numpy as np

__all__ = ['ANCHOR_FOOT_HEIGHT', 'GaitRejected', 'GaitReference', 'anchor_to_feet', 'interpolate',
           'tracking_velocity', 'validate_gait']


class GaitRejected(ValueError):
    """A gait schedule is invalid; the message names the field and the reason (it is logged)."""


def interpolate(times: np.ndarray, configurations: np.ndarray,
                t: float) -> tuple[np.ndarray, np.ndarray]:
    """Piecewise-linear reference at ``t`` (relative to the schedule's start).

    Parameters
    ----------
    times : ndarray, shape (K+1,)
        Strictly increasing knot times [s].
    configurations : ndarray, shape (K+1, n, dim)
    t : float

    Returns
    -------
    x_ref : ndarray, shape (n, dim)
        Clamped to the first / last knot outside the schedule.
    x_dot_ref : ndarray, shape (n, dim)
        Its time derivative (0 outside the schedule).
    """
    ts = times
    X = configurations
    if t <= ts[0]:
        return X[0].copy(), np.zeros_like(X[0])
    if t >= ts[-1] or len(ts) == 1:
        return X[-1].copy(), np.zeros_like(X[0])
    k = int(np.searchsorted(ts, t, side='right')) - 1
    h = ts[k + 1] - ts[k]
    a = (t - ts[k]) / h
    return (1.0 - a) * X[k] + a * X[k + 1], (X[k + 1] - X[k]) / h


#: Feet for :func:`anchor_to_feet`: vertices this low [m] in both the reference (knots put feet
#: at z = 0 exactly) and the agreed estimate (feet in contact are anchored at z = 0 exactly,
#: admm_node.estimation); a vertex about to land is a few mm up in one of them and stays out, so
#: the alignment does not jump while the body rolls onto it.
ANCHOR_FOOT_HEIGHT = 1e-3


def anchor_to_feet(x_ref: np.ndarray, x_dot_ref: np.ndarray, x_hat: np.ndarray,
                   foot_height: float = ANCHOR_FOOT_HEIGHT) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (FA): the reference moved rigidly in the ground plane onto the estimate's feet.

    Parameters
    ----------
    x_ref, x_dot_ref : ndarray, shape (n, 3)
    x_hat : ndarray, shape (n, 3) or (n*3,)
    foot_height : float
        A vertex lower than this [m] in both ``x_ref`` and ``x_hat`` is a foot.

    Returns
    -------
    x_ref, x_dot_ref : ndarray, shape (n, 3)
        Unchanged when fewer than two feet are shared (or in 2D).
    """
    x_ref = np.asarray(x_ref, dtype=float)
    xd = np.asarray(x_dot_ref, dtype=float)
    if x_ref.shape[1] != 3:
        return x_ref, xd
    xh = np.asarray(x_hat, dtype=float).reshape(x_ref.shape)
    F = np.flatnonzero((x_ref[:, 2] < foot_height) & (xh[:, 2] < foot_height))
    if F.size < 2:
        return x_ref, xd
    a, b = x_ref[F, :2], xh[F, :2]
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    H = (a - ca).T @ (b - cb)
    phi = math.atan2(H[0, 1] - H[1, 0], H[0, 0] + H[1, 1])    # 2D Kabsch, rotation only
    c, s_ = math.cos(phi), math.sin(phi)
    Q = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    shift = np.zeros(3)
    shift[:2] = cb - Q[:2, :2] @ ca
    return x_ref @ Q.T + shift, xd @ Q.T


def tracking_velocity(x_ref: np.ndarray, x_dot_ref: np.ndarray, x_hat: np.ndarray, gain: float,
                      v_max: float, foot_height: float | None = None) -> np.ndarray:
    """Eq. (GT): ``x_dot_ref + gain (x_ref - x_hat)``, each vertex's speed capped at ``v_max``;
    with ``foot_height`` the reference is first anchored to the estimate's feet
    (:func:`anchor_to_feet`, eq. FA).

    Shapes: ``x_ref``, ``x_dot_ref`` (n, dim); ``x_hat`` (n, dim) or (n*dim,). Returns (n, dim).
    """
    if foot_height is not None:
        x_ref, x_dot_ref = anchor_to_feet(x_ref, x_dot_ref, x_hat, foot_height)
    x_ref = np.asarray(x_ref, dtype=float)
    v = np.asarray(x_dot_ref, dtype=float) + gain * (x_ref - np.asarray(x_hat, dtype=float)
                                                     .reshape(x_ref.shape))
    speed = np.linalg.norm(v, axis=1)
    fast = speed > v_max
    if np.any(fast):
        v = v.copy()
        v[fast] *= (v_max / speed[fast])[:, None]
    return v


@dataclass(frozen=True)
class GaitReference:
    """A validated gait schedule.

    Attributes
    ----------
    name : str
    sequence : int
    start : float
        Clock time of knot 0 [s].
    times : ndarray, shape (K+1,)
        Knot times relative to ``start`` [s], strictly increasing, ``times[0] >= 0``.
    configurations : ndarray, shape (K+1, n, dim)
        Vertex positions at the knots [m].
    """

    name: str
    sequence: int
    start: float
    times: np.ndarray
    configurations: np.ndarray

    @property
    def end(self) -> float:
        """Clock time of the last knot [s]."""
        return self.start + float(self.times[-1])

    def reference(self, now: float) -> tuple[np.ndarray, np.ndarray]:
        """``(x_ref, x_dot_ref)`` at clock time ``now``, shapes (n, dim) (:func:`interpolate`)."""
        return interpolate(self.times, self.configurations, now - self.start)


def validate_gait(name: str, sequence: int, start: float, dim: int, n_vertices: int,
                  n_knots: int, configurations: Sequence[float], times: Sequence[float], *,
                  robot_dim: int, robot_n: int, last_sequence: int | None,
                  what: str = '/planner/gait') -> GaitReference:
    """Validate the fields of a GaitSchedule against the robot.

    Raises
    ------
    GaitRejected
        Wrong dimension or vertex count, inconsistent array sizes, non-finite values, knot times
        not strictly increasing or negative, or a sequence not newer than ``last_sequence``.
    """
    if last_sequence is not None and sequence <= last_sequence:
        raise GaitRejected(f'{what}.sequence: {sequence} is not newer than the last accepted '
                           f'{last_sequence}; schedule rejected')
    if dim != robot_dim:
        raise GaitRejected(f'{what}.dim: {dim} does not match the robot (dim {robot_dim}); '
                           'schedule rejected')
    if n_vertices != robot_n:
        raise GaitRejected(f'{what}.n_vertices: {n_vertices} does not match the robot '
                           f'({robot_n} vertices); schedule rejected')
    if n_knots < 1:
        raise GaitRejected(f'{what}.n_knots: need at least one knot; schedule rejected')
    conf = np.asarray(configurations, dtype=float)
    if conf.size != n_knots * n_vertices * dim:
        raise GaitRejected(f'{what}.configurations: {conf.size} values, expected n_knots*'
                           f'n_vertices*dim = {n_knots * n_vertices * dim}; schedule rejected')
    ts = np.asarray(times, dtype=float).reshape(-1)
    if ts.size != n_knots:
        raise GaitRejected(f'{what}.times: {ts.size} values, expected n_knots = {n_knots}; '
                           'schedule rejected')
    for field, v in (('configurations', conf.reshape(-1)), ('times', ts)):
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise GaitRejected(f'{what}.{field}: component {int(bad[0])} is not finite '
                               f'({v[bad[0]]!r}); schedule rejected')
    if not math.isfinite(start):
        raise GaitRejected(f'{what}.header.stamp: not finite; schedule rejected')
    if ts[0] < 0.0:
        raise GaitRejected(f'{what}.times: first knot time {ts[0]} is negative; '
                           'schedule rejected')
    if n_knots > 1 and np.any(np.diff(ts) <= 0.0):
        k = int(np.flatnonzero(np.diff(ts) <= 0.0)[0])
        raise GaitRejected(f'{what}.times: not strictly increasing at knot {k + 1} '
                           f'({ts[k]} -> {ts[k + 1]}); schedule rejected')
    return GaitReference(name=str(name), sequence=int(sequence), start=float(start), times=ts,
                         configurations=conf.reshape(n_knots, n_vertices, dim))
