"""The rclpy workarounds of ``rps_calib.nodes.compat`` are still needed.

Each test checks the defect in the pinned rclpy, without DDS; it fails once an upgrade
contains the upstream fix, and then the workaround (and the test) should go.
"""
import inspect

import rclpy
from rclpy.action import ActionClient
from rclpy.executors import MultiThreadedExecutor

from rps_calib.nodes import compat


def test_action_client_still_sends_before_it_stores_without_a_lock():
    # ros2/rclpy#1123, fixed by ros2/rclpy#1308: send_goal_async then holds a lock around
    # sending the request and storing its future.
    source = inspect.getsource(ActionClient.send_goal_async)
    assert 'lock' not in source, ('rclpy locks send_goal_async now (ros2/rclpy#1308): '
                                  'LockedActionClient may go')
    assert issubclass(compat.LockedActionClient, ActionClient)


def test_executor_shutdown_still_leaves_its_pool_running():
    # ros2/rclpy#893 / ros2/rclpy#1309: shutdown() then shuts its thread pool down.
    context = rclpy.Context()
    context.init()
    try:
        executor = MultiThreadedExecutor(num_threads=2, context=context)
        executor.shutdown(timeout_sec=1.0)
        pool = executor._executor
        assert not pool._shutdown, ('MultiThreadedExecutor.shutdown() joins its pool now '
                                    '(ros2/rclpy#1309): join_executor_pool may go')
        assert compat.join_executor_pool(executor, timeout=5.0)
    finally:
        context.try_shutdown()


def test_rcl_error_is_still_private():
    public = [getattr(rclpy, 'exceptions', None), rclpy]
    assert not any(hasattr(m, 'RCLError') for m in public), (
        'rclpy exports RCLError publicly now: import it from there in compat')
    assert issubclass(compat.RCLError, Exception)
