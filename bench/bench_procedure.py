"""Benchmark of the measurement procedure over DDS: driver goals per pose, campaign wall time
against the simulated motion time, and the demo's wall time.

In one run, side by side:

* a 50-pose two-plane campaign (random design on 1015 and 1215 mm, machine seed 31) at
  time scale 50 through ``/rps/collect_measurements`` with the driver, the simulated
  operator (``operator_sim``), kinematics and controller as processes: wall time, the
  driver's goals (``/rps/driver/statistics``: move and probe goals) per measured pose,
  with and without the simulated operator's table jog (target <= 3), and the simulated
  motion time the driver reports, also in wall seconds (divided by the time scale);
  target wall <= 1.5 x motion (wall seconds) + 5 s;
* ``rps-calib demo`` with its defaults (target <= 30 s) and its before/after table.

Writes ``bench/results/procedure.json``. ``ROS_DOMAIN_ID`` from the environment (default
232). Usage: ``python bench/bench_procedure.py [--quick]`` (10 poses, no demo).
"""
import argparse
import datetime
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from bench_nodes import _Client, suite_specs, TIME_SCALE  # noqa: E402
from rps_calib import handoff  # noqa: E402
from rps_calib.calibration.planning.design import random_design  # noqa: E402
from rps_calib.nodes.common import LATCHED  # noqa: E402
from rps_calib.suite.process_group import ProcessGroup  # noqa: E402
from rps_calib_msgs.action import CollectMeasurements  # noqa: E402

RESULTS = Path(__file__).resolve().parent / 'results' / 'procedure.json'
ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DOMAIN = 232


def _statistics(client, latest, after=None, timeout=10.0):
    """The driver's latest statistics (a dict); waits for one differing from ``after``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if latest and latest[-1] != after:
            return json.loads(latest[-1])
        time.sleep(0.05)
    raise TimeoutError('no /rps/driver/statistics from the driver')


def bench_campaign(poses):
    rng = np.random.default_rng(7)
    design = random_design(poses, planes=(1015.0, 1215.0), rng=rng)
    with tempfile.TemporaryDirectory(prefix='bench_procedure_') as tmp:
        tmp = Path(tmp)
        key = handoff.ensure_key(tmp / 'handoff.key')
        specs = suite_specs(tmp, key, calibration=False)
        with ProcessGroup(specs, tmp / 'logs', stop_timeout=5.0) as group:
            group.start()
            client = _Client()
            try:
                latest = []
                client.node.create_subscription(String, '/rps/driver/statistics',
                                                lambda m: latest.append(m.data), LATCHED)
                collect = client.action(CollectMeasurements, '/rps/collect_measurements')
                before = _statistics(client, latest)
                mark = latest[-1]
                goal = CollectMeasurements.Goal(
                    campaign_id='bench-procedure',
                    plane_z=[float(z) * 1e-3 for z in design.plane_z],
                    tilt=[float(t) for t in design.tilt],
                    azimuth=[float(a) for a in design.azimuth])
                start = time.perf_counter()
                result = client.run_goal(collect, goal, timeout=1800.0)
                wall = time.perf_counter() - start
                time.sleep(0.3)
                after = _statistics(client, latest, mark)
            finally:
                client.close()
            dead = group.poll()
            if dead:
                raise RuntimeError(f'nodes died during the benchmark: {[n.name for n in dead]}')
    measured = poses - len(result.failed_poses)
    goals = {k: after[k] - before[k] for k in ('move_goals', 'probe_goals')}
    motion = after['motion_time_s'] - before['motion_time_s']
    motion_wall = motion / TIME_SCALE
    return {
        'poses': poses, 'measured': measured, 'records': int(result.records),
        'error_code': int(result.error_code), 'time_scale': TIME_SCALE,
        'wall_s': wall, 'motion_simulated_s': motion, 'motion_wall_s': motion_wall,
        'wall_over_motion': wall / motion_wall if motion_wall else None,
        'target_wall_s': 1.5 * motion_wall + 5.0,
        'driver_goals': goals,
        # Every goal the driver served (the simulated operator's table jog included) and
        # the controller's own (the touch-offs: probing goals only).
        'driver_goals_per_pose': (goals['move_goals'] + goals['probe_goals']) / measured,
        'controller_goals_per_pose': goals['probe_goals'] / measured,
        'touch_resolution_mm': result.touch_resolution * 1e3,
    }


def bench_demo():
    with tempfile.TemporaryDirectory(prefix='bench_demo_') as tmp:
        env = dict(os.environ)
        env.pop('ROS_DOMAIN_ID')            # the demo leases a domain of its own
        start = time.perf_counter()
        run = subprocess.run([sys.executable, '-m', 'rps_calib.cli', 'demo', '--out',
                              str(Path(tmp) / 'demo')], cwd=ROOT, env=env,
                             capture_output=True, text=True, timeout=900)
        wall = time.perf_counter() - start
    lines = run.stdout.strip().splitlines()
    first = next((i for i, line in enumerate(lines) if line.startswith('mm ')), 0)
    return {'wall_s': wall, 'exit_code': run.returncode, 'table': lines[first:first + 11],
            'verdict': lines[-1] if lines else ''}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--quick', action='store_true', help='10 poses, no demo')
    args = parser.parse_args(argv)
    os.environ.setdefault('ROS_DOMAIN_ID', str(DEFAULT_DOMAIN))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    campaign = bench_campaign(10 if args.quick else 50)
    demo = None if args.quick else bench_demo()
    results = {
        'date': datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'),
        'cpus': os.cpu_count(), 'quick': args.quick, 'campaign': campaign, 'demo': demo}
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=2) + '\n')
    c = campaign
    print(f'campaign of {c["poses"]} poses at time scale {TIME_SCALE:g}: wall {c["wall_s"]:.1f} '
          f's, simulated motion {c["motion_simulated_s"]:.1f} s = {c["motion_wall_s"]:.2f} s '
          f'wall (target wall <= {c["target_wall_s"]:.1f} s); {c["measured"]} measured')
    print(f'driver goals per measured pose: {c["driver_goals_per_pose"]:.2f} (target <= 3; '
          f'{c["driver_goals"]}, the simulated operator\'s jogs included), of them the '
          f'controller\'s {c["controller_goals_per_pose"]:.2f}; touch resolution '
          f'{c["touch_resolution_mm"] * 1e3:.2f} um')
    if demo:
        print(f'rps-calib demo (defaults): {demo["wall_s"]:.1f} s, exit {demo["exit_code"]}')
        print('\n'.join(demo['table']))
    print(f'wrote {RESULTS}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
