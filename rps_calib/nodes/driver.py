"""``driver`` node: the simulated machine (3-RPS legs, X-Y table, probe).

It *is* the true machine: it loads a machine file (:mod:`rps_calib.io.machine_file`) or
draws a random machine from a seed, and computes everything it reports from the true
parameters through :mod:`rps_calib.calibration.campaign.machine_sim` (the simulated physics). A
real machine replaces this node (and the simulated operator, ``operator_sim``, by a person
at ``rps-calib operator``); the README's "The measurement procedure, and what a real
machine must serve" lists what it must serve.

Every name below is relative to the node's namespace (shown for the default ``/``;
``--ros-args -r __ns:=/hifu2`` gives ``/hifu2/rps/...``; see :mod:`rps_calib.suite.names`).

Interfaces (SI units, REP 103):

* ``/joint_states`` (sensor_msgs/JointState, sensor-data QoS, ``publish_rate``): names
  ``leg1 leg2 leg3 table_x table_y``, positions [m] (leg inputs s_i and the table axes).
* ``/rps/probe/contact`` (std_msgs/Bool, reliable, ``publish_rate`` and, like the joint
  states and the true focus, at the end of every motion): true when the true focus
  touches a mounted measuring plane: ``h_true - contact_tolerance <= F_z <= h_true +
  probe_travel``.
* ``/rps/driver/true_focus`` (geometry_msgs/PointStamped, frame ``table``; simulation
  only): the true focus in table coordinates [m] (x, y: the point of the table under the
  focus, ``F_xy - table`` with the table where it really is; z: F_z). Ground truth for
  tests and demos.

The machine file's ``imperfections`` (:mod:`rps_calib.calibration.campaign.imperfections`, the
library's :class:`~rps_calib.calibration.campaign.imperfections.ActuatorState`) act on every
motion:
the legs and the table land off their commanded positions (repeatability, backlash by the
direction of the motion, leg scale error) and the probe triggers at its drawn depth; the
joint states and the latched positions are the commanded (encoder) ones, the ground truth
the actual ones.
* action ``/rps/driver/move`` (rps_calib_msgs/MoveActuators): legs and/or table move at
  their speeds x ``time_scale``, independently, all arriving when the slowest does;
  feedback with the positions at up to 20 Hz. Goals with wrong lengths or non-finite values
  end ``INVALID_GOAL``; targets outside the stroke or table travel, or leg inputs the true
  machine cannot assemble or that tilt it beyond ``tilt_max``, end ``OUT_OF_RANGE`` with
  the reason, nothing moved; cancel stops the motion where it is (``CANCELED``). The
  result's ``stamp`` is when the motion ended (information only: no client compares it
  with other hosts' stamps).
* action ``/rps/driver/probe`` (rps_calib_msgs/Probe): a probing move (see the action
  file): approach to the first waypoint (and the table target) like a move, then the
  remaining leg-space waypoints at the feed rate, the probe sampled every ``servo_period``
  of simulated time; stops at the first sample in the stop edge's state and returns the
  positions latched there on the ``encoder_resolution`` grid (``TRIGGERED``), or
  ``NO_CONTACT`` at the path's end, ``ALREADY_TRIGGERED`` at the approach point,
  ``OUT_OF_RANGE`` (a waypoint outside the envelope, a feed rate above the leg speed or
  below one encoder count per servo period; nothing moved), ``CANCELED``, ``INVALID_GOAL``.
  Feedback with the positions and the probe signal at up to 20 Hz.
* One motion at a time, as a motion controller runs them: a move or probe goal sent while
  another motion runs is rejected (the reason in the driver's log; a goal response carries
  no reason) and the running motion goes on.
* ``/rps/driver/statistics`` (std_msgs/String, latched; JSON): goals served per kind and
  the simulated motion time they took, s (updated after every motion).
"""
import json
import math
import threading
import time

from geometry_msgs.msg import PointStamped
import numpy as np
from rclpy.action import CancelResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, String

from rps_calib.calibration.campaign.imperfections import ActuatorState
from rps_calib.calibration.campaign.machine_sim import (encoder, plan_probe, probe_contact,
                                                        true_focus)
from rps_calib.model import bounds
from rps_calib.model.kinematics import forward
from rps_calib.io.machine_file import load_machine_file, random_machine
from rps_calib.nodes.common import (declare_all, help_text, LATCHED, Param,
                                    quiet_on_shutdown, RELIABLE, run_node, serve_action,
                                    SingleGoal, StartupError)
from rps_calib.nodes.conversions import M_PER_MM, MM_PER_M
from rps_calib.nodes.qos import SENSOR
from rps_calib.suite import names
from rps_calib_msgs.action import MoveActuators, Probe

JOINT_NAMES = ('leg1', 'leg2', 'leg3', 'table_x', 'table_y')

#: Shortest interval between two feedback messages of a move, s (wall time): 20 Hz is
#: plenty to watch a motion, and a faster stream floods Python clients' executors.
FEEDBACK_PERIOD = 0.05
#: Most waypoints of a Probe goal (the controller's touch-off uses 2; the servo samples of a
#: longer path would only cost memory and time before the first motion).
PROBE_WAYPOINTS_MAX = 1000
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
    Param('servo_period', 0.001, '[s] probe latch sampling period (simulated time)',
          1e-6, 0.1),
    Param('encoder_resolution', 0.0001, '[mm] resolution of the latched encoder positions',
          1e-9, 0.1),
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
        #: One motion (move or probe goal) at a time.
        self.single_goal = SingleGoal(self.get_logger())
        self._publish_lock = threading.Lock()
        self._leg_speed = m.leg_speed * config['time_scale']
        self._table_speed = m.table_speed * config['time_scale']
        self._dt = 1.0 / config['sim_rate']
        self._true_planes = [true for _, true in m.planes]
        # The machine file's imperfections (legs, table and probe; none by default), drawn
        # from a generator of their own so that the operator's errors stay as they were.
        self._actuators = ActuatorState(m.imperfections,
                                        np.random.default_rng([m.noise_seed, 14]),
                                        self._legs, self._table)
        self._stats = {'move_goals': 0, 'probe_goals': 0, 'motion_time_s': 0.0}

        self._joint_pub = self.create_publisher(JointState, names.JOINT_STATES,
                                                SENSOR)
        self._contact_pub = self.create_publisher(Bool, names.PROBE_CONTACT, RELIABLE)
        self._truth_pub = self.create_publisher(PointStamped, names.TRUE_FOCUS,
                                                RELIABLE)
        self._stats_pub = self.create_publisher(String, names.DRIVER_STATISTICS, LATCHED)
        self._stats_pub.publish(String(data=json.dumps(self._stats)))
        self._timer = self.create_timer(1.0 / config['publish_rate'], self.publish_callback,
                                        callback_group=MutuallyExclusiveCallbackGroup())
        group = ReentrantCallbackGroup()
        self._move_server = serve_action(
            self, MoveActuators, names.DRIVER_MOVE, self.execute_callback, self.single_goal,
            goal_callback=self.goal_callback, cancel_callback=self.cancel_callback,
            callback_group=group, result_timeout=RESULT_TIMEOUT)
        self._probe_server = serve_action(
            self, Probe, names.DRIVER_PROBE, self.probe_callback, self.single_goal,
            goal_callback=self.goal_callback, cancel_callback=self.cancel_callback,
            callback_group=group, result_timeout=RESULT_TIMEOUT)
        self.get_logger().info(
            f'machine {m.source}: planes {[p[0] for p in m.planes]} mm, leg speed '
            f'{self._leg_speed:g} mm/s, table speed {self._table_speed:g} mm/s (time scale '
            f'{config["time_scale"]:g})')

    # -- state ---------------------------------------------------------------------------
    def _set_state(self, legs, table):
        focus = true_focus(self.machine.parameters, legs, self.machine.geometry,
                           self._actuators)[0]
        with self._state_lock:
            self._legs = np.array(legs, dtype=float)
            self._table = np.array(table, dtype=float)
            self._focus = focus

    def _count(self, kind, motion_time):
        """Add one goal of ``kind`` and its simulated motion time (s); publish the totals."""
        self._stats[kind] += 1
        self._stats['motion_time_s'] += motion_time
        self._stats_pub.publish(String(data=json.dumps(self._stats)))

    def _contact(self, focus_z):
        m = self.machine
        return bool(probe_contact(focus_z - self._actuators.trigger, self._true_planes,
                                  m.contact_tolerance,
                                  m.probe_travel))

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
        table = self._actuators.actual(legs, table)[1]      # where the table really is
        truth.point.x = float(focus[0] - table[0]) * M_PER_MM
        truth.point.y = float(focus[1] - table[1]) * M_PER_MM
        truth.point.z = float(focus[2]) * M_PER_MM
        self._truth_pub.publish(truth)

    def _publish_contact(self, focus):
        self._contact_pub.publish(Bool(data=self._contact(float(focus[2]))))

    # -- motion --------------------------------------------------------------------------
    def _run_motion(self, legs_target, table_target, goal_handle=None, feedback=None):
        """Move towards the targets (mm) at the actuator speeds.

        Returns ``(outcome, ended)``: outcome ``'done'``, ``'canceled'`` or ``'shutdown'``
        (stopped where it was: the node's context is shut down, nothing can be published any
        more; ``ended`` None), ``ended`` the clock time at the stop, taken just before the
        probe contact there is published. The caller's goal is the running one
        (:attr:`single_goal`)."""
        last = time.monotonic()
        last_feedback = -math.inf
        feedback = MoveActuators.Feedback() if feedback is None else feedback
        self._actuators.move(legs_target, table_target)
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
            # One integration step, or less when the motion ends sooner (no idle tail).
            time.sleep(min(self._dt, max(
                float(np.abs(legs_target - legs).max()) / self._leg_speed,
                float(np.abs(table_target - table).max()) / self._table_speed)) + 1e-4)
            now = time.monotonic()
            elapsed, last = now - last, now
            legs = _advance(legs, legs_target, self._leg_speed * elapsed)
            table = _advance(table, table_target, self._table_speed * elapsed)
            self._set_state(legs, table)
            if goal_handle is not None and now - last_feedback >= FEEDBACK_PERIOD:
                last_feedback = now
                self._send_feedback(goal_handle, feedback, legs, table)
        if outcome == 'canceled':
            self._actuators.stopped_at(*self._state()[:2])
        with self._publish_lock:      # after any state the timer read before the stop
            ended = self.get_clock().now()
            self._publish_state()
        return outcome, ended

    def _send_feedback(self, goal_handle, feedback, legs, table):
        feedback.legs = [float(v) * M_PER_MM for v in legs]
        feedback.table = [float(v) * M_PER_MM for v in table]
        if hasattr(feedback, 'contact'):
            feedback.contact = self._contact(float(self._state()[2][2]))
        goal_handle.publish_feedback(feedback)

    def _motion_time(self, legs_from, table_from, legs_to, table_to):
        """Simulated time (s) of a move between two states at the actuator speeds."""
        m = self.machine
        return max(float(np.abs(legs_to - legs_from).max()) / m.leg_speed,
                   float(np.abs(table_to - table_from).max()) / m.table_speed)

    def goal_callback(self, goal_request):
        """Accept a goal only when no motion runs; :meth:`execute_callback` and
        :meth:`probe_callback` check it and report why not."""
        kind = 'probe' if isinstance(goal_request, Probe.Goal) else 'move'
        return self.single_goal.accept(f'{kind} goal rejected: another motion is in progress '
                                       '(one goal at a time)')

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
        if code != r.SUCCESSFUL:
            self.get_logger().warning(f'move refused: {reason}')
            goal_handle.abort()
        else:
            legs_from, table_from, _ = self._state()
            outcome, ended = self._run_motion(legs, table, goal_handle)
            legs_now, table_now, _ = self._state()
            self._count('move_goals', self._motion_time(legs_from, table_from, legs_now,
                                                        table_now))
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

    # -- probing -------------------------------------------------------------------------
    def _check_probe(self, goal):
        """Return (error_code, reason, waypoints (n, 3) mm, table mm) for a Probe goal."""
        r = Probe.Result
        legs = np.asarray(goal.legs, dtype=float)
        table = np.asarray(goal.table, dtype=float)
        if legs.size < 6 or legs.size % 3 or table.size not in (0, 2):
            return (r.INVALID_GOAL, f'legs: {legs.size} values, expected 3 per waypoint and '
                    f'at least 2 waypoints; table: {table.size} values, expected 0 or 2',
                    None, None)
        if legs.size // 3 > PROBE_WAYPOINTS_MAX:
            return (r.INVALID_GOAL, f'legs: {legs.size // 3} waypoints, at most '
                    f'{PROBE_WAYPOINTS_MAX}', None, None)
        # Finite and within 10 m before the mm conversion (1e306 m would overflow to inf).
        for name, values in (('legs', legs), ('table', table),
                             ('feed_rate', np.array([goal.feed_rate]))):
            bad = np.flatnonzero(~(np.abs(values) <= bounds.LENGTH_MAX * M_PER_MM))
            if bad.size:
                return (r.INVALID_GOAL, f'{name} value {values[bad[0]]:g} is not finite or '
                        f'beyond {bounds.LENGTH_MAX * M_PER_MM:g} m', None, None)
        legs, table = legs * MM_PER_M, table * MM_PER_M
        if goal.edge not in (Probe.Goal.EDGE_RISING, Probe.Goal.EDGE_FALLING):
            return (r.INVALID_GOAL, f'edge = {goal.edge}: expected EDGE_RISING (0) or '
                    'EDGE_FALLING (1)', None, None)
        feed = goal.feed_rate * MM_PER_M
        # The floor: one encoder count per servo period (slower resolves nothing finer, and
        # the path is sampled once per period: 5e-324 m/s would ask for endless samples).
        floor = self.config['encoder_resolution'] / self.config['servo_period']
        if not floor <= feed <= self.machine.leg_speed:
            return (r.OUT_OF_RANGE, f'feed_rate {feed:g} mm/s is outside [{floor:g}, '
                    f'{self.machine.leg_speed:g}] mm/s (one encoder count per servo period, '
                    'the leg speed)', None, None)
        table = table if table.size else self._state()[1]
        waypoints = legs.reshape(-1, 3)
        lim = self.machine.limits
        for name, v in zip('xy', table):
            if abs(v) > lim.table_travel:
                return (r.OUT_OF_RANGE, f'table {name} target {v:.4f} mm is outside the '
                        f'travel ±{lim.table_travel:g} mm', None, None)
        outside = (waypoints < lim.stroke_min) | (waypoints > lim.stroke_max)
        if outside.any():
            i, j = np.argwhere(outside)[0]
            return (r.OUT_OF_RANGE, f'waypoint {i} leg {j + 1} {waypoints[i, j]:.4f} mm is '
                    f'outside the stroke [{lim.stroke_min:g}, {lim.stroke_max:g}] mm',
                    None, None)
        fk = forward(self.machine.parameters, waypoints, self.machine.geometry, lim)
        if not fk.ok.all():
            i = int(np.flatnonzero(~fk.ok)[0])
            return (r.OUT_OF_RANGE, f'waypoint {i} {waypoints[i].round(4).tolist()} mm: '
                    f'{fk.messages[i]}', None, None)
        return r.TRIGGERED, '', waypoints, table

    def _play(self, samples, table, goal_handle, feedback):
        """Go through the servo samples (mm) in wall time (the time scale applied); return
        ``'done'``, ``'canceled'`` (stopped at the current sample) or ``'shutdown'``."""
        period = self.config['servo_period']
        start = time.monotonic()
        end = start + (len(samples) - 1) * period / self.config['time_scale']
        last_feedback = -math.inf
        k = 0
        while k < len(samples) - 1:
            if goal_handle.is_cancel_requested:
                return 'canceled'
            if not self.context.ok():
                return 'shutdown'
            time.sleep(min(self._dt, max(end - time.monotonic(), 0.0)) + 1e-4)
            now = time.monotonic()
            k = min(len(samples) - 1,
                    int((now - start) * self.config['time_scale'] / period))
            self._set_state(samples[k], table)
            if now - last_feedback >= FEEDBACK_PERIOD:
                last_feedback = now
                self._send_feedback(goal_handle, feedback, samples[k], table)
        return 'done'

    @quiet_on_shutdown(Probe.Result)
    def probe_callback(self, goal_handle):
        """Run one Probe goal (see the module docstring and the action file)."""
        r = Probe.Result
        goal = goal_handle.request
        result = Probe.Result()
        result.servo_period = self.config['servo_period']
        result.encoder_resolution = self.config['encoder_resolution'] * M_PER_MM
        code, reason, waypoints, table = self._check_probe(goal)
        if code != r.TRIGGERED:
            self.get_logger().warning(f'probe refused: {reason}')
            return self._end_probe(goal_handle, result, code, reason)
        m = self.machine
        legs_from, table_from, _ = self._state()
        feedback = Probe.Feedback()
        outcome, _ = self._run_motion(waypoints[0], table, goal_handle, feedback)
        motion = self._motion_time(legs_from, table_from, *self._state()[:2])
        plan = None
        if outcome == 'done':
            self._actuators.move(waypoints[-1], table)
            plan = plan_probe(m.parameters, m.geometry, self._true_planes,
                              m.contact_tolerance, m.probe_travel, waypoints,
                              goal.feed_rate * MM_PER_M, self.config['servo_period'],
                              self.config['encoder_resolution'],
                              goal.edge == Probe.Goal.EDGE_RISING, self._actuators)
            outcome = self._play(plan.samples, table, goal_handle, feedback)
            self._actuators.stopped_at(*self._state()[:2])
            motion += plan.duration * self.config['servo_period']
        self._count('probe_goals', motion)
        if outcome == 'shutdown':
            self.get_logger().info('shutting down: the probing move stopped where it was')
            return result
        if outcome == 'canceled':
            return self._end_probe(goal_handle, result, r.CANCELED,
                                   'canceled: stopped where it was')
        with self._publish_lock:
            result.trigger_stamp = self.get_clock().now().to_msg()
            self._publish_state()
        if plan.already:
            return self._end_probe(goal_handle, result, r.ALREADY_TRIGGERED,
                                   'the probe signal is already in the stop state at the '
                                   'approach point')
        if not plan.triggered:
            return self._end_probe(goal_handle, result, r.NO_CONTACT,
                                   'no trigger by the end of the path')
        result.latched_legs = [float(v) * M_PER_MM for v in plan.latched]
        result.latched_table = [float(v) * M_PER_MM for v in
                                encoder(table, self.config['encoder_resolution'])]
        return self._end_probe(goal_handle, result, r.TRIGGERED, '')

    def _end_probe(self, goal_handle, result, code, reason):
        legs_now, table_now, _ = self._state()
        result.error_code = code
        result.error_string = reason
        result.legs = [float(v) * M_PER_MM for v in legs_now]
        result.table = [float(v) * M_PER_MM for v in table_now]
        if code == Probe.Result.CANCELED:
            goal_handle.canceled()
        elif code in (Probe.Result.INVALID_GOAL, Probe.Result.OUT_OF_RANGE,
                      Probe.Result.ABORTED):
            goal_handle.abort()
        else:
            goal_handle.succeed()
        return result


def _advance(current, target, step):
    """Move ``current`` towards ``target`` by at most ``step`` per axis (mm)."""
    delta = target - current
    return np.where(np.abs(delta) <= step, target, current + np.sign(delta) * step)


def main(args=None):
    """Entry point of the ``driver`` executable (``--help`` prints usage without DDS)."""
    return run_node(DriverNode, 'driver', HELP, args)


if __name__ == '__main__':
    raise SystemExit(main())
