"""The controller's quality actions: ``/rps/qualify`` and ``/rps/acceptance_test``.

Thin plumbing over :func:`rps_calib.calibration.quality.qualification.run_qualification` and
:func:`rps_calib.calibration.quality.acceptance.run_acceptance`, on the controller's machine
interface over DDS (the driver's move / probe and the operator's alignment, as the
campaign uses them) and its active parameter set.

* ``/rps/qualify`` (Qualify): repeat one pose; the result is the qualified noise with
  confidence intervals. The qualification (with its records, the file of ``rps-calib
  qualify --out``) is written to ``state_dir/qualification.json`` and published, latched,
  on ``/rps/qualification`` (std_msgs/String, JSON in mm; with the hand-off key signed
  for the purpose ``qualification``, :func:`rps_calib.handoff.sign_document`, as the
  calibration server adopts only such): ``/rps/calibrate`` weighs with it and records its
  id; a restarted controller publishes the stored one again (signed anew).
* ``/rps/acceptance_test`` (AcceptanceTest): needs a qualification; AP, RP and u(AP) per
  pose and plane, the verdict and in words what it proves; with the driver's ground truth
  (``/rps/driver/true_focus``, simulation only) also the true AP, RP.

Both: the controller's single-goal policy (a goal while another motion goal runs is
rejected), feedback per repeat / cycle, cancel between driver motions, bad goals end
``INVALID_GOAL`` naming the field and its limit with nothing moved or stored; so does a
pose the active set cannot reach (the home or the pose's legs outside the stroke, the tilt
beyond ``tilt_max``, the model table beyond the travel less the pre-position), judged with
the predicted home before anything moves.
"""
import json
import math
import os
import threading

import numpy as np
from geometry_msgs.msg import PointStamped
from rclpy.time import Time
from std_msgs.msg import String

from rps_calib import handoff
from rps_calib.calibration.campaign import procedure
from rps_calib.calibration.quality.acceptance import (acceptance_poses, QUICK_CYCLES,
                                                      run_acceptance)
from rps_calib.calibration.quality.qualification import (Qualification, qualify,
                                                         run_qualification)
from rps_calib.handoff.parameter_store import atomic_write_text
from rps_calib.model.kinematics import axis_from_tilt_azimuth
from rps_calib.model.table import check_poses, OutOfReach
from rps_calib.nodes.common import LATCHED, quiet_on_shutdown, RELIABLE
from rps_calib.nodes.controller_actions import ControllerActions
from rps_calib.nodes.conversions import M_PER_MM, MM_PER_M
from rps_calib.suite import names
from rps_calib_msgs.action import AcceptanceTest, Qualify

#: File of the stored qualification in the controller's state directory.
QUALIFICATION_FILE = 'qualification.json'
#: Longest wait for the ground truth after a move, s (simulation only).
TRUTH_WAIT = 2.0


class GroundTruth:
    """The driver's ``/rps/driver/true_focus`` (simulation only), read after a move.

    :meth:`after` returns the first message stamped at or after the move's end (both
    stamps from the driver's clock), in mm; None when nobody publishes it (a real machine).
    """

    def __init__(self, node, callback_group):
        self._node = node
        self._seen = threading.Condition()
        self._point = None
        self._stamp = -1
        node.create_subscription(PointStamped, names.TRUE_FOCUS, self._callback, RELIABLE,
                                 callback_group=callback_group)

    def _callback(self, msg):
        with self._seen:
            self._point = np.array([msg.point.x, msg.point.y, msg.point.z]) * MM_PER_M
            self._stamp = Time.from_msg(msg.header.stamp).nanoseconds
            self._seen.notify_all()

    def available(self):
        """Whether the topic has a publisher (the simulated driver)."""
        return self._node.count_publishers(names.TRUE_FOCUS) > 0

    def after(self, moved):
        """Truth (3,) mm after the MoveActuators result ``moved``, or None."""
        since = Time.from_msg(moved.stamp).nanoseconds
        with self._seen:
            if not self._seen.wait_for(lambda: self._stamp >= since, TRUTH_WAIT):
                return None
            return self._point.copy()


class QualityActions(ControllerActions):
    """The two actions on a :class:`~rps_calib.nodes.controller.ControllerNode`."""

    def __init__(self, node, callback_group, sensors_group):
        super().__init__(node)
        self.truth = GroundTruth(node.machine_node, sensors_group)
        self._path = os.path.join(node.store.state_dir, QUALIFICATION_FILE)
        self._pub = node.create_publisher(String, names.QUALIFICATION, LATCHED)
        self.qualification, self._document = None, None
        if os.path.exists(self._path):
            try:
                self.qualification = Qualification.from_json(self._path)
                with open(self._path, encoding='utf-8') as stream:
                    self._document = stream.read()
                self._publish(self._document)
            except (OSError, ValueError) as exc:
                node.get_logger().error(f'stored qualification ignored: {exc}')
        self._servers = [
            self.serve(Qualify, names.QUALIFY, self.qualify_callback, callback_group),
            self.serve(AcceptanceTest, names.ACCEPTANCE_TEST, self.acceptance_callback,
                       callback_group)]

    def _publish(self, document):
        """Publish the qualification ``document`` (JSON text), signed with the node's key."""
        if self.node.key is not None:
            document = json.dumps(handoff.sign_document(json.loads(document), self.node.key))
        self._pub.publish(String(data=document))

    # -- qualify ---------------------------------------------------------------------------
    @quiet_on_shutdown(Qualify.Result)
    def qualify_callback(self, goal_handle):
        """Qualify (see the module docstring)."""
        R = Qualify.Result
        goal, result = goal_handle.request, Qualify.Result()
        problem = check_qualify(goal, self.node) or _reach(
            self.node, [goal.plane_z * MM_PER_M], [(goal.tilt, goal.azimuth)])
        if problem:
            return self.node._end(goal_handle, result, R.INVALID_GOAL, problem)
        return self._qualify(goal_handle, goal, result)

    def _qualify(self, goal_handle, goal, result):
        R = Qualify.Result
        node = self.node
        active = node.store.active
        pose = (round(goal.plane_z * MM_PER_M, 6), math.degrees(goal.tilt),
                math.degrees(goal.azimuth))
        machine = node._machine(goal_handle)
        feedback = Qualify.Feedback(repeats=int(goal.repeats))

        def progress(i, n, text):
            feedback.repeat, feedback.status = int(i), text
            goal_handle.publish_feedback(feedback)

        try:
            data = run_qualification(machine, active.params, pose, int(goal.repeats),
                                     node.geometry, node.limits, node.probe_settings,
                                     machine.check_cancel, progress,
                                     source=f'controller {node.get_namespace()} set '
                                            f'{active.id}')
            q = qualify(data, float(goal.confidence), geometry=node.geometry)
        except procedure.Canceled:
            return node._end(goal_handle, result, R.CANCELED, 'canceled (nothing stored)',
                             canceled=True)
        except (procedure.StepFailed, ValueError) as exc:
            return node._end(goal_handle, result, R.FAILED, str(exc))
        document = json.dumps({'qualification': q.to_dict(), 'records': {
            'directions': data.directions.tolist(), 'legs': data.legs.tolist(),
            'table_xy': data.table_xy.tolist()}}, indent=2)
        atomic_write_text(self._path, document)
        self.qualification, self._document = q, document
        self._publish(document)
        node.get_logger().info(f'qualification {q.id}: alignment {q.alignment_noise:.4f} mm, '
                               f'probe {q.probe_repeatability:.4f} mm, z weight '
                               f'{q.z_weight:.3g}')
        result.qualification_id, result.repeats = q.id, q.repeats
        result.alignment_noise = q.alignment_noise * M_PER_MM
        result.alignment_ci = [v * M_PER_MM for v in q.alignment_ci]
        result.probe_repeatability = q.probe_repeatability * M_PER_MM
        result.probe_ci = [v * M_PER_MM for v in q.probe_ci]
        result.reversal = [v * M_PER_MM for v in q.reversal]
        result.reversal_ci_x = [v * M_PER_MM for v in q.reversal_ci[0]]
        result.reversal_ci_y = [v * M_PER_MM for v in q.reversal_ci[1]]
        result.z_weight = q.z_weight
        result.qualification_json = document
        return node._end(goal_handle, result, R.SUCCESSFUL, '')

    # -- acceptance ------------------------------------------------------------------------
    @quiet_on_shutdown(AcceptanceTest.Result)
    def acceptance_callback(self, goal_handle):
        """AcceptanceTest (see the module docstring)."""
        R = AcceptanceTest.Result
        goal, result = goal_handle.request, AcceptanceTest.Result()
        problem = check_acceptance(goal, self.node)
        if not problem:
            poses = acceptance_poses(_planes(goal, self.node),
                                     math.degrees(self.node.limits.tilt_max))
            problem = _reach(self.node, [z for z, _, _ in poses],
                             [(math.radians(t), math.radians(a)) for _, t, a in poses])
        if problem:
            return self.node._end(goal_handle, result, R.INVALID_GOAL, problem)
        if self.qualification is None:
            return self.node._end(goal_handle, result, R.NOT_QUALIFIED,
                                  'no qualification: run /rps/qualify first')
        return self._accept(goal_handle, goal, result)

    def _accept(self, goal_handle, goal, result):
        R = AcceptanceTest.Result
        node = self.node
        active, q = node.store.active, self.qualification
        planes = _planes(goal, node)
        cycles = QUICK_CYCLES if goal.quick else int(goal.cycles)
        machine = node._machine(goal_handle)
        feedback = AcceptanceTest.Feedback()

        def progress(i, n, text):
            feedback.cycle, feedback.cycle_count, feedback.status = int(i), int(n), text
            goal_handle.publish_feedback(feedback)

        truth = self.truth.after if self.truth.available() else None
        try:
            test = run_acceptance(machine, active.params, q, planes, cycles, node.geometry,
                                  node.limits, node.probe_settings,
                                  limit=goal.limit * MM_PER_M, truth=truth,
                                  check_cancel=machine.check_cancel, progress=progress)
        except procedure.Canceled:
            return node._end(goal_handle, result, R.CANCELED, 'canceled', canceled=True)
        except (procedure.StepFailed, ValueError) as exc:
            return node._end(goal_handle, result, R.FAILED, str(exc))
        report = test.to_dict()
        report['parameter_set_id'] = active.id
        result.verdict, result.summary = test.verdict, test.findings['summary']
        result.parameter_set_id, result.qualification_id = active.id, q.id
        result.cycles = test.cycles
        result.has_truth = test.poses[0]['true'] is not None
        result.plane_z = [p['plane_z'] * M_PER_MM for p in test.poses]
        result.tilt = [math.radians(p['tilt_deg']) for p in test.poses]
        result.azimuth = [math.radians(p['azimuth_deg']) for p in test.poses]
        result.ap = [p['measured']['ap'] * M_PER_MM for p in test.poses]
        result.u_ap = [p['u_ap'] * M_PER_MM for p in test.poses]
        result.rp = [p['measured']['rp'] * M_PER_MM for p in test.poses]
        result.rp_noise = [p['rp_noise'] * M_PER_MM for p in test.poses]
        result.true_ap = [p['true']['ap'] * M_PER_MM if p['true'] else math.nan
                          for p in test.poses]
        result.true_rp = [p['true']['rp'] * M_PER_MM if p['true'] else math.nan
                          for p in test.poses]
        result.pose_verdicts = [p['verdict'] for p in test.poses]
        result.report_json = json.dumps(report)
        node.get_logger().info(f'acceptance test of set {active.id}: {test.findings["summary"]}')
        return node._end(goal_handle, result, R.SUCCESSFUL, '')


def _planes(goal, node):
    """The planes (mm) of an AcceptanceTest goal: its own, or the machine's two."""
    return ([round(z * MM_PER_M, 6) for z in goal.plane_z] or
            [node.geometry.measuring_plane, node.geometry.highest_plane])


def _reach(node, planes, tilt_azimuth):
    """'' if the active set reaches every pose (planes mm, (tilt, azimuth) rad) with the
    table within the travel less the pre-position, judged before anything moves; else why
    not (:func:`rps_calib.model.table.check_poses`)."""
    tilt, azimuth = np.asarray(tilt_azimuth, float).T
    try:
        check_poses(node.store.active.params, planes, axis_from_tilt_azimuth(tilt, azimuth),
                    node.geometry, node.limits, table_margin=procedure.PRE_POSITION)
    except OutOfReach as exc:
        return str(exc)
    return ''


def _range(field, value, low, high, unit=''):
    """'' if ``low <= value <= high`` (finite), else the reason naming field and limits."""
    if not (math.isfinite(value) and low <= value <= high):
        return f'{field} = {value:g}{unit} is outside [{low:g}, {high:g}]{unit}'
    return ''


def _check_plane(field, z, node):
    """'' if ``z`` (m) is one of the machine's planes (nominal heights), else why not."""
    planes = (node.geometry.measuring_plane, node.geometry.highest_plane)
    mm = z * MM_PER_M
    if not math.isfinite(mm) or not any(abs(mm - p) < 1e-6 for p in planes):
        return (f'{field} = {z:g} m is not a measuring plane of the machine (expected one of '
                f'{[p * M_PER_MM for p in planes]} m)')
    return ''


def check_qualify(goal, node):
    """Why a Qualify goal is invalid, or ''."""
    tilt_max = node.limits.tilt_max
    return (_check_plane('plane_z', goal.plane_z, node)
            or _range('tilt', goal.tilt, 0.0, tilt_max, ' rad')
            or _range('azimuth', goal.azimuth, -2 * math.pi, 2 * math.pi, ' rad')
            or _range('repeats', goal.repeats, 4, 1000)
            or _range('confidence', goal.confidence, 0.5, 0.999))


def check_acceptance(goal, node):
    """Why an AcceptanceTest goal is invalid, or ''."""
    if len(goal.plane_z) > 2:
        return f'plane_z has {len(goal.plane_z)} values, at most 2 (the machine\'s planes)'
    for i, z in enumerate(goal.plane_z):
        problem = _check_plane(f'plane_z[{i}]', z, node)
        if problem:
            return problem
    if not goal.quick:
        problem = _range('cycles', goal.cycles, 2, 1000)
        if problem:
            return problem
    return _range('limit', goal.limit, 1e-6, 0.1, ' m') or (
        '' if goal.limit > 0 else f'limit = {goal.limit:g} m must be > 0')
