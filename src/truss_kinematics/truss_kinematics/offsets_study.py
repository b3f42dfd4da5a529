"""``trussbot offsets``: how much the roller offsets of sec. 3.4.1 change the kinematics and loads.

For each isoperimetric library robot and each module offset ``delta`` (``|AB| = |AD| = delta``,
``|BD| = delta``), the roller points are placed with
:func:`truss_kinematics.offsets.offset_configuration` and the joints' velocities of the offset model
(eq. 3.20) are compared with the idealised ones (eq. 3.15), column by column of the roller Jacobian:

    err = max |J_theta_full[joints] - J_theta| / max |J_theta|

together with the motor torques that hold the robot's own weight (``tau = J^T F``, unit mass per
vertex, g = 9.81 m/s^2), in the symmetric start shape (``x0``) and in seeded generic shapes near it
(0.08 m perturbations, feet on the ground). Prints a table, writes ``offsets.json`` and
``offsets_convergence.png`` (log-log error against delta) into ``--out``.

Run: ``./trussbot offsets [--out runs/offsets] [--seeds 3]``.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from . import isoperimetric as iso
from . import offsets as off
from .loads import motor_torques
from .model import load_robot, library_path

__all__ = ['compare', 'generic_shape', 'main']

ROBOTS = ('octahedron', 'triangle3_2d', 'single_tube_2d')
DELTAS = (0.005, 0.01, 0.02, 0.04, 0.08)


def generic_shape(robot, seed: int | None, scale: float = 0.08) -> np.ndarray:
    """``robot.x0`` (seed None) or a seeded generic shape near it (``scale`` m normal
    perturbations, feet kept on the ground); shape (n, dim)."""
    if seed is None:
        return robot.x0
    x = robot.x0 + scale * np.random.default_rng(seed).standard_normal(robot.x0.shape)
    if robot.dim == 3:
        x[list(robot.support), 2] = 0.0
    return x


def compare(robot, x: np.ndarray, delta: float) -> dict:
    """Offset vs idealised model at joints ``x`` (shape (n, dim)) for one ``delta``.

    Returns
    -------
    dict
        ``err_J`` (relative max difference of the joints' Jacobians), ``err_tau`` (relative max
        difference of the weight-holding torques), ``flexes`` (null space dimension of H_full),
        ``cond`` (condition number of H_full).
    """
    model, X = off.offset_configuration(robot, x, delta=delta)
    J = off.J_theta_full(model, X)
    JA = J.reshape(model.n_points, robot.dim, -1)[:robot.n].reshape(robot.n * robot.dim, -1)
    Ji = iso.J_theta(robot, x)
    F = np.zeros((robot.n, robot.dim))
    F[:, -1] = -9.81
    tau_i = motor_torques(robot, x, F)
    tau = off.motor_torques_full(model, X, F)
    sv = np.linalg.svd(off.H_full(model, X), compute_uv=False)
    return {'err_J': float(np.abs(JA - Ji).max() / np.abs(Ji).max()),
            'err_tau': float(np.abs(tau - tau_i).max() / max(np.abs(tau_i).max(), 1e-12)),
            'flexes': int(off.offset_flexes(model, X).shape[0]),
            'cond': float(sv[0] / sv[-1]) if sv[-1] > 0 else float('inf')}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--out', default='runs/offsets', help='output folder (default runs/offsets)')
    ap.add_argument('--seeds', type=int, default=3, help='generic shapes per robot (default 3)')
    a = ap.parse_args(argv)
    if a.seeds < 0:
        ap.error('--seeds must be >= 0')
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    print(f'{"robot":16s} {"shape":9s} ' + ' '.join(f'd={d:<6g}' for d in DELTAS)
          + '  (err_J; flexes)')
    for name in ROBOTS:
        robot = load_robot(library_path(name))
        for seed in [None] + list(range(a.seeds)):
            label = 'x0' if seed is None else f'seed {seed}'
            rows = [compare(robot, generic_shape(robot, seed), d) for d in DELTAS]
            results.setdefault(name, {})[label] = dict(zip([str(d) for d in DELTAS], rows))
            print(f'{name:16s} {label:9s} ' + ' '.join(f'{r["err_J"]:8.2e}' for r in rows)
                  + f'  flexes {rows[0]["flexes"]}')
    (out / 'offsets.json').write_text(json.dumps({'deltas': list(DELTAS), 'results': results},
                                                 indent=1))
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for name, shapes in results.items():
        for label, rows in shapes.items():
            err = [max(rows[str(d)]['err_J'], 1e-16) for d in DELTAS]
            ax.loglog(DELTAS, err, 'o-' if label != 'x0' else 's--', label=f'{name} {label}',
                      alpha=0.8, ms=4)
    ax.loglog(DELTAS, [0.06 * d for d in DELTAS], 'k:', label='slope 1')
    ax.set_xlabel('module offset delta = |AB| = |AD| = |BD| [m]')
    ax.set_ylabel('max |J_theta,full - J_theta| / max |J_theta| (joints)')
    ax.set_title('Offset model (eq. 3.20) vs idealised kinematics (eq. 3.15)')
    ax.legend(fontsize=6, ncol=2)
    ax.grid(True, which='both', alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / 'offsets_convergence.png', dpi=120)
    print(f'wrote {out / "offsets.json"} and {out / "offsets_convergence.png"}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
