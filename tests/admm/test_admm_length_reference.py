"""Consistent actuator length targets (admm_node.length_reference) and the foot-anchored gait
reference (admm_node.gait_tracking.anchor_to_feet): closed forms, and the strain of an
over-constrained truss in the simulator with and without the shape memory."""
import numpy as np
import pytest

from admm_node.gait_tracking import anchor_to_feet, tracking_velocity
from admm_node.length_reference import LengthReference, is_over_constrained, kabsch_align
from truss_kinematics.model import load_robot
from truss_kinematics.rigidity import edge_lengths, rigidity_matrix
from truss_sim.core import SimConfig, Simulator


def _rot(axis, phi):
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(phi) * K + (1 - np.cos(phi)) * K @ K


def test_kabsch_recovers_a_rigid_motion():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(6, 3))
    Q, c = _rot([0.3, -1.0, 0.5], 0.8), np.array([1.0, -2.0, 0.5])
    np.testing.assert_allclose(kabsch_align(x, x @ Q.T + c), x @ Q.T + c, atol=1e-12)
    mirrored = x * np.array([1.0, 1.0, -1.0])          # no reflection: a proper rotation only
    y = kabsch_align(x, mirrored)
    np.testing.assert_allclose(edge_lengths(y, np.array([[0, 1], [2, 5]])),
                               edge_lengths(x, np.array([[0, 1], [2, 5]])), atol=1e-12)


def test_over_constrained_counts_members_against_shape_coordinates():
    assert is_over_constrained(5, 3, 10)                 # K5: 10 > 3*5 - 6 = 9
    assert not is_over_constrained(6, 3, 12)             # octahedron: minimally rigid
    assert not is_over_constrained(4, 2, 5)              # 2D: 5 = 2*4 - 3
    assert is_over_constrained(4, 2, 6)


def test_rates_are_the_feedforward_plus_length_feedback():
    robot = load_robot('k5')
    x = np.array(robot.x0)
    owned = [0, 3, 7]
    ref = LengthReference(robot.edges, owned, gain=2.0, blend=0.0)
    rng = np.random.default_rng(1)
    v = rng.normal(0.0, 0.05, x.size)
    q = edge_lengths(x, robot.edges)[owned] + np.array([0.01, -0.02, 0.0])
    L_dot = ref.rates(x, v, q, 0.1)
    R = rigidity_matrix(x, robot.edges)                 # eq. 2.3, independent of the module
    np.testing.assert_allclose(L_dot, R[owned] @ v + 2.0 * np.array([-0.01, 0.02, 0.0]),
                               atol=1e-12)
    np.testing.assert_allclose(ref.x_m, x + 0.1 * v.reshape(x.shape))   # advanced one period
    # an agreed standstill moves nothing, whatever the length error, and keeps the memory
    kept = ref.x_m.copy()
    np.testing.assert_array_equal(ref.rates(x, np.zeros(x.size), q, 0.1), 0.0)
    np.testing.assert_array_equal(ref.x_m, kept)
    with pytest.raises(ValueError, match='gain must be finite and >= 0'):
        LengthReference(robot.edges, owned, gain=-1.0)
    with pytest.raises(ValueError, match=r'blend must be in \[0, 1\]'):
        LengthReference(robot.edges, owned, blend=1.5)


def _strain_after(mode: str, cycles: int = 150, seed: int = 0) -> float:
    """K5 in the simulator (compliant members), commanded each 0.1 s cycle from a noisy shape
    estimate (5 mm per coordinate, as the agreed estimate of the demo); largest member strain."""
    robot = load_robot('k5')
    sim = Simulator(robot, SimConfig(strain_max=0.09, support_mode='sliding'))
    rng = np.random.default_rng(seed)
    refs = {k: LengthReference(robot.edges, [k], gain=2.0, blend=0.05)
            for k in range(len(robot.edges))}
    feet = list(sim.support)
    for c in range(cycles):
        x = np.array(sim.x)
        x_hat = x + rng.normal(0.0, 0.005, x.shape)
        v = np.zeros_like(x)
        v[3] = [0.05 * np.cos(0.05 * c), 0.05 * np.sin(0.05 * c), 0.0]   # a top vertex circles
        v[4] = [0.0, 0.0, 0.03 * np.cos(0.1 * c)]
        v[feet] = 0.0
        q = sim.motor_positions
        if mode == 'rates':
            cmd = rigidity_matrix(x_hat, robot.edges) @ v.reshape(-1)
        else:
            cmd = np.array([refs[k].rates(x_hat, v, q[[k]], 0.1)[0]
                            for k in range(len(robot.edges))])
        for _ in range(5):
            res = sim.step({k: float(cmd[k]) for k in range(len(cmd))}, 0.02)
            assert res.accepted, res.reason
    q, L = sim.motor_positions, edge_lengths(np.array(sim.x), robot.edges)
    return float(np.max(np.abs(q - L) / L))


def test_shape_memory_keeps_an_over_constrained_truss_consistent():
    drift = _strain_after('rates')
    held = _strain_after('shape')
    assert drift > 3e-4                 # rates from a noisy estimate: the members strain
    assert held < 0.3 * drift and held < 3e-4


def test_reference_anchored_to_the_feet_is_a_rigid_ground_motion():
    robot = load_robot('octahedron')
    x_ref = np.array(robot.x0)
    feet = list(robot.support)
    Q, c = _rot([0, 0, 1], 0.1), np.array([0.03, -0.02, 0.0])
    x_hat = x_ref @ Q.T + c                               # the robot landed turned and shifted
    x_hat[3:] += 0.05                                     # and its body is elsewhere
    rng = np.random.default_rng(2)
    xd = rng.normal(size=x_ref.shape)
    xa, xda = anchor_to_feet(x_ref, xd, x_hat)
    np.testing.assert_allclose(xa[feet], x_hat[feet], atol=1e-12)    # feet on the real feet
    np.testing.assert_allclose(xa, x_ref @ Q.T + c, atol=1e-12)      # the whole reference moved
    np.testing.assert_allclose(xda, xd @ Q.T, atol=1e-12)
    # a tracked foot is asked for no motion at all (its reference is where it stands)
    v = tracking_velocity(x_ref, np.zeros_like(x_ref), x_hat, 1.0, 10.0, foot_height=0.02)
    np.testing.assert_allclose(v[feet], 0.0, atol=1e-12)
    # fewer than two shared feet: unchanged
    up = x_hat.copy()
    up[feet[1:], 2] = 0.5
    xa, _ = anchor_to_feet(x_ref, xd, up)
    np.testing.assert_array_equal(xa, x_ref)


def _k5_band_spec():
    from dataclasses import replace

    from admm_node import control as ctl
    from admm_node.vertex_agent import BARRIER_SETTINGS
    robot = load_robot('k5')
    # a 1 cm collision buffer, whatever the agents' default: near K5's rest shape a wider band
    # holds a second pair, and the reference solve's min over rows is no longer smooth
    spec = replace(ctl.control_spec(robot, **BARRIER_SETTINGS), ground=False,
                   buffer_collision=0.01)
    return robot, spec


def _closest_collision_into_band(robot, spec, depth):
    """K5's rest shape with its closest pair of non-adjacent members moved towards each other
    (Newton steps along the row's gradient) until ``g + b = depth``: ``depth`` inside the
    collision buffer band (``d = d_min + buffer - depth``)."""
    from admm_node import control as ctl

    def row(x, where=None):
        rows = [r for r in ctl.barrier_rows(replace_margin(spec), x) if r.kind == 'collision'
                and (where is None or r.where == where)]
        return min(rows, key=lambda r: r.rate)            # the nearest pair: largest g + b
    x = np.array(robot.x0, dtype=float)
    where = row(x).where
    for _ in range(60):
        r = row(x, where)
        excess = depth + r.rate / spec.gamma               # depth - (g + b)
        if abs(excess) < 1e-12:
            break
        x = x + (excess / float(r.J @ r.J) * r.J).reshape(x.shape)
    return x, where


def replace_margin(spec):
    from dataclasses import replace
    return replace(spec, margin_collision=1.0)     # every pair reported (no activity margin)


def test_projection_moves_the_memory_out_of_the_band_by_the_minimum_norm():
    """eq. MP against an independent solve: minimise ||dx||^2 subject to every barrier row of
    the shifted shape being out of its band (scipy SLSQP on the exact constraints), from a K5
    shape whose closest members are 4 mm inside the collision buffer band."""
    from scipy.optimize import minimize

    from admm_node import control as ctl
    from admm_node.length_reference import project_out_of_bands
    robot, spec = _k5_band_spec()
    x, pair = _closest_collision_into_band(robot, spec, 0.004)
    rows_at = lambda y: ctl.barrier_rows(spec, y)                     # noqa: E731
    assert min(r.rate for r in rows_at(x)) < -0.003 * spec.gamma
    xp = project_out_of_bands(x, rows_at, spec.gamma)
    assert min((r.rate for r in rows_at(xp)), default=0.0) > -1e-9 * spec.gamma

    def worst(dx):      # largest g + b over the rows, >= 0 out of every band when negated
        rows = ctl.barrier_rows(replace_margin(spec), x + dx.reshape(x.shape))
        return min(r.rate for r in rows) / spec.gamma

    ref = minimize(lambda dx: dx @ dx, np.zeros(x.size), jac=lambda dx: 2 * dx,
                   constraints=[{'type': 'ineq', 'fun': worst}], method='SLSQP',
                   options={'ftol': 1e-14, 'maxiter': 200})
    assert ref.success, ref.message
    d_ours = np.linalg.norm(xp - x)
    d_ref = np.linalg.norm(ref.x)
    print(f'projection: moved {d_ours * 1e3:.4f} mm, SLSQP {d_ref * 1e3:.4f} mm')
    assert d_ours == pytest.approx(d_ref, rel=1e-3)
    np.testing.assert_allclose(xp - x, ref.x.reshape(x.shape), atol=1e-6)
    # out of every band already: untouched
    np.testing.assert_array_equal(project_out_of_bands(xp, rows_at, spec.gamma), xp)


def test_a_memory_advanced_towards_a_collision_stops_at_the_band():
    """The ratchet the projection removes: a memory advanced every cycle by a motion that brings
    two K5 members together (as the length feedback would take the robot with it) ends inside
    the collision band without the projection and never enters it with the projection."""
    from admm_node import control as ctl
    robot, spec = _k5_band_spec()
    x0, pair = _closest_collision_into_band(robot, spec, -0.003)      # 3 mm outside the band
    rows = [r for r in ctl.barrier_rows(replace_margin(spec), x0) if r.where == pair]
    v = rows[0].J / np.linalg.norm(rows[0].J) * 0.01           # along +grad g: closing, 1 cm/s
    rows_at = lambda y: ctl.barrier_rows(spec, y)                     # noqa: E731
    owned = list(range(len(robot.edges)))
    depth = {}
    for projected in (False, True):
        ref = LengthReference(robot.edges, owned, gain=2.0, blend=0.0,
                              rows_at=rows_at if projected else None, gamma=spec.gamma)
        worst = np.inf
        for _ in range(60):
            ref.rates(x0 if ref.x_m is None else ref.x_m, v, np.full(len(owned), np.nan), 0.1)
            worst = min(worst, min((r.rate for r in rows_at(ref.x_m)), default=np.inf))
        # x_m after the advance is at most one step (1 mm) into the band with the projection
        depth[projected] = -worst / spec.gamma
    print(f'deepest memory in the collision band: {depth[False] * 1e3:.1f} mm without the '
          f'projection, {depth[True] * 1e3:.2f} mm with it')
    assert depth[False] > 0.02                       # 6 cm of closing: through the 1 cm band
    # with it, x_m is at most the last advance into the band: g grows by |J| * 1 mm per cycle
    assert depth[True] <= 0.001 * np.linalg.norm(rows[0].J) * 1.05
    with pytest.raises(ValueError, match='gamma must be finite and > 0'):
        LengthReference(robot.edges, owned, rows_at=rows_at, gamma=0.0)


def test_pull_towards_a_collision_is_scaled_to_the_barrier_and_the_relief_kept():
    """eq. LF against the simulator's solver (compliant K5, sliding feet): a memory 2.5 mm
    closer to K5's nearest member pair than the robot, which stands 3 mm outside that pair's
    buffer band. Without every member's length the pull closes the pair faster than the barrier
    allows (``h_safe``, measured as the change of the pair's ``g`` over one 10 ms step of the
    actuators, solved by ``truss_sim.solver.solve_positions``); with
    ``q_members`` it is scaled to the bound (not stopped), and the self-stress relief (the
    rates' component in the left null space of R, from scipy) is the same either way."""
    from dataclasses import replace

    from scipy.linalg import null_space

    from admm_node import control as ctl
    from truss_sim.solver import solve_positions
    robot, spec = _k5_band_spec()
    sim0 = Simulator(robot, SimConfig(strain_max=0.09, support_mode='sliding'))
    x0 = np.array(sim0.x)
    wide = replace_margin(spec)
    pair = min((r for r in ctl.barrier_rows(wide, x0) if r.kind == 'collision'),
               key=lambda r: r.rate)
    g0 = -pair.rate / spec.gamma - spec.buffer_collision          # g = d_min - d at x0 (< 0)
    # the limit moved so the band's outer edge is 3 mm from the robot: g + b = -0.003
    spec = replace(spec, collision_distance=spec.collision_distance - 0.003
                   - spec.buffer_collision - g0, margin_collision=1.0)
    g0 = -0.003 - spec.buffer_collision
    rows_at = lambda y: ctl.barrier_rows(spec, y)                     # noqa: E731

    def g_of(x):                      # the pair's g (its row exists within the wide margin)
        r = [r for r in rows_at(x) if r.where == pair.where][0]
        return -r.rate / spec.gamma - spec.buffer_collision
    assert g_of(x0) + spec.buffer_collision == pytest.approx(-0.003, abs=1e-9)
    xm = x0.copy()
    for _ in range(40):              # the memory: 2.5 mm closer (Newton along the row's gradient)
        r = [r for r in rows_at(xm) if r.where == pair.where][0]
        xm = xm + ((g0 + 0.0025 - g_of(xm)) / float(r.J @ r.J) * r.J).reshape(xm.shape)
    h_safe = [r for r in rows_at(x0) if r.where == pair.where][0].h_safe
    owned = list(range(len(robot.edges)))
    v = np.tile([1e-4, 0.0, 0.0], robot.n)          # a rigid translation: no feedforward
    q = sim0.motor_positions
    R = rigidity_matrix(x0, robot.edges)
    W = null_space(R.T)                              # self-stress basis, (m, 1) for K5
    assert W.shape == (len(robot.edges), 1)
    gain, dt = 20.0, 0.01
    rate, relief, pull = {}, {}, {}
    for filtered in (False, True):
        ref = LengthReference(robot.edges, owned, gain=gain, blend=0.0, rows_at=rows_at,
                              gamma=spec.gamma)
        ref.x_m = xm.copy()
        stress = q + 1e-3 * W[:, 0]                  # the actuators carry a self-stress too
        L_dot = ref.rates(x0, v, stress, 0.1, q_members=stress if filtered else None)
        relief[filtered] = float(W[:, 0] @ L_dot)
        pull[filtered] = ref.pull
        # the simulator's quasistatic solve of the actuator lengths after one step (compliant
        # members: the least-squares shape); the relief along W moves nothing to first order
        res = solve_positions(x0, robot.edges, q + dt * L_dot, tuple(sim0.support), 'sliding',
                              strain_max=0.09)
        assert res.ok, res.reason
        rate[filtered] = (g_of(res.x) - g_of(x0)) / dt
    print(f'pair closing rate: {rate[False]:.5f} m/s unscaled, {rate[True]:.5f} m/s with eq. LF '
          f'(h_safe {h_safe:.5f}, pull scale {pull[True]:.3f}); relief {relief}')
    assert rate[False] > 1.5 * h_safe > 0.0         # the unscaled pull breaks the barrier
    assert rate[True] == pytest.approx(h_safe, rel=0.05)          # scaled to it, not stopped
    assert 0.05 < pull[True] < 0.9 and pull[False] == 1.0
    assert relief[True] == pytest.approx(relief[False], rel=1e-9)
    # k_q (L(x_m) - q) along W: -k_q 1e-3, plus the second-order self-stress of the 2.5 mm
    assert relief[True] == pytest.approx(-gain * 1e-3, rel=0.05)
    with pytest.raises(ValueError, match='q_members: expected 10 lengths'):
        ref.rates(x0, v, q, 0.1, q_members=q[:3])
