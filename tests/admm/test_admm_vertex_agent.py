"""Vertex agents of a linear-actuator truss in-process (admm_node.vertex_agent): agreement every
cycle (finite-time averaging after each ADMM phase), the common safe scale and the residual stop,
checked against independent answers: the centralised control solve of the same cycle built from
the global matrices (admm_node.centralized.solve_control), the true shape, every agent's own
constraint rows, the closed-form tracking law."""
from dataclasses import replace

import numpy as np
import pytest

from admm_node import control as ctl
from admm_node import estimation as est
from admm_node.centralized import solve_control
from admm_node.gait_tracking import tracking_velocity
from admm_node.graphs import vertex_graph
from admm_node.rounds import RoundMachine
from admm_node.vertex_agent import BARRIER_SETTINGS, VertexAgent, VertexCycle, VertexSettings
from truss_kinematics.model import load_robot
from truss_kinematics.rigidity import rigidity_matrix

LAR = ['k5', 'octahedron_lar']


def _spec(robot, **kw):
    return ctl.control_spec(robot, feet='pinned', eps=1e-6, gamma=2.0,
                            **{**BARRIER_SETTINGS, **kw})


class Network:
    """Every vertex agent of ``robot`` on its own round machine; messages delivered in random
    order (each agent's own messages in order, as over a reliable topic)."""

    def __init__(self, robot, settings=None, spec=None, seed=0, tracking_spec=None):
        settings = VertexSettings() if settings is None else settings
        self.robot = robot
        self.graph = vertex_graph(robot)
        self.spec = spec if spec is not None else _spec(robot)
        self.agents = [VertexAgent(robot, i, self.spec, settings, tracking_spec)
                       for i in range(robot.n)]
        self.machines = [RoundMachine(i, self.graph.neighbours[i], nv=self.graph.nv,
                                      verdict_rounds=self.graph.diameter())
                         for i in range(robot.n)]
        self.rng = np.random.default_rng(seed)
        self.cycle = 0

    def measure(self, x, noise=0.0, support=None):
        sup = self.robot.support if support is None else support
        return est.measure_relative_positions(self.graph, x, noise, self.rng, sup)

    def run(self, meas, commands=None, gait=None, support=False):
        """One synchronous cycle; returns the list of Done (one per agent)."""
        commands = commands or {}
        queue, fins = [], {}
        for i in self.rng.permutation(self.robot.n):
            i = int(i)
            cyc = VertexCycle(self.agents[i], meas[i], commands.get(i, ()), gait,
                              support=support)
            out, fin = self.machines[i].start(self.cycle, cyc, 0.0)
            queue += [(i, o) for o in out]
            if fin:
                fins[i] = fin[-1]
        while queue:
            # another sender's message may overtake, a sender's own stay in order
            senders = sorted({i for i, _ in queue})
            s = senders[int(self.rng.integers(len(senders)))]
            k = next(k for k, (i, _) in enumerate(queue) if i == s)
            i, o = queue.pop(k)
            for j in self.graph.neighbours[i]:
                out, fin = self.machines[j].receive(i, o.cycle, o.phase, o.iteration, o.x, 0.0)
                queue += [(j, oo) for oo in out]
                if fin:
                    fins[j] = fin[-1]
        self.cycle += 1
        assert sorted(fins) == list(range(self.robot.n))
        return [fins[i] for i in range(self.robot.n)]

    def apply(self, dones, dt=0.1):
        """Warm start of the next cycle with the applied (scaled) motion."""
        for a, d in zip(self.agents, dones):
            a.predict(d.result.scaled(d.scale).x_dot, dt)


@pytest.mark.parametrize('name', LAR)
def test_vertex_agents_agree_exactly_every_cycle_and_match_the_centralised_solve(name):
    """Forty cycles with noisy measurements (0.01 m) and random message order, vertex 3 commanded
    at 0.03 m/s in +x (only its agent knows it): every cycle ends with one estimate and one
    motion on every agent (< 1e-12); after ten cycles the agreed motion is within 5e-4 m/s of the
    centralised control solve of the cycle at the agreed estimate (median below 1e-4), the
    commanded vertex moves as commanded, and each agent's rates are ``R_k(x_hat) x_dot``."""
    robot = load_robot(name)
    net = Network(robot, seed=4)
    cmd = ctl.NodeVelocity(3, (0.03, 0.0, 0.0))
    x = robot.x0.copy()
    err = []
    for _ in range(40):
        dones = net.run(net.measure(x, 0.01), {3: [cmd]})
        assert all(d.reason == '' for d in dones), [d.reason for d in dones]
        assert len({d.scale for d in dones}) == 1
        res = [d.result for d in dones]
        X_hat = np.array([r.x_hat.reshape(-1) for r in res])
        X_dot = np.array([r.x_dot for r in res])
        assert np.abs(X_hat - X_hat[0]).max() < 1e-12
        assert np.abs(X_dot - X_dot[0]).max() < 1e-12
        x_hat = res[0].x_hat
        central = solve_control(robot, x_hat, robot.support, [cmd], spec=net.spec)
        err.append(np.abs(X_dot[0] - central).max())
        R = rigidity_matrix(x_hat, robot.edges)
        for a, r in zip(net.agents, res):
            frozen = np.array(a.frozen(), dtype=bool)
            np.testing.assert_allclose(r.L_dot[~frozen], (R[a.owned] @ r.x_dot)[~frozen],
                                       atol=1e-12)
            assert np.all(r.L_dot[frozen] == 0.0)
        net.apply(dones)
        x = x + 0.1 * dones[0].scale * X_dot[0].reshape(robot.n, 3)
    print(f'{name}: |x_dot - x_dot_central| median {np.median(err[10:]):.2e}, '
          f'max {max(err[10:]):.2e} m/s')
    assert max(err[10:]) < 5e-4
    assert np.median(err[10:]) < 1e-4
    np.testing.assert_allclose(X_dot[0][9:12], [0.03, 0.0, 0.0], atol=1e-3)
    feet = [v * 3 + j for v in robot.support for j in range(3)]
    assert np.abs(X_dot[0][feet]).max() < 1e-3                 # pinned feet


def test_every_agent_learns_every_members_length_with_the_verdict():
    """K5, the shape memory's flood (eq. LF): each agent puts its measured lengths of the
    actuators it owns into their members' slots; after the verdict rounds every agent holds the
    same full vector, each slot its owner's measurement."""
    from admm_node.rounds import SYNC_USER
    robot = load_robot('k5')
    net = Network(robot, seed=3)
    m = len(robot.edges)
    sync_len = SYNC_USER + m
    net.machines = [RoundMachine(i, net.graph.neighbours[i], nv=net.graph.nv,
                                 verdict_rounds=net.graph.diameter(), sync_len=sync_len)
                    for i in range(robot.n)]
    meas = net.measure(robot.x0, 0.01)
    expected = np.full(m, np.nan)
    floods = []
    for i, mi in enumerate(meas):
        f = np.full(m, np.nan)
        for e, L in zip(mi.edge_ids, mi.lengths):
            if robot.edge_owner(int(e)) == i:
                f[int(e)] = L
                expected[int(e)] = L
        floods.append(f)
    assert np.all(np.isfinite(expected))                   # every member has an owner
    queue, fins = [], {}
    for i in range(robot.n):
        cyc = VertexCycle(net.agents[i], meas[i], t_start=1.0, clock=lambda: 1.05,
                          flood=floods[i], sync_len=sync_len)
        out, _ = net.machines[i].start(0, cyc, 0.0)
        queue += [(i, o) for o in out]
    while queue:
        i, o = queue.pop(0)
        for j in net.graph.neighbours[i]:
            out, fin = net.machines[j].receive(i, o.cycle, o.phase, o.iteration, o.x, 0.0)
            queue += [(j, oo) for oo in out]
            if fin:
                fins[j] = fin[-1]
    assert sorted(fins) == list(range(robot.n))
    for d in fins.values():
        assert d.reason == ''
        np.testing.assert_array_equal(d.sync[SYNC_USER:], expected)
    # a verdict vector of the default length is malformed for this collective
    from admm_node.rounds import PHASE_VERDICT, VERDICT_LEN
    mach = net.machines[0]
    before = mach.buffer.malformed
    mach.receive(net.graph.neighbours[0][0], 1, PHASE_VERDICT, 0, np.zeros(VERDICT_LEN), 0.0)
    assert mach.buffer.malformed == before + 1
    with pytest.raises(ValueError, match='sync_len must be >= 2'):
        RoundMachine(0, [1], sync_len=1)


@pytest.mark.parametrize('name', LAR)
def test_noise_free_estimate_converges_to_the_true_shape(name):
    """Noise-free measurements of a shape 5 cm off the robot file's (feet on the ground, vertex 0
    where the file has it): the warm-started agreed estimate converges to the true shape."""
    robot = load_robot(name)
    net = Network(robot, seed=1)
    rng = np.random.default_rng(5)
    x = robot.x0.copy()
    up = [v for v in range(robot.n) if v not in robot.support]
    x[up] += 0.05 * rng.standard_normal((len(up), 3))
    x[list(robot.support)[1:], :2] += 0.02 * rng.standard_normal((2, 2))
    for _ in range(60):
        dones = net.run(net.measure(x))
        assert all(d.reason == '' for d in dones)
    np.testing.assert_allclose(dones[0].result.x_hat, x, atol=1e-6)
    assert dones[0].result.residual < 1e-6


@pytest.mark.parametrize('name', LAR)
def test_the_collective_applies_one_scale_that_keeps_every_row_and_the_speed_limit(name):
    """An edge 2 cm short of its maximum length and a command pulling its top end away, with two
    ADMM control rounds (far from converged) and a low actuator speed limit: the scale flooded
    with the verdict is one number on every agent, the scaled motion keeps every agent's barrier
    rows and every owned actuator under the limit, and the scale did act."""
    robot = load_robot(name)
    L = np.linalg.norm(robot.x0[robot.edges[:, 0]] - robot.x0[robot.edges[:, 1]], axis=1)
    e = next(k for k, (a, b) in enumerate(robot.edges) if {int(a), int(b)} & {3}
             and {int(a), int(b)} & set(robot.support))
    robot2 = replace(robot, limits=replace(robot.limits, length_max=float(L[e]) + 0.02))
    a, b = (int(v) for v in robot.edges[e])
    top, foot = (a, b) if a == 3 else (b, a)
    away = robot.x0[top] - robot.x0[foot]
    away = 0.08 * away / np.linalg.norm(away)
    s = VertexSettings(est_iterations=2, ctrl_iterations=2, speed_limit=0.03)
    net = Network(robot2, s, seed=2)
    cmd = ctl.NodeVelocity(top, tuple(away))
    scales = []
    for c in range(6):
        dones = net.run(net.measure(robot2.x0), {top: [cmd]})
        assert all(d.reason == '' for d in dones)
        sc = {d.scale for d in dones}
        assert len(sc) == 1
        scales.append(sc.pop())
        x_dot = dones[0].result.scaled(scales[-1]).x_dot
        for i, ag in enumerate(net.agents):
            pr = ag.ctrl.problem
            assert np.all(pr.G @ x_dot <= pr.h + 1e-9), (c, i)
            assert np.all(np.abs(dones[i].result.scaled(scales[-1]).L_dot) <= 0.03 + 1e-12)
    assert min(scales) < 1.0


def test_a_rolled_body_stops_the_collective_until_the_estimate_catches_up():
    """The true body rolled 30 deg about a support edge (a tip) while the estimate stayed: the
    agents whose measurements no longer fit the agreed estimate set their scale to 0, every
    agent applies 0, and once the estimate has caught up they move again."""
    robot = load_robot('octahedron_lar')
    net = Network(robot, VertexSettings(residual_stop=0.06), seed=0)
    cmd = {3: [ctl.NodeVelocity(3, (0.03, 0.0, 0.0))]}
    x = robot.x0.copy()
    for _ in range(5):
        dones = net.run(net.measure(x, 0.005), cmd)
        assert all(d.scale > 0.0 for d in dones)
    p0, p1 = x[0], x[1]
    u = (p1 - p0) / np.linalg.norm(p1 - p0)
    K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    th = np.radians(30.0)
    Rm = np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K
    x_rolled = (x - p0) @ Rm.T + p0
    assert x_rolled[2, 2] > 0.4                 # vertex 2 lifted: the body rolled about 0-1
    scales = []
    for _ in range(40):
        dones = net.run(net.measure(x_rolled, 0.005, support=(0, 1)), cmd)
        sc = {d.scale for d in dones}
        assert len(sc) == 1
        scales.append(sc.pop())
        if scales[-1] == 0.0:
            assert all(np.all(d.result.scaled(0.0).L_dot == 0.0) for d in dones)
            assert any(d.result.stop_reason for d in dones)
        net.apply(dones, 0.0)
    assert scales[0] == 0.0                  # stopped at once
    assert scales[-1] > 0.0                  # and moving again by itself


def test_a_touch_down_stops_the_collective_for_that_cycle():
    """A vertex whose contact flag changes (a touch-down or a lift-off) sets its scale to 0 in
    that cycle, even while the residual is still small (the estimate predates the roll); the
    collective moves again in the next cycle."""
    robot = load_robot('octahedron_lar')
    net = Network(robot, VertexSettings(residual_stop=0.06), seed=0)
    cmd = {3: [ctl.NodeVelocity(3, (0.03, 0.0, 0.0))]}
    x = robot.x0.copy()
    sup = tuple(robot.support)
    for _ in range(4):
        dones = net.run(net.measure(x, 0.0, support=sup), cmd)
        assert all(d.scale > 0.0 for d in dones)
        net.apply(dones, 0.0)
    lifted = sup[:-1]                         # the last foot reports lift-off, shape unchanged
    scales, reasons = [], []
    for _ in range(2):
        dones = net.run(net.measure(x, 0.0, support=lifted), cmd)
        sc = {d.scale for d in dones}
        assert len(sc) == 1
        scales.append(sc.pop())
        reasons.append({d.result.stop_reason for d in dones} - {''})
        net.apply(dones, 0.0)
    assert scales[0] == 0.0 and reasons[0] == {'contact changed (a tip): the estimate has not '
                                               'caught up'}
    assert scales[1] > 0.0


def test_gait_reference_is_tracked_with_the_agreed_estimate():
    """A gait reference: every agent tracks ``x_dot_ref + k (x_ref - x_hat)`` (eq. GT, capped)
    built from the agreed estimate, and the agreed motion matches the centralised solve with
    that tracking reference (tracking weights, rate cost 0.01)."""
    robot = load_robot('octahedron_lar')
    spec = _spec(robot)
    tracking = replace(spec, w_edge=0.01)
    s = VertexSettings(est_iterations=6, ctrl_iterations=30, gait_gain=1.0, v_max=0.3)
    net = Network(robot, s, spec=spec, tracking_spec=tracking, seed=3)
    x_ref = robot.x0.copy()
    x_ref[3:] += np.array([0.05, 0.0, -0.02])
    xd_ref = np.zeros_like(x_ref)
    xd_ref[3:] = [0.02, 0.0, 0.0]
    for _ in range(15):
        dones = net.run(net.measure(robot.x0), gait=(x_ref, xd_ref))
        assert all(d.reason == '' for d in dones)
    res = dones[0].result
    want = tracking_velocity(x_ref, xd_ref, res.x_hat, 1.0, 0.3).reshape(-1)
    for ag in net.agents:
        np.testing.assert_allclose(ag.x_dot_ref, want, atol=1e-12)
    central = solve_control(robot, res.x_hat, robot.support, [], spec=tracking, x_dot_ref=want)
    assert np.abs(res.x_dot - central).max() < 1e-4
    assert res.x_dot[9] > 0.03                                  # vertex 3 follows in +x


@pytest.mark.parametrize('name', LAR)
def test_com_command_stops_over_the_support_edge_in_agreement(name):
    """A centre-of-mass velocity command (0.03 m/s in +x, held by every agent) with the support
    rows on: the centre of mass moves at the commanded speed while far from the edge, then stops
    about the buffer inside the support edge (never beyond it), every agent applying the same
    motion."""
    robot = load_robot(name)
    net = Network(robot, seed=6)
    cmd = [ctl.ComVelocity((0.03, 0.0, 0.0))]
    w = robot.mass / robot.mass.sum()
    x = robot.x0.copy()
    feet = list(robot.support)
    dists, speeds = [], []
    for _c in range(150):
        dones = net.run(net.measure(x), {i: cmd for i in range(robot.n)}, support=True)
        assert all(d.reason == '' for d in dones)
        x_dot = dones[0].result.scaled(dones[0].scale).x_dot
        for d in dones:
            np.testing.assert_allclose(d.result.scaled(d.scale).x_dot, x_dot, atol=1e-12)
        net.apply(dones)
        x = x + 0.1 * x_dot.reshape(robot.n, 3)
        com = w @ x[:, :2]
        speeds.append(np.linalg.norm(w @ x_dot.reshape(robot.n, 3)[:, :2]))
        dist = []
        for a, b in zip(feet, feet[1:] + feet[:1]):
            e = x[b, :2] - x[a, :2]
            nrm = np.array([-e[1], e[0]]) / np.linalg.norm(e)
            dist.append(abs(nrm @ (com - x[a, :2])))
        dists.append(min(dist))
    print(f'{name}: speed {np.median(speeds[5:30]):.4f} m/s, closest {min(dists):.4f} m, '
          f'final speed {speeds[-1]:.1e} m/s')
    assert np.median(speeds[5:30]) == pytest.approx(0.03, rel=0.1)   # the commanded speed
    assert min(dists) > 0.05 - 0.01                                  # never beyond the buffer
    assert speeds[-1] < 1e-3                                          # and stopped there


def test_vertex_agent_rejects_bad_inputs():
    with pytest.raises(ValueError, match=r'is isoperimetric'):
        VertexAgent(load_robot('octahedron'), 0, _spec(load_robot('octahedron_lar')))
    robot = load_robot('k5')
    with pytest.raises(ValueError, match=r'vertex 5 outside 0..4'):
        VertexAgent(robot, 5, _spec(robot))
    with pytest.raises(ValueError, match=r"anchor_mode must be 'one_foot' or 'every_foot'"):
        VertexSettings(anchor_mode='all')
    with pytest.raises(ValueError, match=r"estimation must be 'relative_positions'"):
        VertexSettings(estimation='lidar')
    with pytest.raises(ValueError, match=r'ctrl_iterations must be >= 1'):
        VertexSettings(ctrl_iterations=0)
