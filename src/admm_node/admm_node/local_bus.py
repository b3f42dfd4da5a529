"""In-process hand-off of the ADMM round messages between agents of one process (pure: no rclpy).

rclpy has no intra-process transport: between two nodes of one ``agent_container`` a round
message is CDR-encoded, written to Fast DDS, taken by the reader's executor, dispatched through
rclpy's task machinery, owner-checked against the ROS graph and decoded, exactly as between
processes. On the 2-core reference machine that path, not the ADMM arithmetic, is most of an
agent-round's CPU (``py-spy`` of a packed 36-module collective: the subscription callbacks and
the executor's native spin about three quarters of the samples). A round of a synchronous
consensus is a barrier, so that cost is also the latency of the whole collective.

:class:`LocalBus` is rclcpp's ``use_intra_process_comms`` idea for exactly these messages: each
exchange of the process registers the topic it owns; :meth:`LocalBus.link`, once every node of
the process is built, gives each exchange its co-located neighbours' messages directly -- the
round, the vector -- and each exchange drops its DDS subscription to those neighbours. What a
neighbour receives is the same vector, into the same round machine, so a packed collective
computes what an unpacked one computes, bit for bit (``tests/roller/test_roller_packing.py``).
The message checks of a DDS round (plausibility, replays; :mod:`admm_node.sender_faults`) are
left out: the vector was made by this process's own code from checked vectors, and it crossed
no process boundary (:meth:`admm_node.exchange.AdmmExchange.local_receiver`). What stays on
DDS: every message to an agent of another process, and every message anyone else subscribes
to (a recorder, ``ros2 topic echo``): an exchange still publishes on its topic whenever a
reader outside the bus is matched.

Delivery is by a FIFO queue (a trampoline): a sender queues its messages and drains the queue,
unless a delivery is already running, which then delivers them in turn -- never recursively. A
sender's messages thus reach all its co-located neighbours before any of their answers, and a
round that
completes a neighbour's round, which completes the next one's, runs as a loop on the
executor's thread, as far as the local agents can get without a message from another process.
The executor's other callbacks (timers, measurements) wait for the loop to finish; with every
agent of a collective in one process that is a whole control cycle.

What it does not carry: the owner check against the ROS graph (a co-located neighbour is known
by construction; a stranger publishing on its topic reaches nobody in this process, since nobody
here subscribes to it) and QoS liveliness (a co-located neighbour cannot fall silent alone; the
round timeout still applies).

Notation
--------
member    an object with ``own_topic`` (str), ``neighbour_topics`` (dict j -> topic) and the
          three linking methods of :class:`admm_node.exchange.AdmmExchange`
          (``local_receiver(j)``, ``add_local_reader(fn)``, ``drop_remote(j)``)
"""
from __future__ import annotations

from collections import deque
from collections.abc import Callable

__all__ = ['LocalBus']


class LocalBus:
    """The round messages between the agents of one process (see the module docstring)."""

    def __init__(self) -> None:
        self._members: dict[str, object] = {}
        self._queue: deque = deque()
        self._busy = False
        self.links = 0          # directed neighbour links carried by the bus
        self.delivered = 0      # messages handed over

    def register(self, member) -> None:
        """Add an exchange (by the topic it owns).

        Raises
        ------
        ValueError
            A second exchange of this process owning the same topic.
        """
        topic = member.own_topic
        if topic in self._members:
            raise ValueError(f'{topic}: two agents of this process publish on it '
                             '(two nodes with the same agent id?)')
        self._members[topic] = member

    def link(self) -> int:
        """Connect every registered exchange to its co-located neighbours (call once, after the
        process built all its nodes and before it spins); returns the links made."""
        for m in self._members.values():
            for j, topic in sorted(m.neighbour_topics.items()):
                src = self._members.get(topic)
                if src is None:
                    continue
                src.add_local_reader(m.local_receiver(j))
                m.drop_remote(j)
                self.links += 1
        return self.links

    def post(self, fn: Callable, args: tuple) -> None:
        """Queue ``fn(*args)`` (delivered by the next :meth:`drain`)."""
        self._queue.append((fn, args))

    def drain(self) -> None:
        """Deliver every queued message, and those they cause, in order; inside a delivery, a
        no-op (the running drain delivers them)."""
        if self._busy:
            return
        q = self._queue
        self._busy = True
        try:
            while q:
                f, a = q.popleft()
                self.delivered += 1
                f(*a)
        finally:
            self._busy = False
