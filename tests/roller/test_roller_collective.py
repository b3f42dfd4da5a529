"""Launch-free integration tests: truss_sim + one roller_node process per module (child processes
started with truss_bringup.bringup.Collective from the installed executables)."""
import os
import time

import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

rclpy = pytest.importorskip('rclpy')

from conftest import KILL_STALL, child_env  # noqa: E402
from roller_testkit import LiveCollective  # noqa: E402

# sim seconds per wall second: the machine has 2 shared cores; the collective needs wall time per
# control cycle, so the tests run the simulator slower than real time (override: ROLLER_TEST_RTF)
RTF = float(os.environ.get('ROLLER_TEST_RTF', '0.4'))


def _no_survivors(live):
    for name, p in live.col.procs.items():
        assert p.poll() is not None, f'{name} survived'


def _violations(robot, states):
    from truss_kinematics.constraints import violations
    out = []
    for st in states:
        out += violations(robot, st[2], tol=1e-9)
    return out


def test_teleop_one_vertex_whole_collective_obeys(tmp_path):
    """Teleop vertex 3 at 0.05 m/s +x for 5 s of sim time through module 3 only (its passive
    module). Stated tolerance: over the second half of the window the vertex moves at
    0.05 +- 0.015 m/s in x; after 5 s its x displacement is 0.25 m - 0.08/+0.02 m (the modules
    ramp the command up at 0.05 m/s^2, i.e. 0.025 m behind an ideal step, plus one control cycle
    of latency); lateral drift below 0.02 m; feet within 2 mm; tube lengths within 1e-6 m; no
    feasibility limit violated; only module 3 ever receives a teleop message."""
    from geometry_msgs.msg import Twist
    with LiveCollective('octahedron', tmp_path / 'run', child_env(), rtf=RTF) as live:
        robot = live.robot
        live.wait_running()
        pub = live.teleop_publisher(3)
        live.spin(1.0)
        # bad commands first: NaN and too fast are rejected with a logged reason, nothing moves
        xb = live.record.state[-1][2].copy()
        bad = Twist()
        bad.linear.x = float('nan')
        fast = Twist()
        fast.linear.x = 0.5
        for _ in range(10):
            pub.publish(bad)
            pub.publish(fast)
            live.spin(0.1)
        live.spin(1.0)
        log3 = (live.col.run_dir / 'module_3.log').read_text()
        assert 'linear: component 0 is not finite' in log3 and 'exceeds the limit' in log3
        assert np.abs(live.record.state[-1][2] - xb).max() < 1e-3
        n_state0 = len(live.record.state)
        t0, x0 = live.t_sim, live.record.state[-1][2].copy()
        msg = Twist()
        msg.linear.x = 0.05
        while live.t_sim - t0 < 5.0:
            pub.publish(msg)
            live.spin(0.05)
        pub.publish(Twist())
        live.spin(1.0)
        states = live.record.state[n_state0:]
        x1 = min(states, key=lambda s: abs(s[1] - (t0 + 5.0)))[2]
        d = x1 - x0
        mid = [s for s in states if t0 + 2.5 <= s[1] <= t0 + 5.0]
        v = (mid[-1][2][3, 0] - mid[0][2][3, 0]) / (mid[-1][1] - mid[0][1])
        feet = list(robot.support)
        foot_drift = max(np.abs(s[2][feet] - x0[feet]).max() for s in states)
        tubes = np.array([t.length for t in robot.tubes])
        tube_err = max(np.abs(s[4] - tubes).max() for s in states)
        print(f'teleop: vertex 3 displacement {d[3]} m, velocity in the second half {v:.4f} m/s, '
              f'foot drift {foot_drift:.2e} m, tube length error {tube_err:.1e} m')
        assert abs(v - 0.05) < 0.015, v
        assert 0.17 < d[3, 0] < 0.27, d[3]
        assert np.all(np.abs(d[3, 1:]) < 0.02), d[3]
        assert foot_drift < 2e-3
        assert tube_err < 1e-6
        assert _violations(robot, states) == []
        # only module 3 got the command: on the topics and in the module logs
        assert {i for _, i in live.record.cmd_vel} == {3}
        logs = {i: (live.col.run_dir / f'module_{i}.log').read_text()
                for i in range(robot.n_modules)}
        assert [i for i, t in logs.items() if 'teleop command received' in t] == [3]
        # passive modules (3 among them, the one teleoperated) never command a motor
        assert {m[1] for m in live.record.motor} <= set(robot.active_modules)
        # other modules moved: vertices 4 and 5 follow (the collective obeys)
        assert np.abs(d[4]).max() > 0.02 and np.abs(d[5]).max() > 0.02
    _no_survivors(live)


def test_com_velocity_moves_com_until_tip(tmp_path):
    """Broadcast COM_VELOCITY 0.03 m/s towards the midpoint of support edge 0-1, with
    ``allow_tip`` (as the greedy planner's steps): the centre of mass moves at that velocity (each
    component within 30 % + 0.003 m/s, fitted over the motion before the tip, after a 2 s
    transient) until the robot tips over that edge. (Without ``allow_tip`` it stops over the
    edge: tests/roller/test_roller_stability.py.)"""
    from truss_msgs.msg import TaskCommand
    from truss_util import qos, topics
    from roller_node.conversions import sec_to_time
    with LiveCollective('octahedron', tmp_path / 'run', child_env(), rtf=RTF) as live:
        live.wait_running()
        pub = live.planner.create_publisher(TaskCommand, topics.PLANNER_TASK, qos.QOS_COMMAND)
        live.spin(1.0)
        n0 = len(live.record.state)
        tips0 = live.record.state[-1][7]
        t0 = live.t_sim
        seq = 0
        last = -10.0
        v_cmd = 0.03 * np.array([np.cos(np.pi / 6), -np.sin(np.pi / 6)])   # normal of edge 0-1
        while live.record.state[-1][7] == tips0 and live.t_sim - t0 < 40.0:
            if time.monotonic() - last > 1.0:
                seq += 1
                m = TaskCommand()
                m.header.stamp = sec_to_time(live.t_sim)
                m.sequence = seq
                m.kind = TaskCommand.KIND_COM_VELOCITY
                m.target = -1
                m.value.x, m.value.y = v_cmd[0], v_cmd[1]
                m.allow_tip = True
                pub.publish(m)
                last = time.monotonic()
            live.spin(0.05)
        states = live.record.state[n0:]
        assert states[-1][7] > tips0, 'no tip within 40 s of sim time'
        pre = [s for s in states if s[7] == tips0]
        t = np.array([s[1] for s in pre])
        com = np.array([s[6] for s in pre])
        moving = t > t[0] + 2.0                      # skip the consensus transient
        vx = np.polyfit(t[moving], com[moving, 0], 1)[0]
        vy = np.polyfit(t[moving], com[moving, 1], 1)[0]
        assert abs(vx - v_cmd[0]) < 0.3 * abs(v_cmd[0]) + 0.003, (vx, v_cmd)
        assert abs(vy - v_cmd[1]) < 0.3 * abs(v_cmd[1]) + 0.003, (vy, v_cmd)
        # it tipped over the commanded edge: vertices 0 and 1 stay on the ground
        assert {0, 1} <= set(states[-1][5])
        print(f'com: commanded {v_cmd} m/s, fitted ({vx:.4f}, {vy:.4f}) m/s before the tip at '
              f't = {t[-1] - t0:.1f} s')
    _no_survivors(live)


def test_com_velocity_on_the_dynamic_backend_tips_by_itself(tmp_path):
    """The same COM_VELOCITY command (0.03 m/s towards edge 0-1, ``allow_tip``) with the
    simulator on MuJoCo (``physics:=mujoco``): the collective, unchanged, moves the centre of
    mass at that velocity (each component within 30 % + 0.003 m/s, as on the quasistatic core)
    until gravity tips the robot over edge 0-1; every tube keeps its length within 1 mm (the
    members' compliance) and no feasibility limit is violated on the true state before the
    tip."""
    from truss_msgs.msg import TaskCommand
    from truss_util import qos, topics
    from roller_node.conversions import sec_to_time
    pytest.importorskip('mujoco')
    with LiveCollective('octahedron', tmp_path / 'run', child_env(), rtf=RTF,
                        sim_params={'physics': 'mujoco'}) as live:
        robot = live.robot
        live.wait_running()
        assert 'physics mujoco' in (live.col.run_dir / 'truss_sim.log').read_text()
        pub = live.planner.create_publisher(TaskCommand, topics.PLANNER_TASK, qos.QOS_COMMAND)
        live.spin(1.0)
        n0 = len(live.record.state)
        tips0 = live.record.state[-1][7]
        t0 = live.t_sim
        seq = 0
        last = -10.0
        v_cmd = 0.03 * np.array([np.cos(np.pi / 6), -np.sin(np.pi / 6)])   # normal of edge 0-1
        while live.record.state[-1][7] == tips0 and live.t_sim - t0 < 40.0:
            if time.monotonic() - last > 1.0:
                seq += 1
                m = TaskCommand()
                m.header.stamp = sec_to_time(live.t_sim)
                m.sequence = seq
                m.kind = TaskCommand.KIND_COM_VELOCITY
                m.target = -1
                m.value.x, m.value.y = v_cmd[0], v_cmd[1]
                m.allow_tip = True
                pub.publish(m)
                last = time.monotonic()
            live.spin(0.05)
        states = live.record.state[n0:]
        assert states[-1][7] > tips0, 'no tip within 40 s of sim time'
        pre = [s for s in states if s[7] == tips0]
        t = np.array([s[1] for s in pre])
        com = np.array([s[6] for s in pre])
        moving = t > t[0] + 2.0
        vx = np.polyfit(t[moving], com[moving, 0], 1)[0]
        vy = np.polyfit(t[moving], com[moving, 1], 1)[0]
        assert abs(vx - v_cmd[0]) < 0.3 * abs(v_cmd[0]) + 0.003, (vx, v_cmd)
        assert abs(vy - v_cmd[1]) < 0.3 * abs(v_cmd[1]) + 0.003, (vy, v_cmd)
        assert {0, 1} <= set(states[-1][5])
        tubes = np.array([tb.length for tb in robot.tubes])
        tube_err = max(np.abs(s[4] - tubes).max() for s in states)
        assert tube_err < 1e-3
        # compliant contact: a foot may dip into the soft ground by up to the analysis's
        # dynamic tolerance (truss_bringup.analysis.summary.DYNAMIC_TOLERANCES); every other
        # limit as on the quasistatic backend
        from truss_bringup.analysis.summary import DYNAMIC_TOLERANCES
        dip = DYNAMIC_TOLERANCES['ground']
        assert [v for v in _violations(robot, pre)
                if not (v['constraint'] == 'ground' and v['value'] >= -dip)] == []
        print(f'mujoco com: commanded {v_cmd} m/s, fitted ({vx:.4f}, {vy:.4f}) m/s before the '
              f'tip at t = {t[-1] - t0:.1f} s, tube length error {tube_err * 1e3:.2f} mm')
    _no_survivors(live)


# A neighbour's report of a killed module, wall time from the kill: the neighbour timeout (0.5 s,
# roller_node's default) and up to one cycle period at this RTF (0.1 s / 0.4), plus the allowance
# for the middleware stall after a SIGKILL (conftest.KILL_STALL). The wall budget only catches a
# collective that never notices; the sim-time budget below is the real check.
DETECTION_BUDGET = 0.5 + 0.1 / RTF + KILL_STALL
# The same in sim time, which stops with such a stall: the timeout and one cycle, with 0.7 s of
# sim time for the observer's view of the simulator, whose states it received late in a burst once)
SIM_DETECTION_BUDGET = 0.5 * RTF + 0.1 + 0.7


def test_killed_module_neighbours_detect_and_collective_holds(tmp_path):
    """SIGKILL module 4 while the collective moves (teleop on module 3): its neighbours report
    'silent neighbour module_4' within SIM_DETECTION_BUDGET of sim time, every module holds,
    and no motor command after that is non-zero; the true shape stops changing."""
    from geometry_msgs.msg import Twist
    timeout = 0.5      # truss_sim command_timeout [sim s]: the dead module's motor stops after it
    with LiveCollective('octahedron', tmp_path / 'run', child_env(), rtf=RTF,
                        sim_params={'command_timeout': timeout}) as live:
        robot = live.robot
        live.wait_running()
        pub = live.teleop_publisher(3)
        msg = Twist()
        msg.linear.x = 0.05
        t_end = time.monotonic() + 4.0
        while time.monotonic() < t_end:
            pub.publish(msg)
            live.spin(0.05)
        assert any(abs(m[3]) > 1e-4 for m in live.record.motor), 'collective was not moving'
        dead = 4
        live.col.kill(f'module_{dead}')
        t_kill = time.monotonic()
        t_end = t_kill + DETECTION_BUDGET + timeout / live.rtf
        while time.monotonic() < t_end:
            pub.publish(msg)
            live.spin(0.05)
        assert live.col.poll() == {f'module_{dead}': -9}
        rec = live.record
        nbrs = robot.module_neighbours(dead)
        first = {}
        for j in nbrs:
            hits = [s[0] for s in rec.status if s[1] == j and s[0] > t_kill and s[3] == 1
                    and f'module_{dead}' in s[4]]
            assert hits, f'module_{j} never reported module_{dead}'
            seen = [(round(s[0] - t_kill, 3), s[2], s[3], s[4]) for s in rec.status
                    if s[1] == j and t_kill - 0.3 < s[0] <= hits[0]]
            sim = [(round(s[0] - t_kill, 3), round(s[1], 3)) for s in rec.state
                   if t_kill - 0.3 < s[0] < hits[0]]          # (wall, sim time) of the sim's steps
            # in sim time (the simulated world's progress between the kill and the report, as
            # far as this observer has heard of it): the middleware stall below stops the
            # simulator too, so the robot cannot move on meanwhile
            sim_kill = max((s[1] for s in rec.state if s[0] <= t_kill), default=0.0)
            sim_hit = max((s[1] for s in rec.state if s[0] <= hits[0]), default=0.0)
            assert sim_hit - sim_kill < SIM_DETECTION_BUDGET, (j, sim_hit - sim_kill, seen, sim)
            assert hits[0] - t_kill < DETECTION_BUDGET, (j, hits[0] - t_kill, seen, sim)
            first[j] = hits[0] - t_kill
        # every surviving module holds; the time by which all did
        t_all = 0.0
        for j in range(robot.n_modules):
            if j == dead:
                continue
            h = [s[0] for s in rec.status if s[1] == j and s[0] > t_kill and s[3] == 1]
            assert h, f'module_{j} never held'
            t_all = max(t_all, h[0])
            assert all(s[3] == 1 for s in rec.status if s[1] == j and s[0] > h[0])
        assert t_all - t_kill < DETECTION_BUDGET + 0.5
        after = [m for m in rec.motor if m[0] > t_all]
        assert after and all(m[3] == 0.0 and m[4] for m in after)
        # the shape stops once the dead module's last command went stale in the simulator
        late = [s for s in rec.state if s[0] > t_all + timeout / live.rtf + 0.5]
        assert len(late) > 5
        assert np.abs(late[-1][2] - late[0][2]).max() < 1e-4
        print(f'kill: first neighbour detection {min(first.values()):.2f} s, all held after '
              f'{t_all - t_kill:.2f} s (wall)')
    _no_survivors(live)


def test_single_tube_lengthening_an_edge_makes_intermediate_modules_roll(tmp_path):
    """Fig. 3.8E on the 2D single-tube robot: a gait schedule lengthens tube edge 1 (vertices 1-2)
    by 0.08 m and shortens tube edge 7 (3-5) by the same, every other edge constant. Material must
    pass through the tube: the modules at stops 3..6, whose own two edges do not change length,
    roll by about the same 0.08 m; the modules outside stops 2..7 do not roll."""
    from truss_msgs.msg import GaitSchedule
    from truss_util import qos, topics
    from truss_sim.core import SimConfig, Simulator
    from truss_kinematics.model import load_robot
    from roller_node.conversions import sec_to_time
    robot = load_robot('single_tube_2d')
    # target shape from the simulator core: modules at stops 2..7 roll 0.08 m
    d, T = 0.08, 10.0
    sim = Simulator(robot, SimConfig(motor_time_constant=0.0, encoder_resolution=0.0,
                                     relative_position_noise=0.0, support_mode='sliding'))
    rolling = [m.id for m in robot.modules if 2 <= m.stop <= 7]
    for _ in range(100):
        r = sim.step({i: d / T for i in rolling}, T / 100)
        assert r.accepted, r.reason
    x_target = sim.state.x
    L0 = np.linalg.norm(robot.x0[robot.edges[:, 0]] - robot.x0[robot.edges[:, 1]], axis=1)
    L1 = np.linalg.norm(x_target[robot.edges[:, 0]] - x_target[robot.edges[:, 1]], axis=1)
    tube = robot.tubes[0]
    e_long, e_short = tube.edge_ids[1], tube.edge_ids[7]
    assert L1[e_long] - L0[e_long] == pytest.approx(d, abs=1e-6)
    assert L1[e_short] - L0[e_short] == pytest.approx(-d, abs=1e-6)
    with LiveCollective('single_tube_2d', tmp_path / 'run', child_env(), rtf=RTF) as live:
        live.wait_running()
        pub = live.planner.create_publisher(GaitSchedule, topics.PLANNER_GAIT, qos.QOS_EVENTS)
        s0 = live.record.state[-1][3].copy()
        t_start = live.t_sim + 1.0
        g = GaitSchedule()
        g.header.stamp = sec_to_time(t_start)
        g.header.frame_id = 'world'
        g.name = 'lengthen_edge_1'
        g.sequence = 1
        g.dim, g.n_vertices, g.n_knots = 2, robot.n, 2
        g.configurations = np.concatenate([robot.x0.reshape(-1), x_target.reshape(-1)]).tolist()
        g.times = [0.0, T]
        g.support_size = 2
        g.support = [0, 1, 0, 1]
        pub.publish(g)
        live.spin(600.0, until=lambda: live.t_sim > t_start + T + 4.0)
        st = live.record.state[-1]
        ds = st[3] - s0
        x = st[2]
        L = np.linalg.norm(x[robot.edges[:, 0]] - x[robot.edges[:, 1]], axis=1)
        assert L[e_long] - L0[e_long] == pytest.approx(d, abs=0.025)
        assert L[e_short] - L0[e_short] == pytest.approx(-d, abs=0.025)
        others = [e for e in range(robot.m) if e not in (e_long, e_short)]
        assert np.abs(L[others] - L0[others]).max() < 0.02
        print(f'single tube: edge 1 {L[e_long] - L0[e_long]:+.4f} m, edge 7 '
              f'{L[e_short] - L0[e_short]:+.4f} m, other edges max '
              f'{np.abs(L[others] - L0[others]).max():.4f} m, module rolls {np.round(ds, 4)}')
        for m in robot.modules:
            if 3 <= m.stop <= 6:      # intermediate: both own edges keep their length
                assert ds[m.id] == pytest.approx(d, abs=0.025), (m.id, ds)
            elif m.stop in (0, 1, 8):
                assert abs(ds[m.id]) < 0.02, (m.id, ds)
    _no_survivors(live)


def test_stalled_simulator_makes_every_module_hold_then_resume(tmp_path):
    """SIGSTOP the simulator (no more measurements, the sim clock stops): every module holds
    with 'no measurement' within measurement_timeout_wall (2 s) + 1 s, publishes zero motor
    commands; after SIGCONT the collective runs again."""
    import signal
    with LiveCollective('single_tube_2d', tmp_path / 'run', child_env(), rtf=RTF) as live:
        robot = live.robot
        live.wait_running()
        sim = live.col.procs['truss_sim']
        sim.send_signal(signal.SIGSTOP)
        t_stop = time.monotonic()
        try:
            ok = live.spin(8.0, until=lambda: all(
                any(s[1] == i and s[0] > t_stop and 'no measurement' in s[4]
                    for s in live.record.status)
                for i in range(robot.n_modules)))
            assert ok, [s[4] for s in live.record.status if s[0] > t_stop][-12:]
            first = {i: min(s[0] for s in live.record.status
                            if s[1] == i and s[0] > t_stop and 'no measurement' in s[4]) - t_stop
                     for i in range(robot.n_modules)}
            assert max(first.values()) < 3.0, first
            live.spin(2.0)
            stall_motor = [m for m in live.record.motor if m[0] > t_stop + max(first.values())]
            assert stall_motor and all(m[3] == 0.0 and m[4] for m in stall_motor)
        finally:
            sim.send_signal(signal.SIGCONT)
        t_cont = time.monotonic()
        assert live.spin(60.0, until=lambda: all(
            any(s[1] == i and s[0] > t_cont and s[3] == 0 for s in live.record.status)
            for i in range(robot.n_modules))), 'collective did not resume'
        print(f'stall: all modules held within {max(first.values()):.2f} s (wall), resumed after '
              f'{time.monotonic() - t_cont:.1f} s')
    _no_survivors(live)
