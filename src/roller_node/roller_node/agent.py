"""The computation of one roller module in one control cycle (Algorithm 1, pure: no rclpy).

Per cycle (dissertation Algorithm 1 and sec. 4.2)::

    M      <- AcquireMeasurements()                       own encoder, 2 relative positions, contact
    x_hat  <- ComputeStateEstimate(M, x_hat_prev)         consensus ADMM on eq. 4.21 (warm-started)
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

Both ADMM agents are plain :class:`admm_node.consensus.Agent` objects driven through their public
control-loop API (``warm_start``, ``fast_step``; the OSQP local step when barrier rows are active).

Notation
--------
x_hat  (n, dim) agreed shape estimate [m]; est agent vector = x_hat.reshape(-1)
x_dot  (n, dim) agreed vertex velocities [m/s]; ctrl agent vector = x_dot.reshape(-1)
s_dot  module velocity along its tube [m/s]
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from admm_node.consensus import AdmmParams, Agent
from admm_node.estimation import Anchor, relative_position_problem
from truss_kinematics.model import Robot

from .control_problem import ControlSettings, VertexCommand, control_problem, module_rate

__all__ = ['Measurement', 'AgentSettings', 'CycleResult', 'ModuleAgent']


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
    """

    est_iterations: int = 1
    ctrl_iterations: int = 6
    est: AdmmParams = AdmmParams(alpha_p=1.0, alpha_r=1.0)
    ctrl: AdmmParams = AdmmParams(alpha_p=1.0, alpha_r=1.0)
    control: ControlSettings = field(default_factory=ControlSettings)
    qp_eps: float = 1e-7
    qp_max_iter: int = 4000
    anchor_settle_cycles: int = 20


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
        Same as ``disagreement`` for the shape estimate at its last round [m].
    """

    x_hat: np.ndarray
    x_dot: np.ndarray
    s_dot: float
    disagreement: float
    primal: float
    est_disagreement: float = 0.0


def _disagreement(x: np.ndarray, X: np.ndarray) -> float:
    if X.size == 0:
        return 0.0
    return float(np.max(np.abs(X - x[None, :])))


class ModuleAgent:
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

    def begin_estimation(self, meas: Measurement) -> np.ndarray:
        """Install this cycle's estimation problem (eq. 4.21 + own anchor); returns ``x^0``."""
        dim = self.robot.dim
        if meas.contact and self.anchors_vertex:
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
        prob = relative_position_problem(self.robot.n, dim, self.vertex, meas.neighbour_vertices,
                                         meas.relative_positions, anchors)
        self.est.warm_start(prob)
        self.measurement = meas
        return self.est.x.copy()

    def estimation_step(self, X_nbrs: np.ndarray) -> np.ndarray:
        """One estimation round from the neighbours' vectors (rows in ``self.neighbours`` order)."""
        X = np.asarray(X_nbrs, dtype=float)
        self.est_disagreement = _disagreement(self.est.x, X)
        return self.est.fast_step(X).copy()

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
        return self.ctrl.x.copy()

    def control_step(self, X_nbrs: np.ndarray) -> np.ndarray:
        """One control round from the neighbours' vectors."""
        return self.ctrl.fast_step(np.asarray(X_nbrs, dtype=float)).copy()

    def finish(self, X_nbrs_final: np.ndarray) -> CycleResult:
        """End of the cycle: agreement check against the neighbours' final copies and own s_dot."""
        X = np.asarray(X_nbrs_final, dtype=float)
        x = self.ctrl.x
        dis = _disagreement(x, X)
        primal = float(np.linalg.norm(x - X.mean(axis=0))) if X.size else 0.0
        x_dot = x.reshape(self.robot.n, self.robot.dim).copy()
        s_dot = module_rate(self.robot, self.module_id, self.x_hat, x_dot)
        return CycleResult(x_hat=self.x_hat.copy(), x_dot=x_dot, s_dot=s_dot, disagreement=dis,
                           primal=primal, est_disagreement=self.est_disagreement)

    def predict(self, x_dot: np.ndarray, dt: float) -> None:
        """Warm start of the next estimation: move the estimate along the agreed ``x_dot`` for
        ``dt`` seconds (call only when the collective actually moved)."""
        self.est.x = self.est.x + dt * np.asarray(x_dot, dtype=float).reshape(-1)

    def reset_control(self) -> None:
        """Cold start of the control agent (after a hold that invalidated the warm start)."""
        self.ctrl.reset()
