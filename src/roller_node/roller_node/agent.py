"""The computation of one roller module in one control cycle (Algorithm 1, pure: no rclpy).

Per cycle (dissertation Algorithm 1 and sec. 4.2)::

    M      <- AcquireMeasurements()                       own encoder, 2 relative positions, contact
    x_hat  <- ComputeStateEstimate(M, x_hat_prev)         eq. 4.21: flooded and solved centrally
                                                          on every module, or consensus ADMM
    x_dot  <- CoordinateMotion(x_hat, LocalConstraints)   consensus ADMM on eqs. 4.28-4.30 (warm)
    s_dot  <- ComputeAction(x_hat, x_dot)                 own roller rate along the tube (eq. 3.14)

The exchange with the neighbours is not done here: :class:`ModuleAgent` exposes one method per
ADMM round and takes the neighbours' vectors as arguments, so the same object runs in-process
(tests, benchmark) and inside the ROS node (``roller_node.roller_node``).

Estimation anchors (sec. 4.4): the lowest-id module at a vertex (one holder per vertex, as for
every shared row, admm_node.control) anchors that vertex while its contact sensor is on, at the
position it had when it touched down (the robot file's initial shape at start-up, its own
estimate afterwards, z = 0 in 3D) -- feet do not slide, and the relative-position measurements
are world-aligned, so one anchored foot fixes the translation invariance of eq. 4.21. (Two modules
at one foot anchoring it at their own, slightly different estimates after a tip would be
contradicting equalities: the estimates would never agree again.) A foot that touches down in a
tip is anchored in height (z = 0) at once but horizontally only after ``anchor_settle_cycles``,
at the estimate then: during the roll the estimate lags the true shape by centimetres, and a foot
anchored at that lagging estimate distorts the shape estimate for the whole support phase (the
demo measured 3-5 cm shape error and a 0.0013 rigidity-index error after tips that way). The pivot
feet keep their anchors through the tip, so the translation stays fixed meanwhile.

The estimate (``AgentSettings.estimate_method``). 'flooded' (the node's default): every module
packs its share of eq. 4.21 (its relative positions, carried forward as below, and the anchors
it holds; :class:`admm_node.flooded_estimate.MeasurementLayout`), floods it over the module
graph in D rounds (:class:`admm_node.flooding.Flood`, D the diameter) and solves the centralised
least squares itself from all N shares: every module then holds the centralised estimate of
this cycle's measurements, bit for bit the same, with no ADMM iterate lagging a tip and no
catch-up rounds. 'admm': the dissertation's consensus ADMM on eq. 4.21, warm-started, then the
agreement rounds (below).

Both ADMM agents are plain :class:`admm_node.consensus.Agent` objects driven through their public
control-loop API (``warm_start``, ``fast_step``; the OSQP local step when barrier rows are active).

Agreement every cycle. A few ADMM rounds leave the copies close but not equal (on the octahedron
plain ADMM needs 80-150 rounds for 1e-4 from a cold start), and modules acting on different
copies do not move as one body. With ``agreement`` on (the default), each phase ends with the
agreement rounds: K rounds of finite-time exact averaging (:mod:`admm_node.finite_time`, K = the
number of distinct non-zero eigenvalues of the module graph's Laplacian) or D rounds flooding
every copy (:mod:`admm_node.flooding`, D = the graph's diameter), whichever is fewer (3 against
4 on the octahedron, 6 against 12 on the 36-module robot): every module
ends the estimation phase with the same ``x_hat`` (the mean of the ADMM copies) and builds its
control problem from it, and ends the control phase with the same ``x_dot``. The copy is then set
to that mean, so the next cycle warm-starts ADMM from a consensus point with the multipliers
kept. ADMM decides how good the agreed vector is (its distance from the centralised optimum);
the averaging only makes it common.

Safety of the agreed motion. The mean of the control copies need not satisfy each module's own
barrier rows ``G_i x_dot <= h_i`` (each copy satisfies its own rows; ``h_i >= 0``, so holding
still always does). :meth:`ModuleAgent.finish` returns the largest ``t`` in [0, 1] for which
``t x_dot`` satisfies this module's rows and its roller speed limit; the verdict rounds flood
the minimum over the collective (:mod:`admm_node.rounds`), and every module applies
``t_min x_dot``: one common slow-down instead of a failed consensus.

Latency. A measurement is sensed up to one sensor period before the cycle starts, and the
cycle's motion is applied about one cycle after it starts; at 0.1-0.2 m/s vertex speeds the
shape moves 1-3 cm meanwhile, as much as the barrier buffers. Each cycle's estimate therefore
targets the time the motion is applied: the warm start is moved along the last applied motion
as the rollers made it (:meth:`ModuleAgent.predict` with :attr:`CycleResult.motion`, not the
agreed ``x_dot``, which the rollers realise only in part) and each measurement is carried
forward along it from its stamp to that time (:meth:`ModuleAgent.begin_estimation`), a
first-order latency compensation.

Moving only on an estimate that explains the measurements. After a tip the body has rolled
rigidly by 10-15 deg while the warm-started estimate has not (about 0.25 m off on the
octahedron), and a motion planned on that estimate carried the true shape over the angle and
rigidity limits. Each module checks its own relative-position measurements against the agreed
estimate; when a residual exceeds ``residual_stop`` its safe scale is 0 until the residual is
below half of it, and a module whose contact sensor changed (a touch-down or lift-off) sets it
to 0 for that cycle, so the collective stops in agreement until the estimate has caught up (a
few cycles) and then moves on by itself.

The safe scale judges the motion the rollers make. Each module applies only its roller rate
``s_dot`` (eq. 3.14) of the agreed ``x_dot``, and the shape moves with the edge rates of all the
rollers (eq. 2.5), which differs from ``x_dot`` as far as ADMM's agreed motion breaks the tube
lengths and is not realisable: the barrier rows and a vertex speed cap are checked on that
realised motion (:mod:`roller_node.realised`).

Notation
--------
x_hat  (n, dim) agreed shape estimate [m]; est agent vector = x_hat.reshape(-1)
x_dot  (n, dim) agreed vertex velocities [m/s]; ctrl agent vector = x_dot.reshape(-1)
s_dot  module velocity along its tube [m/s]
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from admm_node.agreement import AgreedPhases, spread
from admm_node.consensus import AdmmError, AdmmParams, Agent
from admm_node.estimation import Anchor, relative_position_problem
from admm_node.flooded_estimate import MeasurementLayout
from admm_node.flooding import Flood, flood_plan
from admm_node.rounds import CycleAbort
from admm_node.safe_scale import StaleEstimateStop, limiting_row, resume_fraction
from truss_kinematics.model import Robot

from .control_problem import (ControlSettings, VertexCommand, cached_per_robot, control_problem,
                              control_spec)
from .realised import realised_motion, vertex_speed_scale
from .safety_filter import safety_filter

__all__ = ['Measurement', 'AgentSettings', 'CycleResult', 'ModuleAgent', 'catch_up_rounds',
           'CATCH_UP_ROUNDS_D3', 'ESTIMATE_METHODS', 'measured_vertices', 'measurement_layout']

#: Values of :attr:`AgentSettings.estimate_method`.
ESTIMATE_METHODS = ('admm', 'flooded')

#: Extra estimation rounds of a catch-up cycle (after an agreed stop) on a module graph of
#: diameter 3, the octahedron's.
CATCH_UP_ROUNDS_D3 = 12


def catch_up_rounds(diameter: int) -> int:
    """Extra estimation rounds of a catch-up cycle on a module graph of this diameter:
    ``CATCH_UP_ROUNDS_D3 (D / 3)^2``, rounded (12 on the octahedron, D = 3; 48 on the 36-module
    robot, D = 6; 85 on the 72-module one, D = 8).

    An ADMM round reaches only the neighbours, and a tip changes the whole shape at once, so the
    rounds the estimate needs to follow it grow with the graph, about as a diffusion does with
    the squared distance. ``bench/bench_tracking.py`` (a 12 deg roll, the cycles until every
    module's residual is below the resume threshold): on the 36-module robot 30 cycles with 12
    catch-up rounds, 16.5 with 24, 7.5 with 36, 5.5 with 48 (1140, 825, 465, 407 rounds in all);
    on the octahedron 2.5 cycles with 12.

    Raises
    ------
    ValueError
        ``diameter`` < 1.
    """
    if int(diameter) < 1:
        raise ValueError(f'diameter must be >= 1, got {diameter}')
    return int(round(CATCH_UP_ROUNDS_D3 * (int(diameter) / 3.0) ** 2))


def measured_vertices(robot: Robot, module_id: int) -> tuple[int, ...]:
    """The vertices a module measures: the other ends of its two tube edges (behind, ahead)."""
    v = robot.modules[module_id].vertex
    out = []
    for e in robot.module_edge_ids(module_id):
        a, b = (int(u) for u in robot.edges[e])
        out.append(b if a == v else a)
    return tuple(out)


def measurement_layout(robot: Robot) -> MeasurementLayout:
    """The layout every module of ``robot`` packs its share of eq. 4.21 in (flooded estimate)."""
    return cached_per_robot(_LAYOUTS, robot, None, lambda: MeasurementLayout(
        robot.n, robot.dim, [m.vertex for m in robot.modules],
        [measured_vertices(robot, j) for j in range(robot.n_modules)]), size=16)


#: One layout per robot object (the modules of one process share it, and its solver cache).
_LAYOUTS: dict = {}


@dataclass(frozen=True)
class Measurement:
    """What the module sensed (plain values of truss_msgs/ModuleMeasurement).

    Attributes
    ----------
    stamp : float
        Sample time [s] (node clock).
    encoder : float
        Position along the tube [m].
    neighbour_vertices : tuple of int
    relative_positions : ndarray, shape (k, dim)
        ``p[neighbour] - p[vertex]`` [m], world-aligned.
    contact : bool
    """

    stamp: float
    encoder: float
    neighbour_vertices: tuple
    relative_positions: np.ndarray
    contact: bool


@dataclass(frozen=True)
class AgentSettings:
    """ADMM budgets and hyperparameters of one module.

    Attributes
    ----------
    est_iterations, ctrl_iterations : int
        Fixed ADMM rounds per cycle (sec. 4.3.2) for estimation and control.
    est, ctrl : AdmmParams
        Hyperparameters (``iterations`` inside them is ignored; the budgets above count).
    control : ControlSettings
    qp_eps, qp_max_iter : float, int
        OSQP tolerance and iteration cap of the local step when inequality rows are active
        (0: keep admm_node's defaults).
    anchor_settle_cycles : int
        After a touch-down (not at start-up) the foot is anchored in height only (3D: z = 0) for
        this many cycles, then also horizontally at the settled estimate (see module docstring).
    agreement : bool
        End each phase with the agreement rounds (module docstring).
    agreement_method : {'auto', 'laplacian', 'flooding'}
        How (:meth:`admm_node.agreement.AgreedPhases.init_agreement`): the finite-time exact
        average, flooding every copy, or whichever needs fewer rounds on the module graph.
    speed_limit : float
        Roller speed limit [m/s] the common scale keeps ``|s_dot|`` under (inf: none).
    vertex_speed_limit : float
        Vertex speed limit [m/s] the common scale keeps the realised motion under
        (:mod:`roller_node.realised`; inf: none).
    safety_filter, filter_gamma : bool, float
        Filter the agreed motion's roller rates onto every barrier row of the collective before
        the scale (:mod:`roller_node.safety_filter`), with this barrier rate [1/s].
    residual_stop : float
        Largest accepted difference between a measured relative position and the agreed
        estimate's [m] (per coordinate); beyond it the module's safe scale is 0 (inf: never).
    max_lead : float
        Longest time [s] a measurement is carried forward along the agreed motion.
    anchor_mode : {'one_foot', 'every_foot'}
        3D estimation anchors: every foot's height and one foot's horizontal position
        (:meth:`ModuleAgent._one_foot_anchor`), or every foot in every axis (horizontal axes
        after ``anchor_settle_cycles`` following a touch-down). 2D robots use 'every_foot'.
    foot_height_tol : float
        'one_foot': a vertex whose estimated height is below this [m] counts as on the ground.
    estimate_method : {'admm', 'flooded'}
        'admm': consensus ADMM on eq. 4.21 (``est_iterations`` rounds, warm-started), then the
        agreement rounds; 'flooded': every module floods its measurements and anchors and solves
        the centralised eq. 4.21 itself (:mod:`admm_node.flooded_estimate`, the module graph's
        diameter in rounds, no ADMM and no catch-up rounds).
    """

    est_iterations: int = 4
    ctrl_iterations: int = 10
    est: AdmmParams = AdmmParams(alpha_p=1.0, alpha_r=1.0)
    ctrl: AdmmParams = AdmmParams(alpha_p=1.0, alpha_r=1.0)
    control: ControlSettings = field(default_factory=ControlSettings)
    qp_eps: float = 1e-7
    qp_max_iter: int = 4000
    anchor_settle_cycles: int = 20
    agreement: bool = True
    agreement_method: str = 'auto'
    speed_limit: float = float('inf')
    vertex_speed_limit: float = float('inf')
    safety_filter: bool = False
    filter_gamma: float = 2.0
    residual_stop: float = float('inf')
    max_lead: float = 0.5
    anchor_mode: str = 'one_foot'
    foot_height_tol: float = 0.02
    estimate_method: str = 'admm'


@dataclass
class CycleResult:
    """Outcome of one control cycle of one module.

    Attributes
    ----------
    x_hat : ndarray, shape (n, dim)
    x_dot : ndarray, shape (n, dim)
        This module's copy of the agreed velocities.
    s_dot : float
        Own planned roller velocity [m/s] (0 for passive modules).
    disagreement : float
        ``max_j ||x_dot_i - x_dot_j||_inf`` over the neighbours' final copies [m/s].
    primal : float
        ``||x_dot_i - mean_j x_dot_j||`` at the end of the control phase [m/s].
    est_disagreement : float
        ``max_j ||x_hat_i - x_hat_j||_inf`` of the estimation ADMM copies before the agreement
        rounds (after them, the copies are equal) [m].
    admm_disagreement : float
        The same for the control ADMM copies before the agreement rounds [m/s] (equal to
        ``disagreement`` without agreement rounds).
    scale : float
        Largest ``t`` in [0, 1] with the realised motion of ``t x_dot`` (what the rollers make
        of it, :mod:`roller_node.realised`) inside this module's barrier rows and the vertex and
        roller speed limits
        (the collective applies the minimum over all modules, :mod:`admm_node.rounds`).
    residual : float
        Largest difference between this module's measured relative positions and the agreed
        estimate's [m].
    stop_reason : str
        Why this module's scale is 0 ('' otherwise).
    x_real : ndarray, shape (n, dim), optional
        The motion the rollers make of ``x_dot`` (:mod:`roller_node.realised`): what the shape
        does, and what the next cycle's estimate is carried forward with (None: ``x_dot``).
    limiting : str
        What sets this module's ``scale`` below 1: the label of its limiting row (e.g.
        ``'rigidity[6]'``, ``'support[3,9]'``), ``'vertex speed'`` or ``'roller speed'``; ''
        at scale 1.
    """

    x_hat: np.ndarray
    x_dot: np.ndarray
    s_dot: float
    disagreement: float
    primal: float
    est_disagreement: float = 0.0
    admm_disagreement: float = 0.0
    scale: float = 1.0
    residual: float = 0.0
    stop_reason: str = ''
    x_real: np.ndarray | None = None
    limiting: str = ''

    @property
    def motion(self) -> np.ndarray:
        """The motion the shape makes, (n, dim): ``x_real``, else ``x_dot``."""
        return self.x_dot if self.x_real is None else self.x_real

    def scaled(self, t: float) -> CycleResult:
        """The result with the motion scaled by ``t`` (the collective's common scale)."""
        if t >= 1.0:
            return self
        return replace(self, x_dot=self.x_dot * t, s_dot=self.s_dot * t,
                       x_real=None if self.x_real is None else self.x_real * t)


class ModuleAgent(AgreedPhases):
    """One module's estimation and control agents and its per-cycle bookkeeping.

    Parameters
    ----------
    robot : Robot
    module_id : int
    settings : AgentSettings
    """

    def __init__(self, robot: Robot, module_id: int,
                 settings: AgentSettings = AgentSettings()) -> None:
        if not robot.is_isoperimetric:
            raise ValueError(f'{robot.source}: robot {robot.name!r} has no tubes (not '
                             'isoperimetric)')
        if not 0 <= module_id < robot.n_modules:
            raise ValueError(f'module_id {module_id} out of range 0..{robot.n_modules - 1} '
                             f'for {robot.source}')
        self.robot = robot
        self.module_id = int(module_id)
        self.module = robot.modules[module_id]
        self.vertex = self.module.vertex
        self.neighbours: tuple[int, ...] = tuple(robot.module_neighbours(module_id))
        self.degree = len(self.neighbours)
        self.settings = settings
        n, dim = robot.n, robot.dim
        self.nv = n * dim
        self.x_hat = np.array(robot.x0, dtype=float)
        # the estimation agent starts from the robot file's shape, control from rest
        first = relative_position_problem(n, dim, self.vertex, [], np.zeros((0, dim)))
        self.est = Agent(first, self.degree, settings.est, x0=self.x_hat.reshape(-1))
        self.ctrl = Agent(self._idle_control_problem(), self.degree, self._ctrl_params(settings))
        # one anchor holder per vertex: the lowest-id module there
        self.anchors_vertex = min(robot.modules_at_vertex(self.vertex)) == self.module_id
        self.anchor: np.ndarray | None = None       # own foot position while in contact
        self._anchor_axes: list[int] = []           # the axes of ``anchor`` held this cycle
        self._contact_cycles = 0
        self._first_cycle = True
        self.measurement: Measurement | None = None
        self.est_disagreement = 0.0
        self.admm_disagreement = 0.0
        # agreement rounds (the same on every module: the graph is in the robot file)
        self.init_agreement([robot.module_neighbours(j) for j in range(robot.n_modules)],
                            self.module_id, self.neighbours, self.nv, settings.agreement,
                            settings.agreement_method)
        self._est_k = 0
        self._est_K = settings.est_iterations    # ADMM rounds of this cycle's estimation
        self._ctrl_k = 0
        self._y: np.ndarray | None = None
        self._x_dot_last: np.ndarray | None = None   # the last applied agreed motion (n, dim)
        # residual and tip stop, with hysteresis (a tip leaves the estimate off for several
        # cycles, and one cycle just under the threshold moved the shape on a stale estimate);
        # the resume threshold grows with the collective's measured coordinates (every module
        # measures the other ends of its two tube edges), since all of them must be under it
        n_values = robot.dim * sum(len(robot.module_edge_ids(j)) for j in range(robot.n_modules))
        self._stale = StaleEstimateStop(self.settings.residual_stop,
                                        resume_fraction=resume_fraction(max(n_values, 1)))
        # the flooded estimate (module docstring): every module's share, flooded in D rounds
        self._layout: MeasurementLayout | None = None
        self._mflood: Flood | None = None
        if settings.estimate_method not in ESTIMATE_METHODS:
            raise ValueError(f"estimate_method must be one of {', '.join(ESTIMATE_METHODS)}, "
                             f'got {settings.estimate_method!r}')
        if settings.estimate_method == 'flooded':
            if robot.n_modules < 2:
                raise ValueError(f'{robot.source}: a flooded estimate needs at least 2 modules')
            self._layout = measurement_layout(robot)
            plan = flood_plan([robot.module_neighbours(j) for j in range(robot.n_modules)])
            self._mflood = Flood(plan, self.module_id, self.neighbours, self._layout.m)

    # ------------------------------------------------------------------------------------------
    @staticmethod
    def _ctrl_params(settings: AgentSettings) -> AdmmParams:
        # a looser OSQP than admm_node's default (1e-9, 20000 iterations) keeps one local step
        # within a few ms when a barrier row is active; the consensus tolerance is 1e-3
        if settings.qp_eps > 0.0:
            return replace(settings.ctrl, qp_eps=settings.qp_eps, qp_max_iter=settings.qp_max_iter)
        return settings.ctrl

    def _idle_control_problem(self):
        return control_problem(self.robot, self.module_id, self.robot.x0, False, (),
                               settings=self.settings.control)

    def begin_estimation(self, meas: Measurement, t_target: float | None = None,
                         extra_iterations: int = 0) -> np.ndarray:
        """Install this cycle's estimation problem (eq. 4.21 + own anchor); returns ``x^0``.

        ``extra_iterations``: ADMM rounds this cycle runs beyond ``est_iterations`` (a catch-up
        cycle, :class:`roller_node.cycle.ModuleCycle`); every module of the cycle must use the
        same number.

        With ``t_target`` (node clock [s]) the measurement, taken at ``meas.stamp``, is carried
        forward to that time along the last agreed motion,
        ``v_vj + (t_target - stamp) (x_dot_j - x_dot_v)``: the estimate then describes the shape
        when the cycle's motion is applied (module docstring), not when it was sensed.
        """
        dim = self.robot.dim
        if t_target is not None and self._x_dot_last is not None and len(meas.neighbour_vertices):
            lag = float(np.clip(t_target - meas.stamp, 0.0, self.settings.max_lead))
            if lag > 0.0:
                xd = self._x_dot_last
                nb = list(meas.neighbour_vertices)
                rel = (np.asarray(meas.relative_positions, dtype=float)
                       + lag * (xd[nb] - xd[self.vertex][None, :]))
                meas = replace(meas, relative_positions=rel)
        if dim == 3 and self.settings.anchor_mode == 'one_foot':
            self._one_foot_anchor(meas)
        elif meas.contact and self.anchors_vertex:
            if self.anchor is None:
                self._contact_cycles = 0
                if self._first_cycle:
                    # start-up: the robot file's shape, every axis (consistent for all feet)
                    self.anchor = np.array(self.robot.x0[self.vertex], dtype=float)
                    self._anchor_axes = list(range(dim))
                else:
                    # touch-down (a tip): the estimate still lags the roll, so only the height
                    # is known now; the horizontal position is fixed once the estimate settled
                    self.anchor = self.x_hat[self.vertex].copy()
                    self._anchor_axes = []
                    if dim == 3:
                        self.anchor[2] = 0.0
                        self._anchor_axes = [2]
            self._contact_cycles += 1
            if (len(self._anchor_axes) < dim
                    and self._contact_cycles > self.settings.anchor_settle_cycles):
                settled = self.est.x.reshape(self.robot.n, dim)[self.vertex].copy()
                for a in range(dim):
                    if a not in self._anchor_axes:
                        self.anchor[a] = settled[a]
                self._anchor_axes = list(range(dim))
        else:
            self.anchor = None
            self._anchor_axes = []
        self._first_cycle = False
        anchors = [] if self.anchor is None else [Anchor(self.vertex, a, float(self.anchor[a]))
                                                  for a in self._anchor_axes]
        if extra_iterations < 0:
            raise ValueError(f'extra estimation rounds must be >= 0, got {extra_iterations}')
        self.measurement = meas
        self._est_k = 0
        self.est_disagreement = 0.0
        if self._mflood is not None:
            # flooded estimate: this cycle's share is the first message; no ADMM rounds
            self._est_K = 0
            share = self._layout.pack(self.module_id, meas.neighbour_vertices,
                                      meas.relative_positions, anchors)
            self._mflood.begin(share)
            return share
        prob = relative_position_problem(self.robot.n, dim, self.vertex, meas.neighbour_vertices,
                                         meas.relative_positions, anchors)
        self.est.warm_start(prob)
        self._est_K = self.settings.est_iterations + int(extra_iterations)
        return self.est.x.copy()

    @property
    def estimation_rounds(self) -> int:
        """Rounds of a (not catch-up) estimation phase: the flooding rounds of the flooded
        estimate, else ``est_iterations`` plus the agreement rounds."""
        if self._mflood is not None:
            return self._mflood.plan.rounds
        return self.settings.est_iterations + self.agreement_rounds

    @property
    def flooded_estimate(self) -> bool:
        """The estimate is the flooded centralised one (no catch-up rounds needed)."""
        return self._mflood is not None

    def message_lengths(self, nv: int) -> frozenset:
        """Every length an estimation or control message of this module may have."""
        out = super().message_lengths(nv)
        if self._mflood is not None:
            out = out | self._mflood.plan.lengths(self._layout.m)
        return out

    def _one_foot_anchor(self, meas: Measurement) -> None:
        """Anchors of ``anchor_mode='one_foot'`` (3D): every foot in contact holds its height
        (z = 0, known physically); exactly one foot holds the horizontal position, which only
        fixes the translation the relative measurements cannot see: the lowest-index vertex
        whose agreed estimate is on the ground (every module has the same estimate, so they
        agree on it without a message), at its agreed estimate when it becomes the holder (the
        robot file's position at start-up). One horizontal anchor cannot contradict the
        measurements; several, each set from a lagging estimate at its touch-down, did, and the
        shape error grew tip after tip."""
        if not (meas.contact and self.anchors_vertex):
            self.anchor, self._anchor_axes = None, []
            return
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

    def estimation_step(self, X_nbrs: np.ndarray) -> np.ndarray:
        """One estimation round from the neighbours' vectors (rows in ``self.neighbours`` order):
        ADMM for ``est_iterations`` rounds (plus the cycle's extra ones), then the agreement
        rounds."""
        X = np.asarray(X_nbrs, dtype=float)
        if self._mflood is not None:
            return self._flooded_step(X)
        K = self._est_K
        if self._est_k < K or not self.agreement_rounds:
            self.est_disagreement = spread(self.est.x, X)
        y, s_admm = self._phase_step(self.est, self._est_k, K, X)
        if s_admm >= 0.0:
            self.est_disagreement = s_admm
        self._est_k += 1
        return y

    def _flooded_step(self, X: np.ndarray) -> np.ndarray:
        """Round ``_est_k`` of the flooded estimate: merge the neighbours' shares; after the
        last round solve eq. 4.21 centrally (:meth:`MeasurementLayout.solve`) from the table."""
        fl = self._mflood
        j = self._est_k
        try:
            fl.merge(j, X)
            self._est_k += 1
            if j < fl.plan.rounds - 1:
                return fl.message()
            # the last agreed estimate (the same on every module; est.x is moved by each module's
            # own prediction interval): only an unanchored axis reads it
            x = self._layout.solve(fl.T, self.x_hat.reshape(-1))
        except (ValueError, AdmmError) as exc:
            raise CycleAbort(f'flooded estimate: {exc}') from None
        self.est.x = x
        return x.copy()

    def begin_control(self, commands: Sequence[VertexCommand] = (),
                      x_dot_ref: np.ndarray | None = None) -> np.ndarray:
        """Fix ``x_hat`` from the estimate and install the control problem; returns ``x_dot^0``."""
        if self.measurement is None:
            raise RuntimeError('begin_control before begin_estimation')
        self.x_hat = self.est.x.reshape(self.robot.n, self.robot.dim).copy()
        prob = control_problem(self.robot, self.module_id, self.x_hat, self.measurement.contact,
                               commands, x_dot_ref, self.settings.control)
        params = self._ctrl_params(self.settings)
        if params != self.ctrl.params:
            self.ctrl.params = params
        self.ctrl.warm_start(prob)
        self._ctrl_k = 0
        self.admm_disagreement = math.nan
        return self.ctrl.x.copy()

    def control_step(self, X_nbrs: np.ndarray) -> np.ndarray:
        """One control round from the neighbours' vectors: ADMM for ``ctrl_iterations`` rounds,
        then the agreement rounds."""
        X = np.asarray(X_nbrs, dtype=float)
        y, s_admm = self._phase_step(self.ctrl, self._ctrl_k, self.settings.ctrl_iterations, X)
        if s_admm >= 0.0:
            self.admm_disagreement = s_admm
        self._ctrl_k += 1
        return y

    def finish(self, X_nbrs_final: np.ndarray) -> CycleResult:
        """End of the cycle: agreement check against the neighbours' final copies, own s_dot and
        the largest safe scale of the agreed motion (module docstring)."""
        X = np.asarray(X_nbrs_final, dtype=float)
        x = self.ctrl.x
        dis = spread(x, X)
        primal = float(np.linalg.norm(x - X.mean(axis=0))) if X.size else 0.0
        x_dot = x.reshape(self.robot.n, self.robot.dim).copy()
        # what the rollers make of the agreed motion is what the barrier rows must judge
        real = realised_motion(self.robot, self.x_hat, x_dot, self.settings.foot_height_tol)
        rates, x_real = real.s_dot, real.x_real
        if self.settings.safety_filter:
            spec, _ = control_spec(self.robot, replace(self.settings.control,
                                                       gamma=self.settings.filter_gamma))
            try:
                f = safety_filter(self.robot, spec, self.x_hat, rates, real.feet,
                                  self.settings.speed_limit)
                rates, x_real = f.s, f.x_real
            except ValueError:                # too few feet (a tip): the scale alone
                pass
        s_dot = float(rates[self.module_id])
        pr = self.ctrl.problem
        t_rows, k = limiting_row(pr.G, pr.h_safe, x_real.reshape(-1))
        t_speed = vertex_speed_scale(x_real, self.settings.vertex_speed_limit)
        t, limiting = min(t_rows, t_speed), ''
        if t < 1.0:                          # what sets this module's scale, for its status
            n_eq = pr.A.shape[0]
            limiting = ('vertex speed' if t_speed <= t_rows else
                        str(pr.labels[n_eq + k]) if 0 <= k and n_eq + k < len(pr.labels)
                        else 'a barrier row')
        if abs(s_dot) * t > self.settings.speed_limit:
            t = self.settings.speed_limit / abs(s_dot)
            limiting = 'roller speed'
        admm_dis = dis if not self.agreement_rounds else self.admm_disagreement
        residual = self.measurement_residual()
        contact = bool(self.measurement.contact) if self.measurement is not None else False
        stop = self._stale.check(residual, contact)
        if stop:
            t = 0.0
        return CycleResult(x_hat=self.x_hat.copy(), x_dot=x_dot, s_dot=s_dot, disagreement=dis,
                           primal=primal, est_disagreement=self.est_disagreement,
                           admm_disagreement=admm_dis, scale=t, residual=residual,
                           stop_reason=stop, x_real=x_real, limiting=limiting)

    def measurement_residual(self) -> float:
        """``max |(x_hat_j - x_hat_v) - v_vj|`` over this cycle's relative-position measurements at
        the agreed estimate ``x_hat`` [m] (0 without measurements)."""
        m = self.measurement
        if m is None or not len(m.neighbour_vertices):
            return 0.0
        nb = list(m.neighbour_vertices)
        pred = self.x_hat[nb] - self.x_hat[self.vertex][None, :]
        return float(np.max(np.abs(pred - np.asarray(m.relative_positions, dtype=float))))
