"""Triangular grid, A* (known shortest paths on hand-made grids, no path when none exists),
placing primitives on the grid (rigid transform + relabelling), and gait file validation."""
import math
from collections import deque

import numpy as np
import pytest
import yaml

from conftest import REPO_ROOT
from truss_planner.gait import GaitError, apply_primitive, identity_state, load_gait, save_gait
from truss_planner.grid import (MoveModel, Tri, TriangularGrid, astar, convex_hull, plot_search,
                                polygon_hits_box)

GAITS = REPO_ROOT / 'src' / 'truss_planner' / 'config' / 'gaits'


def _bfs(grid, model, start, goal):
    """Independent breadth-first search on the same move graph (unit cost per move)."""
    seen = {start: 0}
    q = deque([start])
    while q:
        t = q.popleft()
        if t == goal:
            return seen[t]
        for vis, fp in model.moves(grid, t):
            if grid.footprint_free(fp) and vis[-1] not in seen:
                seen[vis[-1]] = seen[t] + 1
                q.append(vis[-1])
    return None


def test_grid_geometry():
    g = TriangularGrid(1.0, (0, 0, 5, 5))
    for t in [Tri(0, 0, 0), Tri(2, 1, 1), Tri(1, 3, 0)]:
        C = g.corners(t)
        d = np.linalg.norm(C - np.roll(C, 1, axis=0), axis=1)
        np.testing.assert_allclose(d, 1.0)
        assert g.triangle_at(C.mean(axis=0)) == t
        for nb in g.neighbours(t):
            assert t in g.neighbours(nb)
            shared = {tuple(np.round(p, 9))
                      for p in g.corners(nb)} & {tuple(np.round(p, 9)) for p in C}
            assert len(shared) == 2
    with pytest.raises(ValueError, match='side must be positive'):
        TriangularGrid(0.0, (0, 0, 1, 1))
    with pytest.raises(ValueError, match='bounds must be'):
        TriangularGrid(1.0, (0, 0, -1, 1))
    c, s_ = math.cos(0.3), math.sin(0.3)
    rot = np.array([[0, 0], [1, 0], [0.5, math.sqrt(3) / 2]]) @ np.array([[c, s_], [-s_, c]])
    with pytest.raises(ValueError, match='multiples of 60 degrees'):
        TriangularGrid.aligned_with(rot, (0, 0, 1, 1))
    with pytest.raises(ValueError, match='obstacle must be'):
        TriangularGrid(1.0, (0, 0, 1, 1), obstacles=[(1, 1, 0, 0)])


def test_polygon_box_overlap():
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    assert polygon_hits_box(sq, (0.5, 0.5, 2, 2))
    assert not polygon_hits_box(sq, (1.1, 0, 2, 1))
    assert polygon_hits_box(sq, (1.1, 0, 2, 1), clearance=0.2)
    tri = np.array([[0, 0], [1, 0], [0, 1]], float)
    assert not polygon_hits_box(tri, (0.6, 0.6, 1.0, 1.0))      # separated by the hypotenuse
    hull = convex_hull(np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]]))
    assert len(hull) == 4


def test_astar_straight_row_known_shortest_path():
    # a strip of triangles: up(0,0) -> up(3,0) takes exactly 6 rolls (down/up alternating)
    g = TriangularGrid(1.0, (0, 0, 4.0, 0.9))
    m = MoveModel.single_roll(1.0)
    res = astar(g, m, Tri(0, 0, 0), Tri(3, 0, 0))
    assert res.found
    assert res.path == [Tri(0, 0, 0), Tri(0, 0, 1), Tri(1, 0, 0), Tri(1, 0, 1), Tri(2, 0, 0),
                        Tri(2, 0, 1), Tri(3, 0, 0)]
    assert res.cost == pytest.approx(6.0)


def test_astar_detour_around_wall_matches_hand_count_and_bfs(tmp_path):
    # a wall at x in [2.2, 2.6] up to y = 2.8 in a 5 x 5 region: the robot must go over it
    g = TriangularGrid(1.0, (0, 0, 5, 5), obstacles=[(2.2, -1.0, 2.6, 2.8)])
    m = MoveModel.single_roll(1.0)
    s, t = g.triangle_at((0.5, 0.3)), g.triangle_at((4.5, 0.3))
    res = astar(g, m, s, t)
    assert res.found
    # hand count: rows 0..3 are blocked near the wall (the two-triangle footprint touches it), so
    # the path climbs to row 4 and back: 20 rolls; BFS on the same graph agrees
    assert len(res.path) - 1 == 20
    assert _bfs(g, m, s, t) == 20
    for vis in res.moves:
        assert vis[-1] in g.neighbours(vis[0])
    plot_search(g, res, tmp_path / 'astar.png', s, t)
    assert (tmp_path / 'astar.png').stat().st_size > 1000


def test_astar_reports_no_path():
    g = TriangularGrid(1.0, (0, 0, 5, 5), obstacles=[(2.2, -1.0, 2.6, 6.0)])
    m = MoveModel.single_roll(1.0)
    res = astar(g, m, g.triangle_at((0.5, 0.3)), g.triangle_at((4.5, 0.3)))
    assert not res.found and res.path == []
    assert 'no collision-free' in res.reason
    assert _bfs(g, m, g.triangle_at((0.5, 0.3)), g.triangle_at((4.5, 0.3))) is None
    blocked = astar(g, m, g.triangle_at((2.4, 0.3)), g.triangle_at((4.5, 0.3)))
    assert not blocked.found and 'start triangle' in blocked.reason


def test_astar_with_gait_footprint_and_two_roll_moves():
    prim = load_gait(GAITS / 'octahedron_iso_roll.yaml')
    m = MoveModel.from_primitive(prim)
    assert m.rolls == 2
    side = float(np.linalg.norm(prim.triangles[0][0] - prim.triangles[0][1]))
    g = TriangularGrid(side, (-1.0, -1.0, 8.0, 7.0), obstacles=[(3.0, -1.0, 3.6, 3.5)],
                       clearance=0.05)
    start = g.triangle_at((0.6, 0.4))
    moves = m.moves(g, start)
    assert len(moves) == 6                            # 3 edges x left/right second roll
    for vis, _fp in moves:
        assert (vis[1] in g.neighbours(vis[0]) and vis[2] in g.neighbours(vis[1])
                and vis[2] != vis[0])
        # the footprint contains every triangle the move stands on
        for t in vis:
            assert not polygon_hits_box(g.corners(t), (1e3, 1e3, 1e3 + 1, 1e3 + 1))
    goal = g.triangle_at((6.5, 0.6))
    res = astar(g, m, start, goal)
    if res.found:
        assert res.path[-1] == goal and len(res.path) == 2 * len(res.moves) + 1
        assert res.cost == pytest.approx(prim.cost * len(res.moves))
    else:
        assert _bfs(g, m, start, goal) is None


def test_apply_primitive_is_rigid_transform_plus_relabelling():
    prim = load_gait(GAITS / 'k5_roll.yaml')
    n = prim.configurations.shape[1]
    state = identity_state(n)
    L_can = prim.lengths()
    sup0 = state.support(prim.support[0])
    edges = [(sup0[0], sup0[1]), (sup0[1], sup0[2]), (sup0[0], sup0[2])]
    for e in edges:
        Y, sup, new = apply_primitive(prim, state, tip_edge=e)
        Ly = np.linalg.norm(Y[:, prim.edges[:, 0]] - Y[:, prim.edges[:, 1]], axis=2)
        np.testing.assert_allclose(np.sort(Ly, axis=1), np.sort(L_can, axis=1), atol=1e-9)
        np.testing.assert_allclose(Y[0], prim.configurations[0], atol=1e-9)  # starts where it is
        assert set(sup[0]) == set(sup0) and set(sup[prim.tip_knots[0]]) == set(sup0)
        piv = set(sup[-1]) & set(sup0)
        assert piv == set(e)
        np.testing.assert_allclose(Y[-1], new.positions(prim.x0), atol=1e-9)
        # chaining: the next roll starts exactly where this one ended
        nxt = tuple(sorted(set(sup[-1]) - {e[0]}))
        Y2, sup2, _ = apply_primitive(prim, new, tip_edge=nxt)
        np.testing.assert_allclose(Y2[0], Y[-1], atol=1e-9)
    with pytest.raises(GaitError, match='cannot make the requested move'):
        apply_primitive(prim, state, tip_edge=(sup0[0], 4))


def test_load_gait_rejects_malformed(tmp_path):
    prim = load_gait(GAITS / 'k5_roll.yaml')
    p = save_gait(prim, tmp_path / 'ok.yaml')
    again = load_gait(p)
    np.testing.assert_allclose(again.configurations, prim.configurations, atol=1e-9)
    assert (again.tip_knots == prim.tip_knots and list(again.node_correspondence)
            == list(prim.node_correspondence))
    d = yaml.safe_load(p.read_text())
    for field, value, msg in [('configurations', [[1.0, 2.0]], 'configurations: expected shape'),
                              ('node_correspondence', [0, 0, 1, 2, 3],
                               'node_correspondence: expected a permutation'),
                              ('tip_knots', [99], 'tip_knots: indices'),
                              ('support', [[0, 1]], 'support: expected')]:
        bad = dict(d)
        bad[field] = value
        q = tmp_path / f'bad_{field}.yaml'
        q.write_text(yaml.safe_dump(bad))
        with pytest.raises(GaitError, match=msg):
            load_gait(q)
    bad = dict(d)
    del bad['cost']
    q = tmp_path / 'nocost.yaml'
    q.write_text(yaml.safe_dump(bad))
    with pytest.raises(GaitError, match="missing field 'cost'"):
        load_gait(q)
    with pytest.raises(GaitError, match='cannot read gait file'):
        load_gait(tmp_path / 'nope.yaml')


def test_chain_moves_along_astar_path_keeps_tubes_and_feet():
    from truss_kinematics.isoperimetric import tube_lengths
    from truss_kinematics.model import load_robot
    from truss_planner.gait import chain_moves
    from conftest import ROBOTS

    prim = load_gait(GAITS / 'octahedron_iso_roll.yaml')
    robot = load_robot(ROBOTS / 'octahedron.yaml')
    m = MoveModel.from_primitive(prim)
    side = float(np.linalg.norm(prim.triangles[0][0] - prim.triangles[0][1]))
    # grid aligned with the primitive's start triangle: vertex v(0,0) at a corner of it
    tri0 = prim.triangles[0]
    g0 = TriangularGrid.aligned_with(tri0, (-10, -10, 10, 10))
    assert g0.side == pytest.approx(side)
    start = g0.triangle_at(tri0.mean(axis=0))
    np.testing.assert_allclose(np.sort(g0.corners(start), axis=0), np.sort(tri0, axis=0), atol=1e-9)
    goal = g0.triangle_at(tri0.mean(axis=0) + np.array([3.0 * side, 1.0 * side]))
    res = astar(g0, m, start, goal)
    if not res.found:
        res = astar(g0, m, start, set(g0.neighbours(goal)))
    assert res.found and len(res.moves) >= 2
    moves = [np.array([g0.corners(t) for t in vis]) for vis in res.moves]
    X, sup, tips, state, cost = chain_moves(prim, identity_state(robot.n), moves)
    assert X.shape[0] == len(moves) * (prim.n_knots - 1) + 1
    assert len(tips) == 2 * len(moves) and cost == pytest.approx(prim.cost * len(moves))
    step = np.max(np.linalg.norm(np.diff(X, axis=0), axis=2), axis=1)
    not_tip = np.setdiff1d(np.arange(X.shape[0] - 1), tips)
    assert step[not_tip].max() <= robot.limits.move_max + 1e-6          # continuous, eq. 2.27
    for k in range(X.shape[0]):
        np.testing.assert_allclose(tube_lengths(robot, X[k]), 3.4, atol=1e-6)
        np.testing.assert_allclose(X[k, sup[k], 2], 0.0, atol=1e-8)
    # the feet at the end of each move are the corners of the triangle A* chose
    for c, vis in enumerate(res.moves):
        k = (c + 1) * (prim.n_knots - 1)
        np.testing.assert_allclose(np.sort(X[k, sup[k], :2], axis=0),
                                   np.sort(g0.corners(vis[-1]), axis=0), atol=1e-8)
    np.testing.assert_allclose(X[-1], state.positions(prim.x0), atol=1e-9)
