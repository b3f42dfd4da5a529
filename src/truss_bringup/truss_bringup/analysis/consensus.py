"""ADMM agreement of a run: disagreement between neighbours' copies per cycle and iteration, from
the recorded status and exchange messages."""
from __future__ import annotations

from collections import defaultdict
from typing import Any

import numpy as np

from .load import RunData

__all__ = ['iteration_disagreement']


def _neighbour_pairs(robot: Any) -> list[tuple[str, str]]:
    """Agent name pairs that are physical neighbours (the ADMM communication graph)."""
    pairs: list[tuple[str, str]] = []
    if robot.modules:
        for mod in robot.modules:
            for nb in robot.module_neighbours(mod.id):
                if nb > mod.id:
                    pairs.append((f'module_{mod.id}', f'module_{nb}'))
    else:
        for i, j in robot.edges:
            pairs.append((f'vertex_{int(i)}', f'vertex_{int(j)}'))
    return pairs


def _max_pair_diff(per: dict, pairs: list[tuple[str, str]], get=lambda v: v) -> float | None:
    worst = None
    for a, b in pairs:
        if a in per and b in per:
            xa, xb = get(per[a]), get(per[b])
            if xa.shape == xb.shape and xa.size:
                d = float(np.max(np.abs(xa - xb)))
                worst = d if worst is None else max(worst, d)
    return worst


def _exchange_disagreement(data: RunData, robot: Any, phase: int = 1) -> np.ndarray:
    """Per cycle (ascending): max over neighbouring agents of ``||x_i - x_j||_inf`` at the final
    exchanged iteration of ``phase``, from the recorded AdmmExchange messages."""
    pairs = _neighbour_pairs(robot)
    out = []
    for key in sorted(k for k in data.admm_final if k[0] == phase):
        worst = _max_pair_diff(data.admm_final[key], pairs, get=lambda v: v[1])
        if worst is not None:
            out.append(worst)
    return np.asarray(out)


def iteration_disagreement(data: RunData, robot: Any) -> dict[tuple[int, int], np.ndarray]:
    """(phase, cycle) -> array over iterations 0..K of the max neighbour ``||x_i - x_j||_inf``
    of the exchanged iterates (NaN where no neighbour pair published that iteration)."""
    pairs = _neighbour_pairs(robot)
    by: dict[tuple[int, int], dict[int, float]] = defaultdict(dict)
    for (phase, cycle, it), per in data.admm_x.items():
        d = _max_pair_diff(per, pairs)
        if d is not None:
            by[(phase, cycle)][it] = d
    out = {}
    for key, its in by.items():
        arr = np.full(max(its) + 1, np.nan)
        for it, d in its.items():
            arr[it] = d
        out[key] = arr
    return out


def _coverage(steps: np.ndarray) -> float | None:
    """Fraction of the published states that were recorded (sim step counters ``steps``)."""
    u = np.unique(np.asarray(steps, dtype=np.int64))
    if len(u) == 0:
        return None
    if len(u) == 1:
        return 1.0
    k = int(np.gcd.reduce(np.diff(u)))
    return float(len(u) / ((int(u[-1]) - int(u[0])) // k + 1))
