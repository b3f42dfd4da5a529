"""Robot model: the YAML robot description, its validation, derived structure (modules, neighbours).

The schema (docs/schema.md, "Robot description")::

    name: octahedron
    dim: 3                       # 2 or 3
    # plane: vertical            # 2D only, and required there: vertical (x horizontal, y up,
                                 # gravity -y, ground y >= 0) or floor (x, y on a floor, no ground)
    nodes: [[x, y, z], ...]      # initial vertex positions [m]
    edges: [[0, 1], ...]         # vertex index pairs, 0-based
    tubes:                       # optional; present => isoperimetric
      - stops: [0, 1, 3]         # cycle of vertices; stop 0 is the passive module
        length: 3.4              # optional; must equal the sum of the tube's edge lengths
    support: [0, 1, 2]           # initial ground contact (3D: 3 feet; 2D: 2 fixed nodes)
    mass: {per_node: [...]}      # optional; default: uniform edges, half to each end (sec. 2.6.1)
                                 # or {total: M}: uniform edges scaled to total mass M
    limits: {length_min: 0.5, length_max: 4.0, collision_distance: 0.15, angle_min_deg: 10.0,
             rigidity_index_min: 0.005, move_max: 0.075}

Every malformed description raises :class:`RobotModelError` whose message names the source file,
the field and the problem, e.g. ``robot.yaml: edges[3]: self-loop (vertex 2 to itself)``.

Notation
--------
n       number of vertices; ``x`` is ``(n, dim)``
m       number of edges (``N_L`` in the dissertation); ``edges`` is ``(m, 2)``
tube    closed cycle of stops ``[v_0, ..., v_{N-1}]``; tube edge k runs stop k -> stop k+1 mod N
module  one roller module per tube stop, numbered tube by tube, stop by stop; stop 0 is passive
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    'RobotModelError', 'Limits', 'Tube', 'Module', 'Robot', 'load_robot', 'shared_robot',
    'robot_from_dict',
    'default_mass', 'PLANES',
]

PLANES = ('vertical', 'floor')
"""The two kinds of 2D robot (field ``plane``): ``vertical`` moves in the vertical plane, x
horizontal and y up against gravity, standing on the ground ``y = 0`` (fig. 4.5); ``floor`` moves
on the horizontal floor, x and y both horizontal, gravity normal to the plane (the casters of
sec. 3.5.1)."""


class RobotModelError(ValueError):
    """A robot description is malformed. The message names the file, the field and the problem."""


@dataclass(frozen=True)
class Limits:
    """Feasibility limits (sec. 2.5); defaults are the values of sec. 2.6.4 (docs/schema.md).

    Attributes
    ----------
    length_min, length_max : float
        Edge length bounds [m] (eq. 2.11).
    collision_distance : float
        Minimum distance between non-adjacent edges, ``d_min`` [m] (eq. 2.12).
    angle_min_deg : float
        Minimum angle between two edges meeting at a vertex [deg] (eq. 2.14, angle stays above).
    rigidity_index_min : float
        Minimum worst-case rigidity index (eq. 2.17).
    move_max : float
        Maximum vertex displacement per step, ``d_move`` [m] (eq. 2.19).
    """

    length_min: float = 0.5
    length_max: float = 4.0
    collision_distance: float = 0.15
    angle_min_deg: float = 10.0
    rigidity_index_min: float = 0.005
    move_max: float = 0.075


@dataclass(frozen=True)
class Tube:
    """One closed tube of an isoperimetric robot.

    Attributes
    ----------
    index : int
        Tube index (order of the YAML file).
    stops : tuple of int
        Cycle of vertices; stop 0 holds the passive module.
    edge_ids : tuple of int
        ``edge_ids[k]`` is the robot edge running from stop k to stop k+1 (mod N).
    length : float
        Total tube length [m] (sum of its edge lengths in the initial shape).
    """

    index: int
    stops: tuple[int, ...]
    edge_ids: tuple[int, ...]
    length: float


@dataclass(frozen=True)
class Module:
    """One roller module (one tube stop).

    Attributes
    ----------
    id : int
        Module id (tube by tube, stop by stop).
    vertex : int
        Vertex the module sits at.
    tube, stop : int
        Tube index and stop index within that tube.
    passive : bool
        True for stop 0 (holds both tube ends, no motor).
    """

    id: int
    vertex: int
    tube: int
    stop: int
    passive: bool


@dataclass(frozen=True, eq=False)
class Robot:
    """A validated robot description (LAR when ``tubes`` is empty, isoperimetric otherwise).

    Attributes
    ----------
    name : str
    dim : int
        2 or 3.
    x0 : ndarray, shape (n, dim)
        Initial vertex positions [m].
    edges : ndarray of int, shape (m, 2)
    tubes : tuple of Tube
    support : tuple of int
        Initial ground-contact vertices (3D: 3 feet; 2D: 2 fixed nodes).
    mass : ndarray, shape (n,)
        Mass lumped at each vertex (sec. 2.6.1).
    limits : Limits
    modules : tuple of Module
    plane : str or None
        2D robots: ``'vertical'`` or ``'floor'`` (:data:`PLANES`); None in 3D.
    source : str
        File (or ``'<dict>'``) the robot came from; used in messages.
    """

    name: str
    dim: int
    x0: np.ndarray
    edges: np.ndarray
    tubes: tuple[Tube, ...]
    support: tuple[int, ...]
    mass: np.ndarray
    limits: Limits
    modules: tuple[Module, ...]
    plane: str | None = None
    source: str = '<dict>'
    _adj: tuple = field(default=(), repr=False, compare=False)

    @property
    def n(self) -> int:
        """Number of vertices."""
        return int(self.x0.shape[0])

    @property
    def m(self) -> int:
        """Number of edges."""
        return int(self.edges.shape[0])

    @property
    def has_ground(self) -> bool:
        """True when gravity acts in the robot's space, so its last coordinate is the height and
        no vertex may go below the ground: 3D robots and 2D ``plane: vertical`` robots."""
        return self.dim == 3 or self.plane == 'vertical'

    @property
    def n_horizontal(self) -> int:
        """Number of horizontal coordinates (the first ones): the centre of mass a planner moves
        across the ground. 3D: 2 (x, y); 2D vertical: 1 (x); 2D floor: 2 (x, y)."""
        return self.dim - 1 if self.has_ground else self.dim

    @property
    def is_isoperimetric(self) -> bool:
        """True when the robot has tubes (roller modules are the inputs)."""
        return len(self.tubes) > 0

    @property
    def n_modules(self) -> int:
        """Number of roller modules (0 for a LAR)."""
        return len(self.modules)

    @property
    def active_modules(self) -> tuple[int, ...]:
        """Ids of the modules with a motor (every stop except stop 0 of each tube)."""
        return tuple(mod.id for mod in self.modules if not mod.passive)

    @property
    def passive_modules(self) -> tuple[int, ...]:
        """Ids of the passive modules (stop 0 of each tube)."""
        return tuple(mod.id for mod in self.modules if mod.passive)

    def modules_at_vertex(self, i: int) -> tuple[int, ...]:
        """Ids of the modules sitting at vertex ``i``."""
        return tuple(mod.id for mod in self.modules if mod.vertex == i)

    def module_neighbours(self, module_id: int) -> tuple[int, ...]:
        """Physical neighbours (docs/conventions.md): modules at the same vertex and the modules
        at the other ends of its two tube edges. Sorted, without the module itself."""
        mod = self.modules[module_id]
        tube = self.tubes[mod.tube]
        first = module_id - mod.stop
        n_stops = len(tube.stops)
        out = {first + (mod.stop + 1) % n_stops, first + (mod.stop - 1) % n_stops}
        out.update(self.modules_at_vertex(mod.vertex))
        out.discard(module_id)
        return tuple(sorted(out))

    def vertex_neighbours(self, i: int) -> tuple[int, ...]:
        """Vertices joined to vertex ``i`` by an edge (sorted)."""
        return self._adj[0][i]

    def incident_edges(self, i: int) -> tuple[int, ...]:
        """Edge indices incident to vertex ``i`` (ascending)."""
        return self._adj[1][i]

    def edge_owner(self, k: int) -> int:
        """Vertex that commands edge ``k`` of a LAR (docs/conventions.md: ``edges[k][0]``)."""
        return int(self.edges[k, 0])

    def degrees(self) -> np.ndarray:
        """Vertex degrees ``g_i``, shape (n,)."""
        return np.bincount(self.edges.reshape(-1), minlength=self.n)

    def module_edge_ids(self, module_id: int) -> tuple[int, int]:
        """(edge behind, edge ahead) of a module along its tube: edges k-1 and k of the tube."""
        mod = self.modules[module_id]
        tube = self.tubes[mod.tube]
        n_stops = len(tube.stops)
        return tube.edge_ids[(mod.stop - 1) % n_stops], tube.edge_ids[mod.stop]


# ----------------------------------------------------------------------------------------------
# validation helpers

_TOP_KEYS = {'name', 'dim', 'plane', 'nodes', 'edges', 'tubes', 'support', 'mass', 'limits'}
_REQUIRED = ('name', 'dim', 'nodes', 'edges', 'support')


def _fail(source: str, fld: str, problem: str) -> RobotModelError:
    return RobotModelError(f'{source}: {fld}: {problem}')


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _as_int(v: Any, source: str, fld: str) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        raise _fail(source, fld, f'expected an integer vertex index, got {v!r}')
    return int(v)


def _as_float(v: Any, source: str, fld: str) -> float:
    if not _is_number(v):
        raise _fail(source, fld, f'expected a number, got {v!r}')
    f = float(v)
    if not math.isfinite(f):
        raise _fail(source, fld, f'value is not finite ({v!r}): NaN/inf are not allowed')
    return f


def default_mass(n: int, edges: np.ndarray, total: float = 1.0) -> np.ndarray:
    """Uniform edges, half of each edge's mass to each end (sec. 2.6.1):
    ``m_i = total d_i / (2 N_L)``.

    Parameters
    ----------
    n : int
    edges : ndarray of int, shape (m, 2)
    total : float

    Returns
    -------
    ndarray, shape (n,)
    """
    deg = np.bincount(np.asarray(edges, dtype=int).reshape(-1), minlength=n).astype(float)
    m = max(len(edges), 1)
    return total * deg / (2.0 * m)


def _parse_limits(data: Any, source: str) -> Limits:
    if data is None:
        return Limits()
    if not isinstance(data, Mapping):
        raise _fail(source, 'limits', f'expected a mapping, got {type(data).__name__}')
    known = set(Limits.__dataclass_fields__)
    unknown = sorted(set(data) - known)
    if unknown:
        raise _fail(source, f'limits.{unknown[0]}',
                    f'unknown limit (known: {", ".join(sorted(known))})')
    vals = {k: _as_float(v, source, f'limits.{k}') for k, v in data.items()}
    lim = Limits(**vals)
    for k in known:
        if getattr(lim, k) < 0.0:
            raise _fail(source, f'limits.{k}', f'must not be negative (got {getattr(lim, k)})')
    if lim.length_min <= 0.0:
        raise _fail(source, 'limits.length_min', f'must be positive (got {lim.length_min})')
    if lim.length_max <= lim.length_min:
        raise _fail(source, 'limits.length_max',
                    f'inverted limits: length_max {lim.length_max} <= length_min {lim.length_min}')
    if lim.angle_min_deg >= 180.0:
        raise _fail(source, 'limits.angle_min_deg',
                    f'must be below 180 degrees (got {lim.angle_min_deg})')
    if lim.move_max <= 0.0:
        raise _fail(source, 'limits.move_max', f'must be positive (got {lim.move_max})')
    if lim.rigidity_index_min >= 1.0:
        raise _fail(source, 'limits.rigidity_index_min',
                    f'must be below 1 (the index is at most 1; got {lim.rigidity_index_min})')
    return lim


def robot_from_dict(data: Any, source: str = '<dict>') -> Robot:
    """Validate a parsed robot description and build a :class:`Robot`.

    Parameters
    ----------
    data : dict
        The parsed YAML mapping (schema in the module docstring).
    source : str
        Name used in error messages (the file path).

    Returns
    -------
    Robot

    Raises
    ------
    RobotModelError
        On any malformed field; the message names ``source``, the field and the problem.
    """
    if data is None:
        raise _fail(source, '<document>', 'empty robot description')
    if not isinstance(data, Mapping):
        raise _fail(source, '<document>', 'expected a mapping at the top level, got '
                                          f'{type(data).__name__}')
    unknown = sorted(str(k) for k in set(data) - _TOP_KEYS)
    if unknown:
        raise _fail(source, unknown[0], f'unknown field (known: {", ".join(sorted(_TOP_KEYS))})')
    for key in _REQUIRED:
        if key not in data or data[key] is None:
            raise _fail(source, key, 'missing required field')
    # programmatic callers may pass arrays or tuples; YAML gives lists
    data = dict(data)
    for key in ('nodes', 'edges', 'support'):
        if isinstance(data[key], (tuple, np.ndarray)):
            data[key] = np.asarray(data[key]).tolist()

    name = data['name']
    if not isinstance(name, str) or not name.strip():
        raise _fail(source, 'name', f'expected a non-empty string, got {name!r}')

    dim = data['dim']
    if isinstance(dim, bool) or dim not in (2, 3):
        raise _fail(source, 'dim', f'must be 2 or 3, got {dim!r}')
    dim = int(dim)

    plane = data.get('plane')
    if dim == 2:
        if plane is None:
            raise _fail(source, 'plane', 'missing required field for a 2D robot: vertical (x '
                                         'horizontal, y up, ground y >= 0) or floor (x, y on a '
                                         'horizontal floor)')
        if plane not in PLANES:
            raise _fail(source, 'plane', f'must be one of {", ".join(PLANES)}, got {plane!r}')
    elif plane is not None:
        raise _fail(source, 'plane', f'only 2D robots have a plane (dim is {dim}), got {plane!r}')

    # nodes -------------------------------------------------------------------------------------
    nodes = data['nodes']
    if not isinstance(nodes, list) or len(nodes) == 0:
        raise _fail(source, 'nodes', 'expected a non-empty list of coordinate lists')
    x0 = np.zeros((len(nodes), dim))
    for i, p in enumerate(nodes):
        if not isinstance(p, list):
            raise _fail(source, f'nodes[{i}]', f'expected a list of {dim} coordinates, got {p!r}')
        if len(p) != dim:
            raise _fail(source, f'nodes[{i}]', f'wrong coordinate count: {len(p)} given, dim '
                                               f'is {dim}')
        for j, v in enumerate(p):
            x0[i, j] = _as_float(v, source, f'nodes[{i}][{j}]')
    n = len(nodes)

    # edges -------------------------------------------------------------------------------------
    raw_edges = data['edges']
    if not isinstance(raw_edges, list) or len(raw_edges) == 0:
        raise _fail(source, 'edges', 'expected a non-empty list of vertex pairs')
    edges = np.zeros((len(raw_edges), 2), dtype=int)
    seen: dict[frozenset, int] = {}
    for k, e in enumerate(raw_edges):
        if not isinstance(e, list) or len(e) != 2:
            raise _fail(source, f'edges[{k}]', f'expected a pair [i, j], got {e!r}')
        i, j = (_as_int(v, source, f'edges[{k}]') for v in e)
        for v in (i, j):
            if not 0 <= v < n:
                raise _fail(source, f'edges[{k}]', f'unknown vertex {v} (vertices are 0..{n - 1})')
        if i == j:
            raise _fail(source, f'edges[{k}]', f'self-loop (vertex {i} to itself)')
        key = frozenset((i, j))
        if key in seen:
            raise _fail(source, f'edges[{k}]', f'duplicate edge [{i}, {j}] (same as '
                                               f'edges[{seen[key]}])')
        seen[key] = k
        length = float(np.linalg.norm(x0[i] - x0[j]))
        if length < 1e-9:
            raise _fail(source, f'edges[{k}]', f'zero-length edge: vertices {i} and {j} coincide')
        edges[k] = (i, j)
    lengths = np.linalg.norm(x0[edges[:, 0]] - x0[edges[:, 1]], axis=1)

    # tubes -------------------------------------------------------------------------------------
    tubes: list[Tube] = []
    modules: list[Module] = []
    raw_tubes = data.get('tubes')
    if raw_tubes is not None:
        if not isinstance(raw_tubes, list):
            raise _fail(source, 'tubes', 'expected a list of tubes, got '
                                         f'{type(raw_tubes).__name__}')
        owner: dict[int, int] = {}
        for t, tube in enumerate(raw_tubes):
            fld = f'tubes[{t}]'
            if not isinstance(tube, Mapping):
                raise _fail(source, fld, f'expected a mapping with "stops", got {tube!r}')
            extra = sorted(set(tube) - {'stops', 'length'})
            if extra:
                raise _fail(source, f'{fld}.{extra[0]}', 'unknown field (known: length, stops)')
            stops = tube.get('stops')
            if not isinstance(stops, list) or len(stops) < 3:
                raise _fail(source, f'{fld}.stops', 'expected a cycle of at least 3 vertices')
            stops_i = []
            for s, v in enumerate(stops):
                v = _as_int(v, source, f'{fld}.stops[{s}]')
                if not 0 <= v < n:
                    raise _fail(source, f'{fld}.stops[{s}]',
                                f'unknown vertex {v} (vertices are 0..{n - 1})')
                stops_i.append(v)
            edge_ids = []
            n_stops = len(stops_i)
            for s in range(n_stops):
                a, b = stops_i[s], stops_i[(s + 1) % n_stops]
                key = frozenset((a, b))
                if a == b or key not in seen:
                    raise _fail(source, f'{fld}.stops',
                                f'stops {s} -> {(s + 1) % n_stops} (vertices {a} -> {b}) are '
                                'not an edge')
                k = seen[key]
                if k in owner:
                    raise _fail(source, f'{fld}.stops',
                                f'edge {k} [{a}, {b}] is already in tubes[{owner[k]}]: an edge is '
                                'in two tubes')
                owner[k] = t
                edge_ids.append(k)
            total = float(lengths[edge_ids].sum())
            if 'length' in tube and tube['length'] is not None:
                given = _as_float(tube['length'], source, f'{fld}.length')
                if abs(given - total) > 1e-6 + 1e-5 * total:
                    raise _fail(source, f'{fld}.length',
                                f'tube length {given} disagrees with the sum of its edge lengths '
                                f'{total:.6f}')
            tubes.append(Tube(index=t, stops=tuple(stops_i), edge_ids=tuple(edge_ids),
                              length=total))
            for s, v in enumerate(stops_i):
                modules.append(Module(id=len(modules), vertex=v, tube=t, stop=s, passive=(s == 0)))

    # support -----------------------------------------------------------------------------------
    support = data['support']
    if not isinstance(support, list):
        raise _fail(source, 'support', f'expected a list of vertex indices, got {support!r}')
    want = 3 if dim == 3 else 2
    sup = []
    for s, v in enumerate(support):
        v = _as_int(v, source, f'support[{s}]')
        if not 0 <= v < n:
            raise _fail(source, f'support[{s}]', f'support vertex {v} does not exist (vertices are '
                                                 f'0..{n - 1})')
        if v in sup:
            raise _fail(source, f'support[{s}]', f'vertex {v} listed twice')
        sup.append(v)
    if len(sup) != want:
        raise _fail(source, 'support', f'expected {want} vertices for dim {dim}, got {len(sup)}')

    # mass --------------------------------------------------------------------------------------
    raw_mass = data.get('mass')
    if raw_mass is None:
        mass = default_mass(n, edges)
    else:
        if (not isinstance(raw_mass, Mapping) or len(raw_mass) != 1
            or next(iter(raw_mass)) not in ('per_node', 'total')):
            raise _fail(source, 'mass', 'expected {per_node: [...]} or {total: M}')
        if 'per_node' in raw_mass:
            pn = raw_mass['per_node']
            if not isinstance(pn, list) or len(pn) != n:
                raise _fail(source, 'mass.per_node', f'expected a list of {n} masses')
            mass = np.array([_as_float(v, source, f'mass.per_node[{i}]') for i, v in enumerate(pn)])
            if np.any(mass < 0.0) or mass.sum() <= 0.0:
                raise _fail(source, 'mass.per_node',
                            'masses must be non-negative with a positive sum')
        else:
            total = _as_float(raw_mass['total'], source, 'mass.total')
            if total <= 0.0:
                raise _fail(source, 'mass.total', f'must be positive (got {total})')
            mass = default_mass(n, edges, total)

    limits = _parse_limits(data.get('limits'), source)

    nbrs: list[set] = [set() for _ in range(n)]
    inc: list[list] = [[] for _ in range(n)]
    for k, (i, j) in enumerate(edges):
        nbrs[i].add(int(j))
        nbrs[j].add(int(i))
        inc[i].append(k)
        inc[j].append(k)
    adj = (tuple(tuple(sorted(s)) for s in nbrs), tuple(tuple(s) for s in inc))

    x0.setflags(write=False)
    edges.setflags(write=False)
    mass = np.asarray(mass, dtype=float)
    mass.setflags(write=False)
    return Robot(name=name.strip(), dim=dim, x0=x0, edges=edges, tubes=tuple(tubes),
                 support=tuple(sup), mass=mass, limits=limits, modules=tuple(modules),
                 plane=plane, source=source, _adj=adj)


def load_robot(path: str | Path) -> Robot:
    """Load and validate a robot description file.

    Parameters
    ----------
    path : str or Path
        YAML file. A bare name like ``'octahedron'`` is looked up in the shipped library
        (:func:`library_dir`).

    Returns
    -------
    Robot

    Raises
    ------
    RobotModelError
        File missing or unreadable, YAML syntax error, empty or non-mapping document, or any
        invalid field (see :func:`robot_from_dict`).
    """
    p = _robot_source(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise RobotModelError(f'{p}: <file>: cannot read robot file '
                              f'({exc.strerror or exc})') from None
    return _parse_robot(text, str(p))


_SHARED: dict = {}      # (resolved path, file text) -> Robot (shared_robot)


def shared_robot(path: str | Path) -> Robot:
    """:func:`load_robot`, one object per process and robot file content.

    The nodes a container hosts (many modules of one robot in one process) then hold the *same*
    :class:`Robot`, so every cache keyed by the robot object (the control spec and module graph,
    the measurement layout, the realised motion of an agreed ``x_dot``) is computed once per
    process instead of once per node. A robot's arrays are read-only, so sharing it is safe; a file
    edited on disk is a new key (its text is part of it) and is loaded afresh.

    Raises
    ------
    RobotModelError
        As :func:`load_robot`.
    """
    p = _robot_source(path)
    try:
        text = p.read_text()
    except OSError:
        return load_robot(path)                 # raises with load_robot's message
    key = (str(p.resolve()), text)
    robot = _SHARED.get(key)
    if robot is None:
        robot = _parse_robot(text, str(p))
        if len(_SHARED) >= 16:
            _SHARED.clear()
        _SHARED[key] = robot
    return robot


def _robot_source(path: str | Path) -> Path:
    """The file :func:`load_robot` reads for ``path`` (a bare name: the library's file)."""
    p = Path(path)
    if not p.exists() and p.suffix == '' and p.parent == Path('.'):
        try:
            lib = library_path(str(path))
        except FileNotFoundError as exc:           # truss_kinematics not installed
            raise RobotModelError(f'{path}: <file>: not a file, and the robot library cannot be '
                                  f'found: {exc}') from None
        if lib.exists():
            p = lib
    return p


def _parse_robot(text: str, source: str) -> Robot:
    import yaml

    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark is not None else ''
        problem = getattr(exc, 'problem', None) or str(exc)
        raise RobotModelError(f'{source}: <document>: YAML syntax error{where}: '
                              f'{problem}') from None
    return robot_from_dict(data, source=source)


def library_dir() -> Path:
    """Directory of the shipped robot library, ``share/truss_kinematics/config/robots`` of the
    installed package (found through the ament index, :func:`truss_util.data.share_path`)."""
    from truss_util.data import share_path
    return share_path('truss_kinematics', 'config', 'robots')


def library_path(name: str) -> Path:
    """Path of the library robot ``name`` (``<library_dir>/<name>.yaml``)."""
    return library_dir() / f'{name}.yaml'
