"""The control cycles of a run as recorded in its bag (pure: no rclpy).

Everything the per-cycle convergence analysis (:mod:`truss_bringup.analysis.convergence`) and
the convergence benchmark (``bench/bench_convergence.py``) replay is read here, in one pass over
the bag:

- ``/truss/state``: the true state (positions, support) at every recorded step;
- ``/module_<i>/status``, ``/vertex_<i>/status`` (ModuleStatus): per agent and cycle the state,
  hold reason, end-of-cycle disagreement, the ADMM copies' spread before the agreement rounds,
  the common motion scale, the gait tracking reference ``x_dot_ref`` and the measurement residual
  (fields a bag of an older message definition lacks read as unknown: -1 / None);
- ``/module_<i>/admm`` (AdmmExchange): per cycle, phase and agent the node-clock stamp of
  iteration 0 (the agent's cycle start: it sends ``x^0`` when it starts the cycle) and the vector
  of the last exchanged iteration (float64); abort markers only count;
- ``/module_<i>/measurement``: what each module sensed (optional);
- ``/planner/task``, ``/planner/gait``, ``/module_<i>/cmd_vel``: the commands, each with its
  arrival time (the recorder's node clock, sim time).

Notation
--------
T states; n, dim vertices and dimension; nv = n * dim
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from truss_bringup.bag import BagError, bag_topics, read_messages
from truss_util import topics

__all__ = ['StatusRow', 'PhaseRecord', 'MeasurementRow', 'CycleLog', 'read_cycle_log',
           'PHASE_ESTIMATION', 'PHASE_CONTROL', 'ABORT_ITERATION']

PHASE_ESTIMATION = 0                  # AdmmExchange.PHASE_ESTIMATION
PHASE_CONTROL = 1                     # AdmmExchange.PHASE_CONTROL
PHASE_VERDICT = 2                     # the verdict rounds ([ok, scale, sync...], admm_node.rounds)
ABORT_ITERATION = 2 ** 32 - 1         # AdmmExchange.iteration of an abort marker
_TRUSS_STATE = topics.fq(topics.TRUSS_STATE)   # recorded names are fully qualified
_PLANNER_TASK = topics.fq(topics.PLANNER_TASK)
_PLANNER_GAIT = topics.fq(topics.PLANNER_GAIT)
_AGENT_RE = re.compile(r'^/(module|vertex)_(\d+)/(status|admm|measurement|cmd_vel)$')


def _sec(stamp) -> float:
    s = getattr(stamp, 'stamp', stamp)
    return float(s.sec) + 1e-9 * float(s.nanosec)


def _known(v: float) -> float:
    """ModuleStatus writes -1 for an unknown value: NaN here."""
    return float(v) if v >= 0.0 else float('nan')


@dataclass
class StatusRow:
    """One agent's ModuleStatus of one cycle (NaN / None: not reported)."""

    agent: str
    t: float                       # stamp (node clock, end of the cycle) [s]
    cycle: int
    held: bool
    reason: str
    disagreement: float            # end of the cycle [m/s]
    admm_disagreement: float       # control ADMM copies before the agreement rounds [m/s]
    estimation_disagreement: float  # estimation ADMM copies before the agreement rounds [m]
    scale: float                   # common motion scale applied
    residual: float                # measurement residual at the agreed estimate [m]
    x_dot_ref: np.ndarray | None   # (n*dim,) gait tracking reference, None: none or not recorded
    estimation_iterations: int
    control_iterations: int
    cycle_time: float              # wall [s]


@dataclass
class PhaseRecord:
    """One phase of one cycle as the agents exchanged it.

    Attributes
    ----------
    start : dict
        agent -> node-clock stamp of its iteration 0 [s].
    final : dict
        agent -> (iteration, x (nv,)) of its last exchanged iteration.
    first : dict
        agent -> its iteration-0 vector (the estimation phase: with the flooded estimate, the
        agent's packed share of eq. 4.21, :mod:`admm_node.flooded_estimate`).
    """

    start: dict = field(default_factory=dict)
    final: dict = field(default_factory=dict)
    first: dict = field(default_factory=dict)


@dataclass(frozen=True)
class MeasurementRow:
    """One ModuleMeasurement: ``relative_positions[k] = p[neighbour_vertices[k]] - p[vertex]``."""

    stamp: float
    encoder: float
    neighbour_vertices: tuple
    relative_positions: np.ndarray   # (k, dim)
    contact: bool


@dataclass
class CycleLog:
    """The recorded control cycles of one run (times in seconds of the node clock).

    Attributes
    ----------
    t, x, support : true state: (T,) times, (T, n, dim) positions, T tuples of foot vertices
    status : list of StatusRow
    phases : dict
        (phase, cycle) -> PhaseRecord (phases 0 and 1).
    aborts : dict
        (cycle, agent) -> node-clock stamp of the agent's first abort marker of that cycle (a
        cycle held from its start sends only the marker, at its start).
    has_x_dot_ref : bool
        The bag's ModuleStatus definition carries ``x_dot_ref`` (older bags: False).
    measurements : dict
        module id -> list of MeasurementRow in stamp order (empty unless read).
    tasks : list
        (arrival, fields) per /planner/task message; fields are the keyword arguments of
        :func:`roller_node.safety.validate_task` without the robot ones.
    gaits : list
        (arrival, fields) per /planner/gait message (:func:`roller_node.safety.validate_gait`).
    teleop : dict
        module id -> list of (arrival, linear (3,), angular (3,)) per cmd_vel Twist.
    """

    bag: Path
    robot_name: str = ''
    dim: int = 3
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    x: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 3)))
    support: list = field(default_factory=list)
    status: list = field(default_factory=list)
    phases: dict = field(default_factory=dict)
    aborts: dict = field(default_factory=dict)
    has_x_dot_ref: bool = False
    measurements: dict = field(default_factory=dict)
    tasks: list = field(default_factory=list)
    gaits: list = field(default_factory=list)
    teleop: dict = field(default_factory=dict)

    def cycles(self) -> list[int]:
        """Cycle numbers any agent reported a status for, ascending."""
        return sorted({s.cycle for s in self.status if s.cycle >= 0})

    def by_cycle(self) -> dict[int, list[StatusRow]]:
        """cycle -> the agents' status rows of that cycle."""
        out: dict[int, list[StatusRow]] = {}
        for s in self.status:
            out.setdefault(s.cycle, []).append(s)
        return out

    def state_at(self, t: float) -> tuple[np.ndarray, tuple] | None:
        """The true state at ``t``: positions linearly interpolated between the two recorded
        states around ``t`` (shape (n, dim)) and the support of the last state at or before it;
        None outside the recorded span."""
        if len(self.t) == 0 or not (self.t[0] <= t <= self.t[-1]):
            return None
        k = int(np.searchsorted(self.t, t, side='right')) - 1
        k = min(max(k, 0), len(self.t) - 1)
        if k + 1 < len(self.t) and self.t[k + 1] > self.t[k]:
            a = (t - self.t[k]) / (self.t[k + 1] - self.t[k])
            x = (1.0 - a) * self.x[k] + a * self.x[k + 1]
        else:
            x = self.x[k].copy()
        return x, self.support[k]


def _status_row(agent: str, m) -> StatusRow:
    ref = getattr(m, 'x_dot_ref', None)
    ref = np.asarray(ref, dtype=float) if ref is not None and len(ref) else None
    return StatusRow(
        agent=agent, t=_sec(m.header), cycle=int(m.cycle),
        held=int(m.state) == 1, reason=str(m.reason),
        disagreement=_known(float(m.disagreement)),
        admm_disagreement=_known(float(getattr(m, 'admm_disagreement', -1.0))),
        estimation_disagreement=_known(float(getattr(m, 'estimation_disagreement', -1.0))),
        scale=_known(float(getattr(m, 'scale', -1.0))),
        residual=_known(float(getattr(m, 'residual', -1.0))), x_dot_ref=ref,
        estimation_iterations=int(m.estimation_iterations),
        control_iterations=int(m.control_iterations), cycle_time=float(m.cycle_time))


def _keep_last(rec: PhaseRecord, agent: str, it: int, x: np.ndarray) -> None:
    prev = rec.final.get(agent)
    if prev is None or prev[0] <= it:
        rec.final[agent] = (it, x)


def read_cycle_log(run: str | Path, measurements: bool = True) -> CycleLog:
    """Read the control cycles of a run (a bag directory or a run folder holding ``bag/``).

    Parameters
    ----------
    run : path
    measurements : bool
        Also read every module's measurements (the benchmark replays them; the analysis does not
        need them).

    Raises
    ------
    BagError
        Not a bag, or no ``/truss/state`` in it.
    """
    run = Path(run)
    bag = run / 'bag' if (run / 'bag' / 'metadata.yaml').is_file() else run
    info = bag_topics(bag)
    log = CycleLog(bag=bag)
    leaves = ('status', 'admm', 'cmd_vel') + (('measurement',) if measurements else ())
    wanted = [tp for tp in info if tp in (_TRUSS_STATE, _PLANNER_TASK,
                                          _PLANNER_GAIT)
              or (_AGENT_RE.match(tp) and _AGENT_RE.match(tp).group(3) in leaves)]
    ts, xs, sup = [], [], []
    iterates = []      # (phase record, agent, iteration, x) of the ADMM-phase messages
    for bm in read_messages(bag, wanted):
        m, tp = bm.msg, bm.topic
        arrival = 1e-9 * bm.timestamp
        if tp == _TRUSS_STATE:
            dim = int(m.dim)
            log.dim = dim
            ts.append(_sec(m.header))
            xs.append(np.asarray(m.positions, dtype=float).reshape(-1, dim))
            sup.append(tuple(int(v) for v in m.support))
            log.robot_name = log.robot_name or str(m.robot)
        elif tp == _PLANNER_TASK:
            log.tasks.append((arrival, dict(
                kind=int(m.kind), target=int(m.target), value=[m.value.x, m.value.y, m.value.z],
                stamp=_sec(m.header), duration=float(m.duration), sequence=int(m.sequence))))
        elif tp == _PLANNER_GAIT:
            log.gaits.append((arrival, dict(
                name=str(m.name), sequence=int(m.sequence), start=_sec(m.header),
                dim=int(m.dim), n_vertices=int(m.n_vertices), n_knots=int(m.n_knots),
                configurations=list(m.configurations), times=list(m.times))))
        else:
            kind, idx, leaf = _AGENT_RE.match(tp).groups()
            agent, i = f'{kind}_{idx}', int(idx)
            if leaf == 'status':
                log.has_x_dot_ref = log.has_x_dot_ref or hasattr(m, 'x_dot_ref')
                log.status.append(_status_row(agent, m))
            elif leaf == 'admm':
                it = int(m.iteration)
                if it >= ABORT_ITERATION:
                    log.aborts.setdefault((int(m.cycle), agent), _sec(m.stamp))
                    continue
                rec = log.phases.setdefault((int(m.phase), int(m.cycle)), PhaseRecord())
                x = np.asarray(m.x, dtype=float)
                if it == 0:
                    rec.start[agent] = _sec(m.stamp)
                    if int(m.phase) == PHASE_ESTIMATION:
                        rec.first[agent] = x
                if int(m.phase) == PHASE_VERDICT:
                    _keep_last(rec, agent, it, x)
                else:
                    iterates.append((rec, agent, it, x))
            elif leaf == 'measurement':
                rel = np.array([[p.x, p.y, p.z] for p in m.relative_positions], dtype=float)
                log.measurements.setdefault(i, []).append(MeasurementRow(
                    stamp=_sec(m.header), encoder=float(m.encoder_position),
                    neighbour_vertices=tuple(int(v) for v in m.neighbour_vertices),
                    relative_positions=rel.reshape(-1, 3), contact=bool(m.contact)))
            else:
                log.teleop.setdefault(i, []).append(
                    (arrival, np.array([m.linear.x, m.linear.y, m.linear.z], dtype=float),
                     np.array([m.angular.x, m.angular.y, m.angular.z], dtype=float)))
    # an iterate is one copy of the stacked positions or velocities (n*dim values, the true
    # state's length); other lengths are the frontier copies of flooding rounds and the shares
    # of the flooded estimate (admm_node.flooding, admm_node.flooded_estimate)
    nv = xs[0].size if xs else min((len(r[3]) for r in iterates), default=0)
    for rec, agent, it, x in iterates:
        if len(x) == nv:
            _keep_last(rec, agent, it, x)
    if not xs:
        raise BagError(f'{bag}: no {_TRUSS_STATE} messages: no true state to compare with')
    order = np.argsort(np.asarray(ts), kind='stable')
    log.t = np.asarray(ts)[order]
    log.x = np.stack(xs)[order]
    log.support = [sup[k] for k in order]
    for rows in log.measurements.values():
        rows.sort(key=lambda r: r.stamp)
    for rows in log.measurements.values():
        for k, r in enumerate(rows):
            if r.relative_positions.shape[1] != log.dim:
                rows[k] = MeasurementRow(r.stamp, r.encoder, r.neighbour_vertices,
                                         r.relative_positions[:, :log.dim], r.contact)
    log.status.sort(key=lambda s: (s.cycle, s.agent, s.t))
    return log
