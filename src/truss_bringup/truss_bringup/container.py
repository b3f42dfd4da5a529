"""``agent_container``: many agent nodes (roller modules, vertex agents) in one process.

ROS 2's composition idea for rclpy: one process, one rclpy context (one DDS participant), one
executor, and each node built from its own command line exactly as if it ran alone -- its own
name, namespace, parameter files, ``-p`` overrides and remappings::

    agent_container [--executor events|single] [--cpu-policy normal|batch] [--no-local-bus]
        --node roller_node --ros-args -r __ns:=/module_0 --params-file F -p module_id:=0 ...
        --node roller_node --ros-args -r __ns:=/module_1 --params-file F -p module_id:=1 ...

Everything after a ``--node KIND`` up to the next ``--node`` is that node's command line; it is
given to the node alone (``Node(cli_args=..., use_global_arguments=False)``), so one node's
``-p`` never reaches another. ``KIND`` is ``roller_node`` (:class:`roller_node.roller_node.
RollerNode`) or ``admm_node`` (:class:`admm_node.vertex_agent_node.VertexAgentNode`). The nodes'
own ``executor`` and ``cpu_policy`` parameters do not apply here: the container has one executor
and one process, set by its own options.

What packing costs and saves. rclpy has no intra-process transport (rclcpp's
``use_intra_process_comms`` has no Python counterpart): a message between two nodes of the same
container is CDR-serialised by the publisher's rmw, handed to Fast DDS, taken by the executor
and deserialised by every subscriber, as between processes. For the one traffic that dominates,
the ADMM rounds (one message per agent per round, dozens of rounds per control cycle), the
container therefore gives its nodes an in-process hand-off (:class:`admm_node.local_bus.
LocalBus`, off with ``--no-local-bus``): once all nodes are built it links every agent to its
co-located neighbours, whose rounds then go straight into its round machine through the same
checks, and an agent publishes its rounds only while a reader outside the container (an agent
of another container, a recorder) is matched. Everything else -- measurements, motor commands,
statuses, clock, teleop -- goes through DDS as between processes. The rest of what packing
removes is per *process*: one Python interpreter, one DDS participant with its discovery traffic
and threads, one set of executor wake-ups per clock and measurement message instead of one per
module, one ``/clock`` subscription for all its nodes, received in a thread of its own
(:class:`ClockThread`), and the context switches between processes on few cores. What it adds:
the nodes of one
container run their callbacks one at a time, so a container of k modules has the CPU of one core
at most. Which agents share a container matters, since only their links use the hand-off
(:func:`pack_specs` groups neighbours).

Its roller modules also take their commands in that thread, and start their cycles together: one
timer per cycle period (:class:`CycleTicker`) calls every module's ``cycle_tick`` with one clock
reading, instead of one timer per module, each firing whenever the executor got to it and reading
the clock then; after an aborted cycle the modules wait for that tick.

A start-up error in any node (bad parameter, robot file, ``--ros-args``) prints one line naming
the node's place on the command line and exits with status 2, as a single node does.
"""
from __future__ import annotations

import argparse
import os
import re
import sys
from collections.abc import Callable, Sequence

__all__ = ['NODE_KINDS', 'split_node_args', 'node_factory', 'share_clock', 'ClockThread',
           'CycleTicker', 'main']

#: Node kinds a container hosts: kind -> (module, class).
NODE_KINDS: dict[str, tuple[str, str]] = {
    'roller_node': ('roller_node.roller_node', 'RollerNode'),
    'admm_node': ('admm_node.vertex_agent_node', 'VertexAgentNode'),
}

NODE_FLAG = '--node'


def split_node_args(argv: Sequence[str]) -> tuple[list[str], list[tuple[str, list[str]]]]:
    """Split a container command line into its own arguments and one ``(kind, args)`` per node.

    Raises
    ------
    ValueError
        ``--node`` without a kind, an unknown kind, or no node at all.
    """
    argv = list(argv)
    if NODE_FLAG not in argv:
        raise ValueError(f'no node given (expected {NODE_FLAG} KIND [--ros-args ...] ...)')
    first = argv.index(NODE_FLAG)
    own, rest = argv[:first], argv[first:]
    nodes: list[tuple[str, list[str]]] = []
    for tok in rest:
        if tok == NODE_FLAG:
            nodes.append(('', []))
        elif not nodes[-1][0]:
            if tok not in NODE_KINDS:
                raise ValueError(f'{NODE_FLAG} {tok!r}: unknown node kind (expected one of '
                                 f'{", ".join(NODE_KINDS)})')
            nodes[-1] = (tok, [])
        else:
            nodes[-1][1].append(tok)
    for i, (kind, _) in enumerate(nodes):
        if not kind:
            raise ValueError(f'{NODE_FLAG} number {i + 1}: missing node kind')
    return own, nodes


def node_factory(kind: str) -> Callable[..., object]:
    """The node class of ``kind`` (imported on demand)."""
    import importlib
    module, cls = NODE_KINDS[kind]
    return getattr(importlib.import_module(module), cls)


def _fail(text: str) -> None:
    print(f'agent_container: {" ".join(text.split())}', file=sys.stderr, flush=True)
    raise SystemExit(2)


def share_clock(nodes: Sequence, clock_node=None) -> int:
    """One ``/clock`` subscription for the container's sim-time nodes; returns how many nodes
    now take their time from another node's time source.

    Every rclpy node on ``use_sim_time`` subscribes to ``/clock`` itself, so a container of k
    modules took k copies of every clock message (k callbacks, k deserialisations) and, with its
    executor busy in a control cycle, updated its nodes' clocks at different moments: one
    cycle's motor commands then carried stamps up to a clock period apart. Here every sim-time
    node's clock is attached to one time source (rclpy's ``TimeSource``, which is made to drive
    several clocks) -- ``clock_node``'s when given (:class:`ClockThread`), else the first sim-time
    node's -- and the others' own ``/clock`` subscriptions are dropped, so every node of the
    container reads one time. rclpy has no public accessor for a node's time source; this uses
    the attribute ``Node._time_source`` (rclpy Jazzy). ``use_sim_time`` of a packed node is taken
    as set at start-up.
    """
    sim = [n for n in nodes if n.has_parameter('use_sim_time')
           and n.get_parameter('use_sim_time').value]
    if clock_node is None:
        if len(sim) < 2:
            return 0
        clock_node, sim = sim[0], sim[1:]
    source = clock_node._time_source
    for node in sim:
        node._time_source.detach_node()
        source.attach_clock(node.get_clock())
    return len(sim)


class ClockThread:
    """The container's sim time and sensor messages, received by a thread of its own (as
    rclcpp's ``use_clock_thread``).

    The nodes of a container run their callbacks one at a time, and a control cycle of 36
    modules is one chain of callbacks (the in-process ADMM hand-off) of 0.1-0.4 s. With
    ``/clock`` and the measurements taken by that executor, both waited behind the cycles: a
    36-module collective stamped two consecutive cycles with the same time, motor commands it
    stamped 11.30 s reached the simulator at 11.95 s, where half of them were refused as stale
    and the others ran (a motion no cycle had agreed on, which crossed the rigidity limit), and
    with the clock alone made current its modules found their measurements up to 0.6 s old while
    the simulator published them at 10 Hz. Here a private node (``name``, no parameter services,
    no ``/rosout``) holds the one ``/clock`` subscription (:func:`share_clock`) and the nodes'
    measurement subscriptions (a node built with ``io_node=`` this node), spun by its own
    executor in a daemon thread, so clocks and measurements stay current to within Python's
    thread switch interval (5 ms) while the main executor is busy, and a late cycle sees its
    commands and measurements for what they are. What runs in that thread only stores: the rcl
    clock's ROS time override and its jump callbacks (which wake the main executor's timers) are
    thread-safe in rcl, and a measurement callback validates the message and assigns it.

    Parameters
    ----------
    context : rclpy.context.Context, optional
    name : str
        Name of the private node.
    executor : str
        ``'events'`` (rclpy's EventsExecutor, default: the least CPU per message, which this
        thread takes from the container's cycles under the GIL) or ``'single'``
        (:func:`truss_util.executors.make_executor`).
    """

    def __init__(self, context=None, name: str = 'agent_container_io',
                 executor: str = 'events') -> None:
        import threading

        import rclpy
        from rclpy.parameter import Parameter

        from truss_util.executors import make_executor

        self.shared = 0
        self.thread = None
        self._context = context if context is not None else rclpy.get_default_context()
        self._stop = threading.Event()
        self.node = rclpy.create_node(
            name, context=context, start_parameter_services=False, enable_rosout=False,
            parameter_overrides=[Parameter('use_sim_time', value=True)])
        self.executor = make_executor(executor, 'ClockThread executor', context=context)
        self.executor.add_node(self.node)

    def start(self, nodes: Sequence) -> int:
        """Give the sim-time nodes among ``nodes`` this node's clock and start the thread;
        returns how many nodes follow it."""
        import threading
        self.shared = share_clock(nodes, clock_node=self.node)
        self.thread = threading.Thread(target=self._spin, name=self.node.get_name(), daemon=True)
        self.thread.start()
        return self.shared

    def _spin(self) -> None:
        """Spin until :meth:`close` or the context's shutdown
        (:func:`truss_util.executors.spin_until_shutdown`)."""
        from truss_util.executors import spin_until_shutdown
        try:
            spin_until_shutdown(self.executor, self._context, stop=self._stop)
        except RuntimeError:                # the context shut down under it
            if self._context.ok() and not self._stop.is_set():
                raise

    def close(self) -> None:
        """Stop the thread and destroy the private node (idempotent)."""
        if self.executor is not None:
            self._stop.set()
            if self.thread is not None:
                self.thread.join(timeout=2.0)
            self.executor.shutdown()
            self.node.destroy_node()
            self.executor = None


class CycleTicker:
    """One cycle timer for the roller modules of a container (nodes built with
    ``external_tick=True``), per cycle period and clock kind.

    Each tick reads the clock once and calls :meth:`roller_node.roller_node.RollerNode.cycle_tick`
    of every module in turn; a module whose cycle was aborted waits for the next tick (unless a
    neighbour is already in a later cycle, which it joins at once), and after a completed cycle
    it starts the next one as a module with its own timer does. Why: a module numbers its cycles
    from its clock after an aborted cycle (:mod:`admm_node.cycle_numbers`), and the modules of a
    container end an aborted cycle one after another within one chain of callbacks (the
    in-process hand-off) that is longer than a period when the container is busy. With each
    module restarting at the end of its own abort, or at its own timer, they read clocks up to a
    period apart, restarted in different cycles and aborted again, each time with "neighbour is
    already in cycle ...": a 36-module container at 10 Hz held 3117 of its 31240 agent-cycles
    for that and 2455 more in the aborts it caused. Restarted by one tick with one reading, the
    modules of a container agree on the number of the cycle they start.

    Parameters
    ----------
    nodes : sequence of RollerNode
        The modules (others are ignored); the timer of a group is created on its first node,
        on that node's clock.
    """

    def __init__(self, nodes: Sequence) -> None:
        groups: dict[tuple, list] = {}
        for n in nodes:
            if getattr(n, 'external_tick', False):
                sim = bool(n.get_parameter('use_sim_time').value)
                groups.setdefault((n.period, sim), []).append(n)
        self.groups = list(groups.values())
        self.timers = [g[0].create_timer(g[0].period, self._callback(g), clock=g[0].get_clock())
                       for g in self.groups]

    @staticmethod
    def _callback(group: list) -> Callable[[], None]:
        import time

        from truss_util.stamps import seconds_reader
        clock_s = seconds_reader(group[0].get_clock())       # what RollerNode._now reads

        def tick() -> None:
            now_wall = time.monotonic()
            now = clock_s()
            for node in group:
                node.cycle_tick(now, now_wall)
        return tick


def main(argv: Sequence[str] | None = None) -> None:
    """Entry point of the ``agent_container`` executable (see the module docstring)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        own, nodes = split_node_args(argv)
    except ValueError as exc:
        _fail(str(exc))
    ap = argparse.ArgumentParser(prog='agent_container',
                                 description='Host agent nodes in one process (see the module '
                                             'docstring of truss_bringup.container).')
    ap.add_argument('--executor', default='events', choices=('events', 'single'))
    ap.add_argument('--cpu-policy', default='normal', choices=('normal', 'batch'))
    ap.add_argument('--no-local-bus', action='store_true',
                    help='every ADMM round through DDS, also between nodes of this container')
    opts, ros_args = ap.parse_known_args(own)

    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException

    from admm_node.local_bus import LocalBus
    from truss_util.cpu_policy import apply_cpu_policy
    from truss_util.executors import make_executor, spin_until_shutdown
    from truss_util.node_main import STARTUP_ERRORS, exit_watchdog

    try:
        rclpy.init(args=['agent_container', *ros_args])
    except RuntimeError as exc:
        _fail(re.sub(r',? at /\S+:\d+', '', str(exc)))
    built, io = [], None
    try:
        executor = make_executor(opts.executor)
        apply_cpu_policy(opts.cpu_policy)
        bus = None if opts.no_local_bus else LocalBus()
        io = ClockThread(name=f'agent_container_{os.getpid()}_io', executor=opts.executor)
        for i, (kind, args) in enumerate(nodes):
            cls = node_factory(kind)
            try:
                node = cls(cli_args=args, use_global_arguments=False, local_bus=bus,
                           **({'io_node': io.node, 'external_tick': True}
                              if kind == 'roller_node' else {}))
            except (*STARTUP_ERRORS, ParameterException, RuntimeError) as exc:
                _fail(f'node {i + 1} ({kind} {" ".join(args)}): '
                      + re.sub(r',? at /\S+:\d+', '', str(exc)))
            built.append(node)
            executor.add_node(node)
        if bus is not None:
            bus.link()
        ticker = CycleTicker(built)      # noqa: F841 (its timers live on the nodes)
        io.start(built)
        spin_until_shutdown(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        exit_watchdog(3.0)                  # Fast DDS can deadlock in teardown (node_main)
        if io is not None:
            io.close()
        for node in built:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()


def pack_specs(specs: Sequence, processes: int, *, executor: str = 'events',
               cpu_policy: str = 'batch', local_bus: bool = True) -> list:
    """Pack agent ProcessSpecs (from :func:`truss_bringup.bringup.agent_specs`) into
    ``processes`` ``agent_container`` ProcessSpecs, consecutive agents together (neighbours on a
    tube share a process), as evenly as possible.

    Each node keeps its command line (``--ros-args`` and everything after it) unchanged; the
    container waits for all of its node names. ``processes`` >= the number of agents gives one
    container per agent. ``local_bus`` False: the containers run with ``--no-local-bus``.

    Raises
    ------
    ValueError
        For ``processes`` < 1 or a spec that is not a roller_node / admm_node agent.
    """
    from .bringup import ProcessSpec, executable_path
    if processes < 1:
        raise ValueError(f'processes: expected at least 1, got {processes}')
    k = min(processes, len(specs))
    exe = str(executable_path('truss_bringup', 'agent_container'))
    out = []
    bounds = [round(i * len(specs) / k) for i in range(k + 1)]
    for p in range(k):
        group = specs[bounds[p]:bounds[p + 1]]
        argv = [exe, '--executor', executor, '--cpu-policy', cpu_policy]
        if not local_bus:
            argv.append('--no-local-bus')
        names = []
        for s in group:
            kind = s.argv[0].rsplit('/', 1)[-1]
            if kind not in NODE_KINDS:
                raise ValueError(f'{s.name}: {kind} is not an agent node ({", ".join(NODE_KINDS)})')
            argv += [NODE_FLAG, kind, *s.argv[1:]]
            names.append(s.node_name)
        out.append(ProcessSpec(name=f'agents_{p}', argv=argv, node_name=names[0],
                               more_nodes=names[1:]))
    return out
