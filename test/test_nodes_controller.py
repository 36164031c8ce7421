"""The ``controller`` node over DDS, with the ``driver`` and ``kinematics`` nodes.

One random machine (the driver's truth) for the module. In order: the nominal set is
latched; a campaign publishes its records as taken, each consistent with the true
machine; ``/rps/move_focus`` with the nominal model misses the target by millimetres
(the driver's ground truth), then, after a signed hand-off of the TRUE parameters, lands
within 0.2 mm; forged, unsigned, replayed, stale, NaN and absurd sets are refused and
change nothing; a restart restores the set; rollback works; bad goals are refused with
reasons; an unsafe key file stops the controller at start.
"""
from collections import Counter
import json
import math
import os
import time
from types import SimpleNamespace

from geometry_msgs.msg import Point, PointStamped, Vector3
import live_server
import node_harness
import numpy as np
import pytest
from rps_calib_msgs.action import CollectMeasurements, MoveActuators, MoveFocus
from rps_calib_msgs.msg import KinematicParameters, Measurement
from rps_calib_msgs.srv import (ApplyParameters, ForwardKinematics, GetParameterHistory,
                                RollbackParameters)

from rps_calib.calibration.planning.design import make_design
from rps_calib.calibration.accuracy.evaluation import score_model
from rps_calib.calibration.identification.estimate import IdentificationOptions, identify
from rps_calib.nodes.common import LATCHED
from rps_calib import handoff
from rps_calib.model.kinematics import axis_from_tilt_azimuth, forward
from rps_calib.io.machine_file import random_machine
from rps_calib.nodes.conversions import (measurements_from_msgs, record_to_msg, sign_msg,
                                         sign_rollback)
from rps_calib.handoff.parameter_store import ParameterRecord
from rps_calib.model.parameters import ParameterSet

TIME_SCALE = 50.0
#: The true machine: nominal model misses by up to about 7 mm (docs/model.md tolerances).
MACHINE = random_machine(29)
#: Where move_focus aims: table coordinates (mm, from the home mark) and axis.
TARGET = (12.0, -8.0, 1120.0)
AXIS = axis_from_tilt_azimuth(math.radians(15.0), math.radians(60.0))
C = CollectMeasurements.Result
F = MoveFocus.Result


@pytest.fixture(scope='module')
def system(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('controller')
    MACHINE.to_yaml(tmp / 'machine.yaml')
    key_file = handoff.ensure_key(tmp / 'keys' / 'handoff.key')
    with node_harness.Harness(tmp, offset=3, timeout=60.0) as h:
        h.key = handoff.load_key(key_file)
        h.key_file = key_file
        h.state_dir = tmp / 'state'
        h.measurements = h.collect(Measurement, '/rps/measurements')
        h.parameters = h.collect(KinematicParameters, '/rps/kinematic_parameters',
                                 LATCHED)
        h.truth = h.collect(PointStamped, '/rps/driver/true_focus')
        h.start('driver', machine_file=str(tmp / 'machine.yaml'), time_scale=TIME_SCALE)
        h.start('operator_sim', machine_file=str(tmp / 'machine.yaml'))
        h.start('kinematics', key_file=str(key_file))
        _start_controller(h)
        h.fk = h.client(ForwardKinematics, '/rps/forward_kinematics')
        yield h
        h.check_alive()


def _start_controller(h):
    h.start('controller', state_dir=str(h.state_dir), key_file=str(h.key_file))
    h.apply = h.client(ApplyParameters, '/rps/controller/apply_parameters')
    h.rollback = h.client(RollbackParameters, '/rps/controller/rollback')
    h.history = h.client(GetParameterHistory, '/rps/controller/history')
    h.collect_action = h.action_client(CollectMeasurements, '/rps/collect_measurements')
    h.focus_action = h.action_client(MoveFocus, '/rps/move_focus')


def _active_id(system):
    return system.call(system.history, GetParameterHistory.Request()).active_id


def _history(system):
    response = system.call(system.history, GetParameterHistory.Request())
    return list(response.ids), response.active_id


def _move_focus(system, target=TARGET, axis=AXIS):
    goal = MoveFocus.Goal(target=Point(x=target[0] * 1e-3, y=target[1] * 1e-3,
                                       z=target[2] * 1e-3),
                          axis=Vector3(x=float(axis[0]), y=float(axis[1]), z=float(axis[2])))
    handle, wrapped, feedback = system.run_goal(system.focus_action, goal)
    assert handle.accepted
    return wrapped.result, feedback


def _true_error(system, home_legs, target=TARGET):
    """Error (mm, 3-vector) of the true focus from the target: docs/model.md's e."""
    p = system.wait_fresh(system.truth).point
    mark = forward(MACHINE.parameters, home_legs).focus[0, :2]   # table at 0 when homed
    return np.array([p.x * 1e3 - mark[0] - target[0], p.y * 1e3 - mark[1] - target[1],
                     p.z * 1e3 - target[2]])


def _hand_off(system, record, key=None, sign=True, stamp_ns=None):
    msg = record_to_msg(record)
    if sign:
        sign_msg(msg, key or system.key, now_ns=stamp_ns)
    return msg, system.call(system.apply, ApplyParameters.Request(parameters=msg))


def _record(set_id, params, **kw):
    return ParameterRecord(params, set_id, 'test', time.time_ns(), **kw)


def _home_legs(system):
    """Leg inputs (mm) of the latest home on the measuring plane: the table's origin mark."""
    homes = [m for m in system.measurements if m.kind == 0 and abs(m.plane_z - 1.015) < 1e-9]
    return np.array(homes[-1].legs) * 1e3


# The scenario's steps as module fixtures: a test asks for the state it needs and pytest
# builds it (once, in this order) whatever tests ran before.
@pytest.fixture(scope='module')
def initial(system):
    """The latched set and the history before anything is handed off."""
    msg = system.wait_message(system.parameters, what='latched parameter set')
    return SimpleNamespace(msg=msg, history=_history(system))


@pytest.fixture(scope='module')
def campaign(system, initial):
    """A campaign of 12 poses on three planes, one of them not mounted."""
    rng = np.random.default_rng(5)
    planes = [1.015] * 7 + [1.215] * 4 + [1.1]    # no plane is mounted at 1100 mm
    tilt = list(np.radians(rng.uniform(5.0, 20.0, len(planes))))
    azimuth = list(rng.uniform(0.0, 2 * math.pi, len(planes)))
    goal = CollectMeasurements.Goal(campaign_id='ctl-1', plane_z=planes, tilt=tilt,
                                    azimuth=azimuth)
    handle, wrapped, feedback = system.run_goal(system.collect_action, goal, timeout=300.0)
    return SimpleNamespace(result=wrapped.result, feedback=feedback)


@pytest.fixture(scope='module')
def nominal_move(system, campaign):
    """MoveFocus with the nominal model, and its true error (mm)."""
    result, feedback = _move_focus(system)
    error = np.linalg.norm(_true_error(system, _home_legs(system)))
    return SimpleNamespace(result=result, feedback=feedback, error=error)


@pytest.fixture(scope='module')
def truth_applied(system, nominal_move):
    """The true parameters, signed, handed off as ``truth-1``; then MoveFocus with them."""
    record = _record('truth-1', MACHINE.parameters, rms_residual=0.1,
                     predicted_max_error=0.2, record_count=13)
    msg, answer = _hand_off(system, record)
    assert answer.accepted, answer.error_string
    system.wait_message(system.parameters, lambda m: m.id == 'truth-1', 'latched truth-1')
    system.wait_for(lambda: system.call(system.fk, ForwardKinematics.Request(
        legs=[0.8, 0.8, 0.8])).parameter_set_id == 'truth-1', 'kinematics uses truth-1')
    result, _ = _move_focus(system)
    error = np.linalg.norm(_true_error(system, _home_legs(system)))
    return SimpleNamespace(msg=msg, answer=answer, result=result, error=error)


def test_nominal_set_is_latched_for_late_subscribers(initial):
    assert initial.msg.id == 'nominal'
    assert list(initial.msg.values) == [0.0] * 21
    assert initial.history == (['nominal'], 'nominal')


def test_campaign_publishes_one_record_per_pose_as_taken(system, campaign):
    feedback = campaign.feedback
    result = campaign.result
    assert result.error_code == C.PARTIAL, result.error_string
    assert result.records == 2 + 11, list(result.failure_reasons)  # two homes, eleven poses
    assert list(result.failed_poses) == [11]
    assert 'homing on plane 1100 mm failed' in result.failure_reasons[0]
    assert 'no probe contact' in result.failure_reasons[0]
    assert {fb.pose_index for fb in feedback} >= set(range(12))
    system.wait_for(lambda: len([m for m in system.measurements if m.campaign_id == 'ctl-1'])
                    >= 13, 'the 13 records on /rps/measurements')
    msgs = sorted((m for m in system.measurements if m.campaign_id == 'ctl-1'),
                  key=lambda m: m.index)
    assert [m.index for m in msgs] == list(range(13))
    # A home, then that plane's poses, per plane (the plane nearest to the legs first: it
    # depends on where the tests before left the machine).
    kinds = [m.kind for m in msgs]
    assert kinds in ([0] + [1] * 7 + [0] + [1] * 4, [0] + [1] * 4 + [0] + [1] * 7), kinds
    second = kinds.index(0, 1)
    assert len({m.plane_z for m in msgs[:second]}) == len({m.plane_z for m in msgs[second:]}) == 1
    records = measurements_from_msgs(msgs)
    assert records.n_homes == 2 and records.n_poses == 11
    # Every record is what the true machine did: focus on the plane, offsets as measured.
    truth = MACHINE.parameters
    focus = forward(truth, records.legs).focus
    np.testing.assert_allclose(focus[:, 2], records.plane_z, atol=0.02)
    home_focus = focus[records.home_index]
    error = records.table_xy - (focus[:, :2] - home_focus[:, :2])
    assert np.abs(error).max() < 5 * MACHINE.operator_noise.std
    assert np.abs(error[records.is_pose]).min() > 0.0


def test_move_focus_with_the_nominal_model_misses_by_millimetres(system, nominal_move):
    result, feedback = nominal_move.result, nominal_move.feedback
    assert result.error_code == F.SUCCESSFUL, result.error_string
    assert result.parameter_set_id == 'nominal'
    # The feedback topic and the result service are not ordered with each other (nor are
    # the feedback callbacks on the harness's executor threads): the final feedback, sent
    # before the result, can arrive after it.
    system.wait_for(lambda: any(m.progress == pytest.approx(1.0) for m in feedback),
                    'the final MoveFocus feedback (progress 1)')
    assert all(0.0 <= m.progress <= 1.0 for m in feedback)
    assert nominal_move.error > 1.0


def test_signed_true_parameters_are_applied_and_land_the_focus(truth_applied, nominal_move):
    assert truth_applied.answer.active_id == 'truth-1'
    result = truth_applied.result
    assert result.error_code == F.SUCCESSFUL, result.error_string
    assert result.parameter_set_id == 'truth-1'
    assert truth_applied.error < 0.2 < nominal_move.error


def _assert_unchanged(system, ids_before):
    assert _history(system) == (ids_before, 'truth-1')
    assert system.parameters[-1].id == 'truth-1'


def test_forged_unsigned_replayed_stale_nan_and_absurd_sets_are_refused(system, truth_applied):
    ids = _history(system)[0]
    state = json.loads((system.state_dir / 'parameters.json').read_text())
    wrong_key = bytes(32)
    absurd = ParameterSet.nominal().replace(d1x=100.0)
    cases = []
    cases.append(('unsigned', _hand_off(system, _record('u-1', absurd), sign=False)[1]))
    cases.append(('bad_signature', _hand_off(system, _record('f-1', ParameterSet.nominal()),
                                             key=wrong_key)[1]))
    tampered = record_to_msg(_record('t-1', ParameterSet.nominal()))
    sign_msg(tampered, system.key)
    tampered.values[0] = 0.002
    cases.append(('bad_signature', system.call(system.apply,
                                               ApplyParameters.Request(parameters=tampered))))
    cases.append(('replayed', system.call(system.apply,
                                          ApplyParameters.Request(parameters=truth_applied.msg))))
    old = time.time_ns() - int(3600e9)
    cases.append(('stale', _hand_off(system, _record('s-1', ParameterSet.nominal()),
                                     stamp_ns=old)[1]))
    nan = record_to_msg(_record('n-1', ParameterSet.nominal()))
    nan.values[4] = math.nan
    sign_msg(nan, system.key)
    cases.append(('invalid', system.call(system.apply, ApplyParameters.Request(parameters=nan))))
    cases.append(('out_of_bounds', _hand_off(system, _record('a-1', absurd))[1]))
    big = _record('r-1', ParameterSet.nominal(), rms_residual=5.0, predicted_max_error=3.0)
    cases.append(('out_of_bounds', _hand_off(system, big)[1]))
    again = _record('truth-1', ParameterSet.nominal())      # an id already in the history
    cases.append(('out_of_bounds', _hand_off(system, again)[1]))
    for code, answer in cases:
        assert not answer.accepted
        assert f'refused ({code})' in answer.error_string, answer.error_string
        assert answer.active_id == 'truth-1'
    reasons = [a.error_string for _, a in cases]
    assert 'd2y = nan is not finite' in reasons[5]
    assert 'd1x = 100 mm is outside ±10 mm' in reasons[6]
    assert 'rms_residual = 5 mm exceeds the limit 1 mm' in reasons[7]
    assert 'predicted_max_error = 3 mm exceeds' in reasons[7]
    assert 'already in the history' in reasons[8]
    _assert_unchanged(system, ids)
    after = json.loads((system.state_dir / 'parameters.json').read_text())
    assert after['history'] == state['history'] and after['active_id'] == state['active_id']
    audit = [json.loads(line) for line in
             (system.state_dir / 'audit.jsonl').read_text().splitlines()]
    refused = [e for e in audit if e['event'] == 'refuse']
    assert [e['code'] for e in refused[-len(cases):]] == [c for c, _ in cases]


def test_cancel_mid_campaign_keeps_the_records_made(system):
    goal = CollectMeasurements.Goal(campaign_id='ctl-cancel', plane_z=[1.015] * 6,
                                    tilt=[math.radians(10.0)] * 6,
                                    azimuth=[math.radians(a) for a in range(0, 360, 60)])
    handle, _ = system.goal_under_way(system.collect_action, goal, 'pose 2 under way',
                                      until=lambda fb: any(m.pose_index >= 1 for m in fb))
    # One motion goal at a time: a second campaign and a focus move are rejected meanwhile.
    assert not system.send_goal(system.collect_action, goal).accepted
    focus = MoveFocus.Goal(target=Point(x=0.0, y=0.0, z=1.015), axis=Vector3(z=1.0))
    assert not system.send_goal(system.focus_action, focus).accepted
    for kind in ('CollectMeasurements', 'MoveFocus'):
        system.wait_for(lambda: f'rejected a {kind} goal: another motion goal is running' in
                        system.processes['controller'].output(), f'the {kind} rejection')
    system.wait_future(handle.cancel_goal_async(), 'cancel')
    result = system.wait_future(handle.get_result_async(), 'canceled campaign').result
    assert result.error_code == C.CANCELED, result.error_string
    assert 1 <= result.records < 7 and 'kept' in result.error_string
    system.wait_for(lambda: len([m for m in system.measurements
                                 if m.campaign_id == 'ctl-cancel']) >= result.records,
                    'the records made before the cancel')
    time.sleep(0.3)     # the behaviour under test: no record comes after the result
    assert len([m for m in system.measurements if m.campaign_id == 'ctl-cancel']) == \
        result.records


def test_stopped_mid_campaign_then_resumed_calibrates_like_an_uninterrupted_campaign(system):
    design = make_design(24, 'doptimal', (1015.0, 1215.0))
    goal = CollectMeasurements.Goal(campaign_id='ctl-resume',
                                    plane_z=list(design.plane_z * 1e-3),
                                    tilt=list(design.tilt), azimuth=list(design.azimuth))

    def records():
        return [m for m in system.measurements if m.campaign_id == 'ctl-resume']

    system.goal_under_way(system.collect_action, goal, 'campaign under way',
                          until=lambda fb: any(m.pose_index >= 8 for m in fb), timeout=120.0)
    # A crash mid-campaign: SIGKILL, no shutdown of any kind. DDS keeps the dead
    # participant's endpoints for its lease (20 s): the restarted controller's server is
    # told from the dead one by its GID and an answer (live_server).
    gone = live_server.server_gids(system.node, '/rps/collect_measurements')
    assert gone
    system.processes['controller'].kill()
    stored = json.loads((system.state_dir / 'campaigns' / 'ctl-resume.json').read_text())
    # What the stored campaign proves went out: every index below the last one reserved
    # (the next is reserved after a record is published) and every pose stored as recorded
    # (stored after its record is published). Wait until those records are here.
    published = set(range(stored['next_index'] - 1))

    def published_ones_here():
        got = records()
        return published <= {m.index for m in got} and sum(
            m.kind == Measurement.KIND_POSE for m in got) >= len(stored['recorded'])
    system.wait_for(published_ones_here, 'the records the stored campaign says went out')
    before = len(records())
    assert 2 <= before < 26
    # The index is stored before the record goes out, the pose after it: a crash between
    # the two leaves one index unused or one pose recorded but not stored.
    assert stored['next_index'] in (before, before + 1)
    assert len(stored['recorded']) in (before - 1, before - 2)
    _start_controller(system)
    why = live_server.wait_for_live_server(system.node, CollectMeasurements,
                                           '/rps/collect_measurements', gone, timeout=60.0)
    assert not why, why
    resume = CollectMeasurements.Goal(campaign_id='ctl-resume', resume=True)
    _, wrapped, _ = system.run_goal(system.collect_action, resume, timeout=300.0)
    result = wrapped.result
    assert result.error_code == C.SUCCESSFUL, result.error_string
    assert list(result.missing_poses) == [] and result.campaign_id == 'ctl-resume'
    assert result.touch_resolution == pytest.approx(0.5e-6)     # 0.5 mm/s x 1 ms
    system.wait_for(lambda: len(records()) >= before + result.records, 'the resumed records')
    msgs = sorted(records(), key=lambda m: m.index)
    indices = [m.index for m in msgs]
    assert len(set(indices)) == len(indices) and indices[-1] < len(indices) + 1
    data = measurements_from_msgs(msgs)

    def pose(z, tilt, azimuth):
        return round(z * 1e3, 6), round(tilt, 9), round(azimuth, 9)

    wanted = Counter(pose(*p) for p in zip(goal.plane_z, goal.tilt, goal.azimuth))
    got = Counter(pose(m.plane_z, m.commanded_tilt, m.commanded_azimuth) for m in msgs
                  if m.kind == Measurement.KIND_POSE)
    assert not wanted - got             # every designed pose recorded (one maybe twice)
    assert data.n_poses in (24, 25) and data.n_homes >= 3     # a new home on resuming
    assert all(m.touch_resolution == pytest.approx(0.5e-6) for m in msgs)
    fit = identify(data, IdentificationOptions())
    assert fit.success, fit.message
    worst = max(s.stats()['max'] for s in score_model(MACHINE.parameters, fit.parameters))
    assert worst < 0.5          # the accuracy class of an uninterrupted 24-pose campaign


def test_resuming_an_unknown_campaign_is_refused(system):
    goal = CollectMeasurements.Goal(campaign_id='no-such-campaign', resume=True)
    _, wrapped, _ = system.run_goal(system.collect_action, goal)
    assert wrapped.result.error_code == C.INVALID_GOAL
    assert "no stored campaign 'no-such-campaign'" in wrapped.result.error_string


def test_after_a_driver_restart_the_next_campaign_pose_is_measured(system):
    # The controller's first goals to the new driver: a discovery settle and a retry of a
    # goal whose response was lost, not a wait for move_timeout (120 s).
    system.stop_cleanly('driver')
    system.start('driver', machine_file=str(system.tmp_dir / 'machine.yaml'),
                 time_scale=TIME_SCALE)
    system.action_client(MoveActuators, '/rps/driver/move')    # the new driver is up
    goal = CollectMeasurements.Goal(campaign_id='ctl-restart', plane_z=[1.015],
                                    tilt=[math.radians(10.0)], azimuth=[0.5])
    _, wrapped, _ = system.run_goal(system.collect_action, goal, timeout=60.0)
    assert wrapped.result.error_code == C.SUCCESSFUL, wrapped.result.error_string
    assert wrapped.result.records == 2                          # home and the pose


def test_ctrl_c_mid_campaign_then_restart_restores_the_active_set_and_rollback_works(
        system, truth_applied):
    ids = _history(system)[0]
    goal = CollectMeasurements.Goal(campaign_id='ctl-stop', plane_z=[1.015] * 3,
                                    tilt=[math.radians(10.0)] * 3,
                                    azimuth=[math.radians(a) for a in (0.0, 120.0, 240.0)])
    system.goal_under_way(system.collect_action, goal, 'campaign under way')
    system.stop_cleanly('controller')
    system.parameters.clear()
    _start_controller(system)
    msg = system.wait_message(system.parameters, what='latched set after restart')
    assert msg.id == 'truth-1'
    np.testing.assert_allclose(np.array(msg.values), np.array(truth_applied.msg.values),
                               rtol=0, atol=1e-15)
    assert _history(system) == (ids, 'truth-1')
    replay = system.call(system.apply, ApplyParameters.Request(parameters=truth_applied.msg))
    assert not replay.accepted and 'refused (replayed)' in replay.error_string

    def rollback(set_id):
        return system.call(system.rollback, sign_rollback(RollbackParameters.Request(id=set_id),
                                                          system.key))

    answer = system.call(system.rollback, RollbackParameters.Request(id='nominal'))
    assert not answer.success and 'refused (unsigned)' in answer.error_string
    assert answer.active_id == 'truth-1'
    answer = rollback('no-such-set')
    assert not answer.success and "unknown id 'no-such-set'" in answer.error_string
    assert answer.active_id == 'truth-1'
    answer = rollback('nominal')
    assert answer.success and answer.active_id == 'nominal'
    system.wait_message(system.parameters, lambda m: m.id == 'nominal', 'latched nominal')
    assert _history(system) == (ids, 'nominal')
    system.wait_for(lambda: system.call(system.fk, ForwardKinematics.Request(
        legs=[0.8, 0.8, 0.8])).parameter_set_id == 'nominal', 'kinematics back on nominal')
    answer = rollback('truth-1')
    assert answer.success and answer.active_id == 'truth-1'


def test_unreachable_and_malformed_goals_are_refused_with_reasons(system):
    result, _ = _move_focus(system, axis=axis_from_tilt_azimuth(math.radians(30.0), 0.0))
    assert result.error_code == F.OUT_OF_RANGE and 'exceeds tilt_max' in result.error_string
    result, _ = _move_focus(system, target=(400.0, 0.0, 1100.0))
    assert result.error_code == F.OUT_OF_RANGE and 'beyond the travel' in result.error_string
    result, _ = _move_focus(system, target=(0.0, 0.0, 1400.0))
    assert result.error_code == F.OUT_OF_RANGE and 'stroke_max' in result.error_string
    result, _ = _move_focus(system, axis=(0.0, 0.5, 0.5))
    assert result.error_code == F.INVALID_GOAL and 'unit vector' in result.error_string
    for goal, text in (
            (CollectMeasurements.Goal(plane_z=[1.015], tilt=[0.1, 0.2], azimuth=[0.0]),
             'one each per pose'),
            (CollectMeasurements.Goal(plane_z=[1.015], tilt=[math.radians(40.0)],
                                      azimuth=[0.0]), 'tilt[0] = 40 deg is outside'),
            (CollectMeasurements.Goal(), 'no poses')):
        _, wrapped, _ = system.run_goal(system.collect_action, goal)
        assert wrapped.result.error_code == C.INVALID_GOAL
        assert text in wrapped.result.error_string


def test_an_unsafe_key_file_stops_the_controller_at_start(system, tmp_path):
    key = tmp_path / 'open.key'
    key.write_text(os.urandom(32).hex())
    key.chmod(0o644)
    process = system.start('controller', key='controller-bad-key',
                           state_dir=str(tmp_path / 'state'), key_file=str(key))
    system.wait_exit(process, 'the controller to refuse the key')
    assert process.popen.returncode == 1
    assert 'must be readable only by its owner (chmod 600' in process.output()
    process.stop()
