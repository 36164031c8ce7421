"""``/rps/auto_calibrate`` over DDS: driver, kinematics, controller and calibration processes.

One small random machine campaign on a private domain (test/node_harness.py): a goal whose
target cannot be proven within a pose budget of 14 (start design of 12, one batch of 2)
ends NOT_PROVEN with feedback per batch and changes nothing active, its batches one
campaign (each plane homed once) that ``/rps/calibrate`` fits by its id; a goal cancelled
after its first batch keeps every record in the controller's campaign and applies nothing;
a goal with a loose target and ``apply`` is proven on the start design and its set becomes
the controller's.
"""
import json

from action_msgs.msg import GoalStatus
import node_harness
import pytest

from rps_calib import handoff
from rps_calib.io.machine_file import random_machine
from rps_calib.nodes.auto_calibration import options_from_goal
from rps_calib_msgs.action import AutoCalibrate, Calibrate
from rps_calib_msgs.srv import GetParameterHistory

TIME_SCALE = 50.0
MACHINE = random_machine(31)
R = AutoCalibrate.Result


def test_goal_becomes_options_in_millimetres():
    options = options_from_goal(AutoCalibrate.Goal(target=1.5e-4), 10.0)
    assert options.target == pytest.approx(0.15) and options.planes == (1015.0, 1215.0)
    assert (options.confidence, options.budget, options.batch) == (0.95, 100, 5)
    options = options_from_goal(AutoCalibrate.Goal(target=1e-4, planes=[1.015], confidence=0.9,
                                                   pose_budget=40, batch_size=4), 10.0)
    assert options.planes == (1015.0,) and (options.budget, options.batch) == (40, 4)
    for goal, field in ((AutoCalibrate.Goal(target=float('nan')), 'target'),
                        (AutoCalibrate.Goal(target=1e-4, confidence=0.3), 'confidence'),
                        (AutoCalibrate.Goal(target=1e-4, pose_budget=5), 'budget'),
                        (AutoCalibrate.Goal(target=1e-4, batch_size=99), 'batch')):
        with pytest.raises(ValueError, match=field):
            options_from_goal(goal, 10.0)


def _campaign_file(tmp_path, campaign_id):
    return json.loads((tmp_path / 'state' / 'campaigns' / f'{campaign_id}.json').read_text())


def _history(h):
    response = h.call(h.history, GetParameterHistory.Request())
    return list(response.ids), response.active_id


def test_auto_calibrate_batches_and_applies_only_when_proven(tmp_path):
    MACHINE.to_yaml(tmp_path / 'machine.yaml')
    key_file = handoff.ensure_key(tmp_path / 'keys' / 'handoff.key')
    with node_harness.Harness(tmp_path, offset=47, timeout=60.0) as h:
        h.start('driver', machine_file=str(tmp_path / 'machine.yaml'), time_scale=TIME_SCALE)
        h.start('operator_sim', machine_file=str(tmp_path / 'machine.yaml'))
        h.start('kinematics')
        h.start('controller', state_dir=str(tmp_path / 'state'), key_file=str(key_file))
        h.start('calibration', key_file=str(key_file))
        h.history = h.client(GetParameterHistory, '/rps/controller/history')
        action = h.action_client(AutoCalibrate, '/rps/auto_calibrate')
        calibrate = h.action_client(Calibrate, '/rps/calibrate')

        bad = AutoCalibrate.Goal(target=-1.0)
        _, wrapped, _ = h.run_goal(action, bad)
        assert wrapped.result.error_code == R.INVALID_GOAL
        assert 'target' in wrapped.result.error_string

        goal = AutoCalibrate.Goal(target=1e-6, pose_budget=14, batch_size=2, apply=True)
        _, wrapped, feedback = h.run_goal(action, goal, timeout=400.0)
        result = wrapped.result
        assert result.error_code == R.NOT_PROVEN, result.error_string
        assert wrapped.status == GoalStatus.STATUS_ABORTED and not result.proven
        # A batch's feedback, sent before the result, can arrive after it (another topic).
        h.wait_for(lambda: len(feedback) >= 2, 'the feedback of both batches')
        assert [f.poses for f in feedback] == [12, 14]
        assert [f.batch for f in feedback] == [0, 1]
        assert all(len(f.predicted_p95) == 2 and min(f.predicted_p95) > 1e-6 for f in feedback)
        # One campaign, extended by the batch: each plane homed once (2 home records).
        assert result.poses == 14 and result.records == 14 + 2
        assert 'NOT proven' in result.error_string
        report = json.loads(result.report_json)
        assert report['campaign_id'] == result.campaign_id
        assert report['collected_batches'] == 2
        stored = _campaign_file(tmp_path, result.campaign_id)
        assert stored['recorded'] == list(range(14)) and stored['next_index'] == 16
        assert _history(h) == (['nominal'], 'nominal')
        # /rps/calibrate on that campaign id sees the same records.
        _, wrapped, _ = h.run_goal(calibrate, Calibrate.Goal(campaign_id=result.campaign_id),
                                   timeout=120.0)
        assert wrapped.result.error_code == Calibrate.Result.SUCCESS
        assert json.loads(wrapped.result.report_json)['records'] == 16

        # Cancel between batches: every record kept, nothing applied.
        goal = AutoCalibrate.Goal(target=1e-6, pose_budget=40, batch_size=2, apply=True)
        handle, feedback = h.goal_under_way(action, goal, 'first auto-calibration batch',
                                            until=len, timeout=400.0)
        cancel = h.wait_future(handle.cancel_goal_async(), 'cancel response')
        assert cancel.goals_canceling
        wrapped = h.wait_future(handle.get_result_async(), 'canceled result', timeout=400.0)
        result = wrapped.result
        assert result.error_code == R.CANCELED and wrapped.status == GoalStatus.STATUS_CANCELED
        # (Honoured at once: during the second batch the controller's campaign is canceled.)
        assert not result.proven and 12 <= result.poses <= 14 and len(feedback) <= 2
        stored = _campaign_file(tmp_path, result.campaign_id)
        assert len(stored['recorded']) == result.poses
        assert set(range(12)) <= set(stored['recorded']) <= set(range(14))
        assert stored['next_index'] == result.records == result.poses + 2
        assert _history(h) == (['nominal'], 'nominal')

        goal = AutoCalibrate.Goal(target=5e-3, apply=True)
        _, wrapped, feedback = h.run_goal(action, goal, timeout=400.0)
        result = wrapped.result
        assert result.error_code == R.SUCCESS, result.error_string
        assert wrapped.status == GoalStatus.STATUS_SUCCEEDED and result.proven
        h.wait_for(lambda: feedback, 'the batch feedback')
        assert len(feedback) == 1 and feedback[0].proven and result.poses == 12
        assert max(result.predicted_bound) <= 5e-3
        assert _history(h)[1] == result.parameters.id
