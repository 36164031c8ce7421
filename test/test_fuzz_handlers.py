"""Fuzzing the nodes' handlers through their message conversion, without DDS.

FK / IK (:func:`solve_forward`, :func:`solve_inverse`), the controller's apply callback
(on a stand-in node holding a real :class:`ParameterStore`), its MoveFocus goal checks and
its CollectMeasurements goal check get every double a message can carry (NaN, inf, 1e308,
subnormals), texts of any characters and random lengths. Each must answer (a response, a
reason), never raise; a refused set or goal changes nothing.
"""
import math
import threading
import types

from geometry_msgs.msg import Point, Vector3
from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
from goal_handles import FakeGoalHandle as _GoalHandle
from rps_calib_msgs.action import (AcceptanceTest, Align, AutoCalibrate, Calibrate,
                                   CollectMeasurements, MoveActuators, MoveFocus, Probe,
                                   Qualify)
from rps_calib_msgs.msg import KinematicParameters
from rps_calib_msgs.srv import ApplyParameters, ForwardKinematics, InverseKinematics

from rps_calib.handoff.parameter_store import (ParameterStore, validate_record,
                                               ValidationLimits)
from rps_calib.io.machine_file import random_machine
from rps_calib.model.geometry import Geometry, MachineLimits
from rps_calib.model.parameters import PARAM_NAMES, ParameterSet, TOLERANCES
from rps_calib.nodes.auto_calibration import options_from_goal as auto_options
from rps_calib.nodes.calibration_server import GoalError, options_from_goal
from rps_calib.nodes.campaign_action import check_campaign
from rps_calib.nodes.common import LogLimiter
from rps_calib.nodes.controller import ControllerNode
from rps_calib.nodes.driver import DriverNode
from rps_calib.nodes.focus_action import FocusAction
from rps_calib.nodes.operator_sim import align_goal_problem
from rps_calib.nodes.conversions import record_from_msg, sign_msg, solve_forward, solve_inverse
from rps_calib.nodes.quality_actions import check_acceptance, check_qualify

EXAMPLES = 150
FUZZ = settings(max_examples=EXAMPLES, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow,
                                       HealthCheck.function_scoped_fixture])
KEY = bytes(range(32))
LIMITS = MachineLimits()

DOUBLE = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-2.0, 2.0),
                   st.floats(0.7, 1.1), st.sampled_from([1e200, -1e308, 5e-324, 1e-3]))
FK_STATUS = {v for k, v in vars(ForwardKinematics.Response).items() if k.startswith('STATUS_')}
IK_STATUS = {v for k, v in vars(InverseKinematics.Response).items() if k.startswith('STATUS_')}


@FUZZ
@given(legs=st.lists(DOUBLE, max_size=30), max_rows=st.integers(1, 12))
def test_forward_kinematics_handler(legs, max_rows):
    response = solve_forward(ForwardKinematics.Response(), ParameterSet.nominal(), 'set',
                             legs, Geometry(), LIMITS, max_rows)
    assert response.message and len(response.message) < 600
    if response.status:
        assert len(response.status) * 3 == len(legs) <= 3 * max_rows
        assert set(response.status) <= FK_STATUS
        assert all(len(m) < 600 for m in response.row_messages)
    else:
        assert not response.success


def _vectors(n):
    return st.lists(st.builds(Vector3, x=DOUBLE, y=DOUBLE, z=DOUBLE), min_size=n, max_size=n)


@FUZZ
@given(data=st.data(), n=st.integers(0, 8), max_rows=st.integers(1, 10))
def test_inverse_kinematics_handler(data, n, max_rows):
    heights = data.draw(st.lists(DOUBLE, min_size=n, max_size=n))
    axes = data.draw(st.one_of(_vectors(n), _vectors(max(n - 1, 0)),
                               st.lists(st.just(Vector3(x=0.0, y=0.0, z=1.0)), min_size=n,
                                        max_size=n)))
    targets = data.draw(st.one_of(st.just([]), st.lists(
        st.builds(Point, x=DOUBLE, y=DOUBLE, z=DOUBLE), min_size=n, max_size=n)))
    response = solve_inverse(InverseKinematics.Response(), None, 'set', heights, axes,
                             targets, Geometry(), LIMITS, max_rows)
    assert response.message and len(response.message) < 600
    if response.status:
        assert len(response.status) == n <= max_rows
        assert set(response.status) <= IK_STATUS
        assert len(response.legs) == 3 * n


class _Logger:
    def __getattr__(self, level):
        return lambda text, **kw: None


class _Context:
    def ok(self):
        return True


class _Controller:
    """What ControllerNode's apply path uses: store, key, limits, a logger."""

    def __init__(self, state_dir):
        self.store = ParameterStore(state_dir)
        self.key = KEY
        self.config = {'max_age': 300.0}
        self.validation = ValidationLimits()
        self._store_lock = threading.Lock()
        self._refusals = LogLimiter()
        self.context = _Context()
        self.limits = LIMITS
        self.published = 0
        self.moved = []

    def get_logger(self):
        return _Logger()

    def _publish_active(self):
        self.published += 1

    _try_apply = ControllerNode._try_apply
    _refuse = ControllerNode._refuse
    _end = ControllerNode._end


class _Focus(FocusAction):
    """FocusAction's goal check on the stand-in node; what passes is recorded, not moved."""

    def __init__(self, node):                   # no action server
        self.node = node

    def _move_focus(self, goal_handle, result, target, axis):
        self.node.moved.append((target, axis))
        return result


TEXT = st.one_of(st.text(max_size=40), st.text(alphabet='ab-_.:', min_size=1, max_size=12),
                 st.just('x' * 5000))


def _parameters_message(draw):
    names = draw(st.one_of(st.just(list(PARAM_NAMES)), st.permutations(PARAM_NAMES),
                           st.lists(st.sampled_from(PARAM_NAMES + ('zz',)), max_size=22)))
    values = draw(st.one_of(
        st.lists(DOUBLE, min_size=len(names), max_size=len(names)),
        st.lists(st.floats(-1.0, 1.0), min_size=len(names), max_size=len(names)).map(
            lambda v: [x * t * 1e-3 for x, t in zip(v, TOLERANCES)]),
        st.lists(DOUBLE, max_size=22)))
    msg = KinematicParameters(id=draw(TEXT), source=draw(TEXT), names=names, values=values,
                              summary_json=draw(st.one_of(st.just(''), st.just('{}'), TEXT)))
    msg.std_devs = draw(st.one_of(st.just([]), st.lists(DOUBLE, max_size=22)))
    msg.rms_residual = draw(DOUBLE)
    msg.predicted_max_error = draw(DOUBLE)
    msg.record_count = draw(st.integers(0, 2 ** 32 - 1))
    if draw(st.booleans()):
        sign_msg(msg, KEY)                  # past the signature check: the content is tested
    else:
        msg.signature = draw(st.one_of(st.just(''), st.text(max_size=70),
                                       st.text(alphabet='0123456789abcdef', min_size=64,
                                               max_size=64)))
    return msg


@settings(max_examples=EXAMPLES, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_apply_handler(tmp_path_factory, data):
    node = _Controller(tmp_path_factory.mktemp('state'))
    msg = _parameters_message(data.draw)
    active, history = node.store.active.id, node.store.ids
    response = ControllerNode.apply_callback(node, ApplyParameters.Request(parameters=msg),
                                             ApplyParameters.Response())
    assert response.active_id == node.store.active.id
    if response.accepted:
        record = record_from_msg(msg)
        assert validate_record(record, ValidationLimits(), history).ok
        assert node.store.active.id == msg.id and node.published == 1
    else:
        assert response.error_string.startswith('refused') and len(response.error_string) < 600
        assert (node.store.active.id, node.store.ids) == (active, history)
        assert node.published == 0


@FUZZ
@given(target=st.builds(Point, x=DOUBLE, y=DOUBLE, z=DOUBLE),
       axis=st.one_of(st.builds(Vector3, x=DOUBLE, y=DOUBLE, z=DOUBLE),
                      st.just(Vector3(x=0.0, y=0.0, z=1.0))))
def test_move_focus_goal_checks(tmp_path_factory, target, axis):
    node = _Controller(tmp_path_factory.mktemp('state'))
    handle = _GoalHandle(MoveFocus.Goal(target=target, axis=axis))
    result = _Focus(node).move_focus_callback(handle)
    if node.moved:
        t, k = node.moved[0]
        assert np.isfinite(t).all() and abs(np.linalg.norm(k) - 1.0) < 1e-5
        assert (np.abs(t) <= 1e4).all()
    else:
        assert result.error_code == MoveFocus.Result.INVALID_GOAL and result.error_string
        assert handle.state == 'aborted'


@FUZZ
@given(data=st.data(), n=st.integers(0, 6))
def test_collect_goal_check(data, n):
    goal = CollectMeasurements.Goal(
        campaign_id=data.draw(TEXT), plane_z=data.draw(st.lists(DOUBLE, min_size=n,
                                                                max_size=n)),
        tilt=data.draw(st.lists(DOUBLE, min_size=n, max_size=n + data.draw(st.integers(0, 1)))),
        azimuth=data.draw(st.lists(DOUBLE, min_size=n, max_size=n)))
    problem = check_campaign(goal, LIMITS)
    assert isinstance(problem, str) and len(problem) < 600
    if not problem:
        values = np.array([goal.plane_z, goal.tilt, goal.azimuth])
        assert np.isfinite(values).all() and (np.abs(values[2]) <= 2 * math.pi).all()
        assert (values[0] > 0).all() and (values[0] <= 10.0).all()


QUALITY_NODE = types.SimpleNamespace(geometry=Geometry(), limits=LIMITS)
PLANES_M = (0.001 * Geometry().measuring_plane, 0.001 * Geometry().highest_plane)
PLANE = st.one_of(DOUBLE, st.sampled_from(PLANES_M))
UINT = st.one_of(st.integers(0, 12), st.sampled_from([1000, 1001, 2 ** 32 - 1]))


@FUZZ
@given(plane_z=PLANE, tilt=DOUBLE, azimuth=DOUBLE, repeats=UINT, confidence=DOUBLE)
def test_qualify_goal_check(plane_z, tilt, azimuth, repeats, confidence):
    goal = Qualify.Goal(plane_z=plane_z, tilt=tilt, azimuth=azimuth, repeats=repeats,
                        confidence=confidence)
    problem = check_qualify(goal, QUALITY_NODE)
    assert isinstance(problem, str) and len(problem) < 600
    if problem:
        assert problem.split(' ')[0] in ('plane_z', 'tilt', 'azimuth', 'repeats', 'confidence')
    else:
        assert plane_z in PLANES_M and 0 <= tilt <= LIMITS.tilt_max and abs(azimuth) < 7
        assert 4 <= repeats <= 1000 and 0.5 <= confidence <= 0.999


@FUZZ
@given(plane_z=st.lists(PLANE, max_size=4), cycles=UINT, quick=st.booleans(), limit=DOUBLE)
def test_acceptance_goal_check(plane_z, cycles, quick, limit):
    goal = AcceptanceTest.Goal(plane_z=plane_z, cycles=cycles, quick=quick, limit=limit)
    problem = check_acceptance(goal, QUALITY_NODE)
    assert isinstance(problem, str) and len(problem) < 600
    if problem:
        assert problem.split(' ')[0].split('[')[0] in ('plane_z', 'cycles', 'limit')
    else:
        assert set(plane_z) <= set(PLANES_M) and len(plane_z) <= 2 and 0 < limit <= 0.1
        assert quick or 2 <= cycles <= 1000


@FUZZ
@given(target=DOUBLE, confidence=DOUBLE, planes=st.one_of(st.lists(PLANE, max_size=4),
                                                          st.just([1.015] * 5000)),
       budget=UINT, batch=UINT)
def test_auto_calibrate_goal_check(target, confidence, planes, budget, batch):
    goal = AutoCalibrate.Goal(target=target, confidence=confidence, planes=planes,
                              pose_budget=budget, batch_size=batch)
    try:
        options = auto_options(goal, 1.0)
    except ValueError as exc:
        text = str(exc)
        assert len(text) < 600, text[:300]
        assert text.split(':')[0] in ('target', 'confidence', 'planes', 'budget', 'batch')
        assert 'inf mm' not in text, text   # the goal's value, in the goal's unit (m)
    else:
        assert math.isfinite(options.target) and options.target > 0
        assert all(math.isfinite(z) and z > 0 for z in options.planes)


class _Driver:
    """What DriverNode._check_probe uses: the machine and the state."""

    machine = random_machine(1)
    config = {'encoder_resolution': 1e-4, 'servo_period': 1e-3}    # the driver's defaults

    def _state(self):
        return np.array(self.machine.initial_legs), np.array(self.machine.initial_table), None


@FUZZ
@given(legs=st.one_of(st.lists(DOUBLE, max_size=12), st.lists(st.floats(0.1, 0.3),
                                                              min_size=6, max_size=9)),
       table=st.lists(DOUBLE, max_size=3), feed=DOUBLE, edge=st.integers(0, 255))
def test_probe_goal_check_names_the_field(legs, table, feed, edge):
    goal = Probe.Goal(legs=legs, table=table, feed_rate=feed, edge=edge)
    code, reason, waypoints, _ = DriverNode._check_probe(_Driver(), goal)
    assert len(reason) < 600
    if code == Probe.Result.TRIGGERED:
        assert np.isfinite(waypoints).all() and math.isfinite(feed)
        assert feed * 1e3 >= 1e-4 / 1e-3        # one encoder count per servo period
    else:
        assert reason.split(' ')[0] in ('legs:', 'legs', 'table', 'feed_rate', 'edge',
                                        'waypoint'), reason


def test_a_probe_goal_with_too_many_waypoints_is_refused_before_any_work():
    legs = np.tile(_Driver.machine.initial_legs, 100_001) * 1e-3
    goal = Probe.Goal(legs=legs, feed_rate=1e-3)
    code, reason, _, _ = DriverNode._check_probe(_Driver(), goal)
    assert code == Probe.Result.INVALID_GOAL
    assert reason.startswith('legs: 100001 waypoints') and 'at most' in reason


@FUZZ
@given(legs=st.lists(DOUBLE, max_size=5), table=st.lists(DOUBLE, max_size=4))
def test_move_actuators_goal_check_names_the_field(legs, table):
    """Any target: accepted within the stroke and travel, or refused naming legs / table."""
    r = MoveActuators.Result
    code, reason, legs_mm, table_mm = DriverNode._check_goal(
        _Driver(), MoveActuators.Goal(legs=legs, table=table))
    assert code != r.INTERNAL_ERROR and len(reason) < 600
    if code == r.SUCCESSFUL:
        lim = _Driver.machine.limits
        assert ((legs_mm >= lim.stroke_min) & (legs_mm <= lim.stroke_max)).all()
        assert (np.abs(table_mm) <= lim.table_travel).all()
    else:
        assert code in (r.INVALID_GOAL, r.OUT_OF_RANGE)
        assert 'leg' in reason or 'table' in reason, reason


@FUZZ
@given(plane_z=PLANE, pose_index=UINT, pose_count=UINT)
def test_align_goal_check_names_the_field(plane_z, pose_index, pose_count):
    """An alignment is asked only on a mounted plane (1e300 m, -1 m, NaN are refused)."""
    goal = Align.Goal(plane_z=plane_z, pose_index=pose_index, pose_count=pose_count)
    planes = [1e3 * z for z in PLANES_M]
    problem = align_goal_problem(goal, planes)
    if problem == '':
        assert any(abs(plane_z * 1e3 - p) < 1e-3 for p in planes)
        assert pose_index < max(pose_count, 1)
    else:
        assert problem.split(' ')[0] in ('plane_z', 'pose_index'), problem


@FUZZ
@given(subset=st.lists(st.one_of(TEXT, st.sampled_from(PARAM_NAMES)), max_size=25),
       iterations=UINT, robust=st.booleans())
def test_calibrate_goal_check_names_the_field(subset, iterations, robust):
    """Options within the limits, or INVALID_GOAL naming the field; nothing else raised."""
    goal = Calibrate.Goal(parameter_subset=subset, max_iterations=iterations, robust=robust)
    try:
        options = options_from_goal(goal, 100, 10.0)
    except GoalError as exc:
        assert exc.code == Calibrate.Result.INVALID_GOAL
        assert str(exc).split(':')[0] in ('parameter_subset', 'max_iterations'), str(exc)
    else:
        assert 1 <= options.max_iterations and options.robust == robust
        assert set(options.parameters or PARAM_NAMES) <= set(PARAM_NAMES)
