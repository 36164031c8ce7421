"""Workarounds for known rclpy 7.1 (Jazzy) defects, in one place, each citing upstream.

- :class:`LockedActionClient`: ros2/rclpy#1123, an action client drops a response that
  arrives before it stored the request's future (fixed upstream by ros2/rclpy#1308).
- :func:`join_executor_pool`: ros2/rclpy#893, destroying a node under a callback that still
  runs can crash, and ``MultiThreadedExecutor.shutdown()`` does not join its thread pool
  (fixed upstream by ros2/rclpy#1309).
- :class:`SpinThread`: ``Executor.shutdown()`` neither waits for ``spin()`` to return (its
  wait is skipped: ``if not self._is_shutdown`` right after setting it, still so in rclpy
  8.0.0), and a spinning thread still in rclpy when the interpreter finalises aborts the
  process (pybind/pybind11#2215).
- :data:`RCLError`: rclpy raises it but exports it only from the private
  ``rclpy._rclpy_pybind11`` module.
- :func:`wait_future`, :func:`wait_for_server`, :class:`ServerSettle`, :func:`call_service`,
  :func:`send_goal`, :func:`get_result`: the one future wait and client helpers of nodes,
  demo and tests, with the discovery settle (:data:`DISCOVERY_SETTLE`) that Fast DDS
  needs before a new client's first request and a bounded retry of idempotent requests.
- :func:`run_goal` / :func:`peer_check`: the one way a node's action client waits for a
  goal: it ends when the server leaves the ROS graph (a dead peer), when the node stops,
  and within :data:`CANCEL_GRACE` of a cancel whatever the server does (rclpy's futures
  wait forever for a server that died).

``test/test_compat.py`` fails once the pinned rclpy no longer shows a defect, so that the
workaround can go.
"""
import collections
import threading
import time

from action_msgs.msg import GoalStatus
from rclpy._rclpy_pybind11 import RCLError
from rclpy.action import ActionClient
from rclpy.executors import ExternalShutdownException

__all__ = ['CANCEL_GRACE', 'call_service', 'DISCOVERY_SETTLE', 'get_result', 'GOAL_RETRY',
           'GoalOutcome', 'join_executor_pool', 'LockedActionClient', 'peer_check', 'PeerGone',
           'RCLError', 'run_goal', 'send_goal', 'ServerSettle', 'SpinThread',
           'wait_for_server', 'wait_future']

#: Poll interval of :func:`wait_future` when it spins or checks, s.
_POLL = 0.02


class LockedActionClient(ActionClient):
    """An ``ActionClient`` safe to use from several threads of a multi-threaded executor.

    rclpy 7.1 (Jazzy) sends a goal, result or cancel request *before* it stores the
    future under the request's sequence number; when the response is taken and executed
    on another executor thread in between, it is dropped ("Ignoring unexpected ... response")
    and the future never completes (ros2/rclpy#1123). Here sending and storing, and
    executing responses, hold one lock.

    Its :attr:`discovery` (:class:`ServerSettle`) waits for the server with the discovery
    settle once per new server.
    """

    def __init__(self, node, action_type, action_name, **kwargs):
        self._request_lock = threading.RLock()
        super().__init__(node, action_type, action_name, **kwargs)
        self.discovery = ServerSettle(node, self, action_name)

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


class SpinThread:
    """Spin an executor on a background thread until :meth:`stop`, which waits for it.

    Not ``Thread(target=executor.spin, daemon=True)`` with ``executor.shutdown()``: rclpy
    7.1.6's ``shutdown()`` returns at once and leaves such a thread in its wait set, and
    at interpreter exit a daemon thread that returns from rclpy's C++ wait and takes the
    GIL is ended by ``pthread_exit``, whose unwinding through pybind11's
    ``gil_scoped_release`` destructor calls ``std::terminate`` ("terminate called without
    an active exception", SIGABRT, exit status -6; pybind/pybind11#2215). Here the thread
    spins in slices of :attr:`POLL` s and checks a stop flag between them, so :meth:`stop`
    returns once it has left rclpy; callbacks still running on a multi-threaded executor's pool are
    :func:`join_executor_pool`'s business.

    Parameters
    ----------
    executor : rclpy.executors.Executor
        With its nodes added.
    name : str
        Thread name (in tracebacks).
    """

    #: Longest single wait of the spinning thread, s (also the longest :meth:`stop` waits
    #: for an idle executor).
    POLL = 0.1

    def __init__(self, executor, name='spin'):
        self.executor = executor
        self._stop = threading.Event()
        # A daemon still, so that a callback that never returns (single-threaded executor)
        # cannot hang the exit; stop() is what keeps it out of rclpy at exit.
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def _run(self):
        context = self.executor.context
        while not self._stop.is_set() and context.ok():
            try:
                self.executor.spin_once(timeout_sec=self.POLL)
            except (ExternalShutdownException, RCLError):
                if context.ok() and not self._stop.is_set():
                    raise
                return      # the context was shut down under the wait (Ctrl-C)

    def stop(self, timeout):
        """Stop spinning; wait up to ``timeout`` s; return True when the thread has ended."""
        self._stop.set()
        self._thread.join(timeout)
        return not self._thread.is_alive()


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


#: An idempotent goal is sent again when its goal response has not come within this, s (a
#: response sent in the discovery gap is dropped; a goal response normally takes ms).
GOAL_RETRY = 2.0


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


class ServerSettle:
    """:func:`wait_for_server` for a long-lived action client: the settle once per server.

    :func:`wait_for_server` pauses before every request, right for a client made for one
    call. A client that sends many goals (the controller's to the driver: hundreds per
    campaign) would lose :data:`DISCOVERY_SETTLE` on each; this one pauses only when the
    server is one it has not waited for yet: the endpoint GID of the server's status
    publisher is new (the first goal, or the first after the server restarted).

    Parameters
    ----------
    node : rclpy.node.Node
        The client's node.
    client : rclpy.action.ActionClient
    name : str
        The action's name as the client was given it (relative names resolve in ``node``'s
        namespace).
    settle : float
        Pause after a new server is discovered, s.
    """

    def __init__(self, node, client, name, settle=DISCOVERY_SETTLE):
        self._node, self._client, self._settle = node, client, settle
        self._status_topic = node.resolve_topic_name(name) + '/_action/status'
        self._known = frozenset()
        self._lock = threading.Lock()

    def wait(self, timeout):
        """Wait up to ``timeout`` s for the server; settle if it is new. False if absent."""
        if not self._client.wait_for_server(timeout_sec=timeout):
            return False
        servers = frozenset(tuple(info.endpoint_gid) for info in
                            self._node.get_publishers_info_by_topic(self._status_topic))
        with self._lock:
            new = not servers <= self._known
            self._known = servers
        if new:
            time.sleep(self._settle)
        return True


def send_goal(client, goal, timeout, retry=None, feedback=None, check=None):
    """Send an action goal; wait up to ``timeout`` s for the goal response; None without one.

    Parameters
    ----------
    client : rclpy.action.ActionClient
        Its server already discovered (:func:`wait_for_server` / :class:`ServerSettle`).
    goal
        The goal message.
    timeout : float
        Longest wait for a goal response in all, s.
    retry : float, optional
        For idempotent goals only (a motion to absolute targets, an alignment): send the goal
        again when no response came within ``retry`` s (a response dropped during
        discovery). The first goal accepted is the one returned (another one accepted by then
        is canceled; a server with one goal at a time rejects a late duplicate); rejected
        only when every goal sent is. Without it the goal is sent once.
    feedback : callable, optional
        The feedback callback of the goal.
    check : callable, optional
        As in :func:`wait_future`.

    Returns
    -------
    rclpy.action.client.ClientGoalHandle or None
    """
    deadline = time.monotonic() + timeout
    futures = []
    answered = threading.Event()
    while True:
        future = client.send_goal_async(goal, feedback_callback=feedback)
        future.add_done_callback(lambda _: answered.set())
        futures.append(future)
        left = deadline - time.monotonic()
        end = time.monotonic() + (left if retry is None else min(retry, left))
        while True:
            answered.clear()
            handles = [f.result() for f in futures if f.done()]
            accepted = [h for h in handles if h.accepted]
            if accepted:
                for extra in accepted[1:]:
                    extra.cancel_goal_async()
                return accepted[0]
            if len(handles) == len(futures):
                return handles[-1]
            wait = end - time.monotonic()
            if wait <= 0.0:
                break
            answered.wait(min(_POLL, wait) if check is not None else wait)
            if check is not None:
                check()
        if retry is None or time.monotonic() >= deadline:
            return None


_ENDED = (GoalStatus.STATUS_SUCCEEDED, GoalStatus.STATUS_CANCELED, GoalStatus.STATUS_ABORTED)


def get_result(handle, timeout, retry=None, check=None):
    """Wait up to ``timeout`` s for an accepted goal's result; None without one.

    Parameters
    ----------
    handle : rclpy.action.client.ClientGoalHandle
        An accepted goal.
    timeout : float
        Longest wait, s (the goal's whole run).
    retry : float, optional
        Ask for the result again when the goal's status says it has ended and no result
        came within ``retry`` s since (a result response dropped during discovery; asking
        for a goal's result is idempotent). Without it the result is asked for once.
    check : callable, optional
        As in :func:`wait_future`.

    Returns
    -------
    The action's ``GetResult`` response (``.status``, ``.result``) or None.
    """
    deadline = time.monotonic() + timeout
    answered = threading.Event()
    futures = []

    def ask():
        future = handle.get_result_async()
        future.add_done_callback(lambda _: answered.set())
        futures.append(future)

    ask()
    ended = None
    while True:
        answered.clear()
        for future in futures:
            if future.done():
                return future.result()
        now = time.monotonic()
        if now >= deadline:
            return None
        if retry is not None and handle.status in _ENDED:
            if ended is None:
                ended = now
            elif now - ended >= retry:
                ask()
                ended = now
        answered.wait(min(_POLL, deadline - now))
        if check is not None:
            check()


#: After a forwarded cancel, the longest wait for the server's result, s: then the goal
#: counts as canceled whatever the server does (it may be dead or stuck).
CANCEL_GRACE = 5.0


class PeerGone(Exception):
    """The server of a goal left the ROS graph, or the waiting node is stopping."""


class _CancelExpired(Exception):
    """The server did not answer a cancel within :data:`CANCEL_GRACE`."""


def peer_check(what, context, present=None, poll=None, gone=PeerGone):
    """The ``check`` of a wait for a peer's answer (:func:`send_goal`, :func:`get_result`).

    ``poll()``, if given, is called every 20 ms while waiting. Raises ``gone`` at once when
    ``context`` is shut down (the node is stopping), or when ``present()`` (the server is in
    the ROS graph: an action client's ``server_is_ready``) turns false: DDS drops a
    participant it has not heard from for its lease duration (Fast DDS: 20 s; a SIGKILLed
    process sends no goodbye), so a dead server ends the wait then, not after the timeout.

    Parameters
    ----------
    what : str
        Names the wait in the exception's message.
    context : rclpy.context.Context
    present : callable, optional
    poll : callable, optional
    gone : type of Exception
        Raised with the reason.
    """
    def check():
        if not context.ok():
            raise gone(f'{what}: the node is shutting down')
        if present is not None and not present():
            raise gone(f'{what}: the server left the ROS graph (no DDS contact with its '
                       'process)')
        if poll is not None:
            poll()
    return check


#: The end of :func:`run_goal`: ``accepted`` (False: rejected, ``result`` None), the
#: ``GetResult`` response's ``result`` (None: canceled without an answer within
#: :data:`CANCEL_GRACE`) and whether a cancel was forwarded.
GoalOutcome = collections.namedtuple('GoalOutcome', 'accepted result canceled')


def run_goal(client, goal, timeout, what, context, cancel_requested=None, feedback=None,
             retry=None, gone=PeerGone, cancel_grace=CANCEL_GRACE):
    """Send a goal to a discovered server and wait for its end, never longer than needed.

    The wait ends with the result; with ``gone`` when the server leaves the ROS graph, the
    node stops (:func:`peer_check`) or ``timeout`` passes without an answer; and, once
    ``cancel_requested()`` is true, the cancel is forwarded to the server and the wait ends
    with its result or after ``cancel_grace`` s, whichever comes first.

    Parameters
    ----------
    client : rclpy.action.ActionClient
        Its server discovered (:class:`ServerSettle` / :func:`wait_for_server`).
    goal
        The goal message.
    timeout : float
        Longest wait for the goal response, and again for the result, s.
    what : str
        Names the goal in messages.
    context : rclpy.context.Context
        The waiting node's.
    cancel_requested : callable, optional
        True when the goal is to stop (the caller's own goal was canceled).
    feedback : callable, optional
        The goal's feedback callback.
    retry : float, optional
        As in :func:`send_goal` and :func:`get_result` (idempotent goals only).
    gone : type of Exception
        Raised when the server is gone or does not answer.
    cancel_grace : float
        s, see above.

    Returns
    -------
    GoalOutcome
    """
    present = client.server_is_ready
    handle = send_goal(client, goal, timeout, retry, feedback,
                       peer_check(f'{what} goal', context, present, gone=gone))
    if handle is None:
        raise gone(f'{what} goal: no answer within {timeout:g} s')
    if not handle.accepted:
        return GoalOutcome(False, None, False)
    canceled = []

    def forward_cancel():
        if cancel_requested is None:
            return
        if not canceled and cancel_requested():
            handle.cancel_goal_async()      # the server stops where it is
            canceled.append(time.monotonic())
        elif canceled and time.monotonic() - canceled[0] > cancel_grace:
            raise _CancelExpired()

    try:
        response = get_result(handle, timeout, retry,
                              peer_check(what, context, present, forward_cancel, gone))
    except _CancelExpired:
        return GoalOutcome(True, None, True)
    except Exception:
        if canceled:        # canceled, and then the server vanished: canceled all the same
            return GoalOutcome(True, None, True)
        raise
    if response is None:
        raise gone(f'{what}: no answer within {timeout:g} s')
    return GoalOutcome(True, response.result, bool(canceled))
