"""Shared pieces of the gait package: constants, the error type, file locations, tube helpers.

Notation
--------
N            knot intervals per roll, ``KNOTS_PER_ROLL`` = 40 (N_steps of sec. 2.7.2)
J            cost of eq. 2.30, ``sum_j ||L(x^j) - L(x^{j-1})||^2``
ratio        longest over shortest actuator length over a primitive (sec. 2.7.2)

``DISSERTATION`` holds J, ratio and the MATLAB solve time printed in sec. 2.7.2.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from truss_kinematics.model import Robot

__all__ = ['KNOTS_PER_ROLL', 'DISSERTATION', 'GaitError', 'gait_dir']


KNOTS_PER_ROLL = 40

#: Values printed in sec. 2.7.2 (cost of eq. 2.30, longest/shortest actuator, MATLAB time [s]).
DISSERTATION = {
    'k5_roll': {'cost': 0.062, 'ratio': 2.85, 'time_s': 134.0},
    'k5_evert': {'cost': 0.198, 'ratio': 3.11, 'time_s': 127.0},
    'octahedron_roll': {'cost': 0.025, 'ratio': 1.58, 'time_s': 166.0},
}


class GaitError(ValueError):
    """A gait file or a gait request is invalid (the message names the file/field)."""


def gait_dir() -> Path:
    """Directory of the stored gait primitives, ``share/truss_planner/config/gaits`` of the
    installed package (found through the ament index, :func:`truss_util.data.share_path`)."""
    from truss_util.data import share_path
    return share_path('truss_planner', 'config', 'gaits')


def _tube_edges(robot: Robot) -> list:
    return [np.asarray(t.edge_ids, dtype=np.int64) for t in robot.tubes]


def _tube_lengths(robot: Robot) -> list:
    return [float(t.length) for t in robot.tubes]
