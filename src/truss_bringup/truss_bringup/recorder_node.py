"""``recorder`` node: records every topic of the stack to a rosbag2 bag with MCAP storage.

What ``ros2 bag record -a -s mcap`` does, for a machine without rosbag2: topics are discovered
dynamically (``get_topic_names_and_types`` on a timer), each new topic gets a raw subscription
(``raw=True``: the serialised CDR bytes are written as received, never re-encoded) with a QoS
compatible with all its publishers (reliable / transient local only when every publisher offers it,
so latched topics like ``/truss/tip_events`` are recorded even when published before the recorder
started), and the publishers' offered QoS profiles are stored in ``metadata.yaml``.

Parameters
----------
output : str (read-only)
    Bag directory to create (``metadata.yaml`` + ``.mcap``); must not exist.
discovery_period : float
    Seconds between topic discoveries (node clock is not used: a wall timer, so discovery also runs
    before ``/clock`` starts).
exclude : str[]
    Topics not to record (default ``['/parameter_events']``).
depth : int
    Subscription queue depth.
executor : str
    ``events`` (default; ``rclpy.experimental.EventsExecutor``) or ``single``
    (``SingleThreadedExecutor``, whose per-message cost grows with the number of subscriptions);
    ``bench/bench_recorder.py`` measures both.
drain_timeout : float
    On SIGINT / SIGTERM, keep writing already-queued messages for at most this many wall seconds
    (stops after 0.5 s without a message), then close the bag.
flush_period : float
    Wall seconds between flushes of the bag (:meth:`BagWriter.flush`: the chunk in progress is
    written and the file flushed and fsync'ed). A recorder killed with SIGKILL, or a machine that
    loses power, loses only the messages received since the last flush; the rest is turned back
    into an indexed bag by ``truss_bringup.bag_recover`` (``trussbot analyze`` and the demo do it
    by themselves). The default 0.5 s keeps the loss under one second with the recorder's reception
    delay; chunks are also written when they reach ``chunk_size`` bytes.
chunk_size : int
    Largest MCAP chunk [bytes] (read-only).

Timestamps are the node clock at reception (sim time with ``use_sim_time:=true``, like
``ros2 bag record --use-sim-time``). The bag is closed (index + metadata.yaml written) on shutdown.
"""
from __future__ import annotations

import importlib
from typing import Any

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from truss_bringup.bag import BagError, BagWriter, TypeRegistry, qos_from_fields
from truss_util.executors import EXECUTOR_KINDS
from truss_util.node_main import run_node
from truss_util.params import Param, declare_parameters

__all__ = ['RecorderNode', 'main', 'message_class']


def message_class(msgtype: str) -> type:
    """The rclpy message class of ``'pkg/msg/Name'``."""
    pkg, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


def _policy_name(policy: Any) -> str:
    return policy.name.lower() if hasattr(policy, 'name') else str(policy).lower()


PARAMS = {
    'output': Param('', 'bag directory to create (metadata.yaml + .mcap); must not exist',
                    read_only=True),
    'discovery_period': Param(0.25, 'seconds between topic discoveries (wall time)',
                              (0.01, 60.0)),
    'exclude': Param(['/parameter_events'], 'topics not to record'),
    'depth': Param(1000, 'subscription queue depth', (1, 100000)),
    'drain_timeout': Param(10.0, 'on SIGINT/SIGTERM, keep writing queued messages for at '
                           'most this many wall seconds (until 0.5 s without messages)',
                           (0.0, 600.0)),
    'flush_period': Param(0.5, 'wall seconds between flushes of the bag to disk: a killed '
                          'recorder loses at most the messages of the last period', (0.05, 60.0)),
    'chunk_size': Param(1 << 20, 'largest MCAP chunk [bytes], written out at once when full',
                        (1024, 1 << 30), read_only=True),
    'executor': Param('events', "'events' (rclpy.experimental.EventsExecutor: per-message "
                      "cost does not grow with the number of topics) or 'single' "
                      "(SingleThreadedExecutor)", read_only=True, choices=EXECUTOR_KINDS),
}


class RecorderNode(Node):
    """Records all discovered topics into a rosbag2 MCAP bag (see module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('recorder', **kwargs)
        p = declare_parameters(self, PARAMS)
        output = p['output']
        if not output:
            raise ValueError('parameter output: the bag directory is required')
        self._exclude = set(p['exclude'] or [])
        self._depth = int(p['depth'])
        self.registry = TypeRegistry()
        try:
            self.bag = BagWriter(output, registry=self.registry,
                                 chunk_size=int(p['chunk_size']), fsync=True).open()
        except BagError as exc:
            raise ValueError(f'parameter output: {exc}') from None
        self._subs: dict[str, Any] = {}
        self._skipped: dict[str, str] = {}
        self._closed = False
        self._closed_discovery = False
        self._received = 0
        # Discovery on a wall (steady) clock so it runs before /clock exists.
        self._discovery = self.create_timer(
            float(p['discovery_period']), self.discover,
            clock=Clock(clock_type=ClockType.STEADY_TIME))
        # Periodic flush on the wall clock too: the loss bound holds whatever /clock does.
        self._flush_timer = self.create_timer(
            float(p['flush_period']), self.flush, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.discover()
        self.get_logger().info(f'recording all topics to {self.bag.path} (flushed every '
                               f"{float(p['flush_period']):g} s)")

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic so far."""
        return dict(self.bag.counts)

    def _compatible_qos(self, topic: str) -> tuple[QoSProfile, list] | None:
        infos = self.get_publishers_info_by_topic(topic)
        if not infos:
            return None
        profiles = [i.qos_profile for i in infos]
        reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
        latched = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles)
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=self._depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                        else DurabilityPolicy.VOLATILE))
        offered = []
        for p in profiles:
            rel, dur, his = (_policy_name(p.reliability), _policy_name(p.durability),
                             _policy_name(p.history))
            offered.append(qos_from_fields(
                rel if rel in ('reliable', 'best_effort') else 'system_default',
                dur if dur in ('volatile', 'transient_local') else 'system_default',
                his if his in ('keep_last', 'keep_all') else 'system_default',
                max(int(p.depth), 0)))
        return qos, offered

    def discover(self) -> None:
        """Subscribe to every topic not seen before that has a publisher."""
        if self._closed or self._closed_discovery or not self.context.ok():
            return
        try:
            self._discover()
        except Exception as err:  # noqa: BLE001 - during shutdown the context goes invalid
            if self.context.ok() and not self._closed:
                raise
            self.get_logger().debug(f'discovery stopped by shutdown: {err}')

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or topic in self._exclude:
                continue
            if len(types) != 1:
                self._skip(topic, f'{len(types)} types on one topic: {types}')
                continue
            msgtype = types[0]
            found = self._compatible_qos(topic)
            if found is None:
                continue   # only subscribers so far; retry when a publisher appears
            qos, offered = found
            try:
                cls = message_class(msgtype)
                self.bag.add_topic(topic, msgtype, offered)
            except Exception as err:  # missing python module or .msg definition
                self._skip(topic, f'type {msgtype}: {err}')
                continue
            self._subs[topic] = self.create_subscription(
                cls, topic, self._make_callback(topic), qos, raw=True)
            self.get_logger().info(f'recording {topic} [{msgtype}]')

    def _skip(self, topic: str, reason: str) -> None:
        if self._skipped.get(topic) != reason:
            self._skipped[topic] = reason
            self.get_logger().warning(f'not recording {topic}: {reason}')

    def _make_callback(self, topic: str):
        def callback(data: bytes) -> None:
            if not self._closed:
                self.bag.write(topic, self.get_clock().now().nanoseconds, data)
                self._received += 1
        return callback

    def flush(self) -> None:
        """Write what was received so far to disk (the chunk in progress, then fsync)."""
        if not self._closed:
            self.bag.flush()

    def drain(self, executor: Any, idle: float = 0.5, limit: float = 10.0) -> int:
        """Write what is still queued (no new topics): spin until nothing arrived for ``idle``
        wall seconds or ``limit`` seconds passed; return the number of messages drained."""
        import time
        self._closed_discovery = True
        start = self._received
        t0 = last = time.monotonic()
        seen = self._received
        while time.monotonic() - t0 < limit and time.monotonic() - last < idle:
            executor.spin_once(timeout_sec=0.05)
            if self._received != seen:
                seen, last = self._received, time.monotonic()
        return self._received - start

    def close(self) -> None:
        """Stop recording and finish the bag (idempotent)."""
        if not self._closed:
            self._closed = True
            self.bag.close()
            total = sum(self.bag.counts.values())
            text = f'bag closed: {self.bag.path} ({len(self.bag.counts)} topics, {total} messages)'
            if self.context.ok():
                self.get_logger().info(text)
            else:   # after shutdown /rosout is gone: plain stdout
                print(f'[recorder] {text}', flush=True)

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Console script ``recorder``.

    Unlike the other nodes, SIGINT / SIGTERM do not shut the context down at once: the recorder
    first drains what the middleware has already delivered (``drain_timeout``), like
    ``ros2 bag record`` flushing its queue, then closes the bag and shuts down.
    """
    import signal
    import threading
    from rclpy.signals import SignalHandlerOptions

    stop = threading.Event()

    def on_signal(signum, frame):  # noqa: ARG001
        if stop.is_set():          # second signal: stop draining
            raise KeyboardInterrupt
        stop.set()

    def spin(executor, node) -> None:
        try:
            while rclpy.ok() and not stop.is_set():
                executor.spin_once(timeout_sec=0.1)
            if rclpy.ok():
                n = node.drain(executor, limit=float(node.get_parameter('drain_timeout').value))
                node.get_logger().info(f'stopping: drained {n} queued messages')
        finally:
            executor.shutdown(timeout_sec=1.0)

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    run_node(RecorderNode, 'recorder', args, spin=spin,
             init_kwargs={'signal_handler_options': SignalHandlerOptions.NO})


if __name__ == '__main__':
    main()
