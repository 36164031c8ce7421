"""The rclpy workarounds of ``rps_calib.nodes.compat`` are still needed; its helpers work.

The first three tests check a defect in the pinned rclpy, without DDS; it fails once an upgrade
contains the upstream fix, and then the workaround (and the test) should go.
"""
import inspect
import threading
import time

from action_msgs.msg import GoalStatus
import pytest
import rclpy
from rclpy.action import ActionClient, GoalResponse
from rclpy.executors import MultiThreadedExecutor
from rclpy.task import Future

from rps_calib.nodes import compat
from rps_calib.nodes.common import end_goal, SingleGoal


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


def test_wait_future_returns_when_done_and_gives_up_after_the_timeout():
    future = Future()
    threading.Timer(0.05, future.set_result, args=(7,)).start()
    assert compat.wait_future(future, timeout=5.0) and future.result() == 7
    assert not compat.wait_future(Future(), timeout=0.05)
    checks = []
    assert not compat.wait_future(Future(), timeout=0.1, check=lambda: checks.append(1))
    assert checks
    spun = []
    assert not compat.wait_future(Future(), timeout=0.05, spin_once=spun.append)
    assert spun and all(0.0 <= t <= 0.02 for t in spun)


class _Client:
    """A service client whose first ``lost`` requests get no response."""

    def __init__(self, lost):
        self.lost, self.sent, self.removed = lost, 0, 0

    def call_async(self, request):
        self.sent += 1
        future = Future()
        if self.sent > self.lost:
            future.set_result(('response', request))
        return future

    def remove_pending_request(self, future):
        self.removed += 1


def test_call_service_retries_only_when_told_and_within_the_timeout():
    client = _Client(lost=2)
    assert compat.call_service(client, 'q', timeout=5.0, retry=0.05) == ('response', 'q')
    assert (client.sent, client.removed) == (3, 2)
    once = _Client(lost=1)
    assert compat.call_service(once, 'q', timeout=0.1) is None
    assert (once.sent, once.removed) == (1, 1)
    never = _Client(lost=10 ** 6)
    assert compat.call_service(never, 'q', timeout=0.2, retry=0.05) is None
    assert 2 <= never.sent <= 6


class _Handle:
    def __init__(self, accepted):
        self.accepted, self.canceled = accepted, False

    def cancel_goal_async(self):
        self.canceled = True


class _ActionClient:
    """An action client whose goals get the answers ``answers`` in turn (None: no response;
    a float: the response after that many s)."""

    def __init__(self, *answers):
        self.answers, self.sent, self.handles = list(answers), [], []

    def send_goal_async(self, goal, feedback_callback=None):
        self.sent.append(goal)
        future = Future()
        answer = self.answers.pop(0)
        if answer is not None:
            accepted, delay = answer
            handle = _Handle(accepted)
            self.handles.append(handle)
            threading.Timer(delay, future.set_result, args=(handle,)).start()
        return future


def test_send_goal_retries_an_unanswered_goal_and_the_first_accepted_wins():
    client = _ActionClient(None, (True, 0.0))
    handle = compat.send_goal(client, 'g', timeout=5.0, retry=0.05)
    assert handle.accepted and client.sent == ['g', 'g']
    # A late answer to the first goal still counts; the retry, rejected meanwhile, does not.
    late = _ActionClient((True, 0.15), *[(False, 0.0)] * 5)
    assert compat.send_goal(late, 'g', timeout=5.0, retry=0.05) is late.handles[0]
    rejected = _ActionClient((False, 0.0))
    assert not compat.send_goal(rejected, 'g', timeout=5.0, retry=0.05).accepted
    assert compat.send_goal(_ActionClient(None), 'g', timeout=0.1) is None
    never = _ActionClient(*[None] * 100)
    assert compat.send_goal(never, 'g', timeout=0.2, retry=0.05) is None
    assert 2 <= len(never.sent) <= 6
    both = _ActionClient((True, 0.1), (True, 0.0))
    first = compat.send_goal(both, 'g', timeout=5.0, retry=0.2)
    assert first.accepted and not first.canceled


class _Running:
    """An accepted goal whose status ends ``ended`` s from now; the first ``lost`` result
    requests get no response."""

    def __init__(self, ended, lost):
        self.end, self.lost, self.asked = time.monotonic() + ended, lost, 0

    @property
    def status(self):
        ended = time.monotonic() >= self.end
        return GoalStatus.STATUS_SUCCEEDED if ended else GoalStatus.STATUS_EXECUTING

    def get_result_async(self):
        self.asked += 1
        future = Future()
        if self.asked > self.lost:
            threading.Timer(max(0.0, self.end - time.monotonic()), future.set_result,
                            args=('result',)).start()
        return future


def test_get_result_asks_again_only_after_the_goal_has_ended():
    slow = _Running(ended=0.3, lost=0)          # a long goal: asked once, answered at its end
    assert compat.get_result(slow, timeout=5.0, retry=0.5) == 'result' and slow.asked == 1
    lost = _Running(ended=0.1, lost=1)          # the first result response lost
    assert compat.get_result(lost, timeout=5.0, retry=0.05) == 'result' and lost.asked == 2
    once = _Running(ended=0.0, lost=1)
    assert compat.get_result(once, timeout=0.2) is None and once.asked == 1


class _Info:
    def __init__(self, gid):
        self.endpoint_gid = [gid] * 16


class _Node:
    """The graph of a node: the publishers of the action's status topic."""

    def __init__(self):
        self.gids = []

    def resolve_topic_name(self, name):
        return '/ns/' + name

    def get_publishers_info_by_topic(self, topic):
        assert topic == '/ns/rps/driver/move/_action/status'
        return [_Info(g) for g in self.gids]


class _Discovered:
    def wait_for_server(self, timeout_sec):
        return True


def test_server_settle_pauses_once_per_new_server(monkeypatch):
    pauses = []
    monkeypatch.setattr(compat.time, 'sleep', pauses.append)
    node = _Node()
    settle = compat.ServerSettle(node, _Discovered(), 'rps/driver/move', settle=0.3)
    node.gids = [1]
    assert settle.wait(1.0) and settle.wait(1.0) and pauses == [0.3]
    node.gids = [1, 2]         # the server restarted; the old one not yet gone
    assert settle.wait(1.0) and settle.wait(1.0) and pauses == [0.3, 0.3]
    node.gids = [2]
    assert settle.wait(1.0) and pauses == [0.3, 0.3]


class _Logger:
    def __init__(self):
        self.lines = []

    def warn(self, text):
        self.lines.append(text)


def test_single_goal_rejects_a_second_goal_with_its_reason_until_released():
    logger = _Logger()
    policy = SingleGoal(logger)
    assert policy.accept('first rejected') == GoalResponse.ACCEPT
    assert policy.accept('second rejected: busy') == GoalResponse.REJECT
    assert logger.lines == ['second rejected: busy']
    policy.release()
    assert policy.accept('third rejected') == GoalResponse.ACCEPT


def test_single_goal_releasing_frees_the_policy_however_the_execute_callback_ends():
    policy = SingleGoal(_Logger())

    def fails(goal_handle):
        raise RuntimeError('bug')

    for execute, expected in ((lambda goal_handle: 'result', 'result'), (fails, None)):
        assert policy.accept('busy') == GoalResponse.ACCEPT
        run = policy.releasing(execute)
        if expected is None:
            with pytest.raises(RuntimeError):
                run(object())
        else:
            assert run(object()) == expected
        assert policy.accept('busy') == GoalResponse.ACCEPT     # released
        policy.release()


class _Goal:
    """A goal handle's state calls, recorded (no DDS)."""

    def __init__(self, cancel_requested):
        self.is_cancel_requested = cancel_requested
        self.state = None

    def succeed(self):
        self.state = 'succeeded'

    def canceled(self):
        self.state = 'canceled'

    def abort(self):
        self.state = 'aborted'


def test_end_goal_sets_the_state_the_code_names_and_never_cancels_an_unasked_goal():
    SUCCESS, CANCELED, FAILED = 0, -1, -2
    cases = [(SUCCESS, False, 'succeeded'), (CANCELED, True, 'canceled'),
             (CANCELED, False, 'aborted'), (FAILED, True, 'aborted'), (FAILED, False, 'aborted')]
    for code, asked, state in cases:
        goal = _Goal(asked)
        end_goal(goal, code, SUCCESS, CANCELED)
        assert goal.state == state, (code, asked)
