"""Node shutdown without DDS: ``run_node`` waits for the callbacks still running, and a
goal whose publish fails because the context was shut down ends quietly."""
from concurrent.futures import ThreadPoolExecutor
import threading
import time

import pytest

from rps_calib.nodes.common import quiet_on_shutdown
from rps_calib_msgs.action import Qualify
from rps_calib.nodes.compat import join_executor_pool, RCLError


class _Executor:
    """Stands in for rclpy 7.1's MultiThreadedExecutor: its pool is ``_executor``."""

    def __init__(self):
        self._executor = ThreadPoolExecutor(2)


def test_join_waits_for_a_callback_that_ends():
    executor, finished = _Executor(), threading.Event()
    # A callback that takes 0.2 s: the behaviour under test, not a wait.
    executor._executor.submit(lambda: (time.sleep(0.2), finished.set()))
    assert join_executor_pool(executor, timeout=5.0)
    assert finished.is_set()


def test_join_gives_up_on_a_callback_that_outlives_the_grace():
    executor, release = _Executor(), threading.Event()
    executor._executor.submit(release.wait)
    assert not join_executor_pool(executor, timeout=0.1)
    release.set()
    assert join_executor_pool(executor, timeout=5.0)


def test_an_executor_without_a_pool_has_nothing_to_wait_for():
    assert join_executor_pool(object(), timeout=0.0)


class _Context:
    def __init__(self, ok):
        self._ok = ok

    def ok(self):
        return self._ok


class _Logger:
    def __init__(self):
        self.lines = []

    def info(self, text):
        self.lines.append(text)


class _Node:
    """Stands in for an rclpy node: ``context`` and ``get_logger``."""

    def __init__(self, context_ok):
        self.context = _Context(context_ok)
        self.logger = _Logger()

    def get_logger(self):
        return self.logger

    @quiet_on_shutdown(Qualify.Result)
    def execute_callback(self, goal_handle):
        raise RCLError('feedback publisher is invalid')


def test_a_publish_failing_after_shutdown_ends_the_goal_quietly():
    node = _Node(context_ok=False)
    result = node.execute_callback(object())
    assert result.error_code == Qualify.Result.INTERNAL_ERROR    # never success
    assert 'shutting down' in result.error_string
    assert node.logger.lines == ['shutting down: the goal ended unfinished']


def test_the_same_error_while_running_is_raised():
    with pytest.raises(RCLError, match='feedback publisher is invalid'):
        _Node(context_ok=True).execute_callback(object())
