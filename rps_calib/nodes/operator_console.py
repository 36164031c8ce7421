"""``rps-calib operator``: the alignment console for a person at the machine.

Serves action ``/rps/operator/align`` (rps_calib_msgs/Align) like ``operator_sim``, but
the person does the work; a request for a plane the machine does not have (its measuring
and highest plane, the model parameters ``measuring_plane`` and ``highest_plane``) is
refused ``INVALID_GOAL`` without being shown. The terminal shows what to do (pose k of N,
the plane, home mark or measure), the table position live from the driver's
``/joint_states`` (the encoders), and jogs the table through the driver's
``/rps/driver/move``:

* arrow keys: x (left / right) and y (down / up) by the current step;
* ``+`` / ``-``: the step (0.01, 0.1, 1, 5 mm);
* a typed increment, ``x 0.25`` or ``y -1`` then Enter: a relative jog of that many mm;
* Enter on an empty line: confirm; ``a`` then Enter: refuse the request (abort).

A typed number only ever moves the table; the confirmed measurement is the table position
the driver reports at the moment of the confirmation, never a typed value.
"""
import faulthandler
import os
import select
import sys
import termios
import threading
import tty

import numpy as np
import rclpy
from rclpy.action import CancelResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState

from rps_calib.nodes.common import (CALLBACK_GRACE, declare_all, MODEL_PARAMS, model_from_params,
                                    quiet_further_interrupts, serve_action, SingleGoal,
                                    StartupError)
from rps_calib.nodes.compat import (join_executor_pool, LockedActionClient, PeerGone, run_goal,
                                    SpinThread)
from rps_calib.nodes.conversions import M_PER_MM, MM_PER_M
from rps_calib.nodes.operator_sim import align_goal_problem
from rps_calib.nodes.qos import SENSOR
from rps_calib.nodes.single_server import refuse_if_served
from rps_calib.suite import names
from rps_calib_msgs.action import Align, MoveActuators

STEPS = (0.01, 0.1, 1.0, 5.0)
ARROWS = {'\x1b[A': (0, +1), '\x1b[B': (0, -1), '\x1b[C': (+1, 0), '\x1b[D': (-1, 0)}
#: Longest wait for a jog, s.
JOG_TIMEOUT = 60.0


def parse_increment(line):
    """``'x 0.25'`` -> ``(0.25, 0.0)`` mm; raise ValueError with the expected form."""
    parts = line.replace('=', ' ').split()
    if len(parts) != 2 or parts[0].lower() not in ('x', 'y'):
        raise ValueError(f'{line!r}: type an axis and an increment in mm, e.g. "x 0.25" or '
                         '"y -1" (a number alone is not accepted)')
    try:
        value = float(parts[1])
    except ValueError:
        raise ValueError(f'{parts[1]!r} is not a number of mm') from None
    if not np.isfinite(value) or abs(value) > 50.0:
        raise ValueError(f'increment {value} mm: at most ±50 mm per jog')
    return (value, 0.0) if parts[0].lower() == 'x' else (0.0, value)


class Console:
    """The screen and the key handling (no ROS): the node feeds it and applies its actions.

    Parameters
    ----------
    out : file
        The terminal to draw on.
    """

    def __init__(self, out):
        self.out = out
        self.step = 0.1
        self.line = ''
        self.message = ''

    def draw(self, request, table):
        """Redraw the screen for ``request`` (an Align goal or None) and ``table`` (mm)."""
        rows = ['rps-calib operator: table alignment (/rps/operator/align)', '']
        if request is None:
            rows.append('Waiting for an alignment request from the controller ...')
        else:
            plane = request.plane_z * MM_PER_M
            # A home carries the index of its plane's first pose: it is no pose itself.
            where = (f'Home of plane {plane:g} mm   (before pose {request.pose_index + 1} of '
                     f'{request.pose_count})' if request.mark else
                     f'Pose {request.pose_index + 1} of {request.pose_count}   plane '
                     f'{plane:g} mm')
            what = ('HOME: mark the touch point of the probe ball on the table'
                    if request.mark else
                    'MEASURE: jog the table until the mark lies under the probe ball')
            rows += [where, what]
        rows.append('')
        rows.append('Table (encoders): ' + ('no /joint_states yet' if table is None else
                                            f'x {table[0]:+10.4f} mm   y {table[1]:+10.4f} mm'))
        rows += [f'Step {self.step:g} mm   arrows: jog   +/-: step   "x 0.25" Enter: jog x',
                 'Enter on an empty line: confirm   "a" Enter: refuse', '',
                 f'> {self.line}', self.message]
        self.out.write('\x1b[H\x1b[2J' + '\r\n'.join(rows) + '\r\n')
        self.out.flush()

    def key(self, key):
        """Handle one key; return an action: ``('jog', dx, dy)``, ``('confirm',)``,
        ``('refuse',)`` or None."""
        if key in ARROWS:
            dx, dy = ARROWS[key]
            return ('jog', dx * self.step, dy * self.step)
        if key in ('+', '-') and not self.line:
            i = STEPS.index(self.step) if self.step in STEPS else 1
            self.step = STEPS[min(len(STEPS) - 1, i + 1) if key == '+' else max(0, i - 1)]
            return None
        if key in ('\r', '\n'):
            line, self.line = self.line.strip(), ''
            if not line:
                return ('confirm',)
            if line.lower() == 'a':
                return ('refuse',)
            try:
                dx, dy = parse_increment(line)
            except ValueError as exc:
                self.message = str(exc)
                return None
            return ('jog', dx, dy)
        if key in ('\x7f', '\b'):
            self.line = self.line[:-1]
            return None
        if len(key) == 1 and key.isprintable():
            self.line += key
        return None


class OperatorConsoleNode(Node):
    """The Align server whose operator is the person at the console."""

    def __init__(self, namespace='/'):
        super().__init__('operator_console', namespace=namespace)
        refuse_if_served(self)
        geometry, _ = model_from_params(declare_all(self, MODEL_PARAMS))
        #: The machine's planes (nominal heights, mm): a request for another is refused.
        self.planes = (geometry.measuring_plane, geometry.highest_plane)
        self._lock = threading.Lock()
        self.request = None
        self.table = None
        self._answer = None
        self._answered = threading.Condition(self._lock)
        self._closing = False
        group = ReentrantCallbackGroup()
        self.create_subscription(JointState, names.JOINT_STATES, self.joints_callback,
                                 SENSOR, callback_group=group)
        self.move = LockedActionClient(self, MoveActuators, names.DRIVER_MOVE,
                                       callback_group=group)
        #: One alignment request at a time (the person answers one).
        self.single_goal = SingleGoal(self.get_logger())
        self._server = serve_action(self, Align, names.OPERATOR_ALIGN, self.align_callback,
                                    self.single_goal,
                                    goal_callback=self._one_at_a_time,
                                    cancel_callback=lambda _: CancelResponse.ACCEPT,
                                    callback_group=group)

    def _one_at_a_time(self, goal):
        return self.single_goal.accept('rejected an Align goal: another alignment request is '
                                       'waiting for the person (one at a time)')

    def joints_callback(self, msg):
        """The table position from the encoders, mm."""
        names = list(msg.name)
        if 'table_x' in names and 'table_y' in names:
            with self._lock:
                self.table = np.array([msg.position[names.index('table_x')],
                                       msg.position[names.index('table_y')]]) * MM_PER_M

    def align_callback(self, goal_handle):
        """Show the request; wait for the person's confirm / refuse, or a cancel."""
        result = Align.Result()
        problem = align_goal_problem(goal_handle.request, self.planes)
        if problem:
            result.error_code, result.error_string = Align.Result.INVALID_GOAL, problem
            goal_handle.abort()
            return result
        with self._lock:
            self.request, self._answer = goal_handle.request, None
            while self._answer is None and not goal_handle.is_cancel_requested \
                    and self.context.ok() and not self._closing:
                self._answered.wait(0.1)
            answer, self.request = self._answer, None
        if answer is None and goal_handle.is_cancel_requested:
            result.error_code, result.error_string = Align.Result.CANCELED, 'canceled'
            goal_handle.canceled()
        elif answer is None:
            result.error_code = Align.Result.REFUSED
            result.error_string = 'the operator console was closed'
            goal_handle.abort()
        elif answer[0] == 'confirm':
            result.error_code = Align.Result.CONFIRMED
            result.table_x, result.table_y = (float(v) * M_PER_MM for v in answer[1])
            goal_handle.succeed()
        else:
            result.error_code = Align.Result.REFUSED
            result.error_string = 'refused by the operator at the console'
            goal_handle.abort()
        return result

    def close(self):
        """The console is closing: a request still waiting is refused."""
        with self._lock:
            self._closing = True
            self._answered.notify_all()

    def answer(self, kind, table=None):
        """The person's answer to the current request."""
        with self._lock:
            self._answer = (kind, table)
            self._answered.notify_all()

    def jog(self, delta):
        """Move the table by ``delta`` (mm) through the driver; return (table mm, message).

        The jog starts from the encoders' reading now (a zero-length move's result), not
        from the last ``/joint_states`` message, which may predate the previous jog."""
        table = self.read_encoders()
        if table is None:
            return None, 'the driver did not answer (is it running?)'
        result = self._move(table + np.asarray(delta))
        if result is None:
            return None, 'the driver did not answer the jog'
        if result.error_code != MoveActuators.Result.SUCCESSFUL:
            return None, f'jog refused: {result.error_string}'
        return np.array(result.table) * MM_PER_M, f'jogged by {np.round(delta, 4).tolist()} mm'

    def read_encoders(self):
        """The table position now (mm): a zero-length move's result from the driver."""
        result = self._move(None)
        return None if result is None else np.array(result.table) * MM_PER_M

    def _move(self, table):
        if not self.move.wait_for_server(timeout_sec=5.0):
            return None
        goal = MoveActuators.Goal(table=[] if table is None else
                                  [float(v) * M_PER_MM for v in table])
        try:
            outcome = run_goal(self.move, goal, JOG_TIMEOUT, names.DRIVER_MOVE, self.context)
        except PeerGone:
            return None     # the driver left the graph or did not answer: said by the caller
        return outcome.result


def _read_key(fd, timeout):
    """One key (an escape sequence as one string) or None after ``timeout`` s."""
    if not select.select([fd], [], [], timeout)[0]:
        return None
    key = os.read(fd, 1).decode(errors='replace')
    if key == '\x1b' and select.select([fd], [], [], 0.05)[0]:
        key += os.read(fd, 2).decode(errors='replace')
    return key


def run_console(stdin=None, stdout=None, namespace='/'):
    """Run the console in ``namespace`` until Ctrl-C (or end of input); return the exit
    status (1 at once, with the reason on standard error, when another node already serves
    the align action)."""
    stdin = stdin or sys.stdin
    stdout = stdout or sys.stdout
    faulthandler.enable()   # a crash in the C layers leaves a Python traceback
    rclpy.init()
    try:
        node = OperatorConsoleNode(namespace)
    except StartupError as exc:
        rclpy.try_shutdown()
        sys.stderr.write(f'rps-calib operator: {exc}\n')
        return 1
    fd = stdin.fileno()
    saved = termios.tcgetattr(fd) if os.isatty(fd) else None
    executor = MultiThreadedExecutor(num_threads=3)
    executor.add_node(node)
    spinner = SpinThread(executor, 'operator_console spin')
    console = Console(stdout)
    try:
        if saved is not None:
            tty.setraw(fd)
        while node.context.ok():
            with node._lock:
                request, table = node.request, node.table
            console.draw(request, table)
            key = _read_key(fd, 0.1)
            if key is None:
                continue
            if key in ('\x03', '\x04', ''):            # Ctrl-C, Ctrl-D, end of input
                return 0
            action = console.key(key)
            if action is None:
                continue
            if request is None:
                console.message = 'no alignment request: nothing to jog or confirm'
            elif action[0] == 'jog':
                _, console.message = node.jog(action[1:])
            elif action[0] == 'confirm':
                reading = node.read_encoders()
                if reading is None:
                    console.message = 'could not read the encoders from the driver'
                else:
                    node.answer('confirm', reading)
                    console.message = (f'confirmed: table x {reading[0]:+.4f} mm, '
                                       f'y {reading[1]:+.4f} mm (encoders)')
            else:
                node.answer('refuse')
                console.message = 'refused'
        return 0                                        # SIGINT / SIGTERM: rclpy shut down
    finally:
        quiet_further_interrupts()
        if saved is not None:
            termios.tcsetattr(fd, termios.TCSADRAIN, saved)
        stdout.write('\r\n')
        # The spinning thread must be out of rclpy before the interpreter finalises (see
        # SpinThread), the request's callback ended before the node goes (join_executor_pool).
        node.close()
        spinner.stop(CALLBACK_GRACE)
        executor.shutdown()
        if join_executor_pool(executor, CALLBACK_GRACE):
            node.destroy_node()
        rclpy.try_shutdown()
        quiet_further_interrupts()
