"""Benchmark of the identification: wall time and iterations, analytic vs finite differences.

Prints a table and writes ``bench/results/calibration.json``. Measured in this
run, on one core (BLAS threads pinned to 1):
:func:`rps_calib.calibration.identification.estimate.identify`
on simulated campaigns of 20, 50, 500 and 5000 records (random machine, the
paper's random poses on the measuring plane, gauss:0.2 noise) with the analytic
Jacobian, and the same fit with scipy's 2-point finite-difference Jacobian.
``predict_accuracy`` is off for the fit timings; the predicted-accuracy step is
timed on its own. The median of several runs is reported, and the solutions of
both Jacobians are compared (grid error against the truth).

Targets (issue 4): 50 records <= 20 ms, 5000 records <= 2 s.

Usage: ``python bench/bench_calibration.py [--quick]`` (``--quick``: fewer repeats).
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
import scipy  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rps_calib.calibration.planning.design import random_design  # noqa: E402
from rps_calib.calibration.accuracy.evaluation import score_model  # noqa: E402
from rps_calib.calibration.accuracy.prediction import predict_fit  # noqa: E402
from rps_calib.calibration.identification.estimate import (  # noqa: E402
    IdentificationOptions, identify)
from rps_calib.calibration.campaign.noise import NoiseModel  # noqa: E402
from rps_calib.model.parameters import ParameterSet  # noqa: E402
from rps_calib.calibration.campaign.simulation import model_records  # noqa: E402

RESULTS = Path(__file__).resolve().parent / 'results' / 'calibration.json'
SIZES = (20, 50, 500, 5000)
TARGETS_S = {50: 0.020, 5000: 2.0}


def _campaign(n_records, seed):
    rng = np.random.default_rng(seed)
    truth = ParameterSet.random(rng)
    design = random_design(n_records - 1, rng=rng)
    records = model_records(truth, design, NoiseModel.parse('gauss:0.2'), rng).measurements
    return truth, records


def _run(records, jacobian, repeats):
    options = IdentificationOptions(predict_accuracy=False, jacobian=jacobian)
    identify(records, options)  # warm caches (structural rank, leg directions)
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = identify(records, options)
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='fewer repeats')
    args = parser.parse_args(argv)
    rows = []
    print(f'{"records":>8} {"analytic ms":>12} {"iter":>5} {"2-point ms":>11} {"iter":>5} '
          f'{"ratio":>6} {"grid max a/fd mm":>17}')
    for n in SIZES:
        truth, records = _campaign(n, seed=n)
        repeats = 3 if args.quick or n >= 5000 else (5 if n >= 500 else 15)
        t_a, res_a = _run(records, 'analytic', repeats)
        t_f, res_f = _run(records, '2-point', max(1, repeats // 3))
        grid = [max(s.stats()['max'] for s in score_model(truth, r.parameters))
                for r in (res_a, res_f)]
        row = {'records': len(records), 'analytic_s': t_a, 'analytic_iterations':
               res_a.iterations, 'analytic_evaluations': res_a.evaluations,
               'finite_difference_s': t_f, 'finite_difference_iterations': res_f.iterations,
               'finite_difference_evaluations': res_f.evaluations, 'speedup': t_f / t_a,
               'grid_max_mm_analytic': grid[0], 'grid_max_mm_finite_difference': grid[1],
               'status': [res_a.status, res_f.status], 'rank': [res_a.rank, res_f.rank]}
        if n in TARGETS_S:
            row['target_s'] = TARGETS_S[n]
            row['target_met'] = t_a <= TARGETS_S[n]
        rows.append(row)
        print(f'{len(records):>8} {t_a * 1e3:>12.1f} {res_a.iterations:>5} {t_f * 1e3:>11.1f} '
              f'{res_f.iterations:>5} {t_f / t_a:>6.1f} {grid[0]:>8.4f}/{grid[1]:.4f}')
    truth, records = _campaign(50, seed=50)
    result = identify(records, IdentificationOptions(predict_accuracy=False))
    start = time.perf_counter()
    for _ in range(5):
        predict_fit(result, records)
    prediction_s = (time.perf_counter() - start) / 5
    print(f'predicted accuracy (predict_fit: grid of 2 planes, 500 draws): '
          f'{prediction_s * 1e3:.1f} ms')
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({
        'benchmark': 'calibration', 'date': datetime.datetime.now().isoformat(timespec='seconds'),
        'python': platform.python_version(), 'numpy': np.__version__, 'scipy': scipy.__version__,
        'machine': platform.machine(), 'threads': 1, 'noise': 'gauss:0.2',
        'design': 'random poses on the measuring plane (the paper\'s)', 'rows': rows,
        'predicted_accuracy_s': prediction_s}, indent=2) + '\n')
    print(f'wrote {RESULTS}')
    return 0 if all(r.get('target_met', True) for r in rows) else 1


if __name__ == '__main__':
    sys.exit(main())
