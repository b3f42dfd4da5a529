"""The run summary (what ``summary.json`` holds and the demo prints): distance, speed, tips,
margins, violations, ADMM disagreement, holds."""
from __future__ import annotations

import re
from collections import defaultdict
from typing import Any
from collections.abc import Mapping, Sequence

import numpy as np

from truss_bringup.bag import BagError
from truss_util import topics

from .consensus import _coverage, _exchange_disagreement
from .load import RunData
from .margins import MARGIN_UNITS, _tube_edge_sums, body_length, margins_of, point_in_polygon

__all__ = ['HARDWARE_BODY_LENGTHS_PER_MIN', 'DYNAMIC_TOLERANCES', 'summarize', 'format_summary']

HARDWARE_BODY_LENGTHS_PER_MIN = 2.14   # sec. 3.5.2 (isoperimetric octahedron, punctuated rolling)

#: Violation tolerances of a run on the dynamic backend (``physics: mujoco`` in ``run.json``),
#: where the ground contact and the members are compliant (truss_sim.mujoco_model): at the
#: impact that ends a tip a foot dips a few millimetres into the soft contact (3.5 mm at most in
#: the random tumbling of tests/sim/test_sim_dynamics.py), and a tube's length yields by a
#: fraction of a millimetre under load (0.12 mm there). Every other limit keeps ``tol``.
DYNAMIC_TOLERANCES = {'ground': 5e-3, 'tube_length': 1e-3}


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


def summarize(data: RunData, robot: Any, goal: Sequence[float] | None = None,
              goal_tolerance: float | None = None, tol: float = 1e-6,
              margin_stride: int = 1, tolerances: Mapping[str, float] | None = None) -> dict:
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
    tolerances : mapping, optional
        Per-limit tolerances that replace ``tol`` (``'ground'``, ``'tube_length'``, ...; e.g.
        :data:`DYNAMIC_TOLERANCES`).

    Returns
    -------
    dict
        Summary; the key ``'_history'`` holds arrays for the plots (removed before writing JSON).
    """
    if len(data.t) == 0:
        raise BagError(f'{data.bag}: no {topics.fq(topics.TRUSS_STATE)} messages: nothing to '
                       'analyse')
    n, dim = data.x.shape[1:]
    if n != robot.n or dim != robot.dim:
        raise BagError(f'{data.bag}: recorded state has {n} vertices in {dim}D but robot '
                       f'{robot.source} has {robot.n} in {robot.dim}D')
    t0, t1 = float(data.t[0]), float(data.t[-1])
    duration = t1 - t0
    com = data.com
    disp = com[-1] - com[0]
    nh = robot.n_horizontal                        # 3D, 2D floor: x, y; 2D vertical: x
    distance = float(np.linalg.norm(disp[:nh]))
    steps = np.diff(com[:, :nh], axis=0)
    path_length = float(np.linalg.norm(steps, axis=1).sum()) if len(steps) else 0.0
    bl = body_length(robot.x0)
    blpm = (distance / bl) / (duration / 60.0) if duration > 0 else 0.0

    tols = dict(tolerances or {})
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
            if mg < -tols.get(kind, tol):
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
        bad = np.nonzero(err.max(axis=1) > max(tols.get('tube_length', tol), 1e-6))[0]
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
            inside = point_in_polygon(gxy, data.x[-1][list(final_sup), :2])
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
        'tolerances': tols,
    }
    summary['_history'] = {'t': data.t[idx], 'kinds': kinds + (['tube_length']
                                                                if 'tube_length' in hist else []),
                           **{k: np.asarray(v) for k, v in hist.items()}, 'per_cycle': dis,
                           'per_cycle_exchange': ex_dis}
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
    if s.get('cut_short'):
        c = s['cut_short']
        span = (f", states t = {c['t_first']:.1f} .. {c['t_last']:.1f} s"
                if c.get('t_first') is not None else '')
        lines.insert(0, f"the recording was CUT SHORT (recorder killed?): analysing the "
                        f"{c['messages']} messages recovered from it{span} ({c['stop_reason']})")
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
    if s.get('tolerances'):
        lines.append('  violation tolerances (compliant dynamic model): ' + ', '.join(
            f'{k} {v * 1e3:g} mm' for k, v in s['tolerances'].items()))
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
    lines.append(f"  holds: {len(holds)} (an agent holding still, zero motor command, for a "
                 "reason)")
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
    if s.get('convergence'):
        from .convergence import format_convergence
        lines += format_convergence(s['convergence'])
    return '\n'.join(lines)
