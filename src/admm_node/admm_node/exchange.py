"""ROS transport of the synchronous consensus-ADMM rounds (shared by admm_node and roller_node).

The round logic is pure and lives in :mod:`admm_node.rounds`
(:class:`~admm_node.rounds.RoundMachine`: round keys, buffering, late/duplicate drop, abort markers
with root causes, verdict flooding). :class:`AdmmExchange` only moves its messages over rclpy:

- every agent (in the namespace ``<collective>/<agent>``) publishes on its own topic
  ``<collective>/<agent>/admm`` (truss_msgs/AdmmExchange, QoS
  ``truss_util.qos.QOS_ADMM``, plus an AUTOMATIC liveliness lease when ``liveliness_lease > 0``)
  and subscribes to its neighbours' topics;
- messages are *serialized* on both sides (``raw=True`` subscriptions, ``publish(bytes)``, the
  fixed-layout CDR codec :class:`admm_node.wire.Encoder` / :class:`~admm_node.wire.Decoder`), so
  a round never builds Python message objects; ``x`` is decoded with ``np.frombuffer`` and copied
  once, into the row of its round's matrix;
- only the owner speaks on its topic: the neighbours' topics are owner-filtered subscriptions
  (:class:`admm_node.owned_topics.OwnedTopics`, shared with the node's command topics when the
  node passes its own): each message arrives with its publisher's GID and is dropped and counted
  (``stats.foreign``, reported to ``on_foreign``) unless the ROS graph attributes that publisher
  to the neighbour's own node (graph read every second and on every unknown GID, rate-limited);
  messages of a GID the graph has not attributed to any node yet (a restarted neighbour's first
  samples) are held back in order until it has;
- what the owner sends is checked (:class:`admm_node.sender_faults.MessageCheck`: CDR, sender
  id, the cycle within a few cycles of the receiver's clock cycle, lengths, finite and plausible
  values; a round not after the last one it sent, i.e. a replay): a bad message is dropped,
  counted (``stats.faulty``) and reported to
  ``on_fault(j, reason)``, the node holds while the neighbour is faulty; everything else goes to
  ``machine.receive`` and whatever the machine wants sent is published at once, inside the
  subscription callback (event-driven, no polling);
- in an ``agent_container`` (a :class:`admm_node.local_bus.LocalBus` given), the rounds of
  co-located neighbours come directly, past the message checks (they crossed no process
  boundary, :meth:`AdmmExchange.local_receiver`), and the DDS subscriptions to them are dropped;
  the own rounds are published only while a reader outside the process's bus is matched
  (another process's neighbour, a recorder; asked at each cycle start, :meth:`begin_cycle`);
- silent neighbours: QoS liveliness events (``not_alive``) and, through ``machine.check_timeout``
  called by :meth:`check` from the node's timer, rounds that wait longer than the machine's
  ``round_timeout`` (on the ``now`` clock the node gives: node clock or wall clock).

Finished cycles go to ``on_done(done)`` (:class:`admm_node.rounds.Done`); the node holds (zero
commands) instead of moving on a partial consensus whenever ``done.reason`` is not empty.

Executors: both ``SingleThreadedExecutor`` and ``rclpy.experimental.EventsExecutor`` work; the
events executor costs far less CPU per message (see README, ``bench/bench_admm.py``).
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Optional

from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.qos import LivelinessPolicy, QoSProfile

from truss_msgs.msg import AdmmExchange as AdmmMsg
from truss_util import topics
from truss_util.qos import QOS_ADMM
from truss_util.stamps import nanoseconds_reader, seconds_reader

from . import wire
from .local_bus import LocalBus
from .owned_topics import OwnedTopics
from .owner_filter import Owner
from .rounds import PHASE_CONTROL, PHASE_ESTIMATION, PHASE_VERDICT, RoundKey, RoundMachine
from .sender_faults import MessageCheck

__all__ = ['AdmmExchange', 'ExchangeStats', 'publisher_qos', 'admm_topic', 'RoundKey',
           'PHASE_ESTIMATION', 'PHASE_CONTROL', 'PHASE_VERDICT']


def admm_topic(agent_name: str, namespace: str = '/') -> str:
    """``<namespace>/<agent>/admm`` (``/vertex_<i>/admm`` or ``/module_<i>/admm`` in a collective
    at the root namespace)."""
    return topics.fq(f'{agent_name}/admm', namespace)


def publisher_qos(lease: float) -> QoSProfile:
    """QOS_ADMM with an AUTOMATIC liveliness lease of ``lease`` s (0: QOS_ADMM unchanged).

    The exchange's subscribers request the same lease, so every AdmmExchange endpoint with the
    same ``liveliness_lease`` is compatible (a writer must offer a lease <= the requested one).
    """
    if lease <= 0:
        return QOS_ADMM
    return QoSProfile(history=QOS_ADMM.history, depth=QOS_ADMM.depth,
                      reliability=QOS_ADMM.reliability, durability=QOS_ADMM.durability,
                      liveliness=LivelinessPolicy.AUTOMATIC,
                      liveliness_lease_duration=Duration(seconds=lease))


@dataclass
class ExchangeStats:
    """Counters of the transport (the round counters are in ``machine.buffer``)."""

    received: int = 0       # messages handed to the machine
    foreign: int = 0        # from a publisher the graph does not attribute to the topic's owner
    faulty: int = 0         # from the owner, but bad (MessageCheck, replays)
    sent: int = 0

    @property
    def malformed(self) -> int:
        """Messages dropped for their content (the owner's bad messages)."""
        return self.faulty


class AdmmExchange:
    """One agent's rclpy side of the synchronous exchange.

    Parameters
    ----------
    node : rclpy.node.Node
    agent_name : str
        Own agent name (``vertex_2``, ``module_5``): topic and ``sender`` field.
    agent_id : int
        Own index (``sender_id``).
    neighbours : mapping int -> str
        Neighbour index -> agent name (must be the machine's neighbours).
    machine : RoundMachine
    on_done : callable
        ``on_done(done)`` for every finished (or aborted) cycle.
    liveliness_lease : float
        Lease offered by the own publisher and requested by the subscriptions (0: off).
    now : callable, optional
        Clock of the round timeouts in seconds (default: the node clock).
    on_heard : callable, optional
        ``on_heard(j)`` for every accepted message of neighbour ``j`` (e.g. a silence monitor).
    callback_group : optional
        rclpy callback group of the subscriptions.
    owner_node : str
        Node name of every agent (in its namespace ``<collective>/<agent>``): the owner of the
        agent's ``admm`` topic.
    check : MessageCheck, optional
        What an owner may send (default: ``MessageCheck(machine.nv, ...)``, no cycle check
        unless ``cycle_clock`` is given).
    cycle_clock : callable, optional
        ``cycle_clock()``: the receiver's clock cycle ``floor(t / period)`` (None while the
        clock is not running).
    on_fault : callable, optional
        ``on_fault(j, reason)`` for every bad message of neighbour ``j``'s owner.
    on_foreign : callable, optional
        ``on_foreign(j, gid)`` for every message on ``j``'s topic from a foreign publisher.
    owner_refresh : float
        Least wall time between two graph reads of one topic caused by unknown GIDs [s] (of the
        exchange's own :class:`OwnedTopics`; unused with ``owned``).
    owned : OwnedTopics, optional
        The node's owner-filtered subscriptions to add the neighbours' topics to (its
        ``dropped`` then counts the ADMM and the other owned topics); default: the exchange's
        own.
    local_bus : LocalBus, optional
        The process's in-process hand-off (:mod:`admm_node.local_bus`; an ``agent_container``
        passes one to all its nodes): the exchange registers its topic there, and once the bus
        links it, receives its co-located neighbours' rounds directly instead of through DDS and
        publishes only while a reader outside the bus is matched.
    """

    def __init__(self, node, agent_name: str, agent_id: int, neighbours: Mapping[int, str],
                 machine: RoundMachine, on_done: Callable, *, liveliness_lease: float = 0.5,
                 now: Optional[Callable[[], float]] = None,
                 on_heard: Optional[Callable[[int], None]] = None, callback_group=None,
                 owner_node: str = topics.ROLLER_NODE, check: Optional[MessageCheck] = None,
                 cycle_clock: Optional[Callable[[], Optional[int]]] = None,
                 on_fault: Optional[Callable[[int, str], None]] = None,
                 on_foreign: Optional[Callable[[int, bytes], None]] = None,
                 owner_refresh: float = 0.05, owned: Optional[OwnedTopics] = None,
                 local_bus: Optional[LocalBus] = None) -> None:
        if not neighbours:
            raise ValueError(f'{agent_name}: an ADMM agent needs at least one neighbour')
        if set(int(j) for j in neighbours) != set(machine.neighbours):
            raise ValueError(f'{agent_name}: neighbours {sorted(neighbours)} differ from the '
                             f'round machine\'s {sorted(machine.neighbours)}')
        if not (liveliness_lease >= 0 and math.isfinite(liveliness_lease)):
            raise ValueError(f'{agent_name}: liveliness_lease must be >= 0 s, got '
                             f'{liveliness_lease}')
        self.node = node
        self.agent_name = agent_name
        self.agent_id = int(agent_id)
        self.machine = machine
        self.on_done = on_done
        self.on_heard = on_heard
        self.on_fault = on_fault
        self.on_foreign = on_foreign
        self.cycle_clock = cycle_clock
        n_agents = max(max(neighbours), int(agent_id)) + 1
        self.check_msg = check or MessageCheck(machine.nv or 1, n_agents)
        self.neighbour_ids = tuple(sorted(int(j) for j in neighbours))
        self.neighbour_names = {int(j): str(n) for j, n in neighbours.items()}
        self.stats = ExchangeStats()
        self._not_alive: set[int] = set()
        if now is None:
            now = seconds_reader(node.get_clock())
        self._now = now
        if machine.clock is None:
            machine.clock = now
        self._clock_ns = nanoseconds_reader(node.get_clock())
        self._use_wall_stamp = not node.get_parameter('use_sim_time').value \
            if node.has_parameter('use_sim_time') else True
        self._enc = wire.Encoder(agent_name, self.agent_id)
        shared = topics.collective_namespace(node.get_namespace())   # the agents' namespaces
        self.publisher = node.create_publisher(
            AdmmMsg, admm_topic(agent_name, shared), publisher_qos(liveliness_lease),
            event_callbacks=PublisherEventCallbacks())
        self.topics = {j: admm_topic(self.neighbour_names[j], shared) for j in self.neighbour_ids}
        self._own_owned = owned is None
        self.owned = OwnedTopics(node, refresh_interval=owner_refresh) if owned is None else owned
        self.owners = self.owned.filter
        # the last round (cycle, phase, iteration) each neighbour's owner sent: a correct agent's
        # rounds only increase, so an older or equal one is a replay (or a second publisher
        # posing as the owner); forgotten when the owner's publishers change (a restart)
        self._last_key: dict[int, Optional[tuple]] = {j: None for j in self.neighbour_ids}
        self._bus = local_bus
        self._local_readers: list[Callable] = []     # co-located neighbours' receivers
        self._outside_readers = True      # a reader outside the bus was matched at cycle start
        self.local_neighbours: set[int] = set()       # neighbours whose rounds come by the bus
        self._subs: dict[int, object] = {}            # neighbour -> its DDS subscription
        sub_qos = publisher_qos(liveliness_lease)
        for j in self.neighbour_ids:
            name = self.neighbour_names[j]
            cbs = SubscriptionEventCallbacks(
                liveliness=lambda ev, j=j: self._on_liveliness(j, ev)) if liveliness_lease > 0 \
                else None
            self._subs[j] = self.owned.subscribe_raw(
                AdmmMsg, self.topics[j], Owner(topics.fq(name, shared), owner_node),
                self._make_callback(j, wire.Decoder(name)), sub_qos,
                on_foreign=lambda gid, j=j: self._foreign(j, gid),
                on_owners_changed=lambda j=j: self._last_key.__setitem__(j, None),
                event_callbacks=cbs, callback_group=callback_group)
        self.own_topic = self.publisher.topic_name
        if local_bus is not None:
            local_bus.register(self)

    @property
    def subscriptions(self) -> list:
        """The DDS subscriptions to the neighbours' topics (not to those linked by the bus), in
        neighbour order."""
        return list(self._subs.values())

    # -- the in-process hand-off (admm_node.local_bus) --------------------------------------------
    @property
    def neighbour_topics(self) -> dict[int, str]:
        """Neighbour id -> its fully qualified ``admm`` topic."""
        return dict(self.topics)

    def local_receiver(self, j: int) -> Callable:
        """What the bus calls with neighbour ``j``'s rounds: ``fn(cycle, phase, iteration, x)``.

        A co-located neighbour's round goes to the machine without the plausibility and replay
        checks of :meth:`_accept`: it was made by this process's own code from vectors that
        passed them (or, for the neighbour's own copy, its copy guard,
        :class:`admm_node.agreement.AgreedPhases`), it crossed no process boundary, and a round
        machine only ever sends increasing rounds. Those checks guard what comes through DDS;
        run per message on the bus they were about a fifth of a packed collective's CPU.
        """
        receive, handle, stats = self.machine.receive, self.handle, self.stats

        def accept_local(cycle: int, phase: int, it: int, x) -> None:
            stats.received += 1
            if self.on_heard is not None:
                self.on_heard(j)
            handle(*receive(j, cycle, phase, it, x, None))
        return accept_local

    def add_local_reader(self, fn: Callable) -> None:
        """A co-located neighbour's receiver: every round sent from now on goes to it."""
        self._local_readers.append(fn)

    def drop_remote(self, j: int) -> None:
        """Neighbour ``j``'s rounds come by the bus: destroy its DDS subscription."""
        sub = self._subs.pop(j, None)
        if sub is not None:
            self.owned.destroy_subscription(sub)
        self.local_neighbours.add(int(j))

    # -- sending ------------------------------------------------------------------------------
    def _stamp(self) -> tuple[int, int]:
        ns = time.time_ns() if self._use_wall_stamp else self._clock_ns()
        return divmod(ns, 1_000_000_000)

    def send(self, outs: Sequence) -> None:
        """Publish the machine's outgoing messages (:class:`admm_node.rounds.Out`)."""
        if not outs:
            return
        self.stats.sent += len(outs)
        readers = self._local_readers
        if not readers or self._outside_readers:
            sec, nsec = self._stamp()
            enc, pub = self._enc.encode, self.publisher.publish
            for o in outs:
                pub(enc(o.cycle, o.phase, o.iteration, o.x, o.primal, o.dual, o.converged, sec,
                        nsec))
        if readers:
            post = self._bus.post
            for o in outs:
                args = (o.cycle, o.phase, o.iteration, o.x)
                for r in readers:
                    post(r, args)
            self._bus.drain()

    def handle(self, outs: Sequence, dones: Sequence) -> None:
        """Publish ``outs``, then report every finished cycle to ``on_done``."""
        self.send(outs)
        for d in dones:
            self.on_done(d)

    # -- driving the machine ------------------------------------------------------------------
    def begin_cycle(self) -> None:
        """Call before each cycle's first round (:meth:`start` does): with co-located readers,
        whether to publish at all is asked of the graph once per cycle, not per round (a reader
        that appears mid-cycle gets the next cycle's rounds)."""
        if self._local_readers:
            self._outside_readers = self.publisher.get_subscription_count() > 0

    def start(self, cycle: int, agent, hold_reason: str = '', causes=None) -> None:
        """Start ``cycle`` with ``agent`` (see :meth:`RoundMachine.start`)."""
        self.begin_cycle()
        self.handle(*self.machine.start(cycle, agent, self._now(), hold_reason, causes))

    def abort(self, reason: str, causes: Sequence[int] = ()) -> None:
        self.handle(*self.machine.abort(reason, causes))

    def check(self, silent: Sequence[int] = ()) -> None:
        """Timeout / silence check (call from a timer): aborts the running cycle when a
        neighbour it waits for lost liveliness or is in ``silent``, or the round timed out."""
        s = set(silent) | self._not_alive
        self.handle(*self.machine.check_timeout(self._now(), sorted(s)))

    # -- receiving ----------------------------------------------------------------------------
    def refresh_owners(self, j: Optional[int] = None) -> None:
        """Read the graph's publishers of every neighbour's topic (or of neighbour ``j``'s) into
        the owner filter (the owned topics' timer does it every second)."""
        for k in ([j] if j is not None else self.neighbour_ids):
            if k not in self.local_neighbours:
                self.owned.refresh(self.topics[k])

    def foreign_text(self, j: int, gid: bytes) -> str:
        """Log line of a message on neighbour ``j``'s topic from the foreign publisher ``gid``."""
        return self.owned.foreign_text(self.topics[j], gid, self.agent_name)

    def _foreign(self, j: int, gid: bytes) -> None:
        self.stats.foreign += 1
        if self.on_foreign is not None:
            self.on_foreign(j, gid)

    def _fault(self, j: int, reason: str) -> None:
        self.stats.faulty += 1
        if self.on_fault is not None:
            self.on_fault(j, reason)

    def _on_liveliness(self, j: int, ev) -> None:
        if ev.alive_count == 0 and ev.not_alive_count > 0:
            self._not_alive.add(j)
        elif ev.alive_count > 0:
            self._not_alive.discard(j)

    def _make_callback(self, j: int, decoder: wire.Decoder):
        decode = decoder.decode_round
        malformed = wire.WireError
        accept = self._accept

        def on_owner(raw: bytes) -> None:
            try:
                sid, cycle, phase, it, x = decode(raw)
            except malformed as exc:
                self._fault(j, str(exc))
                return
            if sid != j:
                self._fault(j, f'sender_id {sid} on the topic of agent {j}')
                return
            accept(j, cycle, phase, it, x)
        return on_owner

    def _accept(self, j: int, cycle: int, phase: int, it: int, x) -> None:
        """Neighbour ``j``'s round message (from its owner, by DDS or the bus): checked, then
        given to the machine."""
        cycle_clock = self.cycle_clock
        why = self.check_msg.check(cycle, phase, it, x,
                                   cycle_clock() if cycle_clock is not None else None,
                                   self.machine.cycle)
        if why:
            self._fault(j, why)
            return
        self.stats.received += 1
        if self._not_alive:
            self._not_alive.discard(j)
        if self.on_heard is not None:
            self.on_heard(j)
        key = (cycle, phase, it)
        last = self._last_key[j]
        if last is not None and key <= last:
            self._fault(j, f'replayed round (cycle {cycle}, phase {phase}, iteration {it}; '
                           f'after cycle {last[0]}, phase {last[1]}, iteration {last[2]})')
            return
        self._last_key[j] = key
        self.handle(*self.machine.receive(j, cycle, phase, it, x, None))

    def local_word(self) -> str:
        """``'3 in this process'`` or ``'none in this process'`` (for log lines)."""
        n = len(self.local_neighbours)
        return f'{n if n else "none"} in this process'

    def not_alive(self) -> list[int]:
        """Neighbours whose publisher lost liveliness (QoS event)."""
        return sorted(self._not_alive)

    def matched(self) -> bool:
        """Every neighbour's publisher is matched and every neighbour subscribes to us."""
        return (all(s.get_publisher_count() > 0 for s in self.subscriptions)
                and self.publisher.get_subscription_count() >= len(self.subscriptions))

    def destroy(self) -> None:
        for s in self._subs.values():
            self.owned.destroy_subscription(s)
        self._subs.clear()
        if self._own_owned:
            self.owned.destroy()
        self.node.destroy_publisher(self.publisher)
