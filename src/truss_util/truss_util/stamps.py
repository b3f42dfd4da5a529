"""Stamps: ``builtin_interfaces/Time`` <-> float seconds (the one conversion of the stack).

Pure: the message class is imported only when a ``Time`` is built.
"""
from __future__ import annotations

from typing import Any

__all__ = ['to_sec', 'from_sec']


def to_sec(stamp: Any) -> float:
    """Seconds of a ``builtin_interfaces/Time``, of a ``std_msgs/Header`` (its ``stamp``) or of a
    message with a ``header`` or a ``stamp`` field."""
    if hasattr(stamp, 'header'):
        stamp = stamp.header
    s = getattr(stamp, 'stamp', stamp)
    return float(s.sec) + 1e-9 * float(s.nanosec)


def from_sec(t: float):
    """Seconds -> ``builtin_interfaces/Time`` (nearest nanosecond, ``t >= 0``)."""
    from builtin_interfaces.msg import Time
    ns = int(round(float(t) * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
