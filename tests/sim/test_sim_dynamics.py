"""The MuJoCo dynamic backend (sec. 2.9): model built from the robot file, the quasistatic limit
against the quasistatic core, a free fall against closed forms, tube-length conservation, tipping
by itself, determinism, and the rejected inputs."""
import math

import numpy as np
import pytest

pytest.importorskip('mujoco')

from truss_kinematics.model import load_robot, robot_from_dict  # noqa: E402
from truss_kinematics.rigidity import edge_lengths  # noqa: E402
from truss_sim.core import CommandError, SimConfig, Simulator  # noqa: E402
from truss_sim.dynamics import GRAVITY, DynamicsConfig, DynamicSimulator  # noqa: E402
from truss_sim.mujoco_model import ModelParams, build_mjcf  # noqa: E402

DT = 0.02                                  # the node's default step (50 Hz)


def _motors_off_the_support(robot):
    """Motors that change no edge between two feet (the feet then stay where they are)."""
    if robot.is_isoperimetric:
        sup_edges = {k for k, (a, b) in enumerate(robot.edges)
                     if a in robot.support and b in robot.support}
        return [m for m in robot.active_modules
                if not set(robot.module_edge_ids(m)) & sup_edges]
    return [k for k, (a, b) in enumerate(robot.edges)
            if not (a in robot.support and b in robot.support)]


# ------------------------------------------------------------------------------------------
# the model


@pytest.mark.parametrize('name', ['octahedron', 'octahedron_lar', 'k5'])
def test_model_is_built_from_the_robot_file(name):
    robot = load_robot(name)
    sim = DynamicSimulator(robot, dynamics=DynamicsConfig(total_mass=12.0, settle_time=0.0))
    m = sim.model
    k = len(sim.motor_ids)
    assert m.nu == k                                      # one drive per motor
    assert m.neq == robot.m                               # every edge tied to the drives
    assert m.nv == 3 * robot.n + k                        # point-mass vertices + drive joints
    driven = sum(len(t.edge_ids) for t in robot.tubes) if robot.is_isoperimetric else robot.m
    assert m.ntendon == robot.m + driven                  # edge tendons + drive tendons
    # masses: the file's distribution (half of each member at each end) scaled to the total
    np.testing.assert_allclose(sim.masses, robot.mass / robot.mass.sum() * 12.0, rtol=1e-12)
    # the joints' references are the robot file's shape: qpos is x (support levelled at z = 0)
    np.testing.assert_allclose(sim.data.qpos[sim.model_info.vertex_qpos], robot.x0, atol=1e-5)
    # drives hold the motor coordinates of the file's shape: module positions / edge lengths
    np.testing.assert_allclose(sim.layout.lengths_from_q(sim.motor_positions),
                               edge_lengths(robot.x0, robot.edges), atol=1e-5)


def test_file_masses_are_used_as_they_are_with_total_mass_zero():
    robot = load_robot('octahedron_lar')
    sim = DynamicSimulator(robot, dynamics=DynamicsConfig(total_mass=0.0, settle_time=0.0))
    np.testing.assert_allclose(sim.masses, robot.mass, rtol=1e-12)
    given = np.arange(1.0, 7.0)
    sim = DynamicSimulator(robot, dynamics=DynamicsConfig(settle_time=0.0), masses=given)
    np.testing.assert_allclose(sim.masses, given, rtol=1e-12)


# ------------------------------------------------------------------------------------------
# the quasistatic limit


@pytest.mark.parametrize('name', ['octahedron', 'octahedron_lar'])
def test_slow_motions_agree_with_the_quasistatic_core(name):
    """The same velocity commands on both backends. Stated tolerance: every vertex within 2 mm
    of the quasistatic core's at every step, for a motion at 0.02 m/s (4 s) followed by 2 s at
    rest. Justification: at rest the two differ only by the contact model and compliance, which
    the test measures (below 1 mm: the soft ground contact acts from 0.2 mm above the floor, so
    the feet of the 29 kg robot rest ~0.17 mm above the ground, and the members yield ~1e-5 of
    their length); in motion the drives' tracking lag adds a part proportional to the speed (the
    PID keeps a following error until its integral catches up), 0.1-0.5 mm at 0.02 m/s, and
    inertia is negligible (accelerations only at the start and stop of the first-order motor
    lag). The test also checks the trend that defines the quasistatic
    limit: at half the speed the dynamic part of the difference is smaller."""
    robot = load_robot(name)
    rng = np.random.default_rng(11)
    motors = _motors_off_the_support(robot)
    direction = {mid: float(rng.uniform(-1.0, 1.0)) for mid in motors}

    def run(speed, duration):
        dyn = DynamicSimulator(robot, SimConfig())
        qs = Simulator(robot, SimConfig(support_mode='pinned'))
        static = float(np.linalg.norm(dyn.x - qs.x, axis=1).max())
        worst = 0.0
        n = int(round(duration / DT))
        for k in range(n + int(round(2.0 / DT))):
            cmd = {mid: speed * d for mid, d in direction.items()} if k < n else {}
            assert dyn.step(cmd, DT).accepted and qs.step(cmd, DT).accepted
            worst = max(worst, float(np.linalg.norm(dyn.x - qs.x, axis=1).max()))
        moved = float(np.linalg.norm(qs.x - robot.x0, axis=1).max())
        assert dyn.state.tip_count == 0 and qs.state.tip_count == 0
        return static, worst, moved

    static, worst, moved = run(0.02, 4.0)
    print(f'{name}: at rest {static * 1e3:.3f} mm, worst in motion {worst * 1e3:.3f} mm '
          f'(vertices moved up to {moved:.3f} m)')
    assert moved > 0.05                                   # a real motion, not a no-op
    assert static < 1e-3
    assert worst < 2e-3
    _, worst_half, _ = run(0.01, 8.0)                     # same path at half the speed
    assert worst_half - static < worst - static


def test_drive_pid_tracks_a_length_ramp_without_steady_error():
    """step_reference (the sec. 2.9 study's path): an actuator ramped by 0.1 m over 2 s and then
    held settles on its reference (integral action, eq. 2.41: zero steady-state error), within
    0.05 mm after 1 s of hold, while the other actuators hold theirs."""
    robot = load_robot('octahedron_lar')
    sim = DynamicSimulator(robot)
    q0 = sim.motor_positions
    k = _motors_off_the_support(robot)[0]
    target = q0.copy()
    target[k] += 0.1
    for j in range(100):
        sim.step_reference(q0 + (target - q0) * (j + 1) / 100, DT)
    for _ in range(50):
        sim.step_reference(target, DT)
    np.testing.assert_allclose(sim.motor_positions, target, atol=5e-5)
    np.testing.assert_allclose(edge_lengths(sim.x, robot.edges), target, atol=1e-4)


# ------------------------------------------------------------------------------------------
# free fall


@pytest.mark.parametrize('name', ['octahedron', 'k5'])
def test_free_fall_momentum_and_energy_then_rest_on_the_ground(name):
    """Dropped from 0.5 m with 0.3 m/s sideways, the drives holding the shape. Before the first
    contact only gravity acts on the whole: the linear momentum and the centre of mass follow
    the exact solution of the integrator (semi-implicit Euler: ``p_z = -M g t``, ``z_com = z0 -
    g t^2/2 - g h t/2``, energy ``E0 - M g^2 h t/2``; the drives' internal forces cancel in the
    sums), the horizontal momentum is constant and the angular momentum about the centre of mass
    stays zero. After the impact the energy is dissipated (inelastic soft contact, drive
    damping): the robot comes to rest on a face at the resting height of its centre of mass."""
    robot = load_robot(name)
    sim = DynamicSimulator(robot)
    m = sim.masses
    M = float(m.sum())
    h = float(sim.model.opt.timestep)
    x_rest = sim.x
    z_rest = float(m @ x_rest[:, 2] / M)
    x0 = x_rest + np.array([0.0, 0.0, 0.5])
    v0 = np.zeros_like(x0)
    v0[:, 0] = 0.3
    sim.set_vertex_state(x0, v0)
    kin, pot = sim.energy()
    E0 = kin + pot
    assert kin == pytest.approx(0.5 * M * 0.3 ** 2, rel=1e-12)
    assert pot == pytest.approx(GRAVITY * float(m @ (x0[:, 2] - sim.ground)), rel=1e-12)
    z0 = float(m @ x0[:, 2] / M)
    t = 0.0
    falling = True
    energies = []
    for _ in range(300):
        sim.step({}, 0.01)
        t += 0.01
        x, v = sim.x, sim.vertex_velocities
        E = sum(sim.energy())
        if falling and np.any(x[:, 2] - sim.ground < 0.01):
            falling = False                                 # the first vertex reaches the ground
            E_impact = E
        if falling:
            p = m @ v
            np.testing.assert_allclose(p, [M * 0.3, 0.0, -M * GRAVITY * t], atol=1e-9 * M)
            c = m @ x / M
            assert c[2] == pytest.approx(z0 - 0.5 * GRAVITY * t * t - 0.5 * GRAVITY * h * t,
                                         abs=1e-7)
            ang = sum(np.cross(m[i] * (x[i] - c), v[i] - p / M) for i in range(robot.n))
            assert np.abs(ang).max() < 1e-8
            assert E == pytest.approx(E0 - 0.5 * M * GRAVITY ** 2 * h * t, abs=1e-4 * E0)
        else:
            energies.append(E)
    assert not falling, 'no impact'
    assert max(energies) <= E_impact + 1e-3 * E0            # nothing adds energy after impact
    kin, pot = sim.energy()
    assert kin < 1e-3                                       # at rest
    assert sum(sim.state.contact) == 3                      # on a face
    assert float(m @ sim.x[:, 2] / M) == pytest.approx(z_rest, abs=1e-3)


# ------------------------------------------------------------------------------------------
# tubes


def test_tube_lengths_are_conserved_through_random_motions_and_tips():
    """Random roller commands (up to 0.1 m/s, new every second, 30 s): every tube keeps its
    length, measured from the vertex positions, within 0.5 mm at every step, through the tips
    the motion causes. Stated tolerance: the edge-length equalities are soft constraints (time
    constant 2 ms): they yield in proportion to the tube forces, at most ~0.2 mm during the
    impacts of a tip of the 29 kg robot; the quasistatic core holds them to 1e-9 by
    construction, the dynamic model only through the roller kinematics of every edge."""
    robot = load_robot('octahedron')
    sim = DynamicSimulator(robot, seed=3)
    tubes = np.array([t.length for t in robot.tubes])
    rng = np.random.default_rng(5)
    worst = 0.0
    for k in range(int(30.0 / DT)):
        if k % 50 == 0:
            cmd = {mid: float(rng.uniform(-0.1, 0.1)) for mid in sim.motor_ids}
        assert sim.step(cmd, DT).accepted
        x = sim.x
        L = edge_lengths(x, robot.edges)
        measured = np.array([L[list(t.edge_ids)].sum() for t in robot.tubes])
        worst = max(worst, float(np.abs(measured - tubes).max()))
        np.testing.assert_allclose(sim.state.tube_lengths, measured, atol=1e-12)
    print(f'tube length error: worst {worst * 1e3:.3f} mm over {sim.state.tip_count} tips')
    assert sim.state.tip_count >= 1
    assert worst < 5e-4


# ------------------------------------------------------------------------------------------
# tipping


def test_a_heavy_apex_beyond_an_edge_tips_by_itself_about_that_edge():
    """Tetrahedron with a 10 kg apex beyond edge ab (the quasistatic closed form: it rotates
    about ab by phi = atan2(0.5, 0.6) and lands on the apex). Nothing but gravity and contact
    tips it: the new support is {a, b, apex}, the old support triangle ends up tilted by phi
    (within 2 degrees: the soft contact and the drives' compliance) and the feet on the pivot
    stay within 1 cm."""
    data = {'name': 'tetra', 'dim': 3,
            'nodes': [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.8, 0.0], [0.5, -0.6, 0.5]],
            'edges': [[0, 1], [1, 2], [0, 2], [0, 3], [1, 3], [2, 3]], 'support': [0, 1, 2],
            'mass': {'per_node': [1.0, 1.0, 1.0, 10.0]}, 'limits': {'length_min': 0.1}}
    robot = robot_from_dict(data)
    sim = DynamicSimulator(robot, dynamics=DynamicsConfig(total_mass=0.0, settle_time=0.0))
    tips = []
    for _ in range(150):
        tips += sim.step({}, DT).tips
    assert len(tips) == 1
    ev = tips[0]
    assert set(ev.new_support) == {0, 1, 3} and set(ev.pivot) == {0, 1}
    phi = math.atan2(0.5, 0.6)
    x = sim.x
    n = np.cross(x[1] - x[0], x[2] - x[0])
    tilt = math.acos(abs(n[2]) / np.linalg.norm(n))
    assert tilt == pytest.approx(phi, abs=math.radians(2.0))
    assert ev.angle == pytest.approx(phi, abs=math.radians(5.0))     # at the landing
    assert np.linalg.norm(x[:2] - robot.x0[:2], axis=1).max() < 0.01
    assert sim.support == ev.new_support and sim.state.tip_count == 1


def test_octahedron_lifts_off_when_its_centre_of_mass_leaves_the_support():
    """A seeded constant command that the quasistatic core tips onto support {1, 2, 3}: the
    dynamic robot tips onto the same support by itself. A foot lifts off (1 mm) only once the
    centre of mass has left the support triangle, within 0.3 s of the quasistatic tip (the body
    starts falling from rest), and lands within 2 s (the fall of a 29 kg body from its tipping
    point)."""
    robot = load_robot('octahedron')
    rng = np.random.default_rng(7)
    cmd = {mid: float(rng.uniform(-0.05, 0.05)) for mid in robot.active_modules}
    qs = Simulator(robot, SimConfig(support_mode='sliding'))
    dyn = DynamicSimulator(robot)
    t_q = t_lift = None
    tip = None
    for _ in range(int(12.0 / DT)):
        if t_q is None:
            res = qs.step(cmd, DT)
            assert res.accepted
            if res.tips:
                t_q, q_support = res.time, set(res.tips[0].new_support)
        res = dyn.step(cmd, DT)
        feet_z = dyn.x[list(robot.support), 2] - dyn.ground
        if t_lift is None and feet_z.max() > 1e-3:
            t_lift = res.time
            assert dyn.support_margins().max() > 0.0        # the COM is outside the support
        if res.tips:
            tip = res.tips[0]
            break
    assert t_q is not None and tip is not None
    assert set(tip.new_support) == q_support == {1, 2, 3}
    assert t_q <= t_lift <= t_q + 0.3
    assert t_lift < tip.time <= t_q + 2.0


# ------------------------------------------------------------------------------------------
# determinism, reset, refusals


def test_same_seed_same_run_and_reset_returns_to_the_settled_start():
    robot = load_robot('octahedron')
    cfg = SimConfig(relative_position_noise=0.01, encoder_noise=1e-3)
    a, b = DynamicSimulator(robot, cfg, seed=4), DynamicSimulator(robot, cfg, seed=4)
    x_start = a.x
    first = a.measurements()
    b.measurements()
    rng = np.random.default_rng(2)
    for _ in range(40):
        cmd = {mid: float(rng.uniform(-0.05, 0.05)) for mid in a.motor_ids}
        a.step(cmd, DT)
        b.step(cmd, DT)
        for ma, mb in zip(a.measurements(), b.measurements()):
            assert ma.encoder_position == mb.encoder_position
            np.testing.assert_array_equal(ma.relative_positions, mb.relative_positions)
    np.testing.assert_array_equal(a.x, b.x)
    assert np.abs(a.x - x_start).max() > 1e-3
    t = a.time
    a.reset()
    assert a.time == t                                      # the clock keeps running
    np.testing.assert_array_equal(a.x, x_start)
    again = a.measurements()                                # noise re-seeded
    for m0, m1 in zip(first, again):
        np.testing.assert_array_equal(m0.relative_positions, m1.relative_positions)


def test_a_diverging_step_is_refused_and_undone():
    robot = load_robot('octahedron_lar')
    sim = DynamicSimulator(robot)
    x = sim.x
    sim.set_vertex_state(x, np.full_like(x, 5e3))           # a runaway state
    res = sim.step({}, DT)
    assert not res.accepted and 'physics diverged' in res.reason
    np.testing.assert_array_equal(sim.x, x)
    assert np.all(sim.vertex_velocities == 0.0)
    assert sim.step({}, DT).accepted


def test_rejected_inputs_name_the_problem():
    with pytest.raises(ValueError, match=r'DynamicsConfig.physics_timestep: must be positive'):
        DynamicsConfig(physics_timestep=0.0)
    with pytest.raises(ValueError, match=r'DynamicsConfig.friction: expected a finite number'):
        DynamicsConfig(friction=float('nan'))
    with pytest.raises(ValueError, match=r'DynamicsConfig.total_mass: must be non-negative'):
        DynamicsConfig(total_mass=-1.0)
    with pytest.raises(ValueError, match=r'DynamicsConfig.pid_kp: expected a finite number'):
        DynamicsConfig(pid_kp=True)
    with pytest.raises(ValueError, match=r'edge_timeconst: must be at least twice'):
        DynamicsConfig(physics_timestep=0.002, edge_timeconst=0.003, pid_kd=1000.0)
    with pytest.raises(ValueError, match=r'DynamicsConfig.pid_kd: pid_kd \* physics_timestep / '
                                         r'drive_inertia must be at most 5'):
        DynamicsConfig(pid_kd=1000.0, drive_inertia=0.1)
    with pytest.raises(ValueError, match=r'DynamicsConfig.drive_rate: at most 1 / physics_t'):
        DynamicsConfig(drive_rate=2000.0)
    with pytest.raises(ValueError, match=r'ModelParams.kp: must be a positive finite number'):
        ModelParams(kp=-1.0)
    with pytest.raises(ValueError, match=r"physics 'mujoco' simulates 3D robots"):
        DynamicSimulator(load_robot('triangle3_2d'))
    robot = load_robot('octahedron')
    with pytest.raises(ValueError, match=r'masses: expected 6 finite non-negative'):
        DynamicSimulator(robot, masses=np.ones(5))
    with pytest.raises(ValueError, match=r'masses: expected 6 non-negative masses'):
        build_mjcf(robot, robot.x0, np.zeros(6), ModelParams())
    sim = DynamicSimulator(robot, dynamics=DynamicsConfig(settle_time=0.0))
    with pytest.raises(CommandError, match=r'module 0 is passive'):
        sim.step({0: 0.1}, DT)
    with pytest.raises(CommandError, match=r'velocity of motor 1 is NaN'):
        sim.step({1: float('nan')}, DT)
    with pytest.raises(ValueError, match=r'dt: must be a positive finite number'):
        sim.step({}, 0.0)
    with pytest.raises(ValueError, match=r'q_target: expected 8 finite motor positions'):
        sim.step_reference(np.zeros(3), DT)
    with pytest.raises(ValueError, match=r'x: expected finite positions of shape \(6, 3\)'):
        sim.set_vertex_state(np.zeros((5, 3)))
