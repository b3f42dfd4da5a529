"""Sensor model of the simulator: what modules and vertices measure, with seeded noise (pure).

What a module senses (sec. 4.4): its encoder position along the tube, the relative position vectors
(world-aligned frame, sec. 4.4 "aligned reference frames") from its vertex to the vertices at the
other ends of its two tube edges, and a ground-contact flag. A vertex of a linear-actuator robot
senses the lengths of its incident actuators and the relative positions of their other ends, and a
contact flag. Noise model, all from one ``numpy.random.Generator``:

- encoder / actuator length: ``quantise(q, delta) + N(0, sigma_enc^2)`` (passive modules report
  exactly 0: they hold the tube ends and have no encoder);
- relative positions ``v_ij = p_j - p_i + N(0, sigma_rel^2 I)`` per coordinate (the dissertation
  uses 0.01, 0.25 and 0.5 m in sec. 4.6.1);
- contact flag: the true flag, flipped with probability ``p_flip``.

The draws happen in a fixed order and always for every sensor (also when a sigma is 0), so the
random stream, and therefore every measurement, depends only on the seed and on how many samples
were taken before.

Notation
--------
q           motor position (``s`` along the tube, or actuator length ``L``) [m]
delta       encoder resolution [m]
sigma_enc   encoder noise standard deviation [m]
sigma_rel   relative position noise standard deviation, per coordinate [m]
p_flip      probability that a contact flag is reported wrong
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from truss_sim.motors import quantise

__all__ = ['NoiseParams', 'ModuleMeasurement', 'VertexMeasurement', 'measure_modules',
           'measure_vertices']


@dataclass(frozen=True)
class NoiseParams:
    """Sensor noise levels (module docstring).

    Attributes
    ----------
    encoder : float
        ``sigma_enc`` [m], >= 0.
    relative_position : float
        ``sigma_rel`` [m], >= 0.
    contact_flip_probability : float
        ``p_flip`` in [0, 1].
    """

    encoder: float = 0.0
    relative_position: float = 0.0
    contact_flip_probability: float = 0.0

    def __post_init__(self) -> None:
        for name in ('encoder', 'relative_position', 'contact_flip_probability'):
            value = getattr(self, name)
            if (not isinstance(value, (int, float)) or isinstance(value, bool)
                or not math.isfinite(value)):
                raise ValueError(f'NoiseParams.{name}: expected a finite number, got {value!r}')
            if value < 0.0:
                raise ValueError(f'NoiseParams.{name}: must not be negative, got {value}')
        if self.contact_flip_probability > 1.0:
            raise ValueError(f'NoiseParams.contact_flip_probability: must be at most 1, '
                             f'got {self.contact_flip_probability}')


@dataclass(frozen=True)
class ModuleMeasurement:
    """One roller module's sample (mirrors ``truss_msgs/ModuleMeasurement``).

    Attributes
    ----------
    time : float
        Sim time of the sample [s].
    module_id, vertex : int
    encoder_position : float
        Measured position along the tube [m].
    neighbour_vertices : tuple of int
        Vertex at the other end of the edge behind, then of the edge ahead (tube order).
    relative_positions : ndarray, shape (2, dim)
        Measured ``p[neighbour_vertices[k]] - p[vertex]`` [m], world-aligned.
    contact : bool
    """

    time: float
    module_id: int
    vertex: int
    encoder_position: float
    neighbour_vertices: tuple[int, ...]
    relative_positions: np.ndarray
    contact: bool


@dataclass(frozen=True)
class VertexMeasurement:
    """One LAR vertex's sample (mirrors ``truss_msgs/VertexMeasurement``).

    Attributes
    ----------
    time : float
    vertex : int
    edge_ids : tuple of int
        Incident edges (ascending).
    actuator_lengths : ndarray, shape (k,)
        Measured lengths of the incident actuators [m].
    neighbour_vertices : tuple of int
        Vertex at the other end of each incident edge.
    relative_positions : ndarray, shape (k, dim)
        Measured ``p[neighbour_vertices[k]] - p[vertex]`` [m], world-aligned.
    contact : bool
    """

    time: float
    vertex: int
    edge_ids: tuple[int, ...]
    actuator_lengths: np.ndarray
    neighbour_vertices: tuple[int, ...]
    relative_positions: np.ndarray
    contact: bool


def _flip(flags: np.ndarray, p_flip: float, rng: np.random.Generator) -> np.ndarray:
    u = rng.random(flags.shape[0])
    return np.where(u < p_flip, ~flags, flags)


def measure_modules(module_vertex: np.ndarray, neighbours: np.ndarray, passive: np.ndarray,
                    x: np.ndarray, s: np.ndarray, contact: np.ndarray, resolution: float,
                    noise: NoiseParams, rng: np.random.Generator,
                    time: float) -> list[ModuleMeasurement]:
    """Samples of every roller module (module docstring).

    Parameters
    ----------
    module_vertex : ndarray of int, shape (k,)
        Vertex of each module.
    neighbours : ndarray of int, shape (k, 2)
        Other end of the edge behind and of the edge ahead of each module.
    passive : ndarray of bool, shape (k,)
    x : ndarray, shape (n, dim)
        True vertex positions.
    s : ndarray, shape (k,)
        True module positions along their tubes.
    contact : ndarray of bool, shape (n,)
        True contact flag of every vertex.
    resolution : float
        Encoder resolution [m].
    noise : NoiseParams
    rng : numpy.random.Generator
    time : float

    Returns
    -------
    list of ModuleMeasurement, in module id order
    """
    k = module_vertex.shape[0]
    dim = x.shape[1]
    enc = quantise(s, resolution) + rng.normal(0.0, 1.0, k) * noise.encoder
    enc = np.where(passive, 0.0, enc)
    rel = x[neighbours] - x[module_vertex][:, None, :]
    rel = rel + rng.normal(0.0, 1.0, (k, 2, dim)) * noise.relative_position
    flags = _flip(np.asarray(contact, dtype=bool)[module_vertex], noise.contact_flip_probability,
                  rng)
    return [ModuleMeasurement(time=float(time), module_id=i, vertex=int(module_vertex[i]),
                              encoder_position=float(enc[i]),
                              neighbour_vertices=(int(neighbours[i, 0]), int(neighbours[i, 1])),
                              relative_positions=rel[i], contact=bool(flags[i]))
            for i in range(k)]


def measure_vertices(incident: tuple[tuple[int, ...], ...], edges: np.ndarray, x: np.ndarray,
                     L: np.ndarray, contact: np.ndarray, resolution: float, noise: NoiseParams,
                     rng: np.random.Generator, time: float) -> list[VertexMeasurement]:
    """Samples of every vertex of a linear-actuator robot (module docstring).

    Parameters
    ----------
    incident : tuple of tuple of int
        ``incident[i]`` = edges incident to vertex i (ascending).
    edges : ndarray of int, shape (m, 2)
    x : ndarray, shape (n, dim)
    L : ndarray, shape (m,)
        True actuator lengths.
    contact : ndarray of bool, shape (n,)
    resolution : float
    noise : NoiseParams
    rng : numpy.random.Generator
    time : float

    Returns
    -------
    list of VertexMeasurement, in vertex order
    """
    n, dim = x.shape
    # one length reading per (vertex, incident edge) pair: each end senses the actuator itself
    owner = np.repeat(np.arange(n), [len(e) for e in incident])
    eids = np.array([k for e in incident for k in e], dtype=int)
    other = np.where(edges[eids, 0] == owner, edges[eids, 1], edges[eids, 0])
    lengths = quantise(L[eids], resolution) + rng.normal(0.0, 1.0, eids.shape[0]) * noise.encoder
    rel = x[other] - x[owner] + rng.normal(0.0, 1.0, (eids.shape[0], dim)) * noise.relative_position
    flags = _flip(np.asarray(contact, dtype=bool), noise.contact_flip_probability, rng)
    out = []
    start = 0
    for i in range(n):
        cnt = len(incident[i])
        sl = slice(start, start + cnt)
        out.append(VertexMeasurement(time=float(time), vertex=i,
                                     edge_ids=tuple(int(k) for k in eids[sl]),
                                     actuator_lengths=lengths[sl].copy(),
                                     neighbour_vertices=tuple(int(v) for v in other[sl]),
                                     relative_positions=rel[sl].copy(), contact=bool(flags[i])))
        start += cnt
    return out
