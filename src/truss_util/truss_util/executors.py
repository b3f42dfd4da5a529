"""The executor behind every node's ``executor`` parameter, and how a node's ``main()`` spins it
(one place for both)."""
from __future__ import annotations

__all__ = ['EXECUTOR_KINDS', 'check_executor', 'make_executor', 'spin_until_shutdown']

EXECUTOR_KINDS = ('events', 'single')


def check_executor(kind: str, what: str = 'parameter executor') -> str:
    """``kind`` if it is one of :data:`EXECUTOR_KINDS`, else ValueError naming ``what``."""
    if kind not in EXECUTOR_KINDS:
        raise ValueError(f"{what}: expected 'events' or 'single', got {kind!r}")
    return kind


def make_executor(kind: str, what: str = 'parameter executor', context=None):
    """``'events'``: ``rclpy.experimental.EventsExecutor``; ``'single'``:
    ``SingleThreadedExecutor``.

    Raises
    ------
    ValueError
        For any other ``kind``, naming ``what`` (the parameter) and the value.
    """
    if check_executor(kind, what) == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor(context=context)


def spin_until_shutdown(executor, context=None, period: float = 0.1, stop=None) -> None:
    """Run ``executor`` until ``context`` (default: rclpy's) is shut down
    (Ctrl-C, ``rclpy.shutdown``), or until ``stop`` (a ``threading.Event``, optional) is set:
    within ``period`` s of either.

    The EventsExecutor spins ``spin_until_future_complete`` on a future that never completes,
    ``period`` s at a time, checking ``context.ok()`` in between; the SingleThreadedExecutor
    spins ``spin_once(period)`` in a loop (its ``spin_until_future_complete`` adds two done
    callbacks to the future per call: a leak here). Returns (no ExternalShutdownException) once
    the context is shut down. Why not the simpler forms:

    - ``executor.spin()``: the EventsExecutor's does not return on SIGINT here;
    - the EventsExecutor's ``spin_once()`` in a loop: a return to Python per callback, which cost
      57 us of main-thread CPU per received message against 42 us for this form (1 writer,
      3 readers, empty raw callback, back-to-back runs on this machine) -- and a synchronous
      ADMM round takes three messages per agent.
    """
    import rclpy
    from rclpy.executors import Executor, ExternalShutdownException
    from rclpy.task import Future
    ctx = context if context is not None else rclpy.get_default_context()

    def running() -> bool:
        return ctx.ok() and (stop is None or not stop.is_set())
    try:
        if isinstance(executor, Executor):          # the Python executors
            while running():
                executor.spin_once(timeout_sec=period)
            return
        never = Future()
        while running():
            executor.spin_until_future_complete(never, timeout_sec=period)
    except ExternalShutdownException:             # the context was shut down while waiting
        return
