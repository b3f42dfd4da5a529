"""The run's PNG plots: centre-of-mass path (fig. 2.13), constraint margins (fig. 2.6), ADMM
residual per iteration (fig. 4.4), roller positions and commands."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .consensus import iteration_disagreement
from .load import RunData
from .margins import MARGIN_UNITS
from .summary import _agent_key

__all__ = ['write_plots', 'plot_com_path', 'plot_constraints', 'plot_admm', 'plot_rollers']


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
