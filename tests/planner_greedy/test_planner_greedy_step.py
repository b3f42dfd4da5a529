"""Greedy one-step planner (sec. 2.6): every constraint of 2.24-2.27 holds at a solution, checked by
an independent evaluation (loops, a different segment-distance algorithm, own rigidity matrix);
both objectives do what they claim; infeasible steps are reported, never applied."""
import itertools
import math

import numpy as np
import pytest

from conftest import ROBOTS
from truss_kinematics.model import load_robot
from truss_planner.greedy import GreedyPlanner, slsqp_step, trajectory_cost
from truss_kinematics.tipping import com_inside, settle


# ------------------------------------------------------------------ independent evaluation
def _seg_dist_enumerated(p0, p1, q0, q1):
    """Segment distance by enumerating the candidates of the box-constrained 2-variable QP
    min_{s,t in [0,1]} ||p0 + s a - q0 - t b||^2: the interior stationary point (if inside) and
    the minimum along each of the four box edges (1-D closed form)."""
    a, b, r = p1 - p0, q1 - q0, p0 - q0
    A = np.array([[a @ a, -(a @ b)], [-(a @ b), b @ b]])
    rhs = -np.array([a @ r, -(b @ r)])
    cands = []
    if abs(np.linalg.det(A)) > 1e-14 * (a @ a) * (b @ b):
        s, t = np.linalg.solve(A, rhs)
        if 0.0 <= s <= 1.0 and 0.0 <= t <= 1.0:
            cands.append((s, t))
    for s in (0.0, 1.0):                 # s fixed: t minimises ||(r + s a) - t b||
        cands.append((s, min(max((r + s * a) @ b / (b @ b), 0.0), 1.0)))
    for t in (0.0, 1.0):                 # t fixed: s minimises ||(r - t b) + s a||
        cands.append((min(max(-(r - t * b) @ a / (a @ a), 0.0), 1.0), t))
    return min(float(np.linalg.norm(r + s * a - t * b)) for s, t in cands)


def independent_check(robot, x, x_prev, support, com_target, enforce_rigidity):
    """Return a dict of the slack of every constraint family (>= 0 means satisfied)."""
    lim = robot.limits
    E = [tuple(map(int, e)) for e in robot.edges]
    out = {}
    L = [math.dist(x[i], x[j]) for i, j in E]
    out['length_min'] = min(L) - lim.length_min                                     # (2.11)
    out['length_max'] = lim.length_max - max(L)
    dmin = np.inf
    for (a, b), (c, d) in itertools.combinations(E, 2):                              # (2.12)
        if len({a, b, c, d}) == 4:
            dmin = min(dmin, _seg_dist_enumerated(x[a], x[b], x[c], x[d]))
    out['distance'] = dmin - lim.collision_distance
    amin = 180.0
    for i in range(robot.n):                                                         # (2.14)
        nb = [j for e in E for j in e if i in e and j != i]
        for j, k in itertools.combinations(nb, 2):
            u, v = x[j] - x[i], x[k] - x[i]
            amin = min(amin,
                       math.degrees(math.acos(np.clip(u @ v / np.linalg.norm(u) / np.linalg.norm(v),
                                                      -1, 1))))
    out['angle'] = amin - lim.angle_min_deg
    if enforce_rigidity:                                                             # (2.17)
        Ru = np.zeros((len(E), robot.n * robot.dim))
        for k, (i, j) in enumerate(E):
            Ru[k, i * 3:i * 3 + 3] = x[i] - x[j]
            Ru[k, j * 3:j * 3 + 3] = x[j] - x[i]
        lam = np.sort(np.linalg.eigvalsh(Ru.T @ Ru))
        out['rigidity'] = lam[6] / sum(l * l for l in L) - lim.rigidity_index_min
    out['ground'] = min(x[:, 2])                                                     # (2.25)
    out['support'] = -max(np.linalg.norm(x[s] - x_prev[s]) for s in support)        # (2.24)
    # (2.27)
    out['move'] = lim.move_max - max(np.linalg.norm(x[i] - x_prev[i]) for i in range(robot.n))
    w = np.asarray(robot.mass) / np.sum(robot.mass)
    com = sum(w[i] * x[i] for i in range(robot.n))
    out['com'] = -float(np.max(np.abs(com[:2] - com_target)))
    for t in robot.tubes:
        tl = sum(math.dist(x[t.stops[k]], x[t.stops[(k + 1) % len(t.stops)]])
                 for k in range(len(t.stops)))
        out[f'tube{t.index}'] = -abs(tl - t.length)
    return out


def _assert_feasible(slack, com_tol=1e-7, eq_tol=1e-7):
    for name, v in slack.items():
        if name == 'com':
            assert v >= -com_tol, (name, v)
        elif name.startswith('tube') or name == 'support':
            assert v >= -eq_tol, (name, v)
        else:
            assert v >= 0.0, (name, v)


def _run_steps(planner, robot, n_steps, direction, seed=0):
    rng = np.random.default_rng(seed)
    x, support = robot.x0.copy(), tuple(robot.support)
    results = []
    d = np.asarray(direction, dtype=float)
    for _ in range(n_steps):
        c = planner.com(x)[:2]
        target = c + planner.com_step * (d / np.linalg.norm(d)) + rng.normal(0.0, 1e-3, 2)
        st = planner.step(x, support, target)
        assert st.success, st.message
        results.append((x.copy(), support, target, st))
        x, support, _ = settle(st.x, support, robot.mass)
    return results


@pytest.mark.parametrize('name, objective', [('k5', '2.28'), ('k5', '2.29'),
                                             ('octahedron_lar', '2.28'),
                                             ('octahedron', '2.29')])
def test_greedy_steps_meet_every_constraint(name, objective):
    robot = load_robot(ROBOTS / f'{name}.yaml')
    # the isoperimetric octahedron moves slower: its tubes keep their lengths, d_move is 0.05 m
    planner = GreedyPlanner(robot, objective, com_step=0.01 if robot.is_isoperimetric else 0.02)
    for x_prev, support, target, st in _run_steps(planner, robot, 25, (1.0, 0.3)):
        slack = independent_check(robot, st.x, x_prev, support, target,
                                  planner.rows.enforce_rigidity)
        _assert_feasible(slack)


def test_k5_skips_rigidity_octahedron_enforces_it():
    assert not GreedyPlanner(load_robot(ROBOTS / 'k5.yaml')).rows.enforce_rigidity  # Theorem 2
    assert GreedyPlanner(load_robot(ROBOTS / 'octahedron_lar.yaml')).rows.enforce_rigidity
    rows = GreedyPlanner(load_robot(ROBOTS / 'k5.yaml')).rows
    g = np.bincount(np.asarray(rows.edges).reshape(-1))
    m = len(rows.edges)
    assert len(rows.pairs) == (m * m - m) // 2 - sum((gi * gi - gi) // 2 for gi in g)       # (2.13)
    assert len(rows.triples) == -m + sum(gi * gi for gi in g) // 2                          # (2.15)


def test_constraint_jacobians_match_central_differences():
    robot = load_robot(ROBOTS / 'octahedron.yaml')
    rows = GreedyPlanner(robot, enforce_rigidity=True).rows
    rng = np.random.default_rng(3)
    x = robot.x0 + rng.normal(0.0, 0.03, robot.x0.shape)
    _, J = rows.evaluate(x)
    h = 1e-6
    Jn = np.zeros_like(J)
    for c in range(x.size):
        xp, xm = x.copy().reshape(-1), x.copy().reshape(-1)
        xp[c] += h
        xm[c] -= h
        Jn[:, c] = (rows.evaluate(xp.reshape(x.shape), False)
                    - rows.evaluate(xm.reshape(x.shape), False)) / (2 * h)
    np.testing.assert_allclose(J, Jn, atol=1e-6, rtol=1e-5)


def test_delta_length_objective_is_minimal():
    """(2.28) picks the feasible step with the smallest ||L - L_prev||^2: no SLSQP run on the same
    problem, from x_prev or from three seeded random starts around it, finds a smaller feasible
    value."""
    robot = load_robot(ROBOTS / 'k5.yaml')
    planner = GreedyPlanner(robot, '2.28', com_step=0.02)
    rng = np.random.default_rng(4)
    for x_prev, support, target, st in _run_steps(planner, robot, 6, (0.2, 1.0), seed=1)[::2]:
        ours = planner.objective_value(st.x, x_prev)
        assert ours == pytest.approx(st.objective, rel=1e-9, abs=1e-14)
        free = [v for v in range(robot.n) if v not in support]
        starts = [None]
        for _ in range(3):
            x_start = x_prev.copy()
            x_start[free] += rng.uniform(-0.05, 0.05, (len(free), robot.dim))
            starts.append(x_start)
        solved = 0
        for x_start in starts:
            ref = slsqp_step(planner, x_prev, support, target, x_start=x_start)
            if x_start is None:
                assert ref.success, ref.message
            if ref.success:
                solved += 1
                assert ours <= planner.objective_value(ref.x, x_prev) + 1e-9
        assert solved >= 2
        assert ours > 0.0


def test_nominal_length_objective_pulls_to_nominal_shape():
    """(2.29) with the centre of mass held still: every step lowers ||L - l_N||^2 until it is ~0."""
    robot = load_robot(ROBOTS / 'k5.yaml')
    planner = GreedyPlanner(robot, '2.29')
    rng = np.random.default_rng(7)
    x = robot.x0.copy()
    delta = rng.normal(0.0, 0.05, 3)
    x[3] += delta                                    # free vertices 3 and 4 carry equal mass:
    x[4] -= delta                                    # the centre of mass stays where it was
    c = planner.com(x)[:2]
    np.testing.assert_allclose(c, planner.com(robot.x0)[:2], atol=1e-12)
    J_prev = planner.objective_value(x, x)
    J_start = J_prev
    assert J_prev > 1e-3
    for _ in range(15):
        st = planner.step(x, robot.support, c)
        assert st.success, st.message
        J = planner.objective_value(st.x, x)
        assert J <= J_prev + 1e-9            # never increases (beyond the solver tolerance)
        J_prev, x = J, st.x
    assert J_prev < 1e-8 < J_start
    np.testing.assert_allclose(planner.com(x)[:2], c, atol=1e-7)


def test_infeasible_step_reported_not_applied():
    robot = load_robot(ROBOTS / 'k5.yaml')
    planner = GreedyPlanner(robot, '2.28')
    c = planner.com(robot.x0)[:2]
    st = planner.step(robot.x0, robot.support, c + np.array([1.0, 0.0]))   # far beyond d_move
    assert st.status == 'infeasible'
    assert not st.success
    np.testing.assert_array_equal(st.x, robot.x0)
    run = planner.follow([[3.0, 0.0]], max_steps=3)
    assert not run.success and 'budget' in run.reason


def test_follow_reaches_waypoints_and_rolls():
    robot = load_robot(ROBOTS / 'k5.yaml')
    planner = GreedyPlanner(robot, '2.29', com_step=0.02)
    run = planner.follow([[0.6, 0.0]])
    assert run.success, run.reason
    assert len(run.rolls) >= 1
    com = run.com_path(robot.mass)
    np.testing.assert_allclose(com[-1, :2], [0.6, 0.0], atol=1e-6)
    for x, sup in zip(run.configurations, run.supports):
        assert np.all(np.abs(x[list(sup), 2]) < 1e-12)
        assert np.all(x[:, 2] >= -1e-12)
        assert com_inside(x, sup, robot.mass, tol=1e-9)


def test_slsqp_agrees_on_a_step():
    robot = load_robot(ROBOTS / 'octahedron_lar.yaml')
    planner = GreedyPlanner(robot, '2.28')
    c = planner.com(robot.x0)[:2]
    a = planner.step(robot.x0, robot.support, c + np.array([0.02, 0.0]))
    b = slsqp_step(planner, robot.x0, robot.support, c + np.array([0.02, 0.0]))
    assert a.success and b.success
    assert a.objective == pytest.approx(b.objective, rel=1e-5, abs=1e-10)


def test_rejected_inputs():
    robot = load_robot(ROBOTS / 'k5.yaml')
    with pytest.raises(ValueError, match='objective must be one of'):
        GreedyPlanner(robot, 'fastest')
    with pytest.raises(ValueError, match='com_step must be positive'):
        GreedyPlanner(robot, com_step=0.0)
    with pytest.raises(ValueError, match='nominal_lengths must be positive'):
        GreedyPlanner(robot, '2.29', nominal_lengths=-1.0)
    planner = GreedyPlanner(robot)
    with pytest.raises(ValueError, match='x_prev must be a finite'):
        planner.step(np.zeros((4, 3)), robot.support, [0.0, 0.0])
    with pytest.raises(ValueError, match='com_target must hold 2 finite'):
        planner.step(robot.x0, robot.support, [np.nan, 0.0])
    with pytest.raises(ValueError, match='support .* must be distinct'):
        planner.step(robot.x0, (0, 0, 1), [0.0, 0.0])


def test_roll_is_rigid_and_lands_on_new_support():
    robot = load_robot(ROBOTS / 'k5.yaml')
    x = robot.x0.copy()
    x[3, 0] += 2.0                                   # free vertices far out in +x: the centre of
    x[4, 0] += 1.5                                   # mass (x = 0.7) is beyond the edge 0-1
    assert not com_inside(x, robot.support, robot.mass)
    x2, sup, events = settle(x, robot.support, robot.mass)
    assert events
    E = robot.edges
    np.testing.assert_allclose(np.linalg.norm(x2[E[:, 0]] - x2[E[:, 1]], axis=1),
                               np.linalg.norm(x[E[:, 0]] - x[E[:, 1]], axis=1), atol=1e-12)
    assert np.all(np.abs(x2[list(sup), 2]) < 1e-12) and np.all(x2[:, 2] >= -1e-12)
    assert com_inside(x2, sup, robot.mass)
    assert set(events[0].pivot) <= set(robot.support)


def test_trajectory_cost_closed_form():
    # one bar stretched along itself by 0.1 per interval, 3 intervals: L_dot = 0.3 / 1 (unit time)
    X = [np.array([[0.0, 0.0, 0.0], [1.0 + 0.1 * k, 0.0, 0.0]]) for k in range(4)]
    J = trajectory_cost(X, np.array([[0, 1]]), distance=2.0)
    assert J == pytest.approx(0.3 ** 2 / 2.0, rel=1e-12)
    # a rigid translation costs nothing
    Y = [np.array([[0.1 * k, 0.0, 0.0], [1.0 + 0.1 * k, 0.0, 0.0]]) for k in range(4)]
    assert trajectory_cost(Y, np.array([[0, 1]]), distance=1.0) == pytest.approx(0.0, abs=1e-20)


@pytest.mark.parametrize('name', ['k5', 'octahedron'])
def test_compiled_kernel_matches_numpy_reference_and_differences(name):
    robot = load_robot(ROBOTS / f'{name}.yaml')
    rng = np.random.default_rng(11)
    x_prev = robot.x0.copy()
    x_prev[3:] += rng.normal(0.0, 0.02, x_prev[3:].shape)
    outs = []
    for compiled in (True, False):
        planner = GreedyPlanner(robot, '2.28', enforce_rigidity=True, compiled=compiled)
        cb = planner.problem(robot.support).callbacks(x_prev)
        z = cb.z_prev + rng.normal(0.0, 0.01, cb.z_prev.shape) if not outs else outs[0][0]
        outs.append((z, cb.fun(z), cb.cons(z), cb))
    (z, (f1, g1, B1), (c1, J1), cb1), (_, (f2, g2, B2), (c2, J2), _) = outs
    assert f1 == pytest.approx(f2, rel=1e-12)
    np.testing.assert_allclose(g1, g2, atol=1e-12)
    np.testing.assert_allclose(B1, B2, atol=1e-10)
    np.testing.assert_allclose(c1, c2, atol=1e-12)
    np.testing.assert_allclose(J1, J2, atol=1e-10)
    h = 1e-6
    gn = np.zeros_like(g1)
    Jn = np.zeros_like(J1)
    Bn = np.zeros_like(B1)
    for i in range(z.size):
        zp, zm = z.copy(), z.copy()
        zp[i] += h
        zm[i] -= h
        gn[i] = (cb1.fun(zp)[0] - cb1.fun(zm)[0]) / (2 * h)
        Bn[:, i] = (cb1.fun(zp)[1] - cb1.fun(zm)[1]) / (2 * h)
        Jn[:, i] = (cb1.cons(zp)[0] - cb1.cons(zm)[0]) / (2 * h)
    np.testing.assert_allclose(g1, gn, atol=1e-7)
    np.testing.assert_allclose(B1, Bn, atol=1e-6)
    np.testing.assert_allclose(J1, Jn, atol=1e-6, rtol=1e-5)


def test_rows_agree_with_truss_kinematics_constraints():
    """The planner's compiled rows and Jacobians equal truss_kinematics.constraints (an
    independent implementation of 2.11, 2.12, 2.14, 2.17) row by row."""
    from truss_kinematics.constraints import constraints
    from truss_planner.greedy_kernels import eval_rows_full
    robot = load_robot(ROBOTS / 'random7.yaml')
    planner = GreedyPlanner(robot, enforce_rigidity=True)
    rows = planner.rows
    rng = np.random.default_rng(5)
    x = robot.x0 + rng.normal(0.0, 0.02, robot.x0.shape)
    v, J = eval_rows_full(x, rows.edges, *planner.kernel_args)
    cs = constraints(robot, x, rigidity=True, ground=False)
    lim = robot.limits
    g = rows.groups
    L_rows = np.flatnonzero(g == 'length')
    tk_max = np.flatnonzero(cs.kind == 'length_max')
    np.testing.assert_allclose(v[L_rows], cs.g[tk_max] + lim.length_max ** 2, atol=1e-12)
    np.testing.assert_allclose(J[L_rows], np.asarray(cs.J)[tk_max], atol=1e-12)
    mine = {tuple(sorted(p)): r for r, p in zip(np.flatnonzero(g == 'distance'), rows.pairs)}
    for r in np.flatnonzero(cs.kind == 'collision'):
        q = mine[tuple(sorted(cs.where[r]))]
        assert v[q] == pytest.approx(lim.collision_distance - cs.g[r], abs=1e-12)
        np.testing.assert_allclose(J[q], -np.asarray(cs.J)[r], atol=1e-10)
    assert len(mine) == int(np.sum(cs.kind == 'collision'))
    mine = {(t[0], *sorted(t[1:])): r for r, t in zip(np.flatnonzero(g == 'angle'), rows.triples)}
    cos_min = math.cos(math.radians(lim.angle_min_deg))
    for r in np.flatnonzero(cs.kind == 'angle'):
        w = cs.where[r]
        q = mine[(w[0], *sorted(w[1:]))]
        assert v[q] == pytest.approx(cs.g[r] + cos_min, abs=1e-12)
        np.testing.assert_allclose(J[q], np.asarray(cs.J)[r], atol=1e-10)
    r = int(np.flatnonzero(cs.kind == 'rigidity')[0])
    q = int(np.flatnonzero(g == 'rigidity')[0])
    assert v[q] == pytest.approx(lim.rigidity_index_min - cs.g[r], abs=1e-12)
    np.testing.assert_allclose(J[q], -np.asarray(cs.J)[r], atol=1e-9)


@pytest.mark.parametrize('name, step', [('truss_fig45_2d', (0.01,)),
                                        ('triangle3_2d', (0.007, -0.007))])
def test_planar_robots_step_feasibly(name, step):
    """2D robots (pinned supports), by the robot file's plane: ``vertical`` (truss_fig45_2d, a
    LAR) moves the centre of mass in x only and keeps every vertex at y >= 0; ``floor``
    (triangle3_2d, isoperimetric) moves it in x and y and has no ground."""
    from truss_kinematics.constraints import is_feasible
    robot = load_robot(ROBOTS / f'{name}.yaml')
    planner = GreedyPlanner(robot, '2.29', com_step=0.01)
    nh = len(step)
    assert planner.n_horizontal == nh and planner.ground is (robot.plane == 'vertical')
    x = robot.x0.copy()
    for _ in range(5):
        c = planner.com(x)[:nh]
        st = planner.step(x, robot.support, c + np.array(step))
        assert st.success, st.message
        np.testing.assert_allclose(planner.com(st.x)[:nh], c + np.array(step), atol=1e-7)
        assert is_feasible(robot, st.x, x, tol=0.0, rigidity=True)
        assert np.all(st.x[list(robot.support)] == x[list(robot.support)])
        for t in robot.tubes:
            tl = sum(math.dist(st.x[t.stops[k]], st.x[t.stops[(k + 1) % len(t.stops)]])
                     for k in range(len(t.stops)))
            assert tl == pytest.approx(t.length, abs=1e-7)
        x = st.x
    if robot.plane == 'vertical':
        assert x[:, 1].min() >= 0.0
    else:
        # pulled towards -y, the free bottom vertex leaves the line y = 0: no ground row
        assert x[2, 1] < -0.01


def test_vertical_and_floor_plane_differ_only_in_ground_and_com_rows():
    """The same robot as both 2D kinds: the floor-plane planner holds the centre of mass in y as
    commanded (below the start), the vertical-plane one leaves y free and keeps the vertices above
    the ground; a y target is ignored there (one horizontal coordinate)."""
    import dataclasses
    floor = load_robot(ROBOTS / 'triangle3_2d.yaml')
    vertical = dataclasses.replace(floor, plane='vertical')
    assert vertical.has_ground and not floor.has_ground
    pf = GreedyPlanner(floor, '2.29', com_step=0.01)
    pv = GreedyPlanner(vertical, '2.29', com_step=0.01)
    x = floor.x0.copy()
    xf, xv = x.copy(), x.copy()
    for _ in range(4):
        c = pf.com(xf)
        st = pf.step(xf, floor.support, c[:2] + np.array([0.005, -0.01]))
        assert st.success, st.message
        xf = st.x
        c = pv.com(xv)
        st = pv.step(xv, vertical.support, np.array([c[0] + 0.005, c[1] - 0.01]))
        assert st.success, st.message
        assert pv.com(st.x)[0] == pytest.approx(c[0] + 0.005, abs=1e-7)
        xv = st.x
    assert pf.com(xf)[1] == pytest.approx(pf.com(x)[1] - 0.04, abs=1e-7)
    assert xf[:, 1].min() < 0.0 <= xv[:, 1].min()
    # the linear rows of the step: a ground row per free vertex (2.25) only in the vertical plane
    sup = tuple(floor.support)
    assert pf.problem(sup).n_ground == 0
    assert pv.problem(sup).n_ground == len(pv.problem(sup).free) == floor.n - 2
