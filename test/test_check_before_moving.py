"""Goals the controller can judge without moving are refused before the first motion.

The controller's action callbacks (focus, campaign, qualification, acceptance) on a
stand-in node whose machine interface records every motion, probe and alignment it is
asked for: each out-of-range goal (table travel, stroke, tilt, plane) ends with its code
and the limit named, and the machine received nothing. A reachable goal does reach the
machine (the recorder is not blind). No DDS.
"""
import math
import pathlib
import threading
import types

import numpy as np
import pytest
from geometry_msgs.msg import Point, Vector3
from rps_calib_msgs.action import AcceptanceTest, CollectMeasurements, MoveFocus, Qualify

from rps_calib.calibration.campaign import procedure
from rps_calib.handoff.campaign_store import CampaignStore
from rps_calib.handoff.parameter_store import ParameterStore
from rps_calib.model.geometry import Geometry, MachineLimits
from rps_calib.nodes.campaign_action import CAMPAIGN_POSES_MAX, CampaignAction
from rps_calib.nodes.common import StartupError
from rps_calib.nodes.controller import ControllerNode, probe_settings
from rps_calib.nodes.driver import PROBE_WAYPOINTS_MAX
from rps_calib.nodes.focus_action import FocusAction
from rps_calib.nodes.quality_actions import QualityActions

F, C, Q, A = MoveFocus.Result, CollectMeasurements.Result, Qualify.Result, AcceptanceTest.Result


class RecordingMachine:
    """The procedure's machine interface; records every request and fails it (the machine
    is gone), so that a goal that reaches the machine ends right there."""

    def __init__(self, calls):
        self.calls = calls
        self.goals = 0

    def check_cancel(self):
        pass

    def _record(self, *call):
        self.calls.append(call)
        raise procedure.MachineGone('recording machine: no motion')

    def move(self, legs=None, table=None, feedback=None):
        self._record('move', legs, table)

    def probe(self, waypoints, feed, edge=None, table=None):
        self._record('probe', waypoints, feed)

    def align(self, plane, pose_index, pose_count, mark):
        self._record('align', plane, mark)


class _Logger:
    def info(self, *_):
        pass

    warning = error = info


class _Node:
    """What the action callbacks use of a ControllerNode; its machine records."""

    def __init__(self, state_dir, limits):
        self.store = ParameterStore(state_dir)
        self.geometry, self.limits = Geometry(), limits
        self.probe_settings = procedure.ProbeSettings()
        self.context = types.SimpleNamespace(ok=lambda: True)
        self.calls = []
        self._homes, self._legs = {}, None
        self._lock = threading.Lock()

    def get_logger(self):
        return _Logger()

    def get_namespace(self):
        return '/'

    def _machine(self, goal_handle=None):
        return RecordingMachine(self.calls)

    _end = ControllerNode._end


class _Handle:
    def __init__(self, request):
        self.request = request
        self.state = None
        self.is_cancel_requested = False

    def abort(self):
        self.state = 'aborted'

    def succeed(self):
        self.state = 'succeeded'

    def canceled(self):
        self.state = 'canceled'

    def publish_feedback(self, _):
        pass


def _actions(cls, node, **attributes):
    """An action object on ``node`` without its action server."""
    actions = object.__new__(cls)
    actions.node = node
    for name, value in attributes.items():
        setattr(actions, name, value)
    return actions


@pytest.fixture
def node(tmp_path):
    return _Node(tmp_path / 'state', MachineLimits())


@pytest.fixture
def tight(tmp_path):
    """A machine whose table travels only ±5 mm."""
    return _Node(tmp_path / 'tight', MachineLimits(table_travel=5.0))


def _focus(node, target, axis=(0.0, 0.0, 1.0)):
    handle = _Handle(MoveFocus.Goal(target=Point(x=target[0], y=target[1], z=target[2]),
                                    axis=Vector3(x=axis[0], y=axis[1], z=axis[2])))
    return _actions(FocusAction, node).move_focus_callback(handle), handle


def _axis(tilt_deg):
    t = math.radians(tilt_deg)
    return (math.sin(t), 0.0, math.cos(t))


@pytest.mark.parametrize('target, axis, text', [
    ((0.4, 0.0, 1.1), _axis(0.0), 'beyond the travel ±150 mm'),
    ((0.0, -0.2, 1.015), _axis(0.0), 'beyond the travel ±150 mm'),
    ((0.0, 0.0, 1.1), _axis(30.0), 'exceeds tilt_max'),
    ((0.0, 0.0, 1.4), _axis(0.0), 'stroke_max'),
    ((0.0, 0.0, 0.9), _axis(0.0), 'stroke_min'),
])
def test_move_focus_out_of_range_is_refused_before_homing(node, target, axis, text):
    result, handle = _focus(node, target, axis)
    assert result.error_code == F.OUT_OF_RANGE and text in result.error_string, \
        result.error_string
    assert handle.state == 'aborted'
    assert node.calls == []


def test_move_focus_out_of_range_after_homing_is_refused_too(node):
    legs = np.full(3, 800.0)
    node._homes[node.geometry.measuring_plane] = procedure.Home(
        node.geometry.measuring_plane, legs, np.array([149.0, 0.0]), 0.0, 0.004)
    result, _ = _focus(node, (-0.002, 0.0, 1.1))
    assert result.error_code == F.OUT_OF_RANGE and 'beyond the travel' in result.error_string
    assert node.calls == []


def test_a_reachable_focus_goal_does_reach_the_machine(node):
    result, _ = _focus(node, (0.01, 0.0, 1.1), _axis(10.0))
    assert node.calls and node.calls[0][0] == 'probe'           # the homing's touch-off
    assert result.error_code == F.FAILED and 'homing' in result.error_string


def _collect(node, planes, tilts):
    handle = _Handle(CollectMeasurements.Goal(campaign_id='c', plane_z=planes, tilt=tilts,
                                              azimuth=[0.0] * len(planes)))
    published = []
    actions = _actions(CampaignAction, node, campaigns=CampaignStore(node.store.state_dir),
                       _held=(None, {}), _pub=types.SimpleNamespace(publish=published.append))
    return actions.collect_callback(handle)


@pytest.mark.parametrize('planes, tilts, text', [
    ([1.015, 0.9], [0.0, 0.0], r'pose 1: the home on plane 900 mm needs the leg input'),
    ([1.015, 1.3], [0.0, 0.0], 'outside the stroke [730, 1040] mm'),
    ([1.015, 1.1], [0.1, math.radians(21.0) + 1e-9], 'tilt[1] = 21 deg is outside'),
])
def test_campaign_with_a_pose_out_of_reach_is_refused_before_any_motion(
        node, planes, tilts, text):
    result = _collect(node, planes, tilts)
    assert result.error_code == C.INVALID_GOAL and text in result.error_string, \
        result.error_string
    assert node.calls == []
    assert not (pathlib.Path(node.store.state_dir) / 'campaigns' / 'c.json').exists()


def test_campaign_beyond_the_table_travel_is_refused_before_any_motion(tight):
    result = _collect(tight, [1.015, 1.015], [0.0, math.radians(20.0)])
    assert result.error_code == C.INVALID_GOAL
    assert 'pose 1: unreachable: table offset x 79.2314 mm exceeds travel ±5 mm' \
        == result.error_string
    assert tight.calls == []


def test_a_reachable_campaign_does_reach_the_machine(node):
    result = _collect(node, [1.015], [0.1])
    assert node.calls and result.error_code == C.FAILED
    assert 'driver unavailable' in result.error_string


def test_qualify_and_acceptance_out_of_reach_are_refused_before_any_motion(tight):
    quality = _actions(QualityActions, tight, qualification=object())
    result = quality.qualify_callback(_Handle(Qualify.Goal()))      # tilt 10 deg, 1015 mm
    assert result.error_code == Q.INVALID_GOAL
    assert 'exceeds travel ±5 mm' in result.error_string, result.error_string
    # Within the travel (3.7 mm) but not with the pre-position (2 mm) on top.
    result = quality.qualify_callback(_Handle(Qualify.Goal(tilt=math.radians(1.0))))
    assert result.error_code == Q.INVALID_GOAL
    assert 'pose 0: unreachable: the table would need [3.683, 2.138] mm, beyond the travel ' \
        '±5 mm less 2 mm' == result.error_string
    result = quality.acceptance_callback(_Handle(AcceptanceTest.Goal(quick=True)))
    assert result.error_code == A.INVALID_GOAL
    assert 'pose 1: unreachable:' in result.error_string                 # 16.8 deg tilt
    assert 'exceeds travel ±5 mm' in result.error_string, result.error_string
    result = quality.qualify_callback(_Handle(Qualify.Goal(plane_z=1.1)))
    assert result.error_code == Q.INVALID_GOAL and 'not a measuring plane' in \
        result.error_string
    assert tight.calls == []
    # The level pose of a qualification is within the travel: it reaches the machine.
    result = quality.qualify_callback(_Handle(Qualify.Goal(tilt=0.0)))
    assert tight.calls and result.error_code == Q.FAILED


def test_the_waypoint_step_has_a_floor_from_the_driver():
    values = dict(fast_feed=5.0, slow_feed=0.5, back_off=0.1, touch_approach=3.0,
                  touch_search=15.0, waypoint_step=30.0 / (PROBE_WAYPOINTS_MAX - 1))
    assert probe_settings(values).search == 15.0            # 30 mm in 1000 waypoints
    for step in (30.0 / PROBE_WAYPOINTS_MAX, 1e-300):
        values['waypoint_step'] = step
        with pytest.raises(StartupError, match=r'waypoint_step = .* a probe of up to 30 mm .* '
                           r'the driver at most 1000: waypoint_step must be at least '
                           r'0\.03003 mm'):
            probe_settings(values)
    values.update(waypoint_step=1.0, touch_approach=50.0)   # 65 mm: 66 waypoints
    assert probe_settings(values).approach == 50.0


def test_a_campaign_holds_at_most_its_pose_cap(node):
    n = CAMPAIGN_POSES_MAX + 1
    result = _collect(node, [1.015] * n, [0.0] * n)
    assert result.error_code == C.INVALID_GOAL
    assert result.error_string == f'plane_z: {n} given, more than the limit of 10000'
    assert node.calls == []
    store = CampaignStore(node.store.state_dir)
    store.create('big', [1015.0] * CAMPAIGN_POSES_MAX, [0.0] * CAMPAIGN_POSES_MAX,
                 [0.0] * CAMPAIGN_POSES_MAX)
    handle = _Handle(CollectMeasurements.Goal(campaign_id='big', resume=True, plane_z=[1.015],
                                              tilt=[0.0], azimuth=[0.0]))
    actions = _actions(CampaignAction, node, campaigns=store, _held=(None, {}))
    result = actions.collect_callback(handle)
    assert result.error_code == C.INVALID_GOAL
    assert "campaign 'big' would hold 10001 poses, more than the limit of 10000" in \
        result.error_string
    assert node.calls == [] and len(store.load('big').planes) == CAMPAIGN_POSES_MAX
