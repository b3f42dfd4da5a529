"""Consistent actuator length targets for over-constrained linear-actuator trusses (pure).

A vertex agent turns the agreed motion into rates of the edges it owns, ``L_dot_k = R_k(x_hat)
x_dot`` (eq. 2.3). For a truss with more members than shape coordinates (K5: ten members, nine
coordinates; sec. 2.4.5) a rate vector is realisable only if it lies in the range of ``R`` at the
*true* shape; rates computed at the estimate ``x_hat`` miss it by ``(R(x_hat) - R(x)) x_dot``, and
the independently integrated actuator lengths ``q`` drift apart from the lengths of any shape
(a self-stress the members take up as strain, ``truss_sim.solver``): about 2 mm in 10 s of
rolling with 5 mm estimation error, until the members give.

:class:`LengthReference` keeps a *shape memory* ``x_m``, a configuration every agent computes the
same way from agreed data only (the agreed estimate, the agreed and scaled motion), and drives each
owned actuator to the member length of that configuration::

    x_m  <- Q x_m + c                       rigid alignment onto x_hat (Kabsch; tips, anchors)
    x_m  <- x_m + beta (x_hat - x_m)        low-pass towards the estimate (noise filtered)
    x_m  <- P(x_m)                          out of every barrier's buffer band (eq. MP)
    L_dot_k = R_k(x_m) x_dot + k_q (L_k(x_m) - q_k)      feedforward + length feedback
    x_m  <- x_m + x_dot T                   advance by the motion applied for one period T

The targets ``L(x_m)`` are the lengths of a real shape, so the actuators never build up an
inconsistency beyond their own tracking error; an agreed standstill (``x_dot = 0``) commands
nothing and leaves the memory as it is; the blend pulls memories that drifted apart
(an agent that missed a cycle) back together at rate ``beta`` per cycle, and keeps ``x_m`` within
the filtered estimation error of the measured shape.

The length feedback steers the *true* shape towards the memory's shape, a motion the control
barriers (built on ``x_hat`` for ``x_dot``) never see: a memory that drifts into a buffer band
(``J x_dot`` feasible on the estimate, yet the memory's own members approaching each other) takes
the robot with it. So the memory is kept out of the bands itself: ``P`` is a few Gauss-Newton
steps of the minimum-norm correction of the rows inside their band (:func:`project_out_of_bands`)::

    x_m <- x_m + J_a^T (J_a J_a^T)^-1 r_a / gamma       (eq. MP)

with ``J_a`` the gradients and ``r_a = -gamma (g + b) < 0`` the control-barrier rates
(:class:`admm_node.control.BarrierRow`) of the rows inside their band at ``x_m``. It uses the
memory and the shared limits only, so every agent's memory stays the same.

That keeps the memory safe, not the path to it: members compliant in series with their
actuators (``truss_sim.solver``) take the least-squares shape of the actuator lengths, so a
length change ``dL`` moves the shape by ``R^+ dL`` (first order; plus a rigid motion the ground
contact fixes, which no shape barrier sees) and strains the members by the rest, ``(I - R R^+)
dL``, a self-stress that moves nothing. Split so, the feedback ``f = L(x_m) - q`` is a pull
``f_r = R R^+ f`` that moves the robot by ``k_q R^+ f`` towards the memory, and a relief ``f_n =
f - f_r`` of the self-stress. When every agent knows every member's ``q`` (flooded with the
verdict, ``q_members`` of :meth:`LengthReference.rates`), each computes the same full rate
vector and the motion it will realise, and scales the pull by the largest common ``s`` in
[0, 1] that keeps every barrier row of the applied motion (``J v <= h_safe`` at ``x_hat``)::

    v(s) = R^+ (R(x_m) x_dot) + s k_q R^+ f                     realised motion (R at x_hat)
    s    = max { s in [0, 1] : J_r v(s) <= h_safe_r for every row r }            (eq. LF)
    L_dot = R(x_m) x_dot + k_q (f_n + s f_r)

The relief always runs; near a limit the pull waits while it points towards the limit, as the
agreed motion's own barrier rows would have it.

Notation
--------
x_m      (n, dim) shape memory [m];  x_hat agreed estimate;  x_dot (n*dim,) agreed motion [m/s]
q_k      measured length of owned actuator k [m]
R_k      row k of the scaled rigidity matrix (eq. 2.3); R^+ its pseudo-inverse
k_q      length feedback gain [1/s];  beta blend per cycle in [0, 1];  T cycle period [s]
f, f_r, f_n  length feedback (m,) [m], its pull (range of R) and self-stress relief parts
s        common scale of the pull in [0, 1] (eq. LF)
"""
from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from truss_kinematics.rigidity import rigidity_matrix

__all__ = ['LengthReference', 'kabsch_align', 'is_over_constrained', 'project_out_of_bands',
           'pull_scale']

#: rows_at(x) -> the barrier rows at x, shape (n, dim) (:func:`admm_node.control.barrier_rows`)
RowsAt = Callable[[np.ndarray], Sequence]


def is_over_constrained(n: int, dim: int, m: int) -> bool:
    """More members than the shape coordinates of a rigid body's complement,
    ``m > dim n - dim (dim + 1) / 2``: lengths cannot be chosen independently."""
    return m > dim * n - dim * (dim + 1) // 2


def kabsch_align(x: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``x`` moved rigidly (rotation, no reflection, and translation) onto ``target`` in the
    least-squares sense (Kabsch); shapes (n, dim)."""
    x = np.asarray(x, dtype=float)
    target = np.asarray(target, dtype=float)
    cx, ct = x.mean(axis=0), target.mean(axis=0)
    H = (x - cx).T @ (target - ct)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    D = np.eye(x.shape[1])
    D[-1, -1] = d if d != 0.0 else 1.0
    Q = Vt.T @ D @ U.T
    return (x - cx) @ Q.T + ct


def project_out_of_bands(x: np.ndarray, rows_at: RowsAt, gamma: float,
                         iterations: int = 4) -> np.ndarray:
    """``x`` moved (minimum norm, Gauss-Newton) so no barrier row is inside its buffer band
    (eq. MP in the module docstring).

    Parameters
    ----------
    x : ndarray, shape (n, dim)
    rows_at : callable
        ``rows_at(x)`` -> rows with ``J`` (n*dim,) and ``rate = -gamma (g + b)``
        (:class:`admm_node.control.BarrierRow`).
    gamma : float
        The barrier gain the rates were computed with, > 0.
    iterations : int
        Gauss-Newton steps (the rows are re-evaluated at each).

    Returns
    -------
    ndarray, shape (n, dim)
        ``x`` itself when no row is inside its band.
    """
    x = np.asarray(x, dtype=float)
    for _ in range(iterations):
        band = [r for r in rows_at(x) if r.rate < 0.0]
        if not band:
            break
        J = np.array([r.J for r in band])
        r = np.array([r.rate for r in band]) / gamma          # required change of g, < 0
        # least-squares solve of (J J^T) y = r, robust to dependent rows
        y = np.linalg.lstsq(J @ J.T, r, rcond=1e-10)[0]
        x = x + (J.T @ y).reshape(x.shape)
    return x


def pull_scale(v0: np.ndarray, v1: np.ndarray, rows: Sequence) -> float:
    """The largest ``s`` in [0, 1] with ``J v0 + s J v1 <= h_safe`` on every row (eq. LF);
    0 when ``v0`` alone breaks a row that ``v1`` does not ease.

    Parameters
    ----------
    v0, v1 : ndarray, shape (n*dim,)
        The motion without the pull and the pull's motion at ``s = 1``.
    rows : sequence
        Rows with ``J`` (n*dim,) and ``h_safe`` (:class:`admm_node.control.BarrierRow`).
    """
    s = 1.0
    for r in rows:
        a = float(np.dot(r.J, v1))
        b = float(r.h_safe) - float(np.dot(r.J, v0))
        if a > 0.0:
            s = min(s, b / a)
    return float(min(max(s, 0.0), 1.0))


class LengthReference:
    """Shape memory and owned-actuator rates of one vertex agent (module docstring).

    Parameters
    ----------
    edges : ndarray of int, shape (m, 2)
    owned : sequence of int
        Edges this agent commands.
    gain : float
        ``k_q`` [1/s], >= 0.
    blend : float
        ``beta`` in [0, 1] per cycle.
    rows_at : callable, optional
        ``rows_at(x)`` -> the barrier rows at ``x`` (:func:`project_out_of_bands`); ``None``:
        the memory is not projected.
    gamma : float
        The barrier gain of those rows.
    """

    def __init__(self, edges: np.ndarray, owned: Sequence[int], gain: float = 2.0,
                 blend: float = 0.05, rows_at: RowsAt | None = None,
                 gamma: float = 1.0) -> None:
        if not (np.isfinite(gain) and gain >= 0.0):
            raise ValueError(f'length feedback gain must be finite and >= 0, got {gain}')
        if not 0.0 <= blend <= 1.0:
            raise ValueError(f'shape memory blend must be in [0, 1], got {blend}')
        self.edges = np.asarray(edges, dtype=int)
        self.owned = np.asarray(list(owned), dtype=int)
        self.gain = float(gain)
        self.blend = float(blend)
        if rows_at is not None and not (np.isfinite(gamma) and gamma > 0.0):
            raise ValueError(f'barrier gain gamma must be finite and > 0, got {gamma}')
        self.rows_at = rows_at
        self.gamma = float(gamma)
        self.x_m: np.ndarray | None = None
        self.pull = 1.0          # the last pull scale s (eq. LF; 1 without q_members)

    def reset(self) -> None:
        """Forget the memory (the next :meth:`rates` starts from the estimate)."""
        self.x_m = None

    def _lengths(self, x: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = x[self.edges[k, 1]] - x[self.edges[k, 0]]
        L = np.linalg.norm(d, axis=1)
        return L, d / L[:, None]

    def rates(self, x_hat: np.ndarray, x_dot: np.ndarray, q_owned: np.ndarray,
              period: float, q_members: np.ndarray | None = None) -> np.ndarray:
        """Rates of the owned actuators for the motion ``x_dot`` applied for ``period`` s.

        Parameters
        ----------
        x_hat : ndarray, shape (n, dim)
            Agreed estimate of this cycle.
        x_dot : ndarray, shape (n*dim,) or (n, dim)
            Agreed motion as applied (already scaled).
        q_owned : ndarray, shape (k,)
            Measured lengths of the owned actuators [m] (NaN: no feedback for that one).
        period : float
            Time the motion is applied for [s] (the cycle period).
        q_members : ndarray, shape (m,), optional
            Measured lengths of every member (NaN: unknown), the same on every agent: the
            feedback is split into pull and relief and the pull scaled by eq. LF, on the rows
            of ``rows_at(x_hat)`` (without ``rows_at``: split, never scaled). Its finite
            entries replace ``q_owned``'s.

        Returns
        -------
        ndarray, shape (k,)
            ``L_dot`` of the owned actuators [m/s].
        """
        x_hat = np.asarray(x_hat, dtype=float)
        v = np.asarray(x_dot, dtype=float).reshape(x_hat.shape)
        if not np.any(v):
            # an agreed standstill (a hold task): no actuator moves, the memory stays. The
            # feedback would follow the estimate's noise, a motion no barrier row sees.
            return np.zeros(len(self.owned))
        if self.x_m is None or self.x_m.shape != x_hat.shape:
            xm = x_hat.copy()
        else:
            xm = kabsch_align(self.x_m, x_hat)
            xm = xm + self.blend * (x_hat - xm)
        if self.rows_at is not None:
            xm = project_out_of_bands(xm, self.rows_at, self.gamma)      # eq. MP
        k = self.owned
        q = np.asarray(q_owned, dtype=float).reshape(-1)
        if q_members is None:
            L, u = self._lengths(xm, k)
            ff = np.einsum('kd,kd->k', u, v[self.edges[k, 1]] - v[self.edges[k, 0]])   # R_k x_dot
            fb = np.where(np.isfinite(q), L - q, 0.0)
            self.x_m = xm + v * float(period)
            self.pull = 1.0
            return ff + self.gain * fb
        qm = np.asarray(q_members, dtype=float).reshape(-1)
        if qm.shape != (len(self.edges),):
            raise ValueError(f'q_members: expected {len(self.edges)} lengths, got {qm.shape}')
        qm = qm.copy()
        own = ~np.isfinite(qm[k])
        qm[k[own]] = q[own]
        every = np.arange(len(self.edges))
        L, u = self._lengths(xm, every)
        ff = np.einsum('kd,kd->k', u, v[self.edges[:, 1]] - v[self.edges[:, 0]])    # R(x_m) x_dot
        f = np.where(np.isfinite(qm), L - qm, 0.0)
        R = rigidity_matrix(x_hat, self.edges)                                      # at x_hat
        pinv = np.linalg.pinv(R, rcond=1e-10)
        theta = pinv @ f                                   # R^+ f: the pull's motion per k_q
        f_r = R @ theta
        f_n = f - f_r                                      # self-stress relief, moves nothing
        s = 1.0
        if self.rows_at is not None and self.gain > 0.0:
            s = pull_scale(pinv @ ff, self.gain * theta, self.rows_at(x_hat))        # eq. LF
        self.pull = s
        self.x_m = xm + v * float(period)
        return (ff + self.gain * (f_n + s * f_r))[k]
