"""Measurement sets and pose designs: record arrays and their CSV files.

A *measurement set* holds the rows of the paper's calibration procedure
(``docs/model.md``, "The calibration procedure"). Each row is one record::

    plane_z,kind,s1,s2,s3,x,y

- ``plane_z`` (mm): nominal height of the measuring plane the probe touches.
- ``kind``: ``home`` (equal legs, probe on that plane; the touch point is the
  table origin for that plane, so ``x = y = 0``) or ``pose``.
- ``s1 s2 s3`` (mm): the leg inputs.
- ``x y`` (mm): the table offset that brings the mark under the probe ball.

Every ``pose`` row belongs to the last ``home`` row *above it* with the same
``plane_z``. Lines starting with ``#`` are comments (free metadata, kept in
:attr:`MeasurementSet.comments`); blank lines are ignored.

A *pose design* lists the poses to measure::

    plane_z,tilt_deg,azimuth_deg

with the focus-axis tilt from z and its azimuth about z, in degrees.

In memory everything is in millimetres and radians; files use millimetres
and degrees.
"""
from dataclasses import dataclass, field
import csv
import math
import os

import numpy as np

from rps_calib.model.bounds import ANGLE_MAX, check_magnitude, LENGTH_MAX

HOME = 'home'
POSE = 'pose'
KINDS = (HOME, POSE)

#: Header of a measurement-set CSV file.
MEASUREMENT_HEADER = ('plane_z', 'kind', 's1', 's2', 's3', 'x', 'y')
#: Header of a pose-design CSV file.
DESIGN_HEADER = ('plane_z', 'tilt_deg', 'azimuth_deg')

#: Largest spread (max - min, mm) of the three leg inputs of a ``home`` row.
HOME_LEG_TOLERANCE = 0.01
#: Largest |x|, |y| (mm) of a ``home`` row (its touch point is the origin).
HOME_TABLE_TOLERANCE = 1e-6


def _as_float_array(value, name, shape_tail):
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{name}: not numeric ({exc})') from None
    if array.ndim != 1 + len(shape_tail) or array.shape[1:] != shape_tail:
        expected = '(N, ' + ', '.join(map(str, shape_tail)) + ')' if shape_tail else '(N,)'
        raise ValueError(f'{name}: shape {array.shape}, expected {expected}')
    return array


def _frozen(array):
    array.setflags(write=False)
    return array


def _first_bad_row(mask):
    return int(np.flatnonzero(mask)[0])


@dataclass(frozen=True, eq=False)
class MeasurementSet:
    """Validated calibration records (immutable arrays, mm).

    Build one with :meth:`from_arrays` (ROS nodes, bag reader) or
    :meth:`from_csv`; the constructor takes the same fields and validates them.

    Attributes
    ----------
    plane_z : ndarray, shape (N,)
        Nominal measuring-plane height of each record, mm (base frame z).
    kind : ndarray of str, shape (N,)
        ``'home'`` or ``'pose'``.
    legs : ndarray, shape (N, 3)
        Leg inputs s1, s2, s3, mm.
    table_xy : ndarray, shape (N, 2)
        Table offset (x, y) from that plane's origin, mm, table axes parallel
        to the base x and y axes.
    labels : tuple of str, length N
        Stable human-readable name of each record (``'line 7'`` for a CSV
        row, ``'record 3'`` by default); the record *index* is its position.
    comments : tuple of str
        Free metadata (the text of the ``#`` lines, without the ``#``).

    Raises
    ------
    ValueError
        Naming the record and field: non-finite values, unknown kind, a home
        row with unequal legs or a non-zero table offset, a pose row with no
        home row of its plane above it.
    """

    plane_z: np.ndarray
    kind: np.ndarray
    legs: np.ndarray
    table_xy: np.ndarray
    labels: tuple = None
    comments: tuple = ()
    home_index: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        for name in ('plane_z', 'legs', 'table_xy'):
            check_magnitude(name, getattr(self, name), LENGTH_MAX, 'mm')
        plane_z = _as_float_array(self.plane_z, 'plane_z', ())
        n = plane_z.shape[0]
        legs = _as_float_array(self.legs, 'legs', (3,))
        table_xy = _as_float_array(self.table_xy, 'table_xy', (2,))
        kind = np.array([str(k).strip().lower() for k in np.atleast_1d(self.kind)])
        for name, array in (('legs', legs), ('table_xy', table_xy), ('kind', kind)):
            if array.shape[0] != n:
                raise ValueError(f'{name}: {array.shape[0]} rows, plane_z has {n}')
        labels = (tuple(f'record {i}' for i in range(n)) if self.labels is None
                  else tuple(str(label) for label in self.labels))
        if len(labels) != n:
            raise ValueError(f'labels: {len(labels)} labels for {n} records')
        object.__setattr__(self, 'labels', labels)
        object.__setattr__(self, 'comments', tuple(str(c) for c in self.comments))

        def where(i):
            return f'{labels[i]} (record {i})' if labels[i] != f'record {i}' else labels[i]

        bad_kind = ~np.isin(kind, KINDS)
        if bad_kind.any():
            i = _first_bad_row(bad_kind)
            raise ValueError(f'{where(i)}: kind {str(kind[i])!r} is not one of {KINDS}')
        kind = kind.astype('<U4')
        for name, array in (('plane_z', plane_z[:, None]), ('s1 s2 s3', legs),
                            ('x y', table_xy)):
            bad = ~np.isfinite(array).all(axis=1)
            if bad.any():
                i = _first_bad_row(bad)
                raise ValueError(f'{where(i)}: {name} = {array[i].tolist()} is not finite')
        bad = plane_z <= 0.0
        if bad.any():
            i = _first_bad_row(bad)
            raise ValueError(f'{where(i)}: plane_z = {plane_z[i]} mm must be > 0')
        is_home = kind == HOME
        spread = np.ptp(legs, axis=1)
        bad = is_home & (spread > HOME_LEG_TOLERANCE)
        if bad.any():
            i = _first_bad_row(bad)
            raise ValueError(f'{where(i)}: home row legs {legs[i].tolist()} differ by '
                             f'{spread[i]:.4g} mm (limit {HOME_LEG_TOLERANCE} mm)')
        bad = is_home & (np.abs(table_xy).max(axis=1) > HOME_TABLE_TOLERANCE)
        if bad.any():
            i = _first_bad_row(bad)
            raise ValueError(f'{where(i)}: home row x y = {table_xy[i].tolist()} mm, '
                             'must be 0 0 (the home touch point is the table origin)')
        home_index = np.empty(n, dtype=np.intp)
        last_home = {}
        for i in range(n):
            if is_home[i]:
                last_home[plane_z[i]] = i
            elif plane_z[i] not in last_home:
                raise ValueError(f'{where(i)}: pose row on plane_z = {plane_z[i]} mm has no '
                                 'home row of that plane above it')
            home_index[i] = last_home[plane_z[i]]
        for name, array in (('plane_z', plane_z), ('legs', legs), ('table_xy', table_xy),
                            ('kind', kind), ('home_index', home_index)):
            object.__setattr__(self, name, _frozen(array))

    @classmethod
    def from_arrays(cls, plane_z, kind, legs, table_xy, labels=None, comments=()):
        """Build a validated set from array-likes (mm); see the class docstring."""
        return cls(plane_z=plane_z, kind=kind, legs=legs, table_xy=table_xy,
                   labels=labels, comments=tuple(comments))

    @classmethod
    def from_csv(cls, path):
        """Read a measurement-set CSV file (header ``plane_z,kind,s1,s2,s3,x,y``).

        Record labels are ``'line K'`` with K the 1-based line number in the
        file, so an error or a rejected record points at the line to look at.

        Raises
        ------
        ValueError
            On a wrong header, a malformed line (naming the line and field) or
            any of the checks of the class.
        """
        comments, rows = _read_csv(path, MEASUREMENT_HEADER)
        plane_z, kind, legs, table_xy, labels = [], [], [], [], []
        for lineno, cells in rows:
            numbers = {}
            for name, cell in zip(MEASUREMENT_HEADER, cells):
                if name != 'kind':
                    numbers[name] = _parse_float(cell, name, path, lineno)
            plane_z.append(numbers['plane_z'])
            kind.append(cells[1].strip())
            legs.append([numbers['s1'], numbers['s2'], numbers['s3']])
            table_xy.append([numbers['x'], numbers['y']])
            labels.append(f'line {lineno}')
        if not rows:
            raise ValueError(f'{path}: no records')
        return cls(plane_z=plane_z, kind=kind, legs=np.reshape(legs, (-1, 3)),
                   table_xy=np.reshape(table_xy, (-1, 2)), labels=labels,
                   comments=tuple(comments))

    def to_csv(self, path):
        """Write the set as CSV (mm), comments first as ``#`` lines.

        Floats are written with ``repr`` so that :meth:`from_csv` reads back
        exactly the same numbers.
        """
        lines = [f'# {c}' if c else '#' for c in self.comments]
        lines.append(','.join(MEASUREMENT_HEADER))
        for z, k, s, xy in zip(self.plane_z, self.kind, self.legs, self.table_xy):
            values = [repr(float(z)), str(k)] + [repr(float(v)) for v in (*s, *xy)]
            lines.append(','.join(values))
        _write_text(path, lines)

    def __len__(self):
        return self.plane_z.shape[0]

    @property
    def is_home(self):
        """Boolean mask (N,) of ``home`` rows."""
        return self.kind == HOME

    @property
    def is_pose(self):
        """Boolean mask (N,) of ``pose`` rows."""
        return self.kind == POSE

    @property
    def n_poses(self):
        """Number of ``pose`` rows."""
        return int(np.count_nonzero(self.is_pose))

    @property
    def n_homes(self):
        """Number of ``home`` rows."""
        return int(np.count_nonzero(self.is_home))

    @property
    def planes(self):
        """Sorted distinct plane heights, mm."""
        return tuple(float(z) for z in np.unique(self.plane_z))

    def select(self, keep):
        """Return the records selected by ``keep`` (bool mask or indices), labels kept.

        Raises
        ------
        ValueError
            If the selection leaves a pose row without its home row.
        """
        index = np.arange(len(self))[np.asarray(keep)]
        return MeasurementSet(plane_z=self.plane_z[index], kind=self.kind[index],
                              legs=self.legs[index], table_xy=self.table_xy[index],
                              labels=[self.labels[i] for i in index], comments=self.comments)

    def record(self, index):
        """One record as a JSON-able dict (mm): index, label, plane_z, kind, legs, x, y."""
        i = int(index)
        return {'index': i, 'label': self.labels[i], 'plane_z': float(self.plane_z[i]),
                'kind': str(self.kind[i]), 'legs': [float(v) for v in self.legs[i]],
                'x': float(self.table_xy[i, 0]), 'y': float(self.table_xy[i, 1])}


@dataclass(frozen=True, eq=False)
class PoseDesign:
    """Poses to measure: plane height, focus-axis tilt and azimuth.

    Attributes
    ----------
    plane_z : ndarray, shape (N,)
        Nominal plane height the probe touches, mm.
    tilt : ndarray, shape (N,)
        Tilt of the focus axis from base z, rad, in [0, 90°).
    azimuth : ndarray, shape (N,)
        Azimuth of the focus axis about base z from base x, rad.
    comments : tuple of str
        Free metadata written as ``#`` lines.
    """

    plane_z: np.ndarray
    tilt: np.ndarray
    azimuth: np.ndarray
    comments: tuple = ()

    def __post_init__(self):
        check_magnitude('plane_z', self.plane_z, LENGTH_MAX, 'mm')
        check_magnitude('tilt', self.tilt, ANGLE_MAX, 'rad')
        check_magnitude('azimuth', self.azimuth, ANGLE_MAX, 'rad')
        arrays = {name: _as_float_array(getattr(self, name), name, ())
                  for name in ('plane_z', 'tilt', 'azimuth')}
        n = arrays['plane_z'].shape[0]
        for name, array in arrays.items():
            if array.shape[0] != n:
                raise ValueError(f'{name}: {array.shape[0]} poses, plane_z has {n}')
            bad = ~np.isfinite(array)
            if bad.any():
                i = _first_bad_row(bad)
                raise ValueError(f'pose {i}: {name} = {array[i]} is not finite')
        bad = (arrays['tilt'] < 0.0) | (arrays['tilt'] >= math.pi / 2)
        if bad.any():
            i = _first_bad_row(bad)
            raise ValueError(f'pose {i}: tilt = {math.degrees(arrays["tilt"][i]):.6g} deg '
                             'is outside [0, 90) deg')
        bad = arrays['plane_z'] <= 0.0
        if bad.any():
            i = _first_bad_row(bad)
            raise ValueError(f'pose {i}: plane_z = {arrays["plane_z"][i]} mm must be > 0')
        for name, array in arrays.items():
            object.__setattr__(self, name, _frozen(array))
        object.__setattr__(self, 'comments', tuple(str(c) for c in self.comments))

    @classmethod
    def from_degrees(cls, plane_z, tilt_deg, azimuth_deg, comments=()):
        """Build a design from plane heights (mm) and angles in degrees."""
        return cls(plane_z=np.asarray(plane_z, dtype=float),
                   tilt=np.radians(np.asarray(tilt_deg, dtype=float)),
                   azimuth=np.radians(np.asarray(azimuth_deg, dtype=float)),
                   comments=tuple(comments))

    @classmethod
    def from_csv(cls, path):
        """Read a pose-design CSV (header ``plane_z,tilt_deg,azimuth_deg``)."""
        comments, rows = _read_csv(path, DESIGN_HEADER)
        if not rows:
            raise ValueError(f'{path}: no poses')
        values = np.array([[_parse_float(cell, name, path, lineno)
                            for name, cell in zip(DESIGN_HEADER, cells)]
                           for lineno, cells in rows])
        return cls.from_degrees(values[:, 0], values[:, 1], values[:, 2], comments=comments)

    def to_csv(self, path):
        """Write the design as CSV (mm, degrees), comments first."""
        lines = [f'# {c}' if c else '#' for c in self.comments]
        lines.append(','.join(DESIGN_HEADER))
        for z, t, a in zip(self.plane_z, self.tilt_deg, self.azimuth_deg):
            lines.append(','.join(repr(float(v)) for v in (z, t, a)))
        _write_text(path, lines)

    def __len__(self):
        return self.plane_z.shape[0]

    @property
    def tilt_deg(self):
        """Tilt in degrees, shape (N,)."""
        return np.degrees(self.tilt)

    @property
    def azimuth_deg(self):
        """Azimuth in degrees, shape (N,)."""
        return np.degrees(self.azimuth)

    @property
    def planes(self):
        """Distinct plane heights in order of first appearance, mm."""
        return tuple(float(z) for z in dict.fromkeys(self.plane_z.tolist()))

    @property
    def axes(self):
        """Unit focus axes k* = (sinθ cosφ, sinθ sinφ, cosθ), shape (N, 3), base frame."""
        return np.stack([np.sin(self.tilt) * np.cos(self.azimuth),
                         np.sin(self.tilt) * np.sin(self.azimuth),
                         np.cos(self.tilt)], axis=-1)


def _parse_float(cell, name, path, lineno):
    try:
        return float(cell)
    except ValueError:
        raise ValueError(f'{path}:{lineno}: {name} = {cell.strip()!r} is not a number') from None


def read_csv_rows(lines):
    """Split CSV text into comments and rows; the one CSV reader of the package.

    Blank lines are skipped, lines starting with ``#`` are comments, cells are
    stripped. Line numbers count every line of the input from 1, so an error
    points at the line to look at.

    Parameters
    ----------
    lines : iterable of str
        The text, line by line (an open file, a stream).

    Returns
    -------
    comments : list of str
        Comment lines without the ``#``.
    rows : list of (int, list of str)
        Line number and cells of every other line, the header first.
    """
    comments, rows = [], []
    for lineno, line in enumerate(lines, start=1):
        text = line.strip()
        if not text:
            continue
        if text.startswith('#'):
            comments.append(text[1:].strip())
            continue
        rows.append((lineno, [cell.strip() for cell in next(csv.reader([text]))]))
    return comments, rows


def _read_csv(path, header):
    """Return (comments, [(lineno, cells)]) of a CSV file with exactly the given header."""
    with open(path, encoding='utf-8') as stream:
        comments, rows = read_csv_rows(stream)
    if not rows:
        raise ValueError(f'{path}: no header line {",".join(header)!r}')
    (lineno, found), rows = rows[0], rows[1:]
    if tuple(found) != header:
        raise ValueError(f'{path}:{lineno}: header {",".join(found)!r}, expected '
                         f'{",".join(header)!r}')
    for lineno, cells in rows:
        if len(cells) != len(header):
            raise ValueError(f'{path}:{lineno}: {len(cells)} fields, expected '
                             f'{len(header)} ({",".join(header)})')
    return comments, rows


def _write_text(path, lines):
    directory = os.path.dirname(os.fspath(path))
    if directory:
        os.makedirs(directory, exist_ok=True)
    with open(path, 'w', encoding='utf-8') as stream:
        stream.write('\n'.join(lines) + '\n')
