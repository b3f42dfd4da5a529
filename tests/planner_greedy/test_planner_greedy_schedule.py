"""Greedy horizons as gait schedules: knots inside the tightened limits, one roll per horizon, the
session's bookkeeping of tips, timeouts and goals (pure, no ROS)."""
import numpy as np
import pytest

from conftest import ROBOTS
from truss_kinematics.model import load_robot
from truss_kinematics.tipping import settle
from truss_planner.greedy import GreedyPlanner
from truss_planner.greedy.rows import constraint_report
from truss_planner.greedy.schedule import (PlanMargins, greedy_horizon, scaled_margins,
                                           tightened_robot)
from truss_planner.retime import SpeedLimits
from truss_planner.session import PlannerSession

MARGINS = PlanMargins(length=0.01, collision=0.02, angle=4.0, rigidity=0.005)


@pytest.fixture(scope='module')
def octa():
    return load_robot(ROBOTS / 'octahedron.yaml')


@pytest.fixture(scope='module')
def planner(octa):
    return GreedyPlanner(tightened_robot(octa, MARGINS), '2.29', com_step=0.01)


def _inside(p, tri):
    """Point p (2,) strictly inside the triangle tri (3, 2) (independent of the planner)."""
    s = []
    for k in range(3):
        a, b = tri[k], tri[(k + 1) % 3]
        s.append((b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]))
    return all(v > 0 for v in s) or all(v < 0 for v in s)


def test_tightened_robot_moves_every_limit_inward(octa):
    t = tightened_robot(octa, MARGINS)
    lim, new = octa.limits, t.limits
    assert new.length_min == pytest.approx(lim.length_min + 0.01)
    assert new.length_max == pytest.approx(lim.length_max - 0.01)
    assert new.collision_distance == pytest.approx(lim.collision_distance + 0.02)
    assert new.angle_min_deg == pytest.approx(lim.angle_min_deg + 4.0)
    assert new.rigidity_index_min == pytest.approx(lim.rigidity_index_min + 0.005)
    np.testing.assert_array_equal(t.x0, octa.x0)
    with pytest.raises(ValueError, match='leaves no length range'):
        tightened_robot(octa, PlanMargins(length=2.0))
    with pytest.raises(ValueError, match='planning margin angle must be finite and >= 0'):
        PlanMargins(angle=-1.0)
    assert scaled_margins(MARGINS, 0.5) == PlanMargins(0.005, 0.01, 2.0, 0.0025)
    assert scaled_margins(MARGINS, 0.0) == PlanMargins()
    with pytest.raises(ValueError, match=r'margin factor must be in \[0, 1\]'):
        scaled_margins(MARGINS, 1.5)


def test_horizon_ends_after_its_first_roll_with_every_knot_inside_the_margins(octa, planner):
    hz = greedy_horizon(planner, octa.x0, octa.support, np.array([3.0, 0.0]), horizon=200,
                        limits=octa)
    X = hz.configurations
    assert len(hz.tip_knots) == 1 and hz.n_steps >= 2 and not hz.reaches_goal
    k = hz.tip_knots[0]
    assert k == X.shape[0] - 2                       # pre-roll knot, then the rolled one
    w = octa.mass / octa.mass.sum()
    tri = octa.x0[list(octa.support), :2]
    for j in range(k):                               # the centre of mass stays over the feet...
        assert _inside(w @ X[j][:, :2], tri)
    assert not _inside(w @ X[k][:, :2], tri)         # ...until the tip knot
    x_rolled, sup_new, events = settle(X[k], tuple(octa.support), octa.mass, tol=1e-12)
    np.testing.assert_allclose(X[k + 1], x_rolled, atol=1e-9)
    assert hz.supports_planned == [tuple(sorted(ev.new_support)) for ev in events]
    assert tuple(hz.support[-1]) == tuple(sup_new)
    tight = tightened_robot(octa, MARGINS)
    tube0 = [sum(np.linalg.norm(X[0][e[0]] - X[0][e[1]]) for e in octa.edges[list(t.edge_ids)])
             for t in octa.tubes]
    for j, x in enumerate(X):                        # independent check of every knot
        rep = constraint_report(tight, x, None, tuple(hz.support[j]))
        assert rep['max_violation'] <= 1e-7, (j, rep['worst'])
        tubes = [sum(np.linalg.norm(x[e[0]] - x[e[1]]) for e in octa.edges[list(t.edge_ids)])
                 for t in octa.tubes]
        np.testing.assert_allclose(tubes, tube0, atol=1e-7)


def test_horizon_start_inside_a_margin_recovers_and_outside_a_limit_is_refused(octa, planner):
    # a measured state a little inside the rigidity margin (not the symmetric start, where the
    # rigidity index is at a maximum): the first step leads back outside the margin
    x1 = greedy_horizon(planner, octa.x0, octa.support, np.array([1.0, 0.0]), horizon=20,
                        limits=octa).configurations[-1]
    rho1 = constraint_report(octa, x1, None, octa.support)['rigidity_index']
    m = PlanMargins(rigidity=rho1 + 5e-4 - octa.limits.rigidity_index_min)
    tight = tightened_robot(octa, m)
    assert constraint_report(tight, x1, None, octa.support)['worst'] == 'rigidity'
    p = GreedyPlanner(tight, '2.29', com_step=0.01)
    hz = greedy_horizon(p, x1, octa.support, np.array([1.0, 0.0]), horizon=5, limits=octa)
    assert hz.recovery >= 1 and hz.n_steps >= hz.recovery, hz.run.reason
    w = octa.mass / octa.mass.sum()
    np.testing.assert_allclose(w @ hz.configurations[hz.recovery][:, :2], w @ x1[:, :2],
                               atol=1e-7)                    # recovery holds the centre of mass
    # deeper inside the margin than the recovery can undo: refused with the reason
    deep = tightened_robot(octa, PlanMargins(rigidity=rho1 + 0.02
                                             - octa.limits.rigidity_index_min))
    hz2 = greedy_horizon(GreedyPlanner(deep, '2.29', com_step=0.01), x1, octa.support,
                         np.array([1.0, 0.0]), horizon=5, limits=octa)
    assert hz2.n_steps == 0 and 'planning margin' in hz2.run.reason
    # with fallback planners on smaller margins the first one x1 can leave plans the horizon
    on_limits = GreedyPlanner(octa, '2.29', com_step=0.01)
    hz3 = greedy_horizon(GreedyPlanner(deep, '2.29', com_step=0.01), x1, octa.support,
                         np.array([1.0, 0.0]), horizon=5, limits=octa,
                         fallbacks=[GreedyPlanner(deep, '2.29', com_step=0.01), on_limits])
    assert hz3.relaxed == 2 and hz3.n_steps >= 1, hz3.run.reason
    for j in range(1, hz3.configurations.shape[0]):
        assert constraint_report(octa, hz3.configurations[j], None,
                                 octa.support)['max_violation'] <= 0.0
    for j in range(1, hz.configurations.shape[0]):
        rep = constraint_report(tight, hz.configurations[j], None, octa.support)
        assert rep['max_violation'] <= 1e-7
    bad = octa.x0.copy()
    bad[3:, 2] *= 0.05                               # squashed: edges below length_min
    hz = greedy_horizon(p, bad, octa.support, np.array([1.0, 0.0]), horizon=5, limits=octa)
    assert hz.n_steps == 0 and 'violates the limits' in hz.run.reason
    with pytest.raises(ValueError, match='horizon must be >= 1'):
        greedy_horizon(p, octa.x0, octa.support, np.array([1.0, 0.0]), horizon=0)


def _session(robot, **kw):
    timing = SpeedLimits(v_max=0.1, v_vertex=0.3, a_max=0.5, margin=0.9)
    return PlannerSession(robot, 'greedy', com_step=0.01, timing=timing, margins=MARGINS, **kw)


def test_session_executes_horizons_to_the_goal(octa):
    s = _session(octa)
    s.update_state(octa.x0, octa.support)
    assert s.add_goal([1.2, 0.0]) == (True, '')
    now, plans = 0.0, 0
    while True:
        cmd = s.tick(now=now)
        if cmd is None and s.plan is None:
            break
        assert cmd is not None and cmd.kind == 'gait', s.log[-1]
        plan = cmd.plan
        np.testing.assert_allclose(plan.configurations[0], s.x, atol=1e-12)
        assert s.tick(now=now) is None               # not done yet: nothing new
        plans += 1
        now += float(plan.times[-1])
        s.update_state(plan.configurations[-1], tuple(plan.support[-1]))   # executed exactly
        for sup in plan.supports_planned:
            s.on_tip(sup)
        assert plans < 20
    assert s.reached == 1 and not s.goals
    assert np.linalg.norm(s.com() - [1.2, 0.0]) < 1e-6
    assert any('reached (greedy schedule)' in line for line in s.log)


def test_session_replans_after_an_unplanned_tip_and_after_a_timeout(octa):
    s = _session(octa, horizon_timeout=2.0)
    s.update_state(octa.x0, octa.support)
    s.add_goal([3.0, 0.0])
    plan = s.tick(now=0.0).plan
    assert plan.supports_planned
    s.on_tip((3, 4, 5))                              # not the planned support
    assert s.plan is None and s.replans == 1 and 'tipped onto' in s.log[-1]
    plan = s.tick(now=1.0).plan                      # planned again from the measured state
    end = 1.0 + float(plan.times[-1])
    assert s.tick(now=end + 1.0) is None             # the planned roll has not happened yet
    cmd = s.tick(now=end + 2.5)                      # 2 s past the end: replan from the state
    assert cmd is not None and cmd.kind == 'gait' and s.replans == 2
    assert any('past its end' in line for line in s.log)


def test_session_waits_past_the_end_while_the_robot_closes_in_on_the_last_knot(octa):
    """The horizon timeout counts from the end of the schedule only once the measured state has
    stopped approaching its last knot: a collective that lags its schedule (held cycles) but
    keeps moving towards the roll is not replanned under it."""
    s = _session(octa, horizon_timeout=2.0)
    s.update_state(octa.x0, octa.support)
    s.add_goal([3.0, 0.0])
    plan = s.tick(now=0.0).plan
    end = float(plan.times[-1])
    X = plan.configurations
    d0 = float(np.max(np.linalg.norm(X[0] - X[-1], axis=1)))
    assert d0 > 0.3                                  # the roll moves vertices far
    for k, t in enumerate(np.arange(end, end + 6.0, 0.5)):
        a = 0.2 + 0.05 * k                           # still approaching the last knot
        s.update_state((1 - a) * X[0] + a * X[-1], octa.support)
        assert s.tick(now=t) is None, f'replanned at {t - end:.1f} s past the end'
    assert s.replans == 0
    t_stop = end + 6.0                              # from here on the state stands still
    for t in np.arange(t_stop, t_stop + 1.9, 0.5):
        assert s.tick(now=t) is None
    s.tick(now=t_stop + 2.6)                        # no closer for 2 s: done, replanned
    assert s.replans == 1 and s.plan is not plan
    assert any('no closer for' in ln for ln in s.log)


def test_session_rejects_bad_greedy_settings(octa):
    with pytest.raises(ValueError, match="greedy_output must be 'schedule' or 'com_velocity'"):
        _session(octa, greedy_output='path')
    with pytest.raises(ValueError, match='horizon must be >= 1 step'):
        _session(octa, horizon=0)
    with pytest.raises(ValueError, match='reach_tol must be > 0'):
        _session(octa, reach_tol=0.0)


def test_session_drops_a_goal_after_three_horizons_without_a_forward_step(octa, planner):
    # a measured state inside the rigidity margin at the edge of forward motion: every horizon
    # is a recovery step alone (the next forward step is infeasible on the tightened limits)
    x1 = greedy_horizon(planner, octa.x0, octa.support, np.array([1.0, 0.0]), horizon=20,
                        limits=octa).configurations[-1]
    rho1 = constraint_report(octa, x1, None, octa.support)['rigidity_index']
    m = PlanMargins(rigidity=rho1 + 5e-4 - octa.limits.rigidity_index_min)
    timing = SpeedLimits(v_max=0.1, v_vertex=0.3, a_max=0.5, margin=0.9)
    s = PlannerSession(octa, 'greedy', com_step=0.01, timing=timing, margins=m)
    s.add_goal([1.0, 0.0])
    kinds = []
    for _ in range(3):
        s.update_state(x1, octa.support)                 # the recovery did not take hold
        s.plan = None
        cmd = s.tick(now=0.0)
        kinds.append(cmd.kind)
    assert kinds == ['gait', 'gait', 'hold'] and not s.goals
    assert 'goal dropped' in s.log[-1]


def test_session_on_a_vertical_2d_robot_moves_along_x_alone():
    """A ``plane: vertical`` robot has one horizontal coordinate: the session's centre of mass
    is x alone (not x and the height), and a goal's y is ignored."""
    r = load_robot(ROBOTS / 'truss_fig45_2d.yaml')
    assert r.n_horizontal == 1
    timing = SpeedLimits(v_max=0.1, v_vertex=0.3, a_max=0.5, margin=0.9)
    s = PlannerSession(r, 'greedy', com_step=0.01, timing=timing, margins=PlanMargins(),
                       horizon=5)
    s.update_state(r.x0, r.support)
    w = r.mass / r.mass.sum()
    np.testing.assert_allclose(s.com(), [w @ r.x0[:, 0]])
    c0 = float(s.com()[0])
    assert s.add_goal([c0 + 0.05, 0.0]) == (True, '')
    assert s.goals[0].shape == (1,)
    cmd = s.tick(now=0.0)
    assert cmd is not None and cmd.kind == 'gait', s.log[-1]
    X = cmd.plan.configurations
    assert float(w @ X[-1][:, 0]) > c0 + 1e-3                  # it moves towards the goal


def test_a_schedule_is_timed_from_when_it_was_issued_not_from_when_its_planning_began(octa):
    """Planning from the state at ``now`` = 0 took 20 s: the schedule is issued at 20 s. Timed
    from 0 it would be replanned at once (past its end, no closer for 2 s); timed from its
    issue it waits until its end plus the timeout with the robot standing still."""
    s = _session(octa, horizon_timeout=2.0)
    s.update_state(octa.x0, octa.support)
    s.add_goal([3.0, 0.0])
    plan = s.tick(now=0.0).plan
    end = float(plan.times[-1])
    assert end + 2.0 < 20.0
    s.issued(20.0)
    for t in np.arange(20.5, 20.0 + end + 2.0, 0.5):
        assert s.tick(now=float(t)) is None, f'replanned {t - 20.0:.1f} s after it was issued'
    assert s.replans == 0
    s.tick(now=20.0 + end + 2.5)
    assert s.replans == 1 and any('no closer for' in ln for ln in s.log)
    late = _session(octa, horizon_timeout=2.0)       # the same without the issue time
    late.update_state(octa.x0, octa.support)
    late.add_goal([3.0, 0.0])
    late.tick(now=0.0)
    late.tick(now=20.5)
    assert late.replans == 1
