"""The in-process hand-off of ADMM rounds (admm_node.local_bus): linking and delivery order.

The members here are minimal stand-ins for :class:`admm_node.exchange.AdmmExchange` (the edge of
this unit); the real exchanges on the bus are exercised by ``tests/roller/test_roller_packing.py``
(packed with the bus and unpacked collectives move bit for bit alike).
"""
from __future__ import annotations

import pytest

from admm_node.local_bus import LocalBus


class Member:
    """Owns ``/<name>/admm``, subscribes to its neighbours' topics."""

    def __init__(self, bus, name, neighbours, log):
        self.bus, self.name, self.log = bus, name, log
        self.own_topic = f'/{name}/admm'
        self.neighbour_topics = {j: f'/{n}/admm' for j, n in neighbours.items()}
        self.readers, self.dropped = [], []
        self.depth = 0

    def local_receiver(self, j):
        return lambda *msg: self.receive(j, msg)

    def add_local_reader(self, fn):
        self.readers.append(fn)

    def drop_remote(self, j):
        self.dropped.append(j)

    def send(self, msg):
        for r in self.readers:
            self.bus.post(r, msg)
        self.bus.drain()

    def receive(self, j, msg):
        self.depth += 1
        assert self.depth == 1, 'delivered recursively'
        self.log.append((self.name, j, msg))
        if msg[0] < 2:                       # answer twice: a chain through the bus
            self.send((msg[0] + 1,))
        self.depth -= 1


def test_link_connects_co_located_neighbours_only_and_drops_their_remote_subscriptions():
    bus, log = LocalBus(), []
    a = Member(bus, 'module_0', {1: 'module_1', 2: 'module_2'}, log)
    b = Member(bus, 'module_1', {0: 'module_0', 2: 'module_2'}, log)
    for m in (a, b):
        bus.register(m)
    assert bus.link() == 2                   # module_2 lives in another process
    assert a.dropped == [1] and b.dropped == [0]
    assert len(a.readers) == 1 and len(b.readers) == 1


def test_delivery_is_first_in_first_out_and_never_recursive():
    bus, log = LocalBus(), []
    names = ['module_0', 'module_1', 'module_2']
    ms = [Member(bus, n, {k: names[k] for k in range(3) if k != i}, log)
          for i, n in enumerate(names)]
    for m in ms:
        bus.register(m)
    assert bus.link() == 6
    ms[0].send((0,))
    # breadth first: both neighbours get round 0 before anyone gets round 1
    assert [(n, r[0]) for n, _, r in log[:2]] == [('module_1', 0), ('module_2', 0)]
    rounds = [r[0] for _, _, r in log]
    assert rounds == sorted(rounds)
    assert len(log) == 2 + 4 + 8 and bus.delivered == len(log)


def test_a_second_owner_of_a_topic_is_refused():
    bus, log = LocalBus(), []
    bus.register(Member(bus, 'module_0', {1: 'module_1'}, log))
    with pytest.raises(ValueError, match='module_0/admm: two agents of this process publish'):
        bus.register(Member(bus, 'module_0', {2: 'module_2'}, log))


def test_a_failing_receiver_leaves_the_bus_usable():
    bus = LocalBus()
    seen = []

    def boom(x):
        raise RuntimeError('receiver failed')

    bus.post(seen.append, (1,))
    bus.post(boom, (2,))
    bus.post(seen.append, (3,))
    with pytest.raises(RuntimeError, match='receiver failed'):
        bus.drain()
    assert seen == [1]
    bus.drain()                              # what was queued behind the failure
    assert seen == [1, 3]
