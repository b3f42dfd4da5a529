"""Which commands a module holds in a cycle (teleop expiry, feet, planner tasks, gait reference)."""
import numpy as np
import pytest

from roller_node.commands import CommandState
from roller_node.safety import (TASK_COM_VELOCITY, TASK_HOLD, TASK_NODE_POSITION, CommandRejected,
                                TaskData, validate_gait)

X = np.zeros((6, 3))


def _task(kind, target=-1, value=(0.0, 0.0, 0.0), stamp=0.0, duration=0.0, seq=1):
    return TaskData(kind, target, np.array(value, float), stamp, duration, seq)


def test_teleop_expires_and_is_only_for_own_vertex():
    c = CommandState(vertex=3, teleop_timeout=0.5, accel=0.0)
    c.set_teleop(np.array([0.05, 0.0, 0.0]), now=10.0, contact=False)
    a = c.active(10.4, X, contact=False)
    assert [(k.kind, k.vertex) for k in a.commands] == [('teleop', 3)]
    np.testing.assert_array_equal(a.commands[0].value, [0.05, 0.0, 0.0])
    assert c.active(10.6, X, contact=False).commands == []


def test_teleop_of_a_foot_rejected():
    c = CommandState(vertex=0)
    with pytest.raises(CommandRejected, match='vertex 0 is a foot'):
        c.set_teleop(np.array([0.05, 0.0, 0.0]), now=0.0, contact=True)
    c.set_teleop(np.zeros(3), now=0.0, contact=True)      # a zero command is harmless


def test_planner_tasks():
    c = CommandState(vertex=1, v_max=0.1, accel=0.0)
    c.set_task(_task(TASK_HOLD))
    assert c.active(1.0, X, False).hold_reason == 'planner hold (task sequence 1)'
    c.set_task(_task(TASK_COM_VELOCITY, value=(0.01, 0.0, 0.0), stamp=0.0, duration=2.0, seq=2))
    a = c.active(1.0, X, False)
    assert [(k.kind, k.vertex) for k in a.commands] == [('com', -1)] and a.hold_reason == ''
    assert c.active(2.5, X, False).commands == []         # expired
    # NODE_POSITION: velocity to reach the target by the end, capped at v_max
    c.set_task(_task(TASK_NODE_POSITION, target=4, value=(0.2, 0.0, 0.0), stamp=0.0, duration=4.0,
                     seq=3))
    v = c.active(2.0, X, False).commands[0].value
    np.testing.assert_allclose(v, [0.1, 0.0, 0.0])        # 0.2 m in the remaining 2 s
    c.set_task(_task(TASK_NODE_POSITION, target=4, value=(1.0, 0.0, 0.0), stamp=0.0, duration=4.0,
                     seq=4))
    np.testing.assert_allclose(np.linalg.norm(c.active(2.0, X, False).commands[0].value), 0.1)


def test_gait_reference_with_position_feedback():
    g = validate_gait('g', 1, 0.0, 2, 2, 2, [0, 0, 1, 0, 0, 1, 1, 1], [0.0, 2.0],
                      robot_dim=2, robot_n=2, last_sequence=None)
    c = CommandState(vertex=0, gait_gain=2.0, v_max=1.0)
    c.set_gait(g)
    x_hat = np.array([[0.0, 0.4], [1.0, 0.5]])
    a = c.active(1.0, x_hat, False)
    # x_ref(1) = [[0, .5], [1, .5]], dx_ref/dt = [0, .5]; x_dot_ref = dx + 2 (x_ref - x_hat)
    np.testing.assert_allclose(a.x_dot_ref, [[0.0, 0.7], [0.0, 0.5]])
    assert a.sources == ['gait g']
    # each vertex's reference speed is capped at v_max (direction kept)
    c = CommandState(vertex=0, gait_gain=2.0, v_max=0.6)
    c.set_gait(g)
    np.testing.assert_allclose(c.active(1.0, x_hat, False).x_dot_ref, [[0.0, 0.6], [0.0, 0.5]])


def test_gait_lag_is_the_centre_of_mass_distance_and_waiting_drops_the_schedule_velocity():
    """``gait_lag``: |c_ref - c_hat| of the horizontal centres of mass (the mean vertex), here
    in 2D without anchoring: x_ref(1) = [[0, .5], [1, .5]] against x_hat = [[0, .1], [1, .2]]
    -> c_ref - c_hat = (0, 0.35). Waiting for the robot, the reference is the position feedback
    alone; after the end or without a gait the lag is 0."""
    g = validate_gait('g', 1, 0.0, 2, 2, 2, [0, 0, 1, 0, 0, 1, 1, 1], [0.0, 2.0],
                      robot_dim=2, robot_n=2, last_sequence=None)
    c = CommandState(vertex=0, gait_gain=2.0, v_max=10.0)
    x_hat = np.array([[0.0, 0.1], [1.0, 0.2]])
    assert c.gait_lag(1.0, x_hat) == 0.0
    c.set_gait(g)
    assert c.gait_lag(1.0, x_hat) == pytest.approx(0.35, abs=1e-12)
    assert c.gait_lag(2.5, x_hat) == 0.0                   # finished
    moving = c.active(1.0, x_hat, False).x_dot_ref
    np.testing.assert_allclose(moving, [[0.0, 0.5 + 2 * 0.4], [0.0, 0.5 + 2 * 0.3]])
    c.wait_for_robot(True)
    np.testing.assert_allclose(c.active(1.0, x_hat, False).x_dot_ref, [[0.0, 0.8], [0.0, 0.6]])
    c.wait_for_robot(False)
    np.testing.assert_allclose(c.active(1.0, x_hat, False).x_dot_ref, moving)
    c.wait_for_robot(True)
    c.set_gait(g)                                          # a new schedule does not wait
    np.testing.assert_allclose(c.active(1.0, x_hat, False).x_dot_ref, moving)


def test_a_finished_schedule_counts_as_rolled_only_on_its_final_feet():
    """``gait_rolled``: the last knot has vertices 0, 1, 2 on the ground (z = 0); the
    estimate stands on them (within FOOT_TOL) or still has vertex 2 up."""
    from roller_node.commands import FOOT_TOL
    X0 = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.5], [0.3, 0.3, 1.0]], float)
    X1 = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0], [0.3, 0.3, 1.0]], float)
    g = validate_gait('g', 1, 0.0, 3, 4, 2, np.concatenate([X0.ravel(), X1.ravel()]),
                      [0.0, 2.0], robot_dim=3, robot_n=4, last_sequence=None)
    c = CommandState(vertex=0)
    assert c.gait_rolled(X0)                   # no gait
    c.set_gait(g)
    assert not c.gait_rolled(X0)               # vertex 2 still 0.5 m up
    up = X1.copy()
    up[2, 2] = 0.5 * FOOT_TOL
    assert c.gait_rolled(X1) and c.gait_rolled(up)
    up[2, 2] = 2.0 * FOOT_TOL
    assert not c.gait_rolled(up)


def test_gait_schedule_waits_while_the_collective_holds():
    g = validate_gait('g', 1, 0.0, 2, 2, 2, [0, 0, 1, 0, 0, 1, 1, 1], [0.0, 2.0],
                      robot_dim=2, robot_n=2, last_sequence=None)
    c = CommandState(vertex=0, gait_gain=0.0)
    c.set_gait(g)
    x_hat = np.zeros((2, 2))
    c.pause_gait(0.5)          # held for half a second: the reference at t=1.5 is that of t=1.0
    paused = c.active(1.5, x_hat, False)
    c2 = CommandState(vertex=0, gait_gain=0.0)
    c2.set_gait(g)
    np.testing.assert_allclose(paused.x_dot_ref, c2.active(1.0, x_hat, False).x_dot_ref)
    # past the (delayed) end the reference stands still; a new schedule restarts the delay
    assert np.any(c.active(2.4, x_hat, False).x_dot_ref)      # delayed t = 1.9: still moving
    assert not np.any(c.active(2.6, x_hat, False).x_dot_ref)
    # finished (the node keeps the centre of mass over the feet then) on the delayed clock only
    assert not c.gait_finished(2.4) and c.gait_finished(2.5) and c2.gait_finished(2.0)
    assert not CommandState(vertex=0).gait_finished(10.0)        # no schedule
    c.set_gait(g)
    assert c.gait_delay == 0.0


def test_teleop_ramps_up_and_down_with_the_acceleration_limit():
    c = CommandState(vertex=3, teleop_timeout=0.5, accel=0.05)
    vals = []
    for k in range(30):                       # 10 Hz cycles; teleop sent for the first 1.5 s
        t = 0.1 * k
        if t < 1.5:
            c.set_teleop(np.array([0.05, 0.0, 0.0]), now=t, contact=False)
        a = c.active(t, X, contact=False)
        vals.append(a.commands[0].value[0] if a.commands else None)
    assert vals[0] == 0.0                              # first cycle: ramp starts at 0
    np.testing.assert_allclose(vals[1:10], 0.005 * np.arange(1, 10))   # 0.05 m/s^2 * 0.1 s
    assert vals[10:15] == pytest.approx([0.05] * 5)
    # after the timeout (t > 1.9) it ramps down to 0, then the constraint is dropped
    down = [v for v in vals[20:] if v is not None]
    assert down and all(np.diff(down) < 0) and vals[-1] is None


def test_task_ramp_is_deterministic_from_the_stamp():
    a, b = CommandState(vertex=1, accel=0.05), CommandState(vertex=4, accel=0.05)
    t = _task(TASK_COM_VELOCITY, value=(0.03, 0.0, 0.0), stamp=2.0, seq=1)
    a.set_task(t)
    b.set_task(t)
    b.set_task(_task(TASK_COM_VELOCITY, value=(0.03, 0.0, 0.0), stamp=2.5, seq=2))   # repeated
    va = a.active(2.3, X, False).commands[0].value
    vb = b.active(2.3, X, False).commands[0].value
    np.testing.assert_allclose(va, [0.015, 0.0, 0.0])   # 0.05 m/s^2 * 0.3 s
    np.testing.assert_allclose(vb, va)
    np.testing.assert_allclose(a.active(9.0, X, False).commands[0].value, [0.03, 0.0, 0.0])


def test_task_ramp_survives_steering_but_restarts_for_a_new_series():
    c = CommandState(vertex=1, accel=0.05)
    c.set_task(_task(TASK_COM_VELOCITY, value=(0.03, 0.0, 0.0), stamp=0.0, duration=1.0, seq=1))
    c.set_task(_task(TASK_COM_VELOCITY, value=(0.0, 0.03, 0.0), stamp=0.5, duration=1.0, seq=2))
    # 0.05*0.6 >= 0.03
    np.testing.assert_allclose(c.active(0.6, X, False).commands[0].value, [0.0, 0.03, 0.0])
    # prev expired
    c.set_task(_task(TASK_COM_VELOCITY, value=(0.03, 0.0, 0.0), stamp=5.0, duration=1.0, seq=3))
    np.testing.assert_allclose(c.active(5.2, X, False).commands[0].value, [0.01, 0.0, 0.0])


def test_the_gait_clock_is_set_back_to_the_slowest_module_of_the_collective():
    """``gait_sync`` is ``[seq, -seq, -s]``; flooded by the maximum it carries the largest and
    smallest sequence and the slowest clock. Every module on this schedule: the clock goes back
    to the slowest (never forward); another sequence somewhere: unchanged."""
    g = validate_gait('g', 3, 1.0, 2, 2, 2, [0, 0, 1, 0, 0, 1, 1, 1], [0.0, 2.0],
                      robot_dim=2, robot_n=2, last_sequence=None)
    a, b = CommandState(vertex=0), CommandState(vertex=1)
    assert a.gait_sync(2.0) is None
    a.set_gait(g)
    b.set_gait(g)
    b.pause_gait(0.3)                              # b held 0.3 s more: its clock is behind
    np.testing.assert_allclose(a.gait_sync(2.0), [3.0, -3.0, -1.0])
    flooded = np.maximum(a.gait_sync(2.0), b.gait_sync(2.0))
    a.sync_gait_clock(flooded, 2.0)
    b.sync_gait_clock(flooded, 2.0)
    assert a.gait_delay == pytest.approx(0.3) and b.gait_delay == pytest.approx(0.3)
    other = np.array([4.0, -3.0, -0.2])            # one module on sequence 4 already
    a.sync_gait_clock(other, 2.0)
    assert a.gait_delay == pytest.approx(0.3)
