"""Shared test helper of the bag-node tests: a spun-on-demand rclpy peer and node processes.

:class:`Peer` is the test's own node in a private ``rclpy.Context`` on the module's
``ROS_DOMAIN_ID``, spun only inside :meth:`Peer.spin_until` (every wait bounded).
:func:`node_process` runs ``python -m rps_calib.nodes.<module>`` under a node name of its
own (``<module>_<n>``, so waits can tell it from endpoints a killed predecessor leaves in
discovery), loopback discovery only, and stops its process group on exit (SIGINT, then
SIGKILL).
"""
from contextlib import contextmanager
import itertools
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import rclpy
from rcl_interfaces.srv import GetParameters
from rclpy.executors import MultiThreadedExecutor

_NAMES = itertools.count()
#: Longest wait for one answer of a readiness probe before it is asked again, s.
PROBE_RETRY = 2.0


class Peer:
    """The test's rclpy node on ``domain_id`` (own context), spun on demand.

    Parameters
    ----------
    name : str
        Node name.
    domain_id : int
        ROS domain of the module.
    timeout : float
        Default of every wait, s.
    """

    def __init__(self, name, domain_id, timeout):
        self.timeout = timeout
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = MultiThreadedExecutor(num_threads=2, context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, predicate, timeout=None, what='condition'):
        """Spin until ``predicate()``; TimeoutError after ``timeout`` s."""
        timeout = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise TimeoutError(f'{what} not met within {timeout} s')
            self.executor.spin_once(timeout_sec=0.01)

    def call(self, client, request):
        """Call a service once it is offered; return the response."""
        assert client.wait_for_service(timeout_sec=self.timeout), \
            f'{client.srv_name} not offered'
        future = client.call_async(request)
        self.spin_until(future.done, what=f'answer of {client.srv_name}')
        return future.result()

    def wait_ready(self, node_name, parameter='use_sim_time'):
        """Wait until node ``node_name`` answers its parameter service; return the answer.

        An answer means the node is up and has matched the endpoints this peer announced
        before the probe's client. A response sent before the node matched the new
        client's reader is dropped by Fast DDS ("failed to send response (timeout)"), so
        the (idempotent) probe is asked again every :data:`PROBE_RETRY` s.
        """
        client = self.node.create_client(GetParameters, f'/{node_name}/get_parameters')
        try:
            assert client.wait_for_service(timeout_sec=self.timeout), f'{node_name} not up'
            deadline = time.monotonic() + self.timeout
            while True:
                future = client.call_async(GetParameters.Request(names=[parameter]))
                try:
                    self.spin_until(future.done, timeout=PROBE_RETRY, what='parameter answer')
                    return future.result()
                except TimeoutError:
                    client.remove_pending_request(future)
                    if time.monotonic() > deadline:
                        raise TimeoutError(f'{node_name} did not answer its parameter '
                                           f'service within {self.timeout} s') from None
        finally:
            self.node.destroy_client(client)

    def close(self):
        """Stop the executor, destroy the node, shut the context down."""
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@contextmanager
def node_process(module, log_dir, domain_id, **params):
    """Run ``python -m rps_calib.nodes.<module>`` with ROS parameters; stop it on exit.

    Yields the ``subprocess.Popen`` with ``node_name`` set; output goes to
    ``<log_dir>/<node_name>.log``.
    """
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    name = f'{module}_{next(_NAMES)}'
    args = [sys.executable, '-m', f'rps_calib.nodes.{module}', '--ros-args',
            '-r', f'__node:={name}']
    for key, value in params.items():
        args += ['-p', f'{key}:={value}']
    log = open(Path(log_dir) / f'{name}.log', 'w')
    process = subprocess.Popen(args, env=env, stdout=log, stderr=subprocess.STDOUT,
                               start_new_session=True)
    process.node_name = name
    try:
        yield process
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGINT)
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait(timeout=10)
        log.close()
