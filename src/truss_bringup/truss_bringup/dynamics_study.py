"""Sec. 2.9 reproduced: quasistatic gait plans executed with PID control on the dynamic model
(fig. 2.15).

Command (``python -m truss_bringup.dynamics_study`` or ``./trussbot dynamics``)::

    dynamics [--gaits k5_roll k5_evert octahedron_roll] [--times 1 2 3 4 6 8 10 15 20]
             [--out runs/dynamics] [--kp 2000] [--ki 2000] [--kd 200] [--drive-inertia 0.05]
             [--control-period 0.01]

Protocol (sec. 2.9). Each stored gait primitive of fig. 2.8 (``config/gaits/``: the K5 rolling
and everting gaits and the octahedron's rolling gait, linear-actuator robots) is scaled so that
its longest actuator at the start is 1 m and every node has a mass of 1 kg. The plan is the
primitive's knot configurations spread uniformly over the execution time ``T`` with node
positions interpolated linearly between knots (as in sec. 2.8); the inverse kinematics turn it
into desired actuator lengths ``L_d(t) = L(x_plan(t))`` and rates (the slope over each control
period), which every actuator tracks with its own PID, eq. 2.41, on the MuJoCo model of
:mod:`truss_sim.dynamics` (1 kg point masses, actuators along the edges, ground contact with
friction 0.8, gravity; the robot starts in the plan's first configuration, settled under
gravity). Nothing makes it tip but gravity. The error at time t is the mean over the nodes of
``|x_i(t) - x_plan,i(t)|``; as in the text it is not counted while fewer than three nodes touch
the ground (the roll, which the quasistatic plan does not model). Fig. 2.15 plots the average
of the counted error against ``T``.

Outputs in ``--out``: ``fig2_15.png`` (error over normalised time for every ``T``, one panel per
gait, and the average error against ``T`` with the dissertation's 1 cm at 6 s),
``results.json`` (every run: error series, counted fraction, tips, final support, wall time) and
``table.md``; the table is also printed.

The PID gains are not printed in the text ("the exact magnitude of the error will depend on the
tuning of the controller"): the defaults here are ``kp = 2000 N/m``, ``kd = 200 N s/m``, ``ki =
2000 N/(m s)`` for the 1 kg nodes (``docs/errata.md``); each drive's inertia (0.05 kg) stands in
for the massless actuators of eq. 2.42.

Notation
--------
X^j        knot configurations of the primitive, scaled, shape (K, n, 3)
T          execution time of the whole primitive [s]
x_plan(t)  planned node positions (linear between knots ``t_j = j T / (K - 1)``), (n, 3)
L_d(t)     planned actuator lengths ``L(x_plan(t))``, (m,)
e(t)       mean node error ``mean_i |x_i(t) - x_plan,i(t)|`` [m]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from truss_kinematics.model import Robot, robot_from_dict
from truss_kinematics.rigidity import edge_lengths
from truss_planner.gait.common import gait_dir
from truss_planner.gait.primitive import GaitPrimitive, load_gait
from truss_sim.core import SimConfig
from truss_sim.dynamics import DynamicsConfig, DynamicSimulator

__all__ = ['FIG_2_8_GAITS', 'DEFAULT_TIMES', 'GaitRun', 'gait_robot', 'plan_position',
           'execute', 'sweep', 'plot_fig_2_15', 'main']

FIG_2_8_GAITS = ('k5_roll', 'k5_evert', 'octahedron_roll')
DEFAULT_TIMES = (1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 10.0, 15.0, 20.0)
#: what the text reports (sec. 2.9): average error below 1 cm for execution times of 6 s or more
DISSERTATION = {'error_m': 0.01, 'from_time_s': 6.0}


@dataclass
class GaitRun:
    """One execution of a primitive on the dynamic model.

    Attributes
    ----------
    gait : str
    T : float
        Execution time [s].
    t : ndarray, shape (S,)
        Sample times [s] (every control period).
    error : ndarray, shape (S,)
        Mean node error ``e(t)`` [m].
    counted : ndarray of bool, shape (S,)
        At least three nodes on the ground.
    tips : list of tuple
        (time, old support, new support) of every tip.
    final_support, planned_support : tuple of int
        Support at the end, and the plan's last support.
    wall_s : float
    """

    gait: str
    T: float
    t: np.ndarray
    error: np.ndarray
    counted: np.ndarray
    tips: list = field(default_factory=list)
    final_support: tuple = ()
    planned_support: tuple = ()
    wall_s: float = 0.0

    @property
    def mean_error(self) -> float:
        """Average of the counted error [m] (fig. 2.15)."""
        return float(self.error[self.counted].mean()) if self.counted.any() else float('nan')

    @property
    def max_error(self) -> float:
        return float(self.error[self.counted].max()) if self.counted.any() else float('nan')

    @property
    def counted_fraction(self) -> float:
        return float(self.counted.mean())

    @property
    def reached_planned_support(self) -> bool:
        return set(self.final_support) == set(self.planned_support)

    def summary(self) -> dict:
        return {'gait': self.gait, 'T': self.T, 'mean_error_m': self.mean_error,
                'max_error_m': self.max_error, 'counted_fraction': self.counted_fraction,
                'tips': len(self.tips), 'final_support': list(self.final_support),
                'planned_support': list(self.planned_support),
                'reached_planned_support': self.reached_planned_support, 'wall_s': self.wall_s}


def gait_robot(prim: GaitPrimitive, node_mass: float = 1.0,
               longest: float = 1.0) -> tuple[Robot, np.ndarray]:
    """The robot of a primitive scaled as in sec. 2.9, and its scaled knots.

    Parameters
    ----------
    prim : GaitPrimitive
    node_mass : float
        Mass of every node [kg].
    longest : float
        Length of the longest actuator in the first configuration [m].

    Returns
    -------
    robot : Robot
        The first configuration as the robot file (support of knot 0, ``mass.per_node``).
    X : ndarray, shape (K, n, 3)
        Knot configurations scaled by ``longest / max L(X^0)``.
    """
    X0 = prim.configurations[0]
    scale = longest / float(edge_lengths(X0, prim.edges).max())
    X = prim.configurations * scale
    robot = robot_from_dict({
        'name': prim.name, 'dim': 3, 'nodes': X[0].tolist(), 'edges': prim.edges.tolist(),
        'support': [int(v) for v in prim.support[0]],
        'mass': {'per_node': [float(node_mass)] * X.shape[1]},
        'limits': {'length_min': 0.01, 'length_max': 100.0}}, source=f'<gait {prim.name}>')
    return robot, X


def plan_position(X: np.ndarray, T: float, t: float) -> np.ndarray:
    """``x_plan(t)``: knots at ``t_j = j T / (K - 1)``, linear in between, held after ``T``.

    Parameters
    ----------
    X : ndarray, shape (K, n, 3)
    T : float
    t : float

    Returns
    -------
    ndarray, shape (n, 3)
    """
    K = X.shape[0]
    u = min(max(t / T, 0.0), 1.0) * (K - 1)
    j = min(int(np.floor(u)), K - 2)
    a = u - j
    return (1.0 - a) * X[j] + a * X[j + 1]


def execute(prim: GaitPrimitive, T: float, dynamics: DynamicsConfig,
            control_period: float = 0.01) -> GaitRun:
    """Run one primitive in ``T`` seconds on the dynamic model (module docstring).

    Parameters
    ----------
    prim : GaitPrimitive
    T : float
        Execution time [s], > 0.
    dynamics : DynamicsConfig
        Gains, drive inertia, time step (``total_mass`` is ignored: 1 kg nodes).
    control_period : float
        Period at which ``L_d`` is sampled [s]; between samples it ramps linearly.

    Returns
    -------
    GaitRun
    """
    if not (T > 0.0 and np.isfinite(T)):
        raise ValueError(f'T: execution time must be a positive number of seconds, got {T!r}')
    if not (control_period > 0.0 and np.isfinite(control_period)):
        raise ValueError(f'control_period: must be positive, got {control_period!r}')
    robot, X = gait_robot(prim)
    sim = DynamicSimulator(robot, SimConfig(), dynamics, masses=np.ones(robot.n))
    edges = np.asarray(robot.edges)
    n = int(round(T / control_period))
    dt = T / n
    ts, errs, counted = np.zeros(n), np.zeros(n), np.zeros(n, dtype=bool)
    tips = []
    wall = time.perf_counter()
    for i in range(1, n + 1):
        t = i * dt
        x_plan = plan_position(X, T, t)
        res = sim.step_reference(edge_lengths(x_plan, edges), dt)
        if not res.accepted:
            raise RuntimeError(f'{prim.name}, T = {T:g} s: {res.reason}')
        tips += [(ev.time, ev.old_support, ev.new_support) for ev in res.tips]
        st = sim.state
        ts[i - 1] = t
        errs[i - 1] = float(np.linalg.norm(st.x - x_plan, axis=1).mean())
        counted[i - 1] = int(st.contact.sum()) >= 3
    return GaitRun(gait=prim.name, T=float(T), t=ts, error=errs, counted=counted, tips=tips,
                   final_support=tuple(sim.support),
                   planned_support=tuple(int(v) for v in prim.support[-1]),
                   wall_s=time.perf_counter() - wall)


def sweep(gaits: dict[str, GaitPrimitive], times, dynamics: DynamicsConfig,
          control_period: float = 0.01, progress=None) -> list[GaitRun]:
    """:func:`execute` every gait for every execution time (one at a time)."""
    runs = []
    for name, prim in gaits.items():
        for T in times:
            run = execute(prim, float(T), dynamics, control_period)
            runs.append(run)
            if progress is not None:
                progress(f'{name:16s} T = {T:5.1f} s: average error {run.mean_error * 100:.2f} cm '
                         f'(counted {run.counted_fraction * 100:.0f} %, {len(run.tips)} tips, '
                         f'{run.wall_s:.1f} s)')
    return runs


def plot_fig_2_15(runs: list[GaitRun], path: Path) -> Path:
    """Fig. 2.15: error over normalised time per gait, and average error against ``T``."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    gaits = list(dict.fromkeys(r.gait for r in runs))
    times = sorted({r.T for r in runs})
    fig, axes = plt.subplots(1, len(gaits) + 1, figsize=(4.2 * (len(gaits) + 1), 3.8))
    cmap = plt.get_cmap('viridis')
    for ax, g in zip(axes, gaits):
        for r in (r for r in runs if r.gait == g):
            c = cmap(times.index(r.T) / max(len(times) - 1, 1))
            e = np.where(r.counted, r.error * 100.0, np.nan)      # gaps: fewer than 3 feet down
            ax.plot(r.t / r.T, e, color=c, lw=1.2, label=f'{r.T:g} s')
        ax.set_title(g)
        ax.set_xlabel('t / T')
        ax.set_ylabel('mean node error [cm]')
        ax.grid(alpha=0.3)
    axes[0].legend(title='T', fontsize=7, ncol=2)
    ax = axes[-1]
    for g in gaits:
        rs = sorted((r for r in runs if r.gait == g), key=lambda r: r.T)
        ax.plot([r.T for r in rs], [r.mean_error * 100.0 for r in rs], 'o-', label=g)
    ax.axhline(DISSERTATION['error_m'] * 100.0, color='k', ls='--', lw=0.8)
    ax.axvline(DISSERTATION['from_time_s'], color='k', ls=':', lw=0.8)
    ax.set_xlabel('execution time T [s]')
    ax.set_ylabel('average error [cm]')
    ax.set_title('fig. 2.15 (dashed: 1 cm, dotted: 6 s)')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _table(runs: list[GaitRun]) -> str:
    gaits = list(dict.fromkeys(r.gait for r in runs))
    times = sorted({r.T for r in runs})
    lines = ['| gait | ' + ' | '.join(f'T = {T:g} s' for T in times) + ' |',
             '| --- |' + ' --- |' * len(times)]
    for g in gaits:
        by_t = {r.T: r for r in runs if r.gait == g}
        cells = []
        for T in times:
            r = by_t.get(T)
            cells.append('' if r is None else f'{r.mean_error * 100:.2f}'
                         + ('' if r.reached_planned_support else ' (!)'))
        lines.append(f'| {g} | ' + ' | '.join(cells) + ' |')
    lines.append('')
    lines.append('Average mean node error [cm] while at least three nodes touch the ground; '
                 '(!): did not end on the planned support.')
    return '\n'.join(lines)


def _verdict(runs: list[GaitRun]) -> list[str]:
    out = []
    for g in dict.fromkeys(r.gait for r in runs):
        slow = [r for r in runs if r.gait == g and r.T >= DISSERTATION['from_time_s']]
        if not slow:
            continue
        worst = max(r.mean_error for r in slow)
        ok = worst < DISSERTATION['error_m'] and all(r.reached_planned_support for r in slow)
        out.append(f'{g}: worst average error for T >= {DISSERTATION["from_time_s"]:g} s: '
                   f'{worst * 100:.2f} cm ({"below" if ok else "NOT below"} 1 cm, dissertation: '
                   'below 1 cm)')
    return out


def main(argv: list[str] | None = None) -> int:
    """Entry point (module docstring); exit status 0, 2 on bad arguments."""
    ap = argparse.ArgumentParser(prog='trussbot dynamics', description=__doc__.split('\n\n')[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--gaits', nargs='+', default=list(FIG_2_8_GAITS),
                    help='gait primitives (library names or files; default: those of fig. 2.8)')
    ap.add_argument('--times', nargs='+', type=float, default=list(DEFAULT_TIMES), metavar='T',
                    help='execution times [s]')
    ap.add_argument('--out', default='runs/dynamics', help='output folder')
    ap.add_argument('--kp', type=float, default=2000.0, help='PID proportional gain [N/m]')
    ap.add_argument('--ki', type=float, default=2000.0, help='PID integral gain [N/(m s)]')
    ap.add_argument('--kd', type=float, default=200.0, help='PID derivative gain [N s/m]')
    ap.add_argument('--drive-inertia', type=float, default=0.05,
                    help='inertia of each actuator drive [kg]')
    ap.add_argument('--timestep', type=float, default=0.001, help='physics time step [s]')
    ap.add_argument('--control-period', type=float, default=0.01,
                    help='period of the L_d samples [s]')
    a = ap.parse_args(argv)
    if any(not (T > 0.0) for T in a.times):
        ap.error('--times: execution times must be positive')
    try:
        dyn = DynamicsConfig(physics_timestep=a.timestep, pid_kp=a.kp, pid_ki=a.ki, pid_kd=a.kd,
                             drive_inertia=a.drive_inertia, total_mass=0.0,
                             edge_timeconst=max(0.002, 2.0 * a.timestep))
    except ValueError as exc:
        ap.error(str(exc))
    gaits = {}
    for g in a.gaits:
        path = Path(g) if g.endswith('.yaml') else gait_dir() / f'{g}.yaml'
        try:
            prim = load_gait(path)
        except Exception as exc:                        # noqa: BLE001 (GaitError, OSError)
            ap.error(f'--gaits: {exc}')
        if prim.tubes:
            ap.error(f'--gaits: {g} is a gait of an isoperimetric robot; sec. 2.9 runs the '
                     'linear-actuator gaits of fig. 2.8')
        gaits[prim.name] = prim
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    runs = sweep(gaits, a.times, dyn, a.control_period,
                 progress=lambda m: print(m, file=sys.stderr, flush=True))
    plot_fig_2_15(runs, out / 'fig2_15.png')
    table = _table(runs)
    (out / 'table.md').write_text(table + '\n')
    res = {'settings': {'kp': a.kp, 'ki': a.ki, 'kd': a.kd, 'drive_inertia': a.drive_inertia,
                        'timestep': a.timestep, 'control_period': a.control_period,
                        'node_mass_kg': 1.0, 'longest_actuator_m': 1.0,
                        'friction': dyn.friction},
           'dissertation': DISSERTATION, 'runs': [r.summary() for r in runs],
           'series': [{'gait': r.gait, 'T': r.T, 't': r.t.tolist(), 'error_m': r.error.tolist(),
                       'counted': r.counted.tolist()} for r in runs],
           'wall_s': time.perf_counter() - t0}
    with open(out / 'results.json', 'w') as fh:
        json.dump(res, fh, indent=1, default=float)
    print(table)
    for line in _verdict(runs):
        print(line)
    print(f'written: {out}/fig2_15.png, results.json, table.md ({res["wall_s"]:.0f} s)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
