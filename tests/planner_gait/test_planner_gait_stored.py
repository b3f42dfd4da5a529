"""Stored gait primitives (src/truss_planner/config/gaits): symmetric end with the stated node
correspondence, and every constraint of eqs. 2.31-2.38 holds along them, checked independently of
the optimiser (truss_kinematics.constraints, an exact segment-distance minimisation, own
geometry); the optimiser, run again from its initial guess, reproduces each library primitive
(cost, configurations, the same independent feasibility check)."""
import numpy as np
import pytest
from scipy.optimize import minimize

from conftest import REPO_ROOT, ROBOTS
from truss_kinematics.constraints import collision_pairs, constraints
from truss_kinematics.isoperimetric import tube_lengths
from truss_kinematics.model import load_robot
from truss_kinematics.rigidity import rigidity_index
from truss_planner.gait import (DISSERTATION, apply_iso2, build_problem, gait_specs, length_ratio,
                                load_gait, optimise_primitive)

GAITS = REPO_ROOT / 'src' / 'truss_planner' / 'config' / 'gaits'
ROBOT_FILE = {'k5': 'k5.yaml', 'octahedron_lar': 'octahedron_lar.yaml',
              'octahedron': 'octahedron.yaml'}
LIBRARY = ['octahedron_iso_roll', 'k5_roll', 'k5_evert', 'octahedron_roll']
REPEATING = ['k5_roll_repeating', 'k5_evert_repeating', 'octahedron_roll_repeating']
TOL = 1e-6


def _load(name):
    path = GAITS / f'{name}.yaml'
    assert path.exists(), f'{path} missing: run python -m truss_planner.gaits_cli'
    prim = load_gait(path)
    robot = load_robot(ROBOTS / ROBOT_FILE[prim.robot])
    return prim, robot


def _edge_set(edges):
    return {frozenset(map(int, e)) for e in edges}


@pytest.mark.parametrize('name', LIBRARY)
def test_ends_in_symmetric_configuration_with_stated_correspondence(name):
    prim, robot = _load(name)
    X = prim.configurations
    np.testing.assert_allclose(X[0], prim.x0, atol=1e-9)
    # the end is the start shape moved rigidly and relabelled: X^N[i] = G(x0[pi[i]])
    np.testing.assert_allclose(X[-1], apply_iso2(prim.end_isometry,
                                                 prim.x0[prim.node_correspondence]), atol=1e-8)
    # G is a planar isometry mapping the first support triangle onto the last one
    R = prim.end_isometry[:2, :2]
    np.testing.assert_allclose(R.T @ R, np.eye(2), atol=1e-9)
    last = prim.triangles[-1]
    np.testing.assert_allclose(np.sort(X[-1][prim.support[-1], :2], axis=0), np.sort(last, axis=0),
                               atol=1e-8)
    # the relabelling is a graph automorphism, so the end shape is the same configuration
    pi = prim.node_correspondence
    assert _edge_set(pi[robot.edges]) == _edge_set(robot.edges)
    L0 = np.linalg.norm(prim.x0[robot.edges[:, 0]] - prim.x0[robot.edges[:, 1]], axis=1)
    LN = np.linalg.norm(X[-1][robot.edges[:, 0]] - X[-1][robot.edges[:, 1]], axis=1)
    np.testing.assert_allclose(np.sort(LN), np.sort(L0), atol=1e-8)
    if robot.tubes:
        # tubes are mapped onto tubes (so the primitive can be chained, fig. 3.9C)
        tube_sets = {frozenset(_edge_set(robot.edges[list(t.edge_ids)])) for t in robot.tubes}
        mapped = {frozenset(_edge_set(pi[robot.edges[list(t.edge_ids)]])) for t in robot.tubes}
        assert mapped == tube_sets
        # and the bottom face at both ends is a tube (punctuated rolling: tube face -> tube face)
        bottom0 = frozenset(_edge_set([[a, b] for a in prim.support[0] for b in prim.support[0]
                                       if a < b]))
        bottomN = frozenset(_edge_set([[a, b] for a in prim.support[-1] for b in prim.support[-1]
                                       if a < b]))
        assert bottom0 in tube_sets and bottomN in tube_sets


def _seg_dist_exact(p1, q1, p2, q2):
    """min over (a, g) in [0,1]^2 of |p1 + a (q1-p1) - p2 - g (q2-p2)| by bounded minimisation."""
    u, v, w = q1 - p1, q2 - p2, p1 - p2
    best = np.inf
    for a0, g0 in ((0.5, 0.5), (0.0, 0.0), (1.0, 1.0), (0.0, 1.0), (1.0, 0.0)):
        r = minimize(lambda y: float(np.sum((w + y[0] * u - y[1] * v) ** 2)), [a0, g0],
                     bounds=[(0, 1), (0, 1)], method='L-BFGS-B',
                     options={'ftol': 1e-15, 'gtol': 1e-12})
        best = min(best, float(np.sqrt(r.fun)))
    return best


def _inside(tri, p, tol):
    """Barycentric coordinates of p in tri all >= -tol."""
    A = np.array([[tri[1, 0] - tri[0, 0], tri[2, 0] - tri[0, 0]],
                  [tri[1, 1] - tri[0, 1], tri[2, 1] - tri[0, 1]]])
    l1, l2 = np.linalg.solve(A, p - tri[0])
    return min(l1, l2, 1 - l1 - l2) >= -tol, (l1, l2, 1 - l1 - l2)


@pytest.mark.parametrize('name', LIBRARY + REPEATING)
def test_constraints_hold_along_primitive(name):
    prim, robot = _load(name)
    _check_constraints(prim, robot)


@pytest.mark.parametrize('name', ['k5_roll', 'k5_evert', 'octahedron_roll',
                                  pytest.param('octahedron_iso_roll', marks=pytest.mark.slow)])
def test_optimiser_reproduces_the_stored_primitive(name):
    """The library spec optimised again from its initial guess (eqs. 2.30-2.38; the guess costs
    15-170 % more) converges to the stored primitive: the same eq. 2.30 cost (1e-8), the same
    knots (1e-6 m) and every constraint holds along it (the independent check above)."""
    stored, robot = _load(name)
    spec = gait_specs()[name]
    nlp, _ = build_problem(spec)
    L0 = _prim_lengths(nlp.x_of(nlp.z0), robot.edges)
    assert float(np.sum((L0[1:] - L0[:-1]) ** 2)) > 1.1 * stored.cost
    prim = optimise_primitive(spec)
    assert prim.info['converged'], prim.info
    assert prim.info['max_violation'] <= TOL
    assert prim.cost == pytest.approx(stored.cost, rel=1e-8)
    L = prim.lengths()
    assert prim.cost == pytest.approx(float(np.sum((L[1:] - L[:-1]) ** 2)), rel=1e-12)
    np.testing.assert_allclose(prim.configurations, stored.configurations, rtol=0, atol=1e-6)
    assert prim.tip_knots == stored.tip_knots
    np.testing.assert_array_equal(prim.support, stored.support)
    np.testing.assert_array_equal(prim.node_correspondence, stored.node_correspondence)
    _check_constraints(prim, robot)


def _prim_lengths(X, edges):
    """Edge lengths at every knot, shape (K, m)."""
    return np.linalg.norm(X[:, edges[:, 0]] - X[:, edges[:, 1]], axis=2)


def _check_constraints(prim, robot):
    """Eqs. 2.12, 2.25, 2.27, 2.31-2.37 and the tube lengths along ``prim``, evaluated
    independently of the optimiser."""
    X = prim.configurations
    K = X.shape[0]
    lim = robot.limits
    tips = set(prim.tip_knots)
    move = float(prim.info['move_max'])
    rigid = bool(prim.info['rigidity'])
    mass = robot.mass / robot.mass.sum()
    phases = np.cumsum([0] + [1 if k - 1 in tips else 0 for k in range(1, K)])
    pairs = collision_pairs(robot.edges, robot.n)
    for k in range(K):
        x = X[k]
        prev = X[k - 1] if (k > 0 and (k - 1) not in tips) else None
        cs = constraints(robot, x, prev, rigidity=rigid, jacobian=False)
        bad = cs.g > TOL
        assert not np.any(bad), (f'knot {k}: violated '
                                 f'{list(zip(cs.kind[bad], cs.value[bad], cs.limit[bad]))}')
        if prev is not None:
            assert np.max(np.linalg.norm(x - prev, axis=1)) <= move + TOL      # eq. 2.27
        # feet on the ground at the corners of this phase's support triangle (eq. 2.31)
        tri = prim.triangles[phases[k]]
        np.testing.assert_allclose(x[prim.support[k], :2], tri, atol=1e-8)
        np.testing.assert_allclose(x[prim.support[k], 2], 0.0, atol=1e-8)
        assert x[:, 2].min() >= -TOL                                             # eq. 2.25
        com = mass @ x
        ok, bary = _inside(tri, com[:2], 1e-7)                                   # eq. 2.32
        assert ok, f'knot {k}: centre of mass outside its support polygon {bary}'
        if k in tips:                                                            # eq. 2.34
            assert min(abs(b) for b in bary) < 1e-6, (f'knot {k}: centre of mass not on an edge '
                                                      f'{bary}')
        if robot.tubes:
            np.testing.assert_allclose(tube_lengths(robot, x), [t.length for t in robot.tubes],
                                       atol=1e-6)
        if not rigid:
            # K5: Theorem 2 (collision-free K5 stays rigid); check the index stays positive anyway
            assert rigidity_index(x, robot.edges) > 1e-4
    # independent exact segment distances on a subsample of knots (eq. 2.12)
    for k in range(0, K, max(1, K // 8)):
        x = X[k]
        for a, b in pairs:
            (i, j), (p, q) = robot.edges[a], robot.edges[b]
            assert _seg_dist_exact(x[i], x[j], x[p], x[q]) >= lim.collision_distance - 1e-6
    # tipping (eqs. 2.35-2.37): the landing vertex is a grid edge away from both pivot feet, and the
    # edge lengths change by less than c across the roll
    L = prim.lengths()
    c = float(prim.info['tip_c'])
    for t in tips:
        piv = sorted(set(prim.support[t]) & set(prim.support[t + 1]))
        assert len(piv) == 2
        s = (set(prim.support[t + 1]) - set(piv)).pop()
        for cnode in piv:
            d_tip = np.linalg.norm(X[t, s] - X[t, cnode])
            d_ground = np.linalg.norm(X[t + 1, s] - X[t + 1, cnode])
            assert abs(d_tip - d_ground) < 1e-6
        assert np.max(np.abs(L[t + 1] - L[t])) <= c + TOL
    # stored cost is eq. 2.30 of the stored configurations
    assert prim.cost == pytest.approx(float(np.sum((L[1:] - L[:-1]) ** 2)), rel=1e-6)


@pytest.mark.parametrize('name', ['k5_roll', 'k5_evert', 'octahedron_roll'])
def test_reproduces_dissertation_cost_and_ratio(name):
    prim, _ = _load(name)
    ref = DISSERTATION[name]
    assert prim.cost == pytest.approx(ref['cost'], rel=0.02)
    assert length_ratio(prim) == pytest.approx(ref['ratio'], abs=0.02)


@pytest.mark.parametrize('name', REPEATING)
def test_repeating_gait_is_periodic_along_a_straight_strip(name):
    """Eq. 2.39: the last knot is the first one under the stored glide reflection and node
    correspondence; stitched periods roll along a straight strip of triangles (every second
    triangle is the previous-but-one translated by one side) and the stored cost is one roll."""
    prim, robot = _load(name)
    X = prim.configurations
    G, pi = prim.end_isometry, prim.node_correspondence
    assert prim.periodic and prim.tip_knots == [0]
    np.testing.assert_allclose(X[-1], apply_iso2(G, X[0][pi]), atol=1e-8)            # eq. 2.39
    R = G[:2, :2]
    np.testing.assert_allclose(R.T @ R, np.eye(2), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(-1.0)                                    # a reflection
    G2 = G @ G
    np.testing.assert_allclose(G2[:2, :2], np.eye(2), atol=1e-9)  # glide^2 = translation
    side = np.linalg.norm(prim.triangles[0][1] - prim.triangles[0][0])
    assert np.linalg.norm(G2[:2, 2]) == pytest.approx(side, rel=1e-9)
    # three periods: continuous, the tipping start of each is the end of the previous one, and the
    # centroids of the visited triangles alternate on two lines parallel to the travel direction
    tri_c = []
    last = None
    Gk, pk = np.eye(3), np.arange(robot.n)
    for _ in range(3):
        Y = apply_iso2(Gk, X[:, pk])
        if tri_c:
            np.testing.assert_allclose(Y[0], last, atol=1e-8)
        last = Y[-1]
        sup_world = apply_iso2(Gk, np.concatenate([prim.triangles[0], np.zeros((3, 1))], 1))[:, :2]
        tri_c.append(sup_world.mean(axis=0))
        Gk, pk = Gk @ G, pk[pi]
    tri_c = np.array(tri_c)
    np.testing.assert_allclose(tri_c[2] - tri_c[0], G2[:2, 2], atol=1e-9)
    d = G2[:2, 2] / np.linalg.norm(G2[:2, 2])
    # half a side per roll
    np.testing.assert_allclose(np.dot(tri_c[1] - tri_c[0], d), 0.5 * side, atol=1e-9)
    L = prim.lengths()
    assert prim.cost == pytest.approx(float(np.sum((L[1:] - L[:-1]) ** 2)), rel=1e-6)
