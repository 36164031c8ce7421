"""Wait for a restarted action server that is alive, not the SIGKILLed one DDS still lists.

A participant killed with SIGKILL never says goodbye: DDS keeps its endpoints for its lease
duration (Fast DDS: 20 s), so after a restart the graph holds the dead server and the new
one under the same node name, ``server_is_ready()`` is true at once (the dead one), and a goal
sent before the new server is matched reaches only the dead one and is never answered.

:func:`wait_for_live_server` tells them apart by identity and by an answer:

1. **identity**: the reader of the action's ``send_goal`` requests must belong to a server
   that was not there before the restart (its GID is not one of ``gone``, the GIDs listed
   when the old server was killed: :func:`server_gids`);
2. **an answer**: a ``get_result`` request for a goal id no server knows is answered
   (``STATUS_UNKNOWN``) only by a live server matched both ways with this node; it is
   repeated until one answers.

No sleep: both are conditions polled (:func:`waiting.poll`) until they hold or the timeout
passes.
"""
import time
import uuid

from action_msgs.msg import GoalStatus
import waiting


def _request_topic(action_name, service):
    return f'rq{action_name}/_action/{service}Request'


def server_gids(node, action_name):
    """GIDs (bytes) of the readers of the action's ``send_goal`` requests in ``node``'s graph:
    one per server (live or not yet dropped)."""
    infos = node.get_subscriptions_info_by_topic(_request_topic(action_name, 'send_goal'),
                                                 no_mangle=True)
    return {bytes(info.endpoint_gid) for info in infos}


def wait_for_live_server(node, action_type, action_name, gone, timeout, attempt=0.5):
    """Wait until a server of ``action_name`` other than ``gone`` is in the graph and answers.

    Parameters
    ----------
    node : rclpy.node.Node
        Spun by an executor of its own (the answers arrive through it).
    action_type
        The action type (its ``Impl.GetResultService`` is the probe).
    action_name : str
        Absolute action name, e.g. ``/rps/collect_measurements``.
    gone : set of bytes
        :func:`server_gids` taken when the old server was stopped.
    timeout : float
        Longest wait in all, s.
    attempt : float
        How long one probe waits for its answer before it is asked again, s.

    Returns
    -------
    str
        Why not, or '' when a new server answered.
    """
    deadline = time.monotonic() + timeout
    if not waiting.poll(lambda: server_gids(node, action_name) - set(gone), timeout):
        return f'no new server of {action_name} in the graph within {timeout:g} s'
    probe = node.create_client(action_type.Impl.GetResultService,
                               f'{action_name}/_action/get_result')
    try:
        while time.monotonic() < deadline:
            request = action_type.Impl.GetResultService.Request()
            request.goal_id.uuid = list(uuid.uuid4().bytes)
            future = probe.call_async(request)
            waiting.poll(future.done, min(deadline - time.monotonic(), attempt), interval=0.01)
            if future.done() and future.result().status == GoalStatus.STATUS_UNKNOWN:
                return ''
            future.cancel()
            probe.remove_pending_request(future)
        return f'no server of {action_name} answered within {timeout:g} s'
    finally:
        node.destroy_client(probe)
