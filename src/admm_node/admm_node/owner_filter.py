"""Only the owner speaks on its topics: publisher GIDs the ROS graph attributes to the owner
(pure: no rclpy).

Every agent of a collective publishes on topics it owns (``<collective>/module_<j>/admm`` is
``module_<j>``'s: the node ``roller_node`` in the namespace ``<collective>/module_<j>``), and the
command topics have owners too: ``<collective>/planner/task`` and ``planner/gait`` belong to the
planner ``<collective>/truss_planner``, a module's ``cmd_vel`` to the teleop nodes a deployment
names. A topic may have several owner nodes (a set), or be open to anyone
(:func:`allowed_publishers`, the nodes' ``command_publishers`` / ``teleop_publishers``
parameters). On an unauthenticated DDS domain any participant can publish on any topic, so a
receiver accepts a message only when its publisher GID is one the ROS graph lists, for that
topic, as an endpoint of an owning node (node name and namespace). :class:`OwnerFilter` keeps,
per topic, the owners' publisher GIDs and the GIDs the graph attributes to other nodes (with
their node, for logs); the node feeds it the graph's endpoint lists
(``Node.get_publishers_info_by_topic``) through :meth:`OwnerFilter.update` on a timer and
whenever a message comes from a GID it does not know, at most every ``refresh_interval`` s per
topic, so a flood of foreign messages cannot turn into a flood of graph queries (the rclpy side
is :mod:`admm_node.owned_topics`).

:meth:`OwnerFilter.judge` says ``ACCEPT`` (an owner's), ``FOREIGN`` (another node's: dropped,
counted per topic and per GID) or ``PENDING``: a GID the graph does not attribute to any node
yet. A restarted owner has a new GID, and the graph learns which node an endpoint belongs to
from a separate discovery message that can arrive milliseconds after the endpoint's first
sample; the transport keeps such messages back (in order) until the graph has decided, for at
most ``settle_time``. A GID still unattributed after that (a bare DDS participant without a ROS
node) is foreign.

This stops stray publishers: a second participant replaying, forging or mistakenly publishing on
a module's topic, or a tool other than the planner sending tasks. It cannot stop a participant
that registers a node with the owner's name and namespace (the graph then attributes its
publisher to the owner, and the GID itself is not authenticated either); that needs DDS Security
(docs/security.md). Such traffic is the "faulty owner" case of :mod:`admm_node.sender_faults`.
"""
from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import NamedTuple

__all__ = ['ANYONE', 'Endpoint', 'Owner', 'OwnerFilter', 'TopicState', 'allowed_publishers',
           'gid_text', 'node_owner', 'ACCEPT', 'FOREIGN', 'PENDING', 'UNKNOWN_NODE']

ACCEPT, FOREIGN, PENDING = 'accept', 'foreign', 'pending'
UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'     # rmw's node name of an endpoint not attributed yet
ANYONE = '*'                             # a publisher list that accepts every publisher

# a token of a ROS 2 node name or namespace (rmw_validate_node_name / _namespace): letters,
# digits and underscores, not starting with a digit
_TOKEN = re.compile(r'[A-Za-z_][A-Za-z0-9_]*')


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


def _key(namespace: str, name: str) -> tuple[str, str]:
    """(namespace, name) as the graph compares them (no trailing slash; the root is ``/``)."""
    return (namespace.rstrip('/') or '/', name)


def _node_text(namespace: str, name: str) -> str:
    return str(Owner(namespace, name))


def node_owner(name: str, namespace: str = '/', what: str = 'node name') -> Owner:
    """The node ``name`` (fully qualified ``/ns/node``, or relative ``node`` / ``ns/node``,
    resolved in ``namespace``) as an :class:`Owner`.

    Raises
    ------
    ValueError
        ``name`` is not a valid ROS 2 node name (empty, ``~``, a token that is empty or starts
        with a digit, characters other than letters, digits, ``_`` and ``/``); the message
        starts with ``what``.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f'{what} {name!r}: empty; give a node name such as truss_planner or '
                         '/lab/truss_planner')
    full = name if name.startswith('/') else f'{namespace.rstrip("/")}/{name}'
    tokens = full[1:].split('/')
    bad = [t for t in tokens if not _TOKEN.fullmatch(t)]
    if bad:
        raise ValueError(f'{what} {name!r}: not a valid ROS 2 node name ({bad[0]!r}: a name '
                         'token is letters, digits and underscores, not starting with a digit)')
    return Owner('/' + '/'.join(tokens[:-1]), tokens[-1])


def allowed_publishers(values, namespace: str, parameter: str):
    """The owner nodes a ``*_publishers`` parameter names (a string array).

    Parameters
    ----------
    values : sequence of str
        Node names, fully qualified (``/lab/truss_planner``) or relative to ``namespace``
        (``truss_planner``); or ``['*']``: anyone may publish (:data:`ANYONE`).
    namespace : str
        The collective's namespace, where relative names resolve.
    parameter : str
        The parameter's name, for the error message.

    Returns
    -------
    tuple of Owner, or None
        The owners (in the given order, duplicates removed); None for ``['*']``.

    Raises
    ------
    ValueError
        ``parameter <name>: ...``: not a list of strings, empty, ``'*'`` next to node names, or
        an invalid node name.
    """
    if isinstance(values, str) or not all(isinstance(v, str) for v in values):
        raise ValueError(f'parameter {parameter}: expected a list of node names, got {values!r}')
    values = list(values)
    if not values:
        raise ValueError(f"parameter {parameter}: empty; give node names, or ['{ANYONE}'] to "
                         'accept every publisher')
    if ANYONE in values:
        if len(values) > 1:
            raise ValueError(f"parameter {parameter}: '{ANYONE}' accepts every publisher and "
                             f'cannot be combined with node names ({values!r})')
        return None
    out: list[Owner] = []
    for v in values:
        o = node_owner(v, namespace, f'parameter {parameter}:')
        if o not in out:
            out.append(o)
    return tuple(out)


def _owner_set(owners) -> tuple:
    """One :class:`Owner` (or ``(namespace, name)``), or an iterable of them, as a tuple."""
    if isinstance(owners, tuple) and len(owners) == 2 and all(isinstance(v, str) for v in owners):
        return (Owner(*owners),)
    out = tuple(Owner(*o) for o in owners)
    if not out:
        raise ValueError('an owned topic needs at least one owner node')
    return out


@dataclass
class TopicState:
    owners: tuple                        # the owner nodes (Owner)
    gids: frozenset = frozenset()        # the owners' publisher GIDs on this topic
    others: dict = field(default_factory=dict)      # gid -> the other node the graph names
    unknown: dict = field(default_factory=dict)     # unattributed gid -> first seen
    foreign: dict = field(default_factory=dict)     # foreign gid -> messages dropped
    accepted: int = 0
    dropped: int = 0
    last_refresh: float = -math.inf      # the caller's clock when the graph was last read
    refreshes: int = 0

    @property
    def owner(self) -> Owner:
        """The first owner node."""
        return self.owners[0]

    @property
    def owner_text(self) -> str:
        """``/ns/node``, or ``any of /a, /b`` (for logs)."""
        names = [str(o) for o in self.owners]
        return names[0] if len(names) == 1 else 'any of ' + ', '.join(names)


class OwnerFilter:
    """Publisher GIDs of each topic's owner nodes, and the verdict on every message.

    Parameters
    ----------
    owners : mapping topic -> Owner or iterable of Owner
        The owning node (or nodes) of every filtered topic (fully qualified topic names); more
        with :meth:`add_topic`.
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
            self.add_topic(topic, owner)

    def add_topic(self, topic: str, owners) -> TopicState:
        """Filter ``topic`` too: only ``owners`` (an :class:`Owner` or an iterable of them)
        speak on it."""
        if not (isinstance(topic, str) and topic.startswith('/')):
            raise ValueError(f'owned topic {topic!r} is not a fully qualified name')
        if topic in self.topics:
            raise ValueError(f'{topic} is filtered already')
        st = self.topics[topic] = TopicState(_owner_set(owners))
        return st

    def remove_topic(self, topic: str) -> None:
        """Stop filtering ``topic`` (its counts go with it)."""
        self._state(topic)
        del self.topics[topic]

    # -- the graph -----------------------------------------------------------------------------
    def update(self, topic: str, endpoints: Iterable, now: float) -> frozenset:
        """Replace the owners' GIDs of ``topic`` by the publishers in ``endpoints``
        (:class:`Endpoint` or ``(node_namespace, node_name, gid)``) that belong to an owner.

        Returns
        -------
        frozenset of bytes
            The owners' GIDs now.
        """
        st = self._state(topic)
        own = {_key(*o) for o in st.owners}
        gids, others = set(), {}
        for e in endpoints:
            ns, name, gid = e
            if _key(ns, name) in own:
                gids.add(bytes(gid))
            elif name != UNKNOWN_NODE:
                others[bytes(gid)] = _node_text(ns, name)
        st.gids = frozenset(gids)
        st.others = {g: n for g, n in others.items() if g not in gids}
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
        """``gid`` is one of the owners' publishers of ``topic`` (no counting)."""
        return bytes(gid) in self._state(topic).gids

    def attributed_elsewhere(self, topic: str, gid: bytes) -> bool:
        """The graph attributes ``gid`` to another node than the owners (no graph read needed
        to judge it)."""
        return bytes(gid) in self._state(topic).others

    def node_of(self, topic: str, gid: bytes):
        """The node (``/ns/name``) the graph attributes the foreign ``gid`` to, or None."""
        return self._state(topic).others.get(bytes(gid))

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
