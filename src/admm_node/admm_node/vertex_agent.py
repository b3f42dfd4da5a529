"""One vertex agent of a linear-actuator truss in one control cycle (Algorithm 1, pure: no rclpy).

Per cycle (dissertation Algorithm 1, sec. 4.2), for the agent at vertex ``i``::

    M      <- AcquireMeasurements()                      relative positions / lengths of its edges
    x_hat  <- ComputeStateEstimate(M, x_hat_prev)        consensus ADMM on eq. 4.21 / 4.22 (warm)
    x_dot  <- CoordinateMotion(x_hat, LocalConstraints)  consensus ADMM on eqs. 4.23-4.30 (warm)
    L_dot  <- ComputeAction(x_hat, x_dot)                L_dot_k = R_k(x_hat) x_dot, owned edges k

This is the same cycle a roller module runs (roller_node.agent), on the vertex graph: one agent
per vertex, neighbours joined by an edge. :class:`VertexAgent` exposes one method per ADMM round
and takes the neighbours' vectors as arguments, so the same object runs in-process (tests) and
inside the ROS node (:mod:`admm_node.vertex_agent_node`); :class:`VertexCycle` adapts it to the
round machine of :mod:`admm_node.rounds` for one cycle.

Agreement every cycle. Each phase's ``K_est`` / ``K_ctrl`` ADMM rounds are followed by the ``K``
rounds of finite-time exact averaging of :mod:`admm_node.finite_time` on the vertex graph (K = the
number of distinct non-zero eigenvalues of its Laplacian: 1 on the complete graph K5, 2 on the
octahedron), or by its diameter's rounds of flooding (:mod:`admm_node.flooding`) where that is
fewer: every agent ends the estimation phase with the same ``x_hat`` (the mean of the ADMM
copies), builds its control problem from it and ends the control phase with the same ``x_dot``.
The ADMM copy is then set to that mean, so the next cycle warm-starts from a consensus point with
the multipliers kept (their sum over the agents stays 0: every agent does the same rounds).

Safe scale. The mean of the control copies need not satisfy each agent's own barrier rows;
:meth:`VertexAgent.finish` returns the largest ``t`` in [0, 1] for which ``t x_dot`` keeps its
rows (:func:`admm_node.safe_scale.feasible_scale`) and its actuators under ``speed_limit``; the
verdict rounds flood the minimum and every agent applies ``t_min x_dot`` (and ``t_min L_dot``).

Residual stop. Each agent checks its own measurements against the agreed estimate (relative
positions, or lengths with distance estimation); beyond ``residual_stop`` its scale is 0, so the
collective stops in agreement until the estimate has caught up (after a tip the body has rolled
rigidly while the warm-started estimate has not) and then moves on by itself.

Latency. A measurement is sensed up to one sensor period before the cycle starts and the
cycle's motion is applied about one cycle after it starts; the shape moves meanwhile. Each
cycle's estimate therefore targets the time the motion is applied: the warm start is moved along
the last agreed motion (:meth:`VertexAgent.predict`) and each measurement is carried forward along
it from its stamp to that time (:meth:`VertexAgent.begin_estimation`), a first-order latency
compensation (as the roller modules do).

Estimation anchors (sec. 4.4, 4.6.1). Relative-position measurements are world-aligned, so one
anchored foot fixes the translation invariance of eq. 4.21. ``anchor_mode='one_foot'`` (3D
default, as the roller modules): every foot in contact holds its height (z = 0, known
physically) and exactly one foot the horizontal position -- the lowest-index vertex whose agreed
estimate is on the ground (every agent has the same estimate, so they agree on it without a
message), at its agreed estimate when it becomes the holder (the robot file's position at
start-up). Several horizontal anchors, each set from a lagging estimate at its touch-down,
contradict the measurements and the shape error grows tip after tip. ``'every_foot'``: at
start-up the minimal contact coordinates of the robot file's support at the file's shape
(:func:`admm_node.estimation.foot_anchors`); after a touch-down the height at once and every axis
after ``anchor_settle_cycles``, at the estimate then.

Support polygon. Without a gait reference (and unless a task is meant to tip the robot) the
control problem keeps the centre of mass over the feet (:mod:`admm_node.support_polygon`, rows
held by vertex 0): a centre-of-mass or teleop command stops over the support edge in agreement
instead of tipping the robot.

Gait tracking. A gait reference ``(x_ref, x_dot_ref)`` (:mod:`admm_node.vertex_commands`) becomes
the tracking velocity ``x_dot_ref + k_gait (x_ref - x_hat)`` of eq. (GT) of
:mod:`admm_node.gait_tracking`, with the agreed estimate of this cycle; each agent holds the
tracking term of its own vertex (admm_node.control).

Notation
--------
x_hat  (n, dim) agreed shape estimate [m]; estimation agent vector = x_hat.reshape(-1)
x_dot  (n*dim,) agreed vertex velocities [m/s]; control agent vector
L_dot  (k,) rates of the k edges this agent owns (``edges[e][0] == i``) [m/s]
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Optional
from collections.abc import Callable, Sequence

import numpy as np

from . import control as ctl
from . import estimation as est
from .consensus import AdmmError, AdmmParams, Agent, LocalProblem
from .agreement import AgreedPhases, spread
from .gait_tracking import ANCHOR_FOOT_HEIGHT, tracking_velocity
from .graphs import vertex_graph
from .rounds import (PHASE_CONTROL, PHASE_ESTIMATION, SYNC_LEN, CycleAbort, PhaseSpec,
                     verdict_sync)
from .safe_scale import StaleEstimateStop, feasible_scale, speed_scale
from .support_polygon import support_rows

__all__ = ['BARRIER_SETTINGS', 'VertexSettings', 'VertexResult', 'VertexAgent', 'VertexCycle']

#: Barrier margins and buffers of the collective's control problem (:class:`ControlSpec` fields).
#: The roller modules' values (roller_node.control_problem.ControlSettings documents how the demo
#: measured them: the estimate lags a shape moving towards a limit by up to about 1 deg and 0.002
#: in rigidity index with 0.01 m sensor noise), except two: the angle buffer is 1.0 deg, because
#: a K5 roll needs its tipping shape within 1.5 deg of the angle limit (its gait keeps 1.5 deg,
#: truss_planner.greedy.schedule.default_margins; with 2.5 deg the barrier stopped the collective
#: short of the tipping shape), the length buffer is 0.01 m (with 0.005 m a K5 member came
#: within 1e-5 m of length_min: the estimate's error on a length is about 5 mm), and the
#: collision buffer is 0.02 m: the distance of two skew members depends on four estimated
#: vertices, and in K5's greedy runs the agreed estimate of members 6-7's distance was off by
#: 3-5 mm cycle after cycle while the collective stood at that band; with 0.01 m (the applied
#: motion keeps half the buffer, 5 mm, on the estimate) the true shape crossed the limit by up to
#: 1.1 mm.
BARRIER_SETTINGS = dict(margin_length=0.1, margin_collision=0.1, margin_angle=8.0,
                        margin_rigidity=0.008, margin_ground=0.05, buffer_length=0.01,
                        buffer_collision=0.02, buffer_angle=1.0, buffer_rigidity=0.0035,
                        buffer_ground=0.005)


@dataclass(frozen=True)
class VertexSettings:
    """ADMM budgets, hyperparameters and safety settings of one vertex agent.

    Attributes
    ----------
    est_iterations, ctrl_iterations : int
        ADMM rounds per cycle (sec. 4.3.2) before the agreement rounds.
    est, ctrl : AdmmParams
        Hyperparameters (``iterations`` inside them is ignored; the budgets above count).
    estimation : {'relative_positions', 'distances'}
        Eq. 4.21 or eq. 4.22 (one Levenberg-Marquardt step per local update).
    agreement : bool
        End each phase with the agreement rounds (module docstring).
    agreement_method : {'auto', 'laplacian', 'flooding'}
        The finite-time exact average, flooding every copy, or whichever needs fewer rounds
        (:meth:`admm_node.agreement.AgreedPhases.init_agreement`).
    speed_limit : float
        Actuator speed limit [m/s] the common scale keeps ``|L_dot|`` under (inf: none).
    residual_stop : float
        Largest accepted difference between a measurement and the agreed estimate's [m]; beyond
        it the agent's safe scale is 0 (inf: never).
    anchor_settle_cycles : int
        After a touch-down the foot is anchored in height only for this many cycles.
    gait_gain : float
        Position gain ``k_gait`` of the gait tracking velocity [1/s].
    v_max : float
        Cap of each vertex's tracking velocity [m/s].
    foot_height_tol : float
        A vertex whose agreed height is below this [m] counts as on the ground: the one-foot
        anchor holder (``anchor_mode='one_foot'``), and with pinned feet an owned edge whose two
        ends are feet (own contact flag, the other end on the ground) is commanded exactly 0.
    anchor_mode : {'one_foot', 'every_foot'}
        Estimation anchors (module docstring); 2D robots use 'every_foot'.
    max_lead : float
        Longest time [s] a measurement is carried forward along the agreed motion.
    margin_support, buffer_support : float
        Support-polygon rows (:mod:`admm_node.support_polygon`): active within this distance of a
        support edge, aiming this far inside it [m] (the roller modules' values).
    estimate_prior : float
        Weight ``w`` of the prior on the agent's own vertex (eq. EP of
        :func:`admm_node.estimation.with_prior`; relative-position estimation only; 0: none).
    prior_gate : float
        The prior is left out of a cycle in which a measured relative position differs from the
        prediction's by more than this [m] (a tip, a slip: the prediction is wrong).
    """

    est_iterations: int = 6
    ctrl_iterations: int = 12
    est: AdmmParams = est.ESTIMATION_PARAMS
    ctrl: AdmmParams = ctl.CONTROL_PARAMS
    estimation: str = 'relative_positions'
    agreement: bool = True
    agreement_method: str = 'auto'
    speed_limit: float = math.inf
    residual_stop: float = math.inf
    anchor_settle_cycles: int = 20
    gait_gain: float = 1.0
    v_max: float = math.inf
    foot_height_tol: float = 0.02
    anchor_mode: str = 'one_foot'
    max_lead: float = 0.5
    margin_support: float = 0.15
    buffer_support: float = 0.05
    estimate_prior: float = 0.0
    prior_gate: float = 0.05

    def __post_init__(self) -> None:
        if self.estimation not in ('relative_positions', 'distances'):
            raise ValueError("estimation must be 'relative_positions' (eq. 4.21) or 'distances' "
                             f'(eq. 4.22), got {self.estimation!r}')
        for name in ('est_iterations', 'ctrl_iterations', 'anchor_settle_cycles'):
            if int(getattr(self, name)) < 0:
                raise ValueError(f'{name} must be >= 0, got {getattr(self, name)}')
        if int(self.ctrl_iterations) < 1:
            raise ValueError(f'ctrl_iterations must be >= 1, got {self.ctrl_iterations}')
        if self.anchor_mode not in ('one_foot', 'every_foot'):
            raise ValueError(f"anchor_mode must be 'one_foot' or 'every_foot', got "
                             f'{self.anchor_mode!r}')
        for name in ('speed_limit', 'residual_stop', 'v_max', 'gait_gain', 'foot_height_tol',
                     'max_lead', 'margin_support', 'buffer_support', 'estimate_prior',
                     'prior_gate'):
            v = getattr(self, name)
            if not v >= 0.0:
                raise ValueError(f'{name} must be >= 0, got {v}')


@dataclass
class VertexResult:
    """Outcome of one control cycle of one vertex agent.

    Attributes
    ----------
    x_hat : ndarray, shape (n, dim)
        Agreed shape estimate [m].
    x_dot : ndarray, shape (n*dim,)
        This agent's copy of the agreed velocities [m/s].
    L_dot : ndarray, shape (k,)
        Rates of the owned edges [m/s] (0 on frozen edges).
    disagreement : float
        ``max_j ||x_dot_i - x_dot_j||_inf`` over the neighbours' final copies [m/s].
    primal : float
        ``||x_dot_i - mean_j x_dot_j||`` at the end of the control phase [m/s].
    est_disagreement, admm_disagreement : float
        Spread of the estimation / control ADMM copies before the agreement rounds [m, m/s].
    scale : float
        Largest ``t`` in [0, 1] keeping this agent's barrier rows and speed limit.
    residual : float
        Largest difference between this agent's measurements and the agreed estimate's [m].
    stop_reason : str
        Why this agent's scale is 0 ('' otherwise).
    """

    x_hat: np.ndarray
    x_dot: np.ndarray
    L_dot: np.ndarray
    disagreement: float
    primal: float
    est_disagreement: float = 0.0
    admm_disagreement: float = 0.0
    scale: float = 1.0
    residual: float = 0.0
    stop_reason: str = ''

    def scaled(self, t: float) -> VertexResult:
        """The result with the motion scaled by ``t`` (the collective's common scale)."""
        if t >= 1.0:
            return self
        return replace(self, x_dot=self.x_dot * t, L_dot=self.L_dot * t)


class VertexAgent(AgreedPhases):
    """The estimation and control agents of the vertex ``vertex`` and its cycle bookkeeping.

    Parameters
    ----------
    robot : Robot
        A linear-actuator truss (no tubes).
    vertex : int
    spec : admm_node.control.ControlSpec
        Control problem settings (cost, feet, barrier margins and buffers).
    settings : VertexSettings
    tracking_spec : ControlSpec, optional
        Settings while a gait reference is tracked (default ``spec``).
    """

    def __init__(self, robot, vertex: int, spec: ctl.ControlSpec,
                 settings: VertexSettings = VertexSettings(),
                 tracking_spec: Optional[ctl.ControlSpec] = None) -> None:
        if robot.is_isoperimetric:
            raise ValueError(f'{robot.source}: robot {robot.name!r} is isoperimetric (run '
                             'roller modules, not vertex agents)')
        if not 0 <= int(vertex) < robot.n:
            raise ValueError(f'vertex {vertex} outside 0..{robot.n - 1} for {robot.source}')
        self.robot = robot
        self.vertex = int(vertex)
        self.graph = vertex_graph(robot)
        self.neighbours = tuple(self.graph.neighbours[self.vertex])
        self.degree = len(self.neighbours)
        self.spec = spec
        self.tracking_spec = tracking_spec or spec
        self.settings = settings
        n, dim = robot.n, robot.dim
        self.nv = n * dim
        self.owned = [k for k in range(robot.m) if robot.edge_owner(k) == self.vertex]
        self._startup_anchors = est.anchors_at(
            est.foot_anchors(robot.support, robot.x0, dim), self.vertex)
        self.x_hat = np.array(robot.x0, dtype=float)
        distances = settings.estimation == 'distances'
        self._lm = est.LMLocalSolver(max_iter=1) if distances else None
        self.est = Agent(self._estimation_problem(None, []), self.degree, settings.est,
                         x0=self.x_hat.reshape(-1), local_solver=self._lm)
        self.ctrl = Agent(self._idle_control_problem(), self.degree, settings.ctrl)
        self.anchor: Optional[np.ndarray] = None     # own foot position while in contact
        self._anchor_axes: list[int] = []
        self._anchor_settled = False
        self._contact_cycles = 0
        self._first_cycle = True
        self._stale = StaleEstimateStop(self.settings.residual_stop)   # residual and tip stop
        self.measurement: Optional[est.AgentMeasurement] = None
        self.est_disagreement = 0.0
        self.admm_disagreement = 0.0
        self.init_agreement(self.graph.neighbours, self.vertex, self.neighbours, self.nv,
                            settings.agreement, settings.agreement_method)
        self._est_k = 0
        self._ctrl_k = 0
        self._y: Optional[np.ndarray] = None
        self._x_dot_last: Optional[np.ndarray] = None  # the last applied agreed motion (n, dim)
        self.x_dot_ref: Optional[np.ndarray] = None    # tracking velocity of this cycle (n*dim,)

    # -- problems -------------------------------------------------------------------------------
    def _estimation_problem(self, meas, anchors):
        n, dim = self.robot.n, self.robot.dim
        if meas is None:
            nb, rel, lengths = [], np.zeros((0, dim)), []
        else:
            nb, rel, lengths = meas.neighbour_vertices, meas.relative_positions, meas.lengths
        if self.settings.estimation == 'distances':
            return est.distance_problem(n, dim, self.vertex, nb, lengths, anchors)
        return est.relative_position_problem(n, dim, self.vertex, nb, rel, anchors)

    def _support(self, spec: ctl.ControlSpec) -> tuple:
        # pinned feet need no support list (each foot pins its own coordinates); the minimal
        # contact rows of sec. 2.4.3 need the feet in role order
        return () if spec.feet == 'pinned' else tuple(self.robot.support)

    def _idle_control_problem(self):
        return ctl.agent_control_problem(self.spec, self.graph, self.vertex, self.robot.x0,
                                         support=self._support(self.spec), contact=False)

    def _anchors(self, meas) -> list:
        """This cycle's estimation anchors of the own vertex (module docstring)."""
        dim = self.robot.dim
        if dim == 3 and self.settings.anchor_mode == 'one_foot':
            return self._one_foot_anchors(meas)
        up = dim - 1
        if not meas.contact:
            self.anchor, self._anchor_axes, self._anchor_settled = None, [], False
            return []
        if self.anchor is None:
            self._contact_cycles = 0
            if self._first_cycle and self._startup_anchors:
                self.anchor = np.array(self.robot.x0[self.vertex], dtype=float)
                self._anchor_axes = sorted(a.axis for a in self._startup_anchors)
                self._anchor_settled = True
            else:
                self.anchor = self.x_hat[self.vertex].copy()
                self.anchor[up] = 0.0
                self._anchor_axes = [up]
                self._anchor_settled = False
        self._contact_cycles += 1
        if (not self._anchor_settled
                and self._contact_cycles > self.settings.anchor_settle_cycles):
            settled = self.est.x.reshape(self.robot.n, dim)[self.vertex]
            for a in range(dim):
                if a not in self._anchor_axes:
                    self.anchor[a] = settled[a]
            self._anchor_axes = list(range(dim))
            self._anchor_settled = True
        return [est.Anchor(self.vertex, a, float(self.anchor[a])) for a in self._anchor_axes]

    def _one_foot_anchors(self, meas) -> list:
        """Anchors of ``anchor_mode='one_foot'``: the height of every foot in contact, the
        horizontal position of the lowest-index vertex on the ground (module docstring)."""
        if not meas.contact:
            self.anchor, self._anchor_axes = None, []
            return []
        xh = self.robot.x0 if self._first_cycle else self.x_hat
        on_ground = np.flatnonzero(np.abs(xh[:, 2]) < self.settings.foot_height_tol)
        holder = len(on_ground) > 0 and int(on_ground.min()) == self.vertex
        if self.anchor is None:
            self.anchor = np.array(xh[self.vertex], dtype=float)
            self._anchor_axes = []
        self.anchor[2] = 0.0
        if holder:
            if 0 not in self._anchor_axes:             # becomes the holder: no jump
                self.anchor[:2] = xh[self.vertex, :2]
            self._anchor_axes = [0, 1, 2]
        else:
            self._anchor_axes = [2]
        return [est.Anchor(self.vertex, a, float(self.anchor[a])) for a in self._anchor_axes]

    def _carried_forward(self, meas, stamp: Optional[float], t_target: Optional[float]):
        """``meas`` carried forward from ``stamp`` to ``t_target`` along the last agreed motion:
        ``v_ij + lag (x_dot_j - x_dot_i)`` and ``L_ij + lag u_ij . (x_dot_j - x_dot_i)``."""
        if (stamp is None or t_target is None or self._x_dot_last is None
                or not len(meas.neighbour_vertices)):
            return meas
        lag = float(np.clip(t_target - stamp, 0.0, self.settings.max_lead))
        if lag <= 0.0:
            return meas
        xd = self._x_dot_last
        nb = np.asarray(meas.neighbour_vertices, dtype=int)
        dv = xd[nb] - xd[self.vertex][None, :]
        rel = np.asarray(meas.relative_positions, dtype=float)
        lengths = np.asarray(meas.lengths, dtype=float)
        u = rel / np.maximum(np.linalg.norm(rel, axis=1), 1e-12)[:, None]
        return replace(meas, relative_positions=rel + lag * dv,
                       lengths=lengths + lag * np.sum(u * dv, axis=1))

    # -- the phases -----------------------------------------------------------------------------
    def begin_estimation(self, meas: est.AgentMeasurement, stamp: Optional[float] = None,
                         t_target: Optional[float] = None) -> np.ndarray:
        """Install this cycle's estimation problem (eq. 4.21 / 4.22 + own anchors); returns
        ``x^0``. With ``stamp`` (the measurement's time) and ``t_target`` (the time the estimate
        is for, on the same clock [s]) the measurement is carried forward along the last agreed
        motion (module docstring)."""
        meas = self._carried_forward(meas, stamp, t_target)
        first = self._first_cycle
        anchors = self._anchors(meas)
        self._first_cycle = False
        prob = self._estimation_problem(meas, anchors)
        if (self.settings.estimate_prior > 0 and not first
                and self.settings.estimation == 'relative_positions'):
            x_pred = self.est.x                 # the last agreed estimate, moved by predict()
            d = self._relative_position_errors(meas, x_pred.reshape(self.robot.n, self.robot.dim))
            innovation = float(np.max(np.linalg.norm(d, axis=1))) if len(d) else 0.0
            if innovation <= self.settings.prior_gate:
                dim = self.robot.dim
                prob = est.with_prior(prob, x_pred,
                                      range(self.vertex * dim, (self.vertex + 1) * dim),
                                      self.settings.estimate_prior)
        self.est.warm_start(prob)
        self.measurement = meas
        self._est_k = 0
        self.est_disagreement = 0.0
        return self.est.x.copy()

    def estimation_step(self, X_nbrs: np.ndarray) -> np.ndarray:
        """One estimation round from the neighbours' vectors (rows in ``self.neighbours`` order)."""
        X = np.asarray(X_nbrs, dtype=float)
        K = self.settings.est_iterations
        if self._est_k < K or not self.agreement_rounds:
            self.est_disagreement = spread(self.est.x, X)
        y, s_admm = self._phase_step(self.est, self._est_k, K, X)
        if s_admm >= 0.0:
            self.est_disagreement = s_admm
        self._est_k += 1
        return y

    def begin_control(self, commands: Sequence = (), gait: Optional[tuple] = None,
                      support: bool = False) -> np.ndarray:
        """Fix ``x_hat`` from the estimate and install the control problem; returns ``x_dot^0``.

        ``commands`` are this agent's (admm_node.control NodeVelocity / ComVelocity /
        HoldCommand); ``gait`` is ``(x_ref, x_dot_ref)``, shapes (n, dim), or None; ``support``
        keeps the centre of mass over the feet (3D; rows held by vertex 0).
        """
        if self.measurement is None:
            raise RuntimeError('begin_control before begin_estimation')
        n, dim = self.robot.n, self.robot.dim
        self.x_hat = self.est.x.reshape(n, dim).copy()
        spec, ref = self.spec, None
        if gait is not None:
            spec = self.tracking_spec
            ref = tracking_velocity(gait[0], gait[1], self.x_hat, self.settings.gait_gain,
                                    self.settings.v_max,
                                    foot_height=ANCHOR_FOOT_HEIGHT).reshape(-1)
        self.x_dot_ref = ref
        prob = ctl.agent_control_problem(
            spec, self.graph, self.vertex, self.x_hat, support=self._support(spec),
            contact=bool(self.measurement.contact), commands=list(commands), x_dot_ref=ref)
        if support and dim == 3 and self.vertex == 0:
            G, h, labels = support_rows(self.x_hat, self.robot.mass, spec.gamma,
                                        self.settings.margin_support,
                                        self.settings.buffer_support,
                                        self.settings.foot_height_tol)
            if len(h):
                prob = LocalProblem(prob.nv, prob.D, prob.f, prob.A, prob.b,
                                    np.vstack([prob.G, G]), np.concatenate([prob.h, h]),
                                    list(prob.labels) + labels,
                                    h_safe=np.concatenate([prob.h_safe, h]))
        self.ctrl.warm_start(prob)
        self._ctrl_k = 0
        self.admm_disagreement = math.nan
        return self.ctrl.x.copy()

    def control_step(self, X_nbrs: np.ndarray) -> np.ndarray:
        """One control round from the neighbours' vectors."""
        X = np.asarray(X_nbrs, dtype=float)
        y, s_admm = self._phase_step(self.ctrl, self._ctrl_k, self.settings.ctrl_iterations, X)
        if s_admm >= 0.0:
            self.admm_disagreement = s_admm
        self._ctrl_k += 1
        return y

    def frozen(self) -> list[bool]:
        """Per owned edge: both ends are feet (pinned feet), so its rate is exactly 0."""
        if self.spec.feet != 'pinned' or self.measurement is None or not self.measurement.contact:
            return [False] * len(self.owned)
        up = self.robot.dim - 1
        out = []
        for k in self.owned:
            a, b = (int(v) for v in self.robot.edges[k])
            other = b if a == self.vertex else a
            out.append(bool(abs(self.x_hat[other, up]) < self.settings.foot_height_tol))
        return out

    def finish(self, X_nbrs_final: Optional[np.ndarray]) -> VertexResult:
        """End of the cycle: agreement check against the neighbours' final copies, the owned
        actuator rates and the largest safe scale of the agreed motion (module docstring)."""
        X = None if X_nbrs_final is None else np.asarray(X_nbrs_final, dtype=float)
        x = self.ctrl.x
        dis = spread(x, X)
        primal = float(np.linalg.norm(x - X.mean(axis=0))) if X is not None and X.size else 0.0
        x_dot = x.copy()
        L_dot = ctl.actuator_rates(self.x_hat, self.robot.edges, x_dot, self.owned)
        L_dot[np.array(self.frozen(), dtype=bool)] = 0.0
        pr = self.ctrl.problem
        t = speed_scale(feasible_scale(pr.G, pr.h_safe, x), L_dot, self.settings.speed_limit)
        residual = self.measurement_residual()
        contact = bool(self.measurement.contact) if self.measurement is not None else False
        stop = self._stale.check(residual, contact)
        if stop:
            t = 0.0
        admm_dis = dis if not self.agreement_rounds else self.admm_disagreement
        return VertexResult(x_hat=self.x_hat.copy(), x_dot=x_dot, L_dot=L_dot, disagreement=dis,
                            primal=primal, est_disagreement=self.est_disagreement,
                            admm_disagreement=admm_dis, scale=float(t), residual=residual,
                            stop_reason=stop)

    def measurement_residual(self) -> float:
        """Largest difference between this cycle's measurements and the agreed estimate's [m]:
        ``max |(x_hat_j - x_hat_i) - v_ij|`` (relative positions) or ``max | ||x_hat_j -
        x_hat_i|| - L_ij |`` (distance estimation); 0 without measurements."""
        m = self.measurement
        if m is None or not len(m.neighbour_vertices):
            return 0.0
        if self.settings.estimation == 'distances':
            nb = np.asarray(m.neighbour_vertices, dtype=int)
            pred = self.x_hat[nb] - self.x_hat[self.vertex][None, :]
            lengths = np.asarray(m.lengths, dtype=float)
            return float(np.max(np.abs(np.linalg.norm(pred, axis=1) - lengths)))
        return float(np.max(np.abs(self._relative_position_errors(m, self.x_hat))))

    def _relative_position_errors(self, meas, P: np.ndarray) -> np.ndarray:
        """``(p_j - p_i) - v_ij`` of the shape ``P`` (n, dim) against ``meas``; shape (k, dim)."""
        nb = np.asarray(meas.neighbour_vertices, dtype=int)
        rel = np.asarray(meas.relative_positions, dtype=float).reshape(len(nb), -1)
        return (P[nb] - P[self.vertex][None, :]) - rel


class VertexCycle:
    """One control cycle of a vertex agent in the round-agent protocol of
    :class:`admm_node.rounds.RoundMachine`: ``K_est`` estimation rounds and the agreement rounds
    (the last estimation vector is not sent: control starts right away), then ``K_ctrl`` control
    rounds and the agreement rounds, whose final ``x_dot`` is exchanged for the agreement check
    (this agent's verdict: disagreement <= ``consensus_tol``) and the safe scale.

    Parameters
    ----------
    agent : VertexAgent
    meas : admm_node.estimation.AgentMeasurement
    commands : sequence
        The commands this agent holds this cycle.
    gait : tuple of ndarray, optional
        ``(x_ref, x_dot_ref)`` of the gait schedule at this cycle.
    consensus_tol : float
        Largest accepted final disagreement with a neighbour [m/s].
    stamp, t_target : float, optional
        The measurement's time and the time the estimate is for (latency compensation).
    support : bool
        Keep the centre of mass over the feet this cycle (:meth:`VertexAgent.begin_control`).
    t_start : float, optional
        This agent's clock at the cycle start [s].
    clock : callable, optional
        ``clock() -> float``, the agent's clock [s]. With both, the verdict floods
        ``(t_start, clock() at finish)`` by their maximum (``Done.sync`` slots
        ``SYNC_T_START``, ``SYNC_T_FINISH``), from which every agent computes the same time to
        apply the cycle's commands (:func:`admm_node.rounds.apply_time`).
    flood : ndarray, optional
        Values of this agent flooded with the verdict by their maximum from slot ``SYNC_USER``
        (the measured lengths of its actuators, one slot per member, NaN where it owns none:
        :meth:`admm_node.length_reference.LengthReference.rates`).
    sync_len : int
        The collective's flooded values (:class:`admm_node.rounds.RoundMachine`).
    """

    def __init__(self, agent: VertexAgent, meas, commands: Sequence = (),
                 gait: Optional[tuple] = None, consensus_tol: float = math.inf,
                 stamp: Optional[float] = None, t_target: Optional[float] = None,
                 support: bool = False, t_start: Optional[float] = None,
                 clock: Optional[Callable[[], float]] = None, flood=None,
                 sync_len: int = SYNC_LEN) -> None:
        self.agent = agent
        self.flood = flood
        self.sync_len = int(sync_len)
        self.t_start = t_start
        self.clock = clock
        self.support = bool(support)
        self.meas = meas
        self.stamp = stamp
        self.t_target = t_target
        self.commands = tuple(commands)
        self.gait = gait
        self.consensus_tol = float(consensus_tol)
        s = agent.settings
        K = agent.agreement_rounds
        self.phases = (PhaseSpec(PHASE_ESTIMATION, s.est_iterations + K),
                       PhaseSpec(PHASE_CONTROL, s.ctrl_iterations + K, True))
        self.result: Optional[VertexResult] = None

    def begin_phase(self, phase: int) -> np.ndarray:
        try:
            if phase == PHASE_ESTIMATION:
                return self.agent.begin_estimation(self.meas, self.stamp, self.t_target)
            return self.agent.begin_control(self.commands, self.gait, self.support)
        except AdmmError as exc:
            what = 'estimation' if phase == PHASE_ESTIMATION else 'control'
            raise CycleAbort(f'{what} problem: {exc}') from None

    def step(self, phase: int, X: np.ndarray) -> np.ndarray:
        try:
            if phase == PHASE_ESTIMATION:
                return self.agent.estimation_step(X)
            return self.agent.control_step(X)
        except AdmmError as exc:
            raise CycleAbort(f'local step: {exc}') from None

    def finish(self, X_final: Optional[np.ndarray]) -> tuple:
        res = self.agent.finish(X_final)
        self.result = res
        finite = bool(np.all(np.isfinite(res.x_dot)) and np.all(np.isfinite(res.L_dot)))
        ok = finite and math.isfinite(res.disagreement) and res.disagreement <= self.consensus_tol
        if not finite:
            reason = 'non-finite agreed motion'
        elif not ok:
            reason = (f'consensus failed (disagreement {res.disagreement:.3g} > tolerance '
                      f'{self.consensus_tol:.3g})')
        else:
            reason = ''
        t_finish = self.clock() if self.clock is not None else None
        return res, ok, reason, res.scale, verdict_sync(self.t_start, t_finish, self.flood,
                                                        self.sync_len)
