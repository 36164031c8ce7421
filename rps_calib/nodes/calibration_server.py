"""``calibration`` node: the ``/rps/calibrate`` action server (rps_calib_msgs/action/Calibrate).

Run as ``ros2 run rps_calib calibration [--ros-args -p key_file:=PATH ...]``.

Every name below is relative to the node's namespace (shown for the default ``/``;
``--ros-args -r __ns:=/hifu2`` gives ``/hifu2/rps/...``; see :mod:`rps_calib.suite.names`).

It keeps every record published on ``/rps/measurements`` (RELIABLE, per campaign id, a
re-sent index replacing the earlier record) and identifies the machine's parameters
(:func:`rps_calib.calibration.identification.estimate.identify`) from either a bag directory
(``bag_path``,
read with :func:`rps_calib.io.bag.read_measurements`) or the live records of a campaign
(``campaign_id``; empty = every campaign received, each in index order). Feedback after
every Levenberg-Marquardt iteration (iteration, cost in m², RMS x/y residual in m); a
cancel request is honoured between iterations (result CANCELED, nothing applied). One
goal at a time: a goal arriving while another runs is rejected, and the node logs why.

With ``apply``, a converged fit is signed with the hand-off key
(:func:`rps_calib.nodes.conversions.sign_msg`, HMAC-SHA256, fresh nonce) and sent to the
controller's ``/rps/controller/apply_parameters``; a refusal comes back as
APPLY_REFUSED with the controller's reason. The identified set is in the result either
way, with the predicted distribution of the grid maximum focus error on the measuring and
highest plane (``predicted_p50``, ``predicted_p95``:
:func:`rps_calib.calibration.accuracy.prediction.predict_fit`); the largest bound (p95) is
the set's ``predicted_max_error``, which the controller checks against its
``max_predicted_error``.

The node also serves ``/rps/auto_calibrate`` (rps_calib_msgs/action/AutoCalibrate; see
:mod:`rps_calib.nodes.auto_calibration`): measure in batches through the controller's
``/rps/collect_measurements`` and fit between them until a target accuracy is proven.

It weighs the z residuals with the controller's qualification, published latched on
``/rps/qualification`` by ``/rps/qualify`` (z weight = qualified campaign noise / probe
noise), when there is one, else with the ``z_weight`` parameter; ``report_json`` records
which (``qualification``: its id and z weight, or null). With the hand-off key it adopts
only a qualification the controller signed, later than the one adopted before (a foreign
node could otherwise set every fit's weights); without a key, every readable one,
UNVERIFIED (logged).

The nominal geometry and limits of the machine family (``base_radius`` ... ``tilt_max_deg``)
are node parameters with the controller's names and defaults; the fit starts from that
geometry and refuses records whose leg inputs are outside its stroke.

The parameters: ``calibration --help``.
"""
from datetime import datetime, timezone
import json
import math
import os
import secrets
import sys
import threading
import time

from rclpy.action import CancelResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node

from rps_calib import handoff
from rps_calib.nodes.auto_calibration import AutoCalibration
from rps_calib.io.bag import BagError, is_bag_dir, read_measurements
from rps_calib.calibration.identification.estimate import (CalibrationDataError, identify,
                                                           IdentificationOptions)
from rps_calib.calibration.accuracy.prediction import MEANING, predict_fit
from rps_calib.nodes.compat import call_service, wait_for_server
from rps_calib.nodes.common import (declare_all, end_goal, help_text, LATCHED, MODEL_PARAMS,
                                    model_from_params, Param, run_node, serve_action,
                                    SingleGoal)
from rps_calib.nodes import qos
from rps_calib.nodes.conversions import (M_PER_MM, measurements_from_msgs, record_to_msg,
                                         sign_msg, vector_to_si)
from rps_calib.calibration.quality.qualification import Qualification
from rps_calib.handoff.parameter_store import ParameterRecord
from rps_calib.model.bounds import clip_text
from rps_calib.model.parameters import PARAM_INDEX, PARAM_NAMES
from rps_calib.suite import names
from rps_calib_msgs.action import Calibrate
from rps_calib_msgs.msg import Measurement
from rps_calib_msgs.srv import ApplyParameters
from std_msgs.msg import String

ACTION = names.CALIBRATE
MEASUREMENTS_TOPIC = names.MEASUREMENTS
APPLY_SERVICE = names.APPLY_PARAMETERS
#: Largest iteration cap a goal may ask for.
MAX_ITERATIONS = 10000

#: The node's ROS parameters (all read-only, checked at start): the machine family's nominal
#: geometry and limits (as the controller's) and the fit's settings.
PARAMS = MODEL_PARAMS + (
    Param('key_file', '', "hand-off key file (mode 0600) shared with the controller; '' = "
          '$RPS_CALIB_HANDOFF_KEY or ~/.local/state/rps_calib/handoff.key (namespace NS: '
          '.../rps_calib/namespaces/NS/handoff.key). Loaded at start '
          'if present (an unsafe file stops the node), else at the first apply'),
    Param('default_max_iterations', 100, 'iteration cap of a goal with max_iterations = 0',
          1, MAX_ITERATIONS),
    Param('z_weight', 10.0, '[1] weight of the probe-contact (F_z = plane) residuals '
          'relative to the table x, y residuals', 0.0, 1000.0, low_open=True),
    Param('apply_timeout', 10.0, "[s] wait for the controller's apply service, and again for "
          'its answer', 0.0, 300.0, low_open=True),
    Param('iteration_pause', 0.0, '[s] pause after each solver iteration, to watch progress '
          '(0 = none)', 0.0, 10.0),
    Param('measurement_depth', 10000, 'queue depth (records) of the /rps/measurements '
          'subscription', 1, 1000000),
)
HELP = help_text('calibration', __doc__.split('\n\nThe parameters')[0], PARAMS)
_R = Calibrate.Result


class GoalError(Exception):
    """A goal that cannot be carried out: a Calibrate result code and the reason."""

    def __init__(self, code, message):
        super().__init__(message)
        self.code = code


class LiveRecords:
    """The ``/rps/measurements`` records received, per campaign id (thread-safe, in memory;
    not the controller's :class:`~rps_calib.handoff.campaign_store.CampaignStore`).

    Campaigns are kept in order of their first record; within a campaign, records by
    ``index``; a record whose index was seen before replaces the earlier one.
    """

    def __init__(self):
        self._lock = threading.Lock()
        self._campaigns = {}

    def add(self, msg):
        """Keep one ``Measurement`` message."""
        with self._lock:
            self._campaigns.setdefault(msg.campaign_id, {})[int(msg.index)] = msg

    def campaign_ids(self):
        """Campaign ids in order of their first record."""
        with self._lock:
            return list(self._campaigns)

    def messages(self, campaign_id=''):
        """Records of ``campaign_id`` ('' = every campaign, one after the other), by index."""
        with self._lock:
            ids = list(self._campaigns) if not campaign_id else [campaign_id]
            return [self._campaigns[c][i] for c in ids if c in self._campaigns
                    for i in sorted(self._campaigns[c])]

    def __len__(self):
        with self._lock:
            return sum(len(c) for c in self._campaigns.values())


def options_from_goal(goal, default_max_iterations, z_weight, qualification=None):
    """The :class:`IdentificationOptions` a goal asks for.

    Parameters
    ----------
    goal : Calibrate.Goal
    default_max_iterations : int
        Used when ``goal.max_iterations`` is 0.
    z_weight : float
        Weight of the z residuals (node parameter), dimensionless.
    qualification : Qualification, optional
        The controller's qualification (``/rps/qualification``): its z weight replaces
        ``z_weight`` and the result records it.

    Raises
    ------
    GoalError
        INVALID_GOAL, naming the field: unknown or repeated parameter names, an
        iteration cap above :data:`MAX_ITERATIONS`.
    """
    subset = [str(n) for n in goal.parameter_subset]
    unknown = [n for n in subset if n not in PARAM_INDEX]
    if unknown:
        raise GoalError(_R.INVALID_GOAL, f'parameter_subset: unknown names {unknown} '
                        f'(known: {" ".join(PARAM_NAMES)})')
    repeated = sorted({n for n in subset if subset.count(n) > 1})
    if repeated:
        raise GoalError(_R.INVALID_GOAL, f'parameter_subset: {repeated} given more than once')
    iterations = int(goal.max_iterations) or int(default_max_iterations)
    if iterations > MAX_ITERATIONS:
        raise GoalError(_R.INVALID_GOAL, f'max_iterations: {iterations}, at most '
                        f'{MAX_ITERATIONS}')
    if qualification is not None:
        z_weight = qualification.z_weight
    # The node predicts the accuracy itself (predict_fit, with the node's geometry).
    return IdentificationOptions(
        robust=bool(goal.robust), parameters=tuple(subset) or None, max_iterations=iterations,
        z_weight=float(z_weight), predict_accuracy=False,
        qualification=None if qualification is None else qualification.to_dict())


def records_from_goal(goal, live):
    """The measurement set (mm) a goal names: a bag, or the records in ``live``
    (:class:`LiveRecords`).

    Raises
    ------
    GoalError
        INVALID_GOAL for a path that is not a readable bag or records that fail the
        measurement-set checks; NO_DATA when there is no record (of that campaign) or
        no pose record.
    """
    campaign = str(goal.campaign_id)
    if goal.bag_path:
        path = os.path.expanduser(str(goal.bag_path))
        if not is_bag_dir(path):
            raise GoalError(_R.INVALID_GOAL, f'bag_path: {path} is not a bag directory')
        try:
            records = read_measurements(path, campaign or None)
        except BagError as exc:
            code = _R.NO_DATA if 'no measurement record' in str(exc) else _R.INVALID_GOAL
            raise GoalError(code, f'bag_path: {exc}') from None
    else:
        messages = live.messages(campaign)
        if not messages:
            known = live.campaign_ids()
            which = f'of campaign {campaign!r} ' if campaign else ''
            raise GoalError(_R.NO_DATA, f'no live record {which}received on '
                            f'{MEASUREMENTS_TOPIC} (campaigns: {known or "none"})')
        try:
            records = measurements_from_msgs(messages, comments=[f'live campaign: {campaign}'])
        except ValueError as exc:
            raise GoalError(_R.INVALID_GOAL, f'records: {exc}') from None
    if records.n_poses == 0:
        raise GoalError(_R.NO_DATA, f'{len(records)} records, none of them a pose record')
    return records


def goal_source(goal):
    """Provenance text of a goal's records."""
    campaign = goal.campaign_id or 'all campaigns'
    if goal.bag_path:
        return f'calibration of bag {goal.bag_path} ({campaign})'
    return f'calibration of live records ({campaign})'


def new_set_id(now_ns):
    """A fresh parameter set id: ``calibration-<UTC time>-<6 hex>``."""
    stamp = datetime.fromtimestamp(now_ns * 1e-9, timezone.utc).strftime('%Y%m%dT%H%M%SZ')
    return f'calibration-{stamp}-{secrets.token_hex(3)}'


def _m(value_mm):
    """mm -> m, None and NaN kept as NaN."""
    return math.nan if value_mm is None else float(value_mm) * M_PER_MM


def prediction_si(prediction):
    """``(planes, p50, p95)``, lists in m, of an AccuracyPrediction (NaN for None)."""
    if prediction is None:
        return [], [], []
    planes = prediction.planes
    return ([_m(p.plane_z) for p in planes], [_m(p.p50) for p in planes],
            [_m(p.p95) for p in planes])


def si_report(identification, set_id, source, prediction=None):
    """The fit as a JSON-able dict in SI units (m, m², rad), for ``report_json``.

    :meth:`~rps_calib.calibration.identification.types.IdentificationResult.to_dict` (mm,
    deg) is the result's one serialization; this is it with the lengths in metres and
    the parameters in message units. Directions (``unidentifiable``, ``weakest``) keep
    the library's expressions and coefficients, which are dimensionless ratios of file
    units (mm, deg).
    """
    r = identification
    d = r.to_dict()
    ident = d['identifiability']

    def directions(items):
        return [{k: v for k, v in item.items() if k != 'vector'} for item in items]

    return {
        'units': 'SI (m, m^2, rad); direction coefficients in file units (mm, deg)',
        'id': set_id, 'source': source,
        **{k: d[k] for k in ('status', 'message', 'records', 'fitted', 'iterations',
                             'evaluations')},
        'cost': d['cost'] * M_PER_MM ** 2, 'sigma': _m(d['sigma_mm']),
        'parameters': dict(zip(PARAM_NAMES, vector_to_si(r.parameters.values))),
        'std_devs': dict(zip(PARAM_NAMES, vector_to_si(r.std))),
        'residuals': {k.removesuffix('_mm'): _m(v) for k, v in d['residuals'].items()},
        'identifiability': {
            'rank': ident['rank'], 'structural_rank': r.structural_rank,
            'condition_number': ident['condition_number'],
            'singular_values': ident['singular_values'],
            'unidentifiable': directions(ident['unidentifiable']),
            'weakest': directions(ident['weakest'])},
        'correlations': d['correlations'],
        'rejected': [{'label': item['label'], 'residual': [_m(v) for v in item['residual_mm']],
                      'score': item['score']} for item in d['rejected']],
        'prediction': None if prediction is None else {
            'method': prediction.to_dict()['method'], 'meaning': MEANING,
            'confidence': prediction.confidence, 'samples': prediction.samples,
            'worst_bound': _m(prediction.worst),
            'planes': [{'plane_z': _m(p.plane_z), 'p50': _m(p.p50), 'p95': _m(p.p95),
                        'bound': _m(p.bound), 'targets': p.targets, 'failed': p.failed}
                       for p in prediction.planes]},
        'elapsed_s': d['elapsed_s'],
        # The qualification the weights came from (/rps/qualification); None: z_weight.
        'qualification': None if not d.get('qualification') else {
            'id': d['qualification']['id'], 'z_weight': d['qualification']['z_weight'],
            'campaign_noise': _m(d['qualification']['campaign_noise_mm']),
            'z_noise': _m(d['qualification']['z_noise_mm'])},
    }


def parameter_record(identification, set_id, source, created_ns, prediction=None):
    """The identified set as a :class:`ParameterRecord` (mm, rad) with its summary (SI).

    Its ``predicted_max_error`` is ``prediction.worst`` (the largest bound at the
    prediction's confidence over its planes,
    :attr:`~rps_calib.calibration.accuracy.prediction.AccuracyPrediction.worst`), mm; NaN
    without a prediction.
    """
    r = identification
    planes, p50, p95 = prediction_si(prediction)
    summary = {'units': 'SI', 'status': r.status, 'iterations': r.iterations,
               'max_residual': _m(r.max_xy), 'rms_z': _m(r.rms_z), 'rank': r.rank,
               'condition_number': r.condition_number,
               'unidentifiable': [d['expression'] for d in r.unidentifiable],
               'rejected_records': [d['label'] for d in r.rejected],
               'planes': planes, 'predicted_p50': p50, 'predicted_p95': p95}
    worst = math.nan if prediction is None else prediction.worst
    return ParameterRecord(params=r.parameters, id=set_id, source=source,
                           created_ns=int(created_ns), std_devs=r.std,
                           rms_residual=r.rms_xy, predicted_max_error=worst,
                           record_count=r.n_records, summary=summary)


def fill_result(result, identification, record, prediction=None):
    """Copy a fit into a ``Calibrate.Result`` (SI units); returns ``result``.

    The error code is SUCCESS for a converged fit, FAILED when the iteration cap
    stopped it and CANCELED when cancelled; the caller overrides it for apply outcomes.
    """
    r = identification
    result.parameters = record_to_msg(record)
    result.iterations = int(r.iterations)
    result.rms_residual = _m(r.rms_xy)
    result.max_residual = _m(r.max_xy)
    result.condition_number = float(r.condition_number)
    result.unidentifiable = [d['expression'] for d in r.unidentifiable]
    result.rejected_records = [d['label'] for d in r.rejected]
    result.planes, result.predicted_p50, result.predicted_p95 = prediction_si(prediction)
    result.report_json = json.dumps(si_report(r, record.id, record.source, prediction))
    if r.status == 'converged':
        result.error_code, result.error_string = _R.SUCCESS, ''
    elif r.status == 'cancelled':
        result.error_code, result.error_string = _R.CANCELED, 'canceled during the fit'
    else:
        result.error_code, result.error_string = _R.FAILED, r.message
    return result


class CalibrationServer(Node):
    """Identifies parameters from measurement records; optionally hands them on signed."""

    def __init__(self):
        super().__init__('calibration')
        values = declare_all(self, PARAMS)
        self.key_path = values['key_file'] or str(names.default_key_file(self.get_namespace()))
        self.default_max_iterations = values['default_max_iterations']
        self.z_weight = values['z_weight']
        self.geometry, self.limits = model_from_params(values)
        self.apply_timeout = values['apply_timeout']
        self.iteration_pause = values['iteration_pause']
        self.measurement_depth = values['measurement_depth']
        self.key = None
        if os.path.lexists(self.key_path):
            self.key = handoff.load_key(self.key_path)
        else:
            self.get_logger().warn(f'no hand-off key at {self.key_path} yet: goals with apply '
                                   'will load it when they need it')
        self.store = LiveRecords()
        #: One goal at a time over /rps/calibrate and /rps/auto_calibrate.
        self.single_goal = SingleGoal(self.get_logger())
        self.group = ReentrantCallbackGroup()
        self.measurement_subscription = self.create_subscription(
            Measurement, MEASUREMENTS_TOPIC, self.measurement_callback,
            qos.reliable(self.measurement_depth),
            callback_group=MutuallyExclusiveCallbackGroup())
        #: The controller's qualification (/rps/qualification), None until one is published.
        self.qualification = None
        self.qualification_gate = None
        self.create_subscription(String, names.QUALIFICATION, self.qualification_callback,
                                 LATCHED, callback_group=MutuallyExclusiveCallbackGroup())
        self.apply_client = self.create_client(ApplyParameters, APPLY_SERVICE,
                                               callback_group=self.group)
        self.action_server = serve_action(
            self, Calibrate, ACTION, self.execute_callback, self.single_goal,
            goal_callback=self.goal_callback, cancel_callback=self.cancel_callback,
            callback_group=self.group)
        self.auto_calibration = AutoCalibration(self, new_set_id, parameter_record)
        self.get_logger().info(f'ready: {self.resolve_service_name(ACTION)}, records from '
                               f'{self.resolve_topic_name(MEASUREMENTS_TOPIC)}, '
                               f'hand-off key {self.key_path}')

    # -- callbacks ----------------------------------------------------------------------------

    def measurement_callback(self, msg):
        """Keep a live record."""
        self.store.add(msg)

    def qualification_callback(self, msg):
        """Keep the controller's latest qualification; anything else is logged and ignored.

        With the hand-off key (loaded here if it appeared after the start) only a document
        the controller signed (:class:`~rps_calib.handoff.DocumentGate`: purpose
        ``qualification``, a signing stamp later than the adopted one's) is adopted: the
        qualification sets the z weight of every later fit. Without a key every readable
        one is adopted, UNVERIFIED (as the kinematics node adopts active sets).
        """
        try:
            data = json.loads(msg.data)
            if self.key is None and os.path.lexists(self.key_path):
                self.key = handoff.load_key(self.key_path)
            if self.key is not None:
                if self.qualification_gate is None:
                    self.qualification_gate = handoff.DocumentGate(self.key)
                verdict = self.qualification_gate.check(data)
                if not verdict.ok:
                    raise ValueError(f'{verdict.code}: {verdict.message} (only the '
                                     "controller's signed qualification is adopted)")
            qualification = Qualification.from_dict(
                data.get('qualification') if isinstance(data, dict) else data)
        except (ValueError, TypeError) as exc:
            self.get_logger().error(f'ignored a qualification on /rps/qualification: '
                                    f'{clip_text(str(exc))}')
            return
        if self.key is not None:
            self.qualification_gate.adopted(data)
        self.qualification = qualification
        self.get_logger().info(f'qualification {qualification.id}: z weight '
                               f'{qualification.z_weight:.4g}'
                               + ('' if self.key is not None else ' UNVERIFIED (no hand-off '
                                  f'key at {self.key_path})'))

    def goal_callback(self, goal):
        """Accept a goal only when no other one is running."""
        return self.single_goal.accept(
            f'rejected a calibration goal ({goal_source(goal)}): another calibration '
            'is running; one goal at a time')

    def cancel_callback(self, goal_handle):
        """Accept every cancel request; the fit stops at its next iteration."""
        self.get_logger().info('cancel requested: stopping at the next iteration')
        return CancelResponse.ACCEPT

    def execute_callback(self, goal_handle):
        """Run one calibration goal to its result."""
        result = Calibrate.Result()
        self._execute(goal_handle, result)      # an exception: serve_action's failure result
        if not self.context.ok():
            # Shutting down (Ctrl-C): the goal's state and result can no longer be sent.
            self.get_logger().info(f'shutting down; the goal ended with {result.error_code}: '
                                   f'{result.error_string}')
            return result
        end_goal(goal_handle, result.error_code, _R.SUCCESS, _R.CANCELED)
        if result.error_code == _R.SUCCESS:
            self.get_logger().info(f'goal done: {result.parameters.id}')
        else:
            self.get_logger().warn(f'goal done: error_code {result.error_code}: '
                                   f'{result.error_string}')
        return result

    # -- work ---------------------------------------------------------------------------------

    def _execute(self, goal_handle, result):
        goal = goal_handle.request
        source = goal_source(goal)
        self.get_logger().info(f'calibrating: {source}, robust={goal.robust}, '
                               f'subset={list(goal.parameter_subset) or "all"}, '
                               f'apply={goal.apply}')
        try:
            options = options_from_goal(goal, self.default_max_iterations, self.z_weight,
                                        self.qualification)
            records = records_from_goal(goal, self.store)
        except (GoalError, ValueError) as exc:
            result.error_code = getattr(exc, 'code', _R.INVALID_GOAL)
            result.error_string = str(exc)
            return
        if goal_handle.is_cancel_requested:
            result.error_code, result.error_string = _R.CANCELED, 'canceled before the fit'
            return
        feedback = Calibrate.Feedback()

        def on_iteration(iteration, cost, rms):
            feedback.iteration = int(iteration)
            feedback.cost = float(cost) * M_PER_MM ** 2
            feedback.rms_residual = float(rms) * M_PER_MM
            goal_handle.publish_feedback(feedback)
            deadline = time.monotonic() + self.iteration_pause
            while time.monotonic() < deadline and self.context.ok():
                time.sleep(min(0.02, self.iteration_pause))
            # Stop on a cancel request, and when the node shuts down (Ctrl-C).
            return not goal_handle.is_cancel_requested and self.context.ok()

        try:
            identification = identify(records, options, callback=on_iteration,
                                      geometry=self.geometry, limits=self.limits)
        except CalibrationDataError as exc:
            result.error_code = _R.NOT_IDENTIFIABLE
            result.error_string = str(exc)
            return
        prediction = predict_fit(identification, records, z_weight=options.z_weight,
                                 geometry=self.geometry)
        now = self.get_clock().now().nanoseconds
        record = parameter_record(identification, new_set_id(now), source, now, prediction)
        fill_result(result, identification, record, prediction)
        if result.error_code == _R.SUCCESS and identification.rank == 0:
            result.error_code = _R.NOT_IDENTIFIABLE
            result.error_string = 'no parameter direction is identifiable from the records'
        if result.error_code != _R.SUCCESS or not goal.apply:
            return
        if goal_handle.is_cancel_requested:
            result.error_code, result.error_string = _R.CANCELED, 'canceled before apply'
            return
        accepted, reason = self._apply(record)
        if accepted:
            self.get_logger().info(f'controller accepted {record.id}')
        else:
            result.error_code, result.error_string = _R.APPLY_REFUSED, reason

    def _apply(self, record):
        """Sign ``record`` and call the controller; return (accepted, reason if not)."""
        try:
            if self.key is None:
                self.key = handoff.load_key(self.key_path)
        except handoff.KeyFileError as exc:
            return False, f'not applied, cannot sign: {exc}'
        if not wait_for_server(self.apply_client, self.apply_timeout):
            return False, (f'not applied: {self.apply_client.service_name} not available within '
                           f'{self.apply_timeout:g} s')
        request = ApplyParameters.Request()
        request.parameters = sign_msg(record_to_msg(record), self.key)
        # Sent once: a hand-off is not idempotent (the controller may refuse a replay).
        response = call_service(self.apply_client, request, self.apply_timeout)
        if response is None:
            return False, (f'not applied: {self.apply_client.service_name} gave no answer within '
                           f'{self.apply_timeout:g} s')
        if response.accepted and response.active_id == record.id:
            return True, ''
        if response.accepted:
            return False, (f'controller accepted {record.id} but reports {response.active_id} '
                           'as active')
        return False, f'controller refused {record.id}: {response.error_string}'

    def destroy_node(self):
        """Destroy the action servers, then the node."""
        self.action_server.destroy()
        self.auto_calibration.destroy()
        super().destroy_node()


def main(args=None):
    """Entry point of the ``calibration`` executable; ``--help`` prints usage without ROS."""
    return run_node(CalibrationServer, 'calibration', HELP, args=args)


if __name__ == '__main__':
    sys.exit(main())
