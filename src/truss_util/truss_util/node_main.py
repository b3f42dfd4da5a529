"""The ``main()`` of every trussbot node: init, build the node, spin, tear down.

:func:`run_node` does what each node's entry point needs (Jazzy):

1. ``rclpy.init(args)`` (rcl parses ``--ros-args``: ``-p``, ``--params-file``, ``-r __ns:=...``);
2. builds the node; a start-up error -- a parameter out of range or of the wrong type
   (:class:`truss_util.params.ParameterError`), a bad robot, gait or parameter file, a malformed
   ``--ros-args`` -- prints **one line** ``<prog>: <what>`` naming the parameter or file on stderr
   and exits with status 2 (no traceback);
3. makes the executor of the node's ``executor`` parameter (:mod:`truss_util.executors`; a
   ``SingleThreadedExecutor`` when the node has none), applies the ``cpu_policy`` parameter when
   the node has one (:mod:`truss_util.cpu_policy`) and spins until shutdown (Ctrl-C);
4. finally destroys the node and calls ``rclpy.try_shutdown()``.

Errors raised while spinning are not start-up errors: they end the process with a traceback.
"""
from __future__ import annotations

import faulthandler
import re
import sys
from typing import Optional
from collections.abc import Callable, Sequence

__all__ = ['run_node', 'exit_watchdog', 'STARTUP_ERRORS']

#: What a node constructor raises for a bad parameter, file or argument (ParameterError and the
#: nodes' own checks are ValueErrors; rclpy raises ParameterException subclasses).
STARTUP_ERRORS: tuple[type[BaseException], ...] = (ValueError, OSError)


def exit_watchdog(seconds: float = 3.0) -> None:
    """End the process (exit status 1, thread tracebacks on stderr) if it still runs ``seconds``
    after this call.

    Call it right before tearing ROS down at the end of ``main()``. Fast DDS 2.14 (rmw_fastrtps,
    Jazzy) can deadlock while destroying a participant when the participants of the neighbours
    leave at the same moment -- as a whole collective does on Ctrl-C: the main thread spins in
    ``DomainParticipant::set_listener`` (100 % CPU, forever, holding the GIL) while a discovery
    thread waits in ``onWriterDiscovery`` for a lock it holds (seen with gdb in the 12-process
    benchmark). A Python timer thread cannot fire then (no GIL); ``faulthandler``'s watchdog is a
    C thread and can.
    """
    faulthandler.dump_traceback_later(seconds, exit=True)


def _fail(prog: str, text: str) -> None:
    print(f'{prog}: {text}', file=sys.stderr, flush=True)
    raise SystemExit(2)


def _default_spin(executor, node) -> None:  # noqa: ARG001
    from .executors import spin_until_shutdown
    spin_until_shutdown(executor)


def run_node(make_node: Callable[[], object], prog: str, args: Optional[Sequence[str]] = None, *,
             spin: Optional[Callable[[object, object], None]] = None,
             teardown_watchdog: Optional[float] = None, init_kwargs: Optional[dict] = None) -> None:
    """Run a node process (see the module docstring).

    Parameters
    ----------
    make_node : callable
        Builds the node (after ``rclpy.init``); raises a ValueError (or OSError) for a bad
        parameter or file.
    prog : str
        Name that starts the one-line start-up error message (the executable).
    args : sequence of str, optional
        Command line for ``rclpy.init`` (default ``sys.argv``).
    spin : callable, optional
        ``spin(executor, node)``: runs until shutdown (default: ``spin_until_shutdown``).
    teardown_watchdog : float, optional
        Arm :func:`exit_watchdog` with this many seconds before tearing ROS down.
    init_kwargs : dict, optional
        Further keyword arguments of ``rclpy.init`` (e.g. ``signal_handler_options``).
    """
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    from .cpu_policy import apply_cpu_policy
    from .executors import make_executor

    try:
        rclpy.init(args=args, **(init_kwargs or {}))
    except RuntimeError as exc:          # rcl's RCLError: malformed --ros-args, bad params file
        _fail(prog, re.sub(r',? at /\S+:\d+', '', ' '.join(str(exc).split())))
    node = None
    try:
        try:
            node = make_node()
            if node.has_parameter('executor'):
                executor = make_executor(node.get_parameter('executor').value)
            else:
                executor = SingleThreadedExecutor()
            if node.has_parameter('cpu_policy'):
                apply_cpu_policy(node.get_parameter('cpu_policy').value)
        except (*STARTUP_ERRORS, ParameterException) as exc:
            _fail(prog, ' '.join(str(exc).split()))
        executor.add_node(node)
        (spin or _default_spin)(executor, node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if teardown_watchdog is not None:
            exit_watchdog(teardown_watchdog)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
