"""Greedy steps executed as a gait schedule: a planning horizon from the measured state (pure).

The greedy planner (sec. 2.6) plans whole configurations ``x^j``, feasible at every step; the
planner node can either send the agents only the centre-of-mass velocity of the next step (a task
command, sec. 4.5) or the configurations themselves. A centre-of-mass velocity leaves the shape to
the agents' own control problem, which knows nothing of where the planner was going: near a
limit its barrier rows forbid the motion the velocity equality asks for, and the collective stops
there for good (the greedy demo measured exactly that against a rigidity row). The configurations
carry the shape the planner found feasible, so the agents track them like a gait primitive
(``admm_node.gait_tracking``; a tracking *cost*, never an infeasible equality).

:func:`greedy_horizon` plans from the measured configuration through at most ``horizon`` greedy
steps, and stops after the first step that ends in a roll (after a roll the body's pose comes
from physics, so the next horizon is planned from the measured state again). The knots are the
step configurations; a rolling step contributes its pre-roll configuration (a *tip knot*) and the
rolled one, as in a gait primitive (``truss_planner.gait``: the tip interval is the rigid roll).

The planner runs on *tightened* limits (:func:`tightened_robot`): every limit moved inward by a
margin at least the agents' barrier buffer (``admm_node.control``), so the planned path stays
outside the band where the agents' barrier rows would stop it.

Notation
--------
x^j        (n, dim) configuration after greedy step j; knots X (K+1, n, dim)
horizon    largest number of greedy steps per schedule
margins    inward shift of each limit: length [m], collision [m], angle [deg], rigidity [-]
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from truss_kinematics.model import Robot

from .planner import GreedyPlanner, GreedyRun
from .rows import constraint_report

__all__ = ['PlanMargins', 'GreedyHorizon', 'default_margins', 'agent_buffers', 'scaled_margins',
           'tightened_robot', 'greedy_horizon']


@dataclass(frozen=True)
class PlanMargins:
    """How far inside each limit the greedy planner keeps its configurations.

    Attributes
    ----------
    length : float
        [m]: ``length_min + length``, ``length_max - length``.
    collision : float
        [m]: ``collision_distance + collision``.
    angle : float
        [deg]: ``angle_min_deg + angle``.
    rigidity : float
        ``rigidity_index_min + rigidity``.
    """

    length: float = 0.0
    collision: float = 0.0
    angle: float = 0.0
    rigidity: float = 0.0

    def __post_init__(self) -> None:
        for name in ('length', 'collision', 'angle', 'rigidity'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0.0):
                raise ValueError(f'planning margin {name} must be finite and >= 0, got {v}')


def default_margins(robot: Robot) -> PlanMargins:
    """The planning margins for the agents that run ``robot``: their barrier buffers plus a
    little (roller modules, ``roller_node.control_problem.ControlSettings``: length 0.005 m,
    collision 0.01 m, angle 2.5 deg, rigidity 0.0035; vertex agents,
    ``admm_node.vertex_agent.BARRIER_SETTINGS``: 0.01 m, 0.02 m, 1.0 deg, 0.0035). Used for
    greedy horizons and for ``./trussbot gaits --robot``."""
    if robot.is_isoperimetric:
        return PlanMargins(length=0.01, collision=0.02, angle=3.0, rigidity=0.005)
    return PlanMargins(length=0.015, collision=0.03, angle=1.5, rigidity=0.004)


def scaled_margins(margins: PlanMargins, factor: float) -> PlanMargins:
    """``margins`` times ``factor`` (in [0, 1]) in every family."""
    if not 0.0 <= factor <= 1.0:
        raise ValueError(f'margin factor must be in [0, 1], got {factor}')
    return PlanMargins(length=margins.length * factor, collision=margins.collision * factor,
                       angle=margins.angle * factor, rigidity=margins.rigidity * factor)


def agent_buffers(robot: Robot) -> PlanMargins:
    """The barrier buffers of the agents that run ``robot`` alone (the values quoted in
    :func:`default_margins`): the least margin a tracked plan needs, so that no barrier row stops
    it short of a knot."""
    if robot.is_isoperimetric:
        return PlanMargins(length=0.005, collision=0.01, angle=2.5, rigidity=0.0035)
    return PlanMargins(length=0.01, collision=0.02, angle=1.0, rigidity=0.0035)


def tightened_robot(robot: Robot, margins: PlanMargins) -> Robot:
    """``robot`` with every feasibility limit moved inward by ``margins``.

    Raises
    ------
    ValueError
        If the tightened length bounds cross (``length_min + m >= length_max - m``).
    """
    lim = robot.limits
    lo = lim.length_min + margins.length
    hi = lim.length_max - margins.length
    if not lo < hi:
        raise ValueError(f'planning margin length {margins.length} m leaves no length range '
                         f'inside [{lim.length_min}, {lim.length_max}] m')
    new = replace(lim, length_min=lo, length_max=hi,
                  collision_distance=lim.collision_distance + margins.collision,
                  angle_min_deg=lim.angle_min_deg + margins.angle,
                  rigidity_index_min=lim.rigidity_index_min + margins.rigidity)
    return replace(robot, limits=new)


@dataclass
class GreedyHorizon:
    """One planned horizon as gait-schedule pieces.

    Attributes
    ----------
    configurations : ndarray, shape (K+1, n, dim)
        Knot 0 is the measured start.
    support : ndarray, shape (K+1, s)
        Support of every knot (the tip knot still has the old support).
    tip_knots : list of int
        Knot ``k`` with the roll on interval ``k -> k+1``.
    supports_planned : list of tuple
        Sorted support after each tip (one roll may be several tips).
    reaches_goal : bool
        The last knot has the centre of mass on the goal.
    recovery : int
        Leading steps that only brought the measured state back outside the margins.
    relaxed : int
        0 when planned on the planner's margins, ``i`` when on ``fallbacks[i - 1]``.
    run : GreedyRun
        The greedy run behind it (its ``reason`` says why the horizon ended).
    """

    configurations: np.ndarray
    support: np.ndarray
    tip_knots: list = field(default_factory=list)
    supports_planned: list = field(default_factory=list)
    reaches_goal: bool = False
    run: GreedyRun | None = None
    recovery: int = 0
    relaxed: int = 0

    @property
    def n_steps(self) -> int:
        """Greedy steps in the horizon (recovery steps included)."""
        return self.configurations.shape[0] - 1 - len(self.tip_knots)


def _refused(x: np.ndarray, support, reason: str) -> GreedyHorizon:
    x = np.array(x, dtype=float)
    run = GreedyRun(configurations=[x], supports=[tuple(support)], rolled=[False], pre_roll=[x],
                    reason=reason)
    return GreedyHorizon(configurations=x[None], support=np.array([list(support)], dtype=int),
                         run=run)


def greedy_horizon(planner: GreedyPlanner, x: np.ndarray, support, goal: np.ndarray,
                   horizon: int, limits: Robot | None = None,
                   recovery_steps: int = 5, fallbacks: Sequence[GreedyPlanner] = ()
                   ) -> GreedyHorizon:
    """Plan up to ``horizon`` greedy steps from ``x`` towards ``goal``, ending after a roll.

    Parameters
    ----------
    planner : GreedyPlanner
        Usually built on :func:`tightened_robot`.
    x : ndarray, shape (n, dim)
        Measured configuration.
    support : sequence of int
    goal : ndarray, shape (n_horizontal,)
        Goal of the centre of mass's horizontal coordinates (``Robot.n_horizontal``).
    horizon : int
        Step budget (>= 1).
    limits : Robot, optional
        The true limits. ``x`` must satisfy them; when it violates only the planner's
        (tightened) ones (a tracking error left the measured state inside a margin), up to
        ``recovery_steps`` greedy steps with the centre of mass held where it is (the objective
        pulls the shape back towards its nominal lengths) first lead back outside the margins;
        they are the horizon's first knots. Without ``limits``, ``x`` must satisfy the planner's.
    recovery_steps : int
    fallbacks : sequence of GreedyPlanner
        Planners on smaller margins (down to the limits themselves), tried in turn when the
        recovery steps do not bring ``x`` outside ``planner``'s margins: the whole horizon is then
        planned on the first whose margins ``x`` can leave (``relaxed`` says which). Without
        them a state the tracking left in the margin band stops the collective for good.

    Returns
    -------
    GreedyHorizon
        With zero steps (one knot) when the first step fails or ``x`` violates the limits;
        ``run.reason`` then says why.
    """
    if horizon < 1:
        raise ValueError(f'horizon must be >= 1 step, got {horizon}')
    x = np.array(x, dtype=float)
    support = tuple(int(v) for v in support)
    lead: list[np.ndarray] = []
    relaxed = 0
    if limits is not None:
        rep = constraint_report(limits, x, None, support)
        if rep['max_violation'] > 0.0:
            return _refused(x, support, f"measured configuration violates the limits "
                                        f"({rep['worst']}: {rep['max_violation']:.3g})")
        first_why = None
        for i, pl in enumerate((planner, *fallbacks)):
            lead, x_out, why = _recover(pl, x, support, recovery_steps)
            if why is None:
                planner, x, relaxed = pl, x_out, i
                break
            first_why = first_why or why
        else:
            return _refused(x, support, first_why)
    run = planner.follow([goal], x0=x, support=support, max_steps=int(horizon),
                         stop_after_roll=True)
    X = lead + [run.configurations[0]]
    S = [support] * len(lead) + [tuple(run.supports[0])]
    tips: list[int] = []
    planned: list[tuple] = []
    for j in range(1, len(run.configurations)):
        if run.rolled[j]:
            X.append(run.pre_roll[j])
            S.append(tuple(run.supports[j - 1]))
            tips.append(len(X) - 1)
            # one roll may be several tips (each a TipEvent of the simulator)
            planned += [tuple(sorted(int(v) for v in ev.new_support))
                        for (i, ev) in run.rolls if i == j]
        X.append(run.configurations[j])
        S.append(tuple(run.supports[j]))
    width = max(len(s) for s in S)
    sup = np.array([list(s) + [-1] * (width - len(s)) for s in S], dtype=int)
    return GreedyHorizon(configurations=np.array(X), support=sup, tip_knots=tips,
                         supports_planned=planned, reaches_goal=bool(run.success), run=run,
                         recovery=len(lead), relaxed=relaxed)


def _recover(planner: GreedyPlanner, x: np.ndarray, support: tuple, recovery_steps: int
             ) -> tuple[list, np.ndarray, str | None]:
    """Up to ``recovery_steps`` greedy steps with the centre of mass held, until ``x`` satisfies
    ``planner``'s limits: ``(lead knots, x, None)``, or ``([], x, reason)`` when they do not."""
    lead: list[np.ndarray] = []
    for _ in range(recovery_steps + 1):
        rep = constraint_report(planner.robot, x, None, support, rows=planner.rows)
        if rep['max_violation'] <= 0.0:
            return lead, x, None
        if len(lead) == recovery_steps:
            return [], x, (f"{recovery_steps} steps did not leave the planning margin "
                           f"({rep['worst']}: {rep['max_violation']:.3g} inside)")
        st = planner.step(x, support, planner.com(x)[:planner.n_horizontal])
        if not st.success:
            return [], x, (f"no step leads out of the planning margin ({rep['worst']}: "
                           f"{rep['max_violation']:.3g} inside): {st.status} ({st.message})")
        lead.append(x)
        x = st.x
    raise AssertionError('unreachable')
