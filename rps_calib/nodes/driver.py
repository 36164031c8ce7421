"""``driver`` node: the simulated machine (3-RPS legs, X-Y table, probe, operator).

It *is* the true machine: it loads a machine file (:mod:`rps_calib.io.machine_file`) or
draws a random machine from a seed, and computes everything it reports from the true
parameters. A real machine replaces only this node.

Every name below is relative to the node's namespace (shown for the default ``/``;
``--ros-args -r __ns:=/hifu2`` gives ``/hifu2/rps/...``; see :mod:`rps_calib.suite.names`).

Interfaces (SI units, REP 103):

* ``/joint_states`` (sensor_msgs/JointState, sensor-data QoS, ``publish_rate``): names
  ``leg1 leg2 leg3 table_x table_y``, positions [m] (leg inputs s_i and the table axes).
* ``/rps/probe/contact`` (std_msgs/Bool, reliable, ``publish_rate`` and at the end of
  every motion): true when the true focus touches a mounted measuring plane:
  ``h_true - contact_tolerance <= F_z <= h_true + probe_travel``.
* ``/rps/driver/true_focus`` (geometry_msgs/PointStamped, frame ``table``; simulation
  only): the true focus in table coordinates [m] (x, y: the point of the table under the
  focus, ``F_xy - table``; z: F_z). Ground truth for tests and demos.
* action ``/rps/driver/move`` (rps_calib_msgs/MoveActuators): legs and/or table move at
  their speeds x ``time_scale``, independently, all arriving when the slowest does;
  feedback with the positions at up to 20 Hz. Goals with wrong lengths or non-finite values
  end ``INVALID_GOAL``; targets outside the stroke or table travel, or leg inputs the true
  machine cannot assemble or that tilt it beyond ``tilt_max``, end ``OUT_OF_RANGE`` with
  the reason, nothing moved; a goal while another motion runs ends ``ABORTED``; cancel
  stops the motion where it is (``CANCELED``). The result's ``stamp`` is when the motion
  ended; the probe contact published at the stop is stamped after it, so a client waits
  for that message rather than the next periodic one.
* service ``/rps/driver/align_table`` (rps_calib_msgs/AlignTable): the simulated
  operator. ``mark = true``: marks the touch point on the table (the home pose; the
  plane's table origin). Otherwise jogs the table until that mark lies under the probe
  ball, up to the operator's error drawn from the machine file's noise model, and
  reports the table position and the error. Refused (``success = false``, reason) when
  the probe does not touch the plane or no mark was made on it.
"""
import math
import threading
import time

from geometry_msgs.msg import PointStamped
import numpy as np
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool

from rps_calib.model.kinematics import forward
from rps_calib.io.machine_file import load_machine_file, random_machine
from rps_calib.nodes.common import (answer_always, declare_all, failed_response, help_text,
                                    Param, quiet_on_shutdown, RELIABLE, run_node,
                                    StartupError)
from rps_calib.nodes.conversions import M_PER_MM, MM_PER_M
from rps_calib.suite import names
from rps_calib_msgs.action import MoveActuators
from rps_calib_msgs.srv import AlignTable

JOINT_NAMES = ('leg1', 'leg2', 'leg3', 'table_x', 'table_y')

#: Shortest interval between two feedback messages of a move, s (wall time): 20 Hz is
#: plenty to watch a motion, and a faster stream floods Python clients' executors.
FEEDBACK_PERIOD = 0.05
#: How long a finished move goal's result is kept for its client, s. rclpy's default (900 s)
#: keeps every goal of a campaign (hundreds of touch-off moves) in the goal status array
#: the server publishes at each goal's state change, which slows every later move.
RESULT_TIMEOUT = 10.0

PARAMS = (
    Param('machine_file', '', 'machine file (YAML, see rps_calib/io/machine_file.py); empty = '
          'a random machine from seed'),
    Param('seed', 0, 'seed of the random machine when machine_file is empty', 0, 2 ** 31 - 1),
    Param('time_scale', 1.0, '[1] simulated time runs this many times faster than wall '
          'time (actuator and operator speed multiplier)', 0.0, 10000.0, low_open=True),
    Param('publish_rate', 25.0, '[Hz] rate of /joint_states, /rps/probe/contact and '
          '/rps/driver/true_focus (contact is also published at the end of every motion; '
          'rclpy subscribers on a busy machine fall behind at 100 Hz)', 1.0, 1000.0),
    Param('sim_rate', 200.0, '[Hz] motion integration rate (moves send feedback at up to '
          f'{1.0 / FEEDBACK_PERIOD:g} Hz)', 10.0, 2000.0),
)

HELP = help_text('driver', __doc__, PARAMS)


class DriverNode(Node):
    """The simulated machine (see the module docstring)."""

    def __init__(self):
        super().__init__('driver')
        self.config = config = declare_all(self, PARAMS)
        try:
            self.machine = (load_machine_file(config['machine_file']) if config['machine_file']
                            else random_machine(config['seed']))
        except (OSError, ValueError) as exc:
            raise StartupError(f'machine: {exc}') from None
        m = self.machine
        self._legs = np.array(m.initial_legs, dtype=float)
        self._table = np.array(m.initial_table, dtype=float)
        start = forward(m.parameters, self._legs, m.geometry, m.limits)
        if not start.ok[0]:
            raise StartupError(f'machine initial legs {self._legs.tolist()} mm: '
                               f'{start.messages[0]}')
        self._focus = start.focus[0]
        self._state_lock = threading.Lock()
        self._motion_lock = threading.Lock()
        self._publish_lock = threading.Lock()
        self._rng = np.random.default_rng(m.noise_seed)
        self._marks = {}
        self._leg_speed = m.leg_speed * config['time_scale']
        self._table_speed = m.table_speed * config['time_scale']
        self._dt = 1.0 / config['sim_rate']

        self._joint_pub = self.create_publisher(JointState, names.JOINT_STATES,
                                                qos_profile_sensor_data)
        self._contact_pub = self.create_publisher(Bool, names.PROBE_CONTACT, RELIABLE)
        self._truth_pub = self.create_publisher(PointStamped, names.TRUE_FOCUS,
                                                RELIABLE)
        self._timer = self.create_timer(1.0 / config['publish_rate'], self.publish_callback,
                                        callback_group=MutuallyExclusiveCallbackGroup())
        group = ReentrantCallbackGroup()
        self._move_server = ActionServer(
            self, MoveActuators, names.DRIVER_MOVE, self.execute_callback,
            goal_callback=self.goal_callback, cancel_callback=self.cancel_callback,
            callback_group=group, result_timeout=RESULT_TIMEOUT)
        self._align_service = self.create_service(
            AlignTable, names.ALIGN_TABLE, self.align_callback, callback_group=group)
        self.get_logger().info(
            f'machine {m.source}: planes {[p[0] for p in m.planes]} mm, noise '
            f'{m.operator_noise}, leg speed {self._leg_speed:g} mm/s, table speed '
            f'{self._table_speed:g} mm/s (time scale {config["time_scale"]:g})')

    # -- state ---------------------------------------------------------------------------
    def _set_state(self, legs, table):
        fk = forward(self.machine.parameters, legs, self.machine.geometry)
        with self._state_lock:
            self._legs = np.array(legs, dtype=float)
            self._table = np.array(table, dtype=float)
            self._focus = fk.focus[0]

    def _state(self):
        with self._state_lock:
            return self._legs.copy(), self._table.copy(), self._focus.copy()

    def publish_callback(self):
        """Publish joint states, probe contact and the true focus."""
        with self._publish_lock:
            self._publish_state()

    def _publish_state(self):
        legs, table, focus = self._state()
        stamp = self.get_clock().now().to_msg()
        joints = JointState()
        joints.header.stamp = stamp
        joints.name = list(JOINT_NAMES)
        joints.position = [float(v) * M_PER_MM for v in (*legs, *table)]
        self._joint_pub.publish(joints)
        self._publish_contact(focus)
        truth = PointStamped()
        truth.header.stamp = stamp
        truth.header.frame_id = 'table'
        truth.point.x = float(focus[0] - table[0]) * M_PER_MM
        truth.point.y = float(focus[1] - table[1]) * M_PER_MM
        truth.point.z = float(focus[2]) * M_PER_MM
        self._truth_pub.publish(truth)

    def _publish_contact(self, focus):
        self._contact_pub.publish(Bool(data=bool(self.machine.contact(float(focus[2])))))

    # -- motion --------------------------------------------------------------------------
    def _run_motion(self, legs_target, table_target, goal_handle=None):
        """Move towards the targets (mm) at the actuator speeds.

        Returns ``(outcome, ended)``: outcome ``'done'``, ``'canceled'`` or ``'shutdown'``
        (stopped where it was: the node's context is shut down, nothing can be published any
        more; ``ended`` None), ``ended`` the clock time at the stop, taken just before the
        probe contact there is published. The caller holds ``_motion_lock``."""
        last = time.monotonic()
        last_feedback = -math.inf
        feedback = MoveActuators.Feedback()
        while True:
            legs, table, _ = self._state()
            if np.array_equal(legs, legs_target) and np.array_equal(table, table_target):
                outcome = 'done'
                break
            if goal_handle is not None and goal_handle.is_cancel_requested:
                outcome = 'canceled'
                break
            if not self.context.ok():    # the node is shutting down (Ctrl-C)
                return 'shutdown', None
            time.sleep(self._dt)
            now = time.monotonic()
            elapsed, last = now - last, now
            legs = _advance(legs, legs_target, self._leg_speed * elapsed)
            table = _advance(table, table_target, self._table_speed * elapsed)
            self._set_state(legs, table)
            if goal_handle is not None and now - last_feedback >= FEEDBACK_PERIOD:
                last_feedback = now
                feedback.legs = [float(v) * M_PER_MM for v in legs]
                feedback.table = [float(v) * M_PER_MM for v in table]
                goal_handle.publish_feedback(feedback)
        with self._publish_lock:      # after any state the timer read before the stop
            ended = self.get_clock().now()
            self._publish_contact(self._state()[2])
        return outcome, ended

    def goal_callback(self, goal_request):
        """Accept every goal; :meth:`execute_callback` checks it and reports why not."""
        return GoalResponse.ACCEPT

    def cancel_callback(self, goal_handle):
        """Cancel is always possible: the motion stops where it is."""
        return CancelResponse.ACCEPT

    def _check_goal(self, goal):
        """Return (error_code, reason, legs_mm, table_mm) for a MoveActuators goal."""
        r = MoveActuators.Result
        legs_now, table_now, _ = self._state()
        legs = np.asarray(goal.legs, dtype=float) * MM_PER_M
        table = np.asarray(goal.table, dtype=float) * MM_PER_M
        if legs.size not in (0, 3) or table.size not in (0, 2):
            return (r.INVALID_GOAL, f'legs: {legs.size} values, expected 0 or 3; table: '
                    f'{table.size} values, expected 0 or 2', None, None)
        if not (np.isfinite(legs).all() and np.isfinite(table).all()):
            return (r.INVALID_GOAL, f'non-finite target: legs {goal.legs.tolist()} m, '
                    f'table {goal.table.tolist()} m', None, None)
        legs = legs if legs.size else legs_now
        table = table if table.size else table_now
        lim = self.machine.limits
        for i, s in enumerate(legs):
            if not lim.stroke_min <= s <= lim.stroke_max:
                return (r.OUT_OF_RANGE, f'leg {i + 1} target {s:.4f} mm is outside the stroke '
                        f'[{lim.stroke_min:g}, {lim.stroke_max:g}] mm', None, None)
        for name, v in zip('xy', table):
            if abs(v) > lim.table_travel:
                return (r.OUT_OF_RANGE, f'table {name} target {v:.4f} mm is outside the '
                        f'travel ±{lim.table_travel:g} mm', None, None)
        fk = forward(self.machine.parameters, legs, self.machine.geometry, lim)
        if not fk.ok[0]:
            return (r.OUT_OF_RANGE, f'leg targets {legs.round(4).tolist()} mm: '
                    f'{fk.messages[0]}', None, None)
        return r.SUCCESSFUL, '', legs, table

    @quiet_on_shutdown(MoveActuators.Result)
    def execute_callback(self, goal_handle):
        """Run one MoveActuators goal (see the module docstring)."""
        r = MoveActuators.Result
        result = MoveActuators.Result()
        code, reason, legs, table = self._check_goal(goal_handle.request)
        ended = self.get_clock().now()     # refused: nothing moved
        if code == r.SUCCESSFUL and not self._motion_lock.acquire(blocking=False):
            code, reason = r.ABORTED, 'another motion is in progress (one goal at a time)'
        if code != r.SUCCESSFUL:
            self.get_logger().warning(f'move refused: {reason}')
            goal_handle.abort()
        else:
            try:
                outcome, ended = self._run_motion(legs, table, goal_handle)
            finally:
                self._motion_lock.release()
            if outcome == 'shutdown':
                self.get_logger().info('shutting down: the motion stopped where it was')
                return result
            if outcome == 'canceled':
                code, reason = r.CANCELED, 'canceled: stopped where it was'
                goal_handle.canceled()
            else:
                goal_handle.succeed()
        legs_now, table_now, _ = self._state()
        result.stamp = ended.to_msg()
        result.error_code = code
        result.error_string = reason
        result.legs = [float(v) * M_PER_MM for v in legs_now]
        result.table = [float(v) * M_PER_MM for v in table_now]
        return result

    # -- operator ------------------------------------------------------------------------
    @answer_always(failed_response)
    def align_callback(self, request, response):
        """The simulated operator: mark the home touch point, or align the table to it."""
        m = self.machine
        # Rounded to 1e-6 mm so that 1.015 m names the 1015 mm plane exactly.
        nominal = (m.geometry.measuring_plane if request.plane_z == 0.0
                   else round(float(request.plane_z) * MM_PER_M, 6))
        legs, table, focus = self._state()
        response.table_x, response.table_y = (float(v) * M_PER_MM for v in table)
        try:
            true = m.plane_height(nominal)
        except KeyError as exc:
            response.success, response.message = False, str(exc.args[0])
            return response
        if not (math.isfinite(nominal)
                and true - m.contact_tolerance <= focus[2] <= true + m.probe_travel):
            response.success = False
            response.message = f'the probe does not touch the plane {nominal:g} mm'
            return response
        if request.mark:
            self._marks[nominal] = focus[:2] - table
            response.success = True
            response.message = f'marked the touch point on plane {nominal:g} mm'
            return response
        if nominal not in self._marks:
            response.success = False
            response.message = (f'no mark on plane {nominal:g} mm: home on it first '
                                '(align_table with mark = true)')
            return response
        error = m.operator_noise.sample(self._rng, 2)
        target = focus[:2] - self._marks[nominal] + error
        if (np.abs(target) > m.limits.table_travel).any():
            response.success = False
            response.message = (f'the mark would need the table at {target.round(3).tolist()} '
                                f'mm, beyond the travel ±{m.limits.table_travel:g} mm')
            return response
        if not self._motion_lock.acquire(blocking=False):
            response.success = False
            response.message = 'a motion is in progress'
            return response
        try:
            self._run_motion(legs, target)
        finally:
            self._motion_lock.release()
        response.success = True
        response.message = f'table aligned on plane {nominal:g} mm'
        response.table_x, response.table_y = (float(v) * M_PER_MM for v in target)
        response.alignment_error_x, response.alignment_error_y = (float(v) * M_PER_MM
                                                                  for v in error)
        return response


def _advance(current, target, step):
    """Move ``current`` towards ``target`` by at most ``step`` per axis (mm)."""
    delta = target - current
    return np.where(np.abs(delta) <= step, target, current + np.sign(delta) * step)


def main(args=None):
    """Entry point of the ``driver`` executable (``--help`` prints usage without DDS)."""
    return run_node(DriverNode, 'driver', HELP, args)


if __name__ == '__main__':
    raise SystemExit(main())
