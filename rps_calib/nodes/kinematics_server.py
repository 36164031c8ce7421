"""``kinematics`` node: batched forward and hybrid inverse kinematics services.

It answers with the *active* parameter set: the one the controller publishes, latched,
on ``/rps/kinematic_parameters`` (the nominal set, id ``nominal``, until one arrives).
Every response names the set's id.

Which sets it adopts: with the hand-off key (``key_file``, the controller's; mode 0600),
only a set signed by the controller for its active-set publication with a signing stamp
later than the set adopted before (:class:`rps_calib.handoff.ActiveSetGate`). Anything
else (unsigned, another key, a captured hand-off, an old publication replayed, an
unreadable or out-of-bounds set) is ignored with a log line (at most 5 per 10 s,
:class:`~rps_calib.nodes.common.LogLimiter`) and the previous set stays active. Without
a key file the node runs **unverified**: it adopts every readable set published on the
topic, says so at start and in every response's ``message``.

Every name below is relative to the node's namespace (shown for the default ``/``;
``--ros-args -r __ns:=/hifu2`` gives ``/hifu2/rps/...``; see :mod:`rps_calib.suite.names`).

Services (SI units: metres, radians; every input and output in the base frame, origin at
the centre of the base circle, z up; rows batched, see the .srv files):

* ``/rps/forward_kinematics`` (rps_calib_msgs/ForwardKinematics): leg inputs [m], 3 per
  row -> focus [m], focus axis, platform joints [m], a status and a message per row.
* ``/rps/inverse_kinematics`` (rps_calib_msgs/InverseKinematics): focus height [m], unit
  focus axis and target x-y [m] (base frame; z ignored; empty = origin) per row -> leg
  inputs [m], focus [m], table offset ``F_xy - target_xy`` [m], status and message per row.

A request with inconsistent array lengths, or of more than ``max_rows`` rows, is refused
as a whole; a row with NaN, a length beyond 10 m, a non-unit axis, or one that is
unreachable (stroke, tilt, table travel, no assembly) gets its STATUS_* code and message
while the other rows are answered; ``success`` is true only when every row is OK. The
node keeps serving whatever it is sent: an unforeseen error becomes a failed response
with the reason.
"""
import os
import threading

from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node

from rps_calib import handoff
from rps_calib.handoff.parameter_store import ParameterRecord
from rps_calib.model.bounds import clip_text
from rps_calib.nodes.common import (answer_always, declare_all, help_text, LATCHED,
                                    LogLimiter, MODEL_PARAMS, model_from_params, Param, run_node,
                                    StartupError)
from rps_calib.nodes.conversions import (MAX_ROWS, record_from_msg, solve_forward,
                                         solve_inverse, verify_active_set)
from rps_calib.suite import names
from rps_calib_msgs.msg import KinematicParameters
from rps_calib_msgs.srv import ForwardKinematics, InverseKinematics

PARAMS = MODEL_PARAMS + (
    Param('check_limits', True, 'flag rows outside the stroke, tilt and table limits '
          '(false: pure geometry)'),
    Param('max_rows', MAX_ROWS, '[1] most rows of one FK or IK request; a longer request is '
          'refused as a whole', 1, 10_000_000),
    Param('key_file', '', "the controller's hand-off key file (mode 0600): adopt only sets "
          "the controller signed; '' = $RPS_CALIB_HANDOFF_KEY or "
          '~/.local/state/rps_calib/handoff.key; no such file = UNVERIFIED mode (every '
          'readable set published is adopted, said in every response)'),
)

HELP = help_text('kinematics', __doc__, PARAMS)

#: Appended to every response's message in unverified mode.
UNVERIFIED = ('[UNVERIFIED: no hand-off key, the active set is whatever was last published '
              'on /rps/kinematic_parameters]')


def _failed(node, response, reason):
    response.success = False
    response.message = reason
    return node._mark(response)


class KinematicsServer(Node):
    """FK/IK services under the active parameter set (see the module docstring)."""

    def __init__(self):
        super().__init__('kinematics')
        values = declare_all(self, PARAMS)
        self.geometry, limits = model_from_params(values)
        self.limits = limits if values['check_limits'] else None
        self.max_rows = values['max_rows']
        key_path = values['key_file'] or str(names.default_key_file(self.get_namespace()))
        self.gate = None
        if os.path.lexists(key_path):
            try:
                self.gate = handoff.ActiveSetGate(handoff.load_key(key_path))
            except handoff.KeyFileError as exc:
                raise StartupError(str(exc)) from None
        self._lock = threading.Lock()
        self._ignored = LogLimiter()
        self._active = ParameterRecord.nominal()
        group = ReentrantCallbackGroup()
        self.create_subscription(KinematicParameters, names.KINEMATIC_PARAMETERS,
                                 self.parameters_callback, LATCHED)
        self.create_service(ForwardKinematics, names.FORWARD_KINEMATICS,
                            self.forward_callback, callback_group=group)
        self.create_service(InverseKinematics, names.INVERSE_KINEMATICS,
                            self.inverse_callback, callback_group=group)
        if self.gate is None:
            self.get_logger().warning(f'UNVERIFIED mode: no hand-off key at {key_path}; every '
                                      'readable set published on /rps/kinematic_parameters '
                                      'is adopted (give -p key_file:=PATH to verify)')
        else:
            self.get_logger().info(f'adopting only sets signed by the controller (key '
                                   f'{key_path})')
        self.get_logger().info(f'serving FK/IK (at most {self.max_rows} rows per request) '
                               'with the nominal set until /rps/kinematic_parameters arrives')

    def parameters_callback(self, msg):
        """Adopt a newly published active set if it passes (see the module docstring)."""
        try:
            if self.gate is not None:
                verdict, fields = verify_active_set(self.gate, msg)
                if not verdict.ok:
                    return self._ignore(msg, f'{verdict.code}: {verdict.message}')
            record = record_from_msg(msg)
        except ValueError as exc:
            return self._ignore(msg, str(exc))
        with self._lock:
            self._active = record
            if self.gate is not None:
                self.gate.adopted(fields)
        self.get_logger().info(f'active parameter set {record.id} ({clip_text(record.source)})'
                               + ('' if self.gate else ' UNVERIFIED'))

    def _ignore(self, msg, reason):
        self._ignored.log(self.get_logger().warning,
                          f'ignored parameter set {clip_text(msg.id, 60)!r}: '
                          f'{clip_text(reason)}; {self._current().id} stays active')

    def _current(self):
        with self._lock:
            return self._active

    def _mark(self, response):
        if self.gate is None:
            response.message = f'{response.message} {UNVERIFIED}'
        return response

    @answer_always(_failed)
    def forward_callback(self, request, response):
        """Batched FK (see the module docstring)."""
        active = self._current()
        return self._mark(solve_forward(response, active.params, active.id, request.legs,
                                        self.geometry, self.limits, self.max_rows))

    @answer_always(_failed)
    def inverse_callback(self, request, response):
        """Batched hybrid IK (see the module docstring)."""
        active = self._current()
        return self._mark(solve_inverse(response, active.params, active.id,
                                        request.focus_height, request.axis, request.target,
                                        self.geometry, self.limits, self.max_rows))


def main(args=None):
    """Entry point of the ``kinematics`` executable (``--help`` prints usage without DDS)."""
    return run_node(KinematicsServer, 'kinematics', HELP, args)


if __name__ == '__main__':
    raise SystemExit(main())
