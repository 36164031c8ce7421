"""``rps-calib fk`` and ``rps-calib ik``: forward and hybrid inverse kinematics.

One pose from the arguments prints one JSON object; many rows from a CSV file
(``--input FILE``, ``-`` for standard input) print CSV (default) or JSON lines.
Everything is in millimetres and degrees, base frame. The machine is nominal
unless ``--params`` names a parameter YAML file (mm, deg).

Exit status: 0 when the result was computed (every row carries its own
``status``), except that a single pose that is not OK exits with 1; bad
input (unreadable files, non-numbers, NaN) exits with 2 and names the field.
"""
import csv
import json
import math
import sys

import click
import numpy as np

from rps_calib.calibration.campaign.measurements import read_csv_rows
from rps_calib.cli.common import FORCE_OPTION, OutputPath, staged_file
from rps_calib.model.geometry import MachineLimits
from rps_calib.model.kinematics import axis_from_tilt_azimuth, forward, inverse, status_name
from rps_calib.model.parameters import ParameterSet

_LEG_COLUMNS = ('s1', 's2', 's3')


def _load_params(path):
    if path is None:
        return ParameterSet.nominal()
    try:
        return ParameterSet.from_yaml(path)
    except (OSError, ValueError) as exc:
        raise click.BadParameter(str(exc), param_hint='--params') from None


def _read_table(stream, name, required, optional=(), alternatives=()):
    """Read CSV rows with a header into ``{column: float array}``.

    ``alternatives`` are groups of columns of which exactly one group must be present
    (in addition to ``required``). Unknown columns are ignored. Raises BadParameter naming
    the line and column of a bad value.
    """
    _, rows = read_csv_rows(stream)
    if not rows:
        raise click.BadParameter('the CSV file is empty', param_hint=name)
    header = rows[0][1]
    groups = [g for g in alternatives if all(c in header for c in g)]
    if alternatives and not groups:
        raise click.BadParameter(
            'the CSV header needs the columns ' + ' or '.join(','.join(g) for g in alternatives),
            param_hint=name)
    missing = [c for c in required if c not in header]
    if missing:
        raise click.BadParameter(f'the CSV header lacks the column(s) {", ".join(missing)} '
                                 f'(header: {",".join(header)})', param_hint=name)
    wanted = list(required) + [c for c in optional if c in header]
    wanted += list(groups[0]) if groups else []
    index = {c: header.index(c) for c in wanted}
    columns = {c: [] for c in wanted}
    for line, row in rows[1:]:
        for c, i in index.items():
            try:
                value = float(row[i])
            except (IndexError, ValueError):
                cell = row[i] if i < len(row) else ''
                raise click.BadParameter(f'line {line}, column {c}: {cell!r} is not a number',
                                         param_hint=name) from None
            if not math.isfinite(value):
                raise click.BadParameter(f'line {line}, column {c}: {value} is not finite',
                                         param_hint=name) from None
            columns[c].append(value)
    return {c: np.array(v, dtype=float) for c, v in columns.items()}


def _fields(res, extra):
    """Output fields of an FK/IK result: list of (JSON key, CSV columns, array (N, k)).

    Units are in the names (mm, deg); ``extra`` fields follow the focus.
    """
    n = len(res.status)
    k = res.frame[:, 2]
    tilt = np.degrees(np.arccos(np.clip(k[:, 2], -1.0, 1.0)))
    azimuth = np.degrees(np.mod(np.arctan2(k[:, 1], k[:, 0]), 2.0 * np.pi))
    fields = [('legs_mm', ['s1_mm', 's2_mm', 's3_mm'], res.legs),
              ('focus_mm', ['focus_x_mm', 'focus_y_mm', 'focus_z_mm'], res.focus)]
    fields += extra
    fields += [('axis', ['axis_x', 'axis_y', 'axis_z'], k),
               ('tilt_deg', ['tilt_deg'], tilt[:, None]),
               ('azimuth_deg', ['azimuth_deg'], azimuth[:, None]),
               ('centre_mm', ['centre_x_mm', 'centre_y_mm', 'centre_z_mm'], res.centre),
               ('vertices_mm', [f'a{i}_{q}_mm' for i in (1, 2, 3) for q in 'xyz'],
                res.vertices.reshape(n, 9)),
               ('leg_angles_deg', ['psi1_deg', 'psi2_deg', 'psi3_deg'],
                np.degrees(res.leg_angles))]
    return fields


def _json_value(key, row):
    """JSON value of one field of one row: NaN becomes null, vertices nest 3 x 3."""
    values = [x if math.isfinite(x) else None for x in row]
    if key == 'vertices_mm':
        return [values[0:3], values[3:6], values[6:9]]
    return values[0] if len(values) == 1 else values


def _emit(res, extra, fmt, output, single):
    """Write an FK/IK result as one JSON object, JSON lines or CSV (units in the names)."""
    if not output:
        _write(sys.stdout, res, extra, fmt, single)
        return
    with staged_file(output) as tmp:
        with open(tmp, 'w', encoding='utf-8', newline='') as stream:
            _write(stream, res, extra, fmt, single)


def _write(stream, res, extra, fmt, single):
    fields = _fields(res, extra)
    names = [status_name(code) for code in res.status]
    if fmt in ('json', 'jsonl'):
        rows = [arr.tolist() for _, _, arr in fields]
        for r in range(len(names)):
            rec = {key: _json_value(key, rows[f][r]) for f, (key, _, _) in enumerate(fields)}
            rec.update(status=names[r], status_code=int(res.status[r]),
                       message=res.messages[r])
            indent = 2 if (fmt == 'json' and single) else None
            stream.write(json.dumps(rec, indent=indent) + '\n')
    else:
        writer = csv.writer(stream, lineterminator='\n')
        writer.writerow([c for _, cols, _ in fields for c in cols]
                        + ['status', 'status_code', 'message'])
        table = np.hstack([arr for _, _, arr in fields])
        for r, row in enumerate(table.tolist()):
            cells = [repr(x) if math.isfinite(x) else '' for x in row]
            writer.writerow(cells + [names[r], int(res.status[r]), res.messages[r]])


def _finish(res, single):
    """Report rows that are not OK on stderr; exit 1 if the only row is not OK."""
    bad = np.flatnonzero(~res.ok)
    if single and bad.size:
        click.echo(f'not OK ({status_name(res.status[0])}): {res.messages[0]}', err=True)
        sys.exit(1)
    if bad.size:
        click.echo(f'{bad.size} of {len(res.ok)} rows are not OK (see "status")', err=True)


_params_option = click.option(
    '--params', 'params_path', type=click.Path(dir_okay=False), default=None,
    help='Parameter set YAML (mm, deg); default: the nominal machine.')
_input_option = click.option(
    '--input', 'input_file', type=click.File('r'), default=None,
    help='CSV file with many rows ("-": standard input); see the columns above.')
_format_option = click.option(
    '--format', 'fmt', type=click.Choice(['json', 'jsonl', 'csv']), default=None,
    help='Output format: json (default for one pose), csv (default for many rows), jsonl.')
_output_option = click.option(
    '-o', '--output', type=OutputPath(dir_okay=False), default=None,
    help='Write to this file instead of standard output.')


@click.command('fk')
@click.argument('legs', nargs=-1, type=float)
@_params_option
@_input_option
@_format_option
@_output_option
@FORCE_OPTION
def fk(legs, params_path, input_file, fmt, output, force):
    """Forward kinematics: leg inputs S1 S2 S3 (mm) -> focus, axis, vertices (mm, deg).

    Many rows: --input with a header naming the columns s1,s2,s3 (other columns are
    ignored). Rows outside the default stroke (730-1040 mm) or beyond the tilt limit
    are computed and flagged in "status".
    """
    params = _load_params(params_path)
    if (input_file is None) == (not legs):
        raise click.UsageError('give either three leg inputs S1 S2 S3 or --input FILE')
    if legs:
        if len(legs) != 3:
            raise click.BadParameter(f'expected 3 leg inputs, got {len(legs)}',
                                     param_hint='S1 S2 S3')
        s = np.array([legs])
    else:
        table = _read_table(input_file, '--input', _LEG_COLUMNS)
        s = np.stack([table[c] for c in _LEG_COLUMNS], axis=1)
    try:
        res = forward(params, s, limits=MachineLimits())
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint='S1 S2 S3') from None
    single = bool(legs)
    _emit(res, [], fmt or ('json' if single else 'csv'), output, single)
    _finish(res, single)


@click.command('ik')
@click.option('--height', type=float, default=None, help='Focus height z*, mm.')
@click.option('--tilt', type=float, default=None, help='Tilt of the focus axis from z, deg.')
@click.option('--azimuth', type=float, default=None,
              help='Azimuth of the focus axis around z from x, deg.')
@click.option('--target', type=(float, float), default=None, metavar='X Y',
              help='Target x y, mm, base frame (default 0 0: the table origin).')
@_params_option
@_input_option
@_format_option
@_output_option
@FORCE_OPTION
def ik(height, tilt, azimuth, target, params_path, input_file, fmt, output, force):
    """Hybrid inverse kinematics: focus height and axis -> leg inputs and table offset.

    The table offset is focus_xy - target_xy (mm). Many rows: --input with a header
    naming height and either tilt,azimuth (deg) or axis_x,axis_y,axis_z (a unit
    vector), and optionally target_x,target_y (mm).
    """
    params = _load_params(params_path)
    single = input_file is None
    if single:
        missing = [n for n, v in (('--height', height), ('--tilt', tilt),
                                  ('--azimuth', azimuth)) if v is None]
        if missing:
            raise click.UsageError(f'missing {", ".join(missing)} (or give --input FILE)')
        z = np.array([height])
        k = axis_from_tilt_azimuth(np.radians([tilt]), np.radians([azimuth]))
        xy = None if target is None else np.array([target])
    else:
        if any(v is not None for v in (height, tilt, azimuth, target)):
            raise click.UsageError('--input excludes --height, --tilt, --azimuth and --target')
        table = _read_table(input_file, '--input', ('height',), ('target_x', 'target_y'),
                            (('tilt', 'azimuth'), ('axis_x', 'axis_y', 'axis_z')))
        z = table['height']
        if 'tilt' in table:
            k = axis_from_tilt_azimuth(np.radians(table['tilt']), np.radians(table['azimuth']))
        else:
            k = np.stack([table['axis_x'], table['axis_y'], table['axis_z']], axis=1)
        xy = None
        if 'target_x' in table or 'target_y' in table:
            zeros = np.zeros_like(z)
            xy = np.stack([table.get('target_x', zeros), table.get('target_y', zeros)], axis=1)
    try:
        res = inverse(params, z, k, target_xy=xy)
    except ValueError as exc:
        hint = '--tilt/--azimuth/--height' if single else '--input'
        raise click.BadParameter(str(exc), param_hint=hint) from None
    target = np.zeros((len(res.ok), 2)) if xy is None else np.broadcast_to(xy, (len(res.ok), 2))
    extra = [('table_offset_mm', ['table_offset_x_mm', 'table_offset_y_mm'], res.table_offset),
             ('target_mm', ['target_x_mm', 'target_y_mm', 'target_z_mm'],
              np.column_stack([target, np.broadcast_to(z, len(res.ok))]))]
    _emit(res, extra, fmt or ('json' if single else 'csv'), output, single)
    _finish(res, single)


COMMANDS = [fk, ik]
