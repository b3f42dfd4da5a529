"""Recover a bag whose writer was killed: what ``mcap recover`` does, for a rosbag2 MCAP bag.

A recorder killed with SIGKILL (or a machine that loses power) leaves an ``.mcap`` file without
summary and footer, and no ``metadata.yaml``: indexed readers (``mcap``'s ``make_reader``,
Foxglove, rosbags) reject it. Its records up to the cut are intact, though, so
:func:`recover_bag` reads the file front to back with a stream reader
(:class:`mcap.stream_reader.StreamReader`, CRCs checked), keeps every complete message together
with its schema and channel, stops at the first incomplete or damaged record, and rewrites a valid
indexed bag with :class:`truss_bringup.bag.BagWriter` (chunk and message indexes, summary,
statistics, ``metadata.yaml`` with the type hashes recomputed from the stored definitions). The
original file is kept beside it as ``<name>.mcap.incomplete``; ``metadata.yaml``'s
``custom_data`` says the bag was cut short (``cut_short: 'true'``), so later readers can tell.

No rclpy: pure file handling.
"""
from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from truss_bringup.bag import BagError, BagWriter, schema_store

__all__ = ['RecoveryReport', 'recover_bag', 'bag_is_complete', 'find_bag', 'INCOMPLETE_SUFFIX',
           'cut_short_info']

INCOMPLETE_SUFFIX = '.incomplete'


@dataclass
class RecoveryReport:
    """What :func:`recover_bag` found and kept.

    Attributes
    ----------
    bag : Path
        The bag directory.
    recovered : bool
        True if the bag was rewritten (False: it was complete already).
    messages : int
        Messages kept.
    counts : dict
        Topic -> messages kept.
    start_ns, end_ns : int or None
        Log time of the first and last message kept [ns].
    stop_reason : str
        Why reading stopped (``'end of file'`` for a clean cut between records, else the
        incomplete or damaged record).
    dropped_messages : int
        Complete messages dropped because their channel or schema was never written.
    original : Path or None
        The kept original (``<name>.mcap.incomplete``).
    """

    bag: Path
    recovered: bool
    messages: int = 0
    counts: dict[str, int] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None
    stop_reason: str = ''
    dropped_messages: int = 0
    original: Path | None = None

    @property
    def span_s(self) -> float:
        """Seconds between the first and the last message kept."""
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) * 1e-9

    def describe(self) -> str:
        """One line for a user."""
        if not self.recovered:
            return f'{self.bag}: complete bag, nothing to recover'
        t0 = 0.0 if self.start_ns is None else self.start_ns * 1e-9
        t1 = 0.0 if self.end_ns is None else self.end_ns * 1e-9
        return (f'{self.bag}: the recording was cut short ({self.stop_reason}); recovered '
                f'{self.messages} messages on {len(self.counts)} topics, t = {t0:.3f} .. '
                f'{t1:.3f} s ({self.span_s:.1f} s); the original is kept as '
                f'{self.original.name if self.original else "?"}')


def find_bag(path: str | os.PathLike) -> Path:
    """The bag directory of ``path``: a bag directory (with ``metadata.yaml`` or only an
    ``.mcap``), or a run folder holding ``bag/``.

    Raises
    ------
    BagError
        When ``path`` holds neither.
    """
    p = Path(path)
    if p.is_dir() and not _has_bag(p) and _has_bag(p / 'bag'):
        p = p / 'bag'
    if not _has_bag(p):
        raise BagError(f'{p}: not a rosbag2 bag (no metadata.yaml and no .mcap file)')
    return p


def _has_bag(p: Path) -> bool:
    return p.is_dir() and ((p / 'metadata.yaml').is_file() or any(p.glob('*.mcap')))


def _mcap_has_summary(f: Path) -> bool:
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    try:
        with open(f, 'rb') as fh:
            summary = make_reader(fh).get_summary()
    except (McapError, OSError, ValueError, EOFError):
        return False
    return summary is not None


def bag_is_complete(path: str | os.PathLike) -> bool:
    """True if the bag has ``metadata.yaml`` and every ``.mcap`` file has its summary."""
    bag = find_bag(path)
    files = sorted(bag.glob('*.mcap'))
    return ((bag / 'metadata.yaml').is_file() and bool(files)
            and all(_mcap_has_summary(f) for f in files))


def cut_short_info(path: str | os.PathLike) -> dict | None:
    """``custom_data`` of a bag that :func:`recover_bag` rewrote (None for a complete original)."""
    import yaml
    bag = find_bag(path)
    meta = bag / 'metadata.yaml'
    if not meta.is_file():
        return None
    try:
        info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
    except (KeyError, TypeError, yaml.YAMLError):
        return None
    custom = info.get('custom_data') or {}
    return dict(custom) if custom.get('cut_short') == 'true' else None


def recover_bag(path: str | os.PathLike) -> RecoveryReport:
    """Rewrite a bag cut short by its writer's death into a valid indexed bag (idempotent).

    Parameters
    ----------
    path : path-like
        Bag directory or run folder (see :func:`find_bag`). It must hold exactly one ``.mcap``
        file (what the recorder writes).

    Returns
    -------
    RecoveryReport
        ``recovered=False`` when the bag was complete already (nothing is touched).

    Raises
    ------
    BagError
        No bag, several ``.mcap`` files, or no readable MCAP header.
    """
    bag = find_bag(path)
    if bag_is_complete(bag):
        return RecoveryReport(bag=bag, recovered=False)
    files = sorted(bag.glob('*.mcap'))
    if len(files) != 1:
        raise BagError(f'{bag}: expected one .mcap file to recover, found {len(files)}')
    src = files[0]
    original = src.with_name(src.name + INCOMPLETE_SUFFIX)
    if original.exists():
        raise BagError(f'{bag}: {original.name} exists already (recovered before?)')
    tmp = bag.parent / f'.{bag.name}.recovering'
    if tmp.exists():
        shutil.rmtree(tmp)
    report = RecoveryReport(bag=bag, recovered=True, original=original)
    writer = BagWriter(tmp, storage_name=src.stem)
    try:
        with writer:
            _copy_stream(src, writer, report)
            writer.custom_data.update({
                'cut_short': 'true', 'recovered_from': original.name,
                'recovered_messages': str(report.messages), 'stop_reason': report.stop_reason})
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    os.replace(src, original)
    os.replace(tmp / src.name, src)
    stale = bag / 'metadata.yaml'
    if stale.is_file():
        os.replace(stale, bag / ('metadata.yaml' + INCOMPLETE_SUFFIX))
    os.replace(tmp / 'metadata.yaml', bag / 'metadata.yaml')
    shutil.rmtree(tmp, ignore_errors=True)
    report.counts = dict(writer.counts)
    report.start_ns, report.end_ns = writer.start_ns, writer.end_ns
    return report


def _copy_stream(src: Path, writer: BagWriter, report: RecoveryReport) -> None:
    """Every complete message of ``src`` (stream order) into ``writer``; fills ``report``."""
    import struct

    from mcap.exceptions import EndOfFile, InvalidMagic, McapError
    from mcap.records import Channel, Footer, Message, Schema
    from mcap.stream_reader import StreamReader

    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    added: dict[int, str] = {}          # channel id -> topic in the new bag
    hashes: dict[str, str] = {}         # msgtype -> RIHS01 of the stored definition
    with open(src, 'rb') as fh:
        reader = StreamReader(fh, validate_crcs=True)
        try:
            for rec in reader.records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    topic = added.get(rec.channel_id)
                    if topic is None:
                        topic = _add_channel(writer, rec.channel_id, channels, schemas, hashes)
                        if topic is None:
                            report.dropped_messages += 1
                            continue
                        added[rec.channel_id] = topic
                    writer.write(topic, rec.log_time, rec.data, publish_time_ns=rec.publish_time)
                    report.messages += 1
                elif isinstance(rec, Footer):
                    report.stop_reason = 'footer reached: the file was complete'
                    return
        except InvalidMagic as err:
            if report.messages == 0 and not schemas:
                raise BagError(f'{src}: not an MCAP file ({err})') from None
            report.stop_reason = f'damaged record after {report.messages} messages ({err})'
            return
        except EndOfFile:
            report.stop_reason = 'the file ends inside a record'
            return
        except (McapError, struct.error, ValueError, EOFError) as err:
            report.stop_reason = (f'damaged or incomplete record after {report.messages} '
                                  f'messages ({type(err).__name__}: {err})')
            return
    report.stop_reason = 'the file ends without summary and footer'


def _add_channel(writer: BagWriter, cid: int, channels: dict, schemas: dict,
                 hashes: dict) -> str | None:
    """Add channel ``cid`` to ``writer`` from its stored records; None if they are missing."""
    import yaml

    ch = channels.get(cid)
    sc = schemas.get(ch.schema_id) if ch is not None else None
    if ch is None or sc is None or sc.encoding != 'ros2msg':
        return None
    msgdef = sc.data.decode()
    if sc.name not in hashes:
        try:
            hashes[sc.name] = schema_store([sc]).hash_rihs01(sc.name)
        except Exception as err:  # noqa: BLE001 - rosbags raises several kinds on bad text
            raise BagError(f'schema {sc.name}: stored definition does not parse: {err}') from None
    text = ch.metadata.get('offered_qos_profiles', '')
    try:
        qos = yaml.safe_load(text) if text else []
    except yaml.YAMLError:
        qos = []
    writer.add_channel(ch.topic, sc.name, msgdef, hashes[sc.name],
                       qos if isinstance(qos, list) else [], ch.message_encoding)
    return ch.topic
