"""Subscriptions on which only a topic's owner nodes speak (rclpy side of
:mod:`admm_node.owner_filter`; shared by the ADMM exchange and the command topics).

:class:`OwnedTopics` holds the owned topics of one node: for each, a raw subscription that hands
every message over with its publisher's GID (:mod:`admm_node.gid_subscription`), and one
:class:`~admm_node.owner_filter.OwnerFilter` for them all. A message

- from a GID the graph attributes to an owner node goes to the topic's handler at once;
- from a GID the filter does not know makes it read the graph's publishers of that topic
  (``Node.get_publishers_info_by_topic``; at most every ``refresh_interval`` s per topic, so a
  flood does not become a flood of graph queries), then is judged again;
- from a GID the graph attributes to no node yet (a restarted owner's first samples) is held
  back, in order, up to :attr:`OwnedTopics.PENDING_MAX` per topic, and judged again on the
  node's timer (every :attr:`OwnedTopics.TICK` s) until the graph decides, for at most
  ``settle_time`` s;
- from any other GID is foreign: dropped, counted (:attr:`OwnedTopics.dropped`, over every
  topic; the nodes report it as ``ModuleStatus.dropped_foreign``) and reported to the topic's
  ``on_foreign(gid)``.

The graph's changes are not events in rclpy, so the timer also reads the graph of every topic
every :attr:`OwnedTopics.POLL` s (wall clock). :meth:`OwnedTopics.subscribe` is the form for
ordinary messages: it deserialises an accepted message (``rclpy.serialization``) and calls the
callback with it, or, for a topic open to anyone (``owners`` None, the ``['*']`` of
:func:`admm_node.owner_filter.allowed_publishers`), creates an ordinary subscription.
"""
from __future__ import annotations

import collections
import time
from collections.abc import Callable
from typing import Optional

from rclpy.clock import Clock, ClockType
from rclpy.serialization import deserialize_message

from .gid_subscription import GidSubscription, create_gid_subscription
from .owner_filter import ACCEPT, PENDING, Endpoint, OwnerFilter, gid_text

__all__ = ['OwnedTopics']


class _Owned:
    """One owned topic: its handler, held-back messages and callbacks."""

    __slots__ = ('topic', 'handler', 'pending', 'on_foreign', 'on_owners_changed', 'sub')

    def __init__(self, handler, on_foreign, on_owners_changed) -> None:
        self.topic = ''
        self.handler = handler
        self.pending: collections.deque = collections.deque()
        self.on_foreign = on_foreign
        self.on_owners_changed = on_owners_changed
        self.sub: Optional[GidSubscription] = None


class OwnedTopics:
    """The owner-filtered subscriptions of one node (see the module docstring).

    Parameters
    ----------
    node : rclpy.node.Node
    refresh_interval : float
        Least wall time between two graph reads of one topic caused by unknown GIDs [s].
    settle_time : float
        A GID the graph attributes to no node for longer than this is foreign [s].
    """

    PENDING_MAX = 256       # messages held back per topic while the graph decides
    TICK = 0.05             # [s] judge held-back messages again this often
    POLL = 1.0              # [s] read the graph of every topic this often

    def __init__(self, node, *, refresh_interval: float = 0.05, settle_time: float = 1.0) -> None:
        self.node = node
        self.filter = OwnerFilter({}, refresh_interval=refresh_interval, settle_time=settle_time)
        self.dropped = 0                     # foreign messages dropped on every topic
        self._owned: dict[str, _Owned] = {}
        self._polled = time.monotonic()
        self.timer = node.create_timer(self.TICK, self._on_timer,
                                       clock=Clock(clock_type=ClockType.STEADY_TIME))

    # -- subscriptions -------------------------------------------------------------------------
    def subscribe_raw(self, msg_type, topic: str, owners, handler: Callable[[bytes], None],
                      qos_profile, *, on_foreign: Optional[Callable[[bytes], None]] = None,
                      on_owners_changed: Optional[Callable[[], None]] = None,
                      callback_group=None, event_callbacks=None) -> GidSubscription:
        """Subscribe to ``topic`` (name as for ``create_subscription``): ``handler(raw CDR)``
        for every message of ``owners`` (an :class:`~admm_node.owner_filter.Owner` or an
        iterable of them); ``on_foreign(gid)`` for every dropped one; ``on_owners_changed()``
        when the owners' publisher GIDs change (a restart)."""
        o = _Owned(handler, on_foreign, on_owners_changed)
        sub = create_gid_subscription(self.node, msg_type, topic, self._callback(o), qos_profile,
                                      callback_group=callback_group,
                                      event_callbacks=event_callbacks)
        o.topic, o.sub = sub.topic_name, sub
        self.filter.add_topic(o.topic, owners)
        self._owned[o.topic] = o
        self.refresh(o.topic)
        return sub

    def subscribe(self, msg_type, topic: str, callback: Callable, qos_profile, owners, *,
                  on_foreign: Optional[Callable[[bytes], None]] = None, callback_group=None):
        """``callback(msg)`` for every message of ``owners`` on ``topic`` (deserialised);
        ``owners`` None: everyone's (an ordinary subscription, nothing filtered)."""
        if owners is None:
            return self.node.create_subscription(msg_type, topic, callback, qos_profile,
                                                 callback_group=callback_group)

        def handler(raw: bytes) -> None:
            callback(deserialize_message(raw, msg_type))
        return self.subscribe_raw(msg_type, topic, owners, handler, qos_profile,
                                  on_foreign=on_foreign, callback_group=callback_group)

    def destroy_subscription(self, sub: GidSubscription) -> None:
        """Stop filtering ``sub``'s topic and destroy ``sub``."""
        o = self._owned.pop(sub.topic_name, None)
        if o is not None:
            self.filter.remove_topic(o.topic)
        sub.destroy()

    def destroy(self) -> None:
        """Destroy the timer and every raw subscription (again: nothing)."""
        self.node.destroy_timer(self.timer)
        for o in list(self._owned.values()):
            self.destroy_subscription(o.sub)

    # -- the graph -----------------------------------------------------------------------------
    def refresh(self, topic: Optional[str] = None) -> None:
        """Read the graph's publishers of ``topic`` (default: every owned topic) into the
        filter, then judge the held-back messages again."""
        now = time.monotonic()
        for t in ([topic] if topic is not None else list(self._owned)):
            o = self._owned[t]
            eps = [Endpoint(i.node_namespace, i.node_name, bytes(i.endpoint_gid))
                   for i in self.node.get_publishers_info_by_topic(t)]
            before = self.filter.topics[t].gids
            if self.filter.update(t, eps, now) != before and o.on_owners_changed is not None:
                o.on_owners_changed()
            self._flush(o, now)

    def flush_pending(self) -> None:
        """Judge the held-back messages again (reads the graph, rate-limited)."""
        now = time.monotonic()
        for t, o in list(self._owned.items()):
            if o.pending and self.filter.wants_refresh(t, now):
                self.refresh(t)

    def _on_timer(self) -> None:
        now = time.monotonic()
        if now - self._polled >= self.POLL:
            self._polled = now
            self.refresh()
        else:
            self.flush_pending()

    # -- messages ------------------------------------------------------------------------------
    def foreign_text(self, topic: str, gid: bytes, receiver: str, why: str = '') -> str:
        """Log line of a dropped message on ``topic`` from ``gid`` (``receiver``: who dropped
        it; ``why``: where the owners come from, e.g. a parameter)."""
        st = self.filter.topics[topic]
        node = self.filter.node_of(topic, gid)
        whose = f'node {node}' if node else 'no node in the ROS graph'
        why = f' ({why})' if why else ''
        return (f'{receiver}: dropped a message on {topic} from publisher {gid_text(gid)} '
                f'({whose}), which the ROS graph does not attribute to {st.owner_text}{why} '
                f'({self.dropped} foreign messages dropped so far)')

    def _foreign(self, o: _Owned, gid: bytes) -> None:
        self.dropped += 1
        if o.on_foreign is not None:
            o.on_foreign(gid)

    def _flush(self, o: _Owned, now: float) -> None:
        q = o.pending
        keep = collections.deque()
        while q:
            raw, gid = q.popleft()
            v = self.filter.judge(o.topic, gid, now)
            if v == ACCEPT:
                o.handler(raw)
            elif v == PENDING:
                keep.append((raw, gid))
            else:
                self._foreign(o, gid)
        q.extend(keep)

    def _callback(self, o: _Owned) -> Callable[[bytes, bytes], None]:
        f = self.filter
        known, judge = f.known, f.judge
        elsewhere, wants = f.attributed_elsewhere, f.wants_refresh
        monotonic = time.monotonic
        pending = o.pending

        def on_raw(raw: bytes, gid: bytes) -> None:
            topic = o.topic
            if known(topic, gid):
                judge(topic, gid, 0.0)           # counts it
                o.handler(raw)
                return
            now = monotonic()
            if not elsewhere(topic, gid) and wants(topic, now):
                self.refresh(topic)              # a new owner endpoint, or a new stranger
            v = judge(topic, gid, now)
            if v == ACCEPT:
                o.handler(raw)
            elif v == PENDING and len(pending) < self.PENDING_MAX:
                pending.append((raw, gid))
            else:
                self._foreign(o, gid)
        return on_raw
