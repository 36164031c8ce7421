"""Is a node answering? A probe of its parameter service, for ``rps-calib up``.

Every rclpy node serves ``/<name>/get_parameters``; a node whose executor is stuck (or
whose process is stopped) does not answer it, though it still runs. :class:`ReadinessProbe`
asks every node of a list at once and reports who answered within a timeout, on the
caller's ``ROS_DOMAIN_ID``, from an rclpy context of its own (spun only while probing).
"""
import os
import time

import rclpy
from rcl_interfaces.srv import GetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions


class ReadinessProbe:
    """Ask nodes ``names`` for a parameter; see who answers.

    Parameters
    ----------
    names : sequence of str
        Node names (``<name>/get_parameters`` in ``namespace`` is asked).
    namespace : str
        The nodes' ROS namespace (default ``/``).
    """

    def __init__(self, names, namespace='/'):
        self.names = tuple(names)
        self.namespace = namespace
        self.context = rclpy.Context()
        # No signal handlers: the caller's own Ctrl-C handling stays in charge.
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f'rps_calib_up_probe_{os.getpid()}',
                                      namespace=namespace, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.clients = {name: self.node.create_client(GetParameters, f'{name}/get_parameters')
                        for name in self.names}

    def probe(self, timeout):
        """Ask every node once; return the set of names that answered within ``timeout`` s.

        A node not yet discovered counts as not answering.
        """
        pending = {}
        for name, client in self.clients.items():
            if client.service_is_ready():
                pending[name] = client.call_async(GetParameters.Request(names=['use_sim_time']))
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not all(f.done() for f in pending.values()):
            self.executor.spin_once(timeout_sec=0.05)
        answered = {name for name, future in pending.items() if future.done()}
        for name, future in pending.items():
            if not future.done():
                self.clients[name].remove_pending_request(future)
        return answered

    def close(self):
        """Destroy the node and shut the probe's context down."""
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
