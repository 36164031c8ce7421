"""The demo's ROS 2 client: drives the node suite over DDS like an operator's tool would.

One rclpy node (``rps_demo``) with action clients for
``/rps/collect_measurements``, ``/rps/calibrate``, ``/rps/qualify`` and
``/rps/acceptance_test``, clients of the recorder
services, and subscriptions to ``/rps/measurements`` and the latched
``/rps/kinematic_parameters``. An executor spins it on a background thread;
every public method blocks with a timeout and raises :class:`DemoError`
(naming the step) instead of hanging.

Units: messages carry SI (m, rad); this module's arguments and results are
in mm and degrees, like the rest of the CLI.
"""
import json
import threading
import time

import rclpy
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from std_srvs.srv import Trigger

from rps_calib import handoff
from rps_calib.io.bag.campaign import measurement_set_from_messages
from rps_calib.model.bounds import clip_text
from rps_calib.nodes.qos import LATCHED, RECORDS
from rps_calib.nodes.compat import (DISCOVERY_SETTLE, join_executor_pool, LockedActionClient,
                                    PeerGone, run_goal, SpinThread, wait_for_server,
                                    wait_future)
from rps_calib.model.units import M_PER_MM, MM_PER_M
from rps_calib.nodes.conversions import record_from_msg, verify_active_set
from rps_calib.suite import names
from rps_calib_msgs.action import (AcceptanceTest, AutoCalibrate, Calibrate,
                                   CollectMeasurements, Qualify)
from rps_calib_msgs.msg import KinematicParameters, Measurement
from rps_calib_msgs.srv import StartRecording


class DemoError(RuntimeError):
    """A demo step failed (its message names the step and why)."""


class DemoClient(Node):
    """Operator-side client of the node suite.

    Parameters
    ----------
    progress : callable(str), optional
        Receives one line per event worth showing (pose measured, LM iteration).
    key : bytes, optional
        The hand-off key: only parameter sets the controller signed with it are taken as
        the active set (:class:`rps_calib.handoff.ActiveSetGate`); others are reported
        through ``progress`` and ignored. None: every set published is taken.
    namespace : str
        The suite's ROS namespace (the client's names resolve in it).
    name : str
        ROS node name (``rps-calib live`` gives each process its own).
    """

    def __init__(self, progress=None, key=None, namespace='/', name='rps_demo'):
        super().__init__(name, namespace=namespace)
        self._progress = progress or (lambda line: None)
        self._gate = None if key is None else handoff.ActiveSetGate(key)
        self._lock = threading.Lock()
        self._records = {}
        self._active = None
        self._collect = LockedActionClient(self, CollectMeasurements,
                                           names.COLLECT_MEASUREMENTS)
        self._calibrate = LockedActionClient(self, Calibrate, names.CALIBRATE)
        self._auto = LockedActionClient(self, AutoCalibrate, names.AUTO_CALIBRATE)
        self._qualify = LockedActionClient(self, Qualify, names.QUALIFY)
        self._acceptance = LockedActionClient(self, AcceptanceTest, names.ACCEPTANCE_TEST)
        self._start = self.create_client(StartRecording, names.RECORDER_START)
        self._stop = self.create_client(Trigger, names.RECORDER_STOP)
        self.create_subscription(Measurement, names.MEASUREMENTS, self._measurement_callback,
                                 RECORDS)
        self.create_subscription(KinematicParameters, names.KINEMATIC_PARAMETERS,
                                 self._parameters_callback, LATCHED)
        self._executor = MultiThreadedExecutor(num_threads=2)
        self._executor.add_node(self)
        self._spinner = SpinThread(self._executor, 'demo client spin')

    def _measurement_callback(self, msg):
        with self._lock:
            self._records.setdefault(msg.campaign_id, {})[msg.index] = msg

    def _parameters_callback(self, msg):
        with self._lock:
            if self._gate is not None:
                verdict, fields = verify_active_set(self._gate, msg)
                if not verdict.ok:
                    self._progress(f'demo: ignored parameter set {clip_text(msg.id, 60)!r} '
                                   f'on /rps/kinematic_parameters: {verdict.message}')
                    return
                self._gate.adopted(fields)
            self._active = msg

    def close(self):
        """Stop the executor (its thread out of rclpy, see SpinThread) and destroy the node."""
        self._spinner.stop(2.0)
        self._executor.shutdown()
        if join_executor_pool(self._executor, 2.0):
            self.destroy_node()

    # -- waiting -------------------------------------------------------------------------------
    def wait_ready(self, timeout=60.0):
        """Wait until every server of the suite answers and a parameter set is published."""
        deadline = time.monotonic() + timeout
        # Discovered one after the other, settled once for all (not 0.3 s per server).
        for kind, name, client in (('action server', names.COLLECT_MEASUREMENTS, self._collect),
                                   ('action server', names.CALIBRATE, self._calibrate),
                                   ('action server', names.AUTO_CALIBRATE, self._auto),
                                   ('service', names.RECORDER_START, self._start),
                                   ('service', names.RECORDER_STOP, self._stop)):
            if not wait_for_server(client, max(deadline - time.monotonic(), 0.1), settle=0.0):
                raise DemoError(f'waiting for the suite: {kind} {name} did not appear '
                                f'within {timeout:.0f} s')
        time.sleep(DISCOVERY_SETTLE)
        self.active_parameters(timeout=max(deadline - time.monotonic(), 0.1))

    def active_parameters(self, timeout=10.0, not_id=None):
        """The controller's latched parameter set (KinematicParameters message).

        Parameters
        ----------
        timeout : float
            Seconds to wait, s.
        not_id : str, optional
            Wait for a set whose id differs from this one.
        """
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                active = self._active
            if active is not None and active.id != not_id:
                return active
            time.sleep(0.05)
        raise DemoError(f'no parameter set on /rps/kinematic_parameters within {timeout:.0f} s'
                        + (f' other than {not_id!r}' if not_id else ''))

    def _wait_future(self, future, timeout, what):
        if not wait_future(future, timeout):
            raise DemoError(f'{what}: no answer within {timeout:.0f} s')
        return future.result()

    # -- campaigns -----------------------------------------------------------------------------
    def collect(self, campaign_id, design, timeout=600.0):
        """Run ``/rps/collect_measurements`` for a pose design and return its records.

        Parameters
        ----------
        campaign_id : str
            Campaign id (unique per run).
        design : PoseDesign
            Planes (mm) and axis tilt/azimuth (rad inside the design).
        timeout : float
            Seconds for the whole campaign.

        Returns
        -------
        (MeasurementSet, result)
            The records published for the campaign (mm, labels ``campaign:index``)
            and the action result (failed poses and reasons).
        """
        goal = CollectMeasurements.Goal()
        goal.campaign_id = campaign_id
        goal.plane_z = [float(z) * M_PER_MM for z in design.plane_z]
        goal.tilt = [float(t) for t in design.tilt]
        goal.azimuth = [float(a) for a in design.azimuth]

        def feedback(msg):
            self._progress(f'  {msg.feedback.status}')

        result = self._run_goal(self._collect, goal, feedback, timeout,
                                f'campaign {campaign_id}')
        if result.error_code not in (CollectMeasurements.Result.SUCCESSFUL,
                                     CollectMeasurements.Result.PARTIAL):
            raise DemoError(f'campaign {campaign_id}: error {result.error_code}: '
                            f'{result.error_string}')
        records = self._campaign_records(campaign_id, result.records, timeout=10.0)
        return records, result

    def _campaign_records(self, campaign_id, count, timeout):
        deadline = time.monotonic() + timeout
        while True:
            with self._lock:
                got = dict(self._records.get(campaign_id, {}))
            if len(got) >= count:
                break
            if time.monotonic() > deadline:
                raise DemoError(f'campaign {campaign_id}: the controller reported {count} '
                                f'records, /rps/measurements delivered {len(got)}')
            time.sleep(0.05)
        messages = [got[i] for i in sorted(got)]
        return measurement_set_from_messages(messages, comments=[f'campaign: {campaign_id}'])

    def calibrate(self, campaign_id='', bag_path='', apply=True, robust=False, timeout=300.0):
        """Run ``/rps/calibrate``; return the action result (raises on a non-SUCCESS code)."""
        goal = Calibrate.Goal()
        goal.campaign_id = campaign_id
        goal.bag_path = str(bag_path)
        goal.apply = bool(apply)
        goal.robust = bool(robust)

        def feedback(msg):
            fb = msg.feedback
            self._progress(f'  LM iteration {fb.iteration}: cost {fb.cost * 1e6:.6g} mm^2, '
                           f'RMS residual {fb.rms_residual * MM_PER_M:.4f} mm')

        result = self._run_goal(self._calibrate, goal, feedback, timeout, 'calibration')
        if result.error_code != Calibrate.Result.SUCCESS:
            raise DemoError(f'calibration: error {result.error_code}: {result.error_string}')
        return result

    def auto_calibrate(self, target_mm, apply=True, pose_budget=0, batch_size=0,
                       timeout=900.0):
        """Run ``/rps/auto_calibrate``; return ``(result, records)``.

        Parameters
        ----------
        target_mm : float
            Required grid maximum focus error on every plane, mm.
        apply : bool
            Hand the set to the controller when the target is proven.
        pose_budget, batch_size : int
            Most pose records, poses per batch (0 = the node's defaults).
        timeout : float
            Seconds for the whole job.

        Returns
        -------
        (result, MeasurementSet)
            The action result (raises unless SUCCESS or NOT_PROVEN) and the records of its
            campaign as published on ``/rps/measurements`` (mm).
        """
        R = AutoCalibrate.Result
        goal = AutoCalibrate.Goal(target=float(target_mm) * M_PER_MM, apply=bool(apply),
                                  pose_budget=int(pose_budget), batch_size=int(batch_size))

        def feedback(msg):
            fb = msg.feedback
            planes = ', '.join(f'{z * MM_PER_M:g} mm {a * MM_PER_M:.3f}/{b * MM_PER_M:.3f}'
                               for z, a, b in zip(fb.planes, fb.predicted_p50,
                                                  fb.predicted_p95))
            self._progress(f'  batch {fb.batch}: {fb.poses} poses, predicted p50/p95 '
                           f'{planes}, RMS residual {fb.rms_residual * MM_PER_M:.3f} mm'
                           + (' -> proven' if fb.proven else ''))

        result = self._run_goal(self._auto, goal, feedback, timeout, 'auto calibration')
        if result.error_code not in (R.SUCCESS, R.NOT_PROVEN):
            raise DemoError(f'auto calibration: error {result.error_code}: '
                            f'{result.error_string}')
        records = self._campaign_records(result.campaign_id, result.records, timeout=10.0)
        return result, records

    # -- quality ------------------------------------------------------------------------------
    def qualify(self, repeats=10, timeout=300.0):
        """Run ``/rps/qualify`` (default pose); return the qualification (dict, mm)."""
        def feedback(msg):
            self._progress(f'  {msg.feedback.status}')

        result = self._run_goal(self._qualify, Qualify.Goal(repeats=int(repeats)), feedback,
                                timeout, 'qualification')
        if result.error_code != Qualify.Result.SUCCESSFUL:
            raise DemoError(f'qualification: error {result.error_code}: '
                            f'{result.error_string}')
        return json.loads(result.qualification_json)['qualification']

    def acceptance_test(self, planes=(), cycles=5, timeout=600.0):
        """Run ``/rps/acceptance_test`` of the active set on ``planes`` (mm; empty: both)
        with ``cycles`` per pose; return the result as the report's dict (mm)."""
        goal = AcceptanceTest.Goal(plane_z=[float(z) * M_PER_MM for z in planes],
                                   cycles=int(cycles))

        def feedback(msg):
            fb = msg.feedback
            self._progress(f'  acceptance {fb.cycle + 1}/{fb.cycle_count}: {fb.status}')

        result = self._run_goal(self._acceptance, goal, feedback, timeout, 'acceptance test')
        if result.error_code != AcceptanceTest.Result.SUCCESSFUL:
            raise DemoError(f'acceptance test: error {result.error_code}: '
                            f'{result.error_string}')
        return json.loads(result.report_json)

    def _run_goal(self, client, goal, feedback, timeout, what):
        """The goal's result; DemoError when rejected, unanswered or its server dies
        (:func:`~rps_calib.nodes.compat.run_goal`)."""
        try:
            outcome = run_goal(client, goal, timeout, what, self.context, feedback=feedback)
        except PeerGone as exc:
            raise DemoError(str(exc)) from None
        if not outcome.accepted:
            raise DemoError(f'{what}: goal rejected by the server')
        return outcome.result

    # -- recording -----------------------------------------------------------------------------
    def start_recording(self, bag_name, timeout=20.0):
        """Start the recorder; return the bag directory it writes."""
        request = StartRecording.Request()
        request.bag_name = bag_name
        response = self._wait_future(self._start.call_async(request), timeout,
                                     'starting the recorder')
        if not response.success:
            raise DemoError(f'starting the recorder: {response.message}')
        return response.path

    def stop_recording(self, timeout=20.0):
        """Stop the recorder; return its message (bag path and counts)."""
        response = self._wait_future(self._stop.call_async(Trigger.Request()), timeout,
                                     'stopping the recorder')
        if not response.success:
            raise DemoError(f'stopping the recorder: {response.message}')
        return response.message


def parameter_set_from_message(msg):
    """The :class:`~rps_calib.model.parameters.ParameterSet` of a KinematicParameters message."""
    return record_from_msg(msg).params


def init(args=None, sigint=True):
    """``rclpy.init`` (Jazzy: not a context manager).

    ``sigint=False`` leaves SIGINT to Python (KeyboardInterrupt in the main thread, the
    context stays up): ``rps-calib live`` then cancels its goal over DDS before exiting.
    """
    rclpy.init(args=args, signal_handler_options=(SignalHandlerOptions.ALL if sigint
                                                  else SignalHandlerOptions.NO))


def shutdown():
    """``rclpy.try_shutdown``."""
    rclpy.try_shutdown()
