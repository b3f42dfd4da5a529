"""Motor model: saturation, exact first-order lag, encoder quantisation, command validation."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from truss_kinematics.model import load_robot
from truss_sim.core import CommandError, SimConfig, Simulator
from truss_sim.motors import MotorParams, lag_step, quantise, saturate


def test_saturate_clips_symmetrically():
    u = np.array([-1.0, -0.2, 0.0, 0.1, 0.3])
    assert np.array_equal(saturate(u, 0.2), [-0.2, -0.2, 0.0, 0.1, 0.2])


def test_lag_matches_ode_integration():
    tau, u, v0, T = 0.07, 0.15, -0.05, 0.3
    v, dq = lag_step(np.array([v0]), np.array([u]), T, tau)
    sol = solve_ivp(lambda t, y: [(u - y[0]) / tau, y[0]], (0.0, T), [v0, 0.0], rtol=1e-12,
                    atol=1e-14)
    assert v[0] == pytest.approx(sol.y[0, -1], abs=1e-10)
    assert dq[0] == pytest.approx(sol.y[1, -1], abs=1e-10)


def test_lag_is_exact_under_step_splitting():
    rng = np.random.default_rng(3)
    v0 = rng.normal(size=5)
    u = rng.normal(size=5)
    v_one, dq_one = lag_step(v0, u, 0.2, 0.05)
    v, q = v0.copy(), np.zeros(5)
    for _ in range(40):
        v, dq = lag_step(v, u, 0.005, 0.05)
        q += dq
    np.testing.assert_allclose(v, v_one, atol=1e-13)
    np.testing.assert_allclose(q, dq_one, atol=1e-13)


def test_zero_time_constant_follows_instantly():
    v, dq = lag_step(np.array([0.3]), np.array([-0.1]), 0.02, 0.0)
    assert v[0] == -0.1 and dq[0] == pytest.approx(-0.002)


def test_quantise_rounds_to_resolution():
    q = np.array([0.00014, 0.00016, -0.00026, 1.23456])
    out = quantise(q, 1e-4)
    np.testing.assert_allclose(out, [1e-4, 2e-4, -3e-4, 1.2346], atol=1e-15)
    assert np.all(np.abs(out - q) <= 0.5e-4 + 1e-15)
    assert np.array_equal(quantise(q, 0.0), q)


@pytest.mark.parametrize('kwargs, match', [
    ({'max_speed': 0.0}, 'max_speed: must be positive'),
    ({'max_speed': float('nan')}, 'max_speed: expected a finite number'),
    ({'time_constant': -1.0}, 'time_constant: must not be negative'),
    ({'encoder_resolution': -1e-3}, 'encoder_resolution: must not be negative'),
])
def test_motor_params_rejects_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MotorParams(**kwargs)


@pytest.mark.parametrize('kwargs, match', [
    ({'max_speed': -0.1}, 'SimConfig.max_speed: must be positive'),
    ({'motor_time_constant': -0.1}, 'SimConfig.motor_time_constant'),
    ({'encoder_noise': -0.1}, 'SimConfig.encoder_noise'),
    ({'contact_flip_probability': 1.5}, 'contact_flip_probability: must be at most 1'),
    ({'support_mode': 'glued'}, 'support_mode: expected one of'),
    ({'length_tolerance': 0.0}, 'length_tolerance: must be a positive number'),
    ({'max_tips_per_step': 0}, 'max_tips_per_step: must be a positive integer'),
    ({'strain_max': -1e-3}, r'SimConfig.strain_max: must be a number in \[0, 0.1\)'),
    ({'strain_max': 0.5}, r'SimConfig.strain_max: must be a number in \[0, 0.1\)'),
])
def test_sim_config_rejects_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SimConfig(**kwargs)


@pytest.fixture(scope='module')
def octa():
    return load_robot('octahedron')


def test_sim_motor_saturates_and_lags(octa):
    cfg = SimConfig(max_speed=0.1, motor_time_constant=0.05, encoder_resolution=0.0)
    sim = Simulator(octa, cfg)
    mid = 4                                               # tube 1, stop 1: no support edge
    k = sim.motor_ids.index(mid)
    q0 = sim.state.motor_positions[k]
    res = sim.step({mid: 0.5}, 0.02)
    assert res.accepted and res.saturated == (mid,)
    a = math.exp(-0.02 / 0.05)
    assert sim.state.motor_velocities[k] == pytest.approx(0.1 * (1 - a), rel=1e-12)
    assert sim.state.motor_positions[k] - q0 == pytest.approx(0.1 * 0.02 - 0.1 * 0.05 * (1 - a),
                                                              rel=1e-12)
    for _ in range(30):
        sim.step({mid: 0.5}, 0.02)
    assert sim.state.motor_velocities[k] == pytest.approx(0.1, rel=1e-4)


def test_sim_encoder_is_quantised(octa):
    sim = Simulator(octa, SimConfig(encoder_resolution=1e-3))
    for _ in range(7):
        sim.step({4: 0.0123, 7: -0.031}, 0.02)
    enc = sim.encoder_positions()
    np.testing.assert_allclose(enc / 1e-3, np.round(enc / 1e-3), atol=1e-9)
    assert np.all(np.abs(enc - sim.state.motor_positions) <= 0.5e-3 + 1e-12)


@pytest.mark.parametrize('cmd, match', [
    ({0: 0.1}, 'module 0 is passive'),
    ({99: 0.1}, 'unknown module 99'),
    ({4: float('nan')}, 'velocity of motor 4 is NaN'),
    ({4: float('inf')}, 'velocity of motor 4 is infinite'),
    ({4: 'fast'}, 'is not a number'),
    ({1.5: 0.1}, 'is not an integer'),
])
def test_sim_rejects_bad_commands(octa, cmd, match):
    sim = Simulator(octa)
    before = sim.state
    with pytest.raises(CommandError, match=match):
        sim.step(cmd, 0.02)
    assert sim.step_count == before.step
    np.testing.assert_array_equal(sim.state.x, before.x)


@pytest.mark.parametrize('dt', [0.0, -0.1, float('nan'), float('inf')])
def test_sim_rejects_bad_dt(octa, dt):
    with pytest.raises(ValueError, match='dt: must be a positive finite'):
        Simulator(octa).step({}, dt)


def test_lar_unknown_actuator():
    sim = Simulator(load_robot('octahedron_lar'))
    assert (sim.validate_command(12, 0.1) == "unknown actuator 12 (robot 'octahedron_lar' has "
                                             "edges 0..11)")
    assert sim.validate_command(11, 0.1) is None
