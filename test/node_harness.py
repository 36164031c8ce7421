"""Shared pytest helper: run rps_calib node processes on a private DDS domain and talk to them.

Usage (one harness per test module)::

    import node_harness

    @pytest.fixture(scope='module')
    def system(tmp_path_factory):
        with node_harness.Harness(tmp_path_factory.mktemp('nodes'), offset=3) as h:
            h.start('kinematics')
            h.start('driver', machine_file='...', time_scale=50.0)
            yield h

    def test_fk(system):
        client = system.client(ForwardKinematics, '/rps/forward_kinematics')
        response = system.call(client, ForwardKinematics.Request(legs=[...]))

(``conftest.harness`` is such a fixture, without nodes, for a module with a
``HARNESS_OFFSET``.)

What it guarantees:

* **A private domain.** Every harness leases a ``ROS_DOMAIN_ID`` from
  :class:`rps_calib.suite.domain_lease.DomainLease` (an exclusive ``flock``, the same lease
  as the demo's, the benchmarks' and the other node tests'), starting the search from this
  process's pid and the module's ``offset``, so two stacks on this machine (other modules,
  other pytest runs, a demo) never share a domain. Discovery stays on loopback
  (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``).
* **Real processes.** :meth:`Harness.start` runs ``install/rps_calib/lib/rps_calib/<name>``
  with ``--ros-args -p key:=value ...`` in its own session, output to
  ``<tmp>/logs/<name>.log`` (shown by :meth:`Harness.logs` on failure).
* **Bounded waits.** Every wait takes a timeout and raises :class:`HarnessError`, with
  the node logs, instead of hanging.
* **Nothing left behind.** :meth:`Harness.close` (and leaving the ``with`` block, and
  ``atexit``) sends SIGINT to every process group, then SIGKILL after a grace period.

The test process's own rclpy node lives in a separate ``rclpy.Context`` on the same
domain, spun by a multi-threaded executor on a background thread.

A node a test starts and stops itself, perhaps several times (the recorder and replay
tests), runs in :meth:`Harness.running`: under a node name of its own (``<name>_<n>``, so
waits can tell it from endpoints a killed predecessor leaves in discovery), not watched by
the other waits (it may exit by design), stopped when the ``with`` block ends.
:meth:`Harness.wait_ready` waits until a node answers its parameter service.
"""
import atexit
from contextlib import contextmanager
import itertools
import os
from pathlib import Path
import signal
import subprocess
import threading
import time

import rclpy
from rcl_interfaces.srv import GetParameters
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
import waiting

from rps_calib.nodes.compat import (call_service, DISCOVERY_SETTLE, LockedActionClient,
                                    wait_future)
from rps_calib.nodes.qos import RECORDS, SENSOR  # noqa: F401 -- SENSOR for the tests
from rps_calib.suite.domain_lease import DomainLease
from rps_calib.suite.process_group import format_parameter

ROOT = Path(__file__).resolve().parents[1]
#: Where colcon installs the node executables.
BIN_DIR = ROOT / 'install' / 'rps_calib' / 'lib' / 'rps_calib'
#: Default timeout of every wait, s.
TIMEOUT = 30.0
#: SIGINT -> SIGKILL grace period when stopping a node, s.
GRACE = 5.0


_LIVE = set()
_NAMES = itertools.count()
#: Longest wait for one answer of a readiness probe before it is asked again, s.
PROBE_RETRY = 2.0


class Messages(list):
    """Messages received on a topic, in order, with their source stamps (``source_ns``)."""

    def __init__(self):
        super().__init__()
        self.source_ns = []

    def add(self, msg, info):
        self.source_ns.append(int(info['source_timestamp']))
        self.append(msg)

    def clear(self):
        super().clear()
        self.source_ns.clear()


class HarnessError(waiting.WaitTimeout):
    """A wait timed out or a node died; the message carries the node logs."""


def executable(name):
    """Path of the installed node executable ``name``."""
    path = BIN_DIR / name
    if not path.exists():
        raise HarnessError(f'{path} does not exist: run `make build`')
    return path


class NodeProcess:
    """One node process started by :meth:`Harness.start`.

    ``node_name`` is its ROS node name if the harness gave it one (else None); ``watched``
    whether :meth:`Harness.check_alive` raises when it has exited.
    """

    def __init__(self, name, argv, env, log_path, node_name=None, watched=True):
        self.name = name
        self.node_name = node_name
        self.watched = watched
        self.argv = argv
        self.log_path = log_path
        self._log = open(log_path, 'ab')
        self.popen = subprocess.Popen(argv, env=env, stdout=self._log, stderr=subprocess.STDOUT,
                                      stdin=subprocess.DEVNULL, start_new_session=True)
        _LIVE.add(self)

    @property
    def pid(self):
        return self.popen.pid

    def alive(self):
        return self.popen.poll() is None

    def poll(self):
        """The exit code, or None while it runs."""
        return self.popen.poll()

    def wait(self, timeout):
        """Wait up to ``timeout`` s for the process to exit; return its exit code."""
        return self.popen.wait(timeout=timeout)

    @property
    def returncode(self):
        return self.popen.returncode

    def signal(self, sig):
        """Send ``sig`` to the node's process group (if it still runs)."""
        if self.alive():
            try:
                os.killpg(self.popen.pid, sig)
            except ProcessLookupError:
                pass

    def stop(self, grace=GRACE):
        """SIGINT, wait ``grace`` s, then SIGKILL; return the exit code."""
        if self.alive():
            self.signal(signal.SIGINT)
            try:
                self.popen.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                self.signal(signal.SIGKILL)
                self.popen.wait(timeout=grace)
        self._log.close()
        _LIVE.discard(self)
        return self.popen.returncode

    def kill(self):
        """SIGKILL at once (a crash), wait, return the exit code."""
        self.signal(signal.SIGKILL)
        self.popen.wait(timeout=GRACE)
        return self.stop()

    def output(self):
        """Everything the node wrote so far."""
        if not self._log.closed:
            self._log.flush()
        return Path(self.log_path).read_text(errors='replace')


@atexit.register
def _kill_leftovers():
    for process in list(_LIVE):
        process.stop(grace=1.0)


class Harness:
    """Node processes on a leased domain plus an in-process rclpy node to talk to them.

    Parameters
    ----------
    tmp_dir : path
        Directory for logs (``logs/``) and whatever the test puts there.
    offset : int
        Per-module offset of the domain id search (distinct per test module).
    timeout : float
        Default timeout of every wait, s.
    """

    def __init__(self, tmp_dir, offset=0, timeout=TIMEOUT):
        self.tmp_dir = Path(tmp_dir)
        self.log_dir = self.tmp_dir / 'logs'
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.timeout = timeout
        self.lease = DomainLease(offset)
        self.domain_id = self.lease.domain_id
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain_id),
                        ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
        self.env.pop('ROS_STATIC_PEERS', None)
        self.processes = {}
        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
        self.node = rclpy.create_node(f'test_harness_{os.getpid()}', context=self.context)
        self.group = ReentrantCallbackGroup()
        self.executor = MultiThreadedExecutor(num_threads=4, context=self.context)
        self.executor.add_node(self.node)
        self._spinner = threading.Thread(target=self._spin, daemon=True)
        self._spinner.start()

    def _spin(self):
        try:
            self.executor.spin()
        except Exception:  # noqa: BLE001 -- the context was shut down under the executor
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- processes -------------------------------------------------------------------------
    def start(self, name, key=None, ros_args=(), node_name=None, watched=True, **params):
        """Start node executable ``name`` with ROS parameters ``params``.

        ``key`` names the process in :attr:`processes` (default ``name``; use it to run
        two of a kind or to restart one); ``node_name`` remaps the ROS node name;
        ``watched=False``: the process may exit without :meth:`check_alive` raising.
        Returns the :class:`NodeProcess`.
        """
        key = key or name
        if key in self.processes and self.processes[key].alive():
            raise HarnessError(f'{key} is already running')
        argv = [str(executable(name)), '--ros-args']
        for param, value in params.items():
            argv += ['-p', f'{param}:={format_parameter(value)}']
        if node_name:
            argv += ['-r', f'__node:={node_name}']
        argv += list(ros_args)
        log = self.log_dir / f'{key}.log'
        process = NodeProcess(key, argv, self.env, log, node_name, watched)
        self.processes[key] = process
        return process

    @contextmanager
    def running(self, name, **params):
        """Run node executable ``name`` for the ``with`` block; yield its :class:`NodeProcess`.

        Under a node name of its own (``<name>_<n>``, also its key), not watched (see the
        module docstring); stopped on exit (SIGINT, then SIGKILL).
        """
        node_name = f'{name}_{next(_NAMES)}'
        process = self.start(name, key=node_name, node_name=node_name, watched=False,
                             **params)
        try:
            yield process
        finally:
            process.stop()

    def stop(self, key, grace=GRACE):
        """Stop process ``key`` (SIGINT, then SIGKILL); return its exit code."""
        return self.processes[key].stop(grace)

    def stop_cleanly(self, key):
        """Stop process ``key`` with SIGINT; raise unless it exits 0 with no Python traceback
        or fatal error in its log. Returns the log."""
        code = self.stop(key)
        log = self.processes[key].output()
        if code != 0 or 'Traceback' in log or 'Fatal Python error' in log:
            raise HarnessError(f'{key} did not stop cleanly (exit code {code}):\n{log}')
        return log

    def check_alive(self):
        """Raise :class:`HarnessError` (with logs) if a started process has exited."""
        dead = [p for p in self.processes.values()
                if p.watched and not p.alive() and p.popen.returncode is not None
                and p in _LIVE]
        if dead:
            raise HarnessError(f'node(s) exited: '
                               f'{[(p.name, p.popen.returncode) for p in dead]}\n{self.logs()}')

    def logs(self):
        """The output of every started process, as one text."""
        return '\n'.join(f'--- {key} (pid {p.pid}):\n{p.output()[-6000:]}'
                         for key, p in self.processes.items())

    def close(self):
        """Stop every process, the executor and the context; release the domain."""
        for process in self.processes.values():
            process.stop()
        try:
            self.executor.shutdown(timeout_sec=5.0)
            self.node.destroy_node()
        finally:
            rclpy.try_shutdown(context=self.context)
            self._spinner.join(timeout=5.0)
            self.lease.release()

    # -- waiting ---------------------------------------------------------------------------
    def wait_for(self, predicate, what, timeout=None, interval=waiting.INTERVAL, watch=True):
        """Poll ``predicate()`` until true (:func:`waiting.wait_for`); HarnessError, with the
        node logs, after ``timeout`` s.

        With ``watch`` (the default) a started process that exits meanwhile also raises
        (:meth:`check_alive`); pass ``watch=False`` to wait for a process to exit.
        """
        timeout = self.timeout if timeout is None else timeout
        value = waiting.poll(predicate, timeout, interval,
                             check=self.check_alive if watch else None)
        if not value:
            raise HarnessError(f'{what}: not within {timeout:g} s\n{self.logs()}')
        return value

    def wait_exit(self, process, what, timeout=None):
        """Wait until ``process`` (from :meth:`start`) has exited; return its exit code."""
        self.wait_for(lambda: not process.alive(), what, timeout, watch=False)
        return process.popen.returncode

    def wait_future(self, future, what, timeout=None):
        """Wait for an rclpy future; return its result (watching the processes meanwhile)."""
        timeout = self.timeout if timeout is None else timeout
        if not wait_future(future, timeout, check=self.check_alive):
            raise HarnessError(f'{what}: not within {timeout:g} s\n{self.logs()}')
        return future.result()

    # -- clients ---------------------------------------------------------------------------
    def client(self, srv_type, name, timeout=None):
        """A service client, once the service is available."""
        client = self.node.create_client(srv_type, name, callback_group=self.group)
        self.wait_for(lambda: client.service_is_ready(), f'service {name}', timeout)
        # Not a wait for a condition this side can see: the server matches this client's
        # response reader some time after the client sees the server, and nothing in rclpy
        # tells when (see compat.DISCOVERY_SETTLE); the idempotent probes retry instead.
        time.sleep(DISCOVERY_SETTLE)
        return client

    def call(self, client, request, timeout=None):
        """Call a service (once it is offered) and return the response."""
        if not client.service_is_ready():
            self.wait_for(client.service_is_ready, f'service {client.srv_name}', timeout)
        return self.wait_future(client.call_async(request), f'call {client.srv_name}',
                                timeout)

    def wait_ready(self, node_name, parameter='use_sim_time', timeout=None):
        """Wait until node ``node_name`` answers its parameter service; return the answer.

        An answer means the node is up and has matched the endpoints this harness announced
        before the probe's client. A response sent before the node matched the new
        client's reader is dropped by Fast DDS ("failed to send response (timeout)"), so
        the (idempotent) probe is asked again every :data:`PROBE_RETRY` s.
        """
        timeout = self.timeout if timeout is None else timeout
        client = self.node.create_client(GetParameters, f'/{node_name}/get_parameters',
                                         callback_group=self.group)
        try:
            self.wait_for(client.service_is_ready, f'{node_name} up', timeout)
            response = call_service(client, GetParameters.Request(names=[parameter]),
                                    timeout, retry=PROBE_RETRY)
            if response is None:
                raise HarnessError(f'{node_name} did not answer its parameter service within '
                                   f'{timeout:g} s\n{self.logs()}')
            return response
        finally:
            self.node.destroy_client(client)

    def action_client(self, action_type, name, timeout=None):
        """An action client (thread-safe, see LockedActionClient), once the server is up."""
        client = LockedActionClient(self.node, action_type, name,
                                    callback_group=self.group)
        self.wait_for(lambda: client.server_is_ready(), f'action server {name}', timeout)
        return client

    def send_goal(self, client, goal, timeout=None, feedback=None):
        """Send ``goal``; return the goal handle (check ``.accepted``)."""
        future = client.send_goal_async(goal, feedback_callback=feedback)
        return self.wait_future(future, f'goal to {client._action_name}', timeout)

    def goal_under_way(self, client, goal, what, until=bool, timeout=None):
        """Send ``goal``; wait until ``until(feedback)`` holds for the feedback received.

        Returns ``(handle, feedback)``, ``feedback`` the list of feedback messages (it keeps
        growing). Raises :class:`HarnessError` if the goal is rejected.
        """
        feedback = []
        handle = self.send_goal(client, goal, timeout,
                                feedback=lambda msg: feedback.append(msg.feedback))
        if not handle.accepted:
            raise HarnessError(f'{what}: the goal was rejected')
        self.wait_for(lambda: until(feedback), what, timeout)
        return handle, feedback

    def run_goal(self, client, goal, timeout=None):
        """Send ``goal`` and wait for its result; return ``(handle, wrapped result, feedback)``.

        ``wrapped result`` has ``.status`` and ``.result``; ``feedback`` is the list of
        feedback messages received. A rejected goal returns ``(handle, None, [])``.
        """
        feedback = []
        handle = self.send_goal(client, goal, timeout,
                                feedback=lambda msg: feedback.append(msg.feedback))
        if not handle.accepted:
            return handle, None, feedback
        result = self.wait_future(handle.get_result_async(),
                                  f'result from {client._action_name}', timeout)
        return handle, result, feedback

    def collect(self, msg_type, topic, qos=RECORDS):
        """Subscribe to ``topic``; return the :class:`Messages` list they are appended to."""
        messages = Messages()
        # A mutually exclusive group of its own: messages are appended in arrival order.
        self.node.create_subscription(msg_type, topic, messages.add, qos,
                                      callback_group=MutuallyExclusiveCallbackGroup())
        return messages

    def wait_fresh(self, messages, after_ns=None, what='fresh message', timeout=None):
        """The first message of ``messages`` published (source stamp) after ``after_ns``.

        ``after_ns`` defaults to now (``time.time_ns()``): the next message published from
        now on, whatever backlog of older ones the executor still had to deliver.
        """
        after_ns = time.time_ns() if after_ns is None else after_ns

        def found():
            for msg, stamp in zip(list(messages), list(messages.source_ns)):
                if stamp >= after_ns:
                    return msg
            return None
        return self.wait_for(found, what, timeout)

    def wait_message(self, messages, predicate=None, what='message', timeout=None):
        """Wait until ``messages`` (from :meth:`collect`) holds one matching ``predicate``."""
        def found():
            for msg in reversed(list(messages)):
                if predicate is None or predicate(msg):
                    return msg
            return None
        return self.wait_for(found, what, timeout)
