"""Over DDS: the controller refuses a goal it can judge without moving before the first
motion, with a driver and an operator that record every goal they receive.

The recording driver (``/rps/driver/move``, ``/rps/driver/probe``) and operator
(``/rps/operator/align``) are action servers in the test process that keep each goal and
refuse it. A MoveFocus beyond the table's travel on a controller that has not homed yet,
and campaigns with a pose out of reach, end with their codes and the limit named, and
neither server received a goal; a reachable MoveFocus does reach the recording driver
(its homing's first probe), so the recorder is not blind.
"""
import threading

import node_harness
import pytest
from geometry_msgs.msg import Point, Vector3
from rclpy.action import ActionServer
from rps_calib_msgs.action import Align, CollectMeasurements, MoveActuators, MoveFocus, Probe

from rps_calib import handoff

F, C = MoveFocus.Result, CollectMeasurements.Result


class Recorder:
    """Action servers that record every goal and refuse it."""

    def __init__(self, harness):
        self.goals = []
        self._lock = threading.Lock()
        self._servers = [
            ActionServer(harness.node, action, name, self._execute(action, name, code),
                         callback_group=harness.group)
            for action, name, code in (
                (MoveActuators, '/rps/driver/move', MoveActuators.Result.ABORTED),
                (Probe, '/rps/driver/probe', Probe.Result.ABORTED),
                (Align, '/rps/operator/align', Align.Result.REFUSED))]

    def _execute(self, action, name, code):
        def execute(goal_handle):
            with self._lock:
                self.goals.append((name, goal_handle.request))
            goal_handle.abort()
            return action.Result(error_code=code, error_string='recording: refused')
        return execute

    def received(self):
        with self._lock:
            return list(self.goals)


@pytest.fixture(scope='module')
def system(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('check_before_moving')
    key = handoff.ensure_key(tmp / 'handoff.key')
    with node_harness.Harness(tmp, offset=79) as h:
        h.recorder = Recorder(h)
        h.start('controller', state_dir=str(tmp / 'state'), key_file=str(key))
        h.focus = h.action_client(MoveFocus, '/rps/move_focus')
        h.collect = h.action_client(CollectMeasurements, '/rps/collect_measurements')
        yield h
        h.check_alive()


def _focus(system, x, y, z):
    goal = MoveFocus.Goal(target=Point(x=x, y=y, z=z), axis=Vector3(x=0.0, y=0.0, z=1.0))
    _, wrapped, _ = system.run_goal(system.focus, goal)
    return wrapped.result


def test_out_of_range_goals_reach_neither_the_driver_nor_the_operator(system):
    before = len(system.recorder.received())
    result = _focus(system, 0.4, 0.0, 1.1)                   # never homed (no driver)
    assert result.error_code == F.OUT_OF_RANGE, result.error_string
    assert 'beyond the travel ±150 mm' in result.error_string
    result = _focus(system, 0.0, 0.0, 1.4)
    assert result.error_code == F.OUT_OF_RANGE and 'stroke_max' in result.error_string
    for planes, text in (([1.015, 0.9], 'pose 1: the home on plane 900 mm'),
                         ([1.3], 'outside the stroke [730, 1040] mm')):
        goal = CollectMeasurements.Goal(campaign_id='far', plane_z=planes,
                                        tilt=[0.0] * len(planes), azimuth=[0.0] * len(planes))
        _, wrapped, _ = system.run_goal(system.collect, goal)
        assert wrapped.result.error_code == C.INVALID_GOAL, wrapped.result.error_string
        assert text in wrapped.result.error_string
    assert system.recorder.received()[before:] == []


def test_a_reachable_goal_does_reach_the_recording_driver(system):
    result = _focus(system, 0.01, 0.0, 1.1)
    assert result.error_code == F.FAILED and 'homing' in result.error_string
    received = system.recorder.received()
    assert received and received[0][0] == '/rps/driver/probe'
