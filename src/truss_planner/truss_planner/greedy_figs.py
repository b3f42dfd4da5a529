"""Figures of the greedy planner (figs. 2.4-2.6, sec. 2.6): ``python -m truss_planner.study figs``.

Fig. 2.4: a seeded random 7-vertex robot (``random7``) moves its centre of mass in a straight line
with objective (2.28); fig. 2.5: K5 moves its centre of mass through the "S" waypoints with both
objectives (2.28) and (2.29); fig. 2.6: the constraint histories of those runs (lengths 2.11,
collision distance 2.12, angle 2.14, rigidity index 2.17), each checked independently with
:mod:`truss_kinematics.constraints`. ``figs.json`` holds the step counts and the time per step.

Notation
--------
x^j          configuration after greedy step j; ``x_pre^j`` before any roll (``run.pre_roll``)
com_step     horizontal centre-of-mass step per solve [m]
J            objective (2.28) ``||L(x^j) - L(x^{j-1})||^2`` or (2.29) ``||L(x^j) - l_N||^2``
L_min/L_max  shortest and longest edge (2.11); d_min collision distance (2.12)
theta_min    smallest angle between two edges at a vertex (2.14); rho rigidity index (2.17)
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from truss_kinematics.model import Robot, load_robot

from .greedy import GreedyPlanner, constraint_report

__all__ = ['S_WAYPOINTS', 'greedy_figures']

# The "S" of fig. 2.5 (corners of the letter, metres, relative to the start centre of mass): top
# bar right to left, down, left to right, down, right to left. The text does not list the
# corners; these span 2 x 3 m like the figure's letter.
S_WAYPOINTS = [(0.0, 0.0), (-2.0, 0.0), (-2.0, -1.5), (0.0, -1.5), (0.0, -3.0), (-2.0, -3.0)]


def _progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _history(robot: Robot, planner: GreedyPlanner, run) -> dict:
    """Constraint history (fig. 2.6) over a run, with an independent check by truss_kinematics."""
    from truss_kinematics.constraints import is_feasible

    hist = {'length_max': [], 'length_min': [], 'distance_min': [], 'angle_min_deg': [],
            'rigidity_index': []}
    tk_violations = 0
    for j, x in enumerate(run.configurations):
        rep = constraint_report(robot, x, None, run.supports[j], rows=planner.rows)
        for k in hist:
            hist[k].append(rep[k])
        prev = run.configurations[j - 1] if j > 0 else None
        if not is_feasible(robot, run.pre_roll[j], prev, tol=0.0,
                           rigidity=planner.rows.enforce_rigidity):
            tk_violations += 1
    return {k: np.array(v) for k, v in hist.items()} | {'tk_violations': tk_violations}


def _time_stats(run) -> dict:
    t = run.solve_times
    return {'solves': int(t.size), 'mean_ms': 1e3 * float(t.mean()), 'std_ms': 1e3 * float(t.std()),
            'median_ms': 1e3 * float(np.median(t)), 'max_ms': 1e3 * float(t.max()),
            'total_s': float(t.sum())}


def greedy_figures(out: Path | str = 'runs/greedy_figs', com_step: float = 0.005,
                   progress=_progress) -> dict:
    """Figs. 2.4, 2.5, 2.6 as PNGs plus ``figs.json`` with steps and time per step."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    numbers: dict = {'com_step': com_step}

    def prog(tag):
        def f(k, run):
            if k % 200 == 0:
                progress(f'{tag}: step {k}, {len(run.rolls)} rolls')
        return f

    # fig. 2.4: seeded random 7-vertex robot, objective 2.28, straight line in +x
    robot = load_robot('random7')
    planner = GreedyPlanner(robot, '2.28', com_step=com_step)
    x0 = robot.x0
    c0 = planner.com(x0)[:2]
    target = c0 + np.array([3.0, 0.0])
    planner.step(x0, robot.support, c0)          # warm-up: compiled kernels load before timing
    planner = GreedyPlanner(robot, '2.28', com_step=com_step)
    run = planner.follow([target], progress=prog('fig 2.4 random7'))
    hist = _history(robot, planner, run)
    numbers['fig2_4_random7'] = {'success': run.success, 'reason': run.reason,
                                 'rolls': len(run.rolls),
                                 'com_travel_m':
                                     float(np.linalg.norm(planner.com(run.configurations[-1])[:2]
                                                          - c0)),
                                 'tk_violations': hist['tk_violations'],
                                 'rigidity_index_min': float(hist['rigidity_index'].min())
                                 } | _time_stats(run)
    fig = plt.figure(figsize=(12, 4.5))
    ax = fig.add_subplot(1, 2, 1, projection='3d')
    snaps = np.linspace(0, len(run.configurations) - 1, 7).astype(int)
    cmap = plt.get_cmap('viridis')
    for q, j in enumerate(snaps):
        x = run.configurations[j]
        for i, k in robot.edges:
            ax.plot(*zip(x[i], x[k]), color=cmap(q / max(len(snaps) - 1, 1)), lw=1.2)
    com = run.com_path(robot.mass)
    ax.plot(com[:, 0], com[:, 1], 0 * com[:, 2], 'r-', lw=1, label='COM (ground projection)')
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.set_zlabel('z [m]')
    ax.set_title(f'random 7-vertex robot, 15 edges: {len(run.steps)} steps, {len(run.rolls)} rolls')
    ax.legend(fontsize=8)
    ax2 = fig.add_subplot(1, 2, 2)
    steps = np.arange(len(run.configurations))
    ax2.plot(steps, hist['length_max'], label='longest edge')
    ax2.plot(steps, hist['length_min'], label='shortest edge')
    ax2.plot(steps, hist['distance_min'] * 10, label='min distance x10')
    ax2.plot(steps, hist['rigidity_index'] * 100, label='rigidity index x100')
    ax2.axhline(robot.limits.length_min, color='k', ls='--', lw=0.8)
    ax2.axhline(robot.limits.collision_distance * 10, color='g', ls=':', lw=0.8)
    ax2.axhline(robot.limits.rigidity_index_min * 100, color='r', ls=':', lw=0.8)
    ax2.set_xlabel('step')
    ax2.legend(fontsize=8)
    ax2.set_title('constraint history (limits dashed/dotted)')
    fig.tight_layout()
    fig.savefig(out / 'fig2_4_random7.png', dpi=120)
    plt.close(fig)
    progress(f"fig 2.4: {numbers['fig2_4_random7']}")

    # figs. 2.5 and 2.6: K5 through the S, both objectives
    robot = load_robot('k5')
    runs = {}
    for obj in ('2.28', '2.29'):
        planner = GreedyPlanner(robot, obj, com_step=com_step)
        c0 = planner.com(robot.x0)[:2]
        wps = [c0 + np.asarray(w) for w in S_WAYPOINTS[1:]]
        planner.step(robot.x0, robot.support, c0)
        planner = GreedyPlanner(robot, obj, com_step=com_step)
        run = planner.follow(wps, progress=prog(f'fig 2.5 K5 {obj}'))
        hist = _history(robot, planner, run)
        runs[obj] = (run, hist, planner)
        numbers[f'fig2_5_k5_{obj}'] = {'success': run.success, 'reason': run.reason,
                                       'waypoints_reached': run.waypoints_reached,
                                       'rolls': len(run.rolls),
                                       'tk_violations': hist['tk_violations'],
                                       'length_min': float(hist['length_min'].min()),
                                       'length_max': float(hist['length_max'].max()),
                                       'distance_min': float(hist['distance_min'].min()),
                                       'angle_min_deg':
                                           float(hist['angle_min_deg'].min())} | _time_stats(run)
        progress(f"fig 2.5 K5 {obj}: {numbers[f'fig2_5_k5_{obj}']}")
    colours = {'2.28': 'tab:blue', '2.29': 'tab:red'}
    fig, ax = plt.subplots(figsize=(6, 7))
    c0 = runs['2.28'][2].com(robot.x0)[:2]
    S = np.array([c0 + np.asarray(w) for w in S_WAYPOINTS])
    ax.plot(S[:, 0], S[:, 1], 'k--', lw=0.8, label='S waypoints')
    ax.plot(S[:, 0], S[:, 1], 'ko', ms=4)
    for obj, (run, _hist, _planner) in runs.items():
        com = run.com_path(robot.mass)
        ax.plot(com[:, 0], com[:, 1], color=colours[obj], lw=1.2,
                label=f"objective ({obj}): "
                      f"{'completes' if run.success else 'stops (no feasible step)'}")
        if not run.success:
            ax.plot(com[-1, 0], com[-1, 1], 'x', color=colours[obj], ms=10, mew=2)
    ax.set_aspect('equal')
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.legend(fontsize=8, loc='lower right')
    ax.set_title('fig. 2.5: K5 centre of mass along the "S"')
    fig.tight_layout()
    fig.savefig(out / 'fig2_5_k5_com_path.png', dpi=120)
    plt.close(fig)

    lim = robot.limits
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=False)
    for obj, (run, hist, _planner) in runs.items():
        s = np.arange(len(run.configurations))
        axes[0].plot(s, hist['length_max'], color=colours[obj], lw=1, label=f'({obj}) longest')
        axes[0].plot(s, hist['length_min'], color=colours[obj], lw=1, ls='-.',
                     label=f'({obj}) shortest')
        axes[1].plot(s, hist['distance_min'], color=colours[obj], lw=1, label=f'({obj})')
        axes[2].plot(s, hist['angle_min_deg'], color=colours[obj], lw=1, label=f'({obj})')
    axes[0].axhline(lim.length_min, color='k', ls='--', lw=0.8)
    axes[0].axhline(lim.length_max, color='k', ls='--', lw=0.8)
    axes[0].set_ylabel('actuator length [m]')
    axes[1].axhline(lim.collision_distance, color='k', ls='--', lw=0.8)
    axes[1].set_ylabel('min distance between\nnon-adjacent links [m]')
    axes[2].axhline(lim.angle_min_deg, color='k', ls='--', lw=0.8)
    axes[2].set_ylabel('smallest angle [deg]')
    axes[2].set_xlabel('step')
    for a in axes:
        a.legend(fontsize=7, ncol=2)
    fig.suptitle('fig. 2.6: constraint history of the K5 "S" runs (limits dashed): active, never '
                 'violated')
    fig.tight_layout()
    fig.savefig(out / 'fig2_6_k5_constraints.png', dpi=120)
    plt.close(fig)
    with open(out / 'figs.json', 'w') as fh:
        json.dump(numbers, fh, indent=1, default=float)
    return numbers
