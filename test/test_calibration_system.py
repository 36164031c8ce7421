"""Calibrate -> apply on a simulated machine, over DDS, with every node a real process.

One random machine (the driver's truth) for the module: driver, simulated operator
(operator_sim), kinematics, controller and calibration server on a private domain
(test/node_harness.py). In order: a designed campaign through
``/rps/collect_measurements``; the nominal model misses the target by millimetres (the
driver's ground truth); ``/rps/calibrate`` with ``apply`` on the live
campaign records: the controller and the kinematics service then report the new id and
``/rps/move_focus`` lands the true focus within 0.2 mm; a second concurrent calibration
goal is rejected; a cancelled calibration changes nothing; a calibration node killed
mid-goal leaves the controller serving the set it had.
"""
import json
import math
from types import SimpleNamespace

from action_msgs.msg import GoalStatus
from geometry_msgs.msg import Point, PointStamped, Vector3
import node_harness
import numpy as np
import pytest

from rps_calib.nodes.common import LATCHED
from rps_calib import handoff
from rps_calib.calibration.planning.design import make_design
from rps_calib.calibration.accuracy.evaluation import score_model
from rps_calib.model.kinematics import axis_from_tilt_azimuth, forward
from rps_calib.io.machine_file import random_machine
from rps_calib.nodes.conversions import vector_from_si
from rps_calib.model.parameters import ParameterSet
from rps_calib_msgs.action import Calibrate, CollectMeasurements, MoveFocus
from rps_calib_msgs.msg import KinematicParameters, Measurement
from rps_calib_msgs.srv import ForwardKinematics, GetParameterHistory

#: Driver speed-up of simulated time (the tests' time scale).
TIME_SCALE = 50.0
#: The true machine: the nominal model misses by up to about 6 mm.
MACHINE = random_machine(31)
#: The calibration campaign: D-optimal poses on the measuring and the highest plane.
POSES = 30
PLANES = (1015.0, 1215.0)
#: Where move_focus aims: table coordinates (mm, from the home mark) and the focus axis.
TARGET = (-15.0, 10.0, 1150.0)
AXIS = axis_from_tilt_azimuth(math.radians(12.0), math.radians(200.0))
#: Pause of the calibration server after each iteration, s: goals last long enough to be
#: rejected, cancelled or killed in the middle.
ITERATION_PAUSE = 0.5
R = Calibrate.Result


@pytest.fixture(scope='module')
def system(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('calibration_system')
    MACHINE.to_yaml(tmp / 'machine.yaml')
    key_file = handoff.ensure_key(tmp / 'keys' / 'handoff.key')
    with node_harness.Harness(tmp, offset=43, timeout=60.0) as h:
        h.measurements = h.collect(Measurement, '/rps/measurements')
        h.parameters = h.collect(KinematicParameters, '/rps/kinematic_parameters',
                                 LATCHED)
        h.truth = h.collect(PointStamped, '/rps/driver/true_focus')
        h.start('driver', machine_file=str(tmp / 'machine.yaml'), time_scale=TIME_SCALE)
        h.start('operator_sim', machine_file=str(tmp / 'machine.yaml'))
        h.start('kinematics', key_file=str(key_file))
        h.start('controller', state_dir=str(tmp / 'state'), key_file=str(key_file))
        h.start('calibration', key_file=str(key_file), iteration_pause=ITERATION_PAUSE)
        h.fk = h.client(ForwardKinematics, '/rps/forward_kinematics')
        h.history = h.client(GetParameterHistory, '/rps/controller/history')
        h.collect_action = h.action_client(CollectMeasurements, '/rps/collect_measurements')
        h.focus_action = h.action_client(MoveFocus, '/rps/move_focus')
        h.calibrate = h.action_client(Calibrate, '/rps/calibrate')
        yield h


def _history(system):
    response = system.call(system.history, GetParameterHistory.Request())
    return list(response.ids), response.active_id


def _fk_id(system):
    return system.call(system.fk, ForwardKinematics.Request(legs=[0.8, 0.8, 0.8])) \
        .parameter_set_id


def _move_focus_error(system, home_legs):
    """Move the focus to TARGET; return (result, |true focus - target| in mm)."""
    goal = MoveFocus.Goal(target=Point(x=TARGET[0] * 1e-3, y=TARGET[1] * 1e-3,
                                       z=TARGET[2] * 1e-3),
                          axis=Vector3(x=float(AXIS[0]), y=float(AXIS[1]), z=float(AXIS[2])))
    handle, wrapped, _ = system.run_goal(system.focus_action, goal)
    assert handle.accepted
    count = len(system.truth)
    system.wait_for(lambda: len(system.truth) >= count + 3, 'fresh true focus')
    p = system.truth[-1].point
    # The table origin is the mark made at home (table at 0): the true focus there.
    mark = forward(MACHINE.parameters, home_legs).focus[0, :2]
    error = [p.x * 1e3 - mark[0] - TARGET[0], p.y * 1e3 - mark[1] - TARGET[1],
             p.z * 1e3 - TARGET[2]]
    return wrapped.result, float(np.linalg.norm(error))


def _goal(**fields):
    goal = Calibrate.Goal()
    for name, value in fields.items():
        setattr(goal, name, value)
    return goal


# The scenario's steps as module fixtures: a test asks for the state it needs and pytest
# builds it (once, in this order) whatever tests ran before.
@pytest.fixture(scope='module')
def campaign(system):
    """The D-optimal calibration campaign ``cal-1``; its records and home legs (mm)."""
    design = make_design(POSES, 'doptimal', PLANES)
    goal = CollectMeasurements.Goal(
        campaign_id='cal-1', plane_z=[float(z) * 1e-3 for z in design.plane_z],
        tilt=[float(t) for t in design.tilt], azimuth=[float(a) for a in design.azimuth])
    _, wrapped, _ = system.run_goal(system.collect_action, goal, timeout=300.0)
    result = wrapped.result
    assert result.error_code == CollectMeasurements.Result.SUCCESSFUL, result.error_string
    system.wait_for(lambda: len([m for m in system.measurements if m.campaign_id == 'cal-1'])
                    >= result.records, 'the campaign records on /rps/measurements')
    home = [m.legs for m in system.measurements if m.campaign_id == 'cal-1' and m.index == 0]
    return SimpleNamespace(result=result, home_legs=np.array(home[0]) * 1e3)


@pytest.fixture(scope='module')
def nominal_move(system, campaign):
    """The history before calibrating, and MoveFocus with the nominal model."""
    history = _history(system)
    result, error = _move_focus_error(system, campaign.home_legs)
    return SimpleNamespace(history=history, result=result, error=error)


@pytest.fixture(scope='module')
def calibrated(system, campaign, nominal_move):
    """Calibrate ``cal-1`` with apply; the goal's outcome and MoveFocus with the new set."""
    _, wrapped, feedback = system.run_goal(system.calibrate,
                                           _goal(campaign_id='cal-1', apply=True))
    result = wrapped.result
    assert result.error_code == R.SUCCESS, result.error_string
    new_id = result.parameters.id
    history = _history(system)
    latched = system.wait_message(system.parameters, lambda m: m.id == new_id, 'latched set')
    system.wait_for(lambda: _fk_id(system) == new_id, 'kinematics uses the new set')
    move, error = _move_focus_error(system, campaign.home_legs)
    return SimpleNamespace(wrapped=wrapped, feedback=feedback, id=new_id, history=history,
                           latched=latched, move=move, error=error)


def test_campaign_records_reach_the_calibration_server(campaign):
    assert campaign.result.records == POSES + len(PLANES)


def test_nominal_model_misses_by_millimetres(nominal_move):
    assert nominal_move.history == (['nominal'], 'nominal')
    result = nominal_move.result
    assert result.error_code == MoveFocus.Result.SUCCESSFUL, result.error_string
    assert result.parameter_set_id == 'nominal'
    assert nominal_move.error > 1.0


def test_calibrate_and_apply_lands_the_true_focus(campaign, nominal_move, calibrated):
    wrapped, result = calibrated.wrapped, calibrated.wrapped.result
    assert wrapped.status == GoalStatus.STATUS_SUCCEEDED
    assert [f.iteration for f in calibrated.feedback] == list(range(1, result.iterations + 1))
    assert json.loads(result.report_json)['records'] == campaign.result.records
    # The controller holds it, latches it, and the kinematics service answers with it.
    assert calibrated.history == (['nominal', calibrated.id], calibrated.id)
    assert calibrated.latched.values == pytest.approx(list(result.parameters.values), rel=0,
                                                      abs=1e-15)
    # The identified model is the machine (scored against the driver's truth) ...
    model = ParameterSet(vector_from_si(result.parameters.values))
    assert max(s.stats()['max'] for s in score_model(MACHINE.parameters, model)) < 0.3
    # ... and the controller now lands the true focus on the target.
    move = calibrated.move
    assert move.error_code == MoveFocus.Result.SUCCESSFUL, move.error_string
    assert move.parameter_set_id == calibrated.id
    assert calibrated.error < 0.2 < 1.0 < nominal_move.error


def test_second_goal_is_rejected_cancel_changes_nothing_and_a_killed_node_neither(
        system, campaign, calibrated):
    """One test, because its last step kills the calibration node and nothing of this
    module may run after that (a node restarted after the kill did not stream feedback to
    the next goal in a shuffled run; not investigated further)."""
    before = _history(system)
    feedback = []
    first = system.send_goal(system.calibrate, _goal(campaign_id='cal-1', apply=True),
                             feedback=lambda msg: feedback.append(msg.feedback))
    assert first.accepted
    system.wait_for(lambda: feedback, 'first feedback')
    second = system.send_goal(system.calibrate, _goal(campaign_id='cal-1'))
    assert not second.accepted
    system.wait_future(first.cancel_goal_async(), 'cancel response')
    wrapped = system.wait_future(first.get_result_async(), 'cancelled result')
    assert wrapped.status == GoalStatus.STATUS_CANCELED
    assert wrapped.result.error_code == R.CANCELED
    # The goal has ended: nothing was, or can still be, applied.
    assert _history(system) == before
    assert _fk_id(system) == calibrated.id
    assert 'another calibration is running' in system.processes['calibration'].output()

    # A killed calibration node leaves the controller serving the old set.
    before = _history(system)
    feedback = []
    handle = system.send_goal(system.calibrate, _goal(campaign_id='cal-1', apply=True),
                              feedback=lambda msg: feedback.append(msg.feedback))
    assert handle.accepted
    system.wait_for(lambda: feedback, 'first feedback')
    system.processes['calibration'].kill()
    assert _history(system) == before
    assert _fk_id(system) == calibrated.id
    move, error = _move_focus_error(system, campaign.home_legs)
    assert move.error_code == MoveFocus.Result.SUCCESSFUL, move.error_string
    assert move.parameter_set_id == calibrated.id and error < 0.2
    assert system.processes['controller'].alive()
