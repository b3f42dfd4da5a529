"""Benchmark of truss_kinematics against plain-loop references measured in the same run.

For K5, the octahedron and a 50-vertex random minimally rigid robot (sec. 2.6.4 generator, seed 1)
it times, best of several repeats:

- ``R``: the scaled rigidity matrix (eq. 2.3), vectorised vs a per-entry Python loop;
- ``H-solve``: ``node_velocities`` (H = [R; C], eq. 2.5) vs H built by loops + the same solve;
- ``constraints``: all constraints with their Jacobian (eqs. 2.11-2.19) vs per-edge / per-pair /
  per-triple Python loops (same formulas, same rigidity eigen-decomposition).

Each reference result is checked against the vectorised one before timing. Prints the times and
the ratio reference / vectorised (higher is better). Run:
``source scripts/env.sh && python bench/bench_kinematics.py``.
"""
from __future__ import annotations

import os

# One BLAS thread: on this shared 2-core machine a multithreaded OpenBLAS makes a 150x150 solve
# ~100x slower (measured: 210-480 ms vs 2.6 ms). Must be set before numpy is imported.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
os.environ.setdefault('OMP_NUM_THREADS', '1')

import math  # noqa: E402
import sys  # noqa: E402
import time
from pathlib import Path

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'src' / 'truss_kinematics'))

from truss_kinematics.constraints import angle_triples, collision_pairs, constraints  # noqa: E402
from truss_kinematics.model import Limits, load_robot  # noqa: E402
from truss_kinematics.random_robot import random_minimally_rigid  # noqa: E402
from truss_kinematics.rigidity import (  # noqa: E402
    contact_coordinates, node_velocities, rigidity_index_gradient, rigidity_matrix)

ROBOTS = Path(__file__).resolve().parents[1] / 'src' / 'truss_kinematics' / 'config' / 'robots'


# ---------------------------------------------------------------------------------------------
# plain-loop references

def R_loop(x, edges):
    n, d = x.shape
    R = np.zeros((len(edges), n * d))
    for k, (i, j) in enumerate(edges):
        L = math.sqrt(sum((x[i, c] - x[j, c]) ** 2 for c in range(d)))
        for c in range(d):
            R[k, i * d + c] = (x[i, c] - x[j, c]) / L
            R[k, j * d + c] = (x[j, c] - x[i, c]) / L
    return R


def H_solve_loop(x, edges, support, L_dot):
    n, d = x.shape
    R = R_loop(x, edges)
    coords = contact_coordinates(support, d, True, x)
    C = np.zeros((len(coords), n * d))
    for r, (v, j) in enumerate(coords):
        C[r, v * d + j] = 1.0
    H = np.vstack([R, C])
    rhs = np.concatenate([L_dot, np.zeros(len(coords))])
    if H.shape[0] == H.shape[1]:
        return np.linalg.solve(H, rhs).reshape(n, d)
    return np.linalg.lstsq(H, rhs, rcond=None)[0].reshape(n, d)


def _seg(p1, q1, p2, q2):
    d1 = [q1[c] - p1[c] for c in range(len(p1))]
    d2 = [q2[c] - p2[c] for c in range(len(p1))]
    r = [p1[c] - p2[c] for c in range(len(p1))]

    def dot(u, v):
        return sum(a * b for a, b in zip(u, v))
    a, e, f, c, b = dot(d1, d1), dot(d2, d2), dot(d2, r), dot(d1, r), dot(d1, d2)
    den = a * e - b * b
    s = 0.0 if den <= 1e-12 * a * e else min(max((b * f - c * e) / den, 0.0), 1.0)
    t = (b * s + f) / e
    if t < 0.0:
        t, s = 0.0, min(max(-c / a, 0.0), 1.0)
    elif t > 1.0:
        t, s = 1.0, min(max((b - c) / a, 0.0), 1.0)
    diff = [p1[k] + s * d1[k] - p2[k] - t * d2[k] for k in range(len(p1))]
    return math.sqrt(dot(diff, diff)), s, t, diff


def constraints_loop(robot, x, x_prev):
    n, d = x.shape
    lim = robot.limits
    edges = robot.edges.tolist()
    rows_g, rows_J = [], []

    def new_row():
        return np.zeros(n * d)

    for bound in ('min', 'max'):
        for i, j in edges:
            L2 = sum((x[i, c] - x[j, c]) ** 2 for c in range(d))
            row = new_row()
            sgn = -1.0 if bound == 'min' else 1.0
            for c in range(d):
                row[i * d + c] = sgn * 2.0 * (x[i, c] - x[j, c])
                row[j * d + c] = -sgn * 2.0 * (x[i, c] - x[j, c])
            rows_g.append(lim.length_min ** 2 - L2 if bound == 'min' else L2 - lim.length_max ** 2)
            rows_J.append(row)
    for ka, kb in collision_pairs(robot.edges, n).tolist():
        i, j = edges[ka]
        k, l = edges[kb]
        dist, s, t, diff = _seg(x[i], x[j], x[k], x[l])
        row = new_row()
        if dist > 1e-12:
            for c in range(d):
                nc = diff[c] / dist
                row[i * d + c] -= (1 - s) * nc
                row[j * d + c] -= s * nc
                row[k * d + c] += (1 - t) * nc
                row[l * d + c] += t * nc
        rows_g.append(lim.collision_distance - dist)
        rows_J.append(row)
    cmin = math.cos(math.radians(lim.angle_min_deg))
    for i, j, k in angle_triples(robot.edges, n).tolist():
        u = [x[j, c] - x[i, c] for c in range(d)]
        w = [x[k, c] - x[i, c] for c in range(d)]
        nu = math.sqrt(sum(v * v for v in u))
        nw = math.sqrt(sum(v * v for v in w))
        cs = sum(a * b for a, b in zip(u, w)) / (nu * nw)
        row = new_row()
        for c in range(d):
            du = w[c] / (nu * nw) - cs * u[c] / nu ** 2
            dw = u[c] / (nu * nw) - cs * w[c] / nw ** 2
            row[j * d + c] += du
            row[k * d + c] += dw
            row[i * d + c] -= du + dw
        rows_g.append(cs - cmin)
        rows_J.append(row)
    if lim.rigidity_index_min > 0.0:
        rho, grad = rigidity_index_gradient(x, robot.edges)
        rows_g.append(lim.rigidity_index_min - rho)
        rows_J.append(-grad.reshape(-1))
    if d == 3:
        for i in range(n):
            row = new_row()
            row[i * d + 2] = -1.0
            rows_g.append(-x[i, 2])
            rows_J.append(row)
    for i in range(n):
        dd = sum((x[i, c] - x_prev[i, c]) ** 2 for c in range(d))
        row = new_row()
        for c in range(d):
            row[i * d + c] = 2.0 * (x[i, c] - x_prev[i, c])
        rows_g.append(dd - lim.move_max ** 2)
        rows_J.append(row)
    return np.array(rows_g), np.array(rows_J)


# ---------------------------------------------------------------------------------------------

def best_time(fn, repeats, min_time=0.05):
    """Best per-call time over ``repeats`` rounds (each round loops until min_time has passed)."""
    best = float('inf')
    for _ in range(repeats):
        k, t0 = 0, time.perf_counter()
        while True:
            fn()
            k += 1
            el = time.perf_counter() - t0
            if el >= min_time:
                break
        best = min(best, el / k)
    return best


def main() -> int:
    print('building the 50-vertex random robot (sec. 2.6.4 generator, seed 1) ...', flush=True)
    big = random_minimally_rigid(50, 1, limits=Limits(rigidity_index_min=0.0), radius=1.5, batch=64,
                                 name='random50')
    robots = [load_robot(ROBOTS / 'k5.yaml'), load_robot(ROBOTS / 'octahedron.yaml'), big]
    rng = np.random.default_rng(0)
    print(f"{'robot':<12}{'n':>4}{'m':>5}{'rows':>7}  "
          f"{'task':<12}{'vectorised':>12}{'loop ref':>12}{'ratio':>8}")
    for r in robots:
        x = r.x0 + 0.01 * rng.standard_normal(r.x0.shape)
        if r.dim == 3:
            x[:, 2] = np.abs(x[:, 2])
        x_prev = r.x0
        L_dot = rng.standard_normal(r.m)
        # correctness of the references first
        np.testing.assert_allclose(R_loop(x, r.edges), rigidity_matrix(x, r.edges), atol=1e-12)
        np.testing.assert_allclose(H_solve_loop(x, r.edges, r.support, L_dot),
                                   node_velocities(x, r.edges, r.support, L_dot), atol=1e-8)
        cs = constraints(r, x, x_prev)
        g_ref, J_ref = constraints_loop(r, x, x_prev)
        np.testing.assert_allclose(g_ref, cs.g, atol=1e-12)
        np.testing.assert_allclose(J_ref, cs.J, atol=1e-10)
        reps = 5 if r.n < 20 else 3
        tasks = [
            ('R', lambda: rigidity_matrix(x, r.edges), lambda: R_loop(x, r.edges)),
            ('H-solve', lambda: node_velocities(x, r.edges, r.support, L_dot),
             lambda: H_solve_loop(x, r.edges, r.support, L_dot)),
            ('constraints', lambda: constraints(r, x, x_prev),
             lambda: constraints_loop(r, x, x_prev)),
            ('constr.sparse', lambda: constraints(r, x, x_prev, sparse=True),
             lambda: constraints_loop(r, x, x_prev)),
        ]
        for name, vec, ref in tasks:
            tv = best_time(vec, reps)
            tr = best_time(ref, reps if r.n < 20 else 2, min_time=0.05)
            print(f'{r.name:<12}{r.n:>4}{r.m:>5}{len(cs):>7}  '
                  f'{name:<12}{tv * 1e3:>10.3f}ms{tr * 1e3:>10.3f}ms{tr / tv:>7.1f}x',
                  flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
