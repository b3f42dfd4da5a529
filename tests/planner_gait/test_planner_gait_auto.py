"""Rolling primitives derived from the robot file (truss_planner.gait_auto, ``trussbot gaits
--robot``): the derived spec against the hand-written library specs, a generated gait against every
constraint at every knot (checked here from the stored knots with truss_kinematics.constraints and
own geometry), robots without a rolling primitive, and the demo's gait checks."""
import itertools
import math

import numpy as np
import pytest

from conftest import ROBOTS
from truss_kinematics.constraints import constraints
from truss_kinematics.isoperimetric import tube_lengths
from truss_kinematics.model import load_robot
from truss_planner import gaits_cli
from truss_planner.gait import apply_iso2, gait_specs, load_gait
from truss_planner.gait.rolls import _roll_sequence
from truss_planner.gait_auto import (AutoGaitError, derive_spec, knot_violations, rigid_roll,
                                    tip_landings)

HAND = {'octahedron': 'octahedron_iso_roll', 'octahedron_lar': 'octahedron_roll', 'k5': 'k5_roll'}
TOL = 1e-6


def _edge_set(edges):
    return {frozenset(map(int, e)) for e in edges}


def _isometric_automorphisms(robot, x):
    """Brute force: permutations keeping the edges and every pairwise distance of ``x``."""
    D = np.linalg.norm(x[:, None] - x[None], axis=2)
    E = _edge_set(robot.edges)
    out = []
    for p in itertools.permutations(range(robot.n)):
        p = np.array(p)
        if _edge_set(p[robot.edges]) == E and np.allclose(D[np.ix_(p, p)], D, atol=1e-9):
            out.append(p)
    return out


@pytest.mark.parametrize('robot_name', sorted(HAND))
def test_derived_spec_equals_hand_written(robot_name):
    hand = gait_specs()[HAND[robot_name]]
    robot = load_robot(ROBOTS / f'{robot_name}.yaml')
    der = derive_spec(robot, unit_edges=not robot.is_isoperimetric)   # LAR library: unit edges
    spec = der.spec
    np.testing.assert_allclose(spec.x0, hand.x0, atol=1e-12)
    assert (spec.rolls, spec.rigidity, spec.move_max, spec.knots_per_roll, spec.tip_c) == \
        (hand.rolls, hand.rigidity, hand.move_max, hand.knots_per_roll, hand.tip_c)
    # the same correspondence up to the robot's symmetry: sigma = p o sigma_hand o p^-1 for an
    # isometric automorphism p that carries the hand-written support onto the derived one
    inv = np.argsort
    ok = [p for p in _isometric_automorphisms(robot, hand.x0)
          if tuple(p[list(spec.support)]) == tuple(hand.support)
          and np.array_equal(inv(p)[hand.sigma[p]], der.sigma)]
    assert ok, f'derived sigma {der.sigma} is not the hand-written {hand.sigma} up to symmetry'
    # and the end correspondence of the whole primitive is the one of the stored library gait
    _, end = _roll_sequence(hand, hand.rolls)
    p = ok[0]
    np.testing.assert_array_equal(inv(p)[end.pi[p]], der.correspondence)


def test_derived_octahedron_sigma_is_the_antipode_swap():
    robot = load_robot(ROBOTS / 'octahedron.yaml')
    der = derive_spec(robot)
    a, b, c = der.spec.support
    s = der.landing
    assert set(robot.vertex_neighbours(a)) | {a} == set(range(robot.n)) - {s}   # s: a's antipode
    expect = np.arange(robot.n)
    expect[[a, s]] = [s, a]
    np.testing.assert_array_equal(der.sigma, expect)
    assert der.spec.rolls == 2 and len(der.symmetries) == 6


def test_rigid_roll_is_the_rotation_by_the_dihedral_supplement():
    """Regular octahedron: the roll over an edge turns the body by pi - acos(-1/3) (Rodrigues)."""
    robot = load_robot(ROBOTS / 'octahedron.yaml')
    x = np.asarray(robot.x0, float)
    a, b, c, s = 0, 1, 2, 3
    Y = rigid_roll(x, a, b, c, s)
    u = (x[c] - x[b]) / np.linalg.norm(x[c] - x[b])
    K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    phi = math.pi - math.acos(-1.0 / 3.0)
    cands = [(x - x[b]) @ (np.eye(3) + math.sin(f) * K + (1 - math.cos(f)) * K @ K).T + x[b]
             for f in (phi, -phi)]
    R = min(cands, key=lambda Z: abs(Z[s, 2]))
    np.testing.assert_allclose(Y, R, atol=1e-12)
    assert abs(Y[s, 2]) < 1e-12 and Y[:, 2].min() > -1e-12


def test_irregular_robot_has_no_rolling_primitive():
    with pytest.raises(AutoGaitError, match=r'random7: no symmetric roll: .*closest: edge'):
        derive_spec(load_robot(ROBOTS / 'random7.yaml'))


@pytest.mark.parametrize('name, degrees', [('tetrakis', r'\[4, 6, 6\]'),
                                           ('disdyakis', r'\[4, 6, 8\]')])
def test_large_isoperimetric_robots_have_no_grid_primitive_and_say_why(name, degrees):
    """The 36- and 72-module robots roll symmetrically in their file's shape, but no shape of
    them stands on a triangle a relabelling can turn by 120 deg: every triangle of their graphs
    joins vertices of different degrees (graph automorphisms keep degrees)."""
    robot = load_robot(ROBOTS / f'{name}.yaml')
    with pytest.raises(AutoGaitError, match=rf'{name}: the support triangle .* not equilateral'
                                            rf'.*different degrees \({degrees}\)'):
        derive_spec(robot)


def test_planar_robot_has_no_rolling_primitive():
    with pytest.raises(AutoGaitError, match='triangle3_2d: a 2D robot does not roll'):
        derive_spec(load_robot(ROBOTS / 'triangle3_2d.yaml'))


def test_cli_rejects_irregular_robot_with_one_line(tmp_path, capsys):
    assert gaits_cli.main(['--robot', str(ROBOTS / 'random7.yaml'), '--out', str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith('gaits: no rolling primitive: random7: no symmetric roll')
    assert '\n' not in err
    assert not list(tmp_path.iterdir())


def test_cli_rejects_invalid_file(tmp_path, capsys):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: bad\ndim: 3\nnodes: [[0, 0, 0]]\n')
    assert gaits_cli.main(['--robot', str(bad), '--out', str(tmp_path / 'out')]) == 2
    assert 'invalid robot file' in capsys.readouterr().err


def _check_every_knot(prim, robot):
    """Every constraint of eqs. 2.11-2.37 at every knot, from the stored knots."""
    X = prim.configurations
    K = X.shape[0]
    tips = set(prim.tip_knots)
    move = float(prim.info['move_max'])
    rigid = bool(prim.info['rigidity'])
    mass = robot.mass / robot.mass.sum()
    phases = np.cumsum([0] + [1 if k - 1 in tips else 0 for k in range(1, K)])
    for k in range(K):
        x = X[k]
        prev = X[k - 1] if (k > 0 and (k - 1) not in tips) else None
        cs = constraints(robot, x, None, rigidity=rigid, jacobian=False)
        bad = cs.g > TOL
        assert not np.any(bad), f'knot {k}: {list(zip(cs.kind[bad], cs.value[bad], cs.limit[bad]))}'
        if prev is not None:
            assert np.max(np.linalg.norm(x - prev, axis=1)) <= move + TOL            # eq. 2.27
        tri = prim.triangles[phases[k]]
        np.testing.assert_allclose(x[prim.support[k], :2], tri, atol=1e-8)          # eq. 2.31
        np.testing.assert_allclose(x[prim.support[k], 2], 0.0, atol=1e-8)
        com = (mass @ x)[:2]                                                        # eq. 2.32
        A = np.array([tri[1] - tri[0], tri[2] - tri[0]]).T
        l1, l2 = np.linalg.solve(A, com - tri[0])
        bary = (1 - l1 - l2, l1, l2)
        assert min(bary) >= -1e-7, f'knot {k}: centre of mass outside the support {bary}'
        if k in tips:
            assert min(abs(v) for v in bary) < 1e-6                                 # eq. 2.34
        if robot.tubes:                                                             # tubes kept
            np.testing.assert_allclose(tube_lengths(robot, x), [t.length for t in robot.tubes],
                                       atol=1e-6)
    L = prim.lengths()
    for t in tips:                                                                  # eq. 2.37
        assert np.max(np.abs(L[t + 1] - L[t])) <= float(prim.info['tip_c']) + TOL


_GENERATED: dict = {}


def _generate(robot_name, tmp_path_factory, capsys):
    """``trussbot gaits --robot`` once per robot and test session: (gait file, printed output)."""
    if robot_name not in _GENERATED:
        out_dir = tmp_path_factory.mktemp(f'gait_{robot_name}')
        rc = gaits_cli.main(['--robot', str(ROBOTS / f'{robot_name}.yaml'), '--out', str(out_dir),
                             '--quiet', '--no-plot'])
        assert rc == 0
        _GENERATED[robot_name] = (out_dir / f'{robot_name}_roll.yaml', capsys.readouterr().out)
    return _GENERATED[robot_name]


@pytest.mark.parametrize('robot_name', ['k5', 'octahedron_small'])
def test_generated_gait_is_feasible_at_every_knot(robot_name, tmp_path_factory, capsys):
    robot = load_robot(ROBOTS / f'{robot_name}.yaml')
    path, out = _generate(robot_name, tmp_path_factory, capsys)
    assert 'feasible at every knot' in out and 'cost' in out and 'solve' in out
    prim = load_gait(path)
    assert prim.robot == robot_name and (path.parent / 'index.yaml').exists()
    X = prim.configurations
    np.testing.assert_allclose(X[0], robot.x0, atol=1e-9)            # starts as the robot stands
    # ends in the start pose, relabelled by a graph automorphism and moved by a planar isometry
    pi = prim.node_correspondence
    np.testing.assert_allclose(X[-1], apply_iso2(prim.end_isometry, prim.x0[pi]), atol=1e-8)
    assert _edge_set(pi[robot.edges]) == _edge_set(robot.edges)
    if robot.tubes:
        tubes = {frozenset(_edge_set(robot.edges[list(t.edge_ids)])) for t in robot.tubes}
        mapped = {frozenset(_edge_set(pi[robot.edges[list(t.edge_ids)]])) for t in robot.tubes}
        assert mapped == tubes
        assert prim.rolls == 2
    _check_every_knot(prim, robot)
    viol, _ = knot_violations(prim, robot)
    assert viol.shape == (prim.n_knots,) and viol.max() <= TOL
    # stored before the knots were rounded to 1e-10 m in the file
    assert prim.info['knot_max_violation'] == pytest.approx(viol.tolist(), abs=1e-7)
    # each tip knot's frozen shape, rolled rigidly (truss_kinematics.tipping.settle), lands on
    # the planned support with the stored clearance to spare (eq. RL)
    clearance = float(prim.info['landing_clearance'])
    assert clearance >= 0.01
    for land in tip_landings(prim, robot.mass):
        assert land['rigid'] == land['planned'], land
        assert land['clearance'] >= clearance - 1e-4, land    # tip_landings nudges 1e-4 m


def test_knot_violations_sees_a_broken_knot():
    prim = load_gait(gaits_cli.gait_dir() / 'k5_roll.yaml')
    robot = load_robot(ROBOTS / 'k5.yaml')
    prim.configurations = prim.configurations.copy()
    X = prim.configurations
    X[10, 3, 2] += 0.2                                   # the top vertex jumps 0.2 m up at knot 10
    viol, kind = knot_violations(prim, robot)
    move = prim.info['move_max']
    for k in (10, 11):                                   # eq. 2.27 from knot 9 and to knot 11
        assert viol[k] == pytest.approx(np.linalg.norm(X[k, 3] - X[k - 1, 3]) - move, abs=1e-9)
        assert kind[k] == 'move'
    assert viol[:10].max() <= TOL and viol[12:].max() <= TOL


def test_demo_gait_checks(tmp_path):
    from truss_bringup.demo import gait_mismatch, resolve_gait
    lar = load_robot(ROBOTS / 'octahedron_lar.yaml')
    k5 = load_robot(ROBOTS / 'k5.yaml')
    with pytest.raises(ValueError, match='a gait of another size'):
        resolve_gait(lar, 'octahedron_roll')              # the library LAR gait has unit edges
    with pytest.raises(ValueError, match="made for robot 'k5', whose edges are not those"):
        resolve_gait(lar, str(gaits_cli.gait_dir() / 'k5_roll.yaml'))
    assert resolve_gait(k5, 'k5_roll') == 'k5_roll'
    assert gait_mismatch(k5, gaits_cli.gait_dir() / 'k5_roll.yaml') is None


@pytest.mark.parametrize('robot_name', ['k5', 'octahedron_small'])
def test_planner_plans_with_generated_gait(robot_name, tmp_path_factory, capsys):
    """The planner's pieces take the generated gait: start pose on the robot's feet (no
    transition), A* to a goal three body lengths away, a schedule ending over the goal."""
    from truss_planner.gait import place_start_pose
    from truss_planner.session import PlannerSession
    from truss_bringup.demo import default_goal, gait_mismatch
    robot = load_robot(ROBOTS / f'{robot_name}.yaml')
    path, _ = _generate(robot_name, tmp_path_factory, capsys)
    prim = load_gait(path)
    assert gait_mismatch(robot, path) is None
    tubes = [list(t.edge_ids) for t in robot.tubes]
    _, _, dist = place_start_pose(prim, robot.x0, robot.support, tubes)
    assert dist < 1e-9
    goal = default_goal(robot)
    s = PlannerSession(robot, 'gait', bounds=(-12.0, -12.0, 12.0, 12.0), gait=prim)
    s.update_state(robot.x0, robot.support)
    assert s.add_goal(goal)[0]
    cmd = s.tick()
    assert cmd.kind == 'gait'
    X, S = cmd.plan.configurations, cmd.plan.support
    tri = X[-1][S[-1], :2]
    A = np.array([tri[1] - tri[0], tri[2] - tri[0]]).T
    l1, l2 = np.linalg.solve(A, goal - tri[0])
    assert min(1 - l1 - l2, l1, l2) >= -1e-9                  # the goal lies in the last support
    if robot.tubes:
        for x in X:
            np.testing.assert_allclose(tube_lengths(robot, x), [t.length for t in robot.tubes],
                                       atol=1e-6)


def test_cli_does_not_overwrite_another_robots_gait(tmp_path, capsys):
    (tmp_path / 'octahedron_roll.yaml').write_text((gaits_cli.gait_dir() / 'octahedron_roll.yaml')
                                                   .read_text())     # robot: octahedron_lar
    assert gaits_cli.main(['--robot', 'octahedron', '--out', str(tmp_path), '--no-plot']) == 2
    assert "holds a gait of robot 'octahedron_lar'" in capsys.readouterr().err
    assert load_gait(tmp_path / 'octahedron_roll.yaml').robot == 'octahedron_lar'


def test_default_attempts_ladder_and_explicit_settings():
    """Without --margins/--landing-clearance the CLI tries DEFAULT_ATTEMPTS in turn (default
    margins first, then the agents' buffers alone, clearance never below 1 cm); explicit values
    make one attempt."""
    from truss_planner.greedy.schedule import PlanMargins, agent_buffers, default_margins
    k5 = load_robot(ROBOTS / 'k5.yaml')
    ladder = gaits_cli._attempts(k5, None, None)
    assert ladder[0] == (default_margins(k5), 0.02)
    assert all(mg == agent_buffers(k5) for mg, _ in ladder[1:])
    assert min(lc for _, lc in ladder) == 0.01
    for before, after in zip(ladder[:-1], ladder[1:]):   # each step relaxes something
        assert before != after
    assert gaits_cli._attempts(k5, None, 0.03) == [(default_margins(k5), 0.03)]
    assert gaits_cli._attempts(k5, [0, 0, 0, 0], None) == [(PlanMargins(), 0.02)]
    for robot in (k5, load_robot(ROBOTS / 'octahedron.yaml')):
        b, d = agent_buffers(robot), default_margins(robot)
        assert all(getattr(b, f) <= getattr(d, f)
                   for f in ('length', 'collision', 'angle', 'rigidity'))


def test_cli_rejects_negative_landing_clearance(capsys):
    assert gaits_cli.main(['--robot', str(ROBOTS / 'k5.yaml'), '--landing-clearance', '-0.01',
                           '--no-plot']) == 2
    assert '--landing-clearance must be >= 0' in capsys.readouterr().err
