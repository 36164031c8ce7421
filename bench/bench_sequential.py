"""Benchmark of one sequential step: fit, predicted bound and next-batch selection.

Prints a table and writes ``bench/results/sequential.json``. Measured in this
run, on one core (BLAS threads pinned to 1): for campaigns of 20, 50 and 100
pose records (random machine, I-optimal two-plane start design of that size,
gauss:0.2 noise) the wall time of
:func:`rps_calib.calibration.identification.estimate.identify`, of the predicted
distribution of the grid maximum
(:func:`rps_calib.calibration.accuracy.prediction.predict_max_error`, 500 draws, full
grid) and of :func:`rps_calib.calibration.planning.sequential.next_batch` (5 poses).
The median of several runs is reported, with the load average of the machine
(other processes share the cores).

Target (issue 15): fit + selection under 0.5 s at 100 records on one core.

Usage: ``python bench/bench_sequential.py [--quick]`` (``--quick``: fewer repeats).
"""
import os

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
os.environ.setdefault('OMP_NUM_THREADS', '1')
os.environ.setdefault('MKL_NUM_THREADS', '1')

import argparse  # noqa: E402
import datetime  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rps_calib.calibration.planning.design import optimal_design  # noqa: E402
from rps_calib.calibration.identification.estimate import identify  # noqa: E402
from rps_calib.calibration.campaign.noise import NoiseModel  # noqa: E402
from rps_calib.calibration.accuracy.prediction import Posterior, predict_max_error  # noqa: E402
from rps_calib.calibration.planning.sequential import (  # noqa: E402
    SequentialOptions, SimulatedCollector, next_batch)
from rps_calib.model.parameters import ParameterSet  # noqa: E402

RESULTS = Path(__file__).resolve().parent / 'results' / 'sequential.json'
SIZES = (20, 50, 100)
TARGET_S = 0.5


def _timed(function, repeats):
    times, value = [], None
    for _ in range(repeats):
        started = time.perf_counter()
        value = function()
        times.append(time.perf_counter() - started)
    return statistics.median(times), value


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--quick', action='store_true', help='fewer repeats')
    args = parser.parse_args()
    repeats = 2 if args.quick else 5
    options = SequentialOptions(target=0.15, budget=200)
    rows = []
    for n in SIZES:
        truth = ParameterSet.random(np.random.default_rng(n))
        collector = SimulatedCollector(truth, NoiseModel('gauss', 0.2), np.random.default_rng(1))
        design = optimal_design(n, options.planes, 'ioptimal')
        records = collector.measure(design)
        identify(records, options.identification)       # warm caches
        fit_s, fit = _timed(lambda: identify(records, options.identification), repeats)
        posterior = Posterior.from_fit(fit, records)
        predict_s, _ = _timed(lambda: predict_max_error(posterior, options.planes), repeats)
        select_s, _ = _timed(lambda: next_batch(fit, records, options, measured=[design]),
                             repeats)
        step = fit_s + predict_s + select_s
        rows.append({'records': len(records), 'poses': int(records.n_poses), 'fit_s': fit_s,
                     'predict_s': predict_s, 'select_s': select_s, 'step_s': step,
                     'fit_and_select_s': fit_s + select_s})
        print(f'{n:4d} poses: fit {fit_s:.3f} s, prediction {predict_s:.3f} s, selection '
              f'{select_s:.3f} s, step {step:.3f} s', flush=True)
    at100 = rows[-1]
    out = {'date': datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'),
           'python': platform.python_version(), 'machine': platform.machine(),
           'load_average': os.getloadavg(), 'repeats': repeats, 'rows': rows,
           'target_s': TARGET_S, 'target': 'fit + selection at 100 poses',
           'target_met': at100['fit_and_select_s'] < TARGET_S,
           'step_with_prediction_met': at100['step_s'] < TARGET_S}
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(out, indent=2) + '\n')
    print(f'load average {out["load_average"]}; target {TARGET_S} s (fit + selection, 100 '
          f'poses): {"met" if out["target_met"] else "NOT met"} '
          f'({at100["fit_and_select_s"]:.3f} s; with the prediction {at100["step_s"]:.3f} s)')


if __name__ == '__main__':
    main()
