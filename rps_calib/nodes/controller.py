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
:mod:`rps_calib.calibration.campaign.procedure` (ROS-free); this node implements its machine
interface over DDS (:mod:`rps_calib.nodes.machine_link`).

Every name below is relative to the node's namespace (shown for the default ``/``;
``--ros-args -r __ns:=/hifu2`` gives ``/hifu2/rps/...``; see :mod:`rps_calib.suite.names`).

Actions (one motion goal at a time over both: a goal while another runs is rejected, the
reason in the node log):

* ``/rps/move_focus`` (MoveFocus): the focus on a target in table coordinates with a
  focus axis; see :mod:`rps_calib.nodes.focus_action`.
* ``/rps/collect_measurements`` (CollectMeasurements): the paper's procedure, campaigns kept
  in ``state_dir/campaigns`` and resumable; see :mod:`rps_calib.nodes.campaign_action`.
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
import math
import threading
import time

from rclpy.action import CancelResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from rps_calib import handoff
from rps_calib.calibration.campaign import procedure
from rps_calib.model.bounds import clip_text
from rps_calib.nodes import campaign_action, focus_action
from rps_calib.nodes.campaign_action import CampaignAction
from rps_calib.nodes.common import (answer_always, declare_all, help_text, LATCHED,
                                    LockedActionClient, LogLimiter,
                                    MODEL_PARAMS, model_from_params, Param,
                                    run_node, SingleGoal, StartupError)
from rps_calib.nodes.compat import SpinThread
from rps_calib.nodes.driver import PROBE_WAYPOINTS_MAX
from rps_calib.nodes.conversions import (ns_to_time, record_from_msg, record_to_msg, sign_msg,
                                         time_to_ns, verify_msg, verify_rollback)
from rps_calib.nodes.focus_action import FocusAction
from rps_calib.nodes.machine_link import DdsMachine
from rps_calib.nodes.quality_actions import QualityActions
from rps_calib.handoff.parameter_store import (ParameterStore, StoreError, validate_record,
                                               ValidationLimits)
from rps_calib.suite import names
from rps_calib_msgs.action import Align, MoveActuators, Probe
from rps_calib_msgs.msg import KinematicParameters
from rps_calib_msgs.srv import ApplyParameters, GetParameterHistory, RollbackParameters

#: The probing defaults: those of :class:`~rps_calib.calibration.campaign.procedure.ProbeSettings`.
PROBE_DEFAULTS = procedure.ProbeSettings()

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
    Param('fast_feed', PROBE_DEFAULTS.fast_feed, '[mm/s] feed of the first probing move of '
          'a touch-off (leading leg)', 0.0, 1000.0, low_open=True),
    Param('slow_feed', PROBE_DEFAULTS.slow_feed, '[mm/s] feed of the second probing move '
          '(the touch resolution is slow_feed x the driver\'s servo period)', 0.0, 1000.0,
          low_open=True),
    Param('back_off', PROBE_DEFAULTS.back_off, '[mm] the second probe starts this far below '
          'the first trigger', 0.0, 10.0, low_open=True),
    Param('touch_approach', PROBE_DEFAULTS.approach, '[mm] a pose\'s first probe starts this '
          'far below the predicted touch point', 0.0, 50.0, low_open=True),
    Param('touch_search', PROBE_DEFAULTS.search, '[mm] largest distance searched from the '
          'predicted touch point', 0.0, 200.0, low_open=True),
    Param('waypoint_step', PROBE_DEFAULTS.waypoint_step, '[mm] spacing along the focus axis '
          'of the IK path\'s waypoints sent to the driver (floor: the longest probe in the '
          'driver\'s 1000 waypoints)', 0.0, 50.0, low_open=True),
    Param('move_timeout', 120.0, '[s] longest wait for one driver motion', 0.0, 3600.0,
          low_open=True),
)

HELP = help_text('controller', __doc__, PARAMS, extra='\n\n'.join(
    module.__doc__.strip() for module in (focus_action, campaign_action)))


def probe_settings(values):
    """The :class:`~rps_calib.calibration.campaign.procedure.ProbeSettings` of the node parameters.

    ``waypoint_step`` has a floor from the driver: the longest probe of a touch-off
    (``touch_approach + touch_search``, or ``2 x touch_search`` searching down from a
    touching start or at a home) must fit in its :data:`PROBE_WAYPOINTS_MAX` waypoints.

    Raises
    ------
    StartupError
        Naming the parameter and the limit.
    """
    try:
        settings = procedure.ProbeSettings(
            fast_feed=values['fast_feed'], slow_feed=values['slow_feed'],
            back_off=values['back_off'], approach=values['touch_approach'],
            search=values['touch_search'], waypoint_step=values['waypoint_step'])
    except ValueError as exc:
        raise StartupError(str(exc)) from None
    span = max(settings.approach + settings.search, 2.0 * settings.search)
    waypoints = math.ceil(span / settings.waypoint_step - 1e-9) + 1
    if waypoints > PROBE_WAYPOINTS_MAX:
        raise StartupError(
            f'waypoint_step = {settings.waypoint_step:g} mm: a probe of up to {span:g} mm '
            f'(touch_approach + touch_search, 2 x touch_search) would take {waypoints} '
            f'waypoints, the driver at most {PROBE_WAYPOINTS_MAX}: waypoint_step must be at '
            f'least {span / (PROBE_WAYPOINTS_MAX - 1):.6g} mm')
    return settings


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
        self._homes = {}        # {plane mm: procedure.Home} made by the campaigns, move_focus
        self._legs = None       # where the driver last reported the legs, mm (None: unknown)
        self.probe_settings = probe_settings(v)

        self._parameters_pub = self.create_publisher(KinematicParameters,
                                                     names.KINEMATIC_PARAMETERS, LATCHED)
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
        self.focus = FocusAction(self, actions)
        self.campaign = CampaignAction(self, actions)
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


def main(args=None):
    """Entry point of the ``controller`` executable (``--help`` prints usage without DDS)."""
    return run_node(ControllerNode, 'controller', HELP, args, threads=8)


if __name__ == '__main__':
    raise SystemExit(main())
