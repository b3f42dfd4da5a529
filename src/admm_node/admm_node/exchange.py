"""Synchronous consensus-ADMM rounds over ROS topics (shared by admm_node and roller_node).

Every agent publishes its vector on its own topic ``/<agent>/admm`` (truss_msgs/AdmmExchange,
QoS ``truss_sim.qos.QOS_ADMM`` plus an AUTOMATIC liveliness lease) and subscribes to its
neighbours' topics. A round is identified by ``RoundKey(cycle, phase, iteration)``; a message
carries ``x^k`` of its sender for round ``k``. The receiver

- keeps messages of the round it waits for and of later rounds (a neighbour is at most one round
  ahead in a synchronous scheme);
- drops *late* messages (a round it has already completed) and *duplicates* (a second message
  from the same sender for the same round), counting both;
- drops malformed messages (bad CDR, wrong length, NaN/inf, unknown sender), counting them;
- works on serialized messages (``raw=True`` subscriptions, ``publish(bytes)``, the CDR codec in
  :mod:`admm_node.wire`), so a round never builds Python message objects;
- reports a *silent* neighbour: no message for the awaited round ``timeout`` seconds (node
  clock) after the round began, or its publisher lost liveliness (QoS liveliness event).

The caller holds (zero commands) instead of moving on a partial consensus.

Two levels of API:

- :class:`AdmmExchange`: publish / ready / take for one round, silent-neighbour detection;
- :class:`PhaseRunner`: runs ``K`` iterations of an :class:`admm_node.consensus.Agent`
  event-driven (the step runs inside the subscription callback as soon as the round is
  complete, no polling), calls ``on_done(x)`` or ``on_fail(reason, silent)``; call
  :meth:`PhaseRunner.check` from a timer for the timeouts.

Use with a ``SingleThreadedExecutor`` or, faster, ``rclpy.experimental.EventsExecutor``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping, NamedTuple, Optional

import numpy as np
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.qos import LivelinessPolicy, QoSProfile

from truss_msgs.msg import AdmmExchange as AdmmMsg
from truss_sim.qos import QOS_ADMM

from . import wire

__all__ = ['RoundKey', 'AdmmExchange', 'PhaseRunner', 'ExchangeStats', 'publisher_qos',
           'PHASE_ESTIMATION', 'PHASE_CONTROL', 'admm_topic']

PHASE_ESTIMATION = AdmmMsg.PHASE_ESTIMATION
PHASE_CONTROL = AdmmMsg.PHASE_CONTROL


def admm_topic(agent_name: str) -> str:
    """``/<agent>/admm`` (``/vertex_<i>/admm`` or ``/module_<i>/admm``, CONVENTIONS.md)."""
    return f'/{agent_name}/admm'


class RoundKey(NamedTuple):
    """Identifies a synchronous round; ordered lexicographically."""

    cycle: int
    phase: int
    iteration: int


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
    """Counters of the receiver."""

    received: int = 0
    late: int = 0
    duplicate: int = 0
    malformed: int = 0
    rounds: int = 0


class AdmmExchange:
    """One agent's side of the synchronous exchange.

    Parameters
    ----------
    node : rclpy.node.Node
    agent_name : str
        Own agent name (``vertex_2``), used for the topic and the ``sender`` field.
    agent_id : int
        Own index (``sender_id``).
    neighbours : mapping int -> str
        Neighbour index -> agent name. ``take`` returns vectors in ascending index order.
    nv : int
        Length of the exchanged vector.
    timeout : float
        Seconds (node clock) after the start of a round before a missing neighbour is silent.
    liveliness_lease : float
        Lease offered by the own publisher (0 disables liveliness).
    on_message : callable, optional
        ``on_message()`` after every accepted message (used by :class:`PhaseRunner`).
    callback_group : optional
        rclpy callback group for the subscriptions.
    """

    def __init__(self, node, agent_name: str, agent_id: int, neighbours: Mapping[int, str],
                 nv: int, *, timeout: float = 0.5, liveliness_lease: float = 0.5,
                 on_message: Optional[Callable[[], None]] = None, callback_group=None) -> None:
        if not neighbours:
            raise ValueError(f'{agent_name}: an ADMM agent needs at least one neighbour')
        if not (timeout > 0):
            raise ValueError(f'{agent_name}: timeout must be > 0 s, got {timeout}')
        self.node = node
        self.agent_name = agent_name
        self.agent_id = int(agent_id)
        self.neighbour_ids = tuple(sorted(int(j) for j in neighbours))
        self.neighbour_names = {int(j): str(n) for j, n in neighbours.items()}
        self._index = {j: k for k, j in enumerate(self.neighbour_ids)}
        self.nv = int(nv)
        self.timeout = float(timeout)
        self.on_message = on_message
        self.stats = ExchangeStats()
        self._buf: dict[RoundKey, dict[int, np.ndarray]] = {}
        self._meta: dict[RoundKey, dict[int, tuple]] = {}
        self._done: Optional[RoundKey] = None        # last round taken
        self._awaited: Optional[RoundKey] = None
        self._round_start = None
        self._not_alive: set[int] = set()
        self.max_cycle_seen = -1
        self.publisher = node.create_publisher(
            AdmmMsg, admm_topic(agent_name), publisher_qos(liveliness_lease),
            event_callbacks=PublisherEventCallbacks())
        self.subscriptions = []
        # the readers request the same lease (fast DDS reports a writer's lost liveliness only to
        # readers that request a finite lease); compatible with any writer offering <= lease
        sub_qos = publisher_qos(liveliness_lease)
        for j in self.neighbour_ids:
            name = self.neighbour_names[j]
            cbs = SubscriptionEventCallbacks(
                liveliness=lambda ev, j=j: self._on_liveliness(j, ev))
            self.subscriptions.append(node.create_subscription(
                AdmmMsg, admm_topic(name), lambda raw, j=j: self._on_msg(j, raw), sub_qos,
                event_callbacks=cbs, callback_group=callback_group, raw=True))

    # -- sending ------------------------------------------------------------------------------
    def publish(self, key: RoundKey, x: np.ndarray, primal: float = 0.0, dual: float = 0.0,
                converged: bool = False) -> None:
        """Publish own ``x`` for round ``key`` (serialized directly, :mod:`admm_node.wire`)."""
        sec, nsec = divmod(self.node.get_clock().now().nanoseconds, 1_000_000_000)
        self.publisher.publish(wire.encode(
            self.agent_name, self.agent_id, key.cycle, key.phase, key.iteration, x, primal,
            dual, converged, sec, nsec))

    # -- receiving ----------------------------------------------------------------------------
    def _on_liveliness(self, j: int, ev) -> None:
        if ev.alive_count == 0 and ev.not_alive_count > 0:
            self._not_alive.add(j)
        elif ev.alive_count > 0:
            self._not_alive.discard(j)

    def _on_msg(self, j: int, raw: bytes) -> None:
        try:
            msg = wire.decode(raw)
        except wire.WireError:
            self.stats.malformed += 1
            return
        if msg.sender_id != j or msg.x.size != self.nv or not np.all(np.isfinite(msg.x)):
            self.stats.malformed += 1
            return
        key = RoundKey(msg.cycle, msg.phase, msg.iteration)
        self._not_alive.discard(j)
        if key.cycle > self.max_cycle_seen:
            self.max_cycle_seen = key.cycle
        if self._done is not None and key <= self._done:
            self.stats.late += 1
            return
        slot = self._buf.setdefault(key, {})
        if j in slot:
            self.stats.duplicate += 1
            return
        slot[j] = msg.x
        self._meta.setdefault(key, {})[j] = (msg.primal, msg.dual, msg.converged)
        self.stats.received += 1
        if self.on_message is not None:
            self.on_message()

    # -- rounds -------------------------------------------------------------------------------
    def expect(self, key: RoundKey) -> None:
        """Start waiting for round ``key`` (starts its timeout)."""
        self._awaited = key
        self._round_start = self.node.get_clock().now()

    @property
    def awaited(self) -> Optional[RoundKey]:
        return self._awaited

    def ready(self, key: Optional[RoundKey] = None) -> bool:
        """All neighbours' vectors of round ``key`` (default: the awaited round) are here."""
        key = self._awaited if key is None else key
        slot = self._buf.get(key)
        return slot is not None and len(slot) == len(self.neighbour_ids)

    def missing(self, key: Optional[RoundKey] = None) -> list[int]:
        """Neighbours whose vector of round ``key`` has not arrived."""
        key = self._awaited if key is None else key
        slot = self._buf.get(key, {})
        return [j for j in self.neighbour_ids if j not in slot]

    def take(self, key: Optional[RoundKey] = None) -> np.ndarray:
        """Neighbours' vectors of a complete round, shape (d, nv) in ascending neighbour order;
        the round (and every earlier one) is then closed: later copies count as late."""
        key = self._awaited if key is None else key
        slot = self._buf.pop(key)
        self._meta.pop(key, None)
        out = np.stack([slot[j] for j in self.neighbour_ids])
        self._done = key
        for k in [k for k in self._buf if k <= key]:
            self.stats.late += len(self._buf.pop(k))
            self._meta.pop(k, None)
        self.stats.rounds += 1
        return out

    def neighbour_residuals(self, key: Optional[RoundKey] = None) -> dict[int, tuple]:
        """(primal, dual, converged) reported by each neighbour for round ``key``."""
        key = self._awaited if key is None else key
        return dict(self._meta.get(key, {}))

    def silent(self) -> list[int]:
        """Neighbours that fell silent: liveliness lost, or missing from the awaited round more
        than ``timeout`` s after it began (node clock)."""
        out = set(self._not_alive)
        if self._awaited is not None and self._round_start is not None:
            waited = (self.node.get_clock().now() - self._round_start).nanoseconds * 1e-9
            if waited > self.timeout:
                out.update(self.missing())
        return sorted(out)

    def not_alive(self) -> list[int]:
        """Neighbours whose publisher lost liveliness (QoS event), awaited round or not."""
        return sorted(self._not_alive)

    def idle(self) -> None:
        """No round awaited (between phases): only liveliness can flag a neighbour."""
        self._awaited = None
        self._round_start = None

    def reset_rounds(self) -> None:
        """Abandon the awaited round (after a hold): forget buffered messages of its cycle and
        earlier ones; messages of later cycles are kept (neighbours that already moved on)."""
        if self._awaited is not None:
            for k in [k for k in self._buf if k.cycle <= self._awaited.cycle]:
                self._buf.pop(k)
                self._meta.pop(k, None)
        self._awaited = None
        self._round_start = None

    def destroy(self) -> None:
        for s in self.subscriptions:
            self.node.destroy_subscription(s)
        self.node.destroy_publisher(self.publisher)


class PhaseRunner:
    """Event-driven ADMM phase of ``iterations`` rounds for one agent over an exchange.

    ``start(cycle, agent)`` publishes ``x^0`` for round ``(cycle, phase, 0)``; whenever round k is
    complete the agent steps with the neighbours' ``x_j^k`` and publishes ``x^{k+1}`` for round
    k+1; after ``iterations`` steps ``on_done(x)`` is called. ``check()`` (from a timer) aborts
    with ``on_fail(reason, silent_ids)`` when a neighbour fell silent.

    Parameters
    ----------
    exchange : AdmmExchange
        Its ``on_message`` is set to this runner.
    phase : int
        ``PHASE_ESTIMATION`` or ``PHASE_CONTROL``.
    iterations : int
    on_done, on_fail : callables
    """

    def __init__(self, exchange: AdmmExchange, phase: int, iterations: int,
                 on_done: Callable[[np.ndarray], None],
                 on_fail: Callable[[str, list], None]) -> None:
        self.ex = exchange
        self.phase = int(phase)
        self.iterations = int(iterations)
        self.on_done = on_done
        self.on_fail = on_fail
        self.agent = None
        self.cycle = 0
        self.k = 0
        self.running = False
        self.last_result = None
        self.disagreement = 0.0
        prev = exchange.on_message

        def _hook() -> None:
            if prev is not None:
                prev()
            self._advance()
        exchange.on_message = _hook

    def start(self, cycle: int, agent) -> None:
        """Begin the phase of control cycle ``cycle`` with ``agent`` (its current ``x`` is x^0)."""
        self.agent = agent
        self.cycle = int(cycle)
        self.k = 0
        self.running = True
        key = RoundKey(self.cycle, self.phase, 0)
        self.ex.expect(key)
        self.ex.publish(key, agent.x)
        self._advance()

    def _advance(self) -> None:
        while self.running and self.ex.ready():
            X = self.ex.take()
            # max |x_i^k - x_j^k| over the neighbours, before the step (ModuleStatus.disagreement)
            self.disagreement = float(np.max(np.abs(X - self.agent.x)))
            res = self.agent.step(X)
            self.last_result = res
            self.k += 1
            if self.k >= self.iterations:
                self.running = False
                # publish the final vector too, so neighbours still waiting can finish
                self.ex.publish(RoundKey(self.cycle, self.phase, self.k), self.agent.x,
                                res.primal, res.dual, res.converged)
                self.ex.idle()
                self.on_done(self.agent.x)
                return
            key = RoundKey(self.cycle, self.phase, self.k)
            self.ex.expect(key)
            self.ex.publish(key, self.agent.x, res.primal, res.dual, res.converged)

    def check(self) -> bool:
        """Timeout / liveliness check; returns False (and calls ``on_fail``) if the phase
        was aborted."""
        if not self.running:
            return True
        silent = self.ex.silent()
        if silent:
            self.running = False
            names = [self.ex.neighbour_names[j] for j in silent]
            self.on_fail(f'neighbour silent: {", ".join(names)} '
                         f'(round {self.cycle}/{self.phase}/{self.k})', silent)
            return False
        return True

    def abort(self) -> None:
        self.running = False
