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

from rps_calib.geometry import MachineLimits
from rps_calib.kinematics import axis_from_tilt_azimuth, forward, inverse, status_name
from rps_calib.parameters import ParameterSet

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
    reader = csv.reader(line for line in stream if line.strip() and not line.startswith('#'))
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise click.BadParameter('the CSV file is empty', param_hint=name) from None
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
    for line, row in enumerate(reader, start=2):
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


def _num(x):
    """Float for JSON: NaN becomes None (null)."""
    x = float(x)
    return x if math.isfinite(x) else None


def _records(res, extra):
    """Per-row dicts (mm, deg) of an FK or IK result; ``extra(r)`` adds fields."""
    tilt = np.degrees(np.arccos(np.clip(res.frame[:, 2, 2], -1.0, 1.0)))
    azimuth = np.degrees(np.mod(np.arctan2(res.frame[:, 2, 1], res.frame[:, 2, 0]), 2 * np.pi))
    angles = np.degrees(res.leg_angles)
    for r in range(len(res.status)):
        rec = {'legs_mm': [_num(x) for x in res.legs[r]],
               'focus_mm': [_num(x) for x in res.focus[r]]}
        rec.update(extra(r))
        rec.update({
            'axis': [_num(x) for x in res.frame[r, 2]],
            'tilt_deg': _num(tilt[r]), 'azimuth_deg': _num(azimuth[r]),
            'centre_mm': [_num(x) for x in res.centre[r]],
            'vertices_mm': [[_num(x) for x in a] for a in res.vertices[r]],
            'leg_angles_deg': [_num(x) for x in angles[r]],
            'status': status_name(res.status[r]), 'status_code': int(res.status[r]),
            'message': res.messages[r]})
        yield rec


def _flatten(rec):
    """One CSV row (column -> value) from a record."""
    out = {}
    for key, value in rec.items():
        if key == 'vertices_mm':
            for i, a in enumerate(value):
                out.update({f'a{i + 1}_{q}_mm': v for q, v in zip('xyz', a)})
        elif key == 'legs_mm':
            out.update({f's{i + 1}_mm': v for i, v in enumerate(value)})
        elif key == 'leg_angles_deg':
            out.update({f'psi{i + 1}_deg': v for i, v in enumerate(value)})
        elif isinstance(value, list):
            stem, _, unit = key.rpartition('_') if key != 'axis' else ('axis', '', '')
            suffix = f'_{unit}' if unit else ''
            out.update({f'{stem}_{q}{suffix}': v for q, v in zip('xyz', value)})
        else:
            out[key] = value
    return out


def _emit(records, fmt, output, single):
    """Write records as JSON (one object), JSON lines or CSV; return the records."""
    records = list(records)
    stream = open(output, 'w', encoding='utf-8', newline='') if output else sys.stdout
    try:
        if fmt == 'json' and single:
            stream.write(json.dumps(records[0], indent=2) + '\n')
        elif fmt in ('json', 'jsonl'):
            for rec in records:
                stream.write(json.dumps(rec) + '\n')
        else:
            rows = [_flatten(rec) for rec in records]
            writer = csv.DictWriter(stream, fieldnames=list(rows[0]) if rows else ['status'],
                                    lineterminator='\n')
            writer.writeheader()
            for row in rows:
                writer.writerow({k: ('' if v is None else v) for k, v in row.items()})
    finally:
        if output:
            stream.close()
    return records


def _finish(records, single):
    """Report rows that are not OK on stderr; exit 1 if the only row is not OK."""
    bad = [rec for rec in records if rec['status_code']]
    if single and bad:
        click.echo(f'not OK ({bad[0]["status"]}): {bad[0]["message"]}', err=True)
        sys.exit(1)
    if bad:
        click.echo(f'{len(bad)} of {len(records)} rows are not OK (see "status")', err=True)


_params_option = click.option(
    '--params', 'params_path', type=click.Path(dir_okay=False), default=None,
    help='Parameter set YAML (mm, deg); default: the nominal machine.')
_input_option = click.option(
    '--input', 'input_file', type=click.File('r'), default=None,
    help='CSV file with many rows ("-": standard input); see the columns above.')
_format_option = click.option(
    '--format', 'fmt', type=click.Choice(['json', 'jsonl', 'csv']), default=None,
    help='Output format: json for one pose (default), csv (default) or jsonl for many.')
_output_option = click.option(
    '-o', '--output', type=click.Path(dir_okay=False), default=None,
    help='Write to this file instead of standard output.')


@click.command('fk')
@click.argument('legs', nargs=-1, type=float)
@_params_option
@_input_option
@_format_option
@_output_option
def fk(legs, params_path, input_file, fmt, output):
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
    records = _emit(_records(res, lambda r: {}), fmt or ('json' if single else 'csv'), output,
                    single)
    _finish(records, single)


@click.command('ik')
@click.option('--height', type=float, default=None, help='Focus height z*, mm.')
@click.option('--tilt', type=float, default=None, help='Tilt of the focus axis from z, deg.')
@click.option('--azimuth', type=float, default=None,
              help='Azimuth of the focus axis around z from x, deg.')
@click.option('--target', type=(float, float), default=None, metavar='X Y',
              help='Target x y, mm (default 0 0: the table origin).')
@_params_option
@_input_option
@_format_option
@_output_option
def ik(height, tilt, azimuth, target, params_path, input_file, fmt, output):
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
    target_xy = np.zeros((len(z), 2)) if xy is None else xy

    def extra(r):
        return {'table_offset_mm': [_num(x) for x in res.table_offset[r]],
                'target_mm': [_num(target_xy[r, 0]), _num(target_xy[r, 1]), _num(z[r])]}

    records = _emit(_records(res, extra), fmt or ('json' if single else 'csv'), output, single)
    _finish(records, single)


COMMANDS = [fk, ik]
