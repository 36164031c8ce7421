"""A wait on a dead peer ends (issue 20, item 2), over DDS.

Each peer of each long-running action is SIGKILLed mid-goal (:mod:`fault_scenarios`) and the
goal must end within ``DETECTION_BOUND`` (40 s: Fast DDS drops a silent participant after
its 20 s lease) with a failure result that says so:

* ``/rps/auto_calibrate`` when the controller dies: COLLECT_FAILED, and the calibration
  node takes its next goal at once (before: a 600 s wait, goals rejected meanwhile);
* with a cancel right after the kill: CANCELED within ``compat.CANCEL_GRACE`` + 3 s;
* SIGTERM stops the calibration node within ``CALLBACK_GRACE`` + 5 s while its goal waits
  on a dead controller (before: it hung until SIGKILL);
* ``/rps/collect_measurements`` when the driver dies, and when the operator dies: FAILED
  ("driver unavailable ..."), resumable; ``/rps/qualify`` when the driver dies: FAILED.
"""
from action_msgs.msg import GoalStatus
import node_harness
import pytest

import fault_scenarios as fs
from rps_calib.nodes.common import CALLBACK_GRACE
from rps_calib.nodes.compat import CANCEL_GRACE
from rps_calib_msgs.action import AutoCalibrate, Calibrate, CollectMeasurements, Qualify

A = AutoCalibrate.Result
C = CollectMeasurements.Result


@pytest.fixture(scope='module')
def suite(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('dead_peers')
    with node_harness.Harness(tmp, offset=83, timeout=60.0) as h:
        fs.start_suite(h, tmp)
        yield h


def test_auto_calibrate_ends_when_the_controller_dies(suite):
    h = suite
    seen = fs.auto_while_killing_controller(h)
    assert seen.seconds < fs.DETECTION_BOUND, seen
    assert seen.status == GoalStatus.STATUS_ABORTED and seen.error_code == A.COLLECT_FAILED
    assert 'left the ROS graph' in seen.error_string, seen.error_string
    # The node is free again at once (one goal at a time was held by the dead wait).
    calibrate = h.action_client(Calibrate, '/rps/calibrate')
    handle = h.send_goal(calibrate, Calibrate.Goal(campaign_id='no-such-campaign'))
    assert handle.accepted
    fs.restart(h, 'controller')


def test_a_cancel_ends_the_goal_promptly_whatever_the_dead_peer_does(suite):
    h = suite
    seen = fs.auto_while_killing_controller(h, cancel=True)
    assert seen.seconds < CANCEL_GRACE + 3.0, seen
    assert fs.ended_canceled(seen), seen
    fs.restart(h, 'controller')


@pytest.mark.parametrize('peer', ['driver', 'operator_sim'])
def test_a_campaign_ends_when_a_machine_peer_dies(suite, peer):
    h = suite
    seen = fs.collect_while_killing(h, peer)
    assert seen.seconds < fs.DETECTION_BOUND, seen
    assert seen.status == GoalStatus.STATUS_ABORTED and seen.error_code == C.FAILED, seen
    assert 'driver unavailable' in seen.error_string and 'resume' in seen.error_string
    fs.restart(h, peer)


def test_a_qualification_ends_when_the_driver_dies(suite):
    h = suite
    seen = fs.qualify_while_killing(h, 'driver')
    assert seen.seconds < fs.DETECTION_BOUND, seen
    assert seen.status == GoalStatus.STATUS_ABORTED, seen
    assert seen.error_code == Qualify.Result.FAILED and 'left the ROS graph' in \
        seen.error_string, seen
    fs.restart(h, 'driver')


def test_sigterm_stops_the_calibration_node_waiting_on_a_dead_controller(suite):
    h = suite
    before = len(h.records)
    handle = h.send_goal(h.auto_action, AutoCalibrate.Goal(target=1e-6, pose_budget=14,
                                                           batch_size=2))
    assert handle.accepted
    h.wait_for(lambda: len(h.records) >= before + 2, 'records of the first batch', 120.0)
    h.processes['controller'].signal(9)
    calibration = h.processes['calibration']
    calibration.signal(15)
    code = h.wait_exit(calibration, 'calibration exit after SIGTERM', CALLBACK_GRACE + 5.0)
    assert code == 0, calibration.output()
