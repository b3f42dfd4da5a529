"""The shared synchronous round machine (admm_node.rounds, pure): buffering, late/duplicate drop,
abort flooding with root causes, verdict flooding, and rounds equal to the in-process iteration
under any delivery order."""
import numpy as np
import pytest

from admm_node.rounds import (ABORT_ITERATION, PHASE_CONTROL, PHASE_ESTIMATION, PHASE_VERDICT,
                              CycleAbort, PhaseSpec, RoundBuffer, RoundMachine)


def test_round_buffer_drops_late_duplicate_and_strangers():
    b = RoundBuffer([2, 5])
    cur = (3, PHASE_ESTIMATION, 1)
    assert b.add(2, 3, PHASE_ESTIMATION, 1, np.ones(2), cur)
    assert not b.add(2, 3, PHASE_ESTIMATION, 1, np.ones(2), cur)     # duplicate
    assert not b.add(2, 3, PHASE_ESTIMATION, 0, np.ones(2), cur)     # late
    assert not b.add(2, 2, PHASE_CONTROL, 4, np.ones(2), cur)        # older cycle
    assert not b.add(7, 3, PHASE_ESTIMATION, 1, np.ones(2), cur)     # not a neighbour
    assert b.add(5, 4, PHASE_ESTIMATION, 0, np.ones(2), cur)         # future: kept
    assert (b.duplicate, b.late, b.stranger, b.dropped) == (1, 2, 1, 4)
    assert b.missing((3, PHASE_ESTIMATION, 1)) == [5]
    assert not b.add(5, 3, PHASE_ESTIMATION, 1, np.ones(3), cur)     # other length than row 0
    assert b.malformed == 1
    assert b.add(5, 3, PHASE_ESTIMATION, 1, 2 * np.ones(2), cur)
    assert b.ready((3, PHASE_ESTIMATION, 1))
    np.testing.assert_array_equal(b.take((3, PHASE_ESTIMATION, 1)), [[1, 1], [2, 2]])
    assert b.add(5, 3, PHASE_CONTROL, ABORT_ITERATION, np.array([9.0, np.nan, -1.0]), cur)
    assert b.aborts == {3: (5, (9,))}                  # only valid ids survive as causes
    assert b.latest_cycle == {2: 3, 5: 4}
    b.prune((4, PHASE_ESTIMATION, 0))
    assert b.aborts == {} and b.ready((4, PHASE_ESTIMATION, 0)) is False


class Averager:
    """A round agent with an independent closed form: x^{k+1} = (x^k + sum_j x_j^k) / (d + 1)
    per phase (phase p starts from its own value c_p), verdict ok unless told otherwise."""

    def __init__(self, i, deg, k_est, k_ctrl, final=True, ok=True, fail_in=None):
        self.i, self.deg, self.ok, self.fail_in = i, deg, ok, fail_in
        self.phases = (PhaseSpec(PHASE_ESTIMATION, k_est), PhaseSpec(PHASE_CONTROL, k_ctrl, final))
        self.x = None
        self.final_X = 'unset'
        self.steps = []

    def begin_phase(self, phase):
        if phase == self.fail_in:
            raise CycleAbort('bad problem')
        self.x = np.array([float(self.i) + 10.0 * phase, 1.0])
        return self.x.copy()

    def step(self, phase, X):
        self.steps.append((phase, X.shape))
        self.x = (self.x + X.sum(axis=0)) / (self.deg + 1)
        return self.x.copy(), 0.1, 0.2, False

    def finish(self, X):
        self.final_X = X
        return self.x.copy(), self.ok, '' if self.ok else 'my verdict: no'


RING = {i: [(i - 1) % 6, (i + 1) % 6] for i in range(6)}      # 6-ring: diameter 3


def _network(k_est=3, k_ctrl=4, verdict_rounds=0, final=True, agent_kw=None):
    agent_kw = agent_kw or {}
    ms = [RoundMachine(i, RING[i], nv=2, round_timeout=1.0, verdict_rounds=verdict_rounds,
                       name=lambda j: f'v{j}', agent_word='vertex') for i in range(6)]
    ags = [Averager(i, 2, k_est, k_ctrl, final, **agent_kw.get(i, {})) for i in range(6)]
    return ms, ags


def _run(ms, ags, cycle, rng, drop=(), now=0.0, hold=None):
    queue, dones = [], {}
    for i in rng.permutation(len(ms)):
        out, fin = ms[i].start(cycle, ags[i], now, hold_reason=(hold or {}).get(int(i), ''))
        queue += [(int(i), o) for o in out]
        dones.update({int(i): d for d in fin})
    sent = list(queue)
    while queue:
        k = int(rng.integers(len(queue))) if rng.random() < 0.7 else 0
        i, o = queue.pop(k)
        if i in drop:
            continue
        for j in RING[i]:
            out, fin = ms[j].receive(i, o.cycle, o.phase, o.iteration, o.x, now)
            queue += [(j, oo) for oo in out]
            sent += [(j, oo) for oo in out]
            for d in fin:
                dones[j] = d
    return dones, sent


def _reference(k_est, k_ctrl):
    """The same iteration for all agents at once (the independent answer)."""
    A = np.zeros((6, 6))
    for i, nb in RING.items():
        A[i, i] = 1.0
        A[i, nb] = 1.0
    A /= 3.0
    x = np.array([[i + 10.0, 1.0] for i in range(6)])
    for _ in range(k_ctrl):
        x = A @ x
    return x


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_random_delivery_gives_the_synchronous_iteration(seed):
    ms, ags = _network()
    rng = np.random.default_rng(seed)
    for c in range(3):
        dones, sent = _run(ms, ags, c, rng)
        assert sorted(dones) == list(range(6))
        assert all(d.reason == '' and d.iterations == (3, 4) for d in dones.values())
        ref = _reference(3, 4)
        X = np.stack([dones[i].result for i in range(6)])
        assert np.max(np.abs(X - ref)) < 1e-12
        # the final x^K was exchanged and handed to finish, rows in neighbour order
        for i in range(6):
            np.testing.assert_allclose(ags[i].final_X, ref[RING[i]], atol=1e-12)
        # estimation sends x^0..x^{K-1} only; control x^0..x^K; no verdict rounds
        per = {}
        for i, o in sent:
            per.setdefault((i, o.phase), []).append(o.iteration)
        assert all(sorted(per[(i, PHASE_ESTIMATION)]) == [0, 1, 2] for i in range(6))
        assert all(sorted(per[(i, PHASE_CONTROL)]) == [0, 1, 2, 3, 4] for i in range(6))


def test_without_final_exchange_finish_gets_none_and_late_copies_are_dropped():
    ms, ags = _network(k_est=2, k_ctrl=2, final=False)
    dones, _ = _run(ms, ags, 0, np.random.default_rng(3))
    assert all(d.reason == '' for d in dones.values()) and ags[0].final_X is None
    # a copy of a finished round is late, one of the next cycle is buffered
    b = ms[0].buffer
    late = b.late
    ms[0].receive(1, 0, PHASE_CONTROL, 0, np.ones(2), 0.0)
    assert b.late == late + 1
    ms[0].receive(1, 1, PHASE_ESTIMATION, 0, np.ones(2), 0.0)
    assert ms[0].max_cycle_seen == 1 and b.missing((1, PHASE_ESTIMATION, 0)) == [5]
    ms[0].receive(1, 1, PHASE_ESTIMATION, 0, np.ones(3), 0.0)        # wrong length
    assert b.malformed == 1


def test_dead_agent_abort_floods_with_the_root_cause():
    ms, ags = _network()
    rng = np.random.default_rng(5)
    _run(ms, ags, 0, rng)
    dead = 2
    dones, _ = _run(ms, ags, 1, rng, drop={dead})
    assert dead in dones or not dones           # the dead one may finish nothing
    queue = []
    for j in RING[dead]:
        out, fin = ms[j].check_timeout(0.5, silent=[dead])
        assert fin[0].result is None and fin[0].reason == f'silent neighbour v{dead}'
        assert out[0].iteration == ABORT_ITERATION and out[0].x.tolist() == [dead]
        queue += [(j, o) for o in out]
    reasons = {j: f'silent neighbour v{dead}' for j in RING[dead]}
    while queue:
        i, o = queue.pop(0)
        for j in RING[i]:
            if j == dead:
                continue
            out, fin = ms[j].receive(i, o.cycle, o.phase, o.iteration, o.x, 0.6)
            queue += [(j, oo) for oo in out]
            for d in fin:
                reasons[j] = d.reason
                assert d.causes == (dead,)
    assert sorted(reasons) == [j for j in range(6) if j != dead]
    assert all(f'v{dead}' in r for r in reasons.values()), reasons
    assert 'neighbour v0 aborted cycle 1 (cause: v2)' in reasons.values() or \
        'neighbour v4 aborted cycle 1 (cause: v2)' in reasons.values()
    assert not any(m.active for k, m in enumerate(ms) if k != dead)


def test_round_timeout_and_agent_abort_and_hold_reason():
    ms, ags = _network()
    ms[0].start(0, ags[0], 0.0)
    assert ms[0].check_timeout(0.9) == ([], [])
    out, fin = ms[0].check_timeout(1.1)
    assert fin[0].reason == 'consensus incomplete: no estimation round 0 of cycle 0 from v5, v1 ' \
                            'within 1.00 s'
    assert out[0].iteration == ABORT_ITERATION and set(out[0].x) == {1.0, 5.0}
    # an agent that cannot set up its problem aborts and names itself
    ms2, ags2 = _network(agent_kw={3: {'fail_in': PHASE_CONTROL}})
    dones, _ = _run(ms2, ags2, 0, np.random.default_rng(1))
    assert dones[3].reason == 'bad problem' and dones[3].causes == (3,)
    assert dones[3].iterations == (3, 0)
    assert all('(cause: v3)' in dones[j].reason for j in range(6) if j != 3), dones
    # a hold reason starts and aborts the cycle; the neighbours hold naming this agent
    ms3, ags3 = _network()
    dones, _ = _run(ms3, ags3, 4, np.random.default_rng(2), hold={1: 'stale measurement'})
    assert dones[1].reason == 'stale measurement'
    assert all(dones[j].result is None and 'v1' in dones[j].reason for j in range(6) if j != 1)
    with pytest.raises(ValueError, match='cycle 4 is not after the current cycle 4'):
        ms3[1].start(4, ags3[1], 0.0)


def test_late_agent_joins_the_neighbours_cycle_without_announcing():
    ms, ags = _network()
    ms[0].start(3, ags[0], 0.0)
    out, fin = ms[0].receive(1, 5, PHASE_ESTIMATION, 0, np.ones(2), 0.1)
    assert fin and 'already in cycle 5' in fin[0].reason and not out
    assert ms[0].max_cycle_seen == 5


def test_verdict_flooding_makes_everyone_hold_when_one_agent_disagrees():
    for ok3, expect_hold in ((False, True), (True, False)):
        ms, ags = _network(verdict_rounds=3, agent_kw={3: {'ok': ok3}})
        dones, sent = _run(ms, ags, 0, np.random.default_rng(4))
        assert sorted(dones) == list(range(6))
        reasons = {i: d.reason for i, d in dones.items()}
        if expect_hold:
            assert reasons[3] == 'my verdict: no'
            assert all(r == 'consensus failed at another vertex (flooded verdict)'
                       for i, r in reasons.items() if i != 3), reasons
        else:
            assert all(r == '' for r in reasons.values())
        assert all(d.result is not None for d in dones.values())
        assert sorted({o.iteration for _, o in sent if o.phase == PHASE_VERDICT}) == [0, 1, 2]


def test_bad_machine_parameters_rejected():
    with pytest.raises(ValueError, match='round_timeout must be positive'):
        RoundMachine(0, [1], round_timeout=0.0)
    with pytest.raises(ValueError, match='needs at least one neighbour'):
        RoundMachine(0, [])
    with pytest.raises(ValueError, match='verdict_rounds must be >= 0'):
        RoundMachine(0, [1], verdict_rounds=-1)


class ScaledAverager(Averager):
    """An Averager whose verdict also carries a safe scale and sync values (finish's 4th and 5th
    results)."""

    def __init__(self, *a, scale=1.0, sync=None, **kw):
        super().__init__(*a, **kw)
        self.scale, self.sync = scale, sync

    def finish(self, X):
        res, ok, reason = super().finish(X)
        return res, ok, reason, self.scale, self.sync


def test_verdict_floods_the_smallest_scale_and_the_largest_sync_values():
    """On the 6-ring (diameter 3) the verdict rounds give every agent the minimum of the scales
    and the element-wise maximum of the sync values, independent of message order; an agent
    without sync values contributes nothing (SYNC_NONE)."""
    from admm_node.rounds import SYNC_LEN, SYNC_NONE
    rng = np.random.default_rng(7)
    scales = rng.uniform(0.2, 1.0, 6)
    syncs = [None if i == 2 else rng.normal(size=SYNC_LEN) for i in range(6)]
    ms = [RoundMachine(i, RING[i], nv=2, round_timeout=1.0, verdict_rounds=3,
                       name=lambda j: f'v{j}', agent_word='vertex') for i in range(6)]
    ags = [ScaledAverager(i, 2, 3, 4, scale=scales[i], sync=syncs[i]) for i in range(6)]
    dones, _ = _run(ms, ags, 0, rng)
    expect = np.max([s for s in syncs if s is not None], axis=0)
    for d in dones.values():
        assert d.reason == '' and d.scale == pytest.approx(scales.min())
        np.testing.assert_array_equal(d.sync, expect)
    # nobody with sync values: the neutral element everywhere
    ags = [ScaledAverager(i, 2, 3, 4) for i in range(6)]
    ms = [RoundMachine(i, RING[i], nv=2, round_timeout=1.0, verdict_rounds=3) for i in range(6)]
    dones, _ = _run(ms, ags, 0, rng)
    assert all(np.all(d.sync == SYNC_NONE) and d.scale == 1.0 for d in dones.values())


def test_silent_abort_names_every_silent_neighbour_and_blames_the_awaited_one():
    """A round that has its first neighbour's message and waits for the second: both fall silent.
    The abort names both (the first is as lost), its causes are only the awaited one, and a
    silent non-neighbour is not named; with only the first silent the round keeps waiting."""
    ms = [RoundMachine(0, [1, 2], nv=2, round_timeout=1.0, name=lambda j: f'v{j}')]
    ag = Averager(0, 2, 3, 4, True)
    out, fin = ms[0].start(0, ag, 0.0)
    assert out and not fin
    key = ms[0].key
    ms[0].receive(1, key[0], key[1], key[2], np.ones(2), 0.1)
    assert ms[0].buffer.missing(key) == [2]
    assert ms[0].check_timeout(0.5, silent=[1]) == ([], [])         # v1 already delivered
    out, fin = ms[0].check_timeout(0.6, silent=[1, 2, 4])
    assert fin[0].result is None and fin[0].reason == 'silent neighbour v1, v2'
    assert fin[0].causes == (2,) and out[0].x.tolist() == [2.0]


def test_apply_time_is_the_latest_start_plus_a_period_or_the_latest_finish_plus_the_lead():
    from admm_node.rounds import SYNC_LEN, SYNC_NONE, SYNC_T_FINISH, SYNC_T_START, apply_time
    sync = np.full(SYNC_LEN, SYNC_NONE)
    sync[SYNC_T_START], sync[SYNC_T_FINISH] = 10.0, 10.04
    assert apply_time(sync, 0.1, 0.05) == pytest.approx(10.1)      # on time: start + period
    sync[SYNC_T_FINISH] = 10.08
    assert apply_time(sync, 0.1, 0.05) == pytest.approx(10.13)     # late: finish + lead
    assert apply_time(None, 0.1, 0.05) is None
    sync[SYNC_T_START] = SYNC_NONE                                # not flooded by anyone
    assert apply_time(sync, 0.1, 0.05) is None


def test_apply_time_given_the_clock_drops_a_past_or_implausible_time():
    from admm_node.rounds import apply_time, verdict_sync
    sync = verdict_sync(10.0, 10.04)
    assert apply_time(sync, 0.1, 0.05, now=10.05) == pytest.approx(10.1)
    assert apply_time(sync, 0.1, 0.05, now=10.1) is None             # passed: on arrival
    # a time a nanosecond ahead (the float sum of start and period) rounds onto the clock in a
    # message: passed as well
    assert apply_time(verdict_sync(0.7000000001, 0.74), 0.1, 0.05, now=0.8) is None
    assert apply_time(sync, 0.1, 0.05, now=10.1 - 2e-4) == pytest.approx(10.1)
    assert apply_time(verdict_sync(1e6, 1e6), 0.1, 0.05, now=10.05) is None   # a faulty clock
    assert verdict_sync(None, None) is None
    user = verdict_sync(None, None, user=[3.0, -3.0, -1.5])
    assert apply_time(user, 0.1, 0.05) is None                        # no command times
