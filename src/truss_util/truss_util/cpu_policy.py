"""Linux CPU scheduling policy of a node process (pure: ``os`` only, no rclpy).

The nodes' read-only ``cpu_policy`` parameter (roller_node, admm_node, truss_planner) goes
through :func:`apply_cpu_policy`:

- ``'normal'``: ``SCHED_OTHER``, the default of every process;
- ``'batch'``: ``SCHED_BATCH``, for running a whole collective on one small machine (12-13
  processes on 2 cores). The kernel then treats the processes as CPU-bound: a process woken by a
  message does not preempt the one running, so a process runs longer per switch and finds more of
  its round's messages already there. On this 2-core VM that gave 11-17 % more synchronous ADMM
  iterations per second between 12 processes than ``'normal'`` in back-to-back runs
  (``bench/bench_admm.py``). It needs no privileges. On a real robot, where every module has its
  own computer, keep ``'normal'``: batch trades wake-up latency for throughput;
- ``'idle'``: ``SCHED_IDLE``, for background work that must not take CPU from a control loop on
  the same machine: the thread runs only on CPU time no ``normal`` or ``batch`` thread wants.
  The demo gives it to the planner, whose greedy horizons take seconds of CPU each; on a
  saturated 2-core machine the collective's container was otherwise starved between cycles.
  A fully loaded machine can starve an ``idle`` thread indefinitely: keep it for work whose
  delay is harmless (the collective tracks or holds the last schedule meanwhile).

``'normal'`` and ``'batch'`` are set on *every* thread of the process (DDS creates its receive and
event threads in ``rclpy.init`` and at node creation, before parameters can be read); threads
started later inherit it from the thread that starts them. ``'idle'`` is set on the calling thread
alone (the node's executor thread, where its callbacks, and so its planning, run) and on the
threads it starts later; the DDS threads keep their policy. With every thread of the planner on
``SCHED_IDLE``, its discovery traffic starved as well: the 36-module collective's owner filters
(:mod:`admm_node.owned_topics`) could not attribute the planner's gait schedules to it and held
six of them back for 52 s, while the robot stood still.
"""
from __future__ import annotations

import os

__all__ = ['CPU_POLICIES', 'check_cpu_policy', 'apply_cpu_policy', 'thread_policies']

CPU_POLICIES = {'normal': os.SCHED_OTHER, 'batch': os.SCHED_BATCH, 'idle': os.SCHED_IDLE}


def check_cpu_policy(policy: str, what: str = 'parameter cpu_policy') -> str:
    """``policy`` if it is a key of :data:`CPU_POLICIES`, else ValueError naming ``what``."""
    if policy not in CPU_POLICIES:
        raise ValueError(f'{what}: expected one of {sorted(CPU_POLICIES)}, got {policy!r}')
    return policy


def apply_cpu_policy(policy: str, what: str = 'parameter cpu_policy') -> int:
    """Set ``policy`` (a key of :data:`CPU_POLICIES`) on every thread of this process (``'idle'``:
    on the calling thread; module docstring).

    Parameters
    ----------
    policy : str
        A key of :data:`CPU_POLICIES`.
    what : str
        Name of the setting, for the error message.

    Returns
    -------
    int
        Number of threads set (threads that ended meanwhile are skipped).

    Raises
    ------
    ValueError
        For an unknown ``policy``, naming ``what`` and the value.
    """
    kind, n = CPU_POLICIES[check_cpu_policy(policy, what)], 0
    if kind == os.SCHED_IDLE:                   # this thread alone (module docstring)
        os.sched_setscheduler(0, kind, os.sched_param(0))
        return 1
    for tid in os.listdir('/proc/self/task'):
        try:
            os.sched_setscheduler(int(tid), kind, os.sched_param(0))
            n += 1
        except ProcessLookupError:          # the thread ended while we iterated
            continue
    return n


def thread_policies() -> dict[int, int]:
    """Thread id -> scheduling policy (``os.SCHED_*``) of every thread of this process."""
    out = {}
    for tid in os.listdir('/proc/self/task'):
        try:
            out[int(tid)] = os.sched_getscheduler(int(tid))
        except ProcessLookupError:
            continue
    return out
