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

__all__ = ['encode', 'decode', 'Decoded', 'WireError']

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
