"""Invariants of the pure simulator over long seeded random command sequences.

Every step: tube lengths conserved (1e-9), edge lengths equal those implied by the module
positions (independent ``truss_kinematics.isoperimetric.edge_lengths_from_modules``) or actuator
lengths, feet in contact never move, nothing below the ground, the centre of mass inside the support
after every settled step; refused steps leave the shape, module positions, support and tip count
untouched (and stall the motors).
"""
import zlib

import numpy as np
import pytest

from truss_kinematics.isoperimetric import B_matrix, edge_lengths_from_modules
from truss_kinematics.model import load_robot
from truss_kinematics.rigidity import edge_lengths
from truss_sim.core import SimConfig, Simulator
from truss_sim.random_truss import random_lar

TOL = 1e-9


def _motor_edges(sim):
    """Edges whose length each motor changes."""
    if sim.motor_kind == 'roller':
        B = B_matrix(sim.robot)
        return {mid: set(np.flatnonzero(B[mid]).tolist()) for mid in sim.motor_ids}
    return {k: {k} for k in sim.motor_ids}


def run_random_sequence(sim, steps, seed, spare_support=0.9, dt=0.02):
    """Drive ``sim`` with piecewise-constant random commands and check every invariant each step.

    With probability ``spare_support`` per segment the motors that would change an edge between two
    support vertices are left out (pinned feet refuse those steps)."""
    robot = sim.robot
    rng = np.random.default_rng(seed)
    motor_edges = _motor_edges(sim)
    vmax = sim.config.max_speed
    stats = {'accepted': 0, 'refused': 0, 'tips': 0, 'reasons': set()}
    cmd = {}
    q0 = sim.state.motor_positions
    homing = False
    for k in range(steps):
        if homing:                                        # drift back towards the initial shape
            q = sim.state.motor_positions
            cmd = {int(m): float(-2.0 * (q[i] - q0[i])) for i, m in enumerate(sim.motor_ids)}
        if k % 25 == 0:
            homing = rng.random() < 0.25
        if k % 25 == 0 and not homing:
            sup = set(sim.support)
            support_edges = {e for e, (i, j) in enumerate(robot.edges) if i in sup and j in sup}
            spare = rng.random() < spare_support
            ids = [m for m in sim.motor_ids
                   if not (spare and sim.config.support_mode == 'pinned'
                           and motor_edges[m] & support_edges)]
            chosen = rng.choice(ids, size=max(1, len(ids) // 2), replace=False) if ids else []
            cmd = {int(m): float(rng.uniform(-1.5, 1.5) * vmax) for m in chosen}
        before = sim.state
        res = sim.step(cmd, dt)
        st = sim.state
        assert st.time == pytest.approx(before.time + dt) and st.step == before.step + 1
        if not res.accepted:
            stats['refused'] += 1
            stats['reasons'].add(res.reason.split(' ')[0])
            assert res.reason
            np.testing.assert_array_equal(st.x, before.x)
            np.testing.assert_array_equal(st.module_positions, before.module_positions)
            np.testing.assert_array_equal(st.motor_positions, before.motor_positions)
            assert st.support == before.support and st.tip_count == before.tip_count
            assert np.all(st.motor_velocities == 0.0)
            continue
        stats['accepted'] += 1
        stats['tips'] += len(res.tips)
        L = edge_lengths(st.x, robot.edges)
        if sim.motor_kind == 'roller':
            L_implied = edge_lengths_from_modules(robot, st.module_positions)
            lengths = np.array([t.length for t in robot.tubes])
            assert np.max(np.abs(st.tube_lengths - lengths) / lengths) <= TOL
        else:
            L_implied = st.motor_positions
        assert np.max(np.abs(L - L_implied) / L_implied) <= TOL
        # feet in contact never move (through a tip only the pivot feet stay)
        kept = set(before.support)
        for ev in res.tips:
            kept &= set(ev.pivot)
        if sim.config.support_mode == 'pinned':
            for v in kept:
                np.testing.assert_array_equal(st.x[v], before.x[v])
        else:
            a = before.support[0]
            if a in kept:
                np.testing.assert_array_equal(st.x[a], before.x[a])
        if sim.dim == 3:
            assert np.all(st.x[list(st.support), 2] == sim.ground)
            assert np.all(st.x[:, 2] >= sim.ground - sim.config.contact_tolerance)
            assert sim.com_inside_support()
            assert np.all(sim.support_margins() <= sim.config.com_tolerance)
        assert np.all(st.contact[list(st.support)])
    return stats


CASES = [
    ('octahedron', 'pinned'), ('octahedron', 'sliding'), ('octahedron_lar', 'pinned'),
    ('single_tube_2d', 'pinned'), ('single_tube_2d', 'sliding'), ('triangle3_2d', 'pinned'),
    ('truss_fig45_2d', 'sliding'),
]


@pytest.mark.parametrize('name, mode', CASES)
def test_invariants_over_random_commands(name, mode):
    sim = Simulator(load_robot(name), SimConfig(support_mode=mode, max_speed=0.2), seed=3)
    stats = run_random_sequence(sim, 1500, seed=zlib.crc32((name + mode).encode()))
    assert stats['accepted'] > 300, stats
    if mode == 'pinned':
        assert stats['refused'] > 0, stats                # the refusal path is exercised too


def test_refused_step_keeps_the_state_and_stalls_the_motors():
    sim = Simulator(load_robot('octahedron'), SimConfig(min_edge_length=1.0,
                                                        motor_time_constant=0.05))
    mid = 4  # shortens edge 4 -> 5 of tube 1 (1.1333 m)
    while True:
        before = sim.state
        res = sim.step({mid: 0.2}, 0.02)
        if not res.accepted:
            break
    assert 'would be' in res.reason and 'min_edge_length 1.0 m' in res.reason
    st = sim.state
    np.testing.assert_array_equal(st.x, before.x)
    np.testing.assert_array_equal(st.module_positions, before.module_positions)
    assert st.support == before.support and np.all(st.motor_velocities == 0.0)
    assert before.motor_velocities[sim.motor_ids.index(mid)] > 0.0
    assert sim.step({}, 0.02).accepted                    # a stalled motor can stop
    assert sim.step({mid: -0.1}, 0.02).accepted           # and back off


def test_invariants_random_lar_sliding():
    sim = Simulator(random_lar(12, seed=2), SimConfig(support_mode='sliding', max_speed=0.1),
                    seed=1)
    stats = run_random_sequence(sim, 1000, seed=8)
    assert stats['accepted'] > 300, stats


@pytest.mark.parametrize('mode', ['pinned', 'sliding'])
def test_invariants_through_tips(mode):
    """Drive the LAR octahedron over and over (vertex velocities mapped to actuator rates)."""
    from truss_kinematics.rigidity import rigidity_matrix
    robot = load_robot('octahedron_lar')
    sim = Simulator(robot, SimConfig(support_mode=mode, max_speed=0.3, motor_time_constant=0.0),
                    seed=0)
    rng = np.random.default_rng(4)
    tips = refused = 0
    for _ in range(8):
        # push the upper vertices horizontally in one random direction (feet still) until it tips
        direction = rng.normal(size=2)
        direction /= np.linalg.norm(direction)
        for _ in range(400):
            x = sim.state.x
            x_dot = np.zeros_like(x)
            up = [v for v in range(robot.n) if v not in sim.support]
            x_dot[up, :2] = 0.2 * direction
            L_dot = rigidity_matrix(x, robot.edges) @ x_dot.reshape(-1)
            before = sim.state
            res = sim.step({k: float(v) for k, v in enumerate(L_dot)}, 0.02)
            if not res.accepted:
                refused += 1
                np.testing.assert_array_equal(sim.state.x, before.x)
                break
            assert sim.com_inside_support()
            assert np.max(np.abs(sim.state.edge_lengths - sim.state.motor_positions)
                          / sim.state.motor_positions) <= TOL
            kept = set(before.support)
            for ev in res.tips:
                kept &= set(ev.pivot)
                assert set(ev.pivot) <= set(ev.old_support)
            if mode == 'sliding':
                kept &= {before.support[0]}                   # only foot a is fixed outright
            for v in kept:
                np.testing.assert_array_equal(sim.state.x[v], before.x[v])
            assert np.all(sim.state.x[list(sim.support), 2] == sim.ground)
            if res.tips:
                tips += len(res.tips)
                break
    assert tips >= 3


def test_determinism_same_seed_same_everything():
    cfg = SimConfig(encoder_noise=1e-3, relative_position_noise=0.01, contact_flip_probability=0.1)

    def run(seed):
        sim = Simulator(load_robot('octahedron'), cfg, seed=seed)
        rng = np.random.default_rng(99)
        out = []
        for _ in range(200):
            sim.step({m: float(rng.normal(0.0, 0.1)) for m in (4, 5, 7, 8, 10, 11)}, 0.02)
            meas = sim.measurements()
            out.append((sim.state.x.copy(), [m.encoder_position for m in meas],
                        np.array([m.relative_positions for m in meas]), [m.contact for m in meas]))
        return out

    a, b, c = run(5), run(5), run(6)
    for (xa, ea, ra, ca), (xb, eb, rb, cb), (xc, _ec, _rc, _cc) in zip(a, b, c):
        np.testing.assert_array_equal(xa, xb)
        assert ea == eb and ca == cb
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(xa, xc)             # dynamics do not depend on the seed
    assert any(not np.array_equal(ra, rc) for (_, _, ra, _), (_, _, rc, _) in zip(a, c))
