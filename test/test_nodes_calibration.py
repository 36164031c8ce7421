"""The ``calibration`` node: goal -> library translation, and the action server over DDS.

Unit tests call the node module's plain functions (no DDS). The DDS tests start the real
``calibration`` executable on a private domain (test/node_harness.py) and talk to it from
this process; the whole-system tests (driver, kinematics, controller) are in
test_calibration_system.py.
"""
import json
import math
import subprocess
import time

from action_msgs.msg import GoalStatus
import node_harness
import numpy as np
import pytest
from rclpy.duration import Duration

from rps_calib import handoff
from rps_calib.io.bag import BagWriter, DEFAULT, measurement_messages, read_measurements
from rps_calib.io.bag.campaign import MEASUREMENT_TOPIC, MEASUREMENT_TYPE
from rps_calib.io.bag.codec import encode
from rps_calib.calibration.planning.design import random_design
from rps_calib.calibration.accuracy.evaluation import score_model
from rps_calib.calibration.identification.estimate import identify, IdentificationOptions
from rps_calib.calibration.campaign.noise import NoiseModel
from rps_calib.calibration.accuracy.prediction import Posterior, predict_max_error
from rps_calib.nodes import calibration_server as cs
from rps_calib.nodes.conversions import (measurement_to_msg, record_to_msg, sign_msg,
                                         vector_from_si, verify_msg)
from rps_calib.nodes.qos import RECORDS
from rps_calib.handoff.parameter_store import validate_record
from rps_calib.model.geometry import Geometry
from rps_calib.model.parameters import PARAM_NAMES, ParameterSet
from rps_calib.calibration.campaign.simulation import simulate_campaign
from rps_calib_msgs.action import Calibrate
from rps_calib_msgs.msg import Measurement

R = Calibrate.Result
TIMEOUT = 30.0


def _campaign(seed=3, poses=30, planes=(1015.0, 1215.0)):
    rng = np.random.default_rng(seed)
    truth = ParameterSet.random(rng)
    design = random_design(poses, planes=planes, rng=rng)
    return truth, simulate_campaign(truth, design, NoiseModel('gauss', 0.05), rng=rng)


def _messages(records, campaign_id):
    return [measurement_to_msg(campaign_id, i, records.kind[i], records.plane_z[i],
                               records.legs[i], records.table_xy[i])
            for i in range(len(records))]


def _goal(**fields):
    goal = Calibrate.Goal()
    for name, value in fields.items():
        setattr(goal, name, value)
    return goal


# ------------------------------------------------------------------------------------------
# Goal -> library translation (no DDS)
# ------------------------------------------------------------------------------------------
def test_options_follow_the_goal_and_the_node_defaults():
    options = cs.options_from_goal(_goal(), default_max_iterations=40, z_weight=7.0)
    assert (options.robust, options.parameters, options.max_iterations, options.z_weight) == \
        (False, None, 40, 7.0)
    options = cs.options_from_goal(_goal(robust=True, parameter_subset=['zf', 'xf'],
                                         max_iterations=5), 40, 10.0)
    assert options.robust and options.max_iterations == 5
    assert options.parameters == ('xf', 'zf')


@pytest.mark.parametrize('fields, text', [
    ({'parameter_subset': ['d1x', 'bogus']}, "parameter_subset: unknown names ['bogus']"),
    ({'parameter_subset': ['xf', 'xf']}, "parameter_subset: ['xf'] given more than once"),
    ({'max_iterations': cs.MAX_ITERATIONS + 1}, 'max_iterations: 10001, at most 10000'),
])
def test_bad_options_are_invalid_goals_naming_the_field(fields, text):
    with pytest.raises(cs.GoalError, match=text.replace('[', r'\[').replace(']', r'\]')) as err:
        cs.options_from_goal(_goal(**fields), 100, 10.0)
    assert err.value.code == R.INVALID_GOAL


def test_store_keeps_campaigns_in_arrival_order_and_records_by_index():
    _, campaign = _campaign(poses=4, planes=(1015.0,))
    a = _messages(campaign.measurements, 'a')
    b = _messages(campaign.measurements, 'b')
    store = cs.LiveRecords()
    for msg in [b[0], a[2], a[0], b[1], a[1], a[3], a[4]]:
        store.add(msg)
    store.add(a[1])  # re-sent: replaces, does not duplicate
    assert store.campaign_ids() == ['b', 'a']
    assert len(store) == 7
    assert [(m.campaign_id, m.index) for m in store.messages('a')] == \
        [('a', i) for i in range(5)]
    assert [(m.campaign_id, m.index) for m in store.messages()] == \
        [('b', 0), ('b', 1)] + [('a', i) for i in range(5)]
    assert store.messages('c') == []


def test_live_records_become_the_same_measurement_set_as_the_bag(tmp_path):
    _, campaign = _campaign()
    records = campaign.measurements
    store = cs.LiveRecords()
    for msg in reversed(_messages(records, 'c7')):
        store.add(msg)
    live = cs.records_from_goal(_goal(campaign_id='c7'), store)
    bag = tmp_path / 'bag'
    with BagWriter(bag) as writer:
        writer.add_topic(MEASUREMENT_TOPIC, MEASUREMENT_TYPE, [DEFAULT])
        for i, message in enumerate(measurement_messages(records, 'c7')):
            writer.write(MEASUREMENT_TOPIC, encode(MEASUREMENT_TYPE, message), 1 + i)
    bagged = cs.records_from_goal(_goal(bag_path=str(bag), campaign_id='c7'), store)
    assert np.array_equal(live.legs, bagged.legs)
    assert np.array_equal(live.table_xy, bagged.table_xy)
    assert list(live.kind) == list(bagged.kind) == list(records.kind)
    assert np.allclose(live.legs, records.legs, rtol=0, atol=1e-9)  # mm, through metres
    assert live.labels[:2] == ('c7:0', 'c7:1')


def test_missing_records_are_no_data_and_bad_paths_invalid(tmp_path, sample_bag):
    store = cs.LiveRecords()
    with pytest.raises(cs.GoalError, match='no live record received') as err:
        cs.records_from_goal(_goal(), store)
    assert err.value.code == R.NO_DATA
    _, campaign = _campaign(poses=3, planes=(1015.0,))
    msgs = _messages(campaign.measurements, 'x')
    store.add(msgs[0])
    with pytest.raises(cs.GoalError, match=r"campaign 'y' .*campaigns: \['x'\]") as err:
        cs.records_from_goal(_goal(campaign_id='y'), store)
    assert err.value.code == R.NO_DATA
    with pytest.raises(cs.GoalError, match='none of them a pose record') as err:
        cs.records_from_goal(_goal(campaign_id='x'), store)
    assert err.value.code == R.NO_DATA
    with pytest.raises(cs.GoalError, match='is not a bag directory') as err:
        cs.records_from_goal(_goal(bag_path=str(tmp_path)), store)
    assert err.value.code == R.INVALID_GOAL
    with pytest.raises(cs.GoalError, match="of campaign 'nope'") as err:
        cs.records_from_goal(_goal(bag_path=str(sample_bag), campaign_id='nope'), store)
    assert err.value.code == R.NO_DATA


def test_result_carries_the_fit_in_si_units_and_passes_the_controller_rules():
    truth, campaign = _campaign()
    fit = identify(campaign.measurements, IdentificationOptions())
    prediction = cs.predict_fit(fit, campaign.measurements, z_weight=10.0, geometry=Geometry())
    record = cs.parameter_record(fit, cs.new_set_id(1_767_225_600_000_000_000), 'test', 5,
                                 prediction)
    result = cs.fill_result(Calibrate.Result(), fit, record, prediction)
    assert result.error_code == R.SUCCESS and result.error_string == ''
    assert record.id.startswith('calibration-20260101T000000Z-')
    assert validate_record(record).ok, validate_record(record).reasons
    values = dict(zip(result.parameters.names, result.parameters.values))
    for name in PARAM_NAMES:
        scale = 1.0 if name in ('a1', 'a2', 'a3') else 1e-3
        assert values[name] == pytest.approx(fit.parameters.vector[PARAM_NAMES.index(name)]
                                             * scale, rel=1e-12, abs=1e-15)
    assert result.rms_residual == pytest.approx(fit.rms_xy * 1e-3)
    assert result.max_residual == pytest.approx(fit.max_xy * 1e-3)
    assert result.iterations == fit.iterations
    assert result.unidentifiable == [d['expression'] for d in fit.unidentifiable]
    assert 'd1x + d2x + d3x' in result.unidentifiable
    # The predicted p50/p95 of calibration/accuracy/prediction.py, per plane, in m: the
    # same numbers as identify()'s own prediction (what `rps-calib calibrate` prints).
    expected = predict_max_error(Posterior.from_fit(fit, campaign.measurements))
    assert [v for p in fit.predicted.planes for v in (p.p50, p.p95)] == pytest.approx(
        [v for p in expected.planes for v in (p.p50, p.p95)])
    assert list(result.planes) == pytest.approx([1.015, 1.215])
    assert list(result.predicted_p50) == pytest.approx([p.p50 * 1e-3 for p in expected.planes])
    assert list(result.predicted_p95) == pytest.approx([p.p95 * 1e-3 for p in expected.planes])
    assert all(0 < a < b < 3e-4 for a, b in zip(result.predicted_p50, result.predicted_p95))
    assert record.predicted_max_error == pytest.approx(max(result.predicted_p95) * 1e3)
    assert record.predicted_max_error == pytest.approx(fit.predicted.worst)
    assert record.summary['predicted_p95'] == pytest.approx(list(result.predicted_p95))
    report = json.loads(result.report_json)
    assert report['id'] == record.id
    assert report['residuals']['rms_xy'] == pytest.approx(result.rms_residual)
    assert report['parameters'] == pytest.approx(values)
    assert report['prediction']['planes'][1]['plane_z'] == pytest.approx(1.215)
    assert report['prediction']['planes'][1]['p95'] == pytest.approx(result.predicted_p95[1])
    # The identified model really is the machine (the score is independent of the fit).
    assert max(s.stats()['max'] for s in score_model(truth, fit.parameters)) < 0.2


def test_capped_and_cancelled_fits_are_not_successes():
    _, campaign = _campaign()
    capped = identify(campaign.measurements, IdentificationOptions(max_iterations=1))
    record = cs.parameter_record(capped, 'calibration-x', 'test', 0)
    result = cs.fill_result(Calibrate.Result(), capped, record)
    assert result.error_code == R.FAILED and 'max_iterations = 1' in result.error_string
    cancelled = identify(campaign.measurements, callback=lambda *a: False)
    result = cs.fill_result(Calibrate.Result(), cancelled, record)
    assert result.error_code == R.CANCELED


def test_help_needs_no_ros(capsys):
    assert cs.main(['--help']) == 0
    assert '/rps/calibrate' in capsys.readouterr().out


# ------------------------------------------------------------------------------------------
# The node over DDS (calibration node alone; apply goes to a controller that is not there)
# ------------------------------------------------------------------------------------------
@pytest.fixture(scope='module')
def calibration(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('calibration')
    key = handoff.ensure_key(tmp / 'handoff.key')
    with node_harness.Harness(tmp, offset=41, timeout=TIMEOUT) as harness:
        harness.key = key
        _start_calibration(harness)
        yield harness


def _start_calibration(harness):
    harness.start('calibration', key_file=str(harness.key), iteration_pause=0.2,
                  apply_timeout=1.0)
    harness.client_ = harness.action_client(Calibrate, '/rps/calibrate')


def test_bag_goal_streams_feedback_and_beats_nominal(calibration, sample_bag, sample_truth):
    handle, wrapped, feedback = calibration.run_goal(
        calibration.client_, _goal(bag_path=str(sample_bag)))
    result = wrapped.result
    assert result.error_code == R.SUCCESS, result.error_string
    # The last feedback, sent before the result, can arrive after it (another topic).
    calibration.wait_for(lambda: len(feedback) >= result.iterations, 'the feedback of every '
                         'iteration')
    assert [f.iteration for f in feedback] == list(range(1, result.iterations + 1))
    assert all(f.rms_residual >= 0 and f.cost >= 0 for f in feedback)
    assert feedback[-1].rms_residual == pytest.approx(result.rms_residual, rel=1e-9)
    assert feedback[-1].cost < feedback[0].cost / 10
    expected = identify(read_measurements(sample_bag), IdentificationOptions())
    assert result.rms_residual == pytest.approx(expected.rms_xy * 1e-3, rel=1e-9)
    assert list(result.parameters.names) == list(PARAM_NAMES)
    model = ParameterSet(vector_from_si(result.parameters.values))
    assert np.allclose(np.asarray(model.vector), np.asarray(expected.parameters.vector),
                       atol=1e-9)
    truth = sample_truth
    nominal = score_model(truth, ParameterSet.nominal())[0].stats()['max']
    assert score_model(truth, model)[0].stats()['max'] < nominal / 5


def test_live_campaign_records_are_calibrated(calibration):
    _, campaign = _campaign(seed=9, poses=20, planes=(1015.0,))
    publisher = calibration.node.create_publisher(Measurement, MEASUREMENT_TOPIC, RECORDS)
    calibration.wait_for(lambda: publisher.get_subscription_count() > 0, 'subscriber')
    for msg in _messages(campaign.measurements, 'live-1'):
        publisher.publish(msg)
    assert publisher.wait_for_all_acked(Duration(seconds=TIMEOUT))

    def held():  # Acked records may still wait in the server's queue: ask it what it holds.
        _, wrapped, _ = calibration.run_goal(calibration.client_, _goal(
            campaign_id='live-1', parameter_subset=['xf'], max_iterations=1))
        return (wrapped.result.report_json and
                json.loads(wrapped.result.report_json)['records'] == len(campaign.measurements))

    calibration.wait_for(held, 'the server holds every record')
    _, wrapped, feedback = calibration.run_goal(
        calibration.client_, _goal(campaign_id='live-1', parameter_subset=['xf', 'yf', 'zf']))
    result = wrapped.result
    assert result.error_code == R.SUCCESS, result.error_string
    assert feedback
    report = json.loads(result.report_json)
    assert report['records'] == len(campaign.measurements)
    assert report['fitted'] == ['xf', 'yf', 'zf']
    values = dict(zip(result.parameters.names, result.parameters.values))
    assert values['d1x'] == 0.0 and values['xf'] != 0.0


def test_invalid_goal_is_aborted_with_the_reason(calibration, sample_bag):
    _, wrapped, feedback = calibration.run_goal(
        calibration.client_, _goal(bag_path=str(sample_bag), parameter_subset=['nope']))
    assert wrapped.result.error_code == R.INVALID_GOAL
    assert "unknown names ['nope']" in wrapped.result.error_string
    assert feedback == []
    _, wrapped, _ = calibration.run_goal(calibration.client_, _goal(campaign_id='ghost'))
    assert wrapped.result.error_code == R.NO_DATA
    assert "campaign 'ghost'" in wrapped.result.error_string


def test_second_concurrent_goal_is_rejected_and_cancel_is_honoured(calibration, sample_bag):
    first, feedback = calibration.goal_under_way(calibration.client_,
                                                 _goal(bag_path=str(sample_bag)), 'first feedback')
    second = calibration.send_goal(calibration.client_, _goal(bag_path=str(sample_bag)))
    assert not second.accepted
    calibration.wait_for(lambda: 'another calibration is running' in
                         calibration.processes['calibration'].output(), 'rejection logged')
    calibration.wait_future(first.cancel_goal_async(), 'cancel response')
    wrapped = calibration.wait_future(first.get_result_async(), 'cancelled result')
    assert wrapped.result.error_code == R.CANCELED
    assert wrapped.status == GoalStatus.STATUS_CANCELED
    stopped_at = len(feedback)
    assert stopped_at < 8
    # The server is free again.
    _, wrapped, _ = calibration.run_goal(calibration.client_,
                                         _goal(bag_path=str(sample_bag), max_iterations=1))
    assert wrapped.result.error_code == R.FAILED


def test_apply_without_a_controller_is_refused_with_the_reason(calibration, sample_bag):
    started = time.monotonic()
    _, wrapped, _ = calibration.run_goal(calibration.client_,
                                         _goal(bag_path=str(sample_bag), apply=True))
    result = wrapped.result
    assert result.error_code == R.APPLY_REFUSED
    assert result.error_string == ('not applied: /rps/controller/apply_parameters not '
                                   'available within 1 s')
    assert result.parameters.id.startswith('calibration-')
    assert time.monotonic() - started < 15
    assert len(result.predicted_p95) == 2 and all(map(math.isfinite, result.predicted_p95))
    # The node's figures are the library's (what `rps-calib calibrate` prints for the bag).
    offline = identify(read_measurements(str(sample_bag))).predicted
    assert list(result.predicted_p95) == pytest.approx([p.p95 * 1e-3 for p in offline.planes])
    assert result.parameters.predicted_max_error == pytest.approx(offline.worst * 1e-3)


def test_signed_parameters_verify_with_the_shared_key(tmp_path):
    key = handoff.load_key(handoff.ensure_key(tmp_path / 'k'))
    _, campaign = _campaign(poses=20)
    fit = identify(campaign.measurements)
    record = cs.parameter_record(fit, 'calibration-1', 'test', 1)
    msg = sign_msg(record_to_msg(record), key)
    assert verify_msg(msg, key).ok
    msg.values[0] += 1e-9
    assert verify_msg(msg, key).code == 'bad_signature'


def test_too_few_records_are_not_identifiable(calibration, tmp_path):
    _, campaign = _campaign(poses=3, planes=(1015.0,))
    bag = tmp_path / 'few'
    with BagWriter(bag) as writer:
        writer.add_topic(MEASUREMENT_TOPIC, MEASUREMENT_TYPE, [DEFAULT])
        for i, message in enumerate(measurement_messages(campaign.measurements, 'few')):
            writer.write(MEASUREMENT_TOPIC, encode(MEASUREMENT_TYPE, message), 1 + i)
    _, wrapped, feedback = calibration.run_goal(calibration.client_, _goal(bag_path=str(bag)))
    assert wrapped.result.error_code == R.NOT_IDENTIFIABLE
    assert 'measure at least' in wrapped.result.error_string
    assert feedback == []


@pytest.mark.parametrize('params, text', [
    (['-p', 'default_max_iterations:=0'], 'default_max_iterations out of range. Min: 1'),
    (['-p', 'z_weight:=fast'], 'parameter z_weight'),
    (['-p', 'stroke_min:=1000.0', '-p', 'stroke_max:=900.0'],
     'stroke_min (1000.0 mm) must be smaller than stroke_max (900.0 mm)'),
    ('unsafe key', 'lets others read it'),
])
def test_bad_parameters_stop_the_node_at_start(calibration, tmp_path, params, text):
    if params == 'unsafe key':
        key = tmp_path / 'key'
        key.write_text('00' * 32)
        key.chmod(0o644)
        params = ['-p', f'key_file:={key}']
    done = subprocess.run([str(node_harness.executable('calibration')), '--ros-args', *params],
                          env=calibration.env, capture_output=True, text=True, timeout=TIMEOUT)
    assert done.returncode == 1
    assert text in done.stderr


def test_ctrl_c_mid_goal_stops_the_node_cleanly(calibration, sample_bag):
    calibration.goal_under_way(calibration.client_, _goal(bag_path=str(sample_bag)),
                               'the fit under way')
    assert 'shutting down; the goal ended' in calibration.stop_cleanly('calibration')
    _start_calibration(calibration)     # the module's node again, for the tests after this
