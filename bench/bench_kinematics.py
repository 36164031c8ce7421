"""Benchmark of the kinematics core: batched FK/IK against a generic per-pose solver.

Prints a table and writes ``bench/results/kinematics.json``. Everything is measured
in this run, on one core (BLAS threads pinned to 1): FK and IK poses/s at
N = 1, 10^3, 10^6 through the public :func:`forward` / :func:`inverse`, and the
same problems solved pose by pose with ``scipy.optimize.root`` (finite-difference
Jacobian; the generic-solver way) on a small sample. Also the focus Jacobians at
the identification's sizes, and, for N below the switch-over of
:mod:`rps_calib.model.forward_kinematics`, its row-by-row path against its block path on the
same rows (the reason the row path exists). The outputs of both ways are compared.

Targets (issue 3): batched FK >= 10^6 poses/s, one FK <= 50 us.

Usage: ``python bench/bench_kinematics.py [--quick]`` (``--quick``: N up to 10^5).
"""
import os

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
os.environ.setdefault('OMP_NUM_THREADS', '1')
os.environ.setdefault('MKL_NUM_THREADS', '1')

import argparse  # noqa: E402
import datetime  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import scipy  # noqa: E402
from scipy.optimize import root  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rps_calib.model import forward_kinematics as fk_module  # noqa: E402
from rps_calib.model.geometry import Geometry  # noqa: E402
from rps_calib.model.jacobians import focus_jacobians  # noqa: E402
from rps_calib.model.kinematics import axis_from_tilt_azimuth, forward, inverse  # noqa: E402
from rps_calib.model.machine import machine  # noqa: E402
from rps_calib.model.parameters import ParameterSet  # noqa: E402

RESULTS = Path(__file__).resolve().parent / 'results' / 'kinematics.json'
BASELINE_POSES = 200


def _targets(rng, n):
    """Working-range targets: focus 1015-1215 mm, tilt 0-20 deg (area-uniform), any azimuth."""
    z = rng.uniform(1015.0, 1215.0, n)
    tilt = np.sqrt(rng.uniform(0.0, 1.0, n)) * math.radians(20.0)
    return z, axis_from_tilt_azimuth(tilt, rng.uniform(0.0, 2.0 * np.pi, n))


def _time(fn, n_rows, min_total=1.0, max_repeats=2000):
    """Run ``fn`` repeatedly for at least ``min_total`` s; return per-call times (s)."""
    times = []
    start = time.perf_counter()
    while len(times) < max_repeats and (time.perf_counter() - start < min_total
                                        or len(times) < 3):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return times


def _rate_entry(times, n):
    best, median = min(times), statistics.median(times)
    return {'n': n, 'calls': len(times), 'best_s_per_call': best,
            'median_s_per_call': median, 'poses_per_s_best': n / best,
            'poses_per_s_median': n / median, 'us_per_pose_median': median / n * 1e6}


class GenericModel:
    """docs/model.md written plainly for a generic solver: residuals in psi (FK), (psi, s) (IK)."""

    def __init__(self, params, geometry=Geometry()):
        v = params.values
        th = np.radians([0.0, 120.0, 240.0])
        R, r = geometry.base_radius, geometry.platform_radius
        self.A = np.stack([R * np.cos(th) + v[0:9:3], R * np.sin(th) + v[1:9:3], v[2:9:3]], 1)
        phi = th + v[15:18]
        self.u = np.stack([np.cos(phi), np.sin(phi), np.zeros(3)], axis=1)
        self.side = math.sqrt(3.0) * r + v[9:12]
        self.dl = v[12:15]
        self.fl = np.array([v[18], v[19], geometry.focus_offset + v[20]])
        self.psi0 = np.arccos(-(R - r) / 850.0)

    def vertices(self, psi, s):
        L = s + self.dl
        return self.A + L[:, None] * (np.cos(psi)[:, None] * self.u
                                      + np.sin(psi)[:, None] * np.array([0.0, 0.0, 1.0]))

    def closure(self, psi, s):
        a = self.vertices(psi, s)
        return ((a - np.roll(a, -1, axis=0)) ** 2).sum(axis=1) - self.side ** 2

    def pose(self, psi, s):
        a = self.vertices(psi, s)
        c = a.mean(axis=0)
        k = np.cross(a[1] - a[0], a[2] - a[0])
        k /= np.linalg.norm(k)
        i = (a[0] - c) / np.linalg.norm(a[0] - c)
        j = np.cross(k, i)
        return c + self.fl[0] * i + self.fl[1] * j + self.fl[2] * k, k

    def fk(self, s):
        sol = root(self.closure, np.full(3, self.psi0), args=(s,), tol=1e-13)
        return self.pose(sol.x, s)[0], sol.success

    def ik(self, z, k_target):
        def residual(x):
            psi, s = x[:3], x[3:]
            focus, k = self.pose(psi, s)
            return np.r_[self.closure(psi, s) * 1e-3, k[:2] - k_target[:2], focus[2] - z]
        x0 = np.r_[np.full(3, self.psi0), np.full(3, z - 242.0)]
        sol = root(residual, x0, tol=1e-13)
        return sol.x[3:], sol.success


def _small_n_paths(params, legs_all, min_total, out):
    """FK row-by-row path against the block path on the same few rows, side by side."""
    m = machine(params)
    for n in (1, 4, fk_module._SCALAR_ROWS - 1):
        s = legs_all[:n]
        entry = {'n': n}
        for name, solve in (('rows', fk_module._solve_rows), ('blocks', fk_module._solve_blocks)):
            table, hv = np.empty((n, 24)), np.empty((n, 6))
            times = _time(lambda: solve(m, s, table, hv, fk_module.FK_TOL,
                                        fk_module.FK_MAX_ITER), n, min_total)
            entry[f'{name}_median_us_per_call'] = statistics.median(times) * 1e6
        entry['blocks_over_rows'] = (entry['blocks_median_us_per_call']
                                     / entry['rows_median_us_per_call'])
        out['fk_small_n_paths'].append(entry)
        print(f'FK solve N={n}: rows {entry["rows_median_us_per_call"]:.1f} us, blocks '
              f'{entry["blocks_median_us_per_call"]:.1f} us per call '
              f'(blocks / rows {entry["blocks_over_rows"]:.2f})')


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='largest N 10^5, shorter runs')
    args = parser.parse_args()
    sizes = [1, 1000, 100_000 if args.quick else 1_000_000]
    min_total = 0.3 if args.quick else 1.5

    rng = np.random.default_rng(2024)
    params = ParameterSet.random(rng)
    z_all, k_all = _targets(rng, sizes[-1])
    legs_all = inverse(params, z_all, k_all).legs
    assert np.isfinite(legs_all).all()

    out = {'date': datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'),
           'machine': {'python': platform.python_version(), 'numpy': np.__version__,
                       'scipy': scipy.__version__, 'cpu': platform.processor() or
                       platform.machine(), 'load_average_at_start': os.getloadavg(),
                       'threads': 'one core: BLAS/OpenMP threads 1, numpy element-wise'},
           'poses': 'working range: focus 1015-1215 mm, tilt 0-20 deg, any azimuth; one seeded '
                    'random machine within the docs/model.md tolerances',
           'timing': 'per call: best and median over repeats of >= %.1f s' % min_total,
           'fk': [], 'ik': [], 'jacobians': [], 'fk_small_n_paths': []}

    print(f'load average at start: {os.getloadavg()}')
    print(f'{"":4} {"N":>9} {"best us/call":>13} {"median us/call":>15} {"poses/s (med)":>14}')
    for n in sizes:
        legs, z, k = legs_all[:n], z_all[:n], k_all[:n]
        fk_times = _time(lambda: forward(params, legs), n, min_total)
        ik_times = _time(lambda: inverse(params, z, k), n, min_total)
        for name, times in (('fk', fk_times), ('ik', ik_times)):
            entry = _rate_entry(times, n)
            out[name].append(entry)
            print(f'{name:4} {n:9d} {entry["best_s_per_call"] * 1e6:13.1f} '
                  f'{entry["median_s_per_call"] * 1e6:15.1f} {entry["poses_per_s_median"]:14.3g}')

    # The generic way: scipy.optimize.root per pose, same problems.
    model = GenericModel(params)
    sample = slice(0, BASELINE_POSES)
    t0 = time.perf_counter()
    base_fk = [model.fk(s) for s in legs_all[sample]]
    t_fk = time.perf_counter() - t0
    t0 = time.perf_counter()
    base_ik = [model.ik(zz, kk) for zz, kk in zip(z_all[sample], k_all[sample])]
    t_ik = time.perf_counter() - t0
    ours_fk = forward(params, legs_all[sample]).focus
    fk_dev = max(np.abs(f - o).max() for (f, _), o in zip(base_fk, ours_fk))
    ik_dev = max(np.abs(s - o).max() for (s, _), o in zip(base_ik, legs_all[sample]))
    baseline = {
        'method': 'scipy.optimize.root (hybr, finite-difference Jacobian, tol 1e-13) per pose; '
                  'FK: 3 leg angles; IK: 3 leg angles + 3 leg inputs',
        'poses': BASELINE_POSES,
        'fk_poses_per_s': BASELINE_POSES / t_fk, 'ik_poses_per_s': BASELINE_POSES / t_ik,
        'fk_converged': sum(ok for _, ok in base_fk),
        'ik_converged': sum(ok for _, ok in base_ik),
        'fk_max_focus_difference_mm': float(fk_dev),
        'ik_max_leg_difference_mm': float(ik_dev)}
    out['baseline_scipy_root'] = baseline
    print(f'scipy.optimize.root per pose ({BASELINE_POSES} poses): FK '
          f'{baseline["fk_poses_per_s"]:.3g} poses/s, IK {baseline["ik_poses_per_s"]:.3g} '
          f'poses/s; max |difference| FK focus {fk_dev:.2g} mm, IK legs {ik_dev:.2g} mm')

    for name in ('fk', 'ik'):
        for entry in out[name]:
            entry['ratio_vs_scipy_root'] = (entry['poses_per_s_median']
                                            / baseline[f'{name}_poses_per_s'])
    for n in (50, 5000):
        times = _time(lambda: focus_jacobians(params, legs_all[:n]), n, min_total)
        entry = _rate_entry(times, n)
        out['jacobians'].append(entry)
        print(f'focus_jacobians N={n}: median {entry["median_s_per_call"] * 1e3:.2f} ms/call')

    _small_n_paths(params, legs_all, min_total, out)

    fk_big = out['fk'][-1]
    fk_one = out['fk'][0]
    out['targets'] = {
        'batched_fk_poses_per_s': {'target': 1e6, 'n': fk_big['n'],
                                   'measured_median': fk_big['poses_per_s_median'],
                                   'met': fk_big['poses_per_s_median'] >= 1e6},
        'single_fk_us': {'target': 50.0, 'measured_median': fk_one['us_per_pose_median'],
                         'met': fk_one['us_per_pose_median'] <= 50.0}}
    print('ratios vs scipy root (median rates): ' + ', '.join(
        f'{name.upper()} N={e["n"]}: {e["ratio_vs_scipy_root"]:.3g}x'
        for name in ('fk', 'ik') for e in out[name]))
    met = out['targets']
    print(f'targets: batched FK {fk_big["poses_per_s_median"]:.3g} poses/s at N={fk_big["n"]} '
          f'(>= 1e6: {met["batched_fk_poses_per_s"]["met"]}); one FK '
          f'{fk_one["us_per_pose_median"]:.1f} us (<= 50: {met["single_fk_us"]["met"]})')
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(out, indent=2) + '\n')
    print(f'wrote {RESULTS}')


if __name__ == '__main__':
    main()
