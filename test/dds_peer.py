"""Two-process DDS exchange over rps_calib_msgs (test helper and `make demo` stand-in).

Usage::

    python test/dds_peer.py server [--lifetime S]
    python test/dds_peer.py client [--timeout S]
    python test/dds_peer.py exchange [--timeout S] [--domain-id N]

The server offers ``rps_calib_msgs/srv/ForwardKinematics`` on :data:`SERVICE` and
``rps_calib_msgs/action/MoveActuators`` on :data:`ACTION`. It is a transport check, not
kinematics: the service answers each row of leg inputs with the row's sum as focus z [m]
(so the answer proves the request arrived); the action moves its simulated legs [m] from
where they are to the goal in :data:`STEPS` steps, publishing feedback at each, and rejects
malformed goals with ``INVALID_GOAL``, leaving the legs where they were.

The client calls both and prints one JSON object. ``exchange`` starts the server and the
client as two processes under one ``ROS_DOMAIN_ID`` and prints the client's JSON.
"""
import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time

from geometry_msgs.msg import Point, Vector3
import rclpy
from rclpy.action import ActionClient, ActionServer
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rps_calib_msgs.action import MoveActuators
from rps_calib_msgs.srv import ForwardKinematics

from rps_calib.suite.domain_lease import DomainLease

SERVICE = '/rps_test/forward_kinematics'
ACTION = '/rps_test/move'
#: Feedback messages per move.
STEPS = 5
#: Leg inputs [m] the server starts with.
START_LEGS = (0.75, 0.75, 0.75)
#: What the client sends: two FK rows [m], a valid and a malformed move goal [m].
FK_LEGS = (0.80, 0.85, 0.90, 0.95, 1.00, 0.75)
GOAL_LEGS = (0.80, 0.85, 0.90)
BAD_GOAL_LEGS = (0.80, 0.85)


def _forward(request, response):
    values = list(request.legs)
    if not values or len(values) % 3:
        response.success = False
        response.message = f'legs: {len(values)} values, expected a positive multiple of 3'
        return response
    rows = [values[i:i + 3] for i in range(0, len(values), 3)]
    response.success = True
    response.message = f'{len(rows)} rows'
    response.parameter_set_id = 'dds-peer'
    response.focus = [Point(x=0.0, y=0.0, z=float(sum(row))) for row in rows]
    response.axis = [Vector3(x=0.0, y=0.0, z=1.0) for _ in rows]
    response.vertices = [Point(x=0.0, y=0.0, z=float(s)) for row in rows for s in row]
    response.status = [ForwardKinematics.Response.STATUS_OK] * len(rows)
    response.row_messages = [''] * len(rows)
    return response


class _Mover:
    """Simulated legs [m] moved by the MoveActuators action."""

    def __init__(self):
        self.legs = list(START_LEGS)

    def execute(self, goal_handle):
        goal = goal_handle.request
        result = MoveActuators.Result()
        target = [float(v) for v in goal.legs]
        if len(target) not in (0, 3) or len(goal.table) not in (0, 2):
            goal_handle.abort()
            result.error_code = MoveActuators.Result.INVALID_GOAL
            result.error_string = (f'legs: {len(target)} values, expected 0 or 3; '
                                   f'table: {len(goal.table)} values, expected 0 or 2')
            result.legs = list(self.legs)
            return result
        target = target or list(self.legs)
        start = list(self.legs)
        feedback = MoveActuators.Feedback()
        for step in range(1, STEPS + 1):
            if goal_handle.is_cancel_requested:
                goal_handle.canceled()
                result.error_code = MoveActuators.Result.CANCELED
                result.error_string = 'canceled'
                result.legs = list(self.legs)
                return result
            self.legs = [s + (t - s) * step / STEPS for s, t in zip(start, target)]
            feedback.legs = list(self.legs)
            goal_handle.publish_feedback(feedback)
            time.sleep(0.05)
        self.legs = target
        goal_handle.succeed()
        result.error_code = MoveActuators.Result.SUCCESSFUL
        result.legs = list(self.legs)
        return result


def serve(lifetime):
    """Offer the service and the action until SIGINT/SIGTERM or ``lifetime`` seconds."""
    rclpy.init()
    node = rclpy.create_node('rps_dds_peer_server')
    group = ReentrantCallbackGroup()
    mover = _Mover()
    node.create_service(ForwardKinematics, SERVICE, _forward, callback_group=group)
    ActionServer(node, MoveActuators, ACTION, mover.execute, callback_group=group)
    executor = MultiThreadedExecutor(num_threads=2)
    executor.add_node(node)
    print('READY', flush=True)
    deadline = time.monotonic() + lifetime
    try:
        while rclpy.ok() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


class _Failure(Exception):
    pass


def _wait(node, future, timeout, what):
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
    if not future.done():
        raise _Failure(f'{what}: no answer within {timeout} s')
    return future.result()


def _move(node, client, legs, timeout):
    feedback = []
    goal = MoveActuators.Goal(legs=list(legs))
    sent = client.send_goal_async(
        goal, feedback_callback=lambda msg: feedback.append(list(msg.feedback.legs)))
    handle = _wait(node, sent, timeout, f'goal {list(legs)}')
    if not handle.accepted:
        return {'accepted': False, 'feedback': feedback}
    answer = _wait(node, handle.get_result_async(), timeout, f'result of {list(legs)}')
    # Feedback travels on a topic, the result on a service: give late feedback a moment.
    deadline = time.monotonic() + 1.0
    while (answer.result.error_code == MoveActuators.Result.SUCCESSFUL
           and (not feedback or feedback[-1] != list(answer.result.legs))
           and time.monotonic() < deadline):
        rclpy.spin_once(node, timeout_sec=0.05)
    return {
        'accepted': True,
        'status': answer.status,
        'error_code': answer.result.error_code,
        'error_string': answer.result.error_string,
        'legs': list(answer.result.legs),
        'feedback': feedback,
    }


def run_client(timeout):
    """Call the service and send two goals; return what came back as a dict."""
    rclpy.init()
    node = rclpy.create_node('rps_dds_peer_client')
    try:
        fk = node.create_client(ForwardKinematics, SERVICE)
        if not fk.wait_for_service(timeout_sec=timeout):
            raise _Failure(f'service {SERVICE} not found within {timeout} s')
        response = _wait(node, fk.call_async(ForwardKinematics.Request(legs=list(FK_LEGS))),
                         timeout, SERVICE)
        mover = ActionClient(node, MoveActuators, ACTION)
        if not mover.wait_for_server(timeout_sec=timeout):
            raise _Failure(f'action {ACTION} not found within {timeout} s')
        return {
            'client_pid': os.getpid(),
            'service': {
                'success': response.success,
                'message': response.message,
                'parameter_set_id': response.parameter_set_id,
                'focus_z': [p.z for p in response.focus],
                'vertices_z': [p.z for p in response.vertices],
                'status': list(response.status),
            },
            'move': _move(node, mover, GOAL_LEGS, timeout),
            'bad_move': _move(node, mover, BAD_GOAL_LEGS, timeout),
        }
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _stop(process, grace=5.0):
    """End ``process`` and its process group: SIGINT, then SIGKILL after ``grace`` s."""
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGINT)
        try:
            process.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=grace)
    return process.returncode


def exchange(domain_id=None, timeout=20.0):
    """Run the server and the client as two processes; return the client's dict.

    Without ``domain_id`` the exchange runs on a domain leased for its duration
    (:class:`rps_calib.suite.domain_lease.DomainLease`). The dict gains ``server_pid``,
    ``server_returncode`` and ``domain_id``. Raises RuntimeError with both processes'
    output when the client fails.
    """
    if domain_id is None:
        with DomainLease() as lease:
            return exchange(lease.domain_id, timeout)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    me = os.path.abspath(__file__)
    with tempfile.TemporaryFile('w+') as server_log:
        server = subprocess.Popen(
            [sys.executable, me, 'server', '--lifetime', str(3 * timeout)], env=env,
            stdout=server_log, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            client = subprocess.run(
                [sys.executable, me, 'client', '--timeout', str(timeout)], env=env,
                capture_output=True, text=True, timeout=3 * timeout, start_new_session=True)
        finally:
            server_rc = _stop(server)
        if client.returncode != 0:
            server_log.seek(0)
            raise RuntimeError(f'client exited {client.returncode}\n--- client:\n'
                               f'{client.stdout}{client.stderr}\n--- server:\n'
                               f'{server_log.read()}')
    result = json.loads(client.stdout)
    result.update(server_pid=server.pid, server_returncode=server_rc, domain_id=domain_id)
    return result


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    sub = parser.add_subparsers(dest='command', required=True)
    sub.add_parser('server').add_argument('--lifetime', type=float, default=60.0)
    sub.add_parser('client').add_argument('--timeout', type=float, default=20.0)
    both = sub.add_parser('exchange')
    both.add_argument('--timeout', type=float, default=20.0)
    both.add_argument('--domain-id', type=int, default=None)
    args = parser.parse_args(argv)
    if args.command == 'server':
        return serve(args.lifetime)
    if args.command == 'client':
        try:
            print(json.dumps(run_client(args.timeout)))
        except _Failure as exc:
            print(f'dds_peer client: {exc}', file=sys.stderr)
            return 1
        return 0
    print(json.dumps(exchange(args.domain_id, args.timeout), indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
