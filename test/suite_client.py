"""Drive a running suite through a fixed sequence and write what happened as JSON.

Test and benchmark helper, run as its own process (inside a network namespace for the
two-host tests)::

    python test/suite_client.py --out result.json [--poses 20] [--second 6]
        [--pause-before-second] [--timeout 300]

The sequence: wait for the suite (and the driver's true focus); campaign ``a``
(``--poses`` D-optimal poses on two planes, recorded by the recorder as bag ``a``);
``/rps/calibrate`` with ``apply`` on its live records; ``/rps/move_focus`` to
:data:`TARGET`; then, with ``--second N``, campaign ``b`` (N random poses of seed 5, bag
``b``) with the calibrated set. Each step is run whatever the last one gave (a failed
campaign is reported, not raised), so a run under link faults still says what it got.
``--pause-before-second`` prints ``PAUSE b`` and waits for a line on stdin first (the
caller changes the link there). Progress lines on stdout: ``FEEDBACK <campaign> <pose
index>``, ``STEP <name>``. Every wait has a timeout.

The JSON: per campaign its result (error code, reason, records reported), the records
received on ``/rps/measurements`` (index, kind, plane, legs, table; m; a record received
twice is counted in ``duplicates``) and its wall time;
the calibration result; the move's result and the driver's true focus after it (m).
"""
import argparse
import json
import math
from pathlib import Path
import sys
import threading
import time

import numpy as np
from geometry_msgs.msg import Point, PointStamped, Vector3
import rclpy
from rclpy.executors import MultiThreadedExecutor
from std_srvs.srv import Trigger

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rps_calib.calibration.planning.design import make_design, random_design  # noqa: E402
from rps_calib.model.kinematics import axis_from_tilt_azimuth  # noqa: E402
from rps_calib.nodes.compat import (LockedActionClient, wait_for_server,  # noqa: E402
                                    wait_future)
from rps_calib.nodes import qos  # noqa: E402
from rps_calib.suite import names  # noqa: E402
from rps_calib_msgs.action import Calibrate, CollectMeasurements, MoveFocus  # noqa: E402
from rps_calib_msgs.msg import Measurement  # noqa: E402
from rps_calib_msgs.srv import StartRecording  # noqa: E402
import waiting  # noqa: E402 -- test/waiting.py, beside this script

PLANES = (1015.0, 1215.0)
#: move_focus target (table coordinates, mm) and axis.
TARGET = (-15.0, 10.0, 1150.0)
AXIS = axis_from_tilt_azimuth(math.radians(12.0), math.radians(200.0))
#: Longest wait after a campaign's result for its records to arrive here and in the bag, s.
RECORDS_IN_FLIGHT = 30.0


class Client:
    """The rclpy side: clients of the suite and the records seen, spun on a thread."""

    def __init__(self, namespace):
        self.node = rclpy.create_node('suite_client', namespace=namespace)
        node = self.node
        self.measurements_topic = node.resolve_topic_name(names.MEASUREMENTS)
        self.collect = LockedActionClient(node, CollectMeasurements, names.COLLECT_MEASUREMENTS)
        self.calibrate = LockedActionClient(node, Calibrate, names.CALIBRATE)
        self.move = LockedActionClient(node, MoveFocus, names.MOVE_FOCUS)
        self.start = node.create_client(StartRecording, names.RECORDER_START)
        self.stop = node.create_client(Trigger, names.RECORDER_STOP)
        self.lock = threading.Lock()
        self.records = {}
        self.duplicates = {}
        self.truth = []
        node.create_subscription(Measurement, names.MEASUREMENTS, self._record,
                                 qos.RECORDS)
        node.create_subscription(PointStamped, names.TRUE_FOCUS, self._truth,
                                 qos.RELIABLE)
        self.executor = MultiThreadedExecutor(num_threads=3)
        self.executor.add_node(node)
        self.spinner = threading.Thread(target=self.executor.spin, daemon=True)
        self.spinner.start()

    def close(self):
        """Stop the executor, wait for its thread, destroy the node."""
        self.executor.shutdown(timeout_sec=5.0)
        self.spinner.join(5.0)
        self.node.destroy_node()

    def _record(self, msg):
        with self.lock:
            got = self.records.setdefault(msg.campaign_id, {})
            if msg.index in got:
                self.duplicates[msg.campaign_id] = self.duplicates.get(msg.campaign_id, 0) + 1
            got[msg.index] = [
                int(msg.index), int(msg.kind), msg.plane_z, *msg.legs, msg.table_x, msg.table_y]

    def _truth(self, msg):
        with self.lock:
            self.truth.append((time.time_ns(), [msg.point.x, msg.point.y, msg.point.z]))

    def wait_ready(self, timeout):
        deadline = time.monotonic() + timeout
        for client in (self.collect, self.calibrate, self.move):
            if not wait_for_server(client, max(deadline - time.monotonic(), 0.1)):
                raise TimeoutError(f'action {client._action_name} not up in {timeout:g} s')
        for client in (self.start, self.stop):
            if not wait_for_server(client, max(deadline - time.monotonic(), 0.1)):
                raise TimeoutError(f'service {client.srv_name} not up in {timeout:g} s')
        # The driver (another host, maybe) is there too.
        if not waiting.poll(lambda: self.truth, max(deadline - time.monotonic(), 0.1)):
            raise TimeoutError(f'no {names.TRUE_FOCUS} from the driver in {timeout:g} s')

    @staticmethod
    def wait(future, timeout, what):
        if not wait_future(future, timeout):
            raise TimeoutError(f'{what}: no answer within {timeout:g} s')
        return future.result()

    def run_goal(self, client, goal, timeout, feedback=None):
        handle = self.wait(client.send_goal_async(goal, feedback_callback=feedback), timeout,
                           f'goal to {client._action_name}')
        if not handle.accepted:
            raise RuntimeError(f'goal to {client._action_name} rejected')
        return self.wait(handle.get_result_async(), timeout, client._action_name).result


def _campaign(client, campaign_id, design, timeout):
    goal = CollectMeasurements.Goal(
        campaign_id=campaign_id, plane_z=[float(z) * 1e-3 for z in design.plane_z],
        tilt=[float(t) for t in design.tilt], azimuth=[float(a) for a in design.azimuth])

    def feedback(msg):
        print(f'FEEDBACK {campaign_id} {msg.feedback.pose_index}', flush=True)

    bag = client.wait(client.start.call_async(StartRecording.Request(bag_name=campaign_id)),
                      30.0, 'recorder start')
    started = time.monotonic()
    out = {'bag': bag.path if bag.success else None, 'bag_message': bag.message}
    try:
        result = client.run_goal(client.collect, goal, timeout, feedback)
        out.update(error_code=result.error_code, error_string=result.error_string,
                   records_reported=result.records,
                   failure_reasons=list(result.failure_reasons))
    except (TimeoutError, RuntimeError) as exc:
        out.update(error_code=None, error_string=str(exc), records_reported=None)
    out['wall_s'] = time.monotonic() - started
    reported = out['records_reported']
    if reported and bag.success:      # the records still in flight: here and in the bag
        def arrived():
            with client.lock:
                here = len(client.records.get(campaign_id, {}))
            return here >= reported and waiting.messages_written(
                bag.path, client.measurements_topic) >= reported
        waiting.poll(arrived, RECORDS_IN_FLIGHT)
    stop = client.wait(client.stop.call_async(Trigger.Request()), 30.0, 'recorder stop')
    out['bag_stop'] = stop.message
    with client.lock:
        got = client.records.get(campaign_id, {})
        out['records'] = [got[i] for i in sorted(got)]
        out['duplicates'] = client.duplicates.get(campaign_id, 0)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', required=True)
    parser.add_argument('--poses', type=int, default=20)
    parser.add_argument('--second', type=int, default=0)
    parser.add_argument('--pause-before-second', action='store_true')
    parser.add_argument('--namespace', default='/')
    parser.add_argument('--timeout', type=float, default=300.0)
    args = parser.parse_args(argv)
    rclpy.init()
    client = Client(args.namespace)
    report = {'campaigns': {}}
    try:
        print('STEP wait', flush=True)
        client.wait_ready(60.0)
        print('STEP a', flush=True)
        design = make_design(args.poses, 'doptimal', PLANES)
        report['campaigns']['a'] = _campaign(client, 'a', design, args.timeout)
        print('STEP calibrate', flush=True)
        try:
            result = client.run_goal(client.calibrate,
                                     Calibrate.Goal(campaign_id='a', apply=True), args.timeout)
            report['calibrate'] = {'error_code': result.error_code,
                                   'error_string': result.error_string,
                                   'values': list(result.parameters.values)}
        except (TimeoutError, RuntimeError) as exc:
            report['calibrate'] = {'error_code': None, 'error_string': str(exc)}
        print('STEP move_focus', flush=True)
        goal = MoveFocus.Goal(target=Point(x=TARGET[0] * 1e-3, y=TARGET[1] * 1e-3,
                                           z=TARGET[2] * 1e-3),
                              axis=Vector3(x=float(AXIS[0]), y=float(AXIS[1]),
                                           z=float(AXIS[2])))
        try:
            result = client.run_goal(client.move, goal, args.timeout)
            ended = time.time_ns()

            def fresh_truth():
                with client.lock:
                    return [p for t, p in client.truth if t > ended + 200_000_000]
            fresh = waiting.poll(fresh_truth, 10.0)
            report['move_focus'] = {'error_code': result.error_code,
                                    'error_string': result.error_string,
                                    'set_id': result.parameter_set_id,
                                    'true_focus': fresh[0] if fresh else None}
        except (TimeoutError, RuntimeError) as exc:
            report['move_focus'] = {'error_code': None, 'error_string': str(exc)}
        if args.second:
            if args.pause_before_second:
                print('PAUSE b', flush=True)
                sys.stdin.readline()
            print('STEP b', flush=True)
            design = random_design(args.second, PLANES, np.random.default_rng(5))
            report['campaigns']['b'] = _campaign(client, 'b', design, args.timeout)
    finally:
        Path(args.out).write_text(json.dumps(report))
        print('STEP done', flush=True)
        client.close()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
