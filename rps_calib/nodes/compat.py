"""Workarounds for known rclpy 7.1 (Jazzy) defects, in one place, each citing upstream.

- :class:`LockedActionClient`: ros2/rclpy#1123, an action client drops a response that
  arrives before it stored the request's future (fixed upstream by ros2/rclpy#1308).
- :func:`join_executor_pool`: ros2/rclpy#893, destroying a node under a callback that still
  runs can crash, and ``MultiThreadedExecutor.shutdown()`` does not join its thread pool
  (fixed upstream by ros2/rclpy#1309).
- :data:`RCLError`: rclpy raises it but exports it only from the private
  ``rclpy._rclpy_pybind11`` module.
- :func:`wait_future`, :func:`wait_for_server`, :func:`call_service`: the one future wait
  and client helper of nodes, demo and tests, with the discovery settle
  (:data:`DISCOVERY_SETTLE`) that Fast DDS needs before a new client's first request.

``test/test_compat.py`` fails once the pinned rclpy no longer shows a defect, so that the
workaround can go.
"""
import threading
import time

from rclpy._rclpy_pybind11 import RCLError
from rclpy.action import ActionClient

__all__ = ['call_service', 'DISCOVERY_SETTLE', 'join_executor_pool', 'LockedActionClient',
           'RCLError', 'wait_for_server', 'wait_future']

#: Poll interval of :func:`wait_future` when it spins or checks, s.
_POLL = 0.02


class LockedActionClient(ActionClient):
    """An ``ActionClient`` safe to use from several threads of a multi-threaded executor.

    rclpy 7.1 (Jazzy) sends a goal, result or cancel request *before* it stores the
    future under the request's sequence number; when the response is taken and executed
    on another executor thread in between, it is dropped ("Ignoring unexpected ... response")
    and the future never completes (ros2/rclpy#1123). Here sending and storing, and
    executing responses, hold one lock.
    """

    def __init__(self, *args, **kwargs):
        self._request_lock = threading.RLock()
        super().__init__(*args, **kwargs)

    async def execute(self, taken_data):
        with self._request_lock:
            await super().execute(taken_data)

    def send_goal_async(self, *args, **kwargs):
        with self._request_lock:
            return super().send_goal_async(*args, **kwargs)

    def _get_result_async(self, goal_handle):
        with self._request_lock:
            return super()._get_result_async(goal_handle)

    def _cancel_goal_async(self, goal_handle):
        with self._request_lock:
            return super()._cancel_goal_async(goal_handle)


def join_executor_pool(executor, timeout):
    """Wait up to ``timeout`` s for callbacks still running on ``executor``'s thread pool.

    rclpy 7.1.6's ``MultiThreadedExecutor.shutdown()`` leaves its pool running (fixed
    upstream by ros2/rclpy#1309, in Jazzy from #1670), and destroying a node under a
    callback that still runs can crash (ros2/rclpy#893); this joins the pool. Call it only
    after ``spin()`` has returned, so nothing submits to the pool any more.

    Returns
    -------
    bool
        True when no callback is running any more.
    """
    pool = getattr(executor, '_executor', None)
    if pool is None:
        return True
    joiner = threading.Thread(target=pool.shutdown, kwargs={'wait': True}, daemon=True)
    joiner.start()
    joiner.join(timeout)
    return not joiner.is_alive()


def wait_future(future, timeout, spin_once=None, check=None):
    """Wait up to ``timeout`` s for an rclpy future; return whether it is done.

    The one future wait of the package (nodes, demo client, tests).

    Parameters
    ----------
    future : rclpy.task.Future
    timeout : float
        Longest wait, s.
    spin_once : callable, optional
        ``spin_once(timeout_sec)`` of an executor that only the caller spins; without it
        another thread spins the future's node and this waits on its done callback.
    check : callable, optional
        Called about every 20 ms while waiting (e.g. to raise when a watched process died).
    """
    deadline = time.monotonic() + timeout
    done = threading.Event()
    if spin_once is None:
        future.add_done_callback(lambda _: done.set())
    while not future.done():
        left = deadline - time.monotonic()
        if left <= 0.0:
            return False
        if spin_once is not None:
            spin_once(min(_POLL, left))
        elif check is None:
            done.wait(left)
        else:
            done.wait(min(_POLL, left))
        if check is not None:
            check()
    return True


#: Pause after a service or action server is discovered before the first request, s.
#: The client sees the server before the server has matched the client's response reader;
#: Fast DDS drops a response sent in that gap ("failed to send response (timeout)") and the
#: request waits for its full timeout.
DISCOVERY_SETTLE = 0.3


def wait_for_server(client, timeout, settle=DISCOVERY_SETTLE):
    """Wait up to ``timeout`` s for a service client's or action client's server, then settle.

    Parameters
    ----------
    client : rclpy.client.Client or rclpy.action.ActionClient
    timeout : float
        Longest wait for discovery, s.
    settle : float
        Pause after discovery, s (:data:`DISCOVERY_SETTLE`).

    Returns
    -------
    bool
        False when the server did not appear within ``timeout``.
    """
    wait = getattr(client, 'wait_for_server', None) or client.wait_for_service
    if not wait(timeout_sec=timeout):
        return False
    time.sleep(settle)
    return True


def call_service(client, request, timeout, retry=None, spin_once=None):
    """Call a service and wait up to ``timeout`` s for the response; None without one.

    Parameters
    ----------
    client : rclpy.client.Client
        Its server already discovered (:func:`wait_for_server`).
    request
        The request message.
    timeout : float
        Longest wait for a response in all, s.
    retry : float, optional
        For idempotent requests only: ask again when no response came within ``retry`` s
        (a response dropped during discovery); without it the request is sent once.
    spin_once : callable, optional
        As in :func:`wait_future`.
    """
    deadline = time.monotonic() + timeout
    while True:
        left = deadline - time.monotonic()
        future = client.call_async(request)
        if wait_future(future, left if retry is None else min(retry, left), spin_once):
            return future.result()
        client.remove_pending_request(future)
        if retry is None or time.monotonic() >= deadline:
            return None
