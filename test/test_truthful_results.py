"""Every action goal ends with a true result (issue 20, item 1), without DDS.

* No action's message default (0) means success: every ``Result`` has ``INTERNAL_ERROR = 0``
  and its success code is another value, so a result nobody filled in reads as a failure.
* :func:`rps_calib.nodes.common.truthful` (what :func:`~rps_calib.nodes.common.serve_action`
  wraps every execute callback in): whatever the callback raises, the goal is aborted with an
  explicit failure code and the reason, never the success code; a refused write says
  "cannot write FILE: No space left on device".
* Every action server of the suite is made by ``serve_action`` (no other ``ActionServer``).
"""
import errno
from pathlib import Path
import re

import pytest

from rps_calib.nodes import common
from rps_calib_msgs import action

ROOT = Path(__file__).resolve().parents[1]
ACTIONS = sorted(p.stem for p in (ROOT / 'msg_defs' / 'action').glob('*.action'))
#: The success code of each action (the goal reached its aim).
SUCCESS = {'AcceptanceTest': 'SUCCESSFUL', 'Align': 'CONFIRMED', 'AutoCalibrate': 'SUCCESS',
           'Calibrate': 'SUCCESS', 'CollectMeasurements': 'SUCCESSFUL',
           'MoveActuators': 'SUCCESSFUL', 'MoveFocus': 'SUCCESSFUL', 'Probe': 'TRIGGERED',
           'Qualify': 'SUCCESSFUL'}


@pytest.fixture(autouse=True)
def fresh_log_limit(monkeypatch):
    """Each test its own log limit (a flood of failures writes 5 lines per 10 s)."""
    monkeypatch.setattr(common, '_FAILURES', common.LogLimiter())


def test_every_action_is_listed():
    assert sorted(SUCCESS) == ACTIONS


@pytest.mark.parametrize('name', ACTIONS)
def test_the_default_result_is_never_success(name):
    result_type = getattr(action, name).Result
    assert result_type().error_code == result_type.INTERNAL_ERROR == 0
    assert getattr(result_type, SUCCESS[name]) != 0
    codes = {k: v for k, v in vars(result_type).items() if re.fullmatch(r'[A-Z_]+', k)
             and isinstance(v, int)}
    assert len(set(codes.values())) == len(codes), f'{name}: duplicate codes {codes}'


class _Logger:
    def __init__(self):
        self.lines = []

    def error(self, text):
        self.lines.append(text)

    info = warning = error


class _Context:
    def ok(self):
        return True


class _Node:
    def __init__(self):
        self.logger = _Logger()
        self.context = _Context()

    def get_logger(self):
        return self.logger


class _GoalHandle:
    def __init__(self):
        self.is_active = True
        self.ended = []

    def abort(self):
        self.is_active = False
        self.ended.append('aborted')


def _raise(exc):
    def execute(goal_handle):
        raise exc
    return execute


@pytest.mark.parametrize('name', ACTIONS)
@pytest.mark.parametrize('exc', [ValueError('bad'), KeyError('x'), ZeroDivisionError(),
                                 MemoryError(), RuntimeError('boom')])
def test_an_exception_ends_the_goal_aborted_with_a_failure(name, exc):
    action_type = getattr(action, name)
    node, handle = _Node(), _GoalHandle()
    result = common.truthful(node, action_type, _raise(exc))(handle)
    assert result.error_code == action_type.Result.INTERNAL_ERROR
    assert result.error_code != getattr(action_type.Result, SUCCESS[name])
    assert result.error_string.startswith(f'internal error: {type(exc).__name__}')
    assert handle.ended == ['aborted']
    assert len(node.logger.lines) == 1 and type(exc).__name__ in node.logger.lines[0]


@pytest.mark.parametrize('name', ACTIONS)
def test_a_full_disk_is_a_refusal_naming_the_file(name):
    action_type = getattr(action, name)
    full = OSError(errno.ENOSPC, 'No space left on device', '/state/campaigns/c.json')
    handle = _GoalHandle()
    result = common.truthful(_Node(), action_type, _raise(full))(handle)
    assert result.error_string == ('cannot write /state/campaigns/c.json: No space left on '
                                   'device')
    expected = getattr(action_type.Result, 'FAILED', action_type.Result.INTERNAL_ERROR)
    assert result.error_code == expected != getattr(action_type.Result, SUCCESS[name])
    assert handle.ended == ['aborted']


def test_a_result_left_empty_gets_a_reason():
    result = common.truthful(_Node(), action.Probe, lambda goal_handle: None)(_GoalHandle())
    assert result.error_code == action.Probe.Result.INTERNAL_ERROR
    assert 'without a result' in result.error_string


def test_a_goal_already_ended_is_not_aborted_again():
    handle = _GoalHandle()
    handle.is_active = False
    result = common.truthful(_Node(), action.Qualify, _raise(ValueError('late')))(handle)
    assert handle.ended == [] and result.error_code == action.Qualify.Result.INTERNAL_ERROR


def test_every_action_server_is_made_by_serve_action():
    made = []
    for path in (ROOT / 'rps_calib').rglob('*.py'):
        text = path.read_text()
        if path.name != 'common.py':
            assert 'ActionServer(' not in text, f'{path}: an ActionServer not made by ' \
                                                'serve_action'
        made += re.findall(r'serve_action\(\s*\w+,\s*(\w+),', text)
    assert sorted(set(made) - {'action_type'}) == ACTIONS
