"""The greedy planner: one step at a time through the waypoints, rolling when it must (sec. 2.6).

Each step moves the horizontal centre of mass ``com_step`` towards the current waypoint by the
one-step problem of :mod:`truss_planner.greedy.step` (eqs. 2.23-2.27); a failed step is
cross-checked with SLSQP (:mod:`truss_planner.greedy.slsqp`) before it is declared infeasible.
After the step the robot settles: if the centre of mass left the support triangle it rolls
(:mod:`truss_kinematics.tipping`, sec. 2.4.3).

Notation
--------
x^j          (n, dim) vertex positions after step j
J            objective (2.28) ``||L(x^j) - L(x^{j-1})||^2`` or (2.29) ``||L(x^j) - l_N||^2``
l_N          (m,) nominal lengths of objective (2.29) (default: the robot's initial lengths)
M            mass matrix (2.21); the centre of mass is ``M x``
com_step     horizontal centre-of-mass step per solve [m]
d_move       move bound of (2.27)
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from collections.abc import Sequence

import numpy as np

from truss_kinematics.mass import mass_matrix
from truss_kinematics.model import Robot
from truss_kinematics.tipping import TippingError, settle

from ..sqp import SQPSettings
from .rows import FeasibilityRows, constraint_report
from .slsqp import slsqp_step
from .step import GreedyStep, _SupportProblem

__all__ = ['OBJECTIVES', 'GreedyRun', 'GreedyPlanner']


OBJECTIVES = ('delta_length', 'nominal_length')   # (2.28), (2.29)
_OBJ_ALIASES = {'2.28': 'delta_length', '2.29': 'nominal_length', 'delta_length': 'delta_length',
                'nominal_length': 'nominal_length'}


@dataclass
class GreedyRun:
    """A greedy run through waypoints.

    Attributes
    ----------
    configurations : list of ndarray, shape (n, dim)
        Configuration after every accepted step (after any roll); index 0 is the start.
    supports : list of tuple
        Support after every step (index 0: start).
    rolled : list of bool
        ``rolled[j]``: the robot rolled after step j (interval j-1 -> j is a step plus a roll).
    pre_roll : list of ndarray
        Configuration after step j before rolling (equal to ``configurations[j]`` when it did
        not roll).
    steps : list of GreedyStep
        Every solve (the last one is the failed one when ``success`` is False).
    rolls : list of (int, truss_kinematics.tipping.TipEvent)
    waypoints_reached : int
    success : bool
    reason : str
    """

    configurations: list = field(default_factory=list)
    supports: list = field(default_factory=list)
    rolled: list = field(default_factory=list)
    pre_roll: list = field(default_factory=list)
    steps: list = field(default_factory=list)
    rolls: list = field(default_factory=list)
    waypoints_reached: int = 0
    success: bool = False
    reason: str = ''

    @property
    def solve_times(self) -> np.ndarray:
        return np.array([s.solve_time for s in self.steps])

    def com_path(self, mass: np.ndarray) -> np.ndarray:
        """Centre of mass after every step, shape (N+1, dim)."""
        w = np.asarray(mass, dtype=float)
        w = w / w.sum()
        return np.array([w @ x for x in self.configurations])


class GreedyPlanner:
    """Greedy one-step centre-of-mass planner (sec. 2.6) for any infinitesimally rigid robot.

    Parameters
    ----------
    robot : Robot
    objective : {'delta_length', 'nominal_length', '2.28', '2.29'}
        ``delta_length``: J = ||L(x^j) - L(x^{j-1})||^2 (2.28); ``nominal_length``:
        J = ||L(x^j) - l_N||^2 (2.29).
    nominal_lengths : float or ndarray, shape (m,), optional
        l_N of (2.29); default the initial edge lengths of the robot.
    com_step : float
        Horizontal centre-of-mass step per solve [m].
    enforce_rigidity : bool, optional
        See :class:`FeasibilityRows` (default: not for complete graphs with n >= 5).
    margin : float
        The solver keeps inequality rows this far inside their limits (in each row's unit), so
        the accepted point satisfies the true limits exactly.
    settings : SQPSettings, optional
    predictor : bool
        Start the SQP from the previous step's displacement when the step continues the last
        one (same support, no roll, ``x_prev`` within 1e-6 of the last result), otherwise from
        ``x_prev`` with the free vertices translated onto the centre-of-mass row, and with the
        last solve's multipliers for the constraint curvature; a failed attempt is retried from
        ``x_prev`` cold. Off: always from ``x_prev``, cold.
    fallback : bool
        When a step fails, solve the same problem with SLSQP (:func:`slsqp_step`) before
        declaring it infeasible; such steps carry ``fallback=True`` (counted in ``fallbacks``).
    compiled : bool
        Evaluate with the compiled kernels of :mod:`truss_planner.greedy_kernels` (default) or
        with the numpy reference implementation.
    """

    def __init__(self, robot: Robot, objective: str = 'delta_length', nominal_lengths=None,
                 com_step: float = 0.02, enforce_rigidity: bool | None = None, margin: float = 1e-7,
                 settings: SQPSettings | None = None, predictor: bool = True, compiled: bool = True,
                 fallback: bool = True) -> None:
        if objective not in _OBJ_ALIASES:
            raise ValueError(f'objective must be one of {sorted(_OBJ_ALIASES)}, got {objective!r}')
        if not com_step > 0.0:
            raise ValueError(f'com_step must be positive, got {com_step}')
        self.robot = robot
        self.objective = _OBJ_ALIASES[objective]
        self.com_step = float(com_step)
        self.margin = float(margin)
        self.com_tol = 1e-7
        self.eq_tol = 1e-7
        self.predictor = bool(predictor)
        self.predictor_tol = 1e-6        # x_prev this close to the last result continues its step
        self.compiled = bool(compiled)
        self.fallback = bool(fallback)
        self.fallbacks = 0
        self.rows = FeasibilityRows(robot, enforce_rigidity)
        self.kernel_args = self.rows.kernel_args()
        self.M = mass_matrix(robot)
        self.n_horizontal = robot.n_horizontal   # centre-of-mass coordinates moved (2D vertical: x)
        self.ground = robot.has_ground           # rows G x >= 0 (2.25): 3D and 2D vertical
        d_move = robot.limits.move_max
        self.settings = settings or SQPSettings(trust_radius=2.0 * d_move, step_tol=1e-6,
                                                feas_tol=min(1e-8, 0.5 * margin), max_iter=40,
                                                kkt_tol=1e-6)
        L0 = np.linalg.norm(robot.x0[robot.edges[:, 0]] - robot.x0[robot.edges[:, 1]], axis=1)
        if nominal_lengths is None:
            self.l_N = L0
        else:
            l_N = np.broadcast_to(np.asarray(nominal_lengths, dtype=float), L0.shape).copy()
            if not np.all(np.isfinite(l_N)) or np.any(l_N <= 0.0):
                raise ValueError('nominal_lengths must be positive and finite')
            self.l_N = l_N
        self._problems: dict[tuple[int, ...], _SupportProblem] = {}
        self._last_support, self._last_key = None, None

    def reference_lengths(self, x_prev: np.ndarray) -> np.ndarray:
        """The lengths the objective pulls towards: L(x^{j-1}) for (2.28), l_N for (2.29)."""
        if self.objective == 'delta_length':
            E = self.robot.edges
            return np.linalg.norm(x_prev[E[:, 0]] - x_prev[E[:, 1]], axis=1)
        return self.l_N

    def objective_value(self, x: np.ndarray, x_prev: np.ndarray) -> float:
        """J of the planner's objective at ``x`` (2.28 or 2.29)."""
        E = self.robot.edges
        L = np.linalg.norm(x[E[:, 0]] - x[E[:, 1]], axis=1)
        r = L - self.reference_lengths(np.asarray(x_prev, dtype=float))
        return float(r @ r)

    def com(self, x: np.ndarray) -> np.ndarray:
        """Centre of mass (dim,)."""
        return (self.M @ np.asarray(x, dtype=float).reshape(-1))

    def problem(self, support) -> _SupportProblem:
        if support is self._last_support:               # fast path: the same (immutable) tuple
            return self._problems[self._last_key]
        key = tuple(int(v) for v in support)
        if key not in self._problems:
            self._problems[key] = _SupportProblem(self, key)
        if type(support) is tuple:
            self._last_support, self._last_key = support, key
        return self._problems[key]

    def step(self, x_prev: np.ndarray, support, com_target: np.ndarray) -> GreedyStep:
        """One greedy step from ``x_prev`` moving the horizontal centre of mass to ``com_target``.

        Parameters
        ----------
        x_prev : ndarray, shape (n, dim)
        support : sequence of int
            Support vertices (fixed, eq. 2.24).
        com_target : ndarray, shape (n_horizontal,) or (dim,)
            Horizontal centre of mass after the step (extra components ignored).

        Returns
        -------
        GreedyStep
        """
        x_prev = np.asarray(x_prev, dtype=float)
        if x_prev.shape != (self.robot.n, self.robot.dim) or not np.all(np.isfinite(x_prev)):
            raise ValueError(f'x_prev must be a finite ({self.robot.n}, {self.robot.dim}) array')
        target = np.asarray(com_target, dtype=float).reshape(-1)
        if target.size < self.n_horizontal or not np.all(np.isfinite(target)):
            raise ValueError(f'com_target must hold {self.n_horizontal} finite horizontal '
                             'coordinates')
        t0 = time.perf_counter()
        prob = self.problem(support)
        out = prob.solve(x_prev, target)
        if not out.success and self.fallback:
            # the SQP/OSQP solve failed (or found no feasible step): cross-check with SLSQP on the
            # same problem before reporting the step as infeasible
            alt = slsqp_step(self, x_prev, support, target)
            self.fallbacks += 1
            if alt.success:
                alt.message = (f'SLSQP fallback after SQP {out.status} ({out.message}): '
                               f'{alt.message}')
                alt.fallback = True
                prob._last = None
                out = alt
            else:
                out.message += f'; SLSQP fallback: {alt.status} ({alt.message})'
        out.solve_time = time.perf_counter() - t0
        return out

    def follow(self, waypoints: Sequence, x0: np.ndarray | None = None, support=None,
               max_steps: int | None = None, progress=None,
               stop_after_roll: bool = False) -> GreedyRun:
        """Drive the centre of mass through ``waypoints`` (horizontal points) in order.

        Each step moves the horizontal centre of mass ``com_step`` towards the current waypoint
        (less for the last step); after each step the robot settles (rolls) if the centre of mass
        left the support triangle. Stops at the first step that is not solved.

        Parameters
        ----------
        waypoints : sequence of (n_horizontal,) points
        x0 : ndarray, shape (n, dim), optional
            Start (default ``robot.x0``); must satisfy every constraint.
        support : sequence of int, optional
            Start support (default ``robot.support``).
        max_steps : int, optional
            Step budget (default: 4 x path length / com_step + 200).
        progress : callable, optional
            ``progress(step_index, run)`` after every accepted step.
        stop_after_roll : bool
            Return after the first step that ends in a roll (``run.reason`` says so,
            ``run.success`` is False unless that step reached the last waypoint): a planning
            horizon that ends where the measured state must take over.

        Returns
        -------
        GreedyRun
        """
        robot = self.robot
        dim = robot.dim
        x = np.array(robot.x0 if x0 is None else x0, dtype=float)
        support = tuple(robot.support if support is None else support)
        wps = [np.asarray(w, dtype=float).reshape(-1)[:self.n_horizontal] for w in waypoints]
        run = GreedyRun(configurations=[x.copy()], supports=[support], rolled=[False],
                        pre_roll=[x.copy()])
        rep = constraint_report(robot, x, None, support, rows=self.rows)
        if rep['max_violation'] > 0.0:
            run.reason = (f"start configuration violates the limits ({rep['worst']}: "
                          f"{rep['max_violation']:.3g})")
            return run
        c = self.com(x)[:self.n_horizontal]
        path = sum(float(np.linalg.norm(b - a)) for a, b in zip([c] + wps[:-1], wps))
        if max_steps is None:
            max_steps = int(4 * path / self.com_step) + 200
        k = 0
        for wi, w in enumerate(wps):
            while True:
                c = self.com(x)[:self.n_horizontal]
                dist = float(np.linalg.norm(w - c))
                if dist <= 1e-6:
                    break
                if k >= max_steps:
                    run.reason = f'step budget of {max_steps} exhausted before waypoint {wi}'
                    run.waypoints_reached = wi
                    return run
                target = w if dist <= self.com_step else c + (w - c) * (self.com_step / dist)
                st = self.step(x, support, target)
                run.steps.append(st)
                k += 1
                if not st.success:
                    run.reason = f'step {k} towards waypoint {wi}: {st.status} ({st.message})'
                    run.waypoints_reached = wi
                    return run
                x_pre = st.x
                rolled = False
                if dim == 3:
                    try:
                        x_new, support_new, events = settle(x_pre, support, robot.mass,
                                                            tol=1e-12, max_tips=12)
                    except TippingError as exc:
                        run.reason = f'step {k} towards waypoint {wi}: {exc}'
                        run.waypoints_reached = wi
                        return run
                    if events:
                        rolled = True
                        for ev in events:
                            run.rolls.append((len(run.configurations), ev))
                        support = support_new
                        x = x_new
                    else:
                        x = x_pre
                else:
                    x = x_pre
                run.configurations.append(x.copy())
                run.pre_roll.append(x_pre.copy())
                run.supports.append(tuple(support))
                run.rolled.append(rolled)
                if progress is not None:
                    progress(k, run)
                if rolled and stop_after_roll:
                    last = wi == len(wps) - 1 and float(
                        np.linalg.norm(w - self.com(x)[:self.n_horizontal])) <= 1e-6
                    run.waypoints_reached = wi + 1 if last else wi
                    run.success = last
                    run.reason = (f'rolled after step {k}' if not last
                                  else 'all waypoints reached')
                    return run
            run.waypoints_reached = wi + 1
        run.success = True
        run.reason = 'all waypoints reached'
        return run
