"""Benchmark: time per gait primitive, our sparse S-l1-QP (PIQP subproblems) against a CasADi +
IPOPT formulation of the same problem, in the same run.

    python bench/bench_gait.py [--only k5_roll ...] [--repeat 1]

Names take the suffixes of ``spec_by_name`` (``k5_roll@periodic``: the repeating gait, eq. 2.39,
from the interpolated tipping-shape guess).

The CasADi problem is built from the same problem data (free variables, feet, tipping events,
centre-of-mass rows, move pairs, tubes, initial guess) but with its own symbolic expressions:
objective eq. 2.30; lengths 2.11; segment distance 2.12 in the clamped closed form (``if_else``);
angles 2.14; ground 2.25 as variable bounds; centre of mass 2.32/2.34; tubes; move 2.27; tipping
2.35-2.37. CasADi has no symbolic eigenvalue, so the rigidity constraint 2.17 is left out of *both*
solvers here (the octahedron gaits keep rigidity index > 0.005 anyway: checked and printed).
Prints one line per primitive and the ratio IPOPT / ours; benchmark numbers taken while other
jobs run are noisy, the ratio is what counts. Times are CPU seconds of this process
(``time.process_time``, single-threaded BLAS), so other jobs on the machine inflate them less than
wall-clock time; the load average is printed with them.
"""
from __future__ import annotations

import os

for _v in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_v, '1')

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
for p in ('src/truss_kinematics', 'src/truss_planner'):
    sys.path.insert(0, str(ROOT / p))

from truss_kinematics.rigidity import rigidity_index  # noqa: E402
from truss_planner.gait import build_problem, spec_by_name  # noqa: E402
from truss_planner.gait.sl1qp import solve_sl1qp  # noqa: E402


def casadi_solve(nlp, max_iter=3000):
    """Solve ``nlp`` (a PrimitiveNLP) with CasADi + IPOPT. Returns (z, build_s, solve_s, status)."""
    import casadi as ca

    t_build = time.process_time()
    K, n = nlp.K, nlp.n
    z = ca.SX.sym('z', nlp.nz)
    X = [[None] * n for _ in range(K)]
    for k in range(K):
        for i in range(n):
            if nlp.free[k, i]:
                idx = nlp.var_index[k, i]
                X[k][i] = ca.vertcat(z[int(idx[0])], z[int(idx[1])], z[int(idx[2])])
            else:
                X[k][i] = ca.DM(nlp.x_const[k, i])
    if nlp.periodic is not None:                      # eq. 2.39: last knot = rigid image of knot 0
        Q, t, sig = nlp.periodic.Q, nlp.periodic.t, nlp.periodic.sigma
        for i in range(n):
            X[K - 1][i] = ca.mtimes(ca.DM(Q), X[0][int(sig[i])]) + ca.DM(t)
    E = nlp.edges
    lim = nlp.limits

    def length(k, e):
        d = X[k][int(E[e, 0])] - X[k][int(E[e, 1])]
        return ca.sqrt(ca.dot(d, d))

    Ls = [[length(k, e) for e in range(nlp.m)] for k in range(K)]
    J = 0
    for k in range(1, K):
        for e in range(nlp.m):
            J += (Ls[k][e] - Ls[k - 1][e]) ** 2
    g, lbg, ubg = [], [], []

    def add(expr, lo, hi):
        g.append(expr)
        lbg.append(lo)
        ubg.append(hi)

    inf = ca.inf
    cmin = float(np.cos(np.radians(lim.angle_min_deg)))
    for k in nlp.cknots:
        for e in range(nlp.m):
            add(Ls[k][e], lim.length_min, lim.length_max)
        for ea, eb in nlp.pairs:
            p1, q1 = X[k][int(E[ea, 0])], X[k][int(E[ea, 1])]
            p2, q2 = X[k][int(E[eb, 0])], X[k][int(E[eb, 1])]
            d1, d2, r = q1 - p1, q2 - p2, p1 - p2
            aa, ee, ff, cc, bb = (ca.dot(d1, d1), ca.dot(d2, d2), ca.dot(d2, r), ca.dot(d1, r),
                                  ca.dot(d1, d2))
            den = aa * ee - bb * bb
            s0 = ca.fmin(ca.fmax((bb * ff - cc * ee) / (den + 1e-12), 0), 1)
            tt = (bb * s0 + ff) / ee
            s = ca.if_else(tt < 0, ca.fmin(ca.fmax(-cc / aa, 0), 1),
                           ca.if_else(tt > 1, ca.fmin(ca.fmax((bb - cc) / aa, 0), 1), s0))
            t = ca.fmin(ca.fmax(tt, 0), 1)
            diff = p1 + s * d1 - p2 - t * d2
            add(ca.dot(diff, diff), lim.collision_distance ** 2, inf)
        for i, j, l in nlp.triples:
            va, vb = X[k][int(j)] - X[k][int(i)], X[k][int(l)] - X[k][int(i)]
            add(ca.dot(va, vb) / (ca.sqrt(ca.dot(va, va)) * ca.sqrt(ca.dot(vb, vb))), -inf, cmin)
        for tube, tl in zip(nlp.tubes, nlp.tube_lengths):
            add(sum(Ls[k][int(e)] for e in tube) - tl, 0, 0)
    for (k, nrm, off, eq) in nlp.com_rows:
        com = sum(float(nlp.mass[i]) * X[k][i] for i in range(n))
        val = nrm[0] * com[0] + nrm[1] * com[1] - off
        add(val, 0 if eq else -inf, 0)
    for k, i in nlp.move_pairs:
        d = X[k + 1][int(i)] - X[k][int(i)]
        add(ca.dot(d, d), -inf, nlp.d_move ** 2)
    for tip in nlp.tips:
        k, s = tip.knot, tip.landing
        for cnode in tip.edge:
            ell2 = float(np.sum((nlp.x_const[k + 1, cnode, :2] - tip.landing_xy) ** 2))
            d = X[k][s] - X[k][cnode]
            add(ca.dot(d, d) - ell2, 0, 0)
        for e in range(nlp.m):
            add(Ls[k + 1][e] - Ls[k][e], -nlp.tip_c, nlp.tip_c)
    lbx = np.full(nlp.nz, -np.inf)
    fk, fi = np.nonzero(nlp.free)
    lbx[nlp.var_index[fk, fi, 2]] = 0.0                     # ground, eq. 2.25
    prob = {'x': z, 'f': J, 'g': ca.vertcat(*g)}
    solver = ca.nlpsol('s', 'ipopt', prob, {'ipopt.print_level': 0, 'print_time': 0,
                                            'ipopt.max_iter': max_iter, 'ipopt.tol': 1e-8})
    build = time.process_time() - t_build
    t1 = time.process_time()
    sol = solver(x0=nlp.z0, lbx=lbx, ubx=np.inf, lbg=np.array(lbg, float), ubg=np.array(ubg, float))
    solve = time.process_time() - t1
    return np.array(sol['x']).reshape(-1), build, solve, solver.stats()['return_status']


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--only', nargs='*', default=['k5_roll', 'k5_evert', 'octahedron_roll',
                                                  'octahedron_iso_roll'])
    ap.add_argument('--repeat', type=int, default=3)
    args = ap.parse_args(argv)
    print(f'load average {os.getloadavg()[0]:.1f} (2 cores); CPU times [s], best of --repeat; '
          '"ours" = S-l1-QP solve, "ours+guess" adds the initial guess (tipping-shape solve) both '
          'solvers start from; "ipopt" = IPOPT solve, "ipopt+build" adds the '
          'CasADi symbolic build')
    print(f'{"primitive":22s} {"ours":>9s} {"ours+guess":>9s} {"ipopt":>11s} {"ipopt+build":>11s} '
          f'{"ipopt/ours":>11s} {"ipopt/o+g":>11s} {"cost ours":>10s} {"cost ipopt":>10s} '
          f'{"viol ours":>9s} {"viol ipopt":>10s}  min rigidity index (ours)')
    ratios = []
    for name in args.only:
        spec = replace(spec_by_name(name), rigidity=False)
        t_ours, t_tot, t_ip, t_ipt = [], [], [], []
        for _ in range(args.repeat):          # interleaved, best of --repeat (load is shared)
            t0 = time.process_time()
            nlp, _ = build_problem(spec)      # initial guess shared by both solvers
            t_guess = time.process_time() - t0
            t0 = time.process_time()
            res = solve_sl1qp(nlp)
            t_ours.append(time.process_time() - t0)
            t_tot.append(t_ours[-1] + t_guess)
            zc, build, solve, status = casadi_solve(nlp)
            t_ip.append(solve)
            t_ipt.append(build + solve)
        ours, tot, ips, ipt = min(t_ours), min(t_tot), min(t_ip), min(t_ipt)
        cost_ip = nlp.cost(zc)
        viol_ip = nlp.violation(zc)
        X = nlp.x_of(res.z)
        rig = min(rigidity_index(x, nlp.edges) for x in X)
        ratios.append(ips / ours)
        print(f'{name:22s} {ours:9.2f} {tot:9.2f} {ips:11.2f} {ipt:11.2f} {ips / ours:11.2f} '
              f'{ips / tot:11.2f} {res.cost:10.5f} {cost_ip:10.5f} {res.max_violation:9.1e} '
              f'{viol_ip:10.1e}  '
              f'{rig:.4f}  [{res.status} {res.iterations} it, ipopt {status}]', flush=True)
    print(f'ratio IPOPT solve / ours: median {np.median(ratios):.2f}, min {np.min(ratios):.2f} '
          f'(> 1: ours faster); load average at the end {os.getloadavg()[0]:.1f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
