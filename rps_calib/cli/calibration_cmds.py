"""``rps-calib design|simulate|calibrate|evaluate|study``: the calibration workflow.

Every command prints one JSON document on standard output (mm, degrees) and
progress on standard error. Bad input fails with a message naming the field.
"""
import os
import sys

import click
import numpy as np

from rps_calib.io.bag import BagError, is_bag_dir, read_measurements
from rps_calib.calibration.quality.adequacy import assess_fit
from rps_calib.calibration.planning.design import METHODS, make_design
from rps_calib.calibration.accuracy.evaluation import score_model
from rps_calib.calibration.identification.estimate import IdentificationOptions, identify
from rps_calib.calibration.campaign.measurements import MeasurementSet, PoseDesign
from rps_calib.calibration.studies.imperfection_study import (ImperfectionStudyConfig,
                                                              run_imperfection_study)
from rps_calib.calibration.campaign.noise import NoiseModel
from rps_calib.calibration.quality.qualification import Qualification
from rps_calib.calibration.campaign.simulation import simulate_campaign
from rps_calib.calibration.studies.paper_study import StudyConfig, run_study
from rps_calib.cli.common import (echo_json, fail, FORCE_OPTION, OutputPath, parse_planes,
                                  progress, SEED, staged_dir, staged_file)
from rps_calib.model.parameters import ParameterSet


def _load_params(path, what):
    try:
        return ParameterSet.from_yaml(path)
    except (OSError, ValueError) as exc:
        fail(exc, what)


@click.command('design')
@click.option('--poses', 'count', type=int, required=True, help='Number of poses.')
@click.option('--method', type=click.Choice(METHODS), default='random', show_default=True,
              help='random: the paper\'s (tilt 0-20 deg, any azimuth); doptimal: maximum '
                   'information; ioptimal: minimum predicted focus error.')
@click.option('--planes', default='1015', show_default=True,
              help='Comma-separated plane heights, mm (e.g. 1015,1215 with a 200 mm gauge '
                   'block).')
@click.option('--seed', type=SEED, default=None, help='Seed of the random design.')
@click.option('--out', 'output', type=OutputPath(dir_okay=False), required=True,
              help='Pose-design CSV to write (plane_z,tilt_deg,azimuth_deg).')
@FORCE_OPTION
def design(count, method, planes, seed, output, force):
    """Choose the poses of a calibration campaign."""
    try:
        result = make_design(count, method, parse_planes(planes), np.random.default_rng(seed))
        with staged_file(output) as tmp:
            result.to_csv(tmp)
    except (OSError, ValueError) as exc:
        fail(exc)
    per_plane = {f'{z:g}': int(np.count_nonzero(result.plane_z == z)) for z in result.planes}
    echo_json({'out': output, 'method': method, 'poses': len(result), 'per_plane': per_plane,
               'tilt_deg': {'min': float(result.tilt_deg.min()),
                            'max': float(result.tilt_deg.max())},
               'comments': list(result.comments)})


@click.command('simulate')
@click.option('--truth', type=click.Path(dir_okay=False, exists=True), default=None,
              help='True parameter set (YAML, mm/deg).')
@click.option('--random-machine', 'machine_seed', type=SEED, default=None,
              help='Or: a random machine (uniform in the docs/model.md tolerance bands) of '
                   'this seed.')
@click.option('--poses', 'poses_path', type=click.Path(dir_okay=False, exists=True),
              required=True, help='Pose-design CSV.')
@click.option('--noise', default='none', show_default=True,
              help='Table alignment noise per axis: gauss:SIGMA, uniform:A (mm) or none.')
@click.option('--seed', type=SEED, default=None, help='Seed of the noise.')
@click.option('--out', 'output', type=OutputPath(dir_okay=False), required=True,
              help='Measurement-set CSV to write.')
@click.option('--save-truth', type=OutputPath(dir_okay=False), default=None,
              help='Also write the true parameter set (YAML) here.')
@FORCE_OPTION
def simulate(truth, machine_seed, poses_path, noise, seed, output, save_truth, force):
    """Simulate the paper's measurement campaign on a machine with known parameters."""
    if (truth is None) == (machine_seed is None):
        raise click.UsageError('give exactly one of --truth and --random-machine')
    if truth is not None:
        params = _load_params(truth, '--truth')
        source = f'truth {truth}'
    else:
        params = ParameterSet.random(np.random.default_rng(machine_seed))
        source = f'random machine seed {machine_seed}'
    try:
        noise_model = NoiseModel.parse(noise)
        poses = PoseDesign.from_csv(poses_path)
        campaign = simulate_campaign(
            params, poses, noise_model, np.random.default_rng(seed),
            comments=[f'simulated: {source}, poses {poses_path}, noise {noise_model}, '
                      f'seed {seed}'])
        with staged_file(output) as tmp:
            campaign.measurements.to_csv(tmp)
        if save_truth:
            with staged_file(save_truth) as tmp:
                params.to_yaml(tmp)
    except (OSError, ValueError) as exc:
        fail(exc)
    records = campaign.measurements
    for index, reason in campaign.skipped:
        progress(f'skipped pose {index}: {reason}')
    echo_json({'out': output, 'records': len(records), 'poses': records.n_poses,
               'homes': records.n_homes, 'skipped': [{'pose': i, 'reason': r}
                                                     for i, r in campaign.skipped],
               'noise': str(noise_model), 'truth': params.to_dict(), 'truth_out': save_truth})


@click.command('calibrate')
@click.argument('measurements', type=click.Path(exists=True))
@click.option('--out', 'output', type=OutputPath(dir_okay=False), required=True,
              help='Identified parameter set (YAML) to write.')
@click.option('--robust', is_flag=True, help='Reject gross operator errors (named in the '
                                             'result).')
@click.option('--report', 'report_dir', type=OutputPath(file_okay=False), default=None,
              help='Write a markdown report with PNG plots into this directory.')
@click.option('--parameters', default=None,
              help='Comma-separated subset of parameters to fit (default: all 21).')
@click.option('--max-iterations', type=int, default=100, show_default=True)
@click.option('--z-weight', type=float, default=IdentificationOptions.z_weight,
              show_default=True, help='Weight of the F_z = plane_z residuals against x, y.')
@click.option('--noise-std', type=float, default=None,
              help='Known table alignment noise per axis, mm (default: estimated).')
@click.option('--qualification', type=click.Path(dir_okay=False, exists=True), default=None,
              help='Qualification (JSON of rps-calib qualify): its noise sets the z weight '
                   '(overrides --z-weight), the result records it, and the fit is checked '
                   'for adequacy (with leg scale factors tried when it is flagged).')
@FORCE_OPTION
def calibrate(measurements, output, robust, report_dir, parameters, max_iterations, z_weight,
              noise_std, qualification, force):
    """Identify the machine's parameters from a measurement-set CSV or a bag directory."""
    qualified = None
    try:
        if qualification:
            qualified = Qualification.from_json(qualification)
            z_weight = qualified.z_weight
        if os.path.isdir(measurements) and not is_bag_dir(measurements):
            fail(f'{measurements} is a folder but not a bag (no metadata.yaml or .mcap file '
                 'in it): give a bag directory or a measurement-set CSV', 'MEASUREMENTS')
        records = (read_measurements(measurements) if is_bag_dir(measurements)
                   else MeasurementSet.from_csv(measurements))
        options = IdentificationOptions(
            robust=robust, max_iterations=max_iterations, z_weight=z_weight,
            noise_std=noise_std,
            parameters=None if parameters is None else tuple(
                p.strip() for p in parameters.split(',') if p.strip()),
            qualification=None if qualified is None else dict(qualified.to_dict(),
                                                              file=qualification))

        def callback(iteration, cost, rms):
            progress(f'iteration {iteration}: cost {cost:.6g} mm^2, rms xy {rms:.4f} mm')

        result = identify(records, options, callback=callback)
        with staged_file(output) as tmp:
            result.parameters.to_yaml(tmp)
        data = result.to_dict()
        data['z_weight'] = z_weight
        if qualified is not None:
            # Diagnostic: the written parameters stay the 21-parameter model.
            data.update(assess_fit(records, result, qualified))
        if report_dir:
            from rps_calib.io.report import write_calibration_report
            with staged_dir(report_dir) as tmp:
                data['report'] = tmp.moved(write_calibration_report(result, records, tmp.path))
    except (OSError, ValueError, BagError) as exc:
        fail(exc)
    data['out'] = output
    echo_json(data)
    if not result.success:
        sys.exit(1)


@click.command('evaluate')
@click.option('--truth', type=click.Path(dir_okay=False, exists=True), required=True,
              help='True parameter set (YAML).')
@click.option('--model', type=click.Path(dir_okay=False, exists=True), default=None,
              help='Model parameter set (YAML); default nominal.')
@click.option('--planes', default=None, help='Comma-separated target heights, mm '
                                             '(default 1015,1215).')
def evaluate(truth, model, planes):
    """Score a model against a known truth over docs/model.md's grid (max, mean, p95 in mm)."""
    true_params = _load_params(truth, '--truth')
    model_params = ParameterSet.nominal() if model is None else _load_params(model, '--model')
    try:
        scores = score_model(true_params, model_params,
                             planes=None if planes is None else parse_planes(planes))
    except ValueError as exc:
        fail(exc)
    echo_json({'truth': truth, 'model': model or 'nominal',
               'planes': [s.stats() for s in scores]})


@click.command('study')
@click.option('--out', 'output', type=OutputPath(file_okay=False), default='out/study',
              show_default=True, help='Directory for study.md, study.json and the plots.')
@click.option('--quick', is_flag=True, help='A few-second version (fewer repeats).')
@click.option('--seed', type=SEED, default=2024, show_default=True)
@click.option('--imperfections', is_flag=True,
              help='Instead: calibrated accuracy and the adequacy check against '
                   'imperfection level (imperfections.md).')
@FORCE_OPTION
def study(output, quick, seed, imperfections, force):
    """Reproduce the paper's numerical study and put the designed poses beside it."""
    if imperfections:
        from rps_calib.io.quality_report import write_imperfection_study_report
        config = (ImperfectionStudyConfig.quick(seed) if quick
                  else ImperfectionStudyConfig(seed=seed))
        result = run_imperfection_study(config, progress=progress)
        with staged_dir(output) as tmp:
            path = tmp.moved(write_imperfection_study_report(result, tmp.path))
        echo_json({'report': path, 'targets': result['targets'],
                   'elapsed_s': result['elapsed_s']})
        return
    from rps_calib.io.report import write_study_report
    config = StudyConfig.quick(seed) if quick else StudyConfig(seed=seed)
    result = run_study(config, progress=progress)
    with staged_dir(output) as tmp:
        path = tmp.moved(write_study_report(result, tmp.path))
    echo_json({'report': path, 'targets': result['targets'], 'elapsed_s': result['elapsed_s'],
               'a': {k: v for k, v in result['a'].items() if not isinstance(v, list)}})


COMMANDS = [design, simulate, calibrate, evaluate, study]
