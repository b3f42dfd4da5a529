"""Recorder throughput: messages per second the ``recorder`` process writes, with the
EventsExecutor (default) against the SingleThreadedExecutor baseline, measured in the same run.

Publishes ``--topics`` AdmmExchange topics (the stack's QoS_ADMM, one publisher node in this
process) in bursts as fast as possible; the recorder runs as a child process (its installed
executable). Throughput = messages written / (last - first receive time stamped in the bag).

    python bench/bench_recorder.py [--topics 40] [--messages 300]
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def run_once(executor: str, n_topics: int, n_msgs: int, workdir: Path) -> tuple[float, int, int]:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from truss_msgs.msg import AdmmExchange
    from truss_util import qos
    from truss_bringup.bag import read_messages

    bag = workdir / f'bag_{executor}'
    exe = REPO / 'install' / 'truss_bringup' / 'lib' / 'truss_bringup' / 'recorder'
    proc = subprocess.Popen([str(exe), '--ros-args', '-p', f'output:={bag}', '-p',
                             f'executor:={executor}', '-p', 'exclude:=[/parameter_events,/rosout]'],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    node = Node('bench_pub', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    pubs = [node.create_publisher(AdmmExchange, f'/bench_{i}/admm', qos.QOS_ADMM)
            for i in range(n_topics)]
    try:
        t0 = time.monotonic()
        while any(p.get_subscription_count() == 0 for p in pubs):
            ex.spin_once(timeout_sec=0.05)
            if time.monotonic() - t0 > 60:
                raise RuntimeError('recorder did not subscribe within 60 s')
        msg = AdmmExchange()
        msg.x = [0.1] * 18
        sent = 0
        for k in range(n_msgs):
            msg.iteration = k
            for p in pubs:
                p.publish(msg)
                sent += 1
            if k % 50 == 0:
                ex.spin_once(timeout_sec=0.0)
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        node.destroy_node()
        ex.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=ctx)
    stamps = [m.timestamp for m in read_messages(bag,
                                                 [f'/bench_{i}/admm' for i in range(n_topics)])]
    written = len(stamps)
    span = (max(stamps) - min(stamps)) * 1e-9 if written > 1 else float('nan')
    return written / span, written, sent


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--topics', type=int, default=40)
    ap.add_argument('--messages', type=int, default=300, help='messages per topic')
    a = ap.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    with tempfile.TemporaryDirectory() as d:
        res = {}
        for kind in ('single', 'events'):
            rate, written, sent = run_once(kind, a.topics, a.messages, Path(d))
            res[kind] = rate
            print(f'{kind:7s}: {rate:8.0f} msg/s written ({written} of {sent} sent, '
                  f'{a.topics} topics)', flush=True)
    print(f'ratio events / single: {res["events"] / res["single"]:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
