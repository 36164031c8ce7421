"""``rps-calib qualify|acceptance``: qualify the measuring noise, accept a calibration.

Both run offline on the simulated machine of a machine file (its true parameters,
operator noise and imperfections). Every command prints one JSON document on standard
output (mm, degrees) and progress on standard error.
"""
import json
from pathlib import Path

import click
import numpy as np

from rps_calib.io.machine_file import load_machine_file

#: Default simulated machine, relative to the checkout.
DEFAULT_MACHINE = Path('config') / 'machine_demo.yaml'


def _echo(data):
    click.echo(json.dumps(data, indent=2))


def _machine(path):
    try:
        return load_machine_file(path or DEFAULT_MACHINE)
    except (OSError, ValueError) as exc:
        raise click.ClickException(str(exc)) from None


_MACHINE_OPTION = click.option(
    '--machine', type=click.Path(exists=True, dir_okay=False), default=None,
    help='Machine file of the simulated machine (default: config/machine_demo.yaml).')


@click.command('qualify')
@_MACHINE_OPTION
@click.option('--repeats', default=10, show_default=True, type=click.IntRange(4, 1000),
              help='Repeats of the pose (approach directions alternate).')
@click.option('--plane', default=1015.0, show_default=True, help='Plane height, mm.')
@click.option('--tilt', default=10.0, show_default=True, type=click.FloatRange(0.0, 20.0),
              help='Tilt of the pose, deg.')
@click.option('--azimuth', default=30.0, show_default=True, help='Azimuth of the pose, deg.')
@click.option('--confidence', default=0.95, show_default=True,
              type=click.FloatRange(0.5, 0.999), help='Level of the confidence intervals.')
@click.option('--seed', type=int, default=None,
              help="Seed of the simulated errors (default: the machine's noise_seed).")
@click.option('--out', 'output', type=click.Path(dir_okay=False), default=None,
              help='Write the qualification (JSON) here, for calibrate --qualification.')
def qualify(machine, repeats, plane, tilt, azimuth, confidence, seed, output):
    """Qualify the measuring noise: repeat one pose and estimate it with intervals."""
    from rps_calib.calibration.qualification import qualify as estimate
    from rps_calib.calibration.qualification import simulate_qualification
    m = _machine(machine)
    seed = m.noise_seed if seed is None else seed
    try:
        data = simulate_qualification(
            m.parameters, (plane, tilt, azimuth), repeats, m.operator_noise,
            m.imperfections, np.random.default_rng(seed), geometry=m.geometry,
            limits=m.limits, source=f'simulation {m.source} seed {seed}')
        result = estimate(data, confidence, geometry=m.geometry)
    except ValueError as exc:
        raise click.ClickException(str(exc)) from None
    out = {'qualification': result.to_dict(),
           'records': {'directions': data.directions.tolist(), 'legs': data.legs.tolist(),
                       'table_xy': data.table_xy.tolist()}}
    if output:
        with open(output, 'w', encoding='utf-8') as stream:
            json.dump(out, stream, indent=2)
        out['out'] = output
    _echo(out)


COMMANDS = [qualify]
