"""``rps-calib live``'s ROS 2 side: the demo's client, extended to drive any running suite.

:class:`LiveClient` is :class:`~rps_calib.demo.client.DemoClient` (the same action clients
and latched subscriptions) plus what an integrator needs on a suite started by
``rps-calib up``: a bounded wait for each server (:class:`Unreachable` when it does not
appear), a goal that Ctrl-C cancels over DDS (:class:`Interrupted`, with the server's
result after the cancel), the controller's history, apply and rollback services (both
requests signed with the hand-off key like the calibration server's and the controller's
own), and a look at the graph (the nodes of the namespace, who serves the operator's
align action, the latched qualification and driver statistics).

Units: messages carry SI (m, rad); this module's arguments and results are in mm and
degrees, like the CLI.
"""
import json
import os
import time

from rclpy.action.graph import get_action_server_names_and_types_by_node
from std_msgs.msg import String

from rps_calib import handoff
from rps_calib.model.units import MM_PER_M
from rps_calib.demo.client import DemoClient, DemoError
from rps_calib.handoff.parameter_store import ParameterRecord
from rps_calib.nodes.compat import (call_service, DISCOVERY_SETTLE, GOAL_RETRY,
                                    wait_for_server)
from rps_calib.nodes.conversions import sign_msg, sign_rollback, record_to_msg, time_to_ns
from rps_calib.nodes.qos import LATCHED
from rps_calib.suite import names
from rps_calib.suite.process_group import SYSTEM_NODES
from rps_calib_msgs.action import (AcceptanceTest, AutoCalibrate, Calibrate,
                                   CollectMeasurements, Qualify)
from rps_calib_msgs.srv import ApplyParameters, GetParameterHistory, RollbackParameters

#: Longest wait for the result after a cancel request, s.
CANCEL_TIMEOUT = 30.0
#: Longest wait for the suite's nodes to be discovered once the controller answers, s.
NODE_DISCOVERY = 5.0
#: Longest wait for a service answer (history, apply, rollback), s.
SERVICE_TIMEOUT = 10.0


#: Per goal kind: the action and the names of its error codes, first the success, then
#: the one for bad input (exit 2 in the CLI); every other code is the machine saying no.
KINDS = {
    'campaign': (CollectMeasurements, ('SUCCESSFUL', 'INVALID_GOAL', 'PARTIAL', 'CANCELED',
                                       'FAILED', 'INTERNAL_ERROR')),
    'qualify': (Qualify, ('SUCCESSFUL', 'INVALID_GOAL', 'FAILED', 'CANCELED',
                          'INTERNAL_ERROR')),
    'calibrate': (Calibrate, ('SUCCESS', 'INVALID_GOAL', 'NO_DATA', 'NOT_IDENTIFIABLE',
                              'CANCELED', 'APPLY_REFUSED', 'FAILED', 'INTERNAL_ERROR')),
    'auto-calibrate': (AutoCalibrate, ('SUCCESS', 'INVALID_GOAL', 'NOT_PROVEN', 'CANCELED',
                                       'COLLECT_FAILED', 'APPLY_REFUSED', 'FAILED',
                                       'INTERNAL_ERROR')),
    'acceptance': (AcceptanceTest, ('SUCCESSFUL', 'INVALID_GOAL', 'NOT_QUALIFIED', 'FAILED',
                                    'CANCELED', 'INTERNAL_ERROR')),
}


def outcome(kind, result):
    """``(exit status, code name)`` of a goal's result: 0 success, 2 bad input, 1 other."""
    action, codes = KINDS[kind]
    by_value = {getattr(action.Result, name): name for name in codes}
    name = by_value.get(result.error_code, f'code {result.error_code}')
    return (0 if name == codes[0] else 2 if name == codes[1] else 1), name


class Unreachable(DemoError):
    """A server of the suite did not appear within the wait (the suite is not running)."""


class Refused(DemoError):
    """The suite answered no: a goal rejected, an error code, a refused hand-off."""


class Interrupted(DemoError):
    """Ctrl-C: the goal was canceled; ``result`` is the server's result (None if none came)."""

    def __init__(self, what, result):
        super().__init__(f'{what}: canceled (Ctrl-C)')
        self.result = result


class LiveClient(DemoClient):
    """Client of a running suite in ``namespace`` (see the module docstring).

    Parameters
    ----------
    namespace : str
        The suite's ROS namespace.
    wait : float
        Longest wait for each server the command needs to appear, s.
    progress : callable(str), optional
        Receives progress lines.
    key : bytes, optional
        Hand-off key: only active sets the controller signed with it are shown.
    """

    def __init__(self, namespace='/', wait=10.0, progress=None, key=None):
        super().__init__(progress=progress, key=key, namespace=namespace,
                         name=f'rps_calib_cli_{os.getpid()}')
        self.wait = float(wait)
        self._latest = {}
        self._apply = self.create_client(ApplyParameters, names.APPLY_PARAMETERS)
        self._rollback = self.create_client(RollbackParameters, names.ROLLBACK)
        self._history = self.create_client(GetParameterHistory, names.HISTORY)
        for topic in (names.QUALIFICATION, names.DRIVER_STATISTICS):
            self.create_subscription(String, topic, self._latched(topic), LATCHED)

    def _latched(self, topic):
        def callback(msg):
            with self._lock:
                self._latest[topic] = msg.data
        return callback

    # -- waiting ---------------------------------------------------------------------------
    def need(self, client, name, kind='action server'):
        """Wait up to :attr:`wait` s for ``client``'s server; raise :class:`Unreachable`."""
        if not wait_for_server(client, self.wait):
            raise Unreachable(f'{kind} {names.resolve(name, self.get_namespace())} did not '
                              f'appear within {self.wait:g} s: is the suite running '
                              f'(rps-calib up --namespace {self.get_namespace()})?')

    def _run_goal(self, client, goal, feedback, timeout, what):
        """Send ``goal`` and wait for its result; Ctrl-C cancels it (:class:`Interrupted`)."""
        self.need(client, client._action_name)
        handle = self._wait_future(client.send_goal_async(goal, feedback_callback=feedback),
                                   30.0, f'{what}: sending the goal')
        if not handle.accepted:
            raise Refused(f'{what}: goal rejected by the server (another goal runs there; '
                          'see its node log)')
        result = handle.get_result_async()
        try:
            return self._wait_future(result, timeout, what).result
        except KeyboardInterrupt:
            self._progress(f'{what}: Ctrl-C, canceling the goal')
            handle.cancel_goal_async()
            try:
                done = self._wait_future(result, CANCEL_TIMEOUT, f'{what}: cancel').result
            except DemoError:
                done = None
            raise Interrupted(what, done) from None

    def _call(self, client, request, name, what, retry=None):
        self.need(client, name, 'service')
        response = call_service(client, request, SERVICE_TIMEOUT, retry=retry)
        if response is None:
            where = names.resolve(name, self.get_namespace())
            raise Unreachable(f'{what}: no answer from {where} within {SERVICE_TIMEOUT:g} s')
        return response

    # -- goals -----------------------------------------------------------------------------
    def run(self, kind, timeout=3600.0, feedback=None, **fields):
        """Run one goal of ``kind`` (a key of :data:`KINDS`) with ``fields`` (SI, as the
        action's goal; None = the action's default); return its result (any error code).

        ``feedback(fb)`` receives each feedback message.
        """
        client = {'campaign': self._collect, 'qualify': self._qualify,
                  'calibrate': self._calibrate, 'auto-calibrate': self._auto,
                  'acceptance': self._acceptance}[kind]
        action = KINDS[kind][0]
        goal = action.Goal()
        for name, value in fields.items():
            if value is not None:
                setattr(goal, name, value)
        what = f'{kind} {goal.campaign_id}' if kind == 'campaign' else kind
        return self._run_goal(client, goal,
                              None if feedback is None else (lambda m: feedback(m.feedback)),
                              timeout, what)

    # -- the controller's parameter sets ---------------------------------------------------
    def history(self):
        """The sets the controller holds, oldest first: ``(rows, active_id)``, each row a
        dict of id, source and created (ns since the epoch)."""
        response = self._call(self._history, GetParameterHistory.Request(), names.HISTORY,
                              'history', retry=GOAL_RETRY)
        rows = [{'id': i, 'source': s, 'created_ns': time_to_ns(t)}
                for i, s, t in zip(response.ids, response.sources, response.created)]
        return rows, response.active_id

    def apply(self, params, set_id, source, key):
        """Sign a parameter set (mm, rad) with ``key`` and hand it to the controller.

        Returns the active id after the call; raises :class:`Refused` with the
        controller's reason.
        """
        record = ParameterRecord(params, set_id, source, handoff.now_ns())
        request = ApplyParameters.Request(parameters=sign_msg(record_to_msg(record), key))
        response = self._call(self._apply, request, names.APPLY_PARAMETERS, 'apply')
        if not response.accepted:
            raise Refused(f'the controller refused {set_id}: {response.error_string}')
        return response.active_id

    def rollback(self, set_id, key):
        """Reactivate history entry ``set_id`` (request signed with ``key``); return the
        active id; raises :class:`Refused` with the controller's reason."""
        request = sign_rollback(RollbackParameters.Request(id=set_id), key)
        response = self._call(self._rollback, request, names.ROLLBACK, 'rollback')
        if not response.success:
            raise Refused(f'the controller refused the rollback to {set_id}: '
                          f'{response.error_string}')
        return response.active_id

    # -- the graph -------------------------------------------------------------------------
    def status(self):
        """What runs in the namespace: nodes, the align server(s), the active set, the
        qualification and the driver's statistics (dict, mm; ages in s).

        Waits up to :attr:`wait` s for the controller's history service (raises
        :class:`Unreachable`), then up to :data:`NODE_DISCOVERY` s (at most :attr:`wait`)
        until every node of the suite is seen.
        """
        rows, active_id = self.history()
        namespace = self.get_namespace()
        deadline = time.monotonic() + min(self.wait, NODE_DISCOVERY)
        while True:
            present = sorted(n for n, ns in self.get_node_names_and_namespaces()
                             if ns == namespace and not n.startswith('rps_calib_cli_'))
            if set(SYSTEM_NODES) <= set(present) or time.monotonic() > deadline:
                break
            time.sleep(0.1)
        time.sleep(DISCOVERY_SETTLE)
        align = names.resolve(names.OPERATOR_ALIGN, namespace)
        operators = [n for n in present if any(
            name == align for name, _ in get_action_server_names_and_types_by_node(
                self, n, namespace))]
        try:
            active = self.active_parameters(timeout=min(self.wait, 5.0))
        except DemoError:
            active = None
        with self._lock:
            latest = dict(self._latest)
        now = handoff.now_ns()
        calibrations = [r for r in rows if r['source'] != 'nominal']
        return {
            'namespace': namespace,
            'nodes': {name: name in present for name in SYSTEM_NODES},
            'other_nodes': [n for n in present if n not in SYSTEM_NODES],
            'align_servers': operators,
            'active': None if active is None else {
                'id': active.id, 'source': active.source,
                'age_s': (now - time_to_ns(active.created)) / 1e9,
                'rms_residual_mm': active.rms_residual * MM_PER_M,
                'predicted_max_error_mm': active.predicted_max_error * MM_PER_M},
            'active_id': active_id,
            'sets': len(rows),
            'last_calibration': calibrations[-1] if calibrations else None,
            'qualification': _json(latest.get(names.QUALIFICATION)),
            'driver': _json(latest.get(names.DRIVER_STATISTICS)),
        }


def _json(text):
    """The dict of a latched JSON document (without its signature fields), or None."""
    if text is None:
        return None
    try:
        data = json.loads(text)
    except ValueError:
        return {'unreadable': text[:200]}
    return data.get('qualification', data) if isinstance(data, dict) else data
