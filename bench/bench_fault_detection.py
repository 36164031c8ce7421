"""Benchmark: how long each action client of the suite needs to notice a dead peer.

Starts driver, operator_sim, kinematics, controller and calibration as processes on a leased
private domain (``test/node_harness.py``) and, for each client, SIGKILLs its server mid-goal
(``test/fault_scenarios.py``, the scenarios of ``test/test_dead_peers.py``) and measures the
seconds from the SIGKILL to the goal's result in this process:

* calibration -> controller: ``/rps/auto_calibrate`` waiting on ``/rps/collect_measurements``;
* calibration -> controller, canceled right after the kill (``compat.CANCEL_GRACE``);
* controller -> driver: ``/rps/collect_measurements`` waiting on the driver's actions;
* controller -> operator_sim: ``/rps/collect_measurements`` waiting on ``/rps/operator/align``;
* controller (qualify) -> driver: ``/rps/qualify`` waiting on the driver's actions.

``--repeats N`` runs each N times (default 1). Prints one line per client and writes
``bench/results/fault_detection.json``. The floor is Fast DDS's participant lease (20 s): a
SIGKILLed process sends no goodbye.

Usage: ``python bench/bench_fault_detection.py [--repeats N]``.
"""
import argparse
import dataclasses
import datetime
import json
from pathlib import Path
import statistics
import sys
import tempfile

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'test'))

import fault_scenarios as fs  # noqa: E402
import node_harness  # noqa: E402
from rps_calib.nodes.compat import CANCEL_GRACE  # noqa: E402

RESULTS = ROOT / 'bench' / 'results' / 'fault_detection.json'


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--repeats', type=int, default=1)
    args = parser.parse_args(argv)
    runs = []
    with tempfile.TemporaryDirectory() as tmp, \
            node_harness.Harness(Path(tmp), offset=97, timeout=120.0) as h:
        fs.start_suite(h, Path(tmp))
        for _ in range(args.repeats):
            runs.append(fs.auto_while_killing_controller(h))
            fs.restart(h, 'controller')
            seen = fs.auto_while_killing_controller(h, cancel=True)
            runs.append(dataclasses.replace(seen, client='calibration (canceled)'))
            fs.restart(h, 'controller')
            for peer in ('driver', 'operator_sim'):
                runs.append(fs.collect_while_killing(h, peer))
                fs.restart(h, peer)
            runs.append(fs.qualify_while_killing(h, 'driver'))
            fs.restart(h, 'driver')
    by_client = {}
    for run in runs:
        by_client.setdefault(f'{run.client} -> {run.peer}', []).append(run.seconds)
    print(f'dead-peer detection (s from SIGKILL to the goal result), {args.repeats} run(s):')
    for name, seconds in by_client.items():
        bound = CANCEL_GRACE + 3.0 if 'canceled' in name else fs.DETECTION_BOUND
        print(f'  {name:<36} median {statistics.median(seconds):6.2f}  max '
              f'{max(seconds):6.2f}  (bound {bound:g})')
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({
        'when': datetime.datetime.now(datetime.timezone.utc).isoformat(),
        'bound_s': fs.DETECTION_BOUND,
        'runs': [dataclasses.asdict(r) for r in runs]}, indent=1) + '\n')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
