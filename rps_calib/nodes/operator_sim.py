"""``operator_sim`` node: the simulated operator who aligns the table at each record.

Serves action ``/rps/operator/align`` (rps_calib_msgs/Align) as a person at the machine
would, but seeing the simulation's ground truth: the driver's ``/rps/driver/true_focus``
(the point of the table under the true focus, frame ``table``) and ``/rps/probe/contact``.

* ``mark = true`` (home): marks the table point under the focus as the plane's origin; no
  jogging. Result: the table position of the driver's ``/joint_states`` (the encoders).
* ``mark = false``: jogs the table, through the driver's ``/rps/driver/move`` (table
  only), until the plane's mark lies under the focus up to the operator's error drawn
  from the machine file's noise model (``operator_noise``, ``noise_seed``), and confirms;
  the result is the table position in the move's result (the driver's encoders). On a
  machine whose table lands off its command (table repeatability or backlash in the
  machine file) it looks again after the jog and corrects, up to ``JOGS`` jogs, until the
  mark lies within ``jog_tolerance`` (twice the table's repeatability) of where its error
  puts it.

Refused (``REFUSED``, reason) when the probe does not touch, no mark was made on the plane
or the aligned table would be beyond the travel. Cancel stops the jog. The operator looks
at the first ground-truth message stamped after the goal arrived that repeats the one
before it, with the probe touching (waiting up to ``CONTACT_WAIT`` for it), and at the
table position of the joint states published with it (the same stamp). The stamp check
matters: the controller sends the goal after the driver's motion ended, but messages the
driver published during the motion may still be queued behind it, and two of them can
repeat each other when the motion loop and the publish timer interleave (seen as a
timing-dependent alignment of up to 0.08 mm). It compares the driver's stamps with this
node's clock: the simulated operator runs on the driver's host (it needs the simulation's
ground truth, which a real machine does not have).

It does not start (exit 1, naming the other node) when another node already serves the
align action in its namespace (:mod:`rps_calib.nodes.single_server`).
"""
import threading

from geometry_msgs.msg import PointStamped
import numpy as np
from rclpy.action import CancelResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool

from rps_calib.calibration.campaign.machine_sim import jog_tolerance, JOGS
from rps_calib.io.machine_file import load_machine_file, random_machine
from rps_calib.nodes.common import (declare_all, end_goal, help_text, Param, quiet_on_shutdown,
                                    RELIABLE, run_node, serve_action, SingleGoal,
                                    StartupError)
from rps_calib.nodes.compat import GOAL_RETRY, LockedActionClient, run_goal, SpinThread
from rps_calib.nodes.conversions import M_PER_MM, MM_PER_M
from rps_calib.nodes.qos import SENSOR
from rps_calib.nodes.single_server import refuse_if_served
from rps_calib.suite import names
from rps_calib_msgs.action import Align, MoveActuators

PARAMS = (
    Param('machine_file', '', 'machine file (YAML) whose operator_noise and noise_seed '
          'model the operator; empty = the random machine of seed'),
    Param('seed', 0, 'seed of the random machine when machine_file is empty', 0, 2 ** 31 - 1),
    Param('timeout', 30.0, '[s] longest wait for the ground truth or a driver move',
          0.0, 3600.0, low_open=True),
)

HELP = help_text('operator_sim', __doc__, PARAMS)
#: How long the operator looks for the probe touching before refusing, s: messages of the
#: machine at rest before the last motion may still be in the queue on a busy host.
CONTACT_WAIT = 1.0
#: How close (mm) an Align goal's plane must be to the nominal height of a mounted plane.
PLANE_TOL = 1e-6


class OperatorSimNode(Node):
    """The simulated operator (see the module docstring)."""

    def __init__(self):
        super().__init__('operator_sim')
        self.config = config = declare_all(self, PARAMS)
        try:
            machine = (load_machine_file(config['machine_file']) if config['machine_file']
                       else random_machine(config['seed']))
        except (OSError, ValueError) as exc:
            raise StartupError(f'machine: {exc}') from None
        refuse_if_served(self)
        self.noise = machine.operator_noise
        imperfect = machine.imperfections
        self.table_inexact = any(imperfect.table_repeatability + imperfect.table_backlash)
        self.jog_tolerance = jog_tolerance(imperfect)
        self.travel = machine.limits.table_travel
        self.planes = tuple(nominal for nominal, _ in machine.planes)   # mm
        self._rng = np.random.default_rng(machine.noise_seed)
        self._marks = {}
        self._seen = threading.Condition()
        self._truth_count = 0
        self._truth = None
        self._truth_stamp = None
        self._at_rest = False
        self._contact = None
        # The driver's three topics (75 messages/s at the default rate, also at rest) on a
        # node of their own, spun on its own thread by a single-threaded executor: through
        # the multi-threaded executor (a wait set of every entity and a pool hand-off per
        # message) they cost this process about 4x the CPU.
        self._sensors = Node(f'{self.get_name()}_sensors', namespace=self.get_namespace(),
                             context=self.context, start_parameter_services=False)
        self._sensors.create_subscription(PointStamped, names.TRUE_FOCUS, self.truth_callback,
                                          RELIABLE)
        self._sensors.create_subscription(Bool, names.PROBE_CONTACT, self.contact_callback,
                                          RELIABLE)
        self._sensors.create_subscription(JointState, names.JOINT_STATES,
                                          self.joints_callback, SENSOR)
        self._sensor_executor = SingleThreadedExecutor(context=self.context)
        self._sensor_executor.add_node(self._sensors)
        self._sensor_spinner = SpinThread(self._sensor_executor, 'operator_sim sensors')
        self._table = None
        self._table_stamp = None
        # The table-jog client there too: its goal response and result (and its wait for
        # the server) take a few ms less than through the main node's executor.
        self._move = LockedActionClient(self._sensors, MoveActuators, names.DRIVER_MOVE)
        group = ReentrantCallbackGroup()
        #: One alignment at a time (a person aligns one pose at a time).
        self.single_goal = SingleGoal(self.get_logger())
        self._server = serve_action(self, Align, names.OPERATOR_ALIGN, self.align_callback,
                                    self.single_goal,
                                    goal_callback=lambda _: self.single_goal.accept(
                                        'align goal rejected: another alignment is running '
                                        '(one at a time)'),
                                    cancel_callback=lambda _: CancelResponse.ACCEPT,
                                    callback_group=group)
        self.get_logger().info(f'simulated operator: noise {self.noise} '
                               f'(seed {machine.noise_seed})')

    def destroy_node(self):
        """Stop the sensor executor and destroy both nodes."""
        self._sensor_spinner.stop(2.0)
        self._sensor_executor.shutdown()
        self._sensors.destroy_node()
        return super().destroy_node()

    def truth_callback(self, msg):
        """Latest ground truth: table point under the focus and F_z, mm; and whether it
        repeats the one before (the machine at rest)."""
        truth = np.array([msg.point.x, msg.point.y, msg.point.z]) * MM_PER_M
        with self._seen:
            self._at_rest = self._truth is not None and np.array_equal(truth, self._truth)
            self._truth = truth
            self._truth_stamp = Time.from_msg(msg.header.stamp).nanoseconds
            self._truth_count += 1
            self._seen.notify_all()

    def contact_callback(self, msg):
        """Latest probe signal."""
        with self._seen:
            self._contact = bool(msg.data)
            self._seen.notify_all()

    def joints_callback(self, msg):
        """Latest table position from the encoders, mm."""
        names = list(msg.name)
        if 'table_x' in names and 'table_y' in names:
            with self._seen:
                self._table = np.array([msg.position[names.index('table_x')],
                                        msg.position[names.index('table_y')]]) * MM_PER_M
                self._table_stamp = Time.from_msg(msg.header.stamp).nanoseconds
                self._seen.notify_all()

    def _look(self):
        """(truth, contact, table) from the first ground-truth message from now that
        repeats its predecessor (the machine at rest) with the probe touching; if the probe
        does not touch within ``CONTACT_WAIT``, the first one at rest (the caller refuses).
        None on timeout."""
        since = self.get_clock().now().nanoseconds
        with self._seen:
            start = self._truth_count

            def at_rest():
                return (self._truth_count > start and self._at_rest
                        and self._truth_stamp >= since and self._table is not None
                        and self._table_stamp == self._truth_stamp)

            if not self._seen.wait_for(lambda: at_rest() and self._contact, CONTACT_WAIT):
                if not self._seen.wait_for(at_rest, self.config['timeout']):
                    return None
            return self._truth.copy(), self._contact, self._table.copy()

    def _move_table(self, table, goal_handle):
        """Jog the table (mm) through the driver; return the MoveActuators result."""
        if not self._move.discovery.wait(5.0):
            raise RuntimeError('the driver action /rps/driver/move is not available')
        goal = MoveActuators.Goal(table=[float(v) * M_PER_MM for v in table])
        outcome = run_goal(self._move, goal, self.config['timeout'], names.DRIVER_MOVE,
                           self.context, lambda: goal_handle.is_cancel_requested,
                           retry=GOAL_RETRY, gone=RuntimeError)
        if not outcome.accepted:
            raise RuntimeError('the driver did not accept the table move')
        if outcome.result is None:
            return MoveActuators.Result(error_code=MoveActuators.Result.CANCELED,
                                        error_string='canceled; the driver did not answer')
        return outcome.result

    @quiet_on_shutdown(Align.Result)
    def align_callback(self, goal_handle):
        """Align: mark the touch point or align the table to it (see the module docstring)."""
        R = Align.Result
        goal = goal_handle.request
        result = Align.Result()
        problem = align_goal_problem(goal, self.planes)
        if problem:
            return _end(goal_handle, result, R.INVALID_GOAL, problem)
        plane = round(goal.plane_z * MM_PER_M, 6)
        seen = self._look()
        if seen is None:
            return _end(goal_handle, result, R.REFUSED, 'no ground truth from the driver')
        truth, contact, table_now = seen
        if not contact:
            return _end(goal_handle, result, R.REFUSED,
                        f'the probe does not touch the plane {plane:g} mm')
        try:
            if goal.mark:
                self._marks[plane] = truth[:2]
                result.table_x, result.table_y = (float(v) * M_PER_MM for v in table_now)
                return _end(goal_handle, result, R.CONFIRMED, '')
            else:
                if plane not in self._marks:
                    return _end(goal_handle, result, R.REFUSED,
                                f'no mark on plane {plane:g} mm: home on it first (mark)')
                error = self.noise.sample(self._rng, 2)
                target = truth[:2] + table_now - self._marks[plane] + error
                if (np.abs(target) > self.travel).any():
                    return _end(goal_handle, result, R.REFUSED,
                                f'the mark would need the table at '
                                f'{target.round(3).tolist()} mm, beyond the travel '
                                f'±{self.travel:g} mm')
                moved = self._move_table(target, goal_handle)
                for _ in range(JOGS - 1 if self.table_inexact else 0):
                    if moved.error_code != MoveActuators.Result.SUCCESSFUL:
                        break
                    seen = self._look()
                    if seen is None:
                        return _end(goal_handle, result, R.REFUSED,
                                    'no ground truth from the driver after the jog')
                    miss = seen[0][:2] - self._marks[plane] + error
                    if np.abs(miss).max() <= self.jog_tolerance:
                        break
                    target = np.array(moved.table) * MM_PER_M + miss
                    moved = self._move_table(target, goal_handle)
        except RuntimeError as exc:
            return _end(goal_handle, result, R.REFUSED, str(exc))
        if moved.error_code == MoveActuators.Result.CANCELED:
            return _end(goal_handle, result, R.CANCELED, 'canceled during the jog')
        if moved.error_code != MoveActuators.Result.SUCCESSFUL:
            return _end(goal_handle, result, R.REFUSED,
                        f'the driver refused the jog: {moved.error_string}')
        result.table_x, result.table_y = float(moved.table[0]), float(moved.table[1])
        return _end(goal_handle, result, R.CONFIRMED, '')


def _end(goal_handle, result, code, reason):
    result.error_code, result.error_string = code, reason
    end_goal(goal_handle, code, Align.Result.CONFIRMED, Align.Result.CANCELED)
    return result


def align_goal_problem(goal, planes):
    """Why an Align goal is invalid, or '': ``plane_z`` must be one of the machine's mounted
    ``planes`` (nominal heights, mm) and ``pose_index < pose_count``."""
    plane = goal.plane_z * MM_PER_M
    if not any(abs(plane - p) <= PLANE_TOL for p in planes):
        return (f'plane_z = {goal.plane_z:g} m is not a plane of the machine (its planes: '
                f'{", ".join(f"{p * M_PER_MM:g}" for p in planes)} m)')
    if goal.pose_index >= max(goal.pose_count, 1):
        return f'pose_index {goal.pose_index} of {goal.pose_count}: expected index < count'
    return ''


def main(args=None):
    """Entry point of the ``operator_sim`` executable (``--help`` prints usage)."""
    return run_node(OperatorSimNode, 'operator_sim', HELP, args)


if __name__ == '__main__':
    raise SystemExit(main())
