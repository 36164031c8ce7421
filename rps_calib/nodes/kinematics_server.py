"""``kinematics`` node: batched forward and hybrid inverse kinematics services.

It answers with the *active* parameter set: the one the controller publishes, latched,
on ``/rps/kinematic_parameters`` (the nominal set, id ``nominal``, until one arrives).
Every response names the set's id. A message that cannot be read (wrong names, NaN)
is logged and ignored: the previous set stays active.

Every name below is relative to the node's namespace (shown for the default ``/``;
``--ros-args -r __ns:=/hifu2`` gives ``/hifu2/rps/...``; see :mod:`rps_calib.suite.names`).

Services (SI units, base frame; rows batched, see the .srv files):

* ``/rps/forward_kinematics`` (rps_calib_msgs/ForwardKinematics): leg inputs [m], 3 per
  row -> focus [m], focus axis, platform joints [m], a status and a message per row.
* ``/rps/inverse_kinematics`` (rps_calib_msgs/InverseKinematics): focus height [m], unit
  focus axis and target x-y [m] (base frame; empty = origin) per row -> leg inputs [m],
  focus [m], table offset ``F_xy - target_xy`` [m], status and message per row.

A request with inconsistent array lengths is refused as a whole; a row with NaN, a
non-unit axis, or one that is unreachable (stroke, tilt, table travel, no assembly)
gets its STATUS_* code and message while the other rows are answered; ``success`` is
true only when every row is OK. The node keeps serving whatever it is sent.
"""
import threading

from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node

from rps_calib.nodes.common import (declare_all, help_text, LATCHED, MODEL_PARAMS,
                                    model_from_params, Param, run_node)
from rps_calib.nodes.conversions import record_from_msg, solve_forward, solve_inverse
from rps_calib.handoff.parameter_store import ParameterRecord
from rps_calib.suite import names
from rps_calib_msgs.msg import KinematicParameters
from rps_calib_msgs.srv import ForwardKinematics, InverseKinematics

PARAMS = MODEL_PARAMS + (
    Param('check_limits', True, 'flag rows outside the stroke, tilt and table limits '
          '(false: pure geometry)'),
)

HELP = help_text('kinematics', __doc__, PARAMS)


class KinematicsServer(Node):
    """FK/IK services under the active parameter set (see the module docstring)."""

    def __init__(self):
        super().__init__('kinematics')
        values = declare_all(self, PARAMS)
        self.geometry, limits = model_from_params(values)
        self.limits = limits if values['check_limits'] else None
        self._lock = threading.Lock()
        self._active = ParameterRecord.nominal()
        group = ReentrantCallbackGroup()
        self.create_subscription(KinematicParameters, names.KINEMATIC_PARAMETERS,
                                 self.parameters_callback, LATCHED)
        self.create_service(ForwardKinematics, names.FORWARD_KINEMATICS,
                            self.forward_callback, callback_group=group)
        self.create_service(InverseKinematics, names.INVERSE_KINEMATICS,
                            self.inverse_callback, callback_group=group)
        self.get_logger().info('serving FK/IK with the nominal set until '
                               '/rps/kinematic_parameters arrives')

    def parameters_callback(self, msg):
        """Adopt a newly published active set; keep the old one if it cannot be read."""
        try:
            record = record_from_msg(msg)
        except ValueError as exc:
            self.get_logger().error(f'ignored parameter set {msg.id!r}: {exc}')
            return
        with self._lock:
            self._active = record
        self.get_logger().info(f'active parameter set {record.id} ({record.source})')

    def _current(self):
        with self._lock:
            return self._active

    def forward_callback(self, request, response):
        """Batched FK (see the module docstring)."""
        active = self._current()
        return solve_forward(response, active.params, active.id, request.legs,
                             self.geometry, self.limits)

    def inverse_callback(self, request, response):
        """Batched hybrid IK (see the module docstring)."""
        active = self._current()
        return solve_inverse(response, active.params, active.id, request.focus_height,
                             request.axis, request.target, self.geometry, self.limits)


def main(args=None):
    """Entry point of the ``kinematics`` executable (``--help`` prints usage without DDS)."""
    return run_node(KinematicsServer, 'kinematics', HELP, args)


if __name__ == '__main__':
    raise SystemExit(main())
