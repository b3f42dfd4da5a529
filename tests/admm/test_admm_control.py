"""Distributed control (eqs. 4.23-4.30) vs the centralised solve built from global matrices."""
import numpy as np
import pytest

from conftest import ROBOTS
from truss_kinematics.isoperimetric import B_active, tube_length_rows
from truss_kinematics.mass import mass_matrix
from truss_kinematics.model import load_robot
from truss_kinematics.rigidity import edge_lengths, rigidity_matrix

from admm_node import control as ctl
from admm_node.centralized import solve_control, solve_quadratic
from admm_node.consensus import AdmmError, AdmmParams, constraint_violation
from admm_node.graphs import module_graph, vertex_graph
from admm_node.harness import Harness

PARAMS = AdmmParams(alpha_p=0.25, alpha_r=10.0, iterations=1500)


def robot(name):
    return load_robot(ROBOTS / f'{name}.yaml')


CASES = [
    ('truss_fig45_2d', 'vertex', 5, ctl.NodeVelocity(5, (1.0, 0.0)), 'rate'),
    ('truss_fig45_2d', 'vertex', 5, ctl.NodeVelocity(5, (1.0, 0.0)), 'nominal'),
    ('octahedron_lar', 'vertex', 3, ctl.ComVelocity((0.1, 0.0, 0.0)), 'rate'),
    ('octahedron_lar', 'vertex', 4, ctl.NodeVelocity(4, (0.0, 0.05, 0.02)), 'nominal'),
    ('octahedron', 'module', 7, ctl.NodeVelocity(4, (0.0, 0.1, 0.0)), 'rate'),
    ('octahedron', 'module', 2, ctl.ComVelocity((0.02, 0.01, 0.0)), 'nominal'),
]


@pytest.mark.parametrize('name,kind,agent,cmd,cost', CASES)
def test_distributed_control_matches_centralised(name, kind, agent, cmd, cost):
    r = robot(name)
    g = vertex_graph(r) if kind == 'vertex' else module_graph(r)
    rng = np.random.default_rng(0)
    x = r.x0 + (0.03 * rng.standard_normal(r.x0.shape) if cost == 'nominal' else 0.0)
    x[list(r.support)] = r.x0[list(r.support)]
    spec = ctl.control_spec(r, cost=cost)
    probs = ctl.control_problems(spec, g, x, r.support, commands={agent: [cmd]})
    x_star = solve_control(r, x, r.support, [cmd], cost=cost)
    # the per-agent split sums exactly to the centralised problem
    assert np.max(np.abs(solve_quadratic(probs) - x_star)) < 1e-10
    # only the receiving agent knows the command
    assert sum(any('velocity' in lab for lab in p.labels) for p in probs) == 1
    res = Harness(probs, g, PARAMS).run()
    diff = np.max(np.abs(res.X - x_star))
    print(f'{name}/{kind}/{cost}: max |x_dot_i - x_dot*| = {diff:.2e}')
    assert diff < 1e-6
    for i, p in enumerate(probs):
        assert constraint_violation(p, res.X[i]) < 1e-6
    # every agent's copy obeys the command it never saw, and the feet stay put
    C_ok = np.zeros(r.n * r.dim, dtype=bool)
    for X in res.X:
        if isinstance(cmd, ctl.NodeVelocity):
            np.testing.assert_allclose(X[cmd.vertex * r.dim:(cmd.vertex + 1) * r.dim],
                                       cmd.velocity, atol=1e-6)
        else:
            np.testing.assert_allclose(mass_matrix(r) @ X, cmd.velocity, atol=1e-6)
        assert np.max(np.abs(X[r.support[0] * r.dim:(r.support[0] + 1) * r.dim])) < 1e-6
    if r.is_isoperimetric:
        assert np.max(np.abs(tube_length_rows(r, x) @ res.X.T)) < 1e-6
    del C_ok


def test_nominal_reference_is_descent_direction():
    """x_dot_ref = -k R^T (L - L_nom) decreases |L - L_nom|^2 (finite difference)."""
    r = robot('octahedron_lar')
    rng = np.random.default_rng(1)
    x = r.x0 + 0.05 * rng.standard_normal(r.x0.shape)
    spec = ctl.control_spec(r, cost='nominal', k=2.0)
    ref = ctl.x_dot_reference(spec, x)
    L_nom = edge_lengths(r.x0, r.edges)

    def phi(z):
        return np.sum((edge_lengths(z.reshape(r.x0.shape), r.edges) - L_nom) ** 2)
    h = 1e-6
    grad = np.array([(phi(x.reshape(-1) + h * e) - phi(x.reshape(-1) - h * e)) / (2 * h)
                     for e in np.eye(x.size)])
    np.testing.assert_allclose(ref, -2.0 * 0.5 * grad, atol=1e-6)   # ref = -k/2 * grad
    assert grad @ ref < 0


def test_length_limit_inequality_held_at_convergence():
    r = robot('truss_fig45_2d')
    g = vertex_graph(r)
    x = r.x0.copy()
    spec = ctl.control_spec(r, cost='rate', length_max=1.02, margin_length=0.05, gamma=5.0)
    cmd = ctl.NodeVelocity(5, (0.4, 0.0))   # feasible, but the free optimum breaks the limit
    probs = ctl.control_problems(spec, g, x, r.support, commands={5: [cmd]})
    assert any(p.has_inequalities for p in probs)
    # the centralised solve with the same limits
    from dataclasses import replace
    r2 = replace(r, limits=replace(r.limits, length_max=1.02))
    x_star = solve_control(r2, x, r.support, [cmd], cost='rate', margin_length=0.05, gamma=5.0)
    x_free = solve_control(r2, x, r.support, [cmd], cost='rate', inequalities=False)
    # barrier on g = L^2 - L_max^2: d(L^2)/dt = 2 L R x_dot <= -gamma (L^2 - L_max^2)
    # (clipped >= 0)
    L = edge_lengths(x, r.edges)
    R = rigidity_matrix(x, r.edges)
    act = L > 1.02 - 0.05
    bound = np.maximum(-5.0 * (L ** 2 - 1.02 ** 2), 0.0) / (2 * L)
    assert act.any() and np.max((R @ x_free - bound)[act]) > 1e-2          # the limit matters
    res = Harness(probs, g, AdmmParams(alpha_p=0.25, alpha_r=10.0, iterations=2000)).run()
    diff = np.max(np.abs(res.X - x_star))
    print(f'inequality case: max |x_dot_i - x_dot*| = {diff:.2e}')
    assert diff < 1e-5
    for i, p in enumerate(probs):
        assert constraint_violation(p, res.X[i]) < 1e-5
    assert np.max((R @ res.X[0] - bound)[act]) < 1e-5
    np.testing.assert_allclose(res.X[:, 10:12], np.tile([0.4, 0.0], (6, 1)), atol=1e-5)


def test_conversion_to_actuator_and_roller_rates():
    r = robot('octahedron')
    x = r.x0
    g = module_graph(r)
    cmd = ctl.NodeVelocity(4, (0.0, 0.1, 0.0))
    x_dot = solve_control(r, x, r.support, [cmd])
    s_dot = ctl.module_rates(r, x, x_dot)
    assert np.all(s_dot[list(r.passive_modules)] == 0.0)
    # B^T s_dot reproduces R x_dot exactly (tube rows hold)
    Ba = B_active(r)
    np.testing.assert_allclose(Ba.T @ s_dot[list(r.active_modules)],
                               rigidity_matrix(x, r.edges) @ x_dot, atol=1e-10)
    assert ctl.module_rate(r, x, x_dot, 5) == pytest.approx(s_dot[5])
    lar = robot('truss_fig45_2d')
    xd = solve_control(lar, lar.x0, lar.support, [ctl.NodeVelocity(5, (1.0, 0.0))])
    owned = [k for k in range(lar.m) if lar.edge_owner(k) == 3]
    np.testing.assert_allclose(ctl.actuator_rates(lar.x0, lar.edges, xd, owned),
                               rigidity_matrix(lar.x0, lar.edges)[owned] @ xd, atol=1e-12)
    del g


def test_warm_start_control_needs_fewer_iterations():
    r = robot('truss_fig45_2d')
    g = vertex_graph(r)
    params = AdmmParams(alpha_p=0.25, alpha_r=10.0, iterations=5000, eps_primal=1e-6,
                        eps_dual=1e-6, eps_constraint=1e-6)
    spec = ctl.control_spec(r, cost='nominal')
    cmd = {5: [ctl.NodeVelocity(5, (1.0, 0.0))]}
    h = Harness(ctl.control_problems(spec, g, r.x0, r.support, commands=cmd), g, params)
    first = h.run()
    x_dot = first.X.mean(0).reshape(r.x0.shape)
    x1 = r.x0 + 0.01 * x_dot            # one 10 ms step later
    probs = ctl.control_problems(spec, g, x1, r.support, commands=cmd)
    h.set_problems(probs)
    warm = h.run()
    cold = Harness(probs, g, params).run()
    print(f'control warm {warm.iterations} vs cold {cold.iterations} iterations')
    assert first.converged and warm.converged and cold.converged
    assert warm.iterations < cold.iterations


def test_rejected_inputs():
    r = robot('truss_fig45_2d')
    g = vertex_graph(r)
    with pytest.raises(AdmmError, match="cost must be 'rate'"):
        ctl.control_spec(r, cost='fast')
    spec = ctl.control_spec(r)
    with pytest.raises(AdmmError, match='node velocity command needs 2 finite values'):
        ctl.agent_control_problem(spec, g, 5, r.x0, commands=[ctl.NodeVelocity(5, (1.0,))])
    with pytest.raises(AdmmError, match='for vertex 9'):
        ctl.agent_control_problem(spec, g, 5, r.x0, commands=[ctl.NodeVelocity(9, (1.0, 0.0))])
    with pytest.raises(AdmmError, match='COM velocity command needs 2 finite'):
        ctl.agent_control_problem(spec, g, 5, r.x0, commands=[ctl.ComVelocity((np.nan, 0.0))])
    with pytest.raises(AdmmError, match='shape estimate contains NaN'):
        ctl.agent_control_problem(spec, g, 5, np.full(r.x0.shape, np.nan))
    with pytest.raises(AdmmError, match='x_hat must have shape'):
        ctl.actuator_rates(r.x0.reshape(-1), r.edges, np.zeros(12), [0])


@pytest.mark.parametrize('limits,v', [({'collision_distance': 0.84, 'angle_min_deg': 1.0}, 0.4),
                                      ({'angle_min_deg': 57.0}, 0.2)])
def test_collision_and_angle_inequalities_match_centralised(limits, v):
    """Active collision (eq. 2.12) / angle (eq. 2.14) rows, each held by exactly one agent."""
    from dataclasses import replace
    from truss_kinematics.constraints import constraints
    r = robot('truss_fig45_2d')
    r2 = replace(r, limits=replace(r.limits, **limits))
    g = vertex_graph(r2)
    cmd = ctl.NodeVelocity(5, (v, 0.0))
    spec = ctl.control_spec(r2, cost='rate', replicate_barriers=False)
    probs = ctl.control_problems(spec, g, r2.x0, r2.support, commands={5: [cmd]})
    kinds = [lab for p in probs for lab in p.labels if lab.startswith(('collision', 'angle'))]
    assert kinds
    for i, p in enumerate(probs):                 # angle rows only at their shared vertex
        for lab in p.labels:
            if lab.startswith('angle'):
                assert int(lab[len('angle['):].split(',')[0]) == i
    x_star = solve_control(r2, r2.x0, r2.support, [cmd], cost='rate')
    x_free = solve_control(r2, r2.x0, r2.support, [cmd], cost='rate', inequalities=False)
    cs = constraints(r2, r2.x0, rigidity=False, ground=False, include=('collision', 'angle'))
    if 'collision_distance' in limits:            # the collision limit changes the motion
        act = (cs.kind == 'collision') & (cs.value < 0.84 + 0.05)
        assert np.max(cs.J[act] @ x_free - np.maximum(-cs.g[act], 0.0)) > 1e-2
    res = Harness(probs, g, AdmmParams(alpha_p=0.25, alpha_r=10.0, iterations=2000)).run()
    diff = np.max(np.abs(res.X - x_star))
    print(f'{limits}: max |x_dot_i - x_dot*| = {diff:.2e}')
    assert diff < 1e-5
    for i, p in enumerate(probs):
        assert constraint_violation(p, res.X[i]) < 1e-5


# ---------------------------------------------------------------------------------------------
# one implementation for the roller (module graph, isoperimetric) case: ownership, barrier rows

def _tight_octahedron(seed=2):
    """The octahedron slightly perturbed (generic: simple eigenvalues) with limits tightened so
    that length, collision, angle and rigidity rows are all active."""
    from dataclasses import replace
    r = robot('octahedron')
    rng = np.random.default_rng(seed)
    x = r.x0 + 0.03 * rng.standard_normal(r.x0.shape)
    x[list(r.support)] = r.x0[list(r.support)]
    from truss_kinematics.constraints import constraints
    from truss_kinematics.rigidity import rigidity_index
    L = edge_lengths(x, r.edges)
    cs = constraints(r, x, jacobian=False, include=('collision', 'angle'))
    lim = replace(r.limits, length_max=float(L.max()) + 0.03,
                  angle_min_deg=float(cs.value[cs.kind == 'angle'].min()) - 1.0,
                  collision_distance=float(cs.value[cs.kind == 'collision'].min()) - 0.02,
                  rigidity_index_min=rigidity_index(x, r.edges) - 0.003)
    return replace(r, limits=lim), x


def test_every_shared_row_has_exactly_one_holder():
    r, x = _tight_octahedron()
    g = module_graph(r)
    spec = ctl.control_spec(r, feet='pinned', replicate_barriers=False)
    probs = ctl.control_problems(spec, g, x, r.support)
    count = {}
    for p in probs:
        for lab in p.labels:
            count[lab] = count.get(lab, 0) + 1
    kinds = {lab.split('[')[0] for lab in count}
    for kind in ('foot', 'tube_length', 'length_max', 'collision', 'angle', 'rigidity'):
        assert kind in kinds, (kind, sorted(kinds))
    assert all(c == 1 for c in count.values()), {k: c for k, c in count.items() if c != 1}
    owners = ctl.row_owners(g)
    # the rule: tube rows at the passive module, vertex rows at the lowest-id module there
    assert list(owners.tube) == list(r.passive_modules)
    for v in range(r.n):
        assert owners.vertex[v] == min(r.modules_at_vertex(v))
    for i, p in enumerate(probs):
        for lab in p.labels:
            if lab.startswith('tube_length'):
                assert r.modules[i].passive
            if lab.startswith('rigidity'):
                assert i == 0


@pytest.mark.parametrize('vertex,velocity', [(4, (0.0, 0.5, 0.0)), (3, (0.5, -0.25, 0.0))])
def test_module_graph_barrier_rows_match_centralised(vertex, velocity):
    """Roller case: module agents with tube rows, pinned feet and active length / collision /
    angle / rigidity rows (each held by one module) converge to the centralised QP built from
    the global matrices; every agent's copy meets every barrier row."""
    r, x = _tight_octahedron()
    g = module_graph(r)
    spec = ctl.control_spec(r, feet='pinned', gamma=2.0, eps=1e-6, buffer_angle=1.0, w_edge=0.01,
                            buffer_rigidity=1e-3, margin_angle=8.0, margin_rigidity=0.008)
    # a reference pushing one vertex into the limits (tracking cost at the modules there)
    ref = _ref(r, vertex, np.asarray(velocity))
    probs = ctl.control_problems(spec, g, x, r.support, x_dot_ref=ref)
    x_star = solve_control(r, x, r.support, spec=spec, x_dot_ref=ref)
    x_free = solve_control(r, x, r.support, spec=replace_spec(spec, inequalities=False),
                           x_dot_ref=ref)
    G = np.vstack([p.G for p in probs])
    h = np.concatenate([p.h for p in probs])
    assert np.max(G @ x_free - h) > 1e-3                 # the barrier rows change the motion
    assert np.max(np.abs(solve_quadratic(probs) - x_star)) < 1e-7   # split sums to the whole
    res = Harness(probs, g, AdmmParams(alpha_p=0.25, alpha_r=10.0, iterations=3000)).run()
    diff = np.max(np.abs(res.X - x_star))
    print(f'module graph, barrier rows: max |x_dot_i - x_dot*| = {diff:.2e}')
    assert diff < 1e-5
    assert np.max(G @ res.X.T - h[:, None]) < 1e-5
    assert np.max(np.abs(tube_length_rows(r, x) @ res.X.T)) < 1e-6


def replace_spec(spec, **kw):
    from dataclasses import replace
    return replace(spec, **kw)


def test_rigidity_and_angle_rows_match_finite_differences():
    """The barrier rows' gradients: rigidity index (eq. 2.17: one row per eigenvalue
    ``lambda_k / sum L^2`` near the limit) and angle cosine (eq. 2.14) rows against central finite
    differences of the constraint functions at a generic shape; the first rigidity row is the
    worst-case index of truss_kinematics."""
    from truss_kinematics.rigidity import rigidity_index, unscaled_rigidity_matrix
    r, x = _tight_octahedron(seed=4)
    spec = ctl.control_spec(r, feet='pinned', margin_rigidity=0.03)
    rows = ctl.barrier_rows(spec, x, r.support)
    by = {lab: (row, hv) for kind, where, row, hv, lab, _hs, _rate in rows}
    rig = [lab for lab in by if lab.startswith('rigidity')]
    assert len(rig) >= 2 and any(l.startswith('angle') for l in by), sorted(by)
    h = 1e-6
    E = np.eye(x.size)

    def fd(fun):
        return np.array([(fun((x.reshape(-1) + h * e).reshape(x.shape))
                          - fun((x.reshape(-1) - h * e).reshape(x.shape))) / (2 * h) for e in E])

    def rho_k(z, k):
        Ru = unscaled_rigidity_matrix(z, r.edges)
        return np.linalg.eigvalsh(Ru.T @ Ru)[k] / np.sum(edge_lengths(z, r.edges) ** 2)
    # g_k = rho_min - rho_k; the first is the worst-case index (eq. 2.17)
    assert rig[0] == 'rigidity[6]'
    np.testing.assert_allclose(by['rigidity[6]'][0], fd(lambda z: -rigidity_index(z, r.edges)),
                               atol=1e-6)
    for lab in rig:
        if not lab[len('rigidity['):-1].isdigit():
            continue                    # a nearly double pair's mixed direction (next test)
        k = int(lab[len('rigidity['):-1])
        np.testing.assert_allclose(by[lab][0], fd(lambda z, k=k: -rho_k(z, k)), atol=1e-6)
    n_angle = 0
    for kind, where, row, _hv, _lab, _hs, _rate in rows:
        if kind != 'angle':
            continue
        i, j, k = where

        def cos_t(z, i=i, j=j, k=k):
            u, w = z[j] - z[i], z[k] - z[i]
            return u @ w / np.linalg.norm(u) / np.linalg.norm(w)
        np.testing.assert_allclose(row, fd(cos_t), atol=1e-7)
        n_angle += 1
    assert n_angle > 0


def test_a_nearly_double_rigidity_eigenvalue_gets_rows_of_its_mixed_directions():
    """eq. RQ: the regular octahedron has repeated rigidity-index eigenvalues. Every adjacent
    pair of the window closer than CLUSTER_GAP gets the rows of the Rayleigh quotients of
    ``u = (v_k +- v_l) / sqrt(2)``, valued ``(rho_k + rho_l) / 2``, whose gradients match
    central finite differences of ``u^T R_u^T R_u u / sum L^2`` with ``u`` held fixed; a pair
    further apart gets none."""
    from truss_kinematics.model import load_robot
    from truss_kinematics.rigidity import unscaled_rigidity_matrix
    r = load_robot('octahedron')
    rng = np.random.default_rng(11)
    x = np.asarray(r.x0, dtype=float) + 1e-4 * rng.standard_normal(np.shape(r.x0))
    E_ = np.asarray(r.edges)

    def K(z):
        Ru = unscaled_rigidity_matrix(z, E_)
        return Ru.T @ Ru, np.sum(edge_lengths(z, E_) ** 2)
    K0, S0 = K(x)
    lam, V = np.linalg.eigh(K0)
    rho = lam / S0
    rows = ctl.rigidity_index_rows(x, E_, rho_min=rho[6] - 1e-3, margin=0.05)
    plain = [k for k, _, _ in rows if isinstance(k, (int, np.integer))]
    mixed = {k: (q, g) for k, q, g in rows if isinstance(k, str)}
    pairs = [(k, m) for k, m in zip(plain, plain[1:]) if rho[m] - rho[k] < ctl.CLUSTER_GAP]
    assert pairs, rho[6:12]                                 # the symmetric shape has some
    assert set(mixed) == {f'{k}{t}{m}' for k, m in pairs for t in '+-'}
    h = 1e-6
    for k, m in pairs:
        for t, sign in (('+', 1.0), ('-', -1.0)):
            q, g = mixed[f'{k}{t}{m}']
            assert q == pytest.approx(0.5 * (rho[k] + rho[m]), rel=1e-12)
            u = (V[:, k] + sign * V[:, m]) / np.sqrt(2.0)

            def quotient(z, u=u):
                Kz, Sz = K(z)
                return u @ Kz @ u / Sz
            fd = np.array([(quotient((x.reshape(-1) + h * e).reshape(x.shape))
                            - quotient((x.reshape(-1) - h * e).reshape(x.shape))) / (2 * h)
                           for e in np.eye(x.size)])
            np.testing.assert_allclose(g, fd, atol=1e-7)
    # a generic (unsymmetric) shape: mixed rows exactly for its pairs closer than CLUSTER_GAP
    far = np.asarray(r.x0, dtype=float) + 0.05 * rng.standard_normal(np.shape(r.x0))
    Kf, Sf = K(far)
    rho_f = np.linalg.eigvalsh(Kf) / Sf
    rows_f = ctl.rigidity_index_rows(far, E_, rho_min=rho_f[6] - 1e-3, margin=0.05)
    win = [k for k, _, _ in rows_f if not isinstance(k, str)]
    want = {f'{k}{t}{m}' for k, m in zip(win, win[1:]) if rho_f[m] - rho_f[k] < ctl.CLUSTER_GAP
            for t in '+-'}
    assert {k for k, _, _ in rows_f if isinstance(k, str)} == want
    assert len(want) < len(mixed)           # fewer near-double pairs than the symmetric shape


def test_barrier_keeps_true_state_inside_within_one_period():
    """With gamma T <= 1 the agreed x_dot cannot carry the shape over the angle or rigidity limit
    in one control period T, even when a command pushes straight at the limit: the true constraint
    values after the step (exact kinematics x + T x_dot) stay above the limits."""
    from truss_kinematics.constraints import constraints
    r, x = _tight_octahedron(seed=4)
    T = 0.1
    spec = ctl.control_spec(r, feet='pinned', gamma=2.0, eps=1e-6, buffer_angle=2.0, w_edge=0.01,
                            buffer_rigidity=2e-3, margin_angle=8.0, margin_rigidity=0.008)
    assert spec.gamma * T <= 1.0
    free = replace_spec(spec, inequalities=False)

    def margins(z):
        cs = constraints(r, z, jacobian=False, ground=False, include=('angle', 'rigidity'))
        return {k: float(np.min(cs.value[cs.kind == k] - cs.limit[cs.kind == k]))
                for k in ('angle', 'rigidity')}
    worst, crossed = {}, set()
    for vertex in (3, 4, 5):
        for direction in np.eye(3)[:2]:
            for sign in (1.0, -1.0):
                ref = _ref(r, vertex, 1.0 * sign * direction)       # 1 m/s: 0.1 m per period
                x_dot = solve_control(r, x, r.support, [], spec=spec, x_dot_ref=ref)
                x_free = solve_control(r, x, r.support, [], spec=free, x_dot_ref=ref)
                after = margins(x + T * x_dot.reshape(x.shape))
                after_free = margins(x + T * x_free.reshape(x.shape))
                for kind in ('angle', 'rigidity'):
                    worst[kind] = min(worst.get(kind, np.inf), after[kind])
                    if after_free[kind] < 0.0:
                        crossed.add(kind)
                    assert after[kind] > 0.0, (kind, vertex, sign, after)
    print('smallest margins after one period:', worst, 'crossed without barrier:', crossed)
    assert crossed == {'angle', 'rigidity'}      # the pushes are real


def _ref(r, vertex, v):
    ref = np.zeros(r.n * r.dim)
    ref[vertex * r.dim:(vertex + 1) * r.dim] = v
    return ref


def test_barrier_rows_safe_bound_is_half_rate_barrier_at_the_limit():
    """``h_safe`` (what the applied motion must keep) is ``max(h, -gamma/2 (g + b/2))``: in the
    outer half of the buffer zone, where ``h = 0``, it allows approaching half the buffer
    exponentially at rate gamma/2 (first order never across it); far from the limit it is ``h``
    itself."""
    r, x = _tight_octahedron(seed=4)
    spec = ctl.control_spec(r, feet='pinned', margin_rigidity=0.03)
    from truss_kinematics.rigidity import rigidity_index
    rows = ctl.barrier_rows(spec, x, r.support)
    assert rows
    for kind, where, _row, hv, _lab, hs, _rate in rows:
        assert hs >= hv >= 0.0
        if kind == 'rigidity' and where == (0,):
            rho = rigidity_index(x, r.edges)
            margin = rho - spec.rigidity_index_min
            b = spec.buffer_rigidity
            assert hs == pytest.approx(max(hv, 0.5 * spec.gamma * (margin - 0.5 * b)))
            if 0.5 * b < margin < b:
                assert hv == 0.0 and hs == pytest.approx(0.5 * spec.gamma * (margin - 0.5 * b))
    g = module_graph(r) if r.is_isoperimetric else vertex_graph(r)
    prob = ctl.agent_control_problem(spec, g, 0, x, support=r.support, contact=True)
    assert prob.h_safe.shape == prob.h.shape and np.all(prob.h_safe >= prob.h)


def test_barrier_rows_of_a_repeated_shape_equal_a_fresh_evaluation():
    """The shape memo (agents of one process evaluate the same agreed estimate) returns what a
    fresh evaluation returns; another shape or other limits are evaluated afresh."""
    r = load_robot('tetrakis')
    spec = ctl.control_spec(r, rigidity_index_min=r.limits.rigidity_index_min,
                            margin_rigidity=0.05, margin_collision=2.0, margin_length=1.0)
    rng = np.random.default_rng(3)
    shapes = [r.x0 + 0.01 * rng.standard_normal(r.x0.shape) for _ in range(ctl.SHAPE_MEMO_SIZE + 2)]

    def fresh(spec, x):
        ctl._SHAPE_MEMO.clear()
        return ctl.barrier_rows(spec, x, r.support)

    want = [fresh(spec, x) for x in shapes]
    ctl._SHAPE_MEMO.clear()
    for _ in range(2):                                     # second pass: partly from the memo
        for x, rows in zip(shapes, want):
            got = ctl.barrier_rows(spec, x.copy(), r.support)
            assert len(got) == len(rows) > 0
            for a, b in zip(got, rows):
                assert (a.kind, a.where, a.label) == (b.kind, b.where, b.label)
                np.testing.assert_array_equal(a.J, b.J)
                assert (a.h, a.h_safe, a.rate) == (b.h, b.h_safe, b.rate)
    assert len(ctl._SHAPE_MEMO) == ctl.SHAPE_MEMO_SIZE
    other = ctl.control_spec(r, rigidity_index_min=r.limits.rigidity_index_min,
                             margin_rigidity=0.05, margin_collision=2.0, margin_length=1.0,
                             collision_distance=0.5)           # other limits, same shape
    h_memo = {b.label: b.h for b in want[0] if b.kind == 'collision'}
    h_other = {b.label: b.h for b in ctl.barrier_rows(other, shapes[0], r.support)
               if b.kind == 'collision'}
    assert h_other.keys() == h_memo.keys()
    assert all(h_other[k] != h_memo[k] for k in h_memo if h_memo[k] > 0)
