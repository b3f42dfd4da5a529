"""Stamps: ``builtin_interfaces/Time`` <-> float seconds (the one conversion of the stack).

Pure: the message class is imported only when a ``Time`` is built.
"""
from __future__ import annotations

from typing import Any

__all__ = ['to_sec', 'from_sec', 'seconds_reader', 'nanoseconds_reader']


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


def nanoseconds_reader(clock):
    """A function returning ``clock``'s time in integer nanoseconds, the value of
    ``clock.now().nanoseconds`` without building an ``rclpy.time.Time`` per call (about 2 us
    against 8 us on the reference machine; the ADMM exchange reads the clock for every message).

    ``clock``: an ``rclpy.clock.Clock`` (a node's ``get_clock()``, which follows ``/clock`` under
    ``use_sim_time``: the override lives in the same handle).
    """
    handle = clock.handle
    return lambda: handle.get_now().nanoseconds


def seconds_reader(clock):
    """A function returning ``clock``'s time in float seconds (see :func:`nanoseconds_reader`)."""
    handle = clock.handle
    return lambda: handle.get_now().nanoseconds * 1e-9
