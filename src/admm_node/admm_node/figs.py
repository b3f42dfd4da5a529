"""Reproduce the results of dissertation chapter 4 (figs. 4.2-4.5) with the admm_node library.

``python -m admm_node.figs [--fig 4.2|4.3|4.4|4.5|all] --out DIR [--seed S]`` (or
``./trussbot figs ...``) writes ``fig4_2.png`` ... ``fig4_5.png`` into DIR and prints the numbers.

- 4.2: octahedron (LAR, one agent per vertex) perturbed from unit edges (edge lengths
  1 + N(0, 0.25^2) m, realised by least squares with the feet on the ground), 200 ADMM
  iterations of relative-position (4.21) and relative-distance (4.22) estimation at three noise
  levels; mean node error of each and the wall time of the 200 iterations.
- 4.3: distance-based estimation from noisy initial guesses (sigma 0.1 to 1.6 m, 15 trials each,
  noise-free lengths): fraction of trials converging to the true shape (mean node error < 5 cm).
- 4.4: 2D truss of fig. 4.5, node 6 (index 5) commanded to 1 m/s in x, known only to agent 5,
  cost eq. 4.23: every agent's estimate of node 6's velocity, each agent's local constraint
  violation and the centralised cost of each agent's copy vs iteration, against the centralised
  solution.
- 4.5: the same robot moves its top node at 1 m/s in x for 2 s and back for 2 s, open loop:
  estimation (4.21, noisy relative positions) + control (4.25, k = 1, L_nom = initial lengths,
  bottom-left node fixed in x and y, bottom-centre in y, ground inequality for the other nodes)
  every 0.05 s, the agreed actuator rates applied to the true robot (eq. 2.5); noise 0
  (snapshots), 0.01, 0.25, 0.5 m.

The noise levels of fig. 4.2 and the convergence threshold of fig. 4.3 are not printed in the
text; the values used here are stated in the output.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from . import control as ctl
from . import estimation as est
from .centralized import solve_control, solve_distance, solve_quadratic, total_cost
from .graphs import vertex_graph
from .harness import Harness

__all__ = ['fig42', 'fig43', 'fig44', 'fig45', 'perturbed_octahedron', 'main']

FIG42_NOISE = (0.01, 0.05, 0.1)
FIG43_SIGMAS = (0.1, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 1.4, 1.6)
FIG43_TOL = 0.05
FIG45_NOISE = (0.01, 0.25, 0.5)


def _plt():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _load(name: str):
    from truss_kinematics.model import load_robot
    return load_robot(name)


def perturbed_octahedron(rng: np.random.Generator, sigma: float = 0.25):
    """Octahedron with unit edges, lengths perturbed by N(0, sigma^2) and realised by least
    squares with the three feet on the ground (sec. 4.6.1). Returns (robot, x_true (n, 3))."""
    r = _load('octahedron_lar')
    L0 = np.linalg.norm(r.x0[r.edges[:, 0]] - r.x0[r.edges[:, 1]], axis=1)
    x_unit = r.x0 / L0.mean()
    L_target = 1.0 + sigma * rng.standard_normal(r.m)
    L_target = np.clip(L_target, 0.4, None)
    anchors = est.foot_anchors(r.support, x_unit, 3)
    A, b = est.anchor_rows(anchors, r.n, 3)
    prob = est.DistanceProblem(r.n, 3, r.edges, L_target, A=A, b=b)
    x_true = solve_distance([prob], x_unit.reshape(-1)).reshape(r.n, 3)
    return r, x_true, x_unit


def _mean_error(x_est: np.ndarray, x_true: np.ndarray) -> float:
    return float(np.mean(np.linalg.norm(x_est.reshape(-1, 3) - x_true.reshape(-1, 3), axis=1)))


def fig42(out: Path, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    r, x_true, x_unit = perturbed_octahedron(rng)
    g = vertex_graph(r)
    anchors = est.foot_anchors(r.support, x_true, 3)
    rows = {'distances': [], 'relative_positions': []}
    for sigma in FIG42_NOISE:
        meas = est.measure_relative_positions(g, x_true, sigma, rng, r.support)
        # relative positions (4.21), closed-form local step
        probs = est.relative_position_problems(g, meas, anchors)
        h = Harness(probs, g, est.ESTIMATION_PARAMS)
        t = time.perf_counter()
        res = h.run(200, residuals=False)
        t_rel = time.perf_counter() - t
        x_rel = res.X.mean(0)
        rows['relative_positions'].append((sigma, _mean_error(x_rel, x_true), t_rel, x_rel,
                                           float(np.max(np.abs(res.X - solve_quadratic(probs))))))
        # distances (4.22), LM local step, from the nominal unit octahedron
        dprobs = est.distance_problems(g, meas, anchors)
        hd = Harness(dprobs, g, est.DISTANCE_PARAMS, lm_iterations=1)
        hd.reset(x_unit.reshape(-1))
        t = time.perf_counter()
        resd = hd.run(200, residuals=False)
        t_dist = time.perf_counter() - t
        x_dist = resd.X.mean(0)
        rows['distances'].append((sigma, _mean_error(x_dist, x_true), t_dist, x_dist,
                                  float(np.max(np.abs(resd.X - solve_distance(dprobs, x_dist))))))
    plt = _plt()
    fig = plt.figure(figsize=(12, 7.5))
    for row, key in enumerate(('distances', 'relative_positions')):
        for col, (sigma, err, _dt, x_est, _dcen) in enumerate(rows[key]):
            ax = fig.add_subplot(2, 3, row * 3 + col + 1, projection='3d')
            _draw3d(ax, x_true, r.edges, 'k--', 'true')
            _draw3d(ax, x_est.reshape(-1, 3), r.edges, 'C0-' if row else 'C3-', 'estimate')
            ax.set_title(f'{"distances (4.22)" if row == 0 else "rel. positions (4.21)"}\n'
                         f'noise {sigma} m: mean error {err * 100:.1f} cm', fontsize=9)
    fig.suptitle('Fig. 4.2: octahedron, 200 ADMM iterations')
    fig.tight_layout()
    fig.savefig(out / 'fig4_2.png', dpi=110)
    plt.close(fig)
    print('fig 4.2: octahedron, edges 1 + N(0, 0.25^2) m, 200 iterations, noise sigma per '
          'component [m]:')
    for key in ('relative_positions', 'distances'):
        for sigma, err, dt, _, dcen in rows[key]:
            print(f'  {key:18s} noise {sigma:5.2f}: mean node error {err:.4f} m, '
                  f'200 iterations {dt * 1e3:7.1f} ms, max |x_i - centralised| {dcen:.1e}')
    return rows


def _draw3d(ax, x, edges, style, label):
    for k, (a, b) in enumerate(edges):
        ax.plot(*np.stack([x[a], x[b]]).T, style, lw=1.2, label=label if k == 0 else None)
    ax.set_xticks([]), ax.set_yticks([]), ax.set_zticks([])


def fig43(out: Path, seed: int = 0, trials: int = 15, iterations: int = 400) -> dict:
    rng = np.random.default_rng(seed + 1)
    r, x_true, _ = perturbed_octahedron(np.random.default_rng(seed))
    g = vertex_graph(r)
    anchors = est.foot_anchors(r.support, x_true, 3)
    meas = est.measure_relative_positions(g, x_true, 0.0, rng, r.support)
    probs = est.distance_problems(g, meas, anchors)
    h = Harness(probs, g, est.DISTANCE_PARAMS, lm_iterations=1)
    frac = []
    wrong_example = None
    for sigma in FIG43_SIGMAS:
        ok = 0
        for _ in range(trials):
            x0 = x_true.reshape(-1) + sigma * rng.standard_normal(x_true.size)
            h.reset(x0)
            x_est = h.run(iterations, residuals=False).X.mean(0)
            err = _mean_error(x_est, x_true)
            if err < FIG43_TOL:
                ok += 1
            else:
                resid = sum(p.cost(x_est) for p in probs)
                if wrong_example is None or resid < wrong_example[1]:
                    wrong_example = (x_est.reshape(-1, 3), resid, err)
        frac.append(ok / trials)
    plt = _plt()
    fig = plt.figure(figsize=(13, 4.2))
    ax = fig.add_subplot(1, 3, 1)
    ax.plot(FIG43_SIGMAS, np.array(frac) * 100, 'o-')
    ax.set_xlabel('initial guess noise sigma [m]')
    ax.set_ylabel('converged to the true shape [%]')
    ax.set_ylim(-5, 105)
    ax.set_title('(A) distance-based estimation')
    ax = fig.add_subplot(1, 3, 2, projection='3d')
    _draw3d(ax, x_true, r.edges, 'k-', 'true')
    ax.set_title('(B) true configuration')
    ax = fig.add_subplot(1, 3, 3, projection='3d')
    _draw3d(ax, x_true, r.edges, 'k--', 'true')
    if wrong_example is not None:
        _draw3d(ax, wrong_example[0], r.edges, 'C3-', 'local minimum')
        ax.set_title(f'(C) another minimum, cost {wrong_example[1]:.1e}')
    fig.suptitle(f'Fig. 4.3: {trials} trials per level, {iterations} iterations')
    fig.tight_layout()
    fig.savefig(out / 'fig4_3.png', dpi=110)
    plt.close(fig)
    print(f'fig 4.3: distance-based estimation from noisy initial guesses, {trials} trials, '
          f'{iterations} iterations, converged = mean node error < {FIG43_TOL} m:')
    for s, f in zip(FIG43_SIGMAS, frac):
        print(f'  sigma {s:4.2f} m: {f * 100:5.1f} % converged')
    if wrong_example is not None:
        print(f'  example wrong solution: cost {wrong_example[1]:.2e}, mean error '
              f'{wrong_example[2]:.3f} m')
    return {'sigmas': FIG43_SIGMAS, 'fraction': frac}


def fig44(out: Path, seed: int = 0, iterations: int = 300) -> dict:
    r = _load('truss_fig45_2d')
    g = vertex_graph(r)
    spec = ctl.control_spec(r, cost='rate', inequalities=False)
    cmd = ctl.NodeVelocity(5, (1.0, 0.0))
    probs = ctl.control_problems(spec, g, r.x0, r.support, commands={5: [cmd]})
    x_star = solve_control(r, r.x0, r.support, [cmd], cost='rate', inequalities=False)
    J_star = total_cost(probs, x_star)
    h = Harness(probs, g, ctl.CONTROL_PARAMS)
    res = h.run(iterations, record=True)
    H = res.history                                           # (K+1, N, nv)
    v6 = H[:, :, 5 * 2]
    cost = np.array([[total_cost(probs, H[k, i]) for i in range(g.N)] for k in range(len(H))])
    viol = res.constraint
    plt = _plt()
    fig, axs = plt.subplots(1, 3, figsize=(14, 4))
    for i in range(g.N):
        axs[0].plot(v6[:, i], label=f'node {i + 1}')
        if probs[i].A.shape[0]:                               # agents holding constraints
            axs[1].semilogy(np.maximum(viol[:, i], 1e-16), label=f'node {i + 1}')
        axs[2].plot(cost[:, i], label=f'node {i + 1}')
    axs[0].axhline(x_star[10], color='k', ls='--', label='centralised')
    axs[2].axhline(J_star, color='k', ls='--', label='centralised')
    axs[0].set_title("(A) each node's estimate of node 6's x velocity [m/s]")
    axs[1].set_title('(B) max violation of local constraints')
    axs[2].set_title('(C) centralised cost of each estimate')
    axs[2].set_ylim(0, 3 * max(J_star, 1e-9))
    for ax in axs:
        ax.set_xlabel('iteration')
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / 'fig4_4.png', dpi=110)
    plt.close(fig)
    diff = float(np.max(np.abs(res.X - x_star)))
    print(f'fig 4.4: 2D truss, node 6 at 1 m/s in x (known to agent 6 only), cost 4.23, '
          f'{iterations} iterations:')
    print(f'  centralised: node 6 velocity {x_star[10]:.6f}, {x_star[11]:.6f} m/s, cost '
          f'{J_star:.6f}')
    print(f'  distributed: node 6 x velocity per agent {np.round(v6[-1], 6).tolist()}, '
          f'max |x_dot_i - x_dot*| {diff:.2e}, max constraint violation {viol[-1].max():.2e}, '
          f'cost per agent {np.round(cost[-1], 6).tolist()}')
    return {'x_star': x_star, 'diff': diff, 'cost': cost[-1], 'J_star': J_star}


def simulate_fig45(noise: float, rng: np.random.Generator, dt: float = 0.05,
                   T: float = 4.0, est_iterations: int = 100, ctl_iterations: int = 200):
    """Closed estimation + open-loop control of fig. 4.5; returns (times, top velocity (K, 2),
    top trajectory (K+1, 2), final x, snapshots)."""
    from truss_kinematics.rigidity import node_velocities
    r = _load('truss_fig45_2d')
    g = vertex_graph(r)
    top = 5
    # only the ground inequality (the text has none; estimates at 0.5 m noise are too rough for
    # the length/collision/angle limits of a 1 m truss)
    spec = ctl.control_spec(r, cost='nominal', k=1.0, inequalities=True, length_min=0.0,
                            length_max=np.inf, collision_distance=0.0, angle_min_deg=0.0)
    anchors = est.foot_anchors(r.support, r.x0, 2)
    x = r.x0.copy()
    h_est = None
    h_ctl = None
    steps = int(round(T / dt))
    vel, traj, snaps, times = [], [x[top].copy()], [x.copy()], []
    for s in range(steps):
        t = s * dt
        v_cmd = (1.0, 0.0) if t < T / 2 else (-1.0, 0.0)
        meas = est.measure_relative_positions(g, x, noise, rng, r.support)
        probs = est.relative_position_problems(g, meas, anchors)
        if h_est is None:
            h_est = Harness(probs, g, est.ESTIMATION_PARAMS)
            h_est.reset(r.x0.reshape(-1))
        else:
            h_est.set_problems(probs)                          # warm start across cycles
        X_hat = h_est.run(est_iterations, residuals=False).X
        cprobs = [ctl.agent_control_problem(
            spec, g, a, X_hat[a], support=r.support, contact=a in r.support,
            commands=[ctl.NodeVelocity(top, v_cmd)] if a == top else ())
            for a in range(g.N)]
        if h_ctl is None:
            h_ctl = Harness(cprobs, g, ctl.CONTROL_PARAMS)
        else:
            h_ctl.set_problems(cprobs)
        X_dot = h_ctl.run(ctl_iterations, residuals=False).X
        # each vertex commands the edges it owns from its own copies
        L_dot = np.zeros(r.m)
        for a in range(g.N):
            owned = [k for k in range(r.m) if r.edge_owner(k) == a]
            L_dot[owned] = ctl.actuator_rates(X_hat[a].reshape(r.n, 2), r.edges, X_dot[a], owned)
        x_dot_true = node_velocities(x, r.edges, r.support, L_dot)
        x = x + dt * x_dot_true
        vel.append(x_dot_true[top].copy())
        traj.append(x[top].copy())
        times.append(t)
        if s % 10 == 9:
            snaps.append(x.copy())
    return np.array(times), np.array(vel), np.array(traj), x, snaps, r


def fig45(out: Path, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    runs = {}
    for noise in (0.0,) + FIG45_NOISE:
        runs[noise] = simulate_fig45(noise, rng)
    plt = _plt()
    fig, axs = plt.subplots(2, 2, figsize=(12, 8))
    t, v, tr, xf, snaps, r = runs[0.0]
    for k, xs in enumerate(snaps):
        c = plt.cm.viridis(k / max(len(snaps) - 1, 1))
        for a, b in r.edges:
            axs[0, 0].plot(*np.stack([xs[a], xs[b]]).T, color=c, lw=1)
    axs[0, 0].plot(tr[:, 0], tr[:, 1], 'k:', lw=1)
    axs[0, 0].set_title('(A) snapshots, no noise (every 0.5 s)')
    axs[0, 0].set_aspect('equal')
    for noise in FIG45_NOISE:
        t, v, tr, xf, _, _ = runs[noise]
        axs[0, 1].plot(t, v[:, 0], label=f'noise {noise} m')
        axs[1, 1].plot(t, v[:, 1], label=f'noise {noise} m')
        line, = axs[1, 0].plot(tr[:, 0], tr[:, 1], label=f'noise {noise} m')
        for a, b in r.edges:
            axs[1, 0].plot(*np.stack([xf[a], xf[b]]).T, color=line.get_color(), lw=0.8, alpha=0.6)
    t, v, tr, xf, _, _ = runs[0.0]
    axs[0, 1].plot(t, v[:, 0], 'k--', label='no noise')
    axs[1, 1].plot(t, v[:, 1], 'k--', label='no noise')
    axs[1, 0].plot(tr[:, 0], tr[:, 1], 'k--', label='no noise')
    axs[0, 1].set_title('(B) top node x velocity [m/s]')
    axs[1, 1].set_title('(D) top node y velocity [m/s]')
    axs[1, 0].set_title('(C) top node trajectories and final shapes')
    axs[1, 0].set_aspect('equal')
    for ax in (axs[0, 1], axs[1, 1]):
        ax.set_xlabel('t [s]')
    for ax in (axs[0, 1], axs[1, 0], axs[1, 1]):
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / 'fig4_5.png', dpi=110)
    plt.close(fig)
    print('fig 4.5: top node 1 m/s in x for 2 s then back, 0.05 s cycles (100 est + 200 control '
          'iterations, warm-started), cost 4.25:')
    out_rows = {}
    for noise, (t, v, tr, _xf, _, _r) in runs.items():
        err_v = float(np.sqrt(np.mean((v - np.where(t[:, None] < 2.0, [1.0, 0.0], [-1.0, 0.0]))
                                      ** 2)))
        ret = float(np.linalg.norm(tr[-1] - tr[0]))
        print(f'  noise {noise:4.2f} m: rms top-velocity error {err_v:.3f} m/s, top node ends '
              f'{ret:.3f} m from its start, max |y| excursion '
              f'{np.max(np.abs(tr[:, 1] - tr[0, 1])):.3f} m')
        out_rows[noise] = (err_v, ret)
    return out_rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(prog='python -m admm_node.figs',
                                 description='Reproduce figs. 4.2-4.5 (PNG + numbers).')
    ap.add_argument('--fig', default='all', choices=['4.2', '4.3', '4.4', '4.5', 'all'])
    ap.add_argument('--out', default='runs/figs', help='output directory for the PNGs')
    ap.add_argument('--seed', type=int, default=0)
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    todo = ['4.2', '4.3', '4.4', '4.5'] if a.fig == 'all' else [a.fig]
    for f in todo:
        t = time.perf_counter()
        {'4.2': fig42, '4.3': fig43, '4.4': fig44, '4.5': fig45}[f](out, a.seed)
        print(f'  -> {out / ("fig" + f.replace(".", "_") + ".png")} '
              f'({time.perf_counter() - t:.1f} s)')


if __name__ == '__main__':
    main()
