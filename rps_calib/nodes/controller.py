"""``controller`` node: the machine controller and keeper of the active parameter set.

It holds the active kinematic parameter set (persisted by
:class:`~rps_calib.handoff.parameter_store.ParameterStore` in ``state_dir``; restored on restart)
and publishes it on ``/rps/kinematic_parameters`` (RELIABLE, TRANSIENT_LOCAL, depth 1),
signed with the hand-off key for the purpose ``active_set`` (consumers with the key adopt
only such sets; unsigned when ``require_signature`` is false).
It moves the machine through the ``driver`` node (actions ``/rps/driver/move`` and
``/rps/driver/probe``) and the operator (action ``/rps/operator/align``: a person at
``rps-calib operator`` or the simulated ``operator_sim``), and uses the
library's IK with the active set. The procedure itself is
:mod:`rps_calib.calibration.procedure` (ROS-free); this node implements its machine
interface over DDS (:mod:`rps_calib.nodes.machine_link`).

Every name below is relative to the node's namespace (shown for the default ``/``;
``--ros-args -r __ns:=/hifu2`` gives ``/hifu2/rps/...``; see :mod:`rps_calib.suite.names`).

Actions (one motion goal at a time over both: a goal while another runs is rejected, the
reason in the node log):

* ``/rps/move_focus`` (MoveFocus): target in table coordinates [m] (x, y from the table
  origin, the mark made at home on the measuring plane; z = focus height) and focus axis.
  IK with the active set gives the legs; the table goes to
  ``table_home + F_xy(s) - F_xy(s_home) - target_xy`` (model focus, touched-off home legs).
  Homes on the measuring plane first if it has not. Feedback: fraction of the motion.
* ``/rps/collect_measurements`` (CollectMeasurements): the paper's procedure. For each
  plane (the one nearest to where the driver last reported the legs first; before any
  motion, order of first appearance): home by touch-off (equal legs: a fast probing move,
  then a slow one from ``back_off`` below the first trigger; table at 0; the operator marks
  the touch point: the table origin), publish the home record; then for each pose: touch
  off along the pose's IK path ``plane + d`` (active set) the same way, have the operator
  align the table, record ``(s latched by the probe, table - table_home)``, publish it on
  ``/rps/measurements`` at once (with the touch resolution ``slow_feed x servo_period``).
  Feedback per pose; a pose that fails (unreachable, no contact, driver refusal) is
  reported in ``failed_poses`` / ``failure_reasons`` and skipped; cancel keeps the records
  made. Each campaign's design and recorded poses are kept in ``state_dir/campaigns``
  (written atomically with every record: its index before it is published, the pose
  after, so that a crash loses no record and publishes no index twice); ``resume = true``
  continues a stored campaign: a new home on each plane, then only its missing poses (the
  goal's poses, if any, are appended to its design first). A campaign extended right after
  its previous goal ran to the end (no cancel, failure, other campaign or restart since)
  keeps that goal's homes: its new poses are recorded relative to them, with no new home
  record.

* ``/rps/qualify`` (Qualify) and ``/rps/acceptance_test`` (AcceptanceTest): qualification
  of the measuring chain (stored, published latched on ``/rps/qualification`` for
  ``/rps/calibrate``) and the ISO 9283-style acceptance test of the active set; see
  :mod:`rps_calib.nodes.quality_actions`.

Services:

* ``/rps/controller/apply_parameters`` (ApplyParameters): the hand-off. Accepted only if
  the HMAC-SHA256 signature verifies with the shared key (``key_file``, mode 0600), its
  nonce is unused and its stamp within ``max_age``; every value is finite and within
  ``tolerance_multiple`` x the docs/model.md tolerance band; the RMS residual and predicted
  worst error are under their limits; the id is new. A refused set changes nothing; every
  attempt is written to the audit log.
* ``/rps/controller/rollback`` (RollbackParameters): reactivate a set of the history;
  with signatures required, only a request signed with the key (purpose ``rollback``,
  unused nonce, stamp within ``max_age``), like a hand-off.
* ``/rps/controller/history`` (GetParameterHistory): the sets held, oldest first.
"""
import datetime
import math
import threading
import time

import numpy as np
from rclpy.action import CancelResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from rps_calib import handoff
from rps_calib.calibration import procedure
from rps_calib.calibration.campaign_store import CampaignError, CampaignStore
from rps_calib.model import bounds
from rps_calib.model.bounds import clip_text
from rps_calib.model.kinematics import AXIS_NORM_TOL, forward, inverse
from rps_calib.calibration.measurements import HOME, POSE
from rps_calib.nodes.common import (answer_always, declare_all, help_text, LATCHED,
                                    LockedActionClient, LogLimiter,
                                    MODEL_PARAMS, model_from_params, Param,
                                    quiet_on_shutdown, RELIABLE, run_node, serve_action,
                                    SingleGoal, StartupError)
from rps_calib.nodes.compat import SpinThread
from rps_calib.nodes.conversions import (M_PER_MM, measurement_to_msg, MM_PER_M, ns_to_time,
                                         record_from_msg, record_to_msg, sign_msg,
                                         time_to_ns, verify_msg, verify_rollback)
from rps_calib.nodes.machine_link import DdsMachine
from rps_calib.nodes.quality_actions import QualityActions
from rps_calib.handoff.parameter_store import (ParameterStore, StoreError, validate_record,
                                               ValidationLimits)
from rps_calib.suite import names
from rps_calib_msgs.action import Align, CollectMeasurements, MoveActuators, MoveFocus, Probe
from rps_calib_msgs.msg import KinematicParameters, Measurement
from rps_calib_msgs.srv import ApplyParameters, GetParameterHistory, RollbackParameters

PARAMS = MODEL_PARAMS + (
    Param('state_dir', '', 'directory of the persistent state (active set, history, audit '
          f'log); empty = {names.default_state_dir()} (namespace /; NS: '
          '.../rps_calib/namespaces/NS/controller)'),
    Param('key_file', '', 'hand-off key file (hex, mode 0600; created if missing); empty = '
          '$RPS_CALIB_HANDOFF_KEY or ~/.local/state/rps_calib/handoff.key (namespace NS: '
          '.../rps_calib/namespaces/NS/handoff.key)'),
    Param('require_signature', True, 'refuse hand-offs without a valid signature'),
    Param('max_age', 300.0, '[s] largest age of a hand-off signature stamp', 0.0, 86400.0,
          low_open=True),
    Param('tolerance_multiple', 5.0, '[1] every value must lie within this multiple of its '
          'docs/model.md tolerance band', 0.0, 1000.0, low_open=True),
    Param('max_rms_residual', 1.0, '[mm] largest calibration RMS residual accepted',
          0.0, 1000.0, low_open=True),
    Param('max_predicted_error', 1.0, '[mm] largest predicted worst focus error accepted',
          0.0, 1000.0, low_open=True),
    Param('fast_feed', 5.0, '[mm/s] feed of the first probing move of a touch-off (leading '
          'leg)', 0.0, 1000.0, low_open=True),
    Param('slow_feed', 0.5, '[mm/s] feed of the second probing move (the touch resolution '
          'is slow_feed x the driver\'s servo period)', 0.0, 1000.0, low_open=True),
    Param('back_off', 0.1, '[mm] the second probe starts this far below the first trigger',
          0.0, 10.0, low_open=True),
    Param('touch_approach', 3.0, '[mm] a pose\'s first probe starts this far below the '
          'predicted touch point', 0.0, 50.0, low_open=True),
    Param('touch_search', 15.0, '[mm] largest distance searched from the predicted touch '
          'point', 0.0, 200.0, low_open=True),
    Param('waypoint_step', 1.0, '[mm] spacing along the focus axis of the IK path\'s '
          'waypoints sent to the driver', 0.0, 50.0, low_open=True),
    Param('move_timeout', 120.0, '[s] longest wait for one driver motion', 0.0, 3600.0,
          low_open=True),
)

HELP = help_text('controller', __doc__, PARAMS)


def _refused(node, response, reason):
    response.accepted, response.error_string = False, reason
    response.active_id = node.store.active.id
    return response


def _rollback_failed(node, response, reason):
    response.success, response.error_string = False, reason
    response.active_id = node.store.active.id
    return response


class ControllerNode(Node):
    """The machine controller (see the module docstring)."""

    def __init__(self):
        super().__init__('controller')
        v = self.config = declare_all(self, PARAMS)
        self.geometry, self.limits = model_from_params(v)
        try:
            self.validation = ValidationLimits(v['tolerance_multiple'], v['max_rms_residual'],
                                               v['max_predicted_error'])
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        self.key = None
        if v['require_signature']:
            try:
                path = handoff.ensure_key(v['key_file']
                                          or names.default_key_file(self.get_namespace()))
                self.key = handoff.load_key(path)
            except (handoff.KeyFileError, OSError) as exc:
                raise StartupError(str(exc)) from None
        try:
            self.store = ParameterStore(v['state_dir']
                                        or names.default_state_dir(self.get_namespace()))
        except StoreError as exc:
            raise StartupError(str(exc)) from None
        self._store_lock = threading.Lock()
        self._refusals = LogLimiter()
        #: One motion goal at a time over every action of the node.
        self.single_goal = SingleGoal(self.get_logger())
        self._homes = {}
        # (campaign id, {plane: Home}) of the last campaign goal that ran to its end.
        self._held = (None, {})
        self._legs = None       # where the driver last reported the legs, mm (None: unknown)
        self.campaigns = CampaignStore(self.store.state_dir)
        try:
            self.probe_settings = procedure.ProbeSettings(
                fast_feed=v['fast_feed'], slow_feed=v['slow_feed'], back_off=v['back_off'],
                approach=v['touch_approach'], search=v['touch_search'],
                waypoint_step=v['waypoint_step'])
        except ValueError as exc:
            raise StartupError(str(exc)) from None

        self._parameters_pub = self.create_publisher(KinematicParameters,
                                                     names.KINEMATIC_PARAMETERS, LATCHED)
        self._measurements_pub = self.create_publisher(Measurement, names.MEASUREMENTS,
                                                       RELIABLE)
        # The clients of the driver and the operator, and the ground truth subscription of
        # the quality actions (25 Hz), on a node of their own (no parameter services) spun
        # on its own thread by a single-threaded executor: through this node's
        # multi-threaded executor (a wait set of every entity and a pool hand-off per
        # message) a driver result took 15-35 ms to reach the campaign thread, here 2 ms.
        # The callbacks there only complete futures and store the latest truth.
        self.machine_node = Node(f'{self.get_name()}_machine', namespace=self.get_namespace(),
                                 context=self.context, start_parameter_services=False)
        self._move_client = LockedActionClient(self.machine_node, MoveActuators,
                                               names.DRIVER_MOVE)
        self._probe_client = LockedActionClient(self.machine_node, Probe, names.DRIVER_PROBE)
        self._operator_client = LockedActionClient(self.machine_node, Align,
                                                   names.OPERATOR_ALIGN)
        self._client_executor = SingleThreadedExecutor(context=self.context)
        self._client_executor.add_node(self.machine_node)
        self._client_spinner = SpinThread(self._client_executor, 'controller machine clients')
        actions = ReentrantCallbackGroup()
        self._focus_server = serve_action(
            self, MoveFocus, names.MOVE_FOCUS, self.move_focus_callback, self.single_goal,
            goal_callback=self.goal_callback, cancel_callback=self.cancel_callback,
            callback_group=actions)
        self._collect_server = serve_action(
            self, CollectMeasurements, names.COLLECT_MEASUREMENTS, self.collect_callback,
            self.single_goal, goal_callback=self.goal_callback,
            cancel_callback=self.cancel_callback, callback_group=actions)
        self.quality = QualityActions(self, actions, MutuallyExclusiveCallbackGroup())
        services = MutuallyExclusiveCallbackGroup()
        self.create_service(ApplyParameters, names.APPLY_PARAMETERS,
                            self.apply_callback, callback_group=services)
        self.create_service(RollbackParameters, names.ROLLBACK,
                            self.rollback_callback, callback_group=services)
        self.create_service(GetParameterHistory, names.HISTORY,
                            self.history_callback, callback_group=services)
        active = self.store.active
        how = 'restored' if self.store.restored else 'initialised with'
        self.get_logger().info(f'{how} active parameter set {active.id} ({active.source}); '
                               f'state in {self.store.state_dir}; signatures '
                               f'{"required" if self.key else "NOT required"}')
        self._publish_active()

    def destroy_node(self):
        """Stop the clients' executor and destroy both nodes."""
        self._client_spinner.stop(2.0)
        self._client_executor.shutdown()
        self.machine_node.destroy_node()
        return super().destroy_node()

    # -- parameter sets ------------------------------------------------------------------
    def _publish_active(self):
        """Publish the active set, signed for the purpose ``active_set`` when there is a key
        (consumers adopt only such sets: :class:`~rps_calib.handoff.ActiveSetGate`)."""
        msg = record_to_msg(self.store.active, time.time_ns())
        if self.key is not None:
            sign_msg(msg, self.key, purpose=handoff.ACTIVE_SET)
        self._parameters_pub.publish(msg)

    def _refuse(self, msg, code, reason):
        reason = clip_text(reason)
        self.store.audit('refuse', id=msg.id, source=msg.source, code=code, reason=reason,
                         active_id=self.store.active.id)
        # Refusals can come fast from anyone on the domain: a few lines per period.
        self._refusals.log(self.get_logger().warning,
                           f'refused parameter set {clip_text(msg.id, 60)!r}: {reason}')
        return f'refused ({code}): {reason}'

    def _try_apply(self, msg):
        """Validate and apply a hand-off; return '' or the reason it was refused."""
        signed = False
        if self.key is not None:
            window = self.config['max_age'] + handoff.DEFAULT_MAX_SKEW
            verdict = verify_msg(msg, self.key, seen_nonces=self.store.nonces,
                                 max_age=self.config['max_age'])
            if not verdict.ok:
                return self._refuse(msg, verdict.code, verdict.message)
            self.store.consume_nonce(msg.nonce, int(msg.header.stamp.sec) * 10 ** 9
                                     + int(msg.header.stamp.nanosec), int(window * 1e9))
            signed = True
        try:
            record = record_from_msg(msg)
        except ValueError as exc:
            return self._refuse(msg, 'invalid', str(exc))
        verdict = validate_record(record, self.validation, self.store.ids)
        if not verdict.ok:
            return self._refuse(msg, 'out_of_bounds', verdict.message)
        self.store.apply(record, signed=signed, nonce=msg.nonce,
                         rms_residual_mm=record.rms_residual,
                         predicted_max_error_mm=record.predicted_max_error)
        self._publish_active()
        self.get_logger().info(f'applied parameter set {record.id} ({record.source})')
        return ''

    @answer_always(_refused)
    def apply_callback(self, request, response):
        """ApplyParameters: the validated hand-off (see the module docstring)."""
        with self._store_lock:
            try:
                reason = self._try_apply(request.parameters)
            except StoreError as exc:
                reason = f'refused (store): {exc}'
                self.get_logger().error(reason)
            response.accepted = not reason
            response.error_string = reason
            response.active_id = self.store.active.id
        return response

    @answer_always(_rollback_failed)
    def rollback_callback(self, request, response):
        """RollbackParameters: reactivate a history entry (signed like a hand-off)."""
        with self._store_lock:
            response.success = False
            try:
                reason = self._check_rollback(request)
                if reason:
                    response.error_string = reason
                else:
                    self.store.rollback(request.id)
                    response.success = True
                    self._publish_active()
                    self.get_logger().info(f'rolled back to parameter set {request.id}')
            except KeyError:
                response.error_string = (f'unknown id {clip_text(request.id, 60)!r}; the '
                                         f'history holds {list(self.store.ids)[-20:]}')
                self.store.audit('rollback_refused', id=request.id, code='unknown_id',
                                 active_id=self.store.active.id)
            except StoreError as exc:
                response.error_string = str(exc)
            response.active_id = self.store.active.id
        return response

    def _check_rollback(self, request):
        """'' if the rollback request is authentic (or signatures are off), else why not."""
        if self.key is None:
            return ''
        verdict = verify_rollback(request, self.key, seen_nonces=self.store.nonces,
                                  max_age=self.config['max_age'])
        if not verdict.ok:
            reason = clip_text(verdict.message)
            self.store.audit('rollback_refused', id=request.id, code=verdict.code,
                             reason=reason, active_id=self.store.active.id)
            self._refusals.log(self.get_logger().warning,
                               f'refused rollback to {clip_text(request.id, 60)!r}: {reason}')
            return f'refused ({verdict.code}): {reason}'
        window = self.config['max_age'] + handoff.DEFAULT_MAX_SKEW
        self.store.consume_nonce(request.nonce, time_to_ns(request.stamp), int(window * 1e9))
        return ''

    def history_callback(self, request, response):
        """GetParameterHistory: every set held, oldest first."""
        with self._store_lock:
            history = self.store.history
            response.ids = [r.id for r in history]
            response.sources = [r.source for r in history]
            response.created = [ns_to_time(r.created_ns) for r in history]
            response.active_id = self.store.active.id
        return response

    # -- machine -------------------------------------------------------------------------
    def _machine(self, goal_handle=None):
        """The procedure's machine interface over DDS for one goal."""
        return DdsMachine(self, self._move_client, self._probe_client, self._operator_client,
                          self.config['move_timeout'], goal_handle, self._track)

    def _track(self, legs):
        """Remember where the driver last reported the legs (mm): the next campaign starts
        on the plane nearest to them."""
        self._legs = legs

    def _home(self, machine, plane, params):
        """Home on ``plane`` (mm) through the procedure; remember it for move_focus."""
        home = procedure.home(machine, params, plane, self.geometry, self.limits,
                              self.probe_settings, machine.check_cancel)
        self._homes[plane] = home
        return home

    # -- actions -------------------------------------------------------------------------
    def goal_callback(self, goal_request):
        """Accept a goal only when no other motion goal runs; the execute callbacks check it
        and say why not."""
        return self.single_goal.accept(
            f'rejected a {type(goal_request).__name__.removesuffix("_Goal")} goal: another '
            'motion goal is running (one at a time)')

    def cancel_callback(self, goal_handle):
        """Cancel is honoured between driver motions."""
        return CancelResponse.ACCEPT

    @quiet_on_shutdown(CollectMeasurements.Result)
    def collect_callback(self, goal_handle):
        """CollectMeasurements: the paper's procedure (see the module docstring)."""
        R = CollectMeasurements.Result
        goal = goal_handle.request
        result = CollectMeasurements.Result()
        problem = _check_campaign(goal, self.limits)
        if problem:
            return self._end(goal_handle, result, R.INVALID_GOAL, problem)
        return self._collect(goal_handle, goal, result)

    def _open_campaign(self, goal, planes):
        """The goal's campaign (created, or loaded and extended); raise CampaignError."""
        tilt, azimuth = list(goal.tilt), list(goal.azimuth)
        if goal.resume:
            if not goal.campaign_id:
                raise CampaignError('resume = true needs the campaign_id to resume')
            campaign = self.campaigns.load(goal.campaign_id)
            if planes:
                campaign.extend(planes, tilt, azimuth)
                campaign.save()
            return campaign
        campaign_id = goal.campaign_id or datetime.datetime.now(
            datetime.timezone.utc).strftime('campaign-%Y%m%dT%H%M%S')
        return self.campaigns.create(campaign_id, planes, tilt, azimuth)

    def _collect(self, goal_handle, goal, result):
        R = CollectMeasurements.Result
        active = self.store.active
        planes = [round(z * MM_PER_M, 6) for z in goal.plane_z]
        try:
            campaign = self._open_campaign(goal, planes)
        except CampaignError as exc:
            return self._end(goal_handle, result, R.INVALID_GOAL, str(exc))
        result.campaign_id = campaign.id
        n = len(campaign.planes)
        todo = campaign.missing
        poses = [procedure.PoseSpec(z, t, a) for z, t, a in
                 zip(campaign.planes, campaign.tilt, campaign.azimuth)]
        feedback = CollectMeasurements.Feedback(pose_count=n)
        machine = self._machine(goal_handle)
        made = []
        resolution = []
        self.get_logger().info(f'campaign {campaign.id}: {len(todo)} of {n} poses to measure '
                               f'with set {active.id}')

        def status(i, text):
            feedback.pose_index, feedback.status = i, text
            goal_handle.publish_feedback(feedback)

        def record(kind, pose_index, plane, legs, table, tilt, azimuth, touch_resolution):
            # Crash-safe order (a SIGKILL can come between any two steps): the index is
            # stored as used before the record goes out (no index is ever published twice),
            # the pose as recorded only after (a record that never went out is measured
            # again on resuming; at worst a pose is recorded twice, never lost).
            index = campaign.next_index
            campaign.next_index += 1
            campaign.touch_resolution = touch_resolution
            campaign.save()
            self._measurements_pub.publish(measurement_to_msg(
                campaign.id, index, HOME if kind == procedure.HOME_KIND else POSE,
                plane, legs, table, tilt, azimuth, time.time_ns(), touch_resolution))
            if kind == procedure.POSE_KIND:
                campaign.recorded.add(pose_index)
                campaign.save()
            made.append(kind)
            resolution[:] = [touch_resolution]

        # Extending the campaign its last goal ran to the end: the homes stand (the table
        # origin is the mark, the legs' reference the driver's); after a cancel, a failure,
        # another campaign or a restart every plane is homed again.
        held = self._held[1] if goal.resume and self._held[0] == campaign.id else {}
        self._held = (None, {})
        out = procedure.run_campaign(machine, active.params, poses, self.geometry,
                                     self.limits, self.probe_settings, record, status, todo,
                                     machine.check_cancel, self._legs, held)
        for home in out.homes:
            self._homes[home.plane] = home
        if out.status == 'done':
            self._held = (campaign.id, {**held, **{h.plane: h for h in out.homes}})
        result.records = len(made)
        result.failed_poses, result.failure_reasons = out.failed, out.reasons
        result.missing_poses = campaign.missing
        result.touch_resolution = resolution[0] * M_PER_MM if resolution else 0.0
        measured = len(out.measured)
        if out.status == 'canceled':
            return self._end(goal_handle, result, R.CANCELED,
                             f'canceled after {len(made)} records (kept; resume with '
                             f'campaign_id {campaign.id!r})', canceled=True)
        if out.status == 'machine_gone':
            return self._end(goal_handle, result, R.FAILED,
                             f'driver unavailable: {out.message} (resume with campaign_id '
                             f'{campaign.id!r})')
        if todo and measured == 0:
            return self._end(goal_handle, result, R.FAILED, 'no pose could be measured: '
                             + '; '.join(out.reasons[:3]))
        if out.failed:
            return self._end(goal_handle, result, R.PARTIAL,
                             f'{len(out.failed)} of {len(todo)} poses failed (see '
                             'failure_reasons)')
        self.get_logger().info(f'campaign {campaign.id}: {len(made)} records, goals to the '
                               f'driver {machine.goals}')
        return self._end(goal_handle, result, R.SUCCESSFUL, '')

    @quiet_on_shutdown(MoveFocus.Result)
    def move_focus_callback(self, goal_handle):
        """MoveFocus: IK with the active set, then the driver (see the module docstring)."""
        R = MoveFocus.Result
        goal = goal_handle.request
        result = MoveFocus.Result()
        t = np.array([goal.target.x, goal.target.y, goal.target.z]) * MM_PER_M
        k = np.array([goal.axis.x, goal.axis.y, goal.axis.z])
        if not (np.isfinite(t).all() and np.isfinite(k).all()):
            return self._end(goal_handle, result, R.INVALID_GOAL,
                             f'target {t.tolist()} mm / axis {k.tolist()} not finite')
        try:
            bounds.check_magnitude('target', t, bounds.LENGTH_MAX, 'mm')
            bounds.check_magnitude('axis', k, bounds.AXIS_COMPONENT_MAX, '')
        except bounds.BoundsError as exc:
            return self._end(goal_handle, result, R.INVALID_GOAL, str(exc))
        if abs(np.linalg.norm(k) - 1.0) > AXIS_NORM_TOL:
            return self._end(goal_handle, result, R.INVALID_GOAL,
                             f'axis {k.tolist()} has norm {np.linalg.norm(k):.9g}, expected '
                             'a unit vector')
        return self._move_focus(goal_handle, result, t, k)

    def _move_focus(self, goal_handle, result, target, axis):
        R = MoveFocus.Result
        active = self.store.active
        result.parameter_set_id = active.id
        ik = inverse(active.params, target[2], axis, geometry=self.geometry,
                     limits=self.limits)
        if not ik.ok[0]:
            return self._end(goal_handle, result, R.OUT_OF_RANGE,
                             f'unreachable: {ik.messages[0]}')
        plane = self.geometry.measuring_plane
        home = self._homes.get(plane)
        machine = self._machine(goal_handle)
        try:
            if home is None:
                home = self._home(machine, plane, active.params)
        except procedure.Canceled:
            return self._end(goal_handle, result, R.CANCELED, 'canceled while homing',
                             canceled=True)
        except procedure.StepFailed as exc:
            return self._end(goal_handle, result, R.FAILED,
                             f'homing on the measuring plane {plane:g} mm failed: {exc}')
        try:
            home_focus = forward(active.params, home.legs, self.geometry).focus[0]
            table = home.table + ik.focus[0, :2] - home_focus[:2] - target[:2]
            if (np.abs(table) > self.limits.table_travel).any():
                return self._end(goal_handle, result, R.OUT_OF_RANGE,
                                 f'unreachable: the table would need {table.round(3).tolist()}'
                                 f' mm, beyond the travel ±{self.limits.table_travel:g} mm')
            legs = ik.legs[0]
            result.legs = [float(s) * M_PER_MM for s in legs]
            result.table = [float(v) * M_PER_MM for v in table]
            machine.move(legs, table, _progress(goal_handle, legs, table))
        except procedure.Canceled:
            return self._end(goal_handle, result, R.CANCELED, 'canceled', canceled=True)
        except procedure.StepFailed as exc:
            return self._end(goal_handle, result, R.DRIVER_FAILED, str(exc))
        goal_handle.publish_feedback(MoveFocus.Feedback(progress=1.0))
        return self._end(goal_handle, result, R.SUCCESSFUL, '')

    def _end(self, goal_handle, result, code, reason, canceled=False):
        result.error_code = code
        result.error_string = reason
        if not self.context.ok():
            # Shutting down (Ctrl-C): the goal's state and result can no longer be sent.
            self.get_logger().info(f'shutting down; the goal ended with {code}: {reason}')
            return result
        if canceled:
            goal_handle.canceled()
        elif code == type(result).SUCCESSFUL:
            goal_handle.succeed()
        else:
            self.get_logger().warning(f'goal ended with {code}: {reason}')
            goal_handle.abort()
        return result


def _progress(goal_handle, legs, table):
    """A driver feedback callback publishing MoveFocus progress (0..1)."""
    target = np.concatenate([legs, table])
    state = {}

    def callback(msg):
        now = np.concatenate([msg.feedback.legs, msg.feedback.table]) * MM_PER_M
        start = state.setdefault('start', now)
        total = np.abs(target - start).max()
        left = np.abs(target - now).max()
        progress = 1.0 if total <= 0.0 else float(np.clip(1.0 - left / total, 0.0, 1.0))
        goal_handle.publish_feedback(MoveFocus.Feedback(progress=progress))

    return callback


def _check_campaign(goal, limits):
    """Return why a CollectMeasurements goal is invalid, or ''."""
    n = len(goal.plane_z)
    if n == 0 and not goal.resume:
        return 'no poses: plane_z, tilt and azimuth are empty'
    if len(goal.tilt) != n or len(goal.azimuth) != n:
        return (f'plane_z has {n} values, tilt {len(goal.tilt)}, azimuth '
                f'{len(goal.azimuth)}: one each per pose')
    try:
        bounds.check_count('plane_z', n)
        bounds.check_magnitude('plane_z', np.asarray(goal.plane_z) * MM_PER_M,
                               bounds.LENGTH_MAX, 'mm')
        bounds.check_magnitude('azimuth', goal.azimuth, bounds.ANGLE_MAX, 'rad')
    except bounds.BoundsError as exc:
        return str(exc)
    # Finiteness in the unit each value is used in (plane_z in mm: 1e308 m is inf mm).
    for name, values, used in (('plane_z', goal.plane_z, np.asarray(goal.plane_z) * MM_PER_M),
                               ('tilt', goal.tilt, goal.tilt),
                               ('azimuth', goal.azimuth, goal.azimuth)):
        bad = [i for i, v in enumerate(used) if not math.isfinite(v)]
        if bad:
            return f'{name}[{bad[0]}] = {values[bad[0]]} is not finite (in mm for plane_z)'
    for i, z in enumerate(goal.plane_z):
        if z <= 0.0:
            return f'plane_z[{i}] = {z} m must be > 0'
    for i, tilt in enumerate(goal.tilt):
        if not 0.0 <= tilt <= limits.tilt_max:
            return (f'tilt[{i}] = {math.degrees(tilt):.4g} deg is outside [0, '
                    f'{math.degrees(limits.tilt_max):.4g}] deg')
    return ''


def main(args=None):
    """Entry point of the ``controller`` executable (``--help`` prints usage without DDS)."""
    return run_node(ControllerNode, 'controller', HELP, args, threads=8)


if __name__ == '__main__':
    raise SystemExit(main())
