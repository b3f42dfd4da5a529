"""truss_util.executors: the nodes' executor parameter and their main() spin loop."""
import threading
import time

import pytest

from truss_util.executors import EXECUTOR_KINDS, make_executor, spin_until_shutdown

pytestmark = pytest.mark.ros


def test_unknown_executor_is_rejected_naming_the_parameter():
    with pytest.raises(ValueError, match="parameter executor: expected 'events' or 'single', "
                                         "got 'multi'"):
        make_executor('multi')


@pytest.mark.parametrize('kind', EXECUTOR_KINDS)
def test_spin_until_shutdown_runs_callbacks_and_returns_after_shutdown(ros_context, kind):
    """Timer callbacks run while spinning; a shutdown of the context from another thread ends
    the loop within about one period; the never-completing future does not collect callbacks."""
    import rclpy
    executor = make_executor(kind, context=ros_context)
    node = rclpy.create_node(f'spin_test_{kind}', context=ros_context)
    ticks = []
    node.create_timer(0.01, lambda: ticks.append(time.monotonic()))
    executor.add_node(node)
    stopper = threading.Timer(0.6, ros_context.try_shutdown)
    stopper.start()
    t0 = time.monotonic()
    try:
        spin_until_shutdown(executor, ros_context, period=0.05)
        elapsed = time.monotonic() - t0
    finally:
        stopper.cancel()
        node.destroy_node()
    assert 0.55 < elapsed < 2.0, elapsed
    assert len(ticks) >= 10, len(ticks)
