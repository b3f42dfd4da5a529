"""rosbag2 MCAP bags for the trussbot stack: type registry, writer and reader helpers (no rclpy).

A bag written here is a standard rosbag2 directory (``metadata.yaml`` + one ``.mcap`` file, storage
``mcap``, serialization ``cdr``). Every channel carries its schema as a full ``ros2msg`` definition
(the message plus every nested type, separated the way ``ros2 bag record`` does) and the RIHS01 type
hash, so the bag opens with ``ros2 bag info`` / ``ros2 bag play`` on a ROS 2 install where
truss_msgs is built, with Foxglove, with the ``rosbags`` reader and with the ``mcap`` library.

Message definitions are parsed from the ``.msg`` files installed in the ament prefixes
(``$AMENT_PREFIX_PATH/*/share/<pkg>/msg/<Type>.msg``; for truss_msgs also ``src/truss_msgs/msg`` of
this repository, so pure tests work without a build). A type found nowhere falls back to rosbags'
built-in ROS 2 Jazzy store.

Timestamps are integer nanoseconds (``ns``) throughout.
"""
from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from collections.abc import Iterable, Iterator, Sequence

from rosbags.highlevel import AnyReader
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

__all__ = [
    'BagError', 'TypeRegistry', 'BagWriter', 'BagMessage', 'TopicInfo', 'read_messages',
    'bag_topics', 'qos_from_fields', 'deserialize_cdr', 'msg_search_dirs', 'schema_store',
]


class BagError(RuntimeError):
    """A bag cannot be written or read; the message names the bag path or topic and the problem."""


def msg_search_dirs(package: str) -> list[Path]:
    """Directories that may hold ``<package>``'s ``.msg`` files, most specific first.

    Parameters
    ----------
    package : str
        ROS package name, e.g. ``'truss_msgs'``.

    Returns
    -------
    list of Path
        Existing ``<prefix>/share/<package>/msg`` directories of every ament prefix
        (``AMENT_PREFIX_PATH``, the sourced install spaces).
    """
    dirs: list[Path] = []
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            d = Path(prefix) / 'share' / package / 'msg'
            if d.is_dir() and d not in dirs:
                dirs.append(d)
    return dirs


class TypeRegistry:
    """Lazily registers message types (and everything they nest) from their ``.msg`` definitions.

    ``ensure('truss_msgs/msg/TrussState')`` parses that file, then recursively every type it
    references (``std_msgs/msg/Header``, ``builtin_interfaces/msg/Time``, ...). The underlying
    :class:`rosbags.typesys.store.Typestore` (``self.store``) can then generate full message
    definitions, RIHS01 hashes and (de)serialise CDR.
    """

    def __init__(self) -> None:
        self.store: Typestore = get_typestore(Stores.EMPTY)
        self._fallback: Typestore | None = None
        self.sources: dict[str, str] = {}   # msgtype -> path of the .msg file or 'rosbags:jazzy'

    @staticmethod
    def normalise(msgtype: str) -> str:
        """``pkg/Name`` or ``pkg/msg/Name`` -> ``pkg/msg/Name``."""
        parts = msgtype.strip().split('/')
        if len(parts) == 2:
            parts = [parts[0], 'msg', parts[1]]
        if len(parts) != 3 or not all(parts) or parts[1] != 'msg':
            raise BagError(f'message type {msgtype!r}: expected "pkg/msg/Name" or "pkg/Name"')
        return '/'.join(parts)

    def _find_definition(self, msgtype: str) -> tuple[str, str] | None:
        pkg, _, name = msgtype.split('/')
        for d in msg_search_dirs(pkg):
            f = d / f'{name}.msg'
            if f.is_file():
                return f.read_text(encoding='utf-8'), str(f)
        return None

    def ensure(self, msgtype: str) -> str:
        """Register ``msgtype`` and its dependencies; return the normalised type name.

        Raises
        ------
        BagError
            When no definition of the type (or of a nested type) can be found.
        """
        msgtype = self.normalise(msgtype)
        pending = [msgtype]
        while pending:
            typ = pending.pop()
            if typ in self.store.fielddefs:
                continue
            found = self._find_definition(typ)
            if found is not None:
                text, src = found
                types = get_types_from_msg(text, typ)
            else:
                if self._fallback is None:
                    self._fallback = get_typestore(Stores.ROS2_JAZZY)
                if typ not in self._fallback.fielddefs:
                    raise BagError(f'message type {typ!r}: no .msg definition found in the ament '
                                   f'prefixes ({os.environ.get("AMENT_PREFIX_PATH", "")!r}) '
                                   'nor in the ROS 2 Jazzy type store')
                types = {typ: self._fallback.fielddefs[typ]}
                src = 'rosbags:ros2_jazzy'
            self.store.register(types)
            self.sources[typ] = src
            for _consts, fields in types.values():
                for _fname, desc in fields:
                    pending.extend(_nested_names(desc))
        return msgtype

    def msgdef(self, msgtype: str) -> str:
        """Full ``ros2msg`` definition (with nested types) as stored in the MCAP schema."""
        msgtype = self.ensure(msgtype)
        return self.store.generate_msgdef(msgtype, ros_version=2)[0]

    def rihs01(self, msgtype: str) -> str:
        """The RIHS01 type hash (``RIHS01_<sha256>``) of ``msgtype``."""
        return self.store.hash_rihs01(self.ensure(msgtype))

    def serialize(self, msg: Any, msgtype: str) -> bytes:
        """CDR bytes (with the 4-byte encapsulation header) of a rosbags message object."""
        return bytes(self.store.serialize_cdr(msg, self.ensure(msgtype)))

    def deserialize(self, data: bytes | memoryview, msgtype: str) -> Any:
        """Rosbags message object from CDR bytes (trailing padding tolerated)."""
        return deserialize_cdr(self.store, data, self.ensure(msgtype))

    def message_class(self, msgtype: str) -> type:
        """The rosbags dataclass of ``msgtype`` (to build messages without rclpy)."""
        return self.store.types[self.ensure(msgtype)]


def deserialize_cdr(store: Typestore, data: bytes | memoryview, msgtype: str) -> Any:
    """Deserialise CDR bytes with ``store``, tolerating trailing bytes after the message.

    ``rmw_fastrtps``' ``rmw_serialize`` (rclpy's ``serialize_message``) sizes its buffer with the
    estimated, worst-case-aligned size, so a message with empty sequences of 8-byte elements comes
    out a few bytes longer than its content; rosbags' own ``deserialize_cdr`` rejects that ("CDR
    message size mismatch") although every field is present. ROS 2 and Foxglove read such messages
    fine, so do we.
    """
    raw = bytes(data)
    if len(raw) < 4 or raw[:2] not in (b'\x00\x00', b'\x00\x01'):
        raise BagError(f'{msgtype}: invalid or unsupported CDR encapsulation')
    msgdef = store.get_msgdef(msgtype)
    func = msgdef.deserialize_cdr_le if raw[1] else msgdef.deserialize_cdr_be
    try:
        message, _pos = func(raw[4:], 0, msgdef.cls, store)
    except (struct.error, UnicodeDecodeError, ValueError, IndexError) as exc:
        raise BagError(f'{msgtype}: cannot deserialise CDR message: {exc}') from exc
    return message


def _nested_names(desc: Any) -> list[str]:
    """Names of message types referenced by a rosbags field descriptor."""
    out: list[str] = []
    # desc is (Nodetype, payload); NAME nodes hold a type name, arrays/sequences nest a descriptor.
    kind, payload = desc
    name = getattr(kind, 'name', str(kind))
    if name == 'NAME':
        out.append(payload)
    elif name in ('ARRAY', 'SEQUENCE'):
        out.extend(_nested_names(payload[0]))
    return out


_RELIABILITY = {'reliable': QosReliability.RELIABLE, 'best_effort': QosReliability.BEST_EFFORT,
                'system_default': QosReliability.SYSTEM_DEFAULT}
_DURABILITY = {'volatile': QosDurability.VOLATILE,
               'transient_local': QosDurability.TRANSIENT_LOCAL,
               'system_default': QosDurability.SYSTEM_DEFAULT}
_HISTORY = {'keep_last': QosHistory.KEEP_LAST, 'keep_all': QosHistory.KEEP_ALL,
            'system_default': QosHistory.SYSTEM_DEFAULT}


def qos_from_fields(reliability: str, durability: str, history: str = 'keep_last',
                    depth: int = 10) -> Qos:
    """A rosbags :class:`Qos` (stored as ``offered_qos_profiles`` in metadata.yaml).

    Parameters
    ----------
    reliability : {'reliable', 'best_effort', 'system_default'}
    durability : {'volatile', 'transient_local', 'system_default'}
    history : {'keep_last', 'keep_all', 'system_default'}
    depth : int
    """
    try:
        rel, dur, his = _RELIABILITY[reliability], _DURABILITY[durability], _HISTORY[history]
    except KeyError as err:
        raise BagError(f'QoS: unknown policy value {err.args[0]!r}') from None
    zero = QosTime(0, 0)   # rmw default: no deadline / lifespan / lease
    return Qos(history=his, depth=int(depth), reliability=rel, durability=dur,
               deadline=zero, lifespan=zero,
               liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=zero,
               avoid_ros_namespace_conventions=False)


class BagWriter:
    """Writes a rosbag2 bag with MCAP storage (use as a context manager).

    The ``.mcap`` file is written with the ``mcap`` library's chunked writer (profile ``ros2``,
    schemas ``ros2msg``, messages ``cdr``, uncompressed chunks of at most ``chunk_size`` bytes,
    chunk and message indexes, summary with statistics). :meth:`flush` ends the chunk in progress
    and hands everything to the operating system (and, with ``fsync``, to the disk): a writer that
    is killed loses only what it received since the last flush, and
    :func:`truss_bringup.bag_recover.recover_bag` turns the rest back into an indexed bag.
    ``metadata.yaml`` (rosbag2 version 9) is written by :meth:`close`.

    Parameters
    ----------
    path : path-like
        Bag directory to create (must not exist); gets ``metadata.yaml`` and ``<name>.mcap``
        (``<name>`` = the directory's name, or ``storage_name``).
    registry : TypeRegistry, optional
        Shared type registry (one is created otherwise).
    chunk_size : int, optional
        Largest chunk [bytes] before it is written out without waiting for :meth:`flush`.
    storage_name : str, optional
        Stem of the ``.mcap`` file (default: the directory's name).
    fsync : bool, optional
        :meth:`flush` also calls ``os.fsync`` (data survives a power loss, not only a crash).

    Examples
    --------
    >>> with BagWriter('runs/x/bag') as bag:                       # doctest: +SKIP
    ...     bag.add_topic('/truss/state', 'truss_msgs/msg/TrussState')
    ...     bag.write('/truss/state', t_ns, cdr_bytes)
    """

    VERSION = 9   # rosbag2 metadata version (Jazzy)

    def __init__(self, path: str | os.PathLike, registry: TypeRegistry | None = None,
                 chunk_size: int = 1 << 20, storage_name: str | None = None,
                 fsync: bool = False) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f'{self.path}: bag directory exists already, not overwriting')
        if int(chunk_size) < 1:
            raise BagError(f'{self.path}: chunk_size must be at least 1 byte, not {chunk_size}')
        self.registry = registry or TypeRegistry()
        self.storage_file = self.path / f'{storage_name or self.path.name}.mcap'
        self._chunk_size = int(chunk_size)
        self._fsync = bool(fsync)
        self._fh: Any = None
        self._mcap: Any = None
        self._schemas: dict[str, int] = {}              # msgtype -> schema id
        self._channels: dict[str, int] = {}             # topic -> channel id
        self._meta: dict[str, dict] = {}                # topic -> topic_metadata of metadata.yaml
        self._types: dict[str, str] = {}
        self.counts: dict[str, int] = {}
        self.custom_data: dict[str, str] = {}
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self._open = False

    def open(self) -> BagWriter:
        from mcap.writer import CompressionType
        from mcap.writer import Writer as McapWriter
        self.path.mkdir(parents=True)
        self._fh = open(self.storage_file, 'xb')
        self._mcap = McapWriter(self._fh, chunk_size=self._chunk_size,
                                compression=CompressionType.NONE)
        self._mcap.start(profile='ros2', library='trussbot truss_bringup.bag')
        self._open = True
        return self

    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def topics(self) -> dict[str, str]:
        """Topic -> message type of every added topic."""
        return dict(self._types)

    def add_topic(self, topic: str, msgtype: str, qos: Sequence[Qos] = ()) -> None:
        """Add a channel for ``topic`` (idempotent for the same type).

        Raises
        ------
        BagError
            Topic already added with another type, or the type's definition cannot be found.
        """
        if not self._open:
            raise BagError(f'{self.path}: bag not open')
        msgtype = self.registry.ensure(msgtype)
        if self._check_topic(topic, msgtype):
            return
        self.add_channel(topic, msgtype, self.registry.msgdef(msgtype),
                         self.registry.rihs01(msgtype), dump_qos_v9(list(qos)))

    def _check_topic(self, topic: str, msgtype: str) -> bool:
        """True if ``topic`` exists with ``msgtype``; raise if it exists with another type."""
        if topic in self._types:
            if self._types[topic] != msgtype:
                raise BagError(f'{self.path}: topic {topic!r} already recorded as '
                               f'{self._types[topic]!r}, not {msgtype!r}')
            return True
        return False

    def add_channel(self, topic: str, msgtype: str, msgdef: str, rihs01: str,
                    qos: list[dict], serialization_format: str = 'cdr') -> None:
        """Add a channel from its stored parts (what :meth:`add_topic` derives from the type).

        Parameters
        ----------
        topic, msgtype : str
        msgdef : str
            Full ``ros2msg`` definition (the MCAP schema).
        rihs01 : str
            RIHS01 type hash (``metadata.yaml``'s ``type_description_hash``).
        qos : list of dict
            Offered QoS profiles in the rosbag2 v9 layout (``rosbags`` ``dump_qos_v9``).
        serialization_format : str
        """
        if not self._open:
            raise BagError(f'{self.path}: bag not open')
        if self._check_topic(topic, msgtype):
            return
        import yaml
        sid = self._schemas.get(msgtype)
        if sid is None:
            sid = self._mcap.register_schema(name=msgtype, encoding='ros2msg',
                                             data=msgdef.encode())
            self._schemas[msgtype] = sid
        qos_text = yaml.safe_dump(qos, default_flow_style=False, sort_keys=False).strip() \
            if qos else ''
        self._channels[topic] = self._mcap.register_channel(
            topic=topic, message_encoding=serialization_format, schema_id=sid,
            metadata={'offered_qos_profiles': qos_text})
        self._meta[topic] = {'name': topic, 'type': msgtype,
                             'serialization_format': serialization_format,
                             'offered_qos_profiles': qos, 'type_description_hash': rihs01}
        self._types[topic] = msgtype
        self.counts[topic] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview,
              publish_time_ns: int | None = None) -> None:
        """Write one CDR-serialised message on an added topic at ``timestamp_ns`` (log time)."""
        cid = self._channels.get(topic)
        if cid is None:
            raise BagError(f'{self.path}: topic {topic!r} was not added')
        t = int(timestamp_ns)
        self._mcap.add_message(channel_id=cid, log_time=t, data=bytes(data),
                               publish_time=t if publish_time_ns is None else int(publish_time_ns),
                               sequence=self.counts[topic] & 0xFFFFFFFF)
        self.counts[topic] += 1
        self.start_ns = t if self.start_ns is None else min(self.start_ns, t)
        self.end_ns = t if self.end_ns is None else max(self.end_ns, t)

    def write_msg(self, topic: str, timestamp_ns: int, msg: Any) -> None:
        """Serialise a rosbags message object and write it."""
        self.write(topic, timestamp_ns, self.registry.serialize(msg, self._types[topic]))

    def flush(self) -> None:
        """Write the chunk in progress (if it holds messages) and flush the file."""
        if self._open:
            self._mcap.flush()
            if self._fsync:
                os.fsync(self._fh.fileno())

    def metadata(self) -> dict:
        """The ``metadata.yaml`` content (``rosbag2_bagfile_information``) of what was written."""
        start = self.start_ns or 0
        duration = max(0, (self.end_ns or 0) - start)
        count = sum(self.counts.values())
        name = self.storage_file.name
        return {
            'version': self.VERSION, 'storage_identifier': 'mcap',
            'relative_file_paths': [name],
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count,
            'topics_with_message_count': [
                {'topic_metadata': meta, 'message_count': self.counts[topic]}
                for topic, meta in self._meta.items()],
            'compression_format': '', 'compression_mode': '',
            'files': [{'path': name, 'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration}, 'message_count': count}],
            'custom_data': dict(self.custom_data) or None,
            'ros_distro': 'jazzy',
        }

    def close(self) -> None:
        """Finish the MCAP file (summary, index) and write metadata.yaml."""
        if self._open:
            import yaml
            self._open = False
            info = self.metadata()
            self._mcap.add_metadata('rosbag2', {'serialized_metadata': yaml.safe_dump(
                info, default_flow_style=False, sort_keys=False).strip()})
            self._mcap.finish()
            self._fh.close()
            tmp = self.path / 'metadata.yaml.tmp'
            tmp.write_text(yaml.safe_dump({'rosbag2_bagfile_information': info},
                                          default_flow_style=False, sort_keys=False))
            tmp.replace(self.path / 'metadata.yaml')


@dataclass(frozen=True)
class BagMessage:
    """One message read back from a bag.

    Attributes
    ----------
    topic, msgtype : str
    timestamp : int
        Record (receive) time [ns].
    msg : object
        Deserialised rosbags message (attribute access like an rclpy message).
    """

    topic: str
    msgtype: str
    timestamp: int
    msg: Any


@dataclass(frozen=True)
class TopicInfo:
    """Topic summary as ``ros2 bag info`` prints it."""

    topic: str
    msgtype: str
    count: int


def _bag_dir(path: str | os.PathLike) -> Path:
    p = Path(path)
    if (p.is_dir() and not (p / 'metadata.yaml').is_file()
            and (p / 'bag' / 'metadata.yaml').is_file()):
        p = p / 'bag'   # a run folder
    if not (p / 'metadata.yaml').is_file():
        if p.is_dir() and any(p.glob('*.mcap')):
            raise BagError(f'{p}: no metadata.yaml: the recording was not closed (recorder '
                           'killed?); truss_bringup.bag_recover.recover_bag (or `trussbot '
                           'analyze`) rewrites it')
        raise BagError(f'{p}: not a rosbag2 bag (no metadata.yaml)')
    return p


def _mcap_files(bag: Path) -> list[Path]:
    """The bag's storage files, from metadata.yaml (PyYAML's C loader: fast) or a glob."""
    import yaml
    loader = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)
    try:
        meta = yaml.load((bag / 'metadata.yaml').read_text(), Loader=loader)
        info = meta['rosbag2_bagfile_information']
        if info.get('storage_identifier') != 'mcap':
            raise BagError(f'{bag}: storage {info.get("storage_identifier")!r}, expected mcap')
        files = [bag / f for f in info['relative_file_paths']]
    except (KeyError, TypeError, yaml.YAMLError) as err:
        raise BagError(f'{bag}/metadata.yaml: malformed ({err})') from None
    missing = [f for f in files if not f.is_file()]
    if missing:
        raise BagError(f'{bag}: storage file(s) missing: {", ".join(map(str, missing))}')
    return files


def schema_store(schemas: Iterable[Any]) -> Typestore:
    """Typestore built only from the MCAP schemas (the bag's own definitions)."""
    typs: dict[str, Any] = {}
    for sc in schemas:
        if sc.encoding != 'ros2msg':
            raise BagError(f'schema {sc.name}: encoding {sc.encoding!r} not supported '
                           '(expected ros2msg)')
        typs.update(get_types_from_msg(sc.data.decode(), sc.name))
    store = get_typestore(Stores.EMPTY)
    store.register(typs)
    return store


def bag_topics(path: str | os.PathLike, engine: str = 'mcap') -> dict[str, TopicInfo]:
    """Topic -> :class:`TopicInfo` (type, message count) of a bag (bag dir or run folder).

    ``engine``: ``'mcap'`` (the MCAP summary, read with the ``mcap`` library) or ``'rosbags'``
    (the rosbags reader: metadata.yaml + MCAP).
    """
    p = _bag_dir(path)
    out: dict[str, TopicInfo] = {}
    if engine == 'rosbags':
        with AnyReader([p]) as reader:
            for conn in reader.connections:
                prev = out.get(conn.topic)
                count = conn.msgcount + (prev.count if prev else 0)
                out[conn.topic] = TopicInfo(conn.topic, conn.msgtype, count)
        return out
    if engine != 'mcap':
        raise BagError(f'engine {engine!r}: expected "mcap" or "rosbags"')
    from mcap.reader import make_reader
    for f in _mcap_files(p):
        with open(f, 'rb') as fh:
            summary = make_reader(fh).get_summary()
        if summary is None or summary.statistics is None:
            raise BagError(f'{f}: MCAP file has no summary (recording not closed?)')
        counts = summary.statistics.channel_message_counts
        for cid, ch in summary.channels.items():
            sc = summary.schemas.get(ch.schema_id)
            prev = out.get(ch.topic)
            out[ch.topic] = TopicInfo(ch.topic, sc.name if sc else '',
                                      counts.get(cid, 0) + (prev.count if prev else 0))
    return out


def read_messages(path: str | os.PathLike, topics: Iterable[str] | None = None,
                  engine: str = 'mcap') -> Iterator[BagMessage]:
    """Messages of a bag in log-time order, deserialised with the bag's own definitions.

    Parameters
    ----------
    path : path-like
        Bag directory (or a run folder holding ``bag/``).
    topics : iterable of str, optional
        Only these topics (all when None).
    engine : {'mcap', 'rosbags'}
        Read with the ``mcap`` library (types built from the MCAP schemas; fast) or with the
        rosbags reader (``AnyReader``, which also checks the stored type hashes).
    """
    p = _bag_dir(path)
    wanted = None if topics is None else set(topics)
    if engine == 'rosbags':
        with AnyReader([p]) as reader:
            conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
            if not conns:
                return
            for conn, timestamp, raw in reader.messages(connections=conns):
                yield BagMessage(conn.topic, conn.msgtype, timestamp,
                                 deserialize_cdr(reader.typestore, raw, conn.msgtype))
        return
    if engine != 'mcap':
        raise BagError(f'engine {engine!r}: expected "mcap" or "rosbags"')
    from mcap.reader import make_reader
    for f in _mcap_files(p):
        with open(f, 'rb') as fh:
            reader = make_reader(fh)
            summary = reader.get_summary()
            if summary is None:
                raise BagError(f'{f}: MCAP file has no summary (recording not closed?)')
            store = schema_store(summary.schemas.values())
            names = {sid: sc.name for sid, sc in summary.schemas.items()}
            sel = None if wanted is None else [t for t in
                                               {c.topic for c in summary.channels.values()}
                                               if t in wanted]
            if sel is not None and not sel:
                continue
            for _schema, channel, message in reader.iter_messages(topics=sel,
                                                                 log_time_order=True):
                msgtype = names[channel.schema_id]
                yield BagMessage(channel.topic, msgtype, message.log_time,
                                 deserialize_cdr(store, message.data, msgtype))
