"""Per control cycle, from the bag: agreement, distance from the centralised solution, holds.

``trussbot analyze`` adds these to ``summary.json``, its printed summary and ``convergence.png``
(pure: no rclpy). For every recorded control cycle ``c`` of a roller-module collective
(:class:`truss_bringup.analysis.cycle_log.CycleLog`):

- **disagreement** -- the end-of-cycle ``max_j ||x_dot_i - x_dot_j||_inf`` each module reports
  (ModuleStatus.disagreement, after the agreement rounds), max over modules [m/s]; and the
  spread of the ADMM copies *before* the agreement rounds, control (``admm_disagreement``
  [m/s]) and estimation (``estimation_disagreement`` [m]), max over modules;
- **distance from the centralised motion** -- the agreed motion ``x_dot_a`` is the modules' last
  exchanged control-phase vector of the cycle (all modules hold the same one after the agreement
  rounds; their mean is taken, and their spread reported). The centralised motion ``x_dot_*``
  solves the same cycle's control problem (eqs. 4.23, 4.26-4.30) from the *true* state with
  :func:`admm_node.centralized.solve_control`: the roller modules' control settings of the run
  (:func:`roller_node.replay.control_settings`, ``w_edge_tracking`` while a gait reference is
  active), the cycle's commands (planner task, teleop: :func:`roller_node.replay.replay_commands`)
  and its gait tracking reference (ModuleStatus.x_dot_ref; replayed from the gait schedule for
  bags that do not record it, and in held cycles, whose status carries none). Reported::

      motion_distance        = ||x_dot_a - x_dot_*||_inf                 (unscaled)     (D1)
      motion_distance_scaled = ||t x_dot_a - t x_dot_*||_inf = t (D1)    (both scaled by the
                               cycle's common scale t: the applied motion against the
                               centralised motion under the same slow-down)              (D2)
      applied_vs_centralised = ||t x_dot_a - x_dot_*||_inf               (what the common
                               slow-down and the stops add)                               (D3)

  ``t`` is ModuleStatus.scale (0 in a cycle the collective held: nothing was applied). To tell
  the ADMM rounds' share of (D1) from the estimation error's, also::

      admm_gap = ||x_dot_a - x_dot_*(x_hat)||_inf                                         (D4)

  with ``x_dot_*(x_hat)`` the same centralised solve at the agreed estimate instead of the true
  state (the optimum the modules' ADMM approaches in that cycle);
- **estimation error** -- the agreed estimate (the mean of the modules' last exchanged
  estimation vectors: the averaging rounds preserve the mean, so it equals the vector every module
  ends the phase with) against the true positions, ``||x_hat - x||_inf`` [m], and the same with
  the mean offset removed, ``||e - mean_v e_v||_inf`` for ``e = x_hat - x`` (the shape error; the
  relative measurements do not see a translation, only the foot anchors fix it);
- **reference spread** -- how far the modules' own gait references differ,
  ``max_k (max_i r_i[k] - min_i r_i[k])`` [m/s] (each module runs its own gait clock: a schedule
  received at different times, or pauses measured from different cycle starts, shift it);
- **holds** -- agent-cycles held, grouped by reason (numbers and agent names abstracted).

The true state is taken at the time the cycle's estimate describes, ``t_start + estimate_lead /
cycle_rate`` (``t_start``: the median of the modules' cycle starts, their iteration-0 stamps),
interpolated between the recorded states (10 Hz).

Notation
--------
x_dot_a, x_dot_*  (n*dim,) agreed and centralised vertex velocities [m/s]; t common scale
"""
from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any
from collections.abc import Mapping, Sequence

import numpy as np

from .cycle_log import PHASE_CONTROL, PHASE_ESTIMATION, CycleLog, read_cycle_log

__all__ = ['run_module_params', 'agreed_vector', 'motion_distances', 'reference_of_cycle',
           'commands_of_cycle', 'centralised_motion', 'cycle_starts', 'cycle_table',
           'flooded_estimate',
           'hold_reason_key', 'held_by_reason', 'stats', 'summarize_convergence',
           'format_convergence', 'plot_convergence', 'analyze_convergence']


def run_module_params(run: str | Path) -> dict:
    """The roller_node parameter overrides of a run: ``run.json``'s ``module_params`` when it
    records them, else its ``--module-param NAME=VALUE`` arguments (none: {})."""
    run = Path(run)
    meta_file = run / 'run.json' if (run / 'run.json').is_file() else run.parent / 'run.json'
    if not meta_file.is_file():
        return {}
    meta = json.loads(meta_file.read_text())
    if isinstance(meta.get('module_params'), dict):
        return dict(meta['module_params'])
    out: dict[str, object] = {}
    argv = [str(a) for a in meta.get('argv', [])]
    for k, a in enumerate(argv):
        item = None
        if a == '--module-param' and k + 1 < len(argv):
            item = argv[k + 1]
        elif a.startswith('--module-param='):
            item = a.split('=', 1)[1]
        if item is None or '=' not in item:
            continue
        name, v = item.split('=', 1)
        val: object = v
        if v.lower() in ('true', 'false'):
            val = v.lower() == 'true'
        else:
            for conv in (int, float):
                try:
                    val = conv(v)
                    break
                except ValueError:
                    pass
        out[name] = val
    return out


def agreed_vector(final: Mapping[str, tuple], agents: Sequence[str]
                  ) -> tuple[np.ndarray | None, float, int]:
    """The agreed vector of a phase from the agents' last exchanged iterates.

    Parameters
    ----------
    final : mapping
        agent -> (iteration, x (nv,)).
    agents : sequence of str
        Every agent of the collective.

    Returns
    -------
    x : ndarray (nv,) or None
        Mean of the agents' vectors; None unless every agent's vector of the same (last)
        iteration is there (the mean is then what finite-time averaging leaves every agent with).
    spread : float
        ``max_k (max_i x_i[k] - min_i x_i[k])`` over those vectors (NaN when None).
    iteration : int
        That iteration (-1 when None).
    """
    rows = [final.get(a) for a in agents]
    if not agents or any(r is None for r in rows):
        return None, math.nan, -1
    its = {int(r[0]) for r in rows}
    X = [np.asarray(r[1], dtype=float) for r in rows]
    if len(its) != 1 or len({x.shape for x in X}) != 1:
        return None, math.nan, -1
    X = np.stack(X)
    return X.mean(axis=0), float(np.max(X.max(axis=0) - X.min(axis=0))), its.pop()


def motion_distances(x_agreed: np.ndarray, x_central: np.ndarray, scale: float) -> dict:
    """Eqs. (D1)-(D3) of the module docstring: ``unscaled``, ``scaled``, ``applied`` [m/s]."""
    a = np.asarray(x_agreed, dtype=float).reshape(-1)
    c = np.asarray(x_central, dtype=float).reshape(-1)
    if a.shape != c.shape:
        raise ValueError(f'agreed motion has {a.size} components, centralised {c.size}')
    if not (0.0 <= scale <= 1.0):
        raise ValueError(f'common scale must be in [0, 1], got {scale}')
    d = float(np.max(np.abs(a - c))) if a.size else 0.0
    return {'unscaled': d, 'scaled': scale * d,
            'applied': float(np.max(np.abs(scale * a - c))) if a.size else 0.0}


def reference_of_cycle(robot: Any, refs: Mapping[int, np.ndarray | None]) -> np.ndarray | None:
    """The tracking reference the collective's split cost tracks, (n*dim,) or None.

    Each module at vertex ``v`` holds ``w_track / (modules at v) ||x_dot_v - r_i[v]||^2`` with its
    own reference ``r_i`` (admm_node.control); summed, that is ``w_track ||x_dot_v - mean_i
    r_i[v]||^2`` up to a constant, so vertex ``v`` tracks the mean of its modules' references.
    ``refs``: module id -> its reference (n*dim,) or None."""
    have = {m: np.asarray(r, dtype=float).reshape(robot.n, robot.dim)
            for m, r in refs.items() if r is not None}
    if not have:
        return None
    out = np.zeros((robot.n, robot.dim))
    for v in range(robot.n):
        rows = [have[m][v] for m in robot.modules_at_vertex(v) if m in have]
        if not rows:
            rows = [r[v] for r in have.values()]
        out[v] = np.mean(rows, axis=0)
    return out.reshape(-1)


def commands_of_cycle(robot: Any, commands: Mapping[int, Sequence]) -> list:
    """The cycle's velocity commands for the centralised problem (admm_node NodeVelocity /
    ComVelocity) from each module's :class:`~roller_node.control_problem.VertexCommand` list:
    every module holds the planner's centre-of-mass command (one row: their mean), each teleop
    module its vertex's (one row per vertex: the mean of its modules')."""
    from admm_node.control import ComVelocity, NodeVelocity
    com, node = [], {}
    for mid in sorted(commands):
        for cmd in commands[mid]:
            v = np.asarray(cmd.value, dtype=float).reshape(robot.dim)
            if cmd.vertex < 0:
                com.append(v)
            else:
                node.setdefault(int(cmd.vertex), []).append(v)
    out: list = []
    if com:
        out.append(ComVelocity(tuple(float(c) for c in np.mean(com, axis=0))))
    for vtx in sorted(node):
        out.append(NodeVelocity(vtx, tuple(float(c) for c in np.mean(node[vtx], axis=0))))
    return out


def centralised_motion(robot: Any, x: np.ndarray, support: Sequence[int], commands: Sequence,
                       x_dot_ref: np.ndarray | None, settings) -> np.ndarray:
    """``x_dot_*`` (n*dim,): :func:`admm_node.centralized.solve_control` at the state ``x``
    (n, dim) with feet ``support`` and the roller modules' control settings ``settings``
    (:class:`~roller_node.control_problem.ControlSettings`)."""
    from admm_node.centralized import solve_control
    from roller_node.control_problem import control_spec
    spec, _ = control_spec(robot, settings)
    return solve_control(robot, np.asarray(x, dtype=float), tuple(int(v) for v in support),
                         commands, spec=spec, x_dot_ref=x_dot_ref)


def flooded_estimate(robot: Any, shares: Mapping[str, np.ndarray],
                     x_prev: np.ndarray) -> np.ndarray | None:
    """A cycle's flooded estimate (n*dim,) from every module's recorded share (its estimation
    iteration-0 vector): what each module solved (:meth:`admm_node.flooded_estimate.
    MeasurementLayout.solve`); ``x_prev`` (n*dim,) the last agreed estimate (only an axis without
    anchors takes its translation from it). None unless every module's share is there."""
    from admm_node.consensus import AdmmError
    from roller_node.agent import measurement_layout
    lay = measurement_layout(robot)
    rows = [shares.get(f'module_{i}') for i in range(robot.n_modules)]
    if any(r is None or np.size(r) != lay.m for r in rows):
        return None
    try:
        return lay.solve(np.stack(rows), x_prev)
    except AdmmError:
        return None


def cycle_starts(log: CycleLog, robot: Any) -> dict[tuple, float]:
    """``(module, cycle) -> start`` [s, node clock]: the module's iteration-0 stamp of the
    estimation phase, else (a cycle held from its start) its abort marker's stamp."""
    out: dict[tuple, float] = {}
    for (c, agent), t in log.aborts.items():
        if agent.startswith('module_'):
            out[(int(agent[7:]), c)] = t
    for (phase, c), rec in log.phases.items():
        if phase == PHASE_ESTIMATION:
            for agent, t in rec.start.items():
                if agent.startswith('module_'):
                    out[(int(agent[7:]), c)] = t
    return {k: v for k, v in out.items() if k[0] < robot.n_modules}


_COLUMNS = ('cycle', 't_start', 'agents', 'held_agents', 'disagreement', 'admm_disagreement',
            'estimation_disagreement', 'scale', 'tracking', 'control_spread', 'estimation_spread',
            'motion_distance', 'motion_distance_scaled', 'applied_vs_centralised', 'admm_gap',
            'centralised_speed', 'agreed_speed', 'estimation_error', 'shape_error',
            'reference_spread')


def _fmax(values) -> float:
    v = [float(x) for x in values if x is not None and math.isfinite(x)]
    return max(v) if v else math.nan


def cycle_table(log: CycleLog, robot: Any, params: Mapping[str, object]) -> dict:
    """The per-cycle quantities of the module docstring, one entry per recorded cycle.

    Parameters
    ----------
    log : CycleLog
    robot : Robot
        Isoperimetric (roller modules).
    params : mapping
        roller_node parameters of the run (:func:`roller_node.replay.node_parameters`).

    Returns
    -------
    dict
        column -> ndarray over cycles (``_COLUMNS``; NaN where a quantity is not available),
        plus ``'x_dot_ref_source'`` and ``'solver_failures'``.
    """
    from admm_node.consensus import AdmmError
    from roller_node.replay import control_settings, lead_time, replay_commands
    if not robot.is_isoperimetric:
        raise ValueError(f'{robot.source}: no roller modules (the per-cycle comparison uses the '
                         'roller modules\' control problem)')
    agents = [f'module_{i}' for i in range(robot.n_modules)]
    by = log.by_cycle()
    starts = cycle_starts(log, robot)
    estimates, moved = {}, {}
    flooded = str(params.get('estimate_method', 'admm')) == 'flooded'
    est_spread: dict = {}
    x_prev = np.asarray(robot.x0, dtype=float).reshape(-1)
    for (phase, c), rec in sorted(log.phases.items(), key=lambda kv: kv[0][1]):
        if phase == PHASE_ESTIMATION:
            # a flooded run records every module's share, not the estimate: solve it as they did
            x = flooded_estimate(robot, rec.first, x_prev) if flooded else None
            spread = 0.0
            if x is None:
                x, spread, _ = agreed_vector(rec.final, agents)
            if x is not None:
                estimates[c] = x
                est_spread[c] = spread
                x_prev = x
    for s in log.status:
        if not s.held and s.agent.startswith('module_'):
            moved[(int(s.agent[7:]), s.cycle)] = s.scale if math.isfinite(s.scale) else 1.0
    active = replay_commands(robot, log, params, starts, estimates, moved)
    lead = lead_time(params)
    rows = {k: [] for k in _COLUMNS}
    failures = 0
    recorded_ref = False
    for c in sorted(k for k in by if k >= 0):
        st = by[c]
        mods = [(int(s.agent[7:]), s) for s in st if s.agent.startswith('module_')]
        t_mod = [starts[(m, c)] for m, _ in mods if (m, c) in starts]
        if not t_mod:
            continue                           # never started (start-up statuses)
        held = [s for _, s in mods if s.held]
        t0 = float(np.median(t_mod))
        x_ctrl, spread_c, _ = agreed_vector(log.phases.get((PHASE_CONTROL, c),
                                                           _EMPTY).final, agents)
        x_est, spread_e = estimates.get(c), est_spread.get(c, math.nan)
        scales = [s.scale for _, s in mods if not s.held and math.isfinite(s.scale)]
        scale = 0.0 if len(held) == len(mods) else (min(scales) if scales else 1.0)
        replayed = {m: active[(m, c)].x_dot_ref for m, _ in mods if (m, c) in active}
        if log.has_x_dot_ref:       # a held cycle's status carries no reference: replayed then
            refs = {m: s.x_dot_ref if not s.held else replayed.get(m) for m, s in mods}
            recorded_ref = recorded_ref or any(s.x_dot_ref is not None for _, s in mods)
        else:
            refs = replayed
        ref = reference_of_cycle(robot, refs)
        have = [np.asarray(r, dtype=float).reshape(-1) for r in refs.values() if r is not None]
        ref_spread = float(np.max(np.ptp(np.stack(have), axis=0))) if have else math.nan
        state = log.state_at(t0 + lead)
        d = {'unscaled': math.nan, 'scaled': math.nan, 'applied': math.nan}
        speed_c = est_err = gap = math.nan
        if state is not None and x_ctrl is not None:
            cmds = commands_of_cycle(robot, {m: active[(m, c)].commands for m, _ in mods
                                             if (m, c) in active})
            cs = control_settings(params, ref is not None)
            try:
                xc = centralised_motion(robot, state[0], state[1], cmds, ref, cs)
                d = motion_distances(x_ctrl, xc, min(max(scale, 0.0), 1.0))
                speed_c = float(np.max(np.abs(xc)))
                if x_est is not None:
                    xe = centralised_motion(robot, x_est.reshape(robot.n, robot.dim), state[1],
                                            cmds, ref, cs)
                    gap = float(np.max(np.abs(x_ctrl - xe)))
            except AdmmError:
                failures += 1
        shape_err = math.nan
        if state is not None and x_est is not None:
            e = x_est.reshape(robot.n, robot.dim) - state[0]
            est_err = float(np.max(np.abs(e)))
            shape_err = float(np.max(np.abs(e - e.mean(axis=0))))
        vals = {'cycle': c, 't_start': t0, 'agents': len(mods), 'held_agents': len(held),
                'disagreement': _fmax(s.disagreement for _, s in mods),
                'admm_disagreement': _fmax(s.admm_disagreement for _, s in mods),
                'estimation_disagreement': _fmax(s.estimation_disagreement for _, s in mods),
                'scale': scale, 'tracking': float(ref is not None),
                'control_spread': spread_c, 'estimation_spread': spread_e,
                'motion_distance': d['unscaled'], 'motion_distance_scaled': d['scaled'],
                'applied_vs_centralised': d['applied'], 'admm_gap': gap,
                'centralised_speed': speed_c,
                'agreed_speed': float(np.max(np.abs(x_ctrl))) if x_ctrl is not None else math.nan,
                'estimation_error': est_err, 'shape_error': shape_err,
                'reference_spread': ref_spread}
        for k in _COLUMNS:
            rows[k].append(vals[k])
    out: dict = {k: np.asarray(v, dtype=float) for k, v in rows.items()}
    out['cycle'] = out['cycle'].astype(int)
    out['x_dot_ref_source'] = ('recorded (ModuleStatus.x_dot_ref)' if recorded_ref else
                               'none recorded' if log.has_x_dot_ref else
                               'replayed from the recorded gait schedule')
    out['solver_failures'] = failures
    return out


class _Empty:
    final: dict = {}


_EMPTY = _Empty()


def hold_reason_key(reason: str) -> str:
    """A hold reason with agent names and numbers abstracted (``module_3`` -> ``<module>``,
    ``0.0031`` -> ``#``), so that reasons of one kind group together."""
    return re.sub(r'[-+]?\d+(\.\d+)?(e[-+]?\d+)?', '#',
                  re.sub(r'(module|vertex)_\d+', r'<\1>', reason or '(no reason given)'))


def held_by_reason(status: Sequence) -> dict:
    """Held agent-cycles (status rows in HOLD) by abstracted reason.

    Returns
    -------
    dict
        ``agent_cycles`` (status rows), ``held``, ``held_share``, ``by_reason``: list of
        {reason, agent_cycles, agents, t_first, t_last}, most frequent first.
    """
    groups: dict[str, dict] = {}
    held = 0
    for s in status:
        if not s.held:
            continue
        held += 1
        g = groups.setdefault(hold_reason_key(s.reason), {'agent_cycles': 0, 'agents': set(),
                                                          't_first': s.t, 't_last': s.t})
        g['agent_cycles'] += 1
        g['agents'].add(s.agent)
        g['t_first'], g['t_last'] = min(g['t_first'], s.t), max(g['t_last'], s.t)
    total = len(status)
    by = [{'reason': k, 'agent_cycles': g['agent_cycles'], 'agents': len(g['agents']),
           't_first': g['t_first'], 't_last': g['t_last']}
          for k, g in sorted(groups.items(), key=lambda kv: -kv[1]['agent_cycles'])]
    return {'agent_cycles': total, 'held': held, 'held_share': held / total if total else None,
            'by_reason': by}


def stats(values: Sequence[float]) -> dict:
    """``{'n', 'median', 'p99', 'max'}`` over the finite values (None when there are none)."""
    v = np.asarray([x for x in np.asarray(values, dtype=float).reshape(-1) if math.isfinite(x)])
    if not v.size:
        return {'n': 0, 'median': None, 'p99': None, 'max': None}
    return {'n': int(v.size), 'median': float(np.median(v)), 'p99': float(np.percentile(v, 99)),
            'max': float(v.max())}


_REPORTED = (('disagreement', 'm/s', 'end-of-cycle disagreement (after the agreement rounds)'),
             ('admm_disagreement', 'm/s', 'control ADMM copies before the agreement rounds'),
             ('estimation_disagreement', 'm', 'estimation ADMM copies before the agreement rounds'),
             ('motion_distance', 'm/s', 'agreed motion - centralised motion, unscaled (D1)'),
             ('motion_distance_scaled', 'm/s', 'both scaled by the common scale (D2)'),
             ('applied_vs_centralised', 'm/s', 'applied motion - unscaled centralised (D3)'),
             ('admm_gap', 'm/s', 'agreed motion - centralised on the agreed estimate (D4)'),
             ('centralised_speed', 'm/s', '|centralised motion|_inf, for scale'),
             ('estimation_error', 'm', 'agreed estimate - true positions'),
             ('shape_error', 'm', 'the same without the mean offset (shape error)'),
             ('reference_spread', 'm/s', "spread of the modules' own gait references"))


def summarize_convergence(table: Mapping, log: CycleLog, params: Mapping[str, object],
                          overrides: Mapping[str, object]) -> dict:
    """JSON-ready summary of :func:`cycle_table` (stats of every reported column over the cycles,
    the comparison restricted to cycles the collective moved in as well) and the holds."""
    from roller_node.replay import lead_time
    ran = np.asarray(table['held_agents']) == 0
    out: dict = {'cycles': int(len(table['cycle'])), 'cycles_moved': int(ran.sum()),
                 'state_time': f'cycle start + estimate_lead ({lead_time(params):.3f} s)',
                 'x_dot_ref': table['x_dot_ref_source'],
                 'module_param_overrides': dict(overrides),
                 'solver_failures': int(table['solver_failures']),
                 'units': {k: u for k, u, _ in _REPORTED}}
    for k, _, _ in _REPORTED:
        out[k] = stats(table[k])
        out[k + '_moved'] = stats(np.asarray(table[k])[ran])
    out['holds'] = held_by_reason(log.status)
    return out


def _fmt(st: dict) -> str:
    if not st['n']:
        return 'n/a'
    return f"median {st['median']:.2e}, p99 {st['p99']:.2e}, max {st['max']:.2e}"


def format_convergence(s: Mapping) -> list[str]:
    """Lines for the printed summary."""
    if 'error' in s:
        return [f"  convergence per cycle: not available ({s['error']})"]
    lines = [f"  convergence per cycle ({s['cycles']} cycles, {s['cycles_moved']} moved; true "
             f"state at {s['state_time']}; gait reference {s['x_dot_ref']}):"]
    for k, unit, what in _REPORTED:
        lines.append(f"    {what} [{unit}]: {_fmt(s[k])}")
    if s['solver_failures']:
        lines.append(f"    centralised solve failed in {s['solver_failures']} cycles")
    h = s['holds']
    if h['agent_cycles']:
        lines.append(f"    held agent-cycles: {h['held']} of {h['agent_cycles']} "
                     f"({100.0 * h['held_share']:.1f} %)")
        for g in h['by_reason'][:8]:
            lines.append(f"      {g['agent_cycles']:6d} x {g['reason']}  [{g['agents']} agents, "
                         f"t={g['t_first']:.1f}..{g['t_last']:.1f} s]")
    return lines


def plot_convergence(table: Mapping, path: str | Path) -> Path:
    """Per cycle, log scale: disagreement before / after the agreement rounds, distance of the
    agreed motion from the centralised one, estimation error; held cycles marked."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    path = Path(path)
    t = np.asarray(table['t_start'])
    held = np.asarray(table['held_agents']) > 0
    floor = 1e-17
    fig, axes = plt.subplots(3, 1, figsize=(10, 9), sharex=True)
    panels = (
        (axes[0], (('admm_disagreement', 'control copies before agreement [m/s]', '.'),
                   ('estimation_disagreement', 'estimation copies before agreement [m]', '.'),
                   ('disagreement', 'end of cycle, after agreement [m/s]', 'x')),
         'disagreement between modules'),
        (axes[1], (('motion_distance', 'agreed - centralised, unscaled (D1) [m/s]', '.'),
                   ('motion_distance_scaled', 'both scaled by the common scale (D2) [m/s]', '.'),
                   ('admm_gap', 'agreed - centralised on the agreed estimate (D4) [m/s]', '.'),
                   ('centralised_speed', '|centralised motion| (for scale) [m/s]', '-')),
         'agreed motion against the centralised solution from the true state'),
        (axes[2], (('estimation_error', 'agreed estimate - true positions [m]', '.'),
                   ('shape_error', 'the same without the mean offset [m]', '.')),
         'estimation error'))
    for ax, curves, title in panels:
        for key, label, style in curves:
            y = np.asarray(table[key], dtype=float)
            ok = np.isfinite(y)
            if ok.any():
                ax.semilogy(t[ok], np.maximum(y[ok], floor), style, ms=3, lw=0.8, label=label)
        if held.any():
            lo = ax.get_ylim()[0] if ax.has_data() else floor
            ax.plot(t[held], np.full(held.sum(), lo), '|', color='tab:red', ms=8,
                    label='cycle held')
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3, which='both')
        if ax.has_data():
            ax.legend(fontsize=7, loc='best')
    axes[-1].set_xlabel('cycle start [s, sim time]')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def analyze_convergence(run: str | Path, robot: Any, out: str | Path | None = None,
                        log: CycleLog | None = None) -> tuple[dict, dict]:
    """Read the run's cycles, compute :func:`cycle_table` and its summary; with ``out`` also
    write ``out/convergence.png``. Returns ``(summary, table)``."""
    from roller_node.replay import node_parameters
    overrides = run_module_params(run)
    params = node_parameters(overrides, strict=False)
    log = log if log is not None else read_cycle_log(run, measurements=False)
    table = cycle_table(log, robot, params)
    summary = summarize_convergence(table, log, params, overrides)
    if out is not None:
        summary['plot'] = str(plot_convergence(table, Path(out) / 'convergence.png'))
    return summary, table
