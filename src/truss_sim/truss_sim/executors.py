"""The executor behind every node's ``executor`` parameter (one place for the choice)."""
from __future__ import annotations

__all__ = ['EXECUTOR_KINDS', 'make_executor']

EXECUTOR_KINDS = ('events', 'single')


def make_executor(kind: str, what: str = 'parameter executor'):
    """``'events'``: ``rclpy.experimental.EventsExecutor``; ``'single'``: ``SingleThreadedExecutor``.

    Raises
    ------
    ValueError
        For any other ``kind``, naming ``what`` (the parameter) and the value.
    """
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    if kind == 'single':
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor()
    raise ValueError(f"{what}: expected 'events' or 'single', got {kind!r}")
