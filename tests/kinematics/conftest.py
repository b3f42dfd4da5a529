"""Shared fixtures for the truss_kinematics tests."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from truss_kinematics.model import load_robot

ROBOTS_DIR = Path(__file__).resolve().parents[2] / 'src' / 'truss_kinematics' / 'config' / 'robots'
LIBRARY = ['octahedron', 'octahedron_lar', 'k5', 'triangle3_2d', 'single_tube_2d', 'truss_fig45_2d',
           'random7']


def robot(name: str):
    return load_robot(ROBOTS_DIR / f'{name}.yaml')


@pytest.fixture(params=LIBRARY)
def library_robot(request):
    return robot(request.param)


def perturbed(x: np.ndarray, seed: int, scale: float = 0.05) -> np.ndarray:
    """Seeded random perturbation of a shape (generic configuration)."""
    return x + scale * np.random.default_rng(seed).standard_normal(x.shape)


def central_fd(fun, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central finite-difference Jacobian of ``fun`` (returns (k,) or scalar) w.r.t. the flat x."""
    x = np.asarray(x, dtype=float)
    flat = x.reshape(-1)
    f0 = np.atleast_1d(np.asarray(fun(x), dtype=float))
    J = np.zeros((f0.size, flat.size))
    for c in range(flat.size):
        xp = flat.copy()
        xm = flat.copy()
        xp[c] += h
        xm[c] -= h
        J[:, c] = (np.atleast_1d(fun(xp.reshape(x.shape)))
                   - np.atleast_1d(fun(xm.reshape(x.shape)))) / (2 * h)
    return J
