"""``/rps/auto_calibrate`` (rps_calib_msgs/action/AutoCalibrate) on the calibration node.

Thin plumbing around :func:`rps_calib.calibration.planning.sequential.calibrate_to_target`:
the goal becomes :class:`~rps_calib.calibration.planning.sequential.SequentialOptions`;
:class:`CampaignCollector`
measures the batches with the controller's ``/rps/collect_measurements`` as ONE campaign
``auto-<stamp>``: the first batch creates it, every later batch extends it (``resume`` with
the batch's poses; the controller keeps the homes of the previous batch, so each plane is
homed once, as in :class:`~rps_calib.calibration.planning.sequential.SimulatedCollector`), and it
returns the campaign's live records, in order, from the node's record store; the bag and
``/rps/calibrate`` on that campaign id see the same records. Feedback after every fit;
a cancel request is honoured between batches (every record is kept in the store, nothing is
applied); during a batch it is forwarded to the controller's campaign, and the goal ends
CANCELED within ``compat.CANCEL_GRACE`` whatever the controller does. With ``apply`` the
set goes to the controller only when the target is proven.
"""
import json
import math
import time

from rclpy.action import CancelResponse

from rps_calib.calibration.planning.sequential import (Collector, SequentialOptions,
                                                       calibrate_to_target)
from rps_calib.calibration.identification.estimate import IdentificationOptions
from rps_calib.model import bounds
from rps_calib.nodes.common import end_goal, serve_action
from rps_calib.nodes.compat import LockedActionClient, run_goal
from rps_calib.suite import names
from rps_calib.nodes.conversions import M_PER_MM, measurements_from_msgs, record_to_msg
from rps_calib_msgs.action import AutoCalibrate, CollectMeasurements
from rps_calib_msgs.msg import Measurement

ACTION = names.AUTO_CALIBRATE
COLLECT_ACTION = names.COLLECT_MEASUREMENTS
#: Poses of the start design (I-optimal on the goal's planes).
START_POSES = 12
#: Largest goal target, m, and most planes a goal may give (checked before any conversion,
#: so that the error quotes the goal's value in metres and stays short).
TARGET_MAX = 1.0
PLANES_MAX = 16
_R = AutoCalibrate.Result


#: Longest wait for the controller's /rps/collect_measurements to be discovered, s.
COLLECT_DISCOVERY_TIMEOUT = 10.0
#: Longest wait, after a batch's result, for its records on /rps/measurements, s (they are
#: published before the result, RELIABLE).
RECORDS_TIMEOUT = 30.0


class CollectError(Exception):
    """The controller's campaign failed, or the controller is gone."""


class CollectCanceled(Exception):
    """The goal was canceled during a batch (the controller's campaign canceled too)."""


def options_from_goal(goal, z_weight):
    """:class:`SequentialOptions` (mm) of a goal (SI); a ValueError names the bad field."""
    if not (math.isfinite(goal.target) and 0 < goal.target <= TARGET_MAX):
        raise ValueError(f'target: {goal.target:g} m, must be in (0, {TARGET_MAX:g}] m')
    if len(goal.planes) > PLANES_MAX:
        raise ValueError(f'planes: {len(goal.planes)} given, at most {PLANES_MAX}')
    for i, z in enumerate(goal.planes):
        if not (math.isfinite(z) and 0 < z <= bounds.LENGTH_MAX * M_PER_MM):
            raise ValueError(f'planes: planes[{i}] = {z:g} m, must be in (0, '
                             f'{bounds.LENGTH_MAX * M_PER_MM:g}] m')
    planes = tuple(round(float(z) / M_PER_MM, 6) for z in goal.planes) or (1015.0, 1215.0)
    confidence = float(goal.confidence) or 0.95
    return SequentialOptions(
        target=float(goal.target) / M_PER_MM, confidence=confidence, planes=planes,
        budget=int(goal.pose_budget) or 100, batch=int(goal.batch_size) or 5,
        start=START_POSES,
        identification=IdentificationOptions(predict_accuracy=False,
                                             z_weight=float(z_weight)))


class CampaignCollector(Collector):
    """Measures designs through ``/rps/collect_measurements``; records from the node's store."""

    def __init__(self, node, client, campaign, timeout, cancel_requested=None):
        self.node = node
        self.client = client
        self.campaign = campaign
        self.timeout = timeout
        self.cancel_requested = cancel_requested
        self.batches = 0
        self.poses = 0
        self.skipped = []

    def measure(self, design):
        """Measure ``design``: the campaign's first batch creates it, later batches extend it
        (``resume``); return every record of the campaign (MeasurementSet, mm).

        Raises :class:`CollectError` when the controller fails the batch, leaves the ROS
        graph or stops answering, and :class:`CollectCanceled` within
        ``compat.CANCEL_GRACE`` of a cancel (:func:`~rps_calib.nodes.compat.run_goal`).
        """
        if not self.client.discovery.wait(COLLECT_DISCOVERY_TIMEOUT):
            raise CollectError(f'{COLLECT_ACTION} not available (waited '
                               f'{COLLECT_DISCOVERY_TIMEOUT:g} s)')
        before = len(self.node.store.messages(self.campaign))
        # (The controller starts on the plane nearest the legs: one plane change a batch.)
        goal = CollectMeasurements.Goal(
            campaign_id=self.campaign, resume=self.batches > 0,
            plane_z=[float(z) * M_PER_MM for z in design.plane_z],
            tilt=[float(t) for t in design.tilt], azimuth=[float(a) for a in design.azimuth])
        outcome = run_goal(self.client, goal, self.timeout, COLLECT_ACTION, self.node.context,
                           self.cancel_requested, gone=CollectError)
        if not outcome.accepted:
            raise CollectError(f'{COLLECT_ACTION} rejected campaign {self.campaign}')
        result = outcome.result
        R = CollectMeasurements.Result
        if outcome.canceled:
            raise CollectCanceled(f'canceled during batch {self.batches} (the records made '
                                  f'are kept in campaign {self.campaign})')
        if result.error_code not in (R.SUCCESSFUL, R.PARTIAL):
            raise CollectError(f'campaign {self.campaign} batch {self.batches}: '
                               f'{result.error_string}')
        # The controller numbers the poses of the whole campaign; report the batch's.
        offset = self.poses
        self.skipped.extend((int(i) - offset, reason) for i, reason in
                            zip(result.failed_poses, result.failure_reasons))
        self.batches += 1
        self.poses += len(design.plane_z)
        deadline = time.monotonic() + min(self.timeout, RECORDS_TIMEOUT)
        expected = before + result.records
        while len(self.node.store.messages(self.campaign)) < expected:
            if time.monotonic() > deadline or not self.node.context.ok():
                raise CollectError(f'campaign {self.campaign}: {expected} records expected, '
                                   f'{len(self.node.store.messages(self.campaign))} received '
                                   f'on {names.MEASUREMENTS}')
            time.sleep(0.02)
        return measurements_from_msgs(self.node.store.messages(self.campaign),
                                      comments=[f'auto calibration {self.campaign}'])


def _fill(msg, report):
    """Copy a BatchReport's numbers into a feedback or result message (SI)."""
    planes = report.prediction.planes
    msg.planes = [p.plane_z * M_PER_MM for p in planes]
    msg.predicted_p50 = [p.p50 * M_PER_MM for p in planes]
    msg.predicted_p95 = [p.p95 * M_PER_MM for p in planes]
    msg.predicted_bound = [p.bound * M_PER_MM for p in planes]
    msg.rms_residual = report.rms_xy * M_PER_MM
    msg.poses = report.poses


class AutoCalibration:
    """The ``/rps/auto_calibrate`` action server of a :class:`CalibrationServer` node."""

    def __init__(self, node, new_set_id, parameter_record, collect_timeout=600.0):
        """``node``: the CalibrationServer; ``new_set_id(now_ns)`` and
        ``parameter_record(fit, set_id, source, now_ns, prediction)``: its set ids and
        records."""
        self.node = node
        self.new_set_id = new_set_id
        self.parameter_record = parameter_record
        self.collect_timeout = collect_timeout
        self.collect_client = LockedActionClient(node, CollectMeasurements, COLLECT_ACTION,
                                                 callback_group=node.group)
        self.server = serve_action(node, AutoCalibrate, ACTION, self.execute_callback,
                                   node.single_goal,
                                   goal_callback=self.goal_callback,
                                   cancel_callback=lambda _: CancelResponse.ACCEPT,
                                   callback_group=node.group)

    def goal_callback(self, goal):
        """One goal at a time (shared with /rps/calibrate)."""
        return self.node.single_goal.accept('rejected an auto-calibration goal: a calibration '
                                            'is running; one goal at a time')

    def execute_callback(self, goal_handle):
        """Run the loop; the result says whether the target was proven."""
        result = AutoCalibrate.Result()
        self._execute(goal_handle, result)      # an exception: serve_action's failure result
        if not self.node.context.ok():
            return result
        end_goal(goal_handle, result.error_code, _R.SUCCESS, _R.CANCELED)
        self.node.get_logger().info(f'auto calibration done: {result.error_code} '
                                    f'{result.error_string}')
        return result

    def _execute(self, goal_handle, result):
        goal = goal_handle.request
        try:
            # Like /rps/calibrate: the controller's qualification, when there is one, sets
            # the z weight (the noise is still estimated from the fit: a qualification of a
            # few repeats is not a known noise).
            q = self.node.qualification
            options = options_from_goal(goal, self.node.z_weight if q is None else q.z_weight)
        except ValueError as exc:
            result.error_code, result.error_string = _R.INVALID_GOAL, str(exc)
            return
        now = self.node.get_clock().now().nanoseconds
        set_id = self.new_set_id(now)
        campaign = set_id.replace('calibration-', 'auto-')
        result.campaign_id = campaign

        def should_stop():
            return goal_handle.is_cancel_requested or not self.node.context.ok()

        def progress(report):
            feedback = AutoCalibrate.Feedback(batch=report.batch, proven=report.proven)
            _fill(feedback, report)
            goal_handle.publish_feedback(feedback)

        collector = CampaignCollector(self.node, self.collect_client, campaign,
                                      self.collect_timeout, should_stop)
        try:
            outcome = calibrate_to_target(collector, options, progress, should_stop,
                                          geometry=self.node.geometry, limits=self.node.limits)
        except CollectError as exc:
            result.error_code, result.error_string = _R.COLLECT_FAILED, str(exc)
            return
        except CollectCanceled as exc:
            # Canceled mid-batch: the controller's campaign keeps every record made.
            records = self.node.store.messages(campaign)
            result.records = len(records)
            result.poses = sum(1 for m in records if m.kind == Measurement.KIND_POSE)
            result.report_json = json.dumps({'units': 'mm', 'campaign_id': campaign,
                                             'collected_batches': collector.batches,
                                             'status': 'cancelled'})
            result.error_code, result.error_string = _R.CANCELED, str(exc)
            return
        except ValueError as exc:
            result.error_code, result.error_string = _R.FAILED, str(exc)
            return
        report = outcome.to_dict()
        fit = report.pop('fit', None)
        if fit is not None:
            # The last fit's headline figures (its parameters are in ``parameters``).
            report['fit'] = {
                'status': fit['status'], 'iterations': fit['iterations'],
                'condition_number': fit['identifiability']['condition_number'],
                'rank': fit['identifiability']['rank'],
                'unidentifiable': [d['expression']
                                   for d in fit['identifiability']['unidentifiable']],
                'rejected': [d['label'] for d in fit['rejected']]}
        if outcome.batches:
            _fill(result, outcome.batches[-1])
        if outcome.records is not None:
            # Every record measured (after a cancel, more than the last fit used).
            result.poses, result.records = int(outcome.records.n_poses), len(outcome.records)
        result.proven = outcome.proven
        record = None
        if outcome.fit is not None:
            source = f'auto calibration, campaign {campaign} ({collector.batches} batches)'
            # Its predicted_max_error is the accuracy proven: the largest bound at the
            # goal's confidence (AccuracyPrediction.worst; p95 by default).
            record = self.parameter_record(outcome.fit, set_id, source, now,
                                           outcome.prediction)
            result.parameters = record_to_msg(record)
        result.report_json = json.dumps({'units': 'mm', 'campaign_id': campaign,
                                         'collected_batches': collector.batches, **report})
        codes = {'proven': _R.SUCCESS, 'budget': _R.NOT_PROVEN, 'cancelled': _R.CANCELED}
        result.error_code = codes.get(outcome.status, _R.FAILED)
        result.error_string = '' if outcome.proven else outcome.message
        if not (outcome.proven and goal.apply):
            return
        if should_stop():
            result.error_code, result.error_string = _R.CANCELED, 'canceled before apply'
            return
        accepted, reason = self.node._apply(record)
        if not accepted:
            result.error_code, result.error_string = _R.APPLY_REFUSED, reason

    def destroy(self):
        """Destroy the action server and client."""
        self.server.destroy()
        self.collect_client.destroy()
