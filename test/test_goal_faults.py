"""Truthful results over DDS (issue 20, items 1 and 4): goals that used to end ABORTED with
the success code 0 and no reason.

* ``/rps/collect_measurements`` with ``plane_z = [1e308]`` (finite in m, inf in mm):
  INVALID_GOAL naming plane_z, and no campaign file;
* a stored campaign file that is invalid (``"planes": [Infinity]``) is refused by name on
  resume;
* ``/rps/driver/probe`` with ``feed_rate = 5e-324``: OUT_OF_RANGE naming feed_rate and the
  floor, before any motion (the legs stay where they were);
* a full disk (the controller's state directory on a tiny tmpfs, :mod:`tiny_disk`):
  collect, resume and qualify are refused with "cannot write FILE: No space left on
  device", no temporary file is left, auto_calibrate reports the disk (not "no Measurement
  records"), and the next goal after the space is freed works; a recording stops with the
  reason in the recorder's log, and the recorder serves on.
"""
import json
import time

from action_msgs.msg import GoalStatus
import node_harness
import pytest

import fault_scenarios as fs
from tiny_disk import tiny_disk
from rps_calib_msgs.action import AutoCalibrate, CollectMeasurements, MoveActuators, Probe
from rps_calib_msgs.action import Qualify
from rps_calib_msgs.msg import Measurement
from rps_calib_msgs.srv import StartRecording

from rps_calib.nodes.qos import RECORDS

C = CollectMeasurements.Result
NO_SPACE = 'No space left on device'


@pytest.fixture(scope='module')
def suite(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('goal_faults')
    with tiny_disk(tmp / 'state', size=1024 * 1024) as disk:
        with node_harness.Harness(tmp, offset=89, timeout=60.0) as h:
            h.disk = disk
            h.state = disk.path
            fs.start_suite(h, tmp)
            h.probe_action = h.action_client(Probe, '/rps/driver/probe')
            h.move_action = h.action_client(MoveActuators, '/rps/driver/move')
            h.qualify_action = h.action_client(Qualify, '/rps/qualify')
            yield h
            disk.free()


def _campaigns(h):
    folder = h.state / 'campaigns'
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else []


def test_a_plane_finite_in_metres_but_not_in_millimetres_is_refused(suite):
    goal = CollectMeasurements.Goal(campaign_id='huge', plane_z=[1e308], tilt=[0.1],
                                    azimuth=[0.0])
    _, wrapped, _ = suite.run_goal(suite.collect_action, goal)
    assert wrapped.status == GoalStatus.STATUS_ABORTED
    assert wrapped.result.error_code == C.INVALID_GOAL
    assert 'plane_z[0]' in wrapped.result.error_string
    assert 'huge.json' not in _campaigns(suite)


def test_an_invalid_stored_campaign_is_refused_by_name_on_resume(suite):
    folder = suite.state / 'campaigns'
    folder.mkdir(exist_ok=True)
    (folder / 'poisoned.json').write_text(
        '{"id": "poisoned", "planes": [Infinity], "tilt": [0.1], "azimuth": [0.0], '
        '"recorded": [], "next_index": 0}')
    goal = CollectMeasurements.Goal(campaign_id='poisoned', resume=True)
    _, wrapped, _ = suite.run_goal(suite.collect_action, goal)
    assert wrapped.result.error_code == C.INVALID_GOAL
    assert "stored campaign 'poisoned' cannot be resumed" in wrapped.result.error_string
    assert 'non-finite' in wrapped.result.error_string
    (folder / 'poisoned.json').unlink()


def test_a_probe_slower_than_the_floor_is_refused_before_any_motion(suite):
    _, before, _ = suite.run_goal(suite.move_action, MoveActuators.Goal())
    legs = list(before.result.legs)
    goal = Probe.Goal(legs=[s - 0.01 for s in legs] + legs, feed_rate=5e-324)
    _, wrapped, _ = suite.run_goal(suite.probe_action, goal)
    result = wrapped.result
    assert result.error_code == Probe.Result.OUT_OF_RANGE, result.error_string
    assert 'feed_rate' in result.error_string and 'encoder count' in result.error_string
    assert list(result.legs) == legs and not result.latched_legs


def test_a_full_disk_is_refused_by_name_and_the_next_goal_works(suite):
    h = suite
    (h.state / 'campaigns').mkdir(exist_ok=True)
    (h.state / 'campaigns' / 'stored.json').write_text(json.dumps(
        {'id': 'stored', 'planes': [1015.0], 'tilt': [0.1], 'azimuth': [0.0],
         'recorded': [], 'next_index': 0}))
    h.disk.fill()
    try:
        goal = fs._design(4)
        goal.campaign_id = 'full'
        _, wrapped, _ = h.run_goal(h.collect_action, goal)
        result = wrapped.result
        assert wrapped.status == GoalStatus.STATUS_ABORTED
        assert result.error_code == C.FAILED, result.error_string
        assert result.error_string.startswith('cannot write ') and NO_SPACE in \
            result.error_string and 'campaigns' in result.error_string
        _, wrapped, _ = h.run_goal(h.collect_action, CollectMeasurements.Goal(
            campaign_id='stored', resume=True), timeout=300.0)
        assert wrapped.result.error_code == C.FAILED, wrapped.result.error_string
        assert 'stored.json' in wrapped.result.error_string
        assert NO_SPACE in wrapped.result.error_string
        _, wrapped, _ = h.run_goal(h.qualify_action, Qualify.Goal(repeats=4), timeout=300.0)
        assert wrapped.result.error_code == Qualify.Result.FAILED
        assert 'qualification' in wrapped.result.error_string
        assert NO_SPACE in wrapped.result.error_string
        _, wrapped, _ = h.run_goal(h.auto_action, AutoCalibrate.Goal(target=1e-3),
                                   timeout=120.0)
        assert wrapped.result.error_code == AutoCalibrate.Result.COLLECT_FAILED
        assert NO_SPACE in wrapped.result.error_string, wrapped.result.error_string
        leftovers = [p.name for p in h.state.rglob('*') if p.name.endswith('.tmp')]
        assert leftovers == []
    finally:
        h.disk.free()
    _, wrapped, _ = h.run_goal(h.collect_action, goal, timeout=300.0)
    assert wrapped.result.error_code in (C.SUCCESSFUL, C.PARTIAL), wrapped.result.error_string
    stored = json.loads((h.state / 'campaigns' / 'full.json').read_text())
    assert len(stored['recorded']) == 4 - len(wrapped.result.failed_poses)


def test_a_full_disk_stops_a_recording_and_the_recorder_serves_on(suite, tmp_path):
    h = suite
    with tiny_disk(tmp_path / 'bags', size=256 * 1024) as disk, \
            h.running('recorder', output_dir=str(disk.path)) as recorder:
        publisher = h.node.create_publisher(Measurement, '/rps/measurements', RECORDS)
        start = h.client(StartRecording, '/rps/recorder/start')
        answer = h.call(start, StartRecording.Request(bag_name='b1',
                                                      topics=['/rps/measurements']))
        assert answer.success, answer.message
        h.wait_for(lambda: any(i.node_name == recorder.node_name for i in
                               h.node.get_subscriptions_info_by_topic('/rps/measurements')),
                   'the recorder subscribed')
        disk.fill()
        for i in range(100):
            publisher.publish(Measurement(campaign_id='full-disk', index=i))
            time.sleep(0.01)        # a publishing pace (100 records over 1 s), not a wait
        h.wait_for(lambda: 'cannot write' in recorder.output(), 'the recorder names the disk',
                   watch=False)
        assert NO_SPACE in recorder.output() and recorder.alive()
        disk.free()
        answer = h.call(start, StartRecording.Request(bag_name='b2',
                                                      topics=['/rps/measurements']))
        assert answer.success, answer.message
        h.node.destroy_publisher(publisher)
