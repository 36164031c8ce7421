"""``rps-calib qualify|acceptance``: qualify the measuring noise, accept a calibration.

Both run offline on the simulated machine of a machine file (its true parameters,
operator noise and imperfections). Every command prints one JSON document on standard
output (mm, degrees) and progress on standard error.
"""
import json
import math
from pathlib import Path

import click
import numpy as np

from rps_calib.calibration.quality.acceptance import (DEFAULT_CYCLES, QUICK_CYCLES,
                                                      simulate_acceptance)
from rps_calib.calibration.quality.adequacy import check_adequacy
from rps_calib.calibration.planning.design import optimal_design
from rps_calib.calibration.identification.estimate import CalibrationDataError, identify
from rps_calib.calibration.quality.qualification import (identification_options, Qualification,
                                                         qualify as estimate,
                                                         simulate_qualification)
from rps_calib.calibration.campaign.simulation import simulate_campaign
from rps_calib.cli.common import (default_machine_file, echo_json, fail, FiniteFloatRange,
                                  FORCE_OPTION, OutputPath, SEED, staged_dir)
from rps_calib.handoff.parameter_store import atomic_write_text
from rps_calib.io.machine_file import load_machine_file
from rps_calib.model.parameters import ParameterSet


#: Largest requirement accepted, mm (the table travel's order; larger is no requirement).
LIMIT_MAX = 100.0


def _machine(path):
    try:
        return load_machine_file(path or default_machine_file())
    except (OSError, ValueError) as exc:
        fail(exc)


_MACHINE_OPTION = click.option(
    '--machine', type=click.Path(exists=True, dir_okay=False), default=None,
    help='Machine file of the simulated machine (default: config/machine_demo.yaml).')


@click.command('qualify')
@_MACHINE_OPTION
@click.option('--repeats', default=10, show_default=True, type=click.IntRange(4, 1000),
              help='Repeats of the pose (approach directions alternate).')
@click.option('--plane', default=1015.0, show_default=True,
              type=FiniteFloatRange(0.0, 10_000.0, min_open=True), help='Plane height, mm.')
@click.option('--tilt', default=10.0, show_default=True, type=FiniteFloatRange(0.0, 20.0),
              help='Tilt of the pose, deg.')
@click.option('--azimuth', default=30.0, show_default=True,
              type=FiniteFloatRange(-360.0, 360.0), help='Azimuth of the pose, deg.')
@click.option('--confidence', default=0.95, show_default=True,
              type=FiniteFloatRange(0.5, 0.999), help='Level of the confidence intervals.')
@click.option('--seed', type=SEED, default=None,
              help="Seed of the simulated errors (default: the machine's noise_seed).")
@click.option('--out', 'output', type=OutputPath(dir_okay=False), default=None,
              help='Write the qualification (JSON) here, for calibrate --qualification.')
@FORCE_OPTION
def qualify(machine, repeats, plane, tilt, azimuth, confidence, seed, output, force):
    """Qualify the measuring noise: repeat one pose and estimate it with intervals."""
    m = _machine(machine)
    seed = m.noise_seed if seed is None else seed
    _check_plane(m, plane)
    tilt_max = math.degrees(m.limits.tilt_max)
    if tilt > tilt_max:
        fail(f'{tilt:g} deg exceeds the machine\'s tilt_max {tilt_max:g} deg', '--tilt')
    try:
        data = simulate_qualification(
            m.parameters, (plane, tilt, azimuth), repeats, m.operator_noise,
            m.imperfections, np.random.default_rng(seed), geometry=m.geometry,
            limits=m.limits, source=f'simulation {m.source} seed {seed}')
        result = estimate(data, confidence, geometry=m.geometry)
    except ValueError as exc:
        fail(exc)
    out = {'qualification': result.to_dict(),
           'records': {'directions': data.directions.tolist(), 'legs': data.legs.tolist(),
                       'table_xy': data.table_xy.tolist()}}
    if output:
        atomic_write_text(output, json.dumps(out, indent=2))
        out['out'] = output
    echo_json(out)


def _check_plane(m, plane):
    """Exit 2 unless ``plane`` (mm) is one of the machine's mounted planes."""
    mounted = [nominal for nominal, _ in m.planes]
    if not any(abs(plane - z) < 1e-6 for z in mounted):
        fail(f'{plane:g} mm is not a plane of the machine (mounted: '
             f'{", ".join(f"{z:g}" for z in mounted)} mm)', '--plane')


def _qualification(m, path, rng):
    if path:
        try:
            return Qualification.from_json(path)
        except (OSError, ValueError) as exc:
            fail(exc, '--qualification')
    click.echo('qualifying: 10 repeats of the default pose', err=True)
    data = simulate_qualification(m.parameters, noise=m.operator_noise,
                                  imperfections=m.imperfections, rng=rng,
                                  geometry=m.geometry, limits=m.limits,
                                  source=f'simulation {m.source}')
    return estimate(data, geometry=m.geometry)


@click.command('acceptance')
@_MACHINE_OPTION
@click.option('--model', type=click.Path(exists=True, dir_okay=False), default=None,
              help='Parameter set (YAML) the controller uses (default: nominal).')
@click.option('--calibrate', 'poses', type=click.IntRange(0, 200), default=0,
              show_default=True, help='Also calibrate offline with this many D-optimal '
              'poses on both planes and accept again (before / after).')
@click.option('--cycles', type=click.IntRange(2, 1000), default=None,
              help='Cycles per pose (default 30; --quick 5).')
@click.option('--quick', is_flag=True, help='5 cycles per pose.')
@click.option('--qualification', type=click.Path(exists=True, dir_okay=False), default=None,
              help='Qualification JSON (default: qualify the simulated machine first).')
@click.option('--limit', type=FiniteFloatRange(0.0, LIMIT_MAX, min_open=True), default=0.5,
              show_default=True, help='Requirement: attained focus within this, mm.')
@click.option('--seed', type=SEED, default=None,
              help="Seed of the simulated errors (default: the machine's noise_seed).")
@click.option('--out', 'output', type=OutputPath(file_okay=False), default=None,
              help='Write acceptance.md, acceptance.json and acceptance.png here.')
@FORCE_OPTION
def acceptance(machine, model, poses, cycles, quick, qualification, limit, seed, output,
               force):
    """ISO 9283-style acceptance test (AP, RP per pose and plane) on the simulated machine."""
    m = _machine(machine)
    if quick and cycles is not None:
        fail('give --cycles or --quick (5 cycles), not both', '--cycles')
    rng = np.random.default_rng(m.noise_seed if seed is None else seed)
    cycles = cycles or (QUICK_CYCLES if quick else DEFAULT_CYCLES)
    try:
        start = ParameterSet.from_yaml(model) if model else ParameterSet.nominal()
    except (OSError, ValueError) as exc:
        fail(exc, '--model')
    q = _qualification(m, qualification, rng)
    planes = (m.geometry.measuring_plane, m.geometry.highest_plane)

    def accept(params):
        return simulate_acceptance(m.parameters, params, q, m.operator_noise,
                                   m.imperfections, cycles=cycles, planes=planes,
                                   limit=limit, rng=rng, geometry=m.geometry).to_dict()

    label = f'model {model}' if model else 'nominal model (before calibration)'
    tests = {label: accept(start)}
    out = {'machine': m.source, 'qualification': q.to_dict(), 'cycles': cycles}
    if poses:
        click.echo(f'calibrating offline: {poses} D-optimal poses on {planes} mm', err=True)
        design = optimal_design(poses, planes, 'doptimal', z_weight=q.z_weight,
                                geometry=m.geometry, limits=m.limits)
        records = simulate_campaign(m.parameters, design, m.operator_noise, rng,
                                    m.geometry, m.limits,
                                    imperfections=m.imperfections).measurements
        try:
            result = identify(records, identification_options(q, predict_accuracy=False,
                                                              initial=start),
                              geometry=m.geometry, limits=m.limits)
        except CalibrationDataError as exc:
            fail(f'{poses} poses cannot calibrate: {exc}', '--calibrate')
        adequacy = check_adequacy(records, result.parameters, result.rank, q,
                                  geometry=m.geometry)
        out['calibration'] = {'status': result.status, 'rank': result.rank,
                              'records': len(records), 'adequacy': adequacy.to_dict()}
        tests['after calibration'] = accept(result.parameters)
    out['tests'] = {k: {'verdict': v['verdict'], 'planes': v['planes']}
                    for k, v in tests.items()}
    if output:
        from rps_calib.io.quality_report import write_acceptance_report
        notes = [f'machine: {m.source}', f'qualification {q.id}: alignment σ '
                 f'{q.alignment_noise:.3f} mm, probe σ {q.probe_repeatability:.4f} mm, '
                 f'{q.repeats} repeats ({q.source})']
        if 'calibration' in out:
            notes.append(f'calibration: {poses} D-optimal poses, rank '
                         f'{out["calibration"]["rank"]}; adequacy: '
                         f'{out["calibration"]["adequacy"]["message"]}')
        with staged_dir(output) as tmp:
            if poses:
                result.parameters.to_yaml(Path(tmp.path) / 'calibrated.yaml')
            out['report'] = tmp.moved(write_acceptance_report(tests, tmp.path, notes))
    echo_json(out)


COMMANDS = [qualify, acceptance]
