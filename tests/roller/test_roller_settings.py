"""roller_node.settings, roller_node.motor_drive and roller_node.command_intake: the pure pieces of
the node's cycle, checked against the parameter table, closed forms and the rules they state."""
import numpy as np
import pytest

from truss_kinematics.model import load_robot

from roller_node.command_intake import CommandIntake
from roller_node.commands import CommandState
from roller_node.motor_drive import MotorDrive
from roller_node.pid import PidGains
from roller_node.replay import node_parameters
from roller_node.safety import TASK_COM_VELOCITY, CommandRejected
from roller_node.settings import ControlModes, agent_settings, base_control


def test_agent_settings_follow_the_parameters():
    p = node_parameters({'est_iterations': 7, 'ctrl_alpha_p': 2.0, 'max_speed': 0.2,
                         'speed_margin': 0.5, 'barrier_gamma': 3.0, 'safety_filter': False})
    s = agent_settings(p)
    assert (s.est_iterations, s.ctrl.alpha_p, s.filter_gamma, s.safety_filter) == \
        (7, 2.0, 3.0, False)
    assert s.speed_limit == pytest.approx(0.1)
    assert s.control == base_control(p)
    assert (s.control.gamma, s.control.support) == (3.0, False)


def test_the_four_modes_and_when_each_is_picked():
    p = node_parameters({'w_edge': 1.0, 'w_edge_tracking': 0.01})
    m = ControlModes.from_params(p)
    assert (m.normal.support, m.normal.w_edge) == (True, 1.0)
    assert (m.tipping.support, m.tipping.w_edge) == (False, 1.0)
    assert (m.tracking.support, m.tracking.support_follows_reference, m.tracking.w_edge) == \
        (True, True, 0.01)
    assert (m.holding.support, m.holding.support_follows_reference, m.holding.w_edge) == \
        (True, False, 0.01)
    table = {(False, False, False): m.normal, (False, False, True): m.tipping,
             (True, False, False): m.tracking, (True, False, True): m.tracking,
             (True, True, False): m.holding, (True, True, True): m.holding}
    for (ref, done, tip), want in table.items():
        assert m.select(reference=ref, finished=done, tipping_task=tip) is want


def test_slowed_lowers_the_barrier_rate_once_per_mode_and_rate():
    m = ControlModes.from_params(node_parameters({'barrier_gamma': 2.0}))
    assert m.slowed(m.normal, [0.1, 0.1]) is m.normal          # gamma dT = 0.2: unchanged
    slow = m.slowed(m.normal, [0.1, 0.5])
    assert slow.gamma < 2.0 and slow.support and slow is m.slowed(m.normal, [0.5])
    assert m.slowed(m.tracking, [0.5]).w_edge == m.tracking.w_edge


def test_motor_drive_integrates_the_reference_and_restarts_at_the_encoder():
    drive = MotorDrive(PidGains(kp=2.0, ki=0.0, u_max=1.0))
    drive.advance(0.1, 0.5)
    assert drive.s_ref is None                                 # stopped: nothing to advance
    assert drive.command(s=1.0, s_dot=0.1, dt=0.1) == pytest.approx(0.1)   # starts at s
    drive.advance(0.1, 0.5)                                    # s_ref = 1.05
    assert drive.command(s=1.02, s_dot=0.1, dt=0.1) == pytest.approx(0.1 + 2.0 * 0.03)
    drive.stop()
    assert drive.s_ref is None
    assert drive.command(s=3.0, s_dot=-0.05, dt=0.1) == pytest.approx(-0.05)


def test_motor_drive_with_zero_gains_commands_the_agreed_rate():
    drive = MotorDrive(PidGains(kp=0.0, ki=0.0, u_max=0.1))
    drive.command(0.0, 0.05, 0.1)
    for k in range(20):                 # the motor lags: the reference runs ahead
        drive.advance(0.05, 0.1)
        assert drive.command(0.001 * k, 0.05, 0.1) == 0.05
    with pytest.raises(ValueError, match='s_dot_ff is not finite'):
        drive.command(0.0, float('nan'), 0.1)


def _intake(vertex=0):
    robot = load_robot('octahedron')
    state = CommandState(vertex=vertex, v_max=0.1, accel=0.0)
    return robot, state, CommandIntake(robot, state, v_max=0.1, max_age=1.0,
                                       cmd_vel_topic='/module_0/cmd_vel')


def _task_fields(seq, value=(0.01, 0.0, 0.0), stamp=10.0):
    return dict(kind=TASK_COM_VELOCITY, target=-1, value=list(value), stamp=stamp, duration=0.0,
                sequence=seq)


def test_intake_takes_tasks_in_sequence_and_says_when_one_changed():
    _, state, intake = _intake()
    assert intake.take_task(_task_fields(1), now=10.0, allow_tip=True)
    assert intake.task_allow_tip and intake.last_task_seq == 1
    assert not intake.take_task(_task_fields(2), now=10.1)       # the same velocity again
    assert not intake.task_allow_tip
    assert intake.take_task(_task_fields(3, value=(0.02, 0.0, 0.0)), now=10.2)
    with pytest.raises(CommandRejected, match=r'sequence: 3 is not newer'):
        intake.take_task(_task_fields(3, value=(0.05, 0.0, 0.0)), now=10.3)
    with pytest.raises(CommandRejected, match=r'/planner/task: stale'):
        intake.take_task(_task_fields(4, stamp=5.0), now=10.3)
    assert state.task.sequence == 3 and intake.last_task_seq == 3   # nothing taken from those
    np.testing.assert_array_equal(state.task.value, [0.02, 0.0, 0.0])


def test_intake_takes_gait_schedules_in_sequence():
    robot, state, intake = _intake()
    conf = np.concatenate([robot.x0.ravel(), robot.x0.ravel()]).tolist()
    fields = dict(name='g', sequence=4, start=0.0, dim=3, n_vertices=robot.n, n_knots=2,
                  configurations=conf, times=[0.0, 1.0])
    assert intake.take_gait(fields).sequence == 4 and state.gait.sequence == 4
    with pytest.raises(CommandRejected, match='not newer'):
        intake.take_gait(fields)
    with pytest.raises(CommandRejected, match='n_vertices'):
        intake.take_gait(dict(fields, sequence=5, n_vertices=robot.n + 1))
    assert state.gait.sequence == 4


def test_intake_teleop_checks_the_velocity_and_the_foot():
    _, state, intake = _intake(vertex=0)
    v = intake.take_teleop([0.05, 0.0, 0.0], [0.0, 0.0, 0.0], now=1.0, contact=False)
    np.testing.assert_array_equal(v, [0.05, 0.0, 0.0])
    np.testing.assert_array_equal(state.teleop, v)
    with pytest.raises(CommandRejected, match=r'/module_0/cmd_vel'):
        intake.take_teleop([5.0, 0.0, 0.0], [0.0, 0.0, 0.0], now=1.1, contact=False)
    with pytest.raises(CommandRejected, match='is a foot'):
        intake.take_teleop([0.01, 0.0, 0.0], [0.0, 0.0, 0.0], now=1.2, contact=True)
    np.testing.assert_array_equal(state.teleop, [0.05, 0.0, 0.0])
