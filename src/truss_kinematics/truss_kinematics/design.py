"""Design analysis of a robot file: rigidity, inputs, mobility, feasibility (used by ``inspect``).

Definitions (with H = [R; C], C the minimal contact matrix of ``robot.support``, N_C a basis of the
null space of C, i.e. the node velocities that keep the support fixed):

internal_flexes   ``dim n - dim(dim+1)/2 - rank R`` (infinitesimal internal motions)
over_constrained  ``rank R < m``: some edge rates must be coordinated (eqs. 2.6-2.10)
inputs            dimension of the space of independent actuator inputs that the structure can
                  realise: LAR ``rank(R N_C)`` (every realisable edge-rate vector); isoperimetric
                  ``dim(range(B_a^T) ∩ range(R N_C))`` (roller rates whose edge rates
                  are realisable)
mobility          rank of the input-to-node Jacobian with the support fixed: LAR
                  ``H_m^{-1} [I_master; 0]`` (master-slave, eq. 2.9), isoperimetric ``J_theta``
                  (eq. 3.15); ``None`` when H does not have full column rank (singular)
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import null_space

from .constraints import collision_count, angle_count, violations as _violations
from .isoperimetric import B_active, J_theta, tube_lengths
from .model import Robot
from .rigidity import (H_matrix, contact_matrix, internal_flexes, is_infinitesimally_rigid,
                       master_slave_split, max_rigidity_rank, numerical_rank, rigidity_index,
                       rigidity_matrix)

__all__ = ['analyze', 'input_count', 'mobility']


def _orth(A: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    if A.size == 0:
        return np.zeros((A.shape[0], 0))
    U, s, _ = np.linalg.svd(A, full_matrices=False)
    if s.size == 0 or s[0] == 0.0:
        return np.zeros((A.shape[0], 0))
    return U[:, s > rtol * s[0]]


def _intersection(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Orthonormal basis of ``range(A) ∩ range(B)`` for orthonormal-column A, B."""
    if A.shape[1] == 0 or B.shape[1] == 0:
        return np.zeros((A.shape[0], 0))
    N = null_space(np.hstack([A, -B]), rcond=1e-9)
    return _orth(A @ N[:A.shape[1]])


def _realisable_edge_rates(robot: Robot, x: np.ndarray) -> np.ndarray:
    """Orthonormal basis of ``range(R N_C)``: the edge rates of motions that keep the support."""
    C = contact_matrix(robot.support, robot.n, robot.dim, x=x)
    N = null_space(C)
    return _orth(rigidity_matrix(x, robot.edges) @ N)


def input_count(robot: Robot, x: np.ndarray | None = None) -> int:
    """Number of independent actuator inputs (module docstring)."""
    x = robot.x0 if x is None else x
    W = _realisable_edge_rates(robot, x)
    if not robot.is_isoperimetric:
        return int(W.shape[1])
    return int(_intersection(_orth(B_active(robot).T), W).shape[1])


def mobility(robot: Robot, x: np.ndarray | None = None) -> int | None:
    """Rank of the input-to-node Jacobian with the support fixed; None when H is singular."""
    x = robot.x0 if x is None else x
    H = H_matrix(x, robot.edges, robot.support)
    if numerical_rank(H) < H.shape[1]:
        return None
    if robot.is_isoperimetric:
        if H.shape[0] == H.shape[1]:
            return numerical_rank(J_theta(robot, x))
        # over-constrained tubes: roller-driven edge rates that are realisable, mapped through H^+
        Z = _intersection(_orth(B_active(robot).T), _realisable_edge_rates(robot, x))
        rhs = np.vstack([Z, np.zeros((H.shape[0] - robot.m, Z.shape[1]))])
        return numerical_rank(np.linalg.lstsq(H, rhs, rcond=None)[0])
    ms = master_slave_split(H)
    Hm = H[ms.master]
    master_edges = ms.master[ms.master < robot.m]
    E = np.zeros((Hm.shape[0], len(master_edges)))
    E[np.arange(len(master_edges)), np.arange(len(master_edges))] = 1.0
    return numerical_rank(np.linalg.solve(Hm, E))


def analyze(robot: Robot, x: np.ndarray | None = None) -> dict:
    """Everything ``trussbot inspect --json`` prints, as a JSON-ready dict.

    Keys: name, dim, vertices (count), edges (count), modules (list of {id, vertex, tube, stop,
    passive}), n_modules, active_modules, passive_modules, infinitesimally_rigid,
    minimally_rigid, over_constrained, internal_flexes, rigidity_rank, rigidity_index, inputs,
    mobility, tube_lengths, collision_pairs (eq. 2.13), angle_triples (eq. 2.15), feasible,
    violations (list of {constraint, where, value, limit}).
    """
    x = robot.x0 if x is None else np.asarray(x, dtype=float)
    R = rigidity_matrix(x, robot.edges)
    rank = numerical_rank(R)
    inf_rigid = is_infinitesimally_rigid(x, robot.edges, robot.dim)
    viol = _violations(robot, x)
    return {
        'name': robot.name,
        'dim': robot.dim,
        'source': robot.source,
        'vertices': robot.n,
        'edges': robot.m,
        'modules': [{'id': m.id, 'vertex': m.vertex, 'tube': m.tube, 'stop': m.stop,
                     'passive': m.passive}
                    for m in robot.modules],
        'n_modules': robot.n_modules,
        'active_modules': len(robot.active_modules),
        'passive_modules': len(robot.passive_modules),
        'infinitesimally_rigid': bool(inf_rigid),
        'minimally_rigid': bool(inf_rigid and robot.m == max_rigidity_rank(robot.n, robot.dim)),
        'over_constrained': bool(rank < robot.m),
        'internal_flexes': int(internal_flexes(x, robot.edges)),
        'rigidity_rank': int(rank),
        'rigidity_index': float(rigidity_index(x, robot.edges)),
        'inputs': input_count(robot, x),
        'mobility': mobility(robot, x),
        'tube_lengths': [float(v) for v in tube_lengths(robot, x)],
        'collision_pairs': collision_count(robot.edges, robot.n),
        'angle_triples': angle_count(robot.edges, robot.n),
        'feasible': not viol,
        'violations': viol,
    }
