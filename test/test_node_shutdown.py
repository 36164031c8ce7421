"""Node shutdown without DDS: ``run_node`` waits for the callbacks still running."""
from concurrent.futures import ThreadPoolExecutor
import threading
import time

from rps_calib.nodes.common import _join_callbacks


class _Executor:
    """Stands in for rclpy 7.1's MultiThreadedExecutor: its pool is ``_executor``."""

    def __init__(self):
        self._executor = ThreadPoolExecutor(2)


def test_join_waits_for_a_callback_that_ends():
    executor, finished = _Executor(), threading.Event()
    executor._executor.submit(lambda: (time.sleep(0.2), finished.set()))
    assert _join_callbacks(executor, timeout=5.0)
    assert finished.is_set()


def test_join_gives_up_on_a_callback_that_outlives_the_grace():
    executor, release = _Executor(), threading.Event()
    executor._executor.submit(release.wait)
    assert not _join_callbacks(executor, timeout=0.1)
    release.set()
    assert _join_callbacks(executor, timeout=5.0)


def test_an_executor_without_a_pool_has_nothing_to_wait_for():
    assert _join_callbacks(object(), timeout=0.0)
