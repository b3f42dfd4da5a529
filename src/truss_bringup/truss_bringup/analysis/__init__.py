"""Analyse a run from its rosbag2 bag: PNG plots and a JSON summary (``trussbot analyze RUN``).

``python -m truss_bringup.analysis RUN_FOLDER [--robot FILE] [--goal X Y] [--out DIR]``

Everything is computed from the recorded messages (never from a process's memory):

- ``/truss/state`` (truss_msgs/TrussState, the simulator's true state): centre-of-mass path,
  distance, speed in body lengths per minute of sim time, the margin to every feasibility limit of
  sec. 2.5 at every recorded state (recomputed with :func:`truss_kinematics.constraints.constraints`
  from the recorded vertex positions), tube-length conservation, support polygons;
- ``/truss/tip_events``: tips;
- ``/module_<i>/status``, ``/vertex_<i>/status`` (ModuleStatus): ADMM disagreement per control
  cycle, holds and their reasons;
- ``/module_<i>/admm`` (AdmmExchange): ADMM residual against iteration per cycle (fig. 4.4);
- ``/truss/joint_states``, ``/module_<i>/motor_cmd``: roller positions and motor commands;
- ``/planner/gait``, ``/planner/goal``: planned path and goal.

Outputs in ``RUN_FOLDER/analysis/`` (or ``--out``): ``summary.json``, ``com_path.png`` (like
fig. 2.13), ``constraints.png`` (like fig. 2.6), ``admm.png`` (like fig. 4.4), ``rollers.png``.

Margins are in physical units and positive when feasible: length [m] (``L - L_min``,
``L_max - L``), collision distance [m] (``d - d_min``), angle [deg] (``theta - theta_min``),
rigidity index (``rho - rho_min``), ground [m] (height of the lowest vertex not in contact; a foot
below the ground counts too). A violation is a margin below ``-tol``
(default 1e-6).

Body length: the largest distance between two vertices of the robot's initial shape (the
octahedron of four 3.4 m tubes: 1.60 m; the hardware's 2.14 body lengths/min at 3.6 m/min,
sec. 3.5.2, implies 1.68 m).
"""
from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from truss_util import topics
from truss_bringup.bag import BagError, bag_topics, read_messages

__all__ = ['RunData', 'load_run', 'summarize', 'margins_of', 'body_length', 'write_plots',
           'analyze_run', 'main', 'HARDWARE_BODY_LENGTHS_PER_MIN', 'MARGIN_UNITS']

HARDWARE_BODY_LENGTHS_PER_MIN = 2.14   # sec. 3.5.2 (isoperimetric octahedron, punctuated rolling)
ABORT_ITERATION = 2 ** 32 - 1          # AdmmExchange.iteration of an abort marker (roller_node)
MARGIN_UNITS = {'length_min': 'm', 'length_max': 'm', 'collision': 'm', 'angle': 'deg',
                'rigidity': '1', 'ground': 'm', 'tube_length': 'm'}
_AGENT_RE = re.compile(r'^/(module|vertex)_(\d+)/(status|admm|motor_cmd|actuator_cmd)$')


def _stamp(h: Any) -> float:
    """Seconds of a builtin_interfaces/Time (or a Header's stamp)."""
    s = getattr(h, 'stamp', h)
    return float(s.sec) + 1e-9 * float(s.nanosec)


@dataclass
class RunData:
    """Arrays extracted from one bag (times in seconds of the message stamps)."""

    bag: Path
    topics: dict[str, tuple[str, int]]
    robot_name: str = ''
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))          # (T,)
    x: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 3)))  # (T, n, dim)
    com: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))   # (T, 3)
    support: list = field(default_factory=list)                          # T tuples
    tube_lengths: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    edge_lengths: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    edges: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=int))
    tip_count: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    steps: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))   # sim step counter
    tips: list = field(default_factory=list)          # dicts: t, old, new, pivot, angle
    status: list = field(default_factory=list)        # dicts: agent, t, cycle, state, reason, ...
    admm: list = field(default_factory=list)          # tuples: agent, cycle, phase, iteration, r_p
    admm_final: dict = field(default_factory=dict)    # (phase, cycle) -> agent -> (iteration, x)
    admm_x: dict = field(default_factory=dict)        # (phase, cycle, iteration) -> agent -> x
    admm_aborts: int = 0                              # abort markers (iteration = 2^32 - 1)
    joint_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    joint_names: list = field(default_factory=list)
    joint_pos: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    motor: dict = field(default_factory=dict)         # agent -> list of (t, velocity, hold, reason)
    gaits: list = field(default_factory=list)         # dicts: name, t0, configurations (K,n,dim)
    goal: np.ndarray | None = None
    task_kinds: list = field(default_factory=list)


def load_run(run: str | Path) -> RunData:
    """Read everything the analysis needs from a bag (bag dir, or a run folder holding ``bag/``)."""
    run = Path(run)
    bag = run / 'bag' if (run / 'bag' / 'metadata.yaml').is_file() else run
    info = bag_topics(bag)
    data = RunData(bag=bag, topics={k: (v.msgtype, v.count) for k, v in sorted(info.items())})
    t, xs, coms, sup, tubes, lens, tipc, steps = [], [], [], [], [], [], [], []
    jt, jpos = [], []
    wanted = [tp for tp in info if tp in (topics.TRUSS_STATE, topics.TIP_EVENTS,
                                          topics.JOINT_STATES, topics.PLANNER_GAIT,
                                          topics.PLANNER_GOAL, topics.PLANNER_TASK)
              or _AGENT_RE.match(tp)]
    for bm in read_messages(bag, wanted):
        m, tp = bm.msg, bm.topic
        if tp == topics.TRUSS_STATE:
            dim = int(m.dim)
            pos = np.asarray(m.positions, dtype=float).reshape(-1, dim)
            if xs and pos.shape != xs[-1].shape:
                raise BagError(f'{bag}: {tp}: vertex count changed within the run')
            t.append(_stamp(m.header))
            xs.append(pos)
            c = m.center_of_mass
            coms.append([c.x, c.y, c.z])
            sup.append(tuple(int(v) for v in m.support))
            tubes.append(np.asarray(m.tube_lengths, dtype=float))
            lens.append(np.asarray(m.edge_lengths, dtype=float))
            tipc.append(int(m.tip_count))
            steps.append(int(m.step))
            if not data.robot_name:
                data.robot_name = str(m.robot)
                data.edges = np.asarray(m.edges, dtype=int).reshape(-1, 2)
        elif tp == topics.TIP_EVENTS:
            c = m.center_of_mass
            data.tips.append({'t': _stamp(m.header), 'old_support': [int(v) for v in m.old_support],
                              'new_support': [int(v) for v in m.new_support],
                              'pivot': [int(v) for v in m.pivot], 'angle': float(m.angle),
                              'center_of_mass': [c.x, c.y, c.z]})
        elif tp == topics.JOINT_STATES:
            if not data.joint_names:
                data.joint_names = list(m.name)
            if len(m.position) == len(data.joint_names):
                jt.append(_stamp(m.header))
                jpos.append(np.asarray(m.position, dtype=float))
        elif tp == topics.PLANNER_GAIT:
            k, n, dim = int(m.n_knots), int(m.n_vertices), int(m.dim)
            conf = np.asarray(m.configurations, dtype=float)
            if conf.size == k * n * dim and k > 0:
                data.gaits.append({'name': str(m.name), 't0': _stamp(m.header),
                                   'sequence': int(m.sequence),
                                   'configurations': conf.reshape(k, n, dim),
                                   'times': np.asarray(m.times, dtype=float),
                                   'support': np.asarray(m.support, dtype=int)})
        elif tp == topics.PLANNER_GOAL:
            data.goal = np.array([m.point.x, m.point.y, m.point.z])
        elif tp == topics.PLANNER_TASK:
            data.task_kinds.append(int(m.kind))
        else:
            agent_kind, idx, leaf = _AGENT_RE.match(tp).groups()
            agent = f'{agent_kind}_{idx}'
            if leaf == 'status':
                data.status.append({'agent': agent, 't': _stamp(m.header), 'cycle': int(m.cycle),
                                    'state': int(m.state), 'reason': str(m.reason),
                                    'disagreement': float(m.disagreement),
                                    'primal_residual': float(m.primal_residual),
                                    'estimation_iterations': int(m.estimation_iterations),
                                    'control_iterations': int(m.control_iterations),
                                    'cycle_time': float(m.cycle_time)})
            elif leaf == 'admm':
                key, it = (int(m.phase), int(m.cycle)), int(m.iteration)
                if it >= ABORT_ITERATION:       # abort marker of a cycle, no iterate
                    data.admm_aborts += 1
                    continue
                x = np.asarray(m.x, dtype=float)
                data.admm.append((agent, key[1], key[0], it, float(m.primal_residual)))
                data.admm_x.setdefault((key[0], key[1], it), {})[agent] = x.astype(np.float32)
                per = data.admm_final.setdefault(key, {})
                if agent not in per or per[agent][0] <= it:
                    per[agent] = (it, x)
            else:
                data.motor.setdefault(agent, []).append(
                    (_stamp(m.header), float(m.velocity), bool(m.hold), str(m.reason)))
    if xs:
        order = np.argsort(np.asarray(t), kind='stable')
        data.t = np.asarray(t)[order]
        data.x = np.stack(xs)[order]
        data.com = np.asarray(coms, dtype=float)[order]
        data.support = [sup[i] for i in order]
        data.tip_count = np.asarray(tipc)[order]
        data.steps = np.asarray(steps)[order]
        if all(len(v) == len(tubes[0]) for v in tubes):
            data.tube_lengths = np.stack(tubes)[order]
        if all(len(v) == len(lens[0]) for v in lens):
            data.edge_lengths = np.stack(lens)[order]
    if jt:
        data.joint_t = np.asarray(jt)
        data.joint_pos = np.stack(jpos)
    return data


def body_length(x0: np.ndarray) -> float:
    """Largest distance between two vertices of a configuration ``x0`` (n, dim) [m]."""
    d = x0[:, None, :] - x0[None, :, :]
    return float(np.sqrt((d * d).sum(-1)).max())


def margins_of(robot: Any, x: np.ndarray, support: Sequence[int] = ()
               ) -> dict[str, tuple[float, list]]:
    """Smallest physical margin (positive = feasible) of each limit kind at configuration ``x``.

    Parameters
    ----------
    robot : Robot
    x : ndarray, shape (n, dim)
    support : sequence of int
        Vertices in ground contact. The ground margin is the lowest height of the *other*
        vertices (feet sit at z = 0 by construction), unless a foot is below the ground, which is
        then reported (negative margin).

    Returns
    -------
    dict
        kind -> (margin, where) for length_min, length_max, collision, angle, rigidity and (3D)
        ground; ``where`` names the edges / vertices of the tightest row.
    """
    from truss_kinematics.constraints import constraints
    cs = constraints(robot, x, jacobian=False)
    out: dict[str, tuple[float, list]] = {}
    margin = np.where(cs.kind == 'length_max', cs.limit - cs.value, cs.value - cs.limit)
    feet = {int(v) for v in support}
    for kind in dict.fromkeys(cs.kind.tolist()):
        rows = np.nonzero(cs.kind == kind)[0]
        if kind == 'ground' and feet:
            free = [r for r in rows if cs.where[r][0] not in feet]
            below = [r for r in rows if margin[r] < 0.0]
            rows = np.asarray(free + below if free else rows)
        r = rows[np.argmin(margin[rows])]
        out[str(kind)] = (float(margin[r]), [int(v) for v in cs.where[r]])
    return out


def _tube_edge_sums(robot: Any, edge_lengths: np.ndarray) -> np.ndarray:
    """(T, n_tubes) sum of each tube's recorded edge lengths."""
    return np.stack([edge_lengths[:, list(tube.edge_ids)].sum(axis=1) for tube in robot.tubes],
                    axis=1)


def _neighbour_pairs(robot: Any) -> list[tuple[str, str]]:
    """Agent name pairs that are physical neighbours (the ADMM communication graph)."""
    pairs: list[tuple[str, str]] = []
    if robot.modules:
        for mod in robot.modules:
            for nb in robot.module_neighbours(mod.id):
                if nb > mod.id:
                    pairs.append((f'module_{mod.id}', f'module_{nb}'))
    else:
        for i, j in robot.edges:
            pairs.append((f'vertex_{int(i)}', f'vertex_{int(j)}'))
    return pairs


def _max_pair_diff(per: dict, pairs: list[tuple[str, str]], get=lambda v: v) -> float | None:
    worst = None
    for a, b in pairs:
        if a in per and b in per:
            xa, xb = get(per[a]), get(per[b])
            if xa.shape == xb.shape and xa.size:
                d = float(np.max(np.abs(xa - xb)))
                worst = d if worst is None else max(worst, d)
    return worst


def _exchange_disagreement(data: RunData, robot: Any, phase: int = 1) -> np.ndarray:
    """Per cycle (ascending): max over neighbouring agents of ``||x_i - x_j||_inf`` at the final
    exchanged iteration of ``phase``, from the recorded AdmmExchange messages."""
    pairs = _neighbour_pairs(robot)
    out = []
    for key in sorted(k for k in data.admm_final if k[0] == phase):
        worst = _max_pair_diff(data.admm_final[key], pairs, get=lambda v: v[1])
        if worst is not None:
            out.append(worst)
    return np.asarray(out)


def iteration_disagreement(data: RunData, robot: Any) -> dict[tuple[int, int], np.ndarray]:
    """(phase, cycle) -> array over iterations 0..K of the max neighbour ``||x_i - x_j||_inf``
    of the exchanged iterates (NaN where no neighbour pair published that iteration)."""
    pairs = _neighbour_pairs(robot)
    by: dict[tuple[int, int], dict[int, float]] = defaultdict(dict)
    for (phase, cycle, it), per in data.admm_x.items():
        d = _max_pair_diff(per, pairs)
        if d is not None:
            by[(phase, cycle)][it] = d
    out = {}
    for key, its in by.items():
        arr = np.full(max(its) + 1, np.nan)
        for it, d in its.items():
            arr[it] = d
        out[key] = arr
    return out


def _coverage(steps: np.ndarray) -> float | None:
    """Fraction of the published states that were recorded (sim step counters ``steps``)."""
    u = np.unique(np.asarray(steps, dtype=np.int64))
    if len(u) == 0:
        return None
    if len(u) == 1:
        return 1.0
    k = int(np.gcd.reduce(np.diff(u)))
    return float(len(u) / ((int(u[-1]) - int(u[0])) // k + 1))


def _violations_by_limit(violations: list[dict]) -> dict[str, dict]:
    """kind -> {states, t_first, t_last, worst_margin} over all violations."""
    out: dict[str, dict] = {}
    for v in violations:
        o = out.setdefault(v['constraint'], {'states': 0, 't_first': v['t'], 't_last': v['t'],
                                             'worst_margin': v['margin']})
        o['states'] += 1
        o['t_first'] = min(o['t_first'], v['t'])
        o['t_last'] = max(o['t_last'], v['t'])
        o['worst_margin'] = min(o['worst_margin'], v['margin'])
    return out


def _holds(status: list[dict]) -> list[dict]:
    """Contiguous hold intervals per agent and reason."""
    out: list[dict] = []
    by_agent: dict[str, list[dict]] = defaultdict(list)
    for s in status:
        by_agent[s['agent']].append(s)
    for agent, rows in sorted(by_agent.items(), key=lambda kv: _agent_key(kv[0])):
        rows.sort(key=lambda r: (r['t'], r['cycle']))
        cur = None
        for r in rows:
            holding = r['state'] == 1
            if holding and cur is not None and cur['reason'] == r['reason']:
                cur['t_end'], cur['cycles'] = r['t'], cur['cycles'] + 1
            else:
                if cur is not None:
                    out.append(cur)
                cur = ({'agent': agent, 'reason': r['reason'] or '(no reason given)',
                        't_start': r['t'], 't_end': r['t'], 'cycles': 1} if holding else None)
        if cur is not None:
            out.append(cur)
    return out


def _agent_key(agent: str) -> tuple[str, int]:
    kind, _, idx = agent.partition('_')
    return kind, int(idx) if idx.isdigit() else 0


def _point_in_polygon(p: np.ndarray, poly: np.ndarray) -> bool:
    """2D point in convex polygon (vertices in any order) test."""
    c = poly.mean(axis=0)
    ang = np.arctan2(poly[:, 1] - c[1], poly[:, 0] - c[0])
    poly = poly[np.argsort(ang)]
    k = len(poly)
    for i in range(k):
        a, b = poly[i], poly[(i + 1) % k]
        if (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) < -1e-12:
            return False
    return True


def summarize(data: RunData, robot: Any, goal: Sequence[float] | None = None,
              goal_tolerance: float | None = None, tol: float = 1e-6,
              margin_stride: int = 1) -> dict:
    """The run's summary (JSON-ready) and the per-state margin history.

    Parameters
    ----------
    data : RunData
    robot : truss_kinematics.model.Robot
        Supplies the limits, tubes and masses (must match the recorded robot).
    goal : (2,) or (3,), optional
        Goal point [m]; default: the last ``/planner/goal`` in the bag.
    goal_tolerance : float, optional
        Goal reached when its xy lies in the final support polygon, or when the final centre of
        mass is within this horizontal distance [m] (default: a quarter body length).
    tol : float
        Violation tolerance on the physical margins.
    margin_stride : int
        Evaluate margins on every ``margin_stride``-th state (1: all).

    Returns
    -------
    dict
        Summary; the key ``'_history'`` holds arrays for the plots (removed before writing JSON).
    """
    if len(data.t) == 0:
        raise BagError(f'{data.bag}: no {topics.TRUSS_STATE} messages: nothing to analyse')
    n, dim = data.x.shape[1:]
    if n != robot.n or dim != robot.dim:
        raise BagError(f'{data.bag}: recorded state has {n} vertices in {dim}D but robot '
                       f'{robot.source} has {robot.n} in {robot.dim}D')
    t0, t1 = float(data.t[0]), float(data.t[-1])
    duration = t1 - t0
    com = data.com
    disp = com[-1] - com[0]
    horiz = disp[:2] if dim == 3 else disp[:1]
    distance = float(np.linalg.norm(horiz))
    steps = np.diff(com[:, :dim - 1] if dim == 3 else com[:, :1], axis=0)
    path_length = float(np.linalg.norm(steps, axis=1).sum()) if len(steps) else 0.0
    bl = body_length(robot.x0)
    blpm = (distance / bl) / (duration / 60.0) if duration > 0 else 0.0

    # feasibility margins at every (strided) recorded true state
    idx = np.arange(0, len(data.t), max(1, int(margin_stride)))
    if idx[-1] != len(data.t) - 1:
        idx = np.append(idx, len(data.t) - 1)
    kinds: list[str] = []
    hist: dict[str, list[float]] = defaultdict(list)
    worst: dict[str, dict] = {}
    violations: list[dict] = []
    for i in idx:
        for kind, (mg, where) in margins_of(robot, data.x[i], data.support[i]).items():
            if kind not in kinds:
                kinds.append(kind)
            hist[kind].append(mg)
            if kind not in worst or mg < worst[kind]['margin']:
                worst[kind] = {'margin': mg, 'unit': MARGIN_UNITS.get(kind, ''),
                               't': float(data.t[i]), 'where': where}
            if mg < -tol:
                violations.append({'constraint': kind, 't': float(data.t[i]), 'margin': mg,
                                   'where': where})
    tube_err = None
    if robot.tubes and data.edge_lengths.size:
        sums = _tube_edge_sums(robot, data.edge_lengths)
        lengths = np.array([tb.length for tb in robot.tubes])
        err = np.abs(sums - lengths[None, :])
        tube_err = float(err.max())
        hist['tube_length'] = err.max(axis=1)[idx].tolist()
        worst['tube_length'] = {'margin': -tube_err, 'unit': 'm',
                                't': float(data.t[int(np.argmax(err.max(axis=1)))]),
                                'where': [int(np.argmax(err.max(axis=0)))],
                                'note': 'largest |sum of tube edge lengths - tube length|'}
        bad = np.nonzero(err.max(axis=1) > max(tol, 1e-6))[0]
        for i in bad[:20]:
            violations.append({'constraint': 'tube_length', 't': float(data.t[i]),
                               'margin': -float(err[i].max()), 'where': []})

    # ADMM disagreement per cycle (worst agent), from the agents' status
    per_cycle: dict[int, float] = defaultdict(float)
    for s in data.status:
        if s['state'] == 0 or s['disagreement'] > 0:
            per_cycle[s['cycle']] = max(per_cycle[s['cycle']], s['disagreement'])
    dis = np.array([per_cycle[c] for c in sorted(per_cycle)])
    # independent of what the agents report: at the last exchanged iteration of each control
    # cycle, the largest |x_i - x_j| (inf-norm) over physical neighbours i, j
    ex_dis = _exchange_disagreement(data, robot, phase=1)
    admm = {'cycles': int(len(dis)),
            'exchange_disagreement_median': float(np.median(ex_dis)) if len(ex_dis) else None,
            'exchange_disagreement_worst': float(ex_dis.max()) if len(ex_dis) else None,
            'exchange_cycles': int(len(ex_dis)),
            'disagreement_median': float(np.median(dis)) if len(dis) else None,
            'disagreement_worst': float(dis.max()) if len(dis) else None,
            'agents': sorted({s['agent'] for s in data.status}, key=_agent_key),
            'exchange_messages': len(data.admm), 'aborted_rounds': data.admm_aborts}
    if data.status:
        it_c = np.array([s['control_iterations'] for s in data.status])
        it_e = np.array([s['estimation_iterations'] for s in data.status])
        admm['control_iterations_median'] = float(np.median(it_c))
        admm['estimation_iterations_median'] = float(np.median(it_e))

    # goal
    g = np.asarray(goal, dtype=float) if goal is not None else data.goal
    goal_info = None
    if g is not None:
        gxy = g[:2]
        tolr = bl / 4.0 if goal_tolerance is None else float(goal_tolerance)
        final_sup = data.support[-1]
        inside = False
        if dim == 3 and len(final_sup) >= 3:
            inside = _point_in_polygon(gxy, data.x[-1][list(final_sup), :2])
        dist_goal = float(np.linalg.norm(com[-1, :2] - gxy))
        goal_info = {'goal': g.tolist(), 'final_com_distance': dist_goal, 'tolerance': tolr,
                     'in_final_support_polygon': bool(inside),
                     'reached': bool(inside or dist_goal <= tolr),
                     'start_com_distance': float(np.linalg.norm(com[0, :2] - gxy))}

    tips = len(data.tips) if data.tips else int(data.tip_count[-1] - data.tip_count[0])
    summary = {
        'bag': str(data.bag),
        'robot': data.robot_name or robot.name,
        'sim_time_s': [t0, t1],
        'sim_duration_s': duration,
        'topics': {k: {'type': v[0], 'count': v[1]} for k, v in data.topics.items()},
        'states': int(len(data.t)),
        # recorded states / states the sim published over that span (1.0: none lost); the sim
        # publishes every k-th step, k = gcd of the recorded step differences
        'state_coverage': _coverage(data.steps),
        'com_start': com[0].tolist(),
        'com_end': com[-1].tolist(),
        'com_displacement': disp.tolist(),
        'distance_m': distance,
        'path_length_m': path_length,
        'body_length_m': bl,
        'body_lengths_per_min': blpm,
        'hardware_body_lengths_per_min': HARDWARE_BODY_LENGTHS_PER_MIN,
        'tips': int(tips),
        'tip_events': data.tips,
        'supports_visited': [list(s) for s in dict.fromkeys(data.support)],
        'margins': worst,
        'tube_length_error_max': tube_err,
        'violations': len(violations),
        'violations_by_limit': _violations_by_limit(violations),
        'violation_list': violations[:50],
        'admm': admm,
        'holds': _holds(data.status),
        'motor_commands': {a: len(v) for a, v in sorted(data.motor.items(),
                                                         key=lambda kv: _agent_key(kv[0]))},
        'goal': goal_info,
        'tolerance': tol,
    }
    summary['_history'] = {'t': data.t[idx], 'kinds': kinds + (['tube_length']
                                                                if 'tube_length' in hist else []),
                           **{k: np.asarray(v) for k, v in hist.items()}, 'per_cycle': dis,
                           'per_cycle_exchange': ex_dis}
    return summary


# ----------------------------------------------------------------------------------------------
# plots

def _plt():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _gait_com_paths(data: RunData, robot: Any) -> list[np.ndarray]:
    from truss_kinematics.mass import center_of_mass
    paths = []
    for g in data.gaits:
        conf = g['configurations']
        if conf.shape[1] == robot.n:
            paths.append(np.array([center_of_mass(c, robot) for c in conf]))
    return paths


def plot_com_path(data: RunData, robot: Any, summary: dict, path: Path) -> None:
    """Centre-of-mass path over the support polygons, top view (like fig. 2.13)."""
    plt = _plt()
    xy = [data.com[:, :2]]
    if summary.get('goal'):
        xy.append(np.asarray(summary['goal']['goal'][:2])[None])
    xy = np.vstack(xy)
    span = np.ptp(xy, axis=0) + 2.0
    w = float(np.clip(span[0] / max(span[1], 1e-9) * 4.5, 6.0, 12.0))
    fig, ax = plt.subplots(figsize=(w, 5.2))
    dim = robot.dim
    if dim == 3:
        seen = []
        cmap = plt.get_cmap('viridis')
        changes = [0] + [i for i in range(1, len(data.support))
                         if data.support[i] != data.support[i - 1]]
        for j, i in enumerate(changes):
            sup = list(data.support[i])
            if len(sup) < 3:
                continue
            poly = data.x[i][sup, :2]
            c = cmap(j / max(1, len(changes) - 1))
            ax.fill(poly[:, 0], poly[:, 1], color=c, alpha=0.18)
            ax.plot(np.r_[poly[:, 0], poly[0, 0]], np.r_[poly[:, 1], poly[0, 1]], color=c, lw=1)
            seen.append(tuple(sup))
        first = True
        for g in data.gaits[-1:]:        # the latest plan: its support triangles, dashed
            conf, sup_all = g['configurations'], g.get('support')
            if sup_all is None or conf.shape[1] != robot.n:
                continue
            k_sup = len(sup_all) // max(1, len(conf))
            prev = None
            for kk in range(len(conf)):
                tri = tuple(int(v) for v in sup_all[kk * k_sup:(kk + 1) * k_sup])
                if len(tri) >= 3 and tri != prev:
                    poly = conf[kk][list(tri), :2]
                    ax.plot(np.r_[poly[:, 0], poly[0, 0]], np.r_[poly[:, 1], poly[0, 1]], ':',
                            color='grey', lw=0.9, label='planned supports' if first else None)
                    first = False
                prev = tri
        for k, p in enumerate(_gait_com_paths(data, robot)):
            ax.plot(p[:, 0], p[:, 1], '--', color='tab:orange', lw=1,
                    label='planned centre of mass (gait knots)' if k == 0 else None)
        ax.plot(data.com[:, 0], data.com[:, 1], color='tab:red', lw=1.6, label='centre of mass')
        ax.plot(*data.com[0, :2], 'o', color='k', label='start')
        for k, tip in enumerate(data.tips):
            ax.plot(tip['center_of_mass'][0], tip['center_of_mass'][1], 'x', color='k', ms=6,
                    label='tip' if k == 0 else None)
        if summary.get('goal'):
            gg = summary['goal']['goal']
            ax.plot(gg[0], gg[1], '*', color='gold', ms=16, mec='k', label='goal')
        ax.set_xlabel('x [m]')
        ax.set_ylabel('y [m]')
        ax.set_aspect('equal', adjustable='datalim')
    else:
        ax.plot(data.t, data.com[:, 0], label='com x')
        ax.plot(data.t, data.com[:, 1], label='com y')
        ax.set_xlabel('sim time [s]')
        ax.set_ylabel('[m]')
    ax.set_title(f"{summary['robot']}: centre of mass over the support polygons\n"
                 f"{summary['distance_m']:.2f} m in {summary['sim_duration_s']:.0f} s sim time, "
                 f"{summary['tips']} tips, {summary['body_lengths_per_min']:.2f} body lengths/min")
    ax.grid(alpha=0.3)
    ax.legend(loc='best', fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_constraints(summary: dict, path: Path) -> None:
    """Margin to each feasibility limit over time (like fig. 2.6): feasible while above 0."""
    plt = _plt()
    h = summary['_history']
    kinds = h['kinds']
    fig, axes = plt.subplots(len(kinds), 1, figsize=(8, 1.6 * len(kinds) + 0.6), sharex=True,
                             squeeze=False)
    for ax, kind in zip(axes[:, 0], kinds):
        y = np.asarray(h[kind])
        if kind == 'tube_length':
            ax.semilogy(h['t'], np.maximum(y, 1e-16), color='tab:purple')
            ax.set_ylabel('|tube err|\n[m]', fontsize=8)
        else:
            ax.plot(h['t'], y, color='tab:blue')
            ax.axhline(0.0, color='tab:red', lw=1)
            ax.set_ylabel(f'{kind}\n[{MARGIN_UNITS.get(kind, "")}]', fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel('sim time [s]')
    axes[0, 0].set_title(f"smallest margin to each limit (true state); violations: "
                         f"{summary['violations']}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_admm(data: RunData, robot: Any, summary: dict, path: Path, max_cycles: int = 40) -> None:
    """ADMM convergence per control cycle (like fig. 4.4): neighbour disagreement of the exchanged
    iterates against iteration, estimation and control rounds; and disagreement per cycle."""
    plt = _plt()
    fig, (a1, a2, a3) = plt.subplots(1, 3, figsize=(14, 4.2))
    curves = iteration_disagreement(data, robot)
    for ax, phase, name, unit in ((a1, 0, 'estimation', 'm'), (a2, 1, 'control', 'm/s')):
        cycles = sorted(c for (p, c) in curves if p == phase)
        shown = cycles
        if len(cycles) > max_cycles:
            shown = [cycles[i] for i in np.linspace(0, len(cycles) - 1, max_cycles).astype(int)]
        cmap = plt.get_cmap('viridis')
        for j, c in enumerate(shown):
            y = curves[(phase, c)]
            ok = np.isfinite(y)
            ax.semilogy(np.arange(len(y))[ok], np.maximum(y[ok], 1e-16),
                        color=cmap(j / max(1, len(shown) - 1)), lw=0.8, marker='.', ms=2)
        ax.set_xlabel('ADMM iteration within the cycle')
        ax.set_ylabel(f'max neighbour |x_i - x_j| [{unit}]')
        ax.set_title(f'{name} rounds ({len(shown)} of {len(cycles)} cycles; colour = cycle)',
                     fontsize=9)
        ax.grid(alpha=0.3, which='both')
        if not cycles:
            ax.text(0.5, 0.5, 'no AdmmExchange messages', ha='center', transform=ax.transAxes)
    dis = summary['_history']['per_cycle']
    if len(dis):
        a3.semilogy(np.arange(len(dis)), np.maximum(dis, 1e-16), '.', ms=3,
                    label='reported by the agents (status)')
    exd = summary['_history']['per_cycle_exchange']
    if len(exd):
        a3.semilogy(np.arange(len(exd)), np.maximum(exd, 1e-16), 'x', ms=3,
                    label='from the recorded exchange')
    if len(dis) or len(exd):
        a3.legend(fontsize=7)
    a3.set_xlabel('control cycle')
    a3.set_ylabel('max disagreement at cycle end [m/s]')
    ad = summary['admm']
    a3.set_title('disagreement per cycle' + (
        f"\nmedian {ad['disagreement_median']:.2e}, worst {ad['disagreement_worst']:.2e}"
        if ad['disagreement_median'] is not None else ''))
    a3.grid(alpha=0.3, which='both')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_rollers(data: RunData, path: Path) -> None:
    """Roller positions (JointState) and motor commands over time, holds shaded."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    if data.joint_pos.size:
        for j, name in enumerate(data.joint_names):
            a1.plot(data.joint_t, data.joint_pos[:, j], lw=1, label=name)
        if len(data.joint_names) <= 16:
            a1.legend(fontsize=6, ncol=4)
    a1.set_ylabel('roller position along tube [m]')
    a1.grid(alpha=0.3)
    for agent, rows in sorted(data.motor.items(), key=lambda kv: _agent_key(kv[0])):
        arr = np.array([(t, v) for t, v, _h, _r in rows])
        a2.plot(arr[:, 0], arr[:, 1], lw=0.8, label=agent)
        holds = [t for t, _v, h, _r in rows if h]
        if holds:
            a2.plot(holds, np.zeros(len(holds)), '|', color='tab:red', ms=5)
    a2.set_ylabel('motor command [m/s]  (| = hold)')
    a2.set_xlabel('sim time [s]')
    a2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_plots(data: RunData, robot: Any, summary: dict, out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    files = [out / 'com_path.png', out / 'constraints.png', out / 'admm.png', out / 'rollers.png']
    plot_com_path(data, robot, summary, files[0])
    plot_constraints(summary, files[1])
    plot_admm(data, robot, summary, files[2])
    plot_rollers(data, files[3])
    return files


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(type(o).__name__)


def resolve_robot(run: Path, robot: str | None, recorded_name: str):
    """The robot description: ``--robot``, else ``run.json``'s ``robot_file``, else the library."""
    from truss_kinematics.model import load_robot
    if robot:
        return load_robot(robot)
    meta = run / 'run.json'
    if meta.is_file():
        rf = json.loads(meta.read_text()).get('robot_file')
        if rf:
            return load_robot(rf)
    if recorded_name:
        return load_robot(recorded_name)
    raise BagError(f'{run}: no robot given (--robot), no run.json and no robot name in the bag')


def analyze_run(run: str | Path, robot: str | None = None, goal: Sequence[float] | None = None,
                out: str | Path | None = None, plots: bool = True, margin_stride: int = 1,
                goal_tolerance: float | None = None) -> dict:
    """Load the bag of ``run``, write ``summary.json`` and the plots; return the summary."""
    run = Path(run)
    data = load_run(run)
    rob = resolve_robot(run, robot, data.robot_name)
    if goal is None and (run / 'run.json').is_file():
        goal = json.loads((run / 'run.json').read_text()).get('goal')
    summary = summarize(data, rob, goal=goal, margin_stride=margin_stride,
                        goal_tolerance=goal_tolerance)
    out = Path(out) if out else (run / 'analysis' if (run / 'bag').is_dir() else run.parent
                                 / 'analysis')
    out.mkdir(parents=True, exist_ok=True)
    files = write_plots(data, rob, summary, out) if plots else []
    hist = summary.pop('_history')
    summary['plots'] = [str(f) for f in files]
    (out / 'summary.json').write_text(json.dumps(summary, indent=1, default=_json_default))
    summary['_history'] = hist
    return summary


def format_summary(s: dict) -> str:
    """Human-readable summary (what the demo prints)."""
    lines = [f"robot {s['robot']}: {s['states']} recorded states over "
             f"{s['sim_duration_s']:.1f} s of sim time",
             f"  distance travelled (centre of mass, horizontal): {s['distance_m']:.3f} m "
             f"(path {s['path_length_m']:.3f} m)",
             f"  speed: {s['body_lengths_per_min']:.2f} body lengths/min of sim time "
             f"(body length {s['body_length_m']:.2f} m; hardware: "
             f"{s['hardware_body_lengths_per_min']} body lengths/min, sec. 3.5.2)",
             f"  tips: {s['tips']}"]
    if s.get('goal'):
        g = s['goal']
        lines.append(f"  goal ({g['goal'][0]:.2f}, {g['goal'][1]:.2f}): "
                     f"{'REACHED' if g['reached'] else 'NOT reached'} (final com "
                     f"{g['final_com_distance']:.2f} m from it, start {g['start_com_distance']:.2f}"
                     f" m; in final support polygon: {g['in_final_support_polygon']})")
    lines.append('  smallest margin to each feasibility limit over the run (true state):')
    for kind, w in s['margins'].items():
        if kind == 'tube_length':
            lines.append(f"    {'tube length':12s} max |error| {-w['margin']:.2e} m")
        else:
            lines.append(f"    {kind:12s} {w['margin']:+.4f} {w['unit']:3s} at t={w['t']:.1f} s "
                         f"(where {w['where']})")
    lines.append(f"  limit violations: {s['violations']}" + (
        ' (' + '; '.join(f"{k}: {v['states']} states, t={v['t_first']:.1f}..{v['t_last']:.1f} s,"
                         f" worst {v['worst_margin']:+.4f}"
                         for k, v in s['violations_by_limit'].items()) + ')'
        if s['violations'] else ''))
    a = s['admm']
    if a['disagreement_median'] is not None:
        lines.append(f"  ADMM disagreement per cycle over {a['cycles']} cycles: median "
                     f"{a['disagreement_median']:.2e}, worst {a['disagreement_worst']:.2e} m/s "
                     "(agents' status)")
    else:
        lines.append('  ADMM disagreement: no agent status recorded')
    if a.get('exchange_disagreement_median') is not None:
        lines.append(f"  ADMM disagreement from the recorded exchange (control phase, last "
                     f"iteration, {a['exchange_cycles']} cycles): median "
                     f"{a['exchange_disagreement_median']:.2e}, worst "
                     f"{a['exchange_disagreement_worst']:.2e}")
    holds = s['holds']
    lines.append(f"  holds: {len(holds)} (an agent holding still, zero motor command, for a reason)")
    if len(holds) <= 30:
        for h in holds:
            lines.append(f"    {h['agent']:10s} t={h['t_start']:.2f}..{h['t_end']:.2f} s "
                         f"({h['cycles']} cycles): {h['reason']}")
    else:   # grouped by reason (numbers and agent names abstracted); all of them in summary.json
        groups: dict[str, list[dict]] = defaultdict(list)
        for h in holds:
            key = re.sub(r'[-+]?\d+(\.\d+)?(e[-+]?\d+)?', '#',
                         re.sub(r'(module|vertex)_\d+', r'<\1>', h['reason']))
            groups[key].append(h)
        for key, hs in sorted(groups.items(), key=lambda kv: -len(kv[1])):
            agents = sorted({h['agent'] for h in hs}, key=_agent_key)
            lines.append(f"    {len(hs):5d} x {key}  [{len(agents)} agents: "
                         f"{', '.join(agents[:6])}{', ...' if len(agents) > 6 else ''}; "
                         f"t={min(h['t_start'] for h in hs):.2f}..{max(h['t_end'] for h in hs):.2f}"
                         f" s, {sum(h['cycles'] for h in hs)} cycles]")
        lines.append('    (every hold with agent, times and exact reason: summary.json "holds")')
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='trussbot analyze', description=__doc__.split('\n')[0])
    ap.add_argument('run', help='run folder (holding bag/) or a bag directory')
    ap.add_argument('--robot', help='robot file (default: run.json, else the recorded name)')
    ap.add_argument('--goal', type=float, nargs=2, metavar=('X', 'Y'))
    ap.add_argument('--out', help='output directory (default RUN/analysis)')
    ap.add_argument('--stride', type=int, default=1, help='evaluate margins every N states')
    args = ap.parse_args(argv)
    try:
        s = analyze_run(args.run, robot=args.robot, goal=args.goal, out=args.out,
                        margin_stride=args.stride)
    except (BagError, FileNotFoundError) as err:
        print(f'analyze: {err}', file=sys.stderr)
        return 2
    print(format_summary(s))
    print(f"plots and summary.json in {Path(s['plots'][0]).parent}")
    return 0


if __name__ == '__main__':
    sys.exit(main())
