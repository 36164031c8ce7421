"""Contribution of each imperfection to the calibrated accuracy, one at a time.

config/machine_realistic.yaml's true parameters and imperfection levels, each imperfection
switched on alone (then none, then all), measured offline through the procedure the
machine runs (``simulate_campaign``: :func:`rps_calib.calibration.campaign.procedure.
run_campaign` on the simulated machine) with the demo's campaign size, fitted with the
qualification's z weight (a qualification simulated on the same machine), and scored
against the truth: the true grid maximum focus error per plane, the predicted p95
(``predict_fit``) and whether it covers the truth, and how often the adequacy check flags
the fit (so that ``calibrate-to-target`` would say "not proven").

Usage: ``python bench/bench_imperfections.py [--quick] [--campaigns N] [--out FILE]``;
writes bench/results/imperfections_contribution.md (and .json beside it).
"""
import argparse
import dataclasses
import json
import pathlib
import sys
import time

import numpy as np

from rps_calib.calibration.accuracy.evaluation import score_imperfect_model
from rps_calib.calibration.accuracy.prediction import predict_fit
from rps_calib.calibration.campaign.imperfections import Imperfections
from rps_calib.calibration.campaign.simulation import simulate_campaign
from rps_calib.calibration.identification.estimate import IdentificationOptions, identify
from rps_calib.calibration.planning.design import optimal_design
from rps_calib.calibration.quality.adequacy import check_adequacy
from rps_calib.calibration.quality.qualification import qualify, simulate_qualification
from rps_calib.io.machine_file import load_machine_file

ROOT = pathlib.Path(__file__).resolve().parents[1]
PLANES = (1015.0, 1215.0)
#: Poses per campaign: what the demo's auto calibration measures on this machine.
POSES = 42


def cells(levels):
    """Label -> Imperfections: none, each of ``levels``' imperfections alone, all."""
    zero = Imperfections()
    one = {
        'leg repeatability': dict(leg_repeatability=levels.leg_repeatability),
        'table repeatability': dict(table_repeatability=levels.table_repeatability),
        'leg backlash': dict(leg_backlash=levels.leg_backlash),
        'table backlash': dict(table_backlash=levels.table_backlash),
        'leg scale error': dict(leg_scale_ppm=levels.leg_scale_ppm),
        'probe repeatability': dict(probe_repeatability=levels.probe_repeatability),
    }
    out = {'none': zero}
    out.update({k: dataclasses.replace(zero, **v) for k, v in one.items()})
    out['all (machine_realistic)'] = levels
    return out


def run_cell(machine, imperfections, campaigns, seed):
    """Statistics of ``campaigns`` calibrations of ``machine`` with ``imperfections``."""
    design = optimal_design(POSES, PLANES, 'ioptimal', geometry=machine.geometry,
                            limits=machine.limits)
    rows = []
    for k in range(campaigns):
        rng = np.random.default_rng([seed, k])
        q = qualify(simulate_qualification(machine.parameters, noise=machine.operator_noise,
                                           imperfections=imperfections, rng=rng,
                                           geometry=machine.geometry, limits=machine.limits))
        records = simulate_campaign(machine.parameters, design, machine.operator_noise, rng,
                                    machine.geometry, machine.limits,
                                    imperfections=imperfections).measurements
        options = IdentificationOptions(predict_accuracy=False, z_weight=q.z_weight)
        fit = identify(records, options, geometry=machine.geometry, limits=machine.limits)
        prediction = predict_fit(fit, records, None, q.z_weight, PLANES,
                                 geometry=machine.geometry)
        scores = score_imperfect_model(machine.parameters, fit.parameters, imperfections,
                                       planes=PLANES, geometry=machine.geometry)
        true = [s.stats()['max'] for s in scores]
        p95 = [p.p95 for p in prediction.planes]
        flagged = check_adequacy(records, fit.parameters, fit.rank, q,
                                 geometry=machine.geometry).flagged
        rows.append({'true_max': true, 'p95': p95, 'flagged': bool(flagged),
                     'covered': [bool(t <= p) for t, p in zip(true, p95)]})
    true = np.array([r['true_max'] for r in rows])
    p95 = np.array([r['p95'] for r in rows])
    covered = np.array([r['covered'] for r in rows])
    return {'campaigns': campaigns, 'true_max_mean': true.mean(axis=0).tolist(),
            'true_max_worst': true.max(axis=0).tolist(), 'p95_mean': p95.mean(axis=0).tolist(),
            'coverage': covered.mean(axis=0).tolist(),
            'coverage_both': float(covered.all(axis=1).mean()),
            'flagged': float(np.mean([r['flagged'] for r in rows])), 'runs': rows}


def markdown(results, machine, campaigns, seconds):
    """The table of :func:`run_cell`'s results per imperfection (mm)."""
    lines = ['# Contribution of each imperfection (one at a time)', '',
             '`bench/bench_imperfections.py`: config/machine_realistic.yaml\'s true parameters '
             f'and imperfection levels, {campaigns} campaigns per row of {POSES} I-optimal poses '
             f'on {PLANES[0]:g} / {PLANES[1]:g} mm, measured offline through the procedure '
             '(`simulate_campaign` = `run_campaign` on `SimulatedMachine`), operator noise '
             f'{machine.operator_noise.kind}:{machine.operator_noise.scale:g} mm, fitted with '
             'a qualification simulated on the same machine (its z weight), scored against '
             'the truth (`score_imperfect_model`). Grid maximum focus error, mm, per plane '
             f'(1015 / 1215). {seconds:.0f} s.', '',
             '| imperfection | true max mean | true max worst | predicted p95 mean | '
             'p95 covers truth | both planes | adequacy flags | + true max over none '
             '(1215) |', '|---|---|---|---|---|---|---|---|']
    base = results['none']['true_max_mean'][1]
    for label, r in results.items():
        t, w, p, c = r['true_max_mean'], r['true_max_worst'], r['p95_mean'], r['coverage']
        lines.append(f'| {label} | {t[0]:.3f} / {t[1]:.3f} | {w[0]:.3f} / {w[1]:.3f} | '
                     f'{p[0]:.3f} / {p[1]:.3f} | {c[0]:.0%} / {c[1]:.0%} | '
                     f'{r["coverage_both"]:.0%} | {r["flagged"]:.0%} | '
                     f'{t[1] - base:+.3f} |')
    return '\n'.join(lines) + '\n'


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='3 campaigns per row')
    parser.add_argument('--campaigns', type=int, default=None)
    parser.add_argument('--seed', type=int, default=21)
    parser.add_argument('--out', default=str(ROOT / 'bench' / 'results' /
                                             'imperfections_contribution.md'))
    args = parser.parse_args(argv)
    campaigns = args.campaigns or (3 if args.quick else 20)
    machine = load_machine_file(ROOT / 'config' / 'machine_realistic.yaml')
    started = time.monotonic()
    results = {}
    for label, imperfections in cells(machine.imperfections).items():
        results[label] = run_cell(machine, imperfections, campaigns, args.seed)
        print(f'{label}: true max {np.round(results[label]["true_max_mean"], 4).tolist()} '
              f'p95 {np.round(results[label]["p95_mean"], 4).tolist()} coverage '
              f'{results[label]["coverage"]} flagged {results[label]["flagged"]:.0%} '
              f'({time.monotonic() - started:.0f} s)', file=sys.stderr, flush=True)
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(markdown(results, machine, campaigns, time.monotonic() - started))
    out.with_suffix('.json').write_text(json.dumps(results, indent=1))
    print(out)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
