"""Plumbing shared by the rps_calib nodes: parameter specs, ``--help``, ``main()``, goals.

Each node lists its ROS parameters once, as :class:`Param` specs: :func:`declare_all`
declares them with a ``ParameterDescriptor`` (description with the unit, range,
``read_only``) and checks the values given at start; :func:`help_text` prints the same
list for ``--help`` without touching DDS. :func:`run_node` is the Jazzy ``main()``
pattern with a multi-threaded executor (the nodes' actions and services use reentrant
callback groups).
"""
import dataclasses
import errno
import faulthandler
import functools
import math
import os
import signal
import sys
import threading
import time
import traceback

import rclpy
from rclpy.action import ActionServer, GoalResponse
from rclpy.executors import (ExternalShutdownException, MultiThreadedExecutor,
                             SingleThreadedExecutor)
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)

from rps_calib.model.bounds import clip_text
from rps_calib.model.geometry import Geometry, MachineLimits
# LockedActionClient is re-exported for the controller (see compat for the workarounds),
# LATCHED and RELIABLE for the nodes (defined in rps_calib.nodes.qos with the other profiles).
from rps_calib.nodes.compat import join_executor_pool, LockedActionClient, RCLError  # noqa: F401
from rps_calib.nodes.qos import LATCHED, RELIABLE  # noqa: F401

#: How long a stopping node waits for its running callbacks, s (they end when they see the
#: context shut down).
CALLBACK_GRACE = 3.0

_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
          float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING,
          tuple: ParameterType.PARAMETER_STRING_ARRAY}
_TYPE_NAMES = {tuple: 'string[]'}


def quiet_on_shutdown(result_type):
    """Decorate an action execute callback (a node method) for Ctrl-C mid-goal.

    rclpy's SIGINT handler shuts the context down while the callback runs; its next
    ``publish`` / ``publish_feedback`` then raises ``RCLError`` however recently the
    callback checked ``context.ok()``. Such an error ends the goal with
    :func:`shutdown_result` (nothing can be sent any more) and a log line instead of a
    traceback; an ``RCLError`` while the context is still ok is raised as before (to
    :func:`truthful`).
    """
    def decorate(callback):
        @functools.wraps(callback)
        def run(node, goal_handle):
            try:
                return callback(node, goal_handle)
            except RCLError:
                if node.context.ok():
                    raise
                node.get_logger().info('shutting down: the goal ended unfinished')
                return shutdown_result(result_type)
        return run
    return decorate


def shutdown_result(result_type):
    """The result of a goal cut short by the node stopping: INTERNAL_ERROR with the reason."""
    return result_type(error_code=result_type.INTERNAL_ERROR,
                       error_string='the server is shutting down: the goal ended unfinished')


#: ``errno`` values of a write the file system refused (the reason names the file).
_WRITE_ERRORS = (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EFBIG)


def failure_reason(exc):
    """``(storage, reason)`` for an exception that ended a goal.

    ``storage`` is true for a write the file system refused (``OSError`` ENOSPC, EDQUOT,
    EROFS, EFBIG): the reason is then ``"cannot write FILE: No space left on device"``;
    anything else is an internal error, ``"internal error: TYPE: MESSAGE"``.
    """
    if isinstance(exc, OSError) and exc.errno in _WRITE_ERRORS:
        where = exc.filename if exc.filename is not None else 'a file'
        return True, f'cannot write {where}: {exc.strerror or os.strerror(exc.errno)}'
    return False, f'internal error: {type(exc).__name__}: {clip_text(exc, 200)}'


def truthful(node, action_type, execute):
    """``execute`` (an action execute callback) whose goal always ends with a true result.

    The action counterpart of :func:`answer_always`. Whatever ``execute`` raises, the goal
    ends ABORTED with an explicit failure code and the reason in ``error_string``
    (:func:`failure_reason`), logged once (:class:`LogLimiter`, with the traceback): a
    refused write gets the action's ``FAILED`` code where it has one, anything else
    ``INTERNAL_ERROR``. Every action's ``INTERNAL_ERROR`` is 0, the message default, so a
    result nobody filled in never reads as success either; a result returned with it and no
    reason gets one. Without this rclpy aborts the goal with the default result and an
    empty ``error_string``.

    Parameters
    ----------
    node : rclpy.node.Node
        Its logger and context.
    action_type
        The action (``rps_calib_msgs.action.*``): its ``Result`` has ``error_code``,
        ``error_string`` and ``INTERNAL_ERROR``.
    execute : callable
        ``execute(goal_handle) -> Result``.
    """
    result_type = action_type.Result

    @functools.wraps(execute)
    def run(goal_handle):
        try:
            result = execute(goal_handle)
        except Exception as exc:  # noqa: BLE001 -- answered with a failure, not raised on
            if isinstance(exc, RCLError) and not node.context.ok():
                return shutdown_result(result_type)
            storage, reason = failure_reason(exc)
            code = (getattr(result_type, 'FAILED', result_type.INTERNAL_ERROR) if storage
                    else result_type.INTERNAL_ERROR)
            _FAILURES.log(node.get_logger().error,
                          f'{action_type.__name__} goal failed: {reason}' +
                          ('' if storage else '\n' + traceback.format_exc(limit=-3)))
            result = result_type(error_code=code, error_string=reason)
            if goal_handle.is_active and node.context.ok():
                goal_handle.abort()
        if result is None:
            result = result_type()
        if result.error_code == result_type.INTERNAL_ERROR and not result.error_string:
            result.error_string = 'internal error: the server ended the goal without a result'
        return result
    return run


def serve_action(node, action_type, name, execute, single_goal=None, **kwargs):
    """The one way the suite creates an action server: ``execute`` made :func:`truthful`.

    Parameters
    ----------
    node : rclpy.node.Node
    action_type, name
        As for ``rclpy.action.ActionServer``.
    execute : callable
        The execute callback, ``execute(goal_handle) -> Result``.
    single_goal : SingleGoal, optional
        Released when the goal ends (:meth:`SingleGoal.releasing`), however it ends.
    **kwargs
        The other ``ActionServer`` arguments (goal / cancel callbacks, callback group).
    """
    run = truthful(node, action_type, execute)
    if single_goal is not None:
        run = single_goal.releasing(run)
    return ActionServer(node, action_type, name, run, **kwargs)


class LogLimiter:
    """At most ``burst`` log lines per ``period`` seconds; the rest counted, not written.

    For lines anyone on the domain can cause (refused hand-offs, ignored parameter sets,
    failed requests): a flood of them fills neither the node log nor the ROS log. The first
    line written after some were held back says how many.

    Parameters
    ----------
    burst : int
        Lines allowed per period.
    period : float
        Length of a period, s.
    """

    def __init__(self, burst=5, period=10.0):
        self.burst, self.period = int(burst), float(period)
        self._lock = threading.Lock()
        self._start = -math.inf
        self._written = 0
        self.suppressed = 0

    def allow(self):
        """``(write, held)``: whether to write a line now and how many were held back."""
        now = time.monotonic()
        with self._lock:
            if now - self._start >= self.period:
                self._start, self._written = now, 0
            if self._written >= self.burst:
                self.suppressed += 1
                return False, 0
            self._written += 1
            held, self.suppressed = self.suppressed, 0
            return True, held

    def log(self, method, text):
        """Write ``text`` with the logger ``method`` (e.g. ``logger.warning``) if allowed."""
        write, held = self.allow()
        if write:
            method(text + (f' ({held} similar lines held back)' if held else ''))


def answer_always(fail):
    """Decorate a service callback (a node method) so that no request goes unanswered.

    Any exception the callback raises (a bug, an input no check foresaw, a full disk:
    "cannot write FILE: No space left on device", :func:`failure_reason`) becomes
    ``fail(response, reason)``, an error response with the reason, and one error log line
    (:class:`LogLimiter`: a flood of failing requests writes a few lines); the node keeps
    serving. Without
    this rclpy drops the request and the client waits forever ("exception was never
    retrieved" in the log).

    Parameters
    ----------
    fail : callable
        ``fail(node, response, reason) -> response``: marks a fresh response failed with
        ``reason``.
    """
    def decorate(callback):
        @functools.wraps(callback)
        def run(node, request, response):
            try:
                return callback(node, request, response)
            except Exception as exc:  # noqa: BLE001 -- answered, not raised to the executor
                storage, reason = failure_reason(exc)
                if not storage:
                    reason = (f'internal error, request not served: {type(exc).__name__}: '
                              f'{clip_text(exc, 160)}')
                _FAILURES.log(node.get_logger().error, f'{callback.__name__}: {reason}')
                return fail(node, type(response)(), reason)
        return run
    return decorate


_FAILURES = LogLimiter()


def failed_response(node, response, reason):
    """The ``fail`` of :func:`answer_always` for responses with ``success`` and ``message``."""
    response.success, response.message = False, reason
    return response


class SingleGoal:
    """One running goal over one or more action servers; a further goal is rejected.

    The node's ``goal_callback`` returns :meth:`accept`: ``ACCEPT`` and the goal becomes the
    running one, or ``REJECT`` with the reason in the node log (a goal response carries no
    reason) while another goal runs; the execute callback calls :meth:`release` when its
    goal ends, however it ends (or is wrapped by :meth:`releasing`). ros2/examples'
    ``server_single_goal`` also keeps one goal under a lock, but aborts the running goal in
    favour of the new one; here the running goal (a calibration, a motion) is never cut
    short by another client, as a motion controller runs one motion at a time.

    Parameters
    ----------
    logger : rclpy logger
        Where rejections are written.
    """

    def __init__(self, logger):
        self._logger = logger
        self._lock = threading.Lock()
        self._running = False

    def accept(self, rejection):
        """``GoalResponse.ACCEPT`` (now running) or ``REJECT`` logging ``rejection``.

        Parameters
        ----------
        rejection : str
            The log line if rejected: which goal and why.
        """
        with self._lock:
            if self._running:
                self._logger.warn(rejection)
                return GoalResponse.REJECT
            self._running = True
        return GoalResponse.ACCEPT

    def release(self):
        """The running goal has ended: the next one may be accepted."""
        with self._lock:
            self._running = False

    def releasing(self, execute):
        """``execute`` (an action execute callback) that calls :meth:`release` when it ends.

        However the goal ends (result, exception), and before rclpy sends its result: a
        client that sends its next goal once it has the result finds the policy free.
        """
        @functools.wraps(execute)
        def run(goal_handle):
            try:
                return execute(goal_handle)
            finally:
                self.release()
        return run


def end_goal(goal_handle, code, success, canceled):
    """Set an action goal's final state from its result ``code``.

    ``success`` -> succeeded; ``canceled`` while a cancel was requested -> canceled (rclpy
    refuses ``canceled()`` on a goal nobody asked to cancel); anything else -> aborted.
    """
    if code == success:
        goal_handle.succeed()
    elif code == canceled and goal_handle.is_cancel_requested:
        goal_handle.canceled()
    else:
        goal_handle.abort()


class StartupError(ValueError):
    """A node cannot start: bad parameter, unreadable file (the message says which)."""


@dataclasses.dataclass(frozen=True)
class Param:
    """One ROS parameter of a node.

    Attributes
    ----------
    name : str
    default : bool, int, float, str or tuple of str
        Also fixes the type (a tuple: a string array, declared as a list; it must not be
        empty, an empty list has no ROS type).
    description : str
        What it is, with the unit in brackets, e.g. ``'[mm] leg stroke minimum'``.
    low, high : float, optional
        Inclusive range (numbers only); ``low_open`` makes the lower bound exclusive
        (checked at start; the descriptor's range is always inclusive).
    read_only : bool
        Cannot change after start (geometry, files).
    """

    name: str
    default: object
    description: str
    low: float = None
    high: float = None
    low_open: bool = False
    read_only: bool = True

    @property
    def type(self):
        return type(self.default)

    @property
    def type_name(self):
        return _TYPE_NAMES.get(self.type, self.type.__name__)

    def descriptor(self):
        d = ParameterDescriptor(name=self.name, type=_TYPES[self.type],
                                description=self.description, read_only=self.read_only)
        if self.low is not None and self.type in (int, float):
            if self.type is int:
                d.integer_range = [IntegerRange(from_value=int(self.low),
                                                to_value=int(self.high), step=0)]
            else:
                d.floating_point_range = [FloatingPointRange(
                    from_value=float(self.low), to_value=float(self.high), step=0.0)]
        return d

    def check(self, value):
        """Raise StartupError naming the parameter if ``value`` is out of range."""
        if self.type is float and not math.isfinite(value):
            raise StartupError(f'parameter {self.name} = {value!r} must be finite')
        if self.low is not None:
            below = value <= self.low if self.low_open else value < self.low
            if below or value > self.high:
                left = '(' if self.low_open else '['
                raise StartupError(f'parameter {self.name} = {value!r} is outside '
                                   f'{left}{self.low:.10g}, {self.high:.10g}]')

    def usage(self):
        rng = ''
        if self.low is not None:
            rng = f' in {"(" if self.low_open else "["}{self.low:.10g}, {self.high:.10g}]'
        ro = ', read-only' if self.read_only else ''
        default = list(self.default) if self.type is tuple else self.default
        return (f'  {self.name} ({self.type_name}, default {default!r}{rng}{ro})\n'
                f'      {self.description}')


def declare_all(node, params):
    """Declare ``params`` on ``node``, check them and return ``{name: value}``.

    Raises
    ------
    StartupError
        A value of the wrong type or outside its range.
    """
    values = {}
    for p in params:
        try:
            default = list(p.default) if p.type is tuple else p.default
            node.declare_parameter(p.name, default, p.descriptor())
        except Exception as exc:  # noqa: BLE001 -- rclpy raises several types here
            raise StartupError(f'parameter {p.name}: {exc}') from None
        value = node.get_parameter(p.name).value
        if p.type is float and isinstance(value, int):
            value = float(value)
        p.check(value)
        values[p.name] = value
    return values


#: The nominal geometry and machine limits of the model (kinematics and controller nodes).
MODEL_PARAMS = (
    Param('base_radius', 200.0, '[mm] R, radius of the revolute joints on the base',
          1.0, 10000.0),
    Param('platform_radius', 140.0, '[mm] r, radius of the spherical joints on the platform',
          1.0, 10000.0),
    Param('focus_offset', 244.0, '[mm] f, nominal focus distance above the platform centre',
          0.0, 10000.0),
    Param('measuring_plane', 1015.0, '[mm] nominal height h_m of the measuring plane',
          1.0, 10000.0),
    Param('highest_plane', 1215.0, '[mm] height of the highest plane of the accuracy score',
          1.0, 10000.0),
    Param('stroke_min', 730.0, '[mm] smallest leg input', 0.0, 10000.0),
    Param('stroke_max', 1040.0, '[mm] largest leg input', 0.0, 10000.0),
    Param('table_travel', 150.0, '[mm] half travel of the X-Y table per axis', 0.0, 10000.0,
          low_open=True),
    Param('tilt_max_deg', 21.0, '[deg] largest tilt of the focus axis from z', 0.0, 89.0,
          low_open=True),
)


def model_from_params(values):
    """(Geometry, MachineLimits) from the values of :data:`MODEL_PARAMS`.

    Raises
    ------
    StartupError
        Inconsistent values (e.g. stroke_min >= stroke_max), naming them.
    """
    try:
        geometry = Geometry(**{k: values[k] for k in (
            'base_radius', 'platform_radius', 'focus_offset', 'measuring_plane',
            'highest_plane')})
        limits = MachineLimits(stroke_min=values['stroke_min'],
                               stroke_max=values['stroke_max'],
                               table_travel=values['table_travel'],
                               tilt_max=math.radians(values['tilt_max_deg']))
    except ValueError as exc:
        raise StartupError(f'parameters: {exc}') from None
    return geometry, limits


def help_text(name, summary, params, extra=''):
    """The ``--help`` text of a node: usage, summary, parameters, and ``extra``."""
    lines = [f'usage: {name} [--help] [--ros-args -p NAME:=VALUE ...]', '', summary.strip(),
             '', 'ROS parameters:']
    lines += [p.usage() for p in params]
    if extra:
        lines += ['', extra.strip()]
    return '\n'.join(lines)


def quiet_further_interrupts():
    """From now on (a node stopping), SIGINT and SIGTERM are ignored: nothing can cut in.

    A second Ctrl-C while the node shuts down (callbacks ending, the node being destroyed,
    a bag being closed, the interpreter finalising) would otherwise raise
    ``KeyboardInterrupt`` in the middle of it, or kill the process with the default
    action: a traceback, a half-done shutdown and exit status -2. ``SIG_IGN`` (not a
    Python handler) also survives the interpreter's finalisation. Call from the main
    thread, again after ``rclpy.try_shutdown`` (which restores the handlers it replaced).

    SIGTERM is ignored too from then on: rclpy's own SIGTERM handler, run once the executor
    is shut down, can crash the process (a driver stopping under ``rps-calib up`` died with
    SIGSEGV in the pool join, the main thread inside that handler); a node that is already
    stopping needs no second request, and SIGKILL still ends one that hangs.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def _interrupt_once(signum, frame):
    """The Python SIGINT handler of a node: the first Ctrl-C raises ``KeyboardInterrupt``
    (as Python's default does) and, in the same step, ignores further ones.

    :func:`run_node` also ignores them (:func:`quiet_further_interrupts`), but only in its
    ``finally``: a Ctrl-C of a burst that lands after ``spin()`` ended and before that line
    raised a second ``KeyboardInterrupt`` there (a traceback and exit status -2, seen for
    the controller under repeated Ctrl-C).
    """
    quiet_further_interrupts()
    raise KeyboardInterrupt


def help_requested(args=None):
    """Whether the command line ``args`` (default ``sys.argv[1:]``) asks for ``--help``.

    Only outside the ``--ros-args`` part (there ``-h`` could be a value).
    """
    argv = sys.argv[1:] if args is None else list(args)
    ros_part = argv[argv.index('--ros-args'):] if '--ros-args' in argv else []
    return any(a in ('-h', '--help') for a in argv if a not in ros_part)


def run_node(factory, name, help_message, args=None, threads=4, errors=(ValueError,)):
    """The Jazzy ``main()``: ``--help`` without DDS, then spin ``factory()`` until Ctrl-C.

    rclpy's SIGINT handler shuts the context down under the running executor; the
    executor's next wait set then fails with ``RCLError`` ("context is not valid")
    instead of raising ``ExternalShutdownException`` now and then. That is a shutdown
    too, not a failure: it is recognised by the context no longer being ok. Callbacks that
    are still running (a motion, a campaign) see the context shut down and end; the node is
    destroyed only after they have (:func:`~rps_calib.nodes.compat.join_executor_pool`);
    one still running :data:`CALLBACK_GRACE` s after the stop does not hold the process:
    it exits then (``os._exit``), so SIGINT / SIGTERM stop a node within a bounded time.
    Further Ctrl-Cs while it stops are ignored (:func:`quiet_further_interrupts`): it exits
    0 without a traceback.

    Parameters
    ----------
    factory : callable
        Makes the node (after ``rclpy.init``).
    name : str
        Executable name, for error messages.
    help_message : str
        Printed for ``-h`` / ``--help`` (outside the ``--ros-args`` part).
    args : list of str, optional
        Command line (default ``sys.argv[1:]``).
    threads : int
        Worker threads of the multi-threaded executor; 1 = a single-threaded executor
        (callbacks on the spinning thread, no pool hand-off: the recorder).
    errors : tuple of exception types
        Start-up errors reported as ``NAME: error: ...`` with exit code 1.

    Returns
    -------
    int
        0 after Ctrl-C / external shutdown, 1 when the node could not start.
    """
    if help_requested(args):
        print(help_message)
        return 0
    faulthandler.enable()   # a crash in the C layers leaves a Python traceback in the log
    signal.signal(signal.SIGINT, _interrupt_once)   # before rclpy.init, which chains to it
    rclpy.init(args=args)
    node = None
    ended = True
    executor = (SingleThreadedExecutor() if threads == 1 else
                MultiThreadedExecutor(num_threads=threads))
    try:
        node = factory()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        if rclpy.ok():
            raise
    except errors as exc:
        print(f'{name}: error: {exc}', file=sys.stderr)
        return 1
    finally:
        quiet_further_interrupts()
        executor.shutdown()
        # Destroying the node under a callback that still runs can crash (ros2/rclpy#893);
        # a callback that outlives the grace keeps the node until the process exits.
        ended = join_executor_pool(executor, CALLBACK_GRACE)
        if ended and node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        quiet_further_interrupts()
    if not ended:
        # The pool's threads are joined at interpreter exit: a callback stuck in a wait
        # (a dead peer, a blocked write) would hold the process for as long. Stop now.
        print(f'{name}: a callback did not end within {CALLBACK_GRACE:g} s of the stop; '
              'exiting without it', file=sys.stderr, flush=True)
        sys.stdout.flush()
        os._exit(0)
    return 0
