"""One server per action name: refuse to start a second ``/rps/operator/align``.

Two align servers on the graph (``operator_sim`` from ``rps-calib up`` and a person's
``rps-calib operator``) make every pose fail: the controller's goal reaches both, one of
them rejects it. A node that serves such an action calls :func:`refuse_if_served` before
creating its server: it waits a discovery window for the graph, then raises
:class:`~rps_calib.nodes.common.StartupError` naming the node that already serves it and
what to do. A node of the node's own name is not counted: it is this node's predecessor
whose endpoints a crash left in discovery (a restart must not refuse itself); a live
namesake is a name clash ROS warns about. Two servers started within the same window can
still both start; ``rps-calib live status`` lists every align server.
"""
import time

from rclpy.action.graph import get_action_server_names_and_types_by_node

from rps_calib.nodes.common import StartupError
from rps_calib.suite import names

#: How long a starting server watches the graph for another one, s (discovery on loopback
#: takes well under a second at rest; 1.5 s missed the other server at load 15 on 2 cores).
DISCOVERY_WINDOW = 3.0


def servers_of(node, action_name):
    """The nodes (``/ns/name``) that serve absolute ``action_name``, but for any of
    ``node``'s own name (see the module docstring)."""
    me = (node.get_name(), node.get_namespace())
    found = []
    for other, namespace in node.get_node_names_and_namespaces():
        if (other, namespace) == me:
            continue
        try:
            served = get_action_server_names_and_types_by_node(node, other, namespace)
        except Exception:   # noqa: BLE001 -- the node left the graph meanwhile
            continue
        if any(name == action_name for name, _ in served):
            found.append(f'{namespace.rstrip("/")}/{other}')
    return found


def refuse_if_served(node, action=names.OPERATOR_ALIGN, window=DISCOVERY_WINDOW):
    """Raise StartupError when another node already serves ``action`` (relative name,
    resolved in ``node``'s namespace); watch the graph up to ``window`` s first."""
    full = names.resolve(action, node.get_namespace())
    deadline = time.monotonic() + window
    while True:
        others = servers_of(node, full)
        if others:
            raise StartupError(
                f'{full} is already served by {", ".join(others)}: a second server makes '
                'every pose fail (each goal reaches both). Stop it first, e.g. start the '
                'suite with rps-calib up --operator person (no operator_sim) to align from '
                'rps-calib operator')
        if time.monotonic() >= deadline:
            return
        time.sleep(0.1)
