"""Benchmark of the node suite over DDS (loopback, Fast DDS): services, a campaign, a fit.

Starts the driver (a random machine, seed 31, at the tests' time scale), kinematics,
controller and calibration nodes as processes (:mod:`rps_calib.suite.process_group`) and
measures from this process, in this run:

* ``/rps/forward_kinematics`` round trips (request sent -> response in hand) with 1 and
  1000 poses per request: p50, p99, mean; beside them the library's ``forward()`` on the
  same 1000 poses in this process, so the DDS + message cost is visible;
* a whole 50-pose campaign (``/rps/collect_measurements``, random design on the
  measuring and highest planes) at the time scale: wall time, records, failed poses;
* ``/rps/calibrate`` on that campaign's live records: wall time and iterations.

Prints a summary and writes ``bench/results/nodes.json``. ``ROS_DOMAIN_ID`` is taken
from the environment, else leased for the run (:mod:`rps_calib.suite.domain_lease`, the
lease of the tests and the demo).

Usage: ``python bench/bench_nodes.py [--quick]`` (``--quick``: fewer calls, 10 poses).
"""
import argparse
import datetime
import json
import math
import os
import platform
from pathlib import Path
import statistics
import sys
import tempfile
import threading
import time

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402

from rps_calib import handoff  # noqa: E402
from rps_calib.calibration.planning.design import random_design  # noqa: E402
from rps_calib.model.kinematics import axis_from_tilt_azimuth, forward, inverse  # noqa: E402
from rps_calib.io.machine_file import random_machine  # noqa: E402
from rps_calib.nodes.common import LockedActionClient  # noqa: E402
from rps_calib.model.parameters import ParameterSet  # noqa: E402
from rps_calib.suite.domain_lease import domain_for  # noqa: E402
from rps_calib.suite.process_group import node_spec, ProcessGroup  # noqa: E402
from rps_calib_msgs.action import Calibrate, CollectMeasurements  # noqa: E402
from rps_calib_msgs.srv import ForwardKinematics  # noqa: E402

RESULTS = Path(__file__).resolve().parent / 'results' / 'nodes.json'
#: The integration tests' driver time scale (test/test_calibration_system.py).
TIME_SCALE = 50.0
MACHINE_SEED = 31
TIMEOUT = 60.0


class _Client:
    """An rclpy node spun on a background thread; blocking calls with timeouts."""

    def __init__(self):
        rclpy.init()
        self.node = rclpy.create_node('bench_nodes')
        self.executor = MultiThreadedExecutor(num_threads=3)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def wait(self, future, what, timeout=TIMEOUT):
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout):
            raise TimeoutError(f'{what}: no answer within {timeout:g} s')
        return future.result()

    def service(self, srv_type, name):
        client = self.node.create_client(srv_type, name)
        if not client.wait_for_service(timeout_sec=TIMEOUT):
            raise TimeoutError(f'service {name} not available within {TIMEOUT:g} s')
        return client

    def action(self, action_type, name):
        client = LockedActionClient(self.node, action_type, name)
        if not client.wait_for_server(timeout_sec=TIMEOUT):
            raise TimeoutError(f'action {name} not available within {TIMEOUT:g} s')
        return client

    def run_goal(self, client, goal, timeout):
        handle = self.wait(client.send_goal_async(goal), 'goal response')
        if not handle.accepted:
            raise RuntimeError('goal rejected')
        return self.wait(handle.get_result_async(), 'goal result', timeout).result

    def close(self):
        self.executor.shutdown(timeout_sec=5.0)
        self.node.destroy_node()
        rclpy.try_shutdown()
        self.thread.join(timeout=5.0)


def _legs(n, rng):
    """Leg inputs (m, shape (n, 3)) of working-range targets of the nominal machine."""
    tilt = np.sqrt(rng.uniform(0.0, 1.0, n)) * math.radians(20.0)
    axis = axis_from_tilt_azimuth(tilt, rng.uniform(0.0, 2.0 * math.pi, n))
    ik = inverse(ParameterSet.nominal(), rng.uniform(1015.0, 1215.0, n), axis)
    return ik.legs[ik.ok] * 1e-3


def _stats(times):
    ms = np.asarray(times) * 1e3
    return {'calls': int(ms.size), 'p50_ms': float(np.percentile(ms, 50)),
            'p99_ms': float(np.percentile(ms, 99)), 'mean_ms': float(ms.mean()),
            'min_ms': float(ms.min()), 'max_ms': float(ms.max())}


def bench_fk(client, rows, calls, rng):
    """Round trips of ``calls`` FK requests of ``rows`` poses each."""
    fk = client.service(ForwardKinematics, '/rps/forward_kinematics')
    legs = _legs(rows * 2, rng)[:rows]
    request = ForwardKinematics.Request(legs=[float(v) for v in legs.ravel()])
    for _ in range(20):  # warm-up: discovery, first allocations
        client.wait(fk.call_async(request), 'FK warm-up')
    times = []
    for _ in range(calls):
        start = time.perf_counter()
        response = client.wait(fk.call_async(request), 'FK')
        times.append(time.perf_counter() - start)
        if len(response.status) != rows or not response.success:
            raise RuntimeError(f'FK answered {len(response.status)} rows, {response.message}')
    out = _stats(times)
    out['rows'] = rows
    out['poses_per_s'] = rows / statistics.median(times)
    library = []
    for _ in range(max(20, calls // 5)):
        start = time.perf_counter()
        forward(ParameterSet.nominal(), legs * 1e3)
        library.append(time.perf_counter() - start)
    out['library_forward_p50_ms'] = float(np.percentile(library, 50) * 1e3)
    out['dds_overhead_ratio'] = out['p50_ms'] / out['library_forward_p50_ms']
    return out


def bench_campaign(client, poses, rng):
    """A whole campaign through /rps/collect_measurements, then /rps/calibrate on it."""
    design = random_design(poses, planes=(1015.0, 1215.0), rng=rng)
    collect = client.action(CollectMeasurements, '/rps/collect_measurements')
    goal = CollectMeasurements.Goal(
        campaign_id='bench-1', plane_z=[float(z) * 1e-3 for z in design.plane_z],
        tilt=[float(t) for t in design.tilt], azimuth=[float(a) for a in design.azimuth])
    start = time.perf_counter()
    result = client.run_goal(collect, goal, timeout=1800.0)
    wall = time.perf_counter() - start
    campaign = {'poses': poses, 'planes': [1015.0, 1215.0], 'time_scale': TIME_SCALE,
                'wall_s': wall, 'wall_per_pose_s': wall / poses,
                'error_code': int(result.error_code), 'records': int(result.records),
                'failed_poses': len(result.failed_poses)}
    calibrate = client.action(Calibrate, '/rps/calibrate')
    start = time.perf_counter()
    fit = client.run_goal(calibrate, Calibrate.Goal(campaign_id='bench-1'), timeout=600.0)
    calibration = {'wall_s': time.perf_counter() - start, 'error_code': int(fit.error_code),
                   'iterations': int(fit.iterations), 'rms_residual_mm': fit.rms_residual * 1e3,
                   'predicted_p95_mm': [v * 1e3 for v in fit.predicted_p95]}
    return campaign, calibration


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--quick', action='store_true', help='fewer calls, 10 poses')
    args = parser.parse_args(argv)
    with domain_for() as (domain_id, _):
        os.environ['ROS_DOMAIN_ID'] = str(domain_id)
        return _run(args)


def suite_specs(tmp, key, calibration=True):
    """Node specs of the suite on the machine MACHINE_SEED (written to ``tmp``/machine.yaml):
    driver, operator_sim, kinematics, controller and, with ``calibration``, calibration."""
    random_machine(MACHINE_SEED).to_yaml(tmp / 'machine.yaml')
    specs = [node_spec('driver', machine_file=str(tmp / 'machine.yaml'),
                       time_scale=TIME_SCALE),
             node_spec('operator_sim', machine_file=str(tmp / 'machine.yaml')),
             node_spec('kinematics', key_file=str(key)),
             node_spec('controller', state_dir=str(tmp / 'state'), key_file=str(key))]
    return specs + [node_spec('calibration', key_file=str(key))] if calibration else specs


def _run(args):
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    calls_1, calls_1000, poses = (50, 20, 10) if args.quick else (500, 200, 50)
    rng = np.random.default_rng(7)
    with tempfile.TemporaryDirectory(prefix='bench_nodes_') as tmp:
        tmp = Path(tmp)
        key = handoff.ensure_key(tmp / 'handoff.key')
        with ProcessGroup(suite_specs(tmp, key), tmp / 'logs', stop_timeout=5.0) as group:
            group.start()
            client = _Client()
            try:
                fk_1 = bench_fk(client, 1, calls_1, rng)
                fk_1000 = bench_fk(client, 1000, calls_1000, rng)
                campaign, calibration = bench_campaign(client, poses, rng)
            finally:
                client.close()
            dead = group.poll()
            if dead:
                raise RuntimeError(f'nodes died during the benchmark: {[n.name for n in dead]}')
    results = {
        'date': datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'),
        'host': {'python': platform.python_version(), 'machine': platform.machine(),
                 'cpus': os.cpu_count(),
                 'rmw': os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp (default)'),
                 'discovery': os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']},
        'quick': args.quick,
        'fk_service': {'rows_1': fk_1, 'rows_1000': fk_1000},
        'campaign': campaign,
        'calibration': calibration,
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=2) + '\n')
    for label, fk in (('FK service, 1 pose   ', fk_1), ('FK service, 1000 poses', fk_1000)):
        print(f'{label}: p50 {fk["p50_ms"]:.3f} ms, p99 {fk["p99_ms"]:.3f} ms '
              f'({fk["calls"]} calls; library forward() {fk["library_forward_p50_ms"]:.3f} ms)')
    print(f'campaign of {poses} poses at time scale {TIME_SCALE:g}: {campaign["wall_s"]:.1f} s '
          f'({campaign["records"]} records, {campaign["failed_poses"]} failed)')
    print(f'calibration of its records: {calibration["wall_s"]:.2f} s, '
          f'{calibration["iterations"]} iterations (error code {calibration["error_code"]})')
    print(f'wrote {RESULTS}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
