"""Temporal Rerun rows kept per entity and sent as columns (no rclpy).

Converting a recorded run message by message (one ``rr.log`` per row) leaves the chunking to the
SDK's batcher, which cuts the stream into one small chunk per entity every few milliseconds of
wall time: a long run becomes thousands of chunks (``rerun rrd stats`` calls it unoptimised).
:class:`ColumnBuffer` keeps each entity's rows instead and sends its whole series with
``rr.send_columns`` (a :class:`rerun.TimeColumn` per timeline, the archetype's
``columns(...).partition(...)`` per field), in chunks of about ``chunk_bytes``.
"""
from __future__ import annotations

import math
from itertools import chain
from typing import Any

import numpy as np

__all__ = ['ColumnBuffer', 'Index', 'as_batch']

#: The time of one row: ``(timeline, kind, value)`` per timeline, kind ``'duration'`` (seconds)
#: or ``'sequence'`` (integer); rows are sorted by the first timeline when sent.
Index = tuple[tuple[str, str, float | int], ...]


def as_batch(value: Any) -> Any:
    """A field value as a batch (a sequence of instances): a scalar or a string is one instance."""
    if isinstance(value, (str, bytes, bool, int, float, np.generic)):
        return [value]
    return value


def _nbytes(batch: Any) -> int:
    """Rough size of a batch in a chunk (floats stored as 32 bit)."""
    if isinstance(batch, np.ndarray):
        return 4 * batch.size
    return sum(4 * np.size(x) if not isinstance(x, str) else len(x) + 4 for x in batch)


def _flatten(batches: list) -> Any:
    """The rows' batches as one: arrays of one trailing shape stacked, anything else chained."""
    if batches and all(isinstance(b, np.ndarray) and b.ndim >= 1 for b in batches) \
            and len({b.shape[1:] for b in batches}) == 1:
        return np.concatenate(batches)
    return list(chain.from_iterable(batches))


class _Series:
    """The rows of one entity: one archetype, the same timelines and fields in every row."""

    __slots__ = ('archetype', 'timelines', 'times', 'fields', 'nbytes')

    def __init__(self, archetype: type, index: Index, fields: Any) -> None:
        self.archetype = archetype
        self.timelines = tuple((name, kind) for name, kind, _ in index)
        self.times: list[list[float | int]] = [[] for _ in index]
        self.fields: dict[str, list] = {f: [] for f in fields}
        self.nbytes = 0


class ColumnBuffer:
    """Rows of temporal data per entity, sent as columns by :meth:`send`.

    Parameters
    ----------
    recording : rerun.RecordingStream
    chunk_bytes : int
        Approximate size of one sent chunk; an entity's series larger than this is split into
        equal row ranges (the viewer's and ``rerun rrd optimize``'s object-store target is 2 MiB).
    max_bytes : int
        Send everything kept so far once the rows reach this size (bounds the memory of very
        long runs, at the price of one more chunk per entity).
    """

    def __init__(self, recording: Any, chunk_bytes: int = 3 << 19,
                 max_bytes: int = 256 << 20) -> None:
        self.rec = recording
        self.chunk_bytes = int(chunk_bytes)
        self.max_bytes = int(max_bytes)
        self._series: dict[str, _Series] = {}
        self._nbytes = 0

    def __len__(self) -> int:
        """Number of rows kept."""
        return sum(len(s.times[0]) for s in self._series.values())

    def add(self, entity: str, archetype: type, index: Index, fields: dict[str, Any]) -> None:
        """Keep one row of ``entity``: ``archetype``'s ``fields`` (each a batch, or a scalar / str
        for one instance) at the times ``index``."""
        s = self._series.get(entity)
        if s is None:
            s = self._series[entity] = _Series(archetype, index, fields)
        if (archetype is not s.archetype or fields.keys() != s.fields.keys()
                or tuple((n, k) for n, k, _ in index) != s.timelines):
            raise ValueError(f'{entity}: every row needs the same archetype, fields and '
                             f'timelines as the first ({s.archetype.__name__}, '
                             f'{list(s.fields)}, {s.timelines})')
        for times, (_, _, value) in zip(s.times, index):
            times.append(value)
        size = 16
        for name, value in fields.items():
            batch = as_batch(value)
            s.fields[name].append(batch)
            size += _nbytes(batch)
        s.nbytes += size
        self._nbytes += size
        if self._nbytes >= self.max_bytes:
            self.send()

    def send(self) -> None:
        """Send every entity's rows (``rr.send_columns``) and forget them."""
        for entity, s in self._series.items():
            self._send(entity, s)
        self._series.clear()
        self._nbytes = 0

    def _send(self, entity: str, s: _Series) -> None:
        import rerun as rr
        first = np.asarray(s.times[0])
        order = np.argsort(first, kind='stable')
        n_chunks = max(1, min(len(order), math.ceil(s.nbytes / self.chunk_bytes)))
        for rows in np.array_split(order, n_chunks):
            indexes = [rr.TimeColumn(name, **{kind: np.asarray(times)[rows]})
                       for (name, kind), times in zip(s.timelines, s.times)]
            columns = []
            for name, batches in s.fields.items():
                part = [batches[i] for i in rows]
                columns.extend(s.archetype.columns(**{name: _flatten(part)})
                               .partition([len(b) for b in part]))
            rr.send_columns(entity, indexes=indexes, columns=columns, recording=self.rec)
