"""Fast CDR encoding of truss_msgs/AdmmExchange (pure Python + numpy, no rclpy).

The exchange publishes and takes *serialized* messages (rclpy ``publish(bytes)`` and
``create_subscription(..., raw=True)``), so the hot path of a synchronous round never builds a
Python message object. The layout is plain XCDR1 little-endian, as rmw_fastrtps writes it
(checked against ``rclpy.serialization`` in the tests)::

    encapsulation 00 01 00 00
    int32 stamp.sec, uint32 stamp.nanosec
    uint32 len(sender)+1, sender bytes, NUL            (string)
    uint32 sender_id                                    (align 4)
    uint64 cycle                                        (align 8)
    uint8 phase
    uint32 iteration                                    (align 4)
    uint32 len(x), float64 x[...]                       (align 4, then 8)
    float64 primal_residual, float64 dual_residual      (align 8)
    uint8 converged

Alignment is relative to the start of the body (after the 4-byte encapsulation header).
"""
from __future__ import annotations

import struct
from typing import NamedTuple

import numpy as np

__all__ = ['encode', 'decode', 'Decoded', 'WireError', 'Encoder', 'Decoder']

_HDR = b'\x00\x01\x00\x00'


class WireError(ValueError):
    """A serialized AdmmExchange message is malformed."""


class Decoded(NamedTuple):
    sender: str
    sender_id: int
    cycle: int
    phase: int
    iteration: int
    x: np.ndarray
    primal: float
    dual: float
    converged: bool


def _pad(n: int, a: int) -> int:
    return (-n) % a


def encode(sender: str, sender_id: int, cycle: int, phase: int, iteration: int, x: np.ndarray,
           primal: float = 0.0, dual: float = 0.0, converged: bool = False, sec: int = 0,
           nanosec: int = 0) -> bytes:
    """Serialize one AdmmExchange message (see the module docstring for the layout)."""
    sb = sender.encode('utf-8') + b'\x00'
    parts = [struct.pack('<iI', int(sec), int(nanosec)),
             struct.pack('<I', len(sb)), sb]
    off = 8 + 4 + len(sb)
    p = _pad(off, 4)
    parts.append(b'\x00' * p)
    off += p
    parts.append(struct.pack('<I', int(sender_id)))
    off += 4
    p = _pad(off, 8)
    parts.append(b'\x00' * p)
    off += p
    parts.append(struct.pack('<QB', int(cycle), int(phase)))
    off += 9
    p = _pad(off, 4)
    parts.append(b'\x00' * p)
    off += p
    xa = np.ascontiguousarray(x, dtype='<f8').reshape(-1)
    parts.append(struct.pack('<II', int(iteration), xa.size))
    off += 8
    if xa.size:
        p = _pad(off, 8)
        parts.append(b'\x00' * p)
        off += p
        parts.append(xa.tobytes())
        off += 8 * xa.size
    p = _pad(off, 8)
    parts.append(b'\x00' * p)
    parts.append(struct.pack('<ddB', float(primal), float(dual), 1 if converged else 0))
    return _HDR + b''.join(parts)


def decode(buf: bytes) -> Decoded:
    """Parse a serialized AdmmExchange message; raises :class:`WireError` when malformed."""
    try:
        if buf[:2] != b'\x00\x01':
            raise WireError('not little-endian CDR')
        b = memoryview(buf)[4:]
        (n_s,) = struct.unpack_from('<I', b, 8)
        sender = bytes(b[12:12 + n_s - 1]).decode('utf-8')
        off = 12 + n_s
        off += _pad(off, 4)
        (sender_id,) = struct.unpack_from('<I', b, off)
        off += 4
        off += _pad(off, 8)
        cycle, phase = struct.unpack_from('<QB', b, off)
        off += 9
        off += _pad(off, 4)
        iteration, n_x = struct.unpack_from('<II', b, off)
        off += 8
        if n_x:
            off += _pad(off, 8)
            if off + 8 * n_x > len(b):
                raise WireError('x runs past the end of the message')
            x = np.frombuffer(b, dtype='<f8', count=n_x, offset=off).copy()
            off += 8 * n_x
        else:
            x = np.zeros(0)
        off += _pad(off, 8)
        primal, dual, conv = struct.unpack_from('<ddB', b, off)
    except (struct.error, UnicodeDecodeError, IndexError) as exc:
        raise WireError(f'malformed AdmmExchange: {exc}') from None
    return Decoded(sender, int(sender_id), int(cycle), int(phase), int(iteration), x,
                   float(primal), float(dual), bool(conv))


class Encoder:
    """Fast serializer for one sender: the header up to ``sender_id`` is built once, the
    fixed-layout rest is packed with two ``struct`` calls and one buffer copy of ``x``.

    Produces exactly the bytes of :func:`encode` (tested).
    """

    def __init__(self, sender: str, sender_id: int) -> None:
        sb = sender.encode('utf-8') + b'\x00'
        head = struct.pack('<I', len(sb)) + sb                  # body offset 8..
        off = 8 + len(head)
        head += b'\x00' * _pad(off, 4)
        off = 8 + len(head)
        head += struct.pack('<I', int(sender_id))
        off += 4
        head += b'\x00' * _pad(off, 8)
        self._head = head
        off = 8 + len(head)                                      # cycle (uint64), aligned 8
        p = _pad(off + 9, 4)
        self._mid = struct.Struct(f'<QB{p}xII')                  # cycle, phase, iteration, len(x)
        off += 9 + p + 8
        self._xpad = _pad(off, 8)                                # x (float64[]), aligned 8
        self._x_off = 4 + off + self._xpad                       # in the whole buffer
        self._stamp = struct.Struct('<iI')
        self._tail = struct.Struct('<ddB')

    def encode(self, cycle: int, phase: int, iteration: int, x: np.ndarray, primal: float = 0.0,
               dual: float = 0.0, converged: bool = False, sec: int = 0, nanosec: int = 0) -> bytes:
        xa = np.ascontiguousarray(x, dtype='<f8').reshape(-1)
        n = xa.size
        mid = self._mid.pack(cycle, phase, iteration, n)
        if n:
            xb = xa.tobytes()
            pad = b'\x00' * self._xpad
        else:                               # empty sequence: no alignment of the elements
            xb = pad = b''
        off = 8 + len(self._head) + len(mid) + len(pad) + len(xb)
        return b''.join((_HDR, self._stamp.pack(sec, nanosec), self._head, mid, pad, xb,
                         b'\x00' * _pad(off, 8),
                         self._tail.pack(primal, dual, 1 if converged else 0)))


class Decoder:
    """Fast parser for messages of one known sender (one subscription per neighbour).

    :meth:`decode` checks the sender name bytes and reads the fixed-offset fields; ``x`` is a
    read-only ``np.frombuffer`` view of the message bytes (no copy). Raises :class:`WireError`
    when the message is not from ``sender`` or is malformed.
    """

    def __init__(self, sender: str) -> None:
        sb = sender.encode('utf-8') + b'\x00'
        self.sender = sender
        self._prefix = struct.pack('<I', len(sb)) + sb
        off = 8 + len(self._prefix)
        off += _pad(off, 4)
        self._id_off = 4 + off
        p8 = _pad(off + 4, 8)
        p4 = _pad(off + 4 + p8 + 9, 4)
        self._mid = struct.Struct(f'<I{p8}xQB{p4}xII')         # sender_id .. len(x)
        off += self._mid.size
        self._x_off = 4 + off + _pad(off, 8)
        self._x_off0 = 4 + off                                   # empty x: no alignment
        self._tail = struct.Struct('<ddB')

    def decode(self, buf: bytes):
        """Returns ``(sender_id, cycle, phase, iteration, x, primal, dual, converged)``."""
        p = self._prefix
        if buf[12:12 + len(p)] != p or buf[:2] != b'\x00\x01':
            raise WireError(f'not an AdmmExchange of {self.sender}')
        try:
            sid, cycle, phase, it, n = self._mid.unpack_from(buf, self._id_off)
            if n:
                xo = self._x_off
                x = np.frombuffer(buf, dtype='<f8', count=n, offset=xo)
                to = xo + 8 * n
            else:
                x = np.zeros(0)
                to = self._x_off0
            to += _pad(to - 4, 8)
            primal, dual, conv = self._tail.unpack_from(buf, to)
        except (struct.error, ValueError) as exc:
            raise WireError(f'malformed AdmmExchange from {self.sender}: {exc}') from None
        return sid, cycle, phase, it, x, primal, dual, bool(conv)

    def decode_round(self, buf: bytes):
        """What a synchronous round needs: ``(sender_id, cycle, phase, iteration, x)``.

        The same checks as :meth:`decode` (sender name, encapsulation, every field inside the
        buffer), without unpacking the residual tail; ``x`` is a read-only view of ``buf``
        (``np.zeros(0)`` when empty).
        """
        p = self._prefix
        if buf[12:12 + len(p)] != p or buf[:2] != b'\x00\x01':
            raise WireError(f'not an AdmmExchange of {self.sender}')
        try:
            sid, cycle, phase, it, n = self._mid.unpack_from(buf, self._id_off)
        except struct.error as exc:
            raise WireError(f'malformed AdmmExchange from {self.sender}: {exc}') from None
        if n:
            to = self._x_off + 8 * n
            end = to + _pad(to - 4, 8) + self._tail.size
            if len(buf) < end:
                raise WireError(f'malformed AdmmExchange from {self.sender}: {len(buf)} bytes, '
                                f'{end} needed for {n} elements')
            return sid, cycle, phase, it, np.frombuffer(buf, dtype='<f8', count=n,
                                                        offset=self._x_off)
        to = self._x_off0
        if len(buf) < to + _pad(to - 4, 8) + self._tail.size:
            raise WireError(f'malformed AdmmExchange from {self.sender}: {len(buf)} bytes')
        return sid, cycle, phase, it, np.zeros(0)
