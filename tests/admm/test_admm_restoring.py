"""The restoring term of the barrier rows (admm_node.control, "Inside the buffer band"):
closed form of one row inside its band, the same in the independent centralised solve, and the
noise ratchet it removes (cycles of a centralised collective with a noisy estimate)."""
from dataclasses import replace

import numpy as np
import pytest

from conftest import ROBOTS
from truss_kinematics.model import load_robot
from truss_kinematics.rigidity import edge_lengths, rigidity_matrix

from admm_node import control as ctl
from admm_node.centralized import solve_control, solve_quadratic
from admm_node.consensus import AdmmError
from admm_node.graphs import vertex_graph
from admm_node.safe_scale import feasible_scale

BUFFER = 0.01          # buffer_length [m]
GAMMA = 2.0


def _robot_with_length_max(gap: float):
    """octahedron_lar with the first edge ``e`` between two non-feet vertices stretched by 6 cm
    (its end vertex moved along it; no other edge grows by more than 3 cm) and ``length_max``
    that edge's length plus ``gap``; returns (robot, e, x)."""
    r = load_robot(ROBOTS / 'octahedron_lar.yaml')
    sup = set(r.support)
    e = next(k for k, (a, b) in enumerate(r.edges) if a not in sup and b not in sup)
    a, b = r.edges[e]
    x = r.x0.copy()
    u = (x[b] - x[a]) / np.linalg.norm(x[b] - x[a])
    x[b] += 0.06 * u
    L = edge_lengths(x, r.edges)[e]
    return replace(r, limits=replace(r.limits, length_max=float(L + gap))), e, x


def _spec(r, w_restore: float, margin: float = 0.02, **kw):
    # only the length rows (within ``margin`` of the limit): every other limit off, no rate cost
    return ctl.control_spec(r, feet='pinned', w_edge=0.0, eps=0.0, gamma=GAMMA,
                            margin_length=margin, buffer_length=BUFFER, collision_distance=0.0,
                            angle_min_deg=0.0, rigidity_index_min=0.0, ground=False,
                            w_restore=w_restore, **kw)


@pytest.mark.parametrize('w_restore, restore_speed', [(10.0, 0.05), (1.0, 0.05),
                                                     (10.0, 0.002)])
def test_one_row_inside_its_band_closed_form(w_restore, restore_speed):
    """Tracking ``x_dot_ref = 0`` (weight w_t = 1 on the free vertices), one length_max row
    inside its band (rate ``r = -gamma (g + b) < 0``): minimising ``w_t |x_F|^2 +
    w_r (a . x_F - rho)^2`` (``a = J_F / ||J||``, ``rho = max(r / ||J||, -restore_speed)``: the
    target speed along the gradient is capped) gives ``x_F = w_r rho a / (w_t + w_r |a|^2)``;
    the agents' summed problems and the centralised solve agree with it. Uncapped, ``rho`` is
    about -0.01 m/s here, so 0.002 m/s caps it."""
    r, e, x = _robot_with_length_max(0.3 * BUFFER)
    spec = _spec(r, w_restore, restore_speed=restore_speed)
    rows = [b for b in ctl.barrier_rows(spec, x, r.support) if b.kind == 'length_max']
    assert [b.where for b in rows] == [(e,)]
    row = rows[0]
    L = edge_lengths(x, r.edges)[e]
    g_e = L ** 2 - r.limits.length_max ** 2
    assert row.rate == pytest.approx(-GAMMA * (g_e + 2 * L * BUFFER))
    assert row.rate < 0 and row.h == 0.0
    free = np.ones(x.size, dtype=bool)
    for v in r.support:
        free[v * 3:(v + 1) * 3] = False
    J = row.J
    a = J[free] / np.linalg.norm(J)
    rho = row.rate / np.linalg.norm(J)
    assert (rho < -restore_speed) == (restore_speed < 0.01)
    rho = max(rho, -restore_speed)
    want = np.zeros(x.size)
    want[free] = w_restore * rho * a / (1.0 + w_restore * a @ a)
    ref = np.zeros(x.size)
    distributed = solve_quadratic(ctl.control_problems(spec, vertex_graph(r), x, r.support,
                                                       x_dot_ref=ref))
    central = solve_control(r, x, r.support, spec=spec, x_dot_ref=ref)
    np.testing.assert_allclose(distributed, want, atol=1e-7)
    np.testing.assert_allclose(central, want, atol=1e-7)
    assert J @ want < 0                                  # it leads out of the band


def test_outside_the_band_there_is_no_restoring_term():
    """A row active (within its margin) but outside its band adds no cost row."""
    r, e, x = _robot_with_length_max(1.5 * BUFFER)
    on, off = (ctl.control_problems(_spec(r, w), vertex_graph(r), x, r.support)
               for w in (10.0, 0.0))
    assert {lab for p in on for lab in p.labels} == {f'length_max[{e}]'} | {
        lab for p in on for lab in p.labels if lab.startswith('foot')}
    assert [p.D.shape for p in on] == [p.D.shape for p in off]


def test_w_restore_must_be_finite_and_not_negative():
    r, _, _ = _robot_with_length_max(0.1)
    for bad in (-1.0, np.inf, np.nan):
        with pytest.raises(AdmmError, match='w_restore must be finite and >= 0'):
            _spec(r, bad)
    for bad in (0.0, -0.1, np.inf, np.nan):
        with pytest.raises(AdmmError, match='restore_speed must be finite and > 0 m/s'):
            _spec(r, 10.0, restore_speed=bad)


def _creep(w_restore: float, cycles: int = 400, sigma: float = 0.004, seed: int = 3):
    """Margin to length_max of the TRUE shape over ``cycles`` cycles (0.1 s) of a collective
    solved centrally from an estimate with N(0, sigma^2) noise per coordinate, tracking a
    reference that stretches the edge at 0.05 m/s, with the common safe scale applied."""
    r, e, x = _robot_with_length_max(0.015)
    spec, graph = _spec(r, w_restore, margin=0.1), vertex_graph(r)   # the agents' margin
    rng = np.random.default_rng(seed)
    feet = list(r.support)
    out = []
    for _ in range(cycles):
        x_hat = x + sigma * rng.standard_normal(x.shape)
        x_hat[feet] = x[feet]
        R_e = rigidity_matrix(x_hat, r.edges)[e]
        probs = ctl.control_problems(spec, graph, x_hat, r.support,
                                     x_dot_ref=0.05 * R_e / np.linalg.norm(R_e))
        x_dot = solve_quadratic(probs)
        t = feasible_scale(np.vstack([p.G for p in probs]),
                           np.concatenate([p.h_safe for p in probs]), x_dot)
        x = x + 0.1 * t * x_dot.reshape(x.shape)
        out.append(r.limits.length_max - edge_lengths(x, r.edges)[e])
    return np.array(out)


def test_the_restoring_term_keeps_a_noisy_estimate_from_ratcheting_across_the_limit():
    """With a zero bound in the band and no restoring term, every cycle whose estimate errs
    outwards lets the edge grow and no cycle shrinks it: the true length creeps past the limit.
    With the restoring term the true margin never goes below 0 and settles at the buffered
    level (the mean of the last 100 cycles within half a buffer of it)."""
    with_term, without = _creep(10.0), _creep(0.0)
    assert without.min() < 0.0                    # the ratchet this term exists for
    assert with_term.min() > 0.0
    assert abs(with_term[-100:].mean() - BUFFER) < 0.5 * BUFFER


def test_every_agent_holds_every_barrier_row_but_the_ground_rows():
    """replicate_barriers: each agent's inequality rows are all the active barrier
    rows except ground rows, which stay with their vertex's owner; the restoring term (a cost
    row) is added once, by the owner."""
    r, e, x = _robot_with_length_max(0.3 * BUFFER)
    x = x.copy()
    x[4, 2] = 0.003                                       # a non-foot vertex near the ground
    spec = ctl.control_spec(r, feet='pinned', margin_length=0.02, buffer_length=BUFFER,
                            margin_ground=0.05, buffer_ground=0.005, collision_distance=0.0,
                            angle_min_deg=0.0, rigidity_index_min=0.0, replicate_barriers=True)
    probs = ctl.control_problems(spec, vertex_graph(r), x, r.support)
    rows = [b.label for b in ctl.barrier_rows(spec, x, r.support)]
    assert 'ground[4]' in rows and f'length_max[{e}]' in rows
    for p in probs:
        assert {lab for lab in p.labels if not lab.startswith(('foot', 'ground'))} == \
            {lab for lab in rows if not lab.startswith('ground')}
    assert sum('ground[4]' in p.labels for p in probs) == 1
    off = ctl.control_problems(ctl.control_spec(r, feet='pinned', margin_length=0.02,
                                                buffer_length=BUFFER, margin_ground=0.05,
                                                buffer_ground=0.005, collision_distance=0.0,
                                                angle_min_deg=0.0, rigidity_index_min=0.0,
                                                w_restore=0.0, replicate_barriers=True),
                               vertex_graph(r), x, r.support)
    extra = sum(p.D.shape[0] for p in probs) - sum(p.D.shape[0] for p in off)
    in_band = [b.label for b in ctl.barrier_rows(spec, x, r.support) if b.rate < 0]
    assert {f'length_max[{e}]', 'ground[4]'} <= set(in_band)
    assert extra == len(in_band)               # one restoring row per row in its band, once
