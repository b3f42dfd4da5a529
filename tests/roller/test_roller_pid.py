"""PID semantics: saturation, conditional-integration anti-windup, derivative on measurement,
feed-forward. Checked against closed forms and a simulated first-order plant."""
import math

import numpy as np
import pytest

from roller_node.pid import Pid, PidGains


def test_pure_proportional_and_feed_forward_closed_form():
    pid = Pid(PidGains(kp=3.0, ki=0.0, kd=0.0, u_max=10.0))
    out = pid.update(s_ref=1.0, s=0.75, dt=0.1, s_dot_ff=0.2)
    assert out.p == pytest.approx(0.75)
    assert out.ff == pytest.approx(0.2)
    assert out.u == pytest.approx(0.2 + 3.0 * 0.25)
    assert not out.saturated


def test_feed_forward_alone_tracks_a_ramp_with_zero_error():
    # s_ref = v t, plant s_dot = u exactly: with the feed-forward the error stays 0, so u = v.
    v, dt = 0.05, 0.02
    pid = Pid(PidGains(kp=2.0, ki=1.0, kd=0.0, u_max=1.0))
    s = 0.0
    for k in range(200):
        out = pid.update(s_ref=v * k * dt, s=s, dt=dt, s_dot_ff=v)
        assert out.u == pytest.approx(v, abs=1e-12)
        s += out.u * dt


def test_integral_closed_form_when_unsaturated():
    pid = Pid(PidGains(kp=0.0, ki=2.0, kd=0.0, u_max=10.0))
    for _ in range(5):
        out = pid.update(s_ref=1.0, s=0.5, dt=0.1)
    # I = 5 * 0.5 * 0.1 = 0.25, u = Ki I = 0.5
    assert pid.integral == pytest.approx(0.25)
    assert out.u == pytest.approx(0.5)
    assert out.integrating


def test_output_saturation_both_signs():
    pid = Pid(PidGains(kp=100.0, ki=0.0, kd=0.0, u_max=0.1))
    out = pid.update(s_ref=1.0, s=0.0, dt=0.1)
    assert out.u == pytest.approx(0.1) and out.saturated and out.u_unsat == pytest.approx(100.0)
    out = pid.update(s_ref=-1.0, s=0.0, dt=0.1)
    assert out.u == pytest.approx(-0.1) and out.saturated


def test_conditional_integration_stops_windup_while_saturated():
    gains = PidGains(kp=1.0, ki=1.0, kd=0.0, u_max=0.1)
    pid = Pid(gains)
    # large persistent error: output saturated, integral must not grow
    for _ in range(100):
        out = pid.update(s_ref=5.0, s=0.0, dt=0.1)
        assert out.saturated
        assert not out.integrating
    assert pid.integral == 0.0


def test_conditional_integration_rule_exact():
    g = PidGains(kp=1.0, ki=1.0, kd=0.0, u_max=0.1)
    # saturated high with positive error: blocked
    pid = Pid(g)
    out = pid.update(s_ref=1.0, s=0.0, dt=0.1)
    assert out.saturated and not out.integrating and pid.integral == 0.0
    # saturated high (large feed-forward) but negative error: integral unwinds (accumulates e dt)
    pid = Pid(g)
    out = pid.update(s_ref=0.0, s=0.05, dt=0.1, s_dot_ff=1.0)
    assert out.saturated and out.integrating
    assert pid.integral == pytest.approx(-0.005)
    # saturated low with negative error: blocked
    pid = Pid(g)
    out = pid.update(s_ref=-1.0, s=0.0, dt=0.1)
    assert out.saturated and not out.integrating and pid.integral == 0.0


def test_integral_is_capped_to_u_max_over_ki():
    g = PidGains(kp=0.0, ki=1.0, kd=0.0, u_max=0.1)
    pid = Pid(g)
    # feed-forward -0.1 keeps the output inside while the error integrates
    for _ in range(1000):
        pid.update(s_ref=1.0, s=0.0, dt=0.1, s_dot_ff=-0.1)
    assert abs(g.ki * pid.integral) <= g.u_max + 1e-15


def test_anti_windup_reduces_overshoot_against_naive_integrator():
    """First-order motor (lag 0.1 s, limit 0.1 m/s) tracking a 0.5 m step: with conditional
    integration the overshoot is smaller than with an unconditional integrator (closed loop)."""
    g = PidGains(kp=2.0, ki=2.0, kd=0.0, u_max=0.1)

    def run(conditional: bool) -> float:
        pid = Pid(g)
        s, v, dt, peak, integral = 0.0, 0.0, 0.01, 0.0, 0.0
        for _ in range(3000):
            if conditional:
                u = pid.update(1.0 * 0.5, s, dt).u
            else:
                e = 0.5 - s
                integral += e * dt
                u = float(np.clip(g.kp * e + g.ki * integral, -g.u_max, g.u_max))
            v += (u - v) * dt / 0.1
            s += v * dt
            peak = max(peak, s)
        return peak - 0.5

    over_cond, over_naive = run(True), run(False)
    assert over_cond < 0.02          # measured 0.0106 m
    assert over_naive > 10 * over_cond  # measured 0.42 m


def test_derivative_on_measurement_no_kick_on_setpoint_step():
    pid = Pid(PidGains(kp=0.0, ki=0.0, kd=1.0, u_max=10.0))
    pid.update(s_ref=0.0, s=0.0, dt=0.1)
    out = pid.update(s_ref=5.0, s=0.0, dt=0.1)   # reference jumps, measurement does not
    assert out.d == 0.0
    out = pid.update(s_ref=5.0, s=0.1, dt=0.1)   # measurement moves at 1 m/s
    assert out.d == pytest.approx(-1.0)


def test_derivative_filter_first_order_closed_form():
    tau, dt = 0.2, 0.05
    pid = Pid(PidGains(kp=0.0, ki=0.0, kd=1.0, u_max=10.0, tau_d=tau))
    pid.update(0.0, 0.0, dt)
    # measurement ramps at 1 m/s: filtered derivative d_k = 1 - (1 - a)^k, a = dt/(tau+dt)
    a = dt / (tau + dt)
    for k in range(1, 20):
        out = pid.update(0.0, k * dt * 1.0, dt)
        assert -out.d == pytest.approx(1.0 - (1.0 - a) ** k, rel=1e-12)


def test_first_update_and_reset_have_no_derivative():
    pid = Pid(PidGains(kp=0.0, ki=1.0, kd=1.0, u_max=10.0))
    assert pid.update(0.0, 3.0, 0.1).d == 0.0
    pid.update(1.0, 3.5, 0.1)
    pid.reset()
    assert pid.integral == 0.0
    assert pid.update(0.0, 7.0, 0.1).d == 0.0


@pytest.mark.parametrize('kw,match', [
    (dict(kp=-1.0), 'kp: must not be negative'),
    (dict(u_max=0.0), 'u_max: must be positive'),
    (dict(ki=math.nan), 'ki: must be a finite number'),
    (dict(tau_d=math.inf), 'tau_d: must be a finite number'),
])
def test_bad_gains_rejected(kw, match):
    with pytest.raises(ValueError, match=match):
        PidGains(**kw)


@pytest.mark.parametrize('args,match', [
    ((math.nan, 0.0, 0.1), 's_ref is not finite'),
    ((0.0, math.inf, 0.1), 's is not finite'),
    ((0.0, 0.0, 0.0), 'dt must be positive'),
    ((0.0, 0.0, -1.0), 'dt must be positive'),
])
def test_bad_update_inputs_rejected(args, match):
    with pytest.raises(ValueError, match=match):
        Pid().update(*args)


def test_bad_feed_forward_rejected():
    with pytest.raises(ValueError, match='s_dot_ff is not finite'):
        Pid().update(0.0, 0.0, 0.1, s_dot_ff=math.nan)
