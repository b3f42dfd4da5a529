"""Robot model loading and validation of malformed descriptions."""
from __future__ import annotations

import copy

import numpy as np
import pytest

from truss_kinematics.model import Limits, RobotModelError, load_robot, robot_from_dict

from .conftest import LIBRARY, ROBOTS_DIR, robot

GOOD = {
    'name': 'tri_tet', 'dim': 3,
    'nodes': [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.8, 0.0], [0.5, 0.3, 0.8]],
    'edges': [[0, 1], [1, 2], [2, 0], [0, 3], [1, 3], [2, 3]],
    'tubes': [{'stops': [0, 1, 2]}],
    'support': [0, 1, 2],
}


def _bad(**changes):
    d = copy.deepcopy(GOOD)
    for k, v in changes.items():
        if v is None:
            d.pop(k, None)
        else:
            d[k] = v
    return d


def test_good_dict_loads():
    r = robot_from_dict(copy.deepcopy(GOOD))
    assert r.n == 4 and r.m == 6 and r.is_isoperimetric
    assert r.tubes[0].edge_ids == (0, 1, 2)
    assert r.tubes[0].length == pytest.approx(1.0 + 2 * np.hypot(0.5, 0.8))
    assert r.limits == Limits()
    assert r.mass.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(r.mass, r.degrees() / (2.0 * r.m))      # sec. 2.6.1


@pytest.mark.parametrize('name', LIBRARY)
def test_library_loads(name):
    r = robot(name)
    assert r.name == name and r.source.endswith(f'{name}.yaml')


def test_library_by_bare_name():
    assert load_robot('k5').name == 'k5'


def test_library_files_match_builders():
    from truss_kinematics.library import library_dicts
    for name, d in library_dicts().items():
        r = robot(name)
        np.testing.assert_allclose(r.x0, np.array(d['nodes']), atol=1e-11)
        assert r.edges.tolist() == d['edges']


def test_octahedron_structure():
    r = robot('octahedron')
    assert (r.n, r.m, len(r.tubes), r.n_modules) == (6, 12, 4, 12)
    assert len(r.active_modules) == 8 and len(r.passive_modules) == 4
    assert all(len(r.modules_at_vertex(i)) == 2 for i in range(r.n))
    assert all(t.length == pytest.approx(3.4) for t in r.tubes)
    # module 1 = tube 0 stop 1 (vertex 1): tube neighbours 0 and 2, plus the other
    # module at vertex 1
    other = [mm for mm in r.modules_at_vertex(1) if mm != 1]
    assert r.module_neighbours(1) == tuple(sorted({0, 2, *other}))
    # neighbour relation is symmetric
    for a in range(r.n_modules):
        for b in r.module_neighbours(a):
            assert a in r.module_neighbours(b)


def test_single_tube_modules():
    r = robot('single_tube_2d')
    assert r.n_modules == 9 and len(r.active_modules) == 8 and r.passive_modules == (0,)
    assert r.tubes[0].length == pytest.approx(6.8)


def test_graph_queries():
    r = robot('truss_fig45_2d')
    assert r.vertex_neighbours(5) == (3, 4)
    assert r.incident_edges(5) == (7, 8)
    assert r.edge_owner(3) == 1
    assert not r.is_isoperimetric and r.active_modules == ()


CASES = [
    (_bad(edges=[[0, 1], [1, 7], [2, 0], [0, 3], [1, 3], [2, 3]]), r'edges\[1\]: unknown vertex 7'),
    (_bad(edges=[[0, 1], [1, 1], [2, 0]]), r'edges\[1\]: self-loop'),
    (_bad(edges=[[0, 1], [1, 2], [2, 0], [1, 0]]),
     r'edges\[3\]: duplicate edge \[1, 0\] \(same as edges\[0\]\)'),
    (_bad(nodes=[[0.0, 0.0, 0.0], [1.0, 0.0], [0.5, 0.8, 0.0], [0.5, 0.3, 0.8]]),
     r'nodes\[1\]: wrong coordinate count'),
    (_bad(nodes=[[0.0, 0.0, 0.0], [1.0, float('nan'), 0.0], [0.5, 0.8, 0.0], [0.5, 0.3, 0.8]]),
     r'nodes\[1\]\[1\]: .*NaN/inf'),
    (_bad(nodes=[[0.0, 0.0, 0.0], [1.0, 0.0, float('inf')], [0.5, 0.8, 0.0], [0.5, 0.3, 0.8]]),
     r'nodes\[1\]\[2\]: .*not finite'),
    (_bad(nodes=[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.5, 0.8, 0.0], [0.5, 0.3, 0.8]]),
     r'edges\[0\]: zero-length edge'),
    (_bad(tubes=[{'stops': [0, 1, 9]}]), r'tubes\[0\]\.stops\[2\]: unknown vertex 9'),
    (_bad(edges=[[0, 1], [1, 2], [0, 3], [1, 3], [2, 3]]),
     r'tubes\[0\]\.stops: stops 2 -> 0 \(vertices 2 -> 0\) are not an edge'),
    (_bad(tubes=[{'stops': [0, 1, 2]}, {'stops': [0, 1, 3]}]),
     r'tubes\[1\]\.stops: edge 0 .* an edge is in two tubes'),
    (_bad(tubes=[{'stops': [0, 1, 2], 'length': 3.4}]),
     r'tubes\[0\]\.length: tube length 3.4 disagrees'),
    (_bad(support=[0, 1, 5]), r'support\[2\]: support vertex 5 does not exist'),
    (_bad(support=[0, 1]), r'support: expected 3 vertices'),
    (_bad(limits={'length_min': 2.0, 'length_max': 1.0}), r'limits\.length_max: inverted limits'),
    (_bad(limits={'collision_distance': -0.1}), r'limits\.collision_distance: must not be '
                                                r'negative'),
    (_bad(limits={'length_min': -0.5}), r'limits\.length_min: must not be negative'),
    (_bad(limits={'move_max': 0.0}), r'limits\.move_max: must be positive'),
    (_bad(limits={'lenght_max': 3.0}), r'limits\.lenght_max: unknown limit'),
    (_bad(limits={'length_max': 'long'}), r'limits\.length_max: expected a number'),
    (_bad(dim=4), r'dim: must be 2 or 3'),
    (_bad(plane='vertical'), r'plane: only 2D robots have a plane \(dim is 3\)'),
    (dict(_bad(dim=2, nodes=[[0.0, 0.0], [1.0, 0.0], [0.5, 0.8]], edges=[[0, 1], [1, 2], [0, 2]],
               tubes=None, support=[0, 1]), plane='horizontal'),
     r"plane: must be one of vertical, floor, got 'horizontal'"),
    (_bad(dim=2, nodes=[[0.0, 0.0], [1.0, 0.0], [0.5, 0.8]], edges=[[0, 1], [1, 2], [0, 2]],
          tubes=None, support=[0, 1]), r'plane: missing required field for a 2D robot'),
    (_bad(nodes=None), r'nodes: missing required field'),
    (_bad(colour='red'), r'colour: unknown field'),
    (_bad(edges=[[0, 1.5], [1, 2]]), r'edges\[0\]: expected an integer'),
    (_bad(mass={'per_node': [1.0, 1.0]}), r'mass\.per_node: expected a list of 4 masses'),
    (None, r'<document>: empty robot description'),
    ([1, 2, 3], r'<document>: expected a mapping'),
]


@pytest.mark.parametrize('data, match', CASES, ids=[c[1][:40] for c in CASES])
def test_malformed_dicts_rejected(data, match):
    with pytest.raises(RobotModelError, match=r'^bad\.yaml: ' + match):
        robot_from_dict(data, source='bad.yaml')


FILE_CASES = [
    ('', r'empty robot description'),
    ('# only a comment\n', r'empty robot description'),
    ('- 1\n- 2\n', r'expected a mapping at the top level, got list'),
    ('just a string\n', r'expected a mapping at the top level, got str'),
    ('name: [unclosed\n', r'YAML syntax error at line'),
    ('name: x\ndim: 2\nplane: vertical\nnodes: [[0.0, 0.0], [1.0, .nan]]\nedges: [[0, 1]]\n'
     'support: [0, 1]\n', r'nodes\[1\]\[1\]: .*NaN'),
    ('name: x\ndim: 2\nnodes: [[0.0, 0.0], [1.0, 0.0]]\nedges: [[0, 1]]\nsupport: [0, 1]\n',
     r'plane: missing required field for a 2D robot: vertical .* or floor'),
]


@pytest.mark.parametrize('text, match', FILE_CASES)
def test_malformed_files_rejected(tmp_path, text, match):
    p = tmp_path / 'robot.yaml'
    p.write_text(text)
    with pytest.raises(RobotModelError, match=match) as info:
        load_robot(p)
    assert str(p) in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(RobotModelError, match=r'nope\.yaml: <file>: cannot read robot file'):
        load_robot(tmp_path / 'nope.yaml')


def test_robot_is_immutable():
    r = robot('k5')
    with pytest.raises(ValueError):
        r.x0[0, 0] = 1.0
    assert ROBOTS_DIR.is_dir()


def test_arrays_accepted_programmatically():
    d = copy.deepcopy(GOOD)
    d['nodes'] = np.array(d['nodes'])
    d['edges'] = np.array(d['edges'])
    d['support'] = (0, 1, 2)
    r = robot_from_dict(d)
    np.testing.assert_array_equal(r.x0, np.array(GOOD['nodes']))


@pytest.mark.parametrize('name, plane, ground, horizontal', [
    ('truss_fig45_2d', 'vertical', True, 1), ('triangle3_2d', 'floor', False, 2),
    ('single_tube_2d', 'floor', False, 2), ('octahedron', None, True, 2), ('k5', None, True, 2)])
def test_plane_of_the_library_robots(name, plane, ground, horizontal):
    """The 2D kind: a vertical-plane robot has a ground (y >= 0) and one horizontal coordinate, a
    floor-plane robot none and two; 3D robots have no plane field."""
    r = robot(name)
    assert r.plane == plane and r.has_ground is ground and r.n_horizontal == horizontal


def test_shared_robot_is_one_object_per_file_content(tmp_path):
    """``shared_robot``: the same path gives the same (read-only) object, equal to a fresh
    ``load_robot``; an edited file is loaded afresh; a missing file raises as ``load_robot``."""
    from truss_kinematics.model import shared_robot
    src = ROBOTS_DIR / 'octahedron.yaml'
    f = tmp_path / 'octahedron.yaml'
    f.write_text(src.read_text())
    a, b = shared_robot(f), shared_robot(str(f))
    assert a is b
    fresh = load_robot(f)
    assert fresh is not a
    np.testing.assert_array_equal(a.x0, fresh.x0)
    np.testing.assert_array_equal(a.edges, fresh.edges)
    assert not a.x0.flags.writeable
    f.write_text(src.read_text().replace('name: octahedron', 'name: octahedron_edited', 1))
    c = shared_robot(f)
    assert c is not a and c.name == 'octahedron_edited'
    with pytest.raises(RobotModelError, match='cannot read robot file'):
        shared_robot(tmp_path / 'missing.yaml')
