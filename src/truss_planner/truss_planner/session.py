"""Planner session: goals, plans and replanning for the planner node (pure: no rclpy).

Two modes (sec. 2.6 and 2.7):

- ``greedy`` with ``greedy_output='schedule'`` (default): greedy steps
  (:class:`truss_planner.greedy.GreedyPlanner`, on limits tightened by ``margins``) are planned
  from the measured state through a horizon of at most ``horizon`` steps that ends after the
  first roll (:func:`truss_planner.greedy.schedule.greedy_horizon`) and sent as a gait schedule
  (timed like the gait mode's). The horizon is done when its planned tips have happened (a tip
  onto another support drops it at once), or, without a roll, when the measured configuration
  is within ``reach_tol`` of the last knot, or in any case ``horizon_timeout`` s after the
  schedule's own duration once the measured configuration has stopped closing in on the last
  knot for as long; then the next one is planned from the measured state. A goal is
  reached when a horizon that ends on it is done.
- ``greedy`` with ``greedy_output='com_velocity'``: every tick solves one greedy step from the
  latest state towards the current goal; a feasible step becomes a centre-of-mass velocity
  command ``(target - com) / period`` for one period (task-space command, sec. 4.5), an
  infeasible one a hold with the reason. The plan is one step deep, so every tick replans from
  the measured state; a deviation of the measured centre of mass from the commanded one beyond
  ``deviation_tol`` is logged as a replan and drops the solver's predictor. The agents only
  know the velocity, not the shape the planner found feasible: near a limit their barrier rows
  can stop the collective for good (``docs/packages/truss_planner.md``).
- ``gait``: a goal is planned with A* over the triangular grid of support triangles using a stored
  gait primitive (:mod:`truss_planner.grid`, :mod:`truss_planner.gait`); the result is a gait
  schedule (knot configurations, times, supports, tip knots). Tip events advance along the
  planned supports; a tip onto a support that is not the planned one is a deviation: the plan is
  dropped, ``needs_alignment`` is set (the primitive's placement ``grid_state`` no longer matches
  the robot; ``tip_support`` is the support it rolled onto) and the next tick plans with A* from
  the triangle under the new support and returns the new schedule. The planner node first
  re-places the start pose on the measured feet and prepends a transition from the measured shape
  (:meth:`truss_planner.planner_node.PlannerNode`), as before the first plan; a session used
  alone plans with its last placement.

Goals outside the grid bounds, inside an obstacle, or (gait mode) without a collision-free path
are refused with a reason.

Notation
--------
x        (n, 3) vertex positions from the state; support the three feet
com      horizontal centre of mass (2,)
period   planner tick [s]
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from collections.abc import Sequence

import numpy as np

from truss_kinematics.model import Robot

from .greedy import GreedyPlanner
from .greedy.schedule import PlanMargins, greedy_horizon, scaled_margins, tightened_robot

def _pt(p) -> str:
    """A goal or centre of mass for the log: ``1.000, 2.000``."""
    return ', '.join(f'{float(v):.3f}' for v in p)


#: Margin factors of the fallback planners of greedy mode (see ``greedy_horizon``'s fallbacks).
RELAXED_MARGIN_FACTORS = (0.5, 0.0)

#: A greedy horizon's measured configuration closes in on its last knot when its largest vertex
#: distance to it drops by more than this [m] (the horizon timeout waits while it does).
PROGRESS_TOL = 0.01

__all__ = ['Command', 'GaitPlan', 'PlannerSession']


@dataclass
class Command:
    """What the node should broadcast after a tick.

    kind : ``'com_velocity'`` (value = velocity (3,), duration), ``'hold'`` (reason),
    ``'gait'`` (plan = :class:`GaitPlan`).
    """

    kind: str
    value: np.ndarray | None = None
    duration: float = 0.0
    reason: str = ''
    plan: GaitPlan | None = None


@dataclass
class GaitPlan:
    """A gait schedule: the primitive applied along an A* path."""

    name: str
    configurations: np.ndarray          # (K, n, 3)
    times: np.ndarray                   # (K,)
    support: np.ndarray                 # (K, 3)
    tip_knots: list
    node_correspondence: np.ndarray     # (n,)
    cost: float
    supports_planned: list = field(default_factory=list)   # support (sorted tuple) after each tip


class PlannerSession:
    """Goal queue, mode logic and replanning (see module docstring).

    Parameters
    ----------
    robot : Robot
    mode : {'greedy', 'gait'}
    bounds : (xmin, ymin, xmax, ymax)
        Region goals must lie in (the grid).
    obstacles : sequence of (xmin, ymin, xmax, ymax)
    objective, com_step : greedy settings (2.28 / 2.29, centre-of-mass step [m])
    period : float
        Tick period [s] (greedy: one step per tick; gait: seconds per knot interval).
    goal_tol : float
        A goal is reached when the centre of mass is this close [m].
    deviation_tol : float
        Deviation of the measured from the commanded centre of mass that triggers a replan [m].
    gait : GaitPrimitive, optional
        Required for ``mode='gait'``.
    timing : SpeedLimits, optional
        Time every knot interval of a schedule for these actuator limits
        (:mod:`truss_planner.retime`); None: ``period`` seconds per knot interval.
    greedy_output : {'schedule', 'com_velocity'}
        Greedy mode: send horizons as gait schedules, or one centre-of-mass velocity per tick.
    horizon : int
        Greedy schedules: largest number of greedy steps per horizon.
    margins : PlanMargins, optional
        Greedy mode: plan on the robot's limits moved inward by these (default none).
    reach_tol : float
        Greedy schedules: a horizon without a roll is done when no vertex is farther than this
        from its last knot [m].
    horizon_timeout : float
        Greedy schedules: any horizon is also done this long after the schedule's planned end
        (a planned roll that did not happen, a knot not reached) once the measured
        configuration has come no closer to the last knot (by :data:`PROGRESS_TOL`) for this
        long either [s].
    """

    def __init__(self, robot: Robot, mode: str = 'greedy',
                 bounds: Sequence[float] = (-10.0, -10.0, 10.0, 10.0),
                 obstacles: Sequence[Sequence[float]] = (), objective: str = '2.29',
                 com_step: float = 0.02,
                 period: float = 0.5, goal_tol: float = 1e-3, deviation_tol: float = 0.05,
                 gait=None, timing=None, greedy_output: str = 'schedule', horizon: int = 60,
                 margins: PlanMargins | None = None, reach_tol: float = 0.02,
                 horizon_timeout: float = 2.0) -> None:
        if mode not in ('greedy', 'gait'):
            raise ValueError(f"mode must be 'greedy' or 'gait', got {mode!r}")
        if greedy_output not in ('schedule', 'com_velocity'):
            raise ValueError("greedy_output must be 'schedule' or 'com_velocity', got "
                             f'{greedy_output!r}')
        if int(horizon) < 1:
            raise ValueError(f'horizon must be >= 1 step, got {horizon}')
        if not (reach_tol > 0.0 and horizon_timeout >= 0.0):
            raise ValueError(f'reach_tol must be > 0 and horizon_timeout >= 0, got {reach_tol}, '
                             f'{horizon_timeout}')
        b = [float(v) for v in bounds]
        if len(b) != 4 or not (b[2] > b[0] and b[3] > b[1]) or not np.all(np.isfinite(b)):
            raise ValueError('bounds must be finite (xmin, ymin, xmax, ymax) with max > min, got '
                             f'{bounds}')
        if not period > 0.0:
            raise ValueError(f'period must be positive, got {period}')
        self.robot = robot
        self.mode = mode
        self.bounds = tuple(b)
        self.obstacles = [tuple(float(v) for v in o) for o in obstacles]
        for o in self.obstacles:
            if len(o) != 4 or o[2] < o[0] or o[3] < o[1]:
                raise ValueError(f'obstacle must be (xmin, ymin, xmax, ymax), got {o}')
        self.period = float(period)
        self.timing = timing
        self.goal_tol = float(goal_tol)
        self.deviation_tol = float(deviation_tol)
        self.goals: deque = deque()
        self.log: list[str] = []
        self.x: np.ndarray | None = None
        self.support: tuple | None = None
        self.expected_com: np.ndarray | None = None
        self.replans = 0
        self.reached = 0
        w = np.asarray(robot.mass, dtype=float)
        self._w = w / w.sum()
        self._nh = robot.n_horizontal
        self.greedy_output = greedy_output
        self.horizon = int(horizon)
        self.reach_tol = float(reach_tol)
        self.horizon_timeout = float(horizon_timeout)
        self.plan: GaitPlan | None = None
        self.tips_done = 0
        self._plan_t0: float | None = None        # sim time the current greedy schedule began
        self._err_best, self._err_best_t = np.inf, 0.0   # closest to its last knot, and when
        self._plan_reaches_goal = False
        self._stuck = 0                           # horizons in a row without a forward step
        if mode == 'greedy':
            plan_robot = robot if margins is None else tightened_robot(robot, margins)
            self.greedy = GreedyPlanner(plan_robot, objective, com_step=com_step)
            # a measured state the tracking left inside the margin band is planned from on
            # smaller margins (half, then the limits themselves) rather than held for good
            self.greedy_fallbacks = [] if margins is None else [
                GreedyPlanner(tightened_robot(robot, scaled_margins(margins, f)), objective,
                              com_step=com_step) for f in RELAXED_MARGIN_FACTORS]
        else:
            if gait is None:
                raise ValueError("mode 'gait' needs a gait primitive")
            from .grid import MoveModel, TriangularGrid
            self.prim = gait
            tri = np.asarray(gait.triangles[0], dtype=float)
            self.side = float(np.linalg.norm(tri[1] - tri[0]))
            self.grid = TriangularGrid(self.side, self.bounds, self.obstacles, origin=tri[0])
            self.model = MoveModel.from_primitive(gait)
            from .gait import identity_state
            self.grid_state = identity_state(gait.x0.shape[0])
            self.plan: GaitPlan | None = None
            self.tips_done = 0
            self.current_tri = self.grid.triangle_at(tri.mean(axis=0))
            self.needs_alignment = False          # an unplanned tip: grid_state is stale
            self.tip_support: tuple | None = None  # the support of that tip (sorted)

    # -- inputs -------------------------------------------------------------------------------
    def com(self) -> np.ndarray | None:
        """Horizontal centre of mass ``(n_horizontal,)`` (2D vertical robots: x alone)."""
        return None if self.x is None else self._w @ self.x[:, :self._nh]

    def update_state(self, x: np.ndarray, support) -> None:
        """Latest configuration (n, 3) and support; checks the deviation from the last command."""
        x = np.asarray(x, dtype=float)
        if x.shape != self.robot.x0.shape or not np.all(np.isfinite(x)):
            raise ValueError(f'state must be a finite {self.robot.x0.shape} array')
        self.x = x
        self.support = tuple(int(v) for v in support)
        if self.mode == 'greedy' and self.expected_com is not None:
            dev = float(np.linalg.norm(self.com() - self.expected_com))
            if dev > self.deviation_tol:
                self._replan(f'deviation {dev:.3f} m from the commanded centre of mass')
                self.expected_com = None

    def issued(self, now: float) -> None:
        """The schedule the last :meth:`tick` returned was published at ``now`` (node clock [s]):
        its timing for ``horizon_timeout`` starts there, not at the ``now`` that tick planned
        from. A horizon can take tens of seconds of CPU to plan (the planner runs at idle
        priority beside the collective): timed from the start of planning, the 36-module robot's
        schedules were past their end when they arrived and were replanned 2-3 s later as "no
        closer" before the collective had moved on them."""
        if self.plan is not None and self._plan_t0 is not None:
            self._plan_t0 = self._err_best_t = float(now)

    def on_tip(self, new_support) -> None:
        """A tip event: the body rolled onto ``new_support``."""
        sup = tuple(sorted(int(v) for v in new_support))
        if self.mode == 'greedy':
            self.support = tuple(int(v) for v in new_support)
            self.expected_com = None            # the roll moves the centre of mass by itself
        if self.plan is None:
            return
        planned = self.plan.supports_planned
        if self.tips_done < len(planned) and planned[self.tips_done] == sup:
            self.tips_done += 1
            return
        self._replan(f'tipped onto {sup}, planned '
                     f'{planned[self.tips_done] if self.tips_done < len(planned) else "none"}')
        self.plan = None                        # the next tick plans (from the measured state)
        if self.mode == 'gait':
            if self.x is not None:
                self.current_tri = self.grid.triangle_at(
                    self.x[list(new_support), :2].mean(axis=0))
            self.needs_alignment = True
            self.tip_support = sup

    def _replan(self, why: str) -> None:
        self.replans += 1
        self.log.append(f'replan: {why}')
        if self.mode == 'greedy':
            for prob in self.greedy._problems.values():
                prob._last = None

    def refuse_reason(self, p) -> str:
        """Why goal ``p`` would be refused (empty string: acceptable)."""
        p = np.asarray(p, dtype=float).reshape(-1)
        if p.size < 2 or not np.all(np.isfinite(p[:2])):
            return f'goal {p.tolist()} is not a finite point'
        x0, y0, x1, y1 = self.bounds
        if not (x0 <= p[0] <= x1 and y0 <= p[1] <= y1):
            return f'goal ({p[0]:.3f}, {p[1]:.3f}) is outside the grid bounds {self.bounds}'
        for o in self.obstacles:
            if o[0] <= p[0] <= o[2] and o[1] <= p[1] <= o[3]:
                return f'goal ({p[0]:.3f}, {p[1]:.3f}) lies inside the obstacle {o}'
        if self.mode == 'gait':
            t = self.grid.triangle_at(p[:2])
            if not self.grid.triangle_free(t):
                return f'goal triangle {tuple(t)} is blocked by an obstacle or the bounds'
        return ''

    def add_goal(self, p) -> tuple[bool, str]:
        """Queue a goal; returns (accepted, reason). Gait mode plans it at once (A*)."""
        why = self.refuse_reason(p)
        if why:
            self.log.append(f'refused: {why}')
            return False, why
        p = np.asarray(p, dtype=float).reshape(-1)[:2].copy()
        if self.mode == 'gait':
            start = self.current_tri if self.plan is None else self._plan_end
            ok, why = self._check_path(start, p)
            if not ok:
                self.log.append(f'refused: {why}')
                return False, why
        p = p[:self._nh]                     # a 2D vertical robot moves along x alone
        self.goals.append(p)
        self.log.append(f'accepted goal ({_pt(p)})')
        return True, ''

    # -- gait mode ----------------------------------------------------------------------------
    def _check_path(self, start, p):
        from .grid import astar
        res = astar(self.grid, self.model, start, self.grid.triangle_at(p))
        if not res.found:
            return False, f'no path to ({p[0]:.3f}, {p[1]:.3f}): {res.reason}'
        return True, ''

    def _plan_gait(self, p) -> GaitPlan | None:
        from .gait import apply_primitive
        from .grid import astar
        res = astar(self.grid, self.model, self.current_tri, self.grid.triangle_at(p))
        if not res.found:
            self.log.append(f'no path: {res.reason}')
            return None
        prim = self.prim
        K = prim.n_knots
        Xs, sups, tips, planned = [], [], [], []
        state = self.grid_state
        offset = 0
        for vis in res.moves:
            cen = np.array([self.grid.centroid(t) for t in vis])
            Y, sup, state = apply_primitive(prim, state, triangles=cen)
            start = 0 if offset == 0 else 1                    # knot 0 repeats the last end knot
            Xs.append(Y[start:])
            sups.append(sup[start:])
            tips += [offset + k - start for k in prim.tip_knots]
            for k in prim.tip_knots:
                planned.append(tuple(sorted(int(v) for v in sup[k + 1])))
            offset += K - start
        if not Xs:                                            # already there
            X = self.grid_state.positions(prim.x0)[None]
            S = np.array([self.grid_state.support(prim.support[0])])
        else:
            X = np.concatenate(Xs)
            S = np.concatenate(sups)
        times = self.knot_times(X, tips)
        # end vertex i plays canonical role state.pi[i], which start vertex
        # inv(pi_start)[role] played
        corr = np.argsort(np.asarray(self.grid_state.pi))[np.asarray(state.pi)]
        self.plan = GaitPlan(name=prim.name, configurations=X, times=times, support=S,
                             tip_knots=tips,
                             node_correspondence=corr, cost=float(prim.cost) * len(res.moves),
                             supports_planned=planned)
        self.tips_done = 0
        self._plan_end = res.path[-1]
        self._pending_state = state
        self.log.append(f'gait plan: {len(res.moves)} moves to ({p[0]:.3f}, {p[1]:.3f}), '
                        f'{X.shape[0]} knots')
        return self.plan

    def knot_times(self, X: np.ndarray, tip_knots=()) -> np.ndarray:
        """Times of the knots ``X`` (shape (K+1, n, dim)): timed for :attr:`timing`
        (:func:`truss_planner.retime.knot_times`) or ``period`` per interval; shape (K+1,)."""
        if self.timing is None:
            return np.arange(np.shape(X)[0]) * self.period
        from .retime import knot_times
        return knot_times(self.robot, X, self.timing, tip_knots)

    def retimed(self, plan: GaitPlan) -> GaitPlan:
        """``plan`` with its knot times recomputed (e.g. after a transition was prepended)."""
        from dataclasses import replace as _replace
        return _replace(plan, times=self.knot_times(plan.configurations, plan.tip_knots))

    # -- the tick -----------------------------------------------------------------------------
    def tick(self, now: float | None = None) -> Command | None:
        """Decide what to broadcast now (``now``: node clock [s]; greedy schedules use it for
        ``horizon_timeout``, None: no timeout)."""
        if self.mode == 'gait':
            return self._tick_gait()
        if self.greedy_output == 'schedule':
            return self._tick_greedy_schedule(now)
        return self._tick_greedy()

    def _tick_gait(self) -> Command | None:
        if self.plan is None:
            if not self.goals:
                return None
            plan = self._plan_gait(self.goals[0])
            if plan is None:
                self.goals.popleft()
                return Command('hold', reason=self.log[-1])
            if not plan.supports_planned:                     # already on the goal triangle
                self.plan = None
                self.goals.popleft()
                self.reached += 1
                self.log.append('goal reached (already on its triangle)')
                return None
            return Command('gait', plan=plan)
        if self.tips_done >= len(self.plan.supports_planned):
            # plan executed: the robot is in the symmetric state at the end triangle
            self.grid_state = self._pending_state
            self.current_tri = self._plan_end
            self.plan = None
            if self.goals:
                self.goals.popleft()
                self.reached += 1
                self.log.append('goal reached (gait)')
        return None

    def _horizon_done(self, now: float | None) -> bool:
        plan = self.plan
        if plan.supports_planned:
            if self.tips_done >= len(plan.supports_planned):
                return True
        else:
            err = float(np.max(np.linalg.norm(self.x - plan.configurations[-1], axis=1)))
            if err <= self.reach_tol:
                return True
        # a planned roll that did not happen (the tracked centre of mass stayed a few mm inside
        # the edge), or a last knot not reached: replan from the measured state -- once the
        # collective has stopped closing in on the last knot. It follows the schedule on a clock
        # that waits while it holds or moves at a reduced common scale (roller_node's
        # CommandState.pause_gait), so a collective held in half its cycles is still on its way
        # after the planned end: replanning then drops the roll it is about to make (the
        # 36-module robot got the same horizon planned again twelve times in a row, 1.8 m from
        # its last knot each time).
        err = float(np.max(np.linalg.norm(self.x - plan.configurations[-1], axis=1)))
        if now is None or self._plan_t0 is None:
            return False
        if err < self._err_best - PROGRESS_TOL:
            self._err_best, self._err_best_t = err, now
        if now - self._plan_t0 > float(plan.times[-1]) + self.horizon_timeout and \
                now - self._err_best_t > self.horizon_timeout:
            self._replan(f'schedule {now - self._plan_t0 - float(plan.times[-1]):.1f} s past its '
                         f'end, {err:.3f} m from its last knot, no closer for '
                         f'{now - self._err_best_t:.1f} s')
            return True
        return False

    def _tick_greedy_schedule(self, now: float | None) -> Command | None:
        if self.x is None:
            return None
        if self.plan is not None:
            if not self._horizon_done(now):
                return None
            self.plan = None
            if self._plan_reaches_goal and self.goals:
                w = self.goals.popleft()
                self.reached += 1
                self.log.append(f'goal ({_pt(w)}) reached (greedy schedule)')
                return None
        if not self.goals:
            return None
        w = self.goals[0]
        c = self.com()
        if float(np.linalg.norm(w - c)) <= self.goal_tol:
            self.goals.popleft()
            self.reached += 1
            self.log.append(f'goal ({_pt(w)}) reached')
            return None
        hz = greedy_horizon(self.greedy, self.x, self.support, w, self.horizon, limits=self.robot,
                            fallbacks=self.greedy_fallbacks)
        if hz.relaxed:
            f = RELAXED_MARGIN_FACTORS[hz.relaxed - 1]
            self.log.append(f'horizon planned on margins x{f:g} (the measured state was inside '
                            'the planning margin)')
        stuck = hz.n_steps == hz.recovery                  # no step towards the goal
        self._stuck = self._stuck + 1 if stuck else 0
        if hz.n_steps == 0 or self._stuck >= 3:
            self.goals.popleft()
            self._stuck = 0
            why = (f'no feasible greedy step towards ({_pt(w)}): '
                   f'{hz.run.reason}; goal dropped')
            self.log.append(why)
            return Command('hold', reason=why)
        X = hz.configurations
        self.plan = GaitPlan(name='greedy', configurations=X,
                             times=self.knot_times(X, hz.tip_knots), support=hz.support,
                             tip_knots=list(hz.tip_knots),
                             node_correspondence=np.arange(self.robot.n),
                             cost=float(sum(st.objective for st in hz.run.steps
                                            if st.status in ('solved', 'feasible'))),
                             supports_planned=list(hz.supports_planned))
        self.tips_done = 0
        self._plan_t0 = now
        self._err_best = float(np.max(np.linalg.norm(self.x - X[-1], axis=1)))
        self._err_best_t = now
        self._plan_reaches_goal = hz.reaches_goal
        self.last_step = hz.run.steps[-1]
        self.log.append(f'greedy schedule: {hz.n_steps} steps, {len(hz.tip_knots)} rolls, '
                        f'{float(self.plan.times[-1]):.1f} s ({hz.run.reason})')
        return Command('gait', plan=self.plan)

    def _tick_greedy(self) -> Command | None:
        if self.x is None:
            return None
        if not self.goals:
            if self.expected_com is not None:
                self.expected_com = None
                return Command('hold', reason='no goal')
            return None
        c = self.com()
        w = self.goals[0]
        dist = float(np.linalg.norm(w - c))
        if dist <= self.goal_tol:
            self.goals.popleft()
            self.reached += 1
            self.log.append(f'goal ({_pt(w)}) reached')
            self.expected_com = None
            return Command('hold', reason='goal reached')
        step = self.greedy.com_step
        target = w if dist <= step else c + (w - c) * (step / dist)
        st = self.greedy.step(self.x, self.support, target)
        if not st.success:
            self.goals.popleft()
            why = (f'no feasible greedy step towards ({_pt(w)}): {st.status} '
                   f'({st.message}); goal dropped')
            self.log.append(why)
            self.expected_com = None
            return Command('hold', reason=why)
        self.expected_com = target
        v = np.zeros(3)
        v[:2] = (target - c) / self.period
        self.last_step = st
        return Command('com_velocity', value=v, duration=self.period)
