"""Shared pytest helpers for trussbot.

Every test run gets a private ROS_DOMAIN_ID and localhost-only discovery, so tests never talk to
other DDS participants on the machine. ROS helpers:

- ``ros_context``: a private, initialised ``rclpy.Context`` (shut down after the test).
- ``ros_executor``: a ``SingleThreadedExecutor`` on that context.
- ``spin_until(executor, predicate, timeout)``: spin until ``predicate()`` is true or time runs out.
- ``child_env()``: the environment for a child process (same domain, localhost discovery).
- ``REPO_ROOT``, ``ROBOTS``, ``GAITS``: paths (the source files of the installed package data).
"""
from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
ROBOTS = REPO_ROOT / 'src' / 'truss_kinematics' / 'config' / 'robots'
GAITS = REPO_ROOT / 'src' / 'truss_planner' / 'config' / 'gaits'

#: Wall seconds a kill test allows for the middleware after a SIGKILL: in about 1 run of 8 here
#: every surviving Fast DDS participant of the host stalls at once for 0.2-4 s (writes blocking in
#: the shared-memory transport's port clean-up; docs/security.md, "A killed module"). A kill
#: test's wall bound only catches a collective that never notices; the roller kill test checks
#: the detection time itself in sim time, which stops with the stall.
KILL_STALL = 6.0

# One private domain per pytest process, chosen before any rclpy import creates a participant.
if 'TRUSSBOT_TEST_DOMAIN' not in os.environ:
    os.environ['TRUSSBOT_TEST_DOMAIN'] = str(10 + os.getpid() % 90)
os.environ['ROS_DOMAIN_ID'] = os.environ['TRUSSBOT_TEST_DOMAIN']
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')


def child_env(**extra: str) -> dict[str, str]:
    """Environment for a child ROS process: the test's private domain, localhost discovery."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = os.environ['TRUSSBOT_TEST_DOMAIN']
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    env.update(extra)
    return env


def spin_until(executor, predicate: Callable[[], bool], timeout: float,
               step: float = 0.01) -> bool:
    """Spin ``executor`` until ``predicate()`` holds; return whether it did within ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        executor.spin_once(timeout_sec=step)
    return bool(predicate())


@pytest.fixture
def ros_context():
    """A private initialised rclpy context, shut down after the test."""
    rclpy = pytest.importorskip('rclpy')
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=int(os.environ['ROS_DOMAIN_ID']))
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


@pytest.fixture
def ros_executor(ros_context):
    """A single-threaded executor on the private context."""
    from rclpy.executors import SingleThreadedExecutor
    executor = SingleThreadedExecutor(context=ros_context)
    try:
        yield executor
    finally:
        executor.shutdown(timeout_sec=1.0)


def truss_state_msg(robot, x, support):
    """A truss_msgs/TrussState of ``robot`` in shape ``x`` (n, dim) on ``support`` (test input)."""
    import numpy as np
    from truss_msgs.msg import TrussState
    m = TrussState()
    m.header.frame_id = 'world'
    m.robot = robot.name
    m.dim = robot.dim
    m.positions = np.asarray(x, float).reshape(-1).tolist()
    m.edges = np.asarray(robot.edges).reshape(-1).tolist()
    m.support = [int(v) for v in support]
    return m
