"""Sensor model: geometry of the samples, seeded Gaussian noise statistics, contact flags."""
import numpy as np
import pytest

from truss_kinematics.model import load_robot
from truss_kinematics.rigidity import edge_lengths
from truss_sim.core import SimConfig, Simulator
from truss_sim.sensors import NoiseParams


def test_noise_free_module_samples_are_exact():
    robot = load_robot('octahedron')
    sim = Simulator(robot, SimConfig(encoder_resolution=0.0))
    for _ in range(5):
        sim.step({4: 0.1, 8: -0.05}, 0.02)
    st = sim.state
    meas = sim.measurements()
    assert [mm.module_id for mm in meas] == list(range(robot.n_modules))
    for mm, mod in zip(meas, robot.modules):
        stops = robot.tubes[mod.tube].stops
        N = len(stops)
        assert mm.vertex == mod.vertex
        assert mm.neighbour_vertices == (stops[(mod.stop - 1) % N], stops[(mod.stop + 1) % N])
        np.testing.assert_array_equal(mm.relative_positions,
                                      st.x[list(mm.neighbour_vertices)] - st.x[mod.vertex])
        assert mm.encoder_position == (0.0 if mod.passive else st.module_positions[mod.id])
        assert mm.contact == (mod.vertex in st.support)
        assert mm.time == st.time


def test_noise_statistics_match_the_configuration():
    robot = load_robot('octahedron')
    sig_rel, sig_enc, p_flip = 0.25, 0.01, 0.2
    sim = Simulator(robot, SimConfig(relative_position_noise=sig_rel, encoder_noise=sig_enc,
                                     contact_flip_probability=p_flip, encoder_resolution=0.0),
                    seed=12)
    st = sim.state
    rel_err, enc_err, flips, passive = [], [], [], []
    for _ in range(400):
        for mm, mod in zip(sim.measurements(), robot.modules):
            truth = st.x[list(mm.neighbour_vertices)] - st.x[mod.vertex]
            rel_err.append(mm.relative_positions - truth)
            flips.append(mm.contact != (mod.vertex in st.support))
            if mod.passive:
                passive.append(mm.encoder_position)
            else:
                enc_err.append(mm.encoder_position - st.module_positions[mod.id])
    rel_err = np.array(rel_err).reshape(-1)
    enc_err = np.array(enc_err)
    assert abs(rel_err.mean()) < 4 * sig_rel / np.sqrt(rel_err.size)
    assert rel_err.std() == pytest.approx(sig_rel, rel=0.03)
    assert enc_err.std() == pytest.approx(sig_enc, rel=0.05)
    assert abs(enc_err.mean()) < 4 * sig_enc / np.sqrt(enc_err.size)
    assert np.mean(flips) == pytest.approx(p_flip, abs=0.02)
    assert np.all(np.array(passive) == 0.0)


def test_reset_reseeds_the_noise():
    sim = Simulator(load_robot('octahedron'), SimConfig(relative_position_noise=0.1), seed=4)
    a = [mm.relative_positions for mm in sim.measurements()]
    sim.step({4: 0.1}, 0.02)
    sim.reset()
    b = [mm.relative_positions for mm in sim.measurements()]
    for u, v in zip(a, b):
        np.testing.assert_array_equal(u, v)


def test_lar_vertex_samples():
    robot = load_robot('octahedron_lar')
    sim = Simulator(robot, SimConfig(encoder_resolution=1e-3), seed=0)
    sim.step({6: 0.1}, 0.02)
    st = sim.state
    L = edge_lengths(st.x, robot.edges)
    for vm in sim.measurements():
        assert vm.edge_ids == tuple(robot.incident_edges(vm.vertex))
        for k, e in enumerate(vm.edge_ids):
            i, j = robot.edges[e]
            other = j if i == vm.vertex else i
            assert vm.neighbour_vertices[k] == other
            assert vm.actuator_lengths[k] == pytest.approx(round(L[e] / 1e-3) * 1e-3, abs=1e-12)
        np.testing.assert_array_equal(vm.relative_positions,
                                      st.x[list(vm.neighbour_vertices)] - st.x[vm.vertex])
        assert vm.contact == (vm.vertex in robot.support)


def test_2d_measurements_have_planar_vectors():
    sim = Simulator(load_robot('single_tube_2d'))
    meas = sim.measurements()
    assert len(meas) == 9 and meas[0].relative_positions.shape == (2, 2)
    assert [mm.contact for mm in meas] == [mm.vertex in (0, 1) for mm in meas]


@pytest.mark.parametrize('kwargs, match', [
    ({'encoder': -1.0}, 'NoiseParams.encoder: must not be negative'),
    ({'relative_position': float('nan')}, 'relative_position: expected a finite number'),
    ({'contact_flip_probability': 2.0}, 'must be at most 1'),
])
def test_noise_params_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        NoiseParams(**kwargs)
