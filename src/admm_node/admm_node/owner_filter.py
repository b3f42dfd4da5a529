"""Only the owner speaks on its topics: publisher GIDs the ROS graph attributes to the owner
(pure: no rclpy).

Every agent of a collective publishes on topics it owns (``<collective>/module_<j>/admm`` is
``module_<j>``'s: the node ``roller_node`` in the namespace ``<collective>/module_<j>``). On an
unauthenticated DDS domain any participant can publish on any topic, so a receiver accepts a
message only when its publisher GID is one the ROS graph lists, for that topic, as an endpoint of
the owning node (node name and namespace). :class:`OwnerFilter` keeps, per topic, the owner's
publisher GIDs and the GIDs the graph attributes to other nodes; the node feeds it the graph's
endpoint lists (``Node.get_publishers_info_by_topic``) through :meth:`OwnerFilter.update` on a
timer and whenever a message comes from a GID it does not know, at most every
``refresh_interval`` s per topic, so a flood of foreign messages cannot turn into a flood of
graph queries.

:meth:`OwnerFilter.judge` says ``ACCEPT`` (the owner's), ``FOREIGN`` (another node's: dropped,
counted per topic and per GID) or ``PENDING``: a GID the graph does not attribute to any node
yet. A restarted owner has a new GID, and the graph learns which node an endpoint belongs to
from a separate discovery message that can arrive milliseconds after the endpoint's first
sample; the transport keeps such messages back (in order) until the graph has decided, for at
most ``settle_time``. A GID still unattributed after that (a bare DDS participant without a ROS
node) is foreign.

This stops stray publishers: a second participant replaying, forging or mistakenly publishing on
a module's topic. It cannot stop a participant that registers a node with the owner's name and
namespace (the graph then attributes its publisher to the owner, and the GID itself is not
authenticated either); that needs DDS Security (docs/security.md). Such traffic is the "faulty
owner" case of :mod:`admm_node.sender_faults`.
"""
from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import NamedTuple

__all__ = ['Endpoint', 'Owner', 'OwnerFilter', 'TopicState', 'gid_text', 'ACCEPT', 'FOREIGN',
           'PENDING', 'UNKNOWN_NODE']

ACCEPT, FOREIGN, PENDING = 'accept', 'foreign', 'pending'
UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'     # rmw's node name of an endpoint not attributed yet


class Endpoint(NamedTuple):
    """A publisher of a topic as the graph lists it (``TopicEndpointInfo``)."""

    node_namespace: str
    node_name: str
    gid: bytes


class Owner(NamedTuple):
    """The node that owns a topic."""

    namespace: str
    name: str

    def __str__(self) -> str:
        ns = self.namespace.rstrip('/')
        return f'{ns}/{self.name}'


def gid_text(gid: bytes) -> str:
    """A GID as hex (for logs)."""
    return bytes(gid).hex()


@dataclass
class TopicState:
    owner: Owner
    gids: frozenset = frozenset()        # the owner's publisher GIDs on this topic
    others: frozenset = frozenset()      # GIDs the graph attributes to other nodes
    unknown: dict = field(default_factory=dict)     # unattributed gid -> first seen
    foreign: dict = field(default_factory=dict)     # foreign gid -> messages dropped
    accepted: int = 0
    dropped: int = 0
    last_refresh: float = -math.inf      # the caller's clock when the graph was last read
    refreshes: int = 0


class OwnerFilter:
    """Publisher GIDs of each topic's owner, and the verdict on every message.

    Parameters
    ----------
    owners : mapping topic -> Owner
        The owning node of every filtered topic (fully qualified topic names).
    refresh_interval : float
        Least time [s of the caller's clock] between two graph reads of one topic caused by
        unknown GIDs (:meth:`wants_refresh`).
    settle_time : float
        A GID the graph attributes to no node for longer than this [s] is foreign.
    """

    def __init__(self, owners, refresh_interval: float = 0.05, settle_time: float = 1.0) -> None:
        for name, v in (('refresh_interval', refresh_interval), ('settle_time', settle_time)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0.0):
                raise ValueError(f'{name} must be a finite number >= 0 s, got {v!r}')
        self.refresh_interval = float(refresh_interval)
        self.settle_time = float(settle_time)
        self.topics: dict[str, TopicState] = {}
        for topic, owner in dict(owners).items():
            if not (isinstance(topic, str) and topic.startswith('/')):
                raise ValueError(f'owned topic {topic!r} is not a fully qualified name')
            self.topics[topic] = TopicState(Owner(*owner))

    # -- the graph -----------------------------------------------------------------------------
    def update(self, topic: str, endpoints: Iterable, now: float) -> frozenset:
        """Replace the owner's GIDs of ``topic`` by the publishers in ``endpoints``
        (:class:`Endpoint` or ``(node_namespace, node_name, gid)``) that belong to the owner.

        Returns
        -------
        frozenset of bytes
            The owner's GIDs now.
        """
        st = self._state(topic)
        own = (st.owner.namespace.rstrip('/') or '/', st.owner.name)
        gids, others = set(), set()
        for e in endpoints:
            ns, name, gid = e
            if ((ns.rstrip('/') or '/'), name) == own:
                gids.add(bytes(gid))
            elif name != UNKNOWN_NODE:
                others.add(bytes(gid))
        st.gids, st.others = frozenset(gids), frozenset(others - gids)
        for g in [g for g in st.unknown if g in gids or g in others]:
            del st.unknown[g]
        st.last_refresh = float(now)
        st.refreshes += 1
        return st.gids

    def wants_refresh(self, topic: str, now: float) -> bool:
        """True when a message from an unknown GID may cause a graph read of ``topic`` now."""
        return now - self._state(topic).last_refresh >= self.refresh_interval

    # -- messages ------------------------------------------------------------------------------
    def known(self, topic: str, gid: bytes) -> bool:
        """``gid`` is one of the owner's publishers of ``topic`` (no counting)."""
        return bytes(gid) in self._state(topic).gids

    def attributed_elsewhere(self, topic: str, gid: bytes) -> bool:
        """The graph attributes ``gid`` to another node than the owner (no graph read needed
        to judge it)."""
        return bytes(gid) in self._state(topic).others

    def judge(self, topic: str, gid: bytes, now: float) -> str:
        """Judge (and count) one message of ``topic`` from publisher ``gid``: ``ACCEPT``,
        ``FOREIGN`` or ``PENDING`` (see the module docstring; judge it again after the next
        :meth:`update`)."""
        st = self._state(topic)
        gid = bytes(gid)
        if gid in st.gids:
            st.accepted += 1
            return ACCEPT
        if gid not in st.others:
            first = st.unknown.setdefault(gid, float(now))
            if now - first <= self.settle_time:
                return PENDING
        st.dropped += 1
        st.foreign[gid] = st.foreign.get(gid, 0) + 1
        return FOREIGN

    @property
    def dropped(self) -> int:
        """Messages dropped on every topic."""
        return sum(st.dropped for st in self.topics.values())

    def foreign_publishers(self) -> dict:
        """``{topic: {gid: dropped}}`` of the topics with foreign traffic."""
        return {t: dict(st.foreign) for t, st in self.topics.items() if st.foreign}

    def _state(self, topic: str) -> TopicState:
        st = self.topics.get(topic)
        if st is None:
            raise KeyError(f'{topic} is not an owned topic of this filter ({sorted(self.topics)})')
        return st
