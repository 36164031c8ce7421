"""``rps-calib calibrate-to-target|target-study``: measure until the accuracy is proven.

Every command prints one JSON document on standard output (mm, degrees) and
progress on standard error.
"""
import dataclasses
import json
import os

import click
import numpy as np

from rps_calib.calibration.accuracy.evaluation import score_model
from rps_calib.calibration.campaign.imperfections import Imperfections
from rps_calib.calibration.campaign.noise import NoiseModel
from rps_calib.calibration.planning.sequential import (calibrate_to_target, MAX_BATCH, MAX_BUDGET,
                                                       SequentialOptions, SimulatedCollector)
from rps_calib.calibration.studies.target_study import (CoverageConfig, TargetConfig, run_coverage,
                                                        run_targets)
from rps_calib.cli.common import (fail, FiniteFloatRange, FORCE_OPTION, OutputPath, parse_planes,
                                  progress, SEED, staged_dir, staged_file)
from rps_calib.io.machine_file import load_machine_file
from rps_calib.model.geometry import Geometry, MachineLimits
from rps_calib.model.parameters import ParameterSet


def _batch_line(report):
    planes = ', '.join(f'{p.plane_z:g}: p50 {p.p50:.4f} p{100 * p.confidence:g} '
                       f'{p.bound:.4f}' for p in report.prediction.planes)
    return (f'batch {report.batch}: {report.poses} poses, rms xy {report.rms_xy:.4f} mm, '
            f'predicted {planes} mm{" (proven)" if report.proven else ""}')


@click.command('calibrate-to-target')
@click.option('--target', type=FiniteFloatRange(min=0.0, min_open=True), required=True,
              help='Required grid maximum focus error on every plane, mm.')
@click.option('--truth', type=click.Path(dir_okay=False, exists=True), default=None,
              help='True parameter set of the simulated machine (YAML, mm/deg).')
@click.option('--machine', 'machine_path', type=click.Path(dir_okay=False, exists=True),
              default=None, help='Or: a machine file (its parameters, geometry and limits; '
                                 'e.g. config/machine_demo.yaml; its imperfections too).')
@click.option('--random-machine', 'machine_seed', type=SEED, default=None,
              help='Or: a random machine (uniform in the tolerances) from this seed.')
@click.option('--noise', default='gauss:0.2', show_default=True,
              help='Simulated table alignment noise per axis: gauss:SIGMA, uniform:A (mm).')
@click.option('--noise-std', type=FiniteFloatRange(min=0.0, max=100.0, min_open=True),
              default=None,
              help='Qualified noise per axis, mm, taken as known (default: estimated).')
@click.option('--confidence', type=FiniteFloatRange(0.5, 1.0, min_open=True, max_open=True),
              default=0.95, show_default=True,
              help='Probability with which the target must be proven.')
@click.option('--planes', default='1015,1215', show_default=True,
              help='Comma-separated measuring and scoring planes, mm.')
@click.option('--budget', type=click.IntRange(6, MAX_BUDGET), default=100, show_default=True,
              help='Pose budget (at least --start).')
@click.option('--batch', type=click.IntRange(1, MAX_BATCH), default=5, show_default=True,
              help='Poses per batch.')
@click.option('--start', type=click.IntRange(6, 10000), default=12, show_default=True,
              help='Poses of the start design.')
@click.option('--seed', type=SEED, default=None, help='Seed of the noise.')
@click.option('--out', 'output', type=OutputPath(dir_okay=False), default=None,
              help='Identified parameter set (YAML) to write.')
@click.option('--records', 'records_path', type=OutputPath(dir_okay=False), default=None,
              help='Measurement-set CSV of every record to write.')
@click.option('--plot', 'plot_path', type=OutputPath(dir_okay=False), default=None,
              help='PNG of the predicted bound per batch.')
@FORCE_OPTION
def calibrate_to_target_cmd(target, truth, machine_path, machine_seed, noise, noise_std,
                            confidence, planes, budget, batch, start, seed, output,
                            records_path, plot_path, force):
    """Simulate a sequential campaign: measure batches until the target is proven."""
    if sum(x is not None for x in (truth, machine_path, machine_seed)) != 1:
        raise click.UsageError('give exactly one of --truth, --machine and --random-machine')
    geometry, limits, imperfections = Geometry(), MachineLimits(), Imperfections()
    try:
        if truth is not None:
            params = ParameterSet.from_yaml(truth)
        elif machine_path is not None:
            machine = load_machine_file(machine_path)
            params, geometry, limits = machine.parameters, machine.geometry, machine.limits
            imperfections = machine.imperfections
        else:
            params = ParameterSet.random(np.random.default_rng(machine_seed))
        options = SequentialOptions(target=target, confidence=confidence,
                                    planes=parse_planes(planes), budget=budget, batch=batch,
                                    start=start, noise_std=noise_std)
        collector = SimulatedCollector(params, NoiseModel.parse(noise),
                                       np.random.default_rng(seed), geometry, limits,
                                       imperfections)
        result = calibrate_to_target(collector, options,
                                     progress=lambda r: progress(_batch_line(r)),
                                     geometry=geometry, limits=limits)
        if output and result.fit is not None:
            with staged_file(output) as tmp:
                result.fit.parameters.to_yaml(tmp)
        if records_path and result.records is not None:
            with staged_file(records_path) as tmp:
                result.records.to_csv(tmp)
    except (OSError, ValueError) as exc:
        fail(exc)
    data = result.to_dict()
    data.pop('fit', None)
    if result.fit is not None:
        data['parameters'] = result.fit.parameters.to_dict()
        data['true_max_mm'] = [s.stats()['max'] for s in
                               score_model(params, result.fit.parameters, options.planes,
                                           geometry=geometry)]
    data['skipped'] = [{'pose': i, 'reason': r} for i, r in collector.skipped]
    data.update(out=output, records_out=records_path)
    if plot_path and result.batches:
        from rps_calib.io.sequential_plot import plot_predicted_bounds
        with staged_file(plot_path) as tmp:
            plot_predicted_bounds(data['batches'], target, tmp)
        data['plot'] = plot_path
    click.echo(json.dumps(data, indent=2))
    progress(result.message)


def _study_markdown(coverage, targets):
    lines = ['# Predicted accuracy and calibrating to a target', '',
             'Grid maximum focus error (docs/model.md score), mm; gauss noise '
             f'{coverage["config"]["noise"]:g} mm per table axis.', '',
             '## Coverage of the predicted distribution', '',
             '| poses | machines | plane | p95 covers true max | true <= p50 | true median | '
             'predicted p50 (median) | ratio |', '|---|---|---|---|---|---|---|---|']
    for size, cell in coverage['sizes'].items():
        for group in ('random', 'practical', 'all'):
            c = cell[group]
            for plane in ('measuring', 'highest'):
                f = c[plane]
                lines.append(f'| {size} | {group} ({c["campaigns"]}) | {plane} | '
                             f'{f["coverage_p95"]:.1%} | {f["share_below_p50"]:.1%} | '
                             f'{f["true_median"]:.4f} | {f["predicted_p50_median"]:.4f} | '
                             f'{f["median_ratio"]:.3f} |')
    lines += ['', '## Sequential to a target against fixed designed campaigns', '',
              '| target | machines | arm | true max meets target | proven | poses mean | '
              'poses max | worst true max | true max <= predicted bound at the stop |',
              '|---|---|---|---|---|---|---|---|---|']
    for target, cell in targets['targets'].items():
        s, f = cell['sequential'], cell['fixed']
        lines.append(f'| {target} | {cell["machines"]} | sequential | {s["share_meeting"]:.1%} | '
                     f'{s["share_proven"]:.1%} | {s["poses_mean"]:.1f} | {s["poses_max"]} | '
                     f'{s["true_max_worst"]:.4f} | {s["coverage_at_stop"]:.1%} |')
        lines.append(f'| {target} | {cell["machines"]} | fixed | {f["share_meeting"]:.1%} | '
                     f'{f["share_proven"]:.1%} | {f["poses"]} | {f["poses"]} | '
                     f'{f["true_max_worst"]:.4f} | |')
    return '\n'.join(lines) + '\n'


@click.command('target-study')
@click.option('--out', 'output', type=OutputPath(file_okay=False), default='out/target_study',
              show_default=True, help='Directory for target_study.md and target_study.json.')
@click.option('--quick', is_flag=True, help='A short version (few machines).')
@click.option('--machines', type=int, default=None, help='Random machines (default 100).')
@click.option('--seed', type=SEED, default=2024, show_default=True)
@FORCE_OPTION
def target_study(output, quick, machines, seed, force):
    """Coverage of the predicted accuracy; sequential campaigns against fixed ones."""
    coverage_config = CoverageConfig.quick(seed) if quick else CoverageConfig(seed=seed)
    target_config = TargetConfig.quick(seed) if quick else TargetConfig(seed=seed)
    if machines is not None:
        if machines < 1:
            raise click.BadParameter(f'{machines}, must be >= 1', param_hint='--machines')
        coverage_config = dataclasses.replace(coverage_config, machines=machines)
        target_config = dataclasses.replace(target_config, machines=machines)
    progress('coverage of the predicted accuracy')
    coverage = run_coverage(coverage_config, progress=progress)
    progress('sequential campaigns against fixed ones')
    targets = run_targets(target_config, progress=progress)
    data = {'coverage': coverage, 'targets': targets}
    with staged_dir(output) as tmp:
        with open(os.path.join(tmp.path, 'target_study.json'), 'w') as stream:
            json.dump(data, stream, indent=1)
        with open(os.path.join(tmp.path, 'target_study.md'), 'w') as stream:
            stream.write(_study_markdown(coverage, targets))
    report = os.path.join(output, 'target_study.md')
    keys = ('measuring', 'highest', 'coverage_p95_both', 'coverage_met', 'median_met')
    summary = {size: {k: cell['all'][k] for k in keys}
               for size, cell in coverage['sizes'].items()}
    click.echo(json.dumps({'report': report, 'coverage': summary,
                           'targets': {t: {k: v for k, v in c.items() if k != 'runs'}
                                       for t, c in targets['targets'].items()}}, indent=2))


COMMANDS = [calibrate_to_target_cmd, target_study]
