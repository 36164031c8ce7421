"""The 21 kinematic error parameters of a 3-RPS machine (docs/model.md).

A :class:`ParameterSet` holds one machine's deviations from the nominal
:class:`~rps_calib.model.geometry.Geometry`. Internally, and in every vector handed
to an optimiser, the values are in *vector units*: millimetres, and radians
for the revolute-axis angles ``a1 a2 a3``. Files, dictionaries and the
command line use millimetres and degrees.

Vector order (stable; :data:`PARAM_NAMES`)::

    0-8    d1x d1y d1z d2x d2y d2z d3x d3y d3z   revolute joint offsets A_i, mm
    9-11   dr12 dr23 dr31                        platform side deviations, mm
    12-14  dl1 dl2 dl3                           leg length offsets, mm
    15-17  a1 a2 a3                              revolute axis angle errors, rad
    18-20  xf yf zf                              focus offset in the platform frame, mm

Examples
--------
>>> p = ParameterSet.from_dict({'d1x': 0.5, 'a1': 0.03})
>>> p['a1']            # degrees at the boundary
0.03
>>> float(p.vector[15])  # radians in the vector
0.0005235987755982988
"""
import math
import numbers
import re

import numpy as np
import yaml

from rps_calib.model import bounds
from rps_calib.model.bounds import BoundsError, clip_text, fmt

#: The 21 parameter names in vector order.
PARAM_NAMES = (
    'd1x', 'd1y', 'd1z', 'd2x', 'd2y', 'd2z', 'd3x', 'd3y', 'd3z',
    'dr12', 'dr23', 'dr31',
    'dl1', 'dl2', 'dl3',
    'a1', 'a2', 'a3',
    'xf', 'yf', 'zf',
)

#: Parameters given in degrees in files and on the command line (radians in vectors).
ANGLE_PARAMS = ('a1', 'a2', 'a3')

#: ``{name: index}`` into the parameter vector.
PARAM_INDEX = {name: i for i, name in enumerate(PARAM_NAMES)}

#: Unit of each parameter in files (the vector unit is rad for the angles).
PARAM_UNITS = {name: ('deg' if name in ANGLE_PARAMS else 'mm') for name in PARAM_NAMES}

_ANGLE_MASK = np.array([name in ANGLE_PARAMS for name in PARAM_NAMES])

#: Half-widths of docs/model.md's tolerance bands, vector units (mm, rad), in vector order.
TOLERANCES = np.array(
    [2.0, 2.0, 0.5] * 3 + [1.0] * 3 + [1.0] * 3 + [math.radians(0.05)] * 3 + [5.0] * 3)
TOLERANCES.setflags(write=False)


def _number(key, value):
    """Return ``value`` as a finite float or raise ValueError naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f'parameter {clip_text(repr(key), 40)}: expected a number, got '
                         f'{clip_text(repr(value), 60)}')
    try:
        value = float(value)
    except OverflowError:
        raise BoundsError(f'parameter {key!r}: {fmt(value)} is too large for a float') from None
    if not math.isfinite(value):
        raise ValueError(f'parameter {key!r}: expected a finite number, got {value!r}')
    return value


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader that also reads ``1e-3`` and ``2E5`` as numbers (YAML 1.2).

    PyYAML follows YAML 1.1, where a float needs a dot (``1.0e-3``): ``1e-3`` was read as
    the text '1e-3' and refused as "expected a number".
    """


_Loader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$'),
    list('-+0123456789'))


def load_yaml(stream):
    """Parse one YAML document like ``yaml.safe_load``, reading ``1e-3`` as a number.

    Raises
    ------
    yaml.YAMLError
        For text that is not YAML.
    """
    return yaml.load(stream, Loader=_Loader)  # noqa: S506 (a SafeLoader subclass)


class ParameterSet:
    """One machine's 21 error parameters (immutable).

    Parameters
    ----------
    values : array_like, shape (21,)
        Values in vector units (mm; rad for ``a1 a2 a3``), in :data:`PARAM_NAMES` order.
        Prefer the class methods; this constructor validates shape, finiteness and the
        physical bounds (:mod:`rps_calib.model.bounds`, BoundsError).

    Attributes
    ----------
    values : numpy.ndarray, shape (21,)
        Read-only view of the values in vector units.
    """

    __slots__ = ('_values',)

    def __init__(self, values):
        try:
            arr = np.array(values, dtype=float)
        except OverflowError:
            raise BoundsError('parameter vector: a value is too large for a float') from None
        except (TypeError, ValueError):
            raise ValueError(f'parameter vector: expected {len(PARAM_NAMES)} numbers, got '
                             f'{clip_text(repr(values), 60)}') from None
        if arr.shape != (len(PARAM_NAMES),):
            raise ValueError(
                f'parameter vector: expected shape ({len(PARAM_NAMES)},), got {arr.shape}')
        bad = ~np.isfinite(arr)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f'parameter {PARAM_NAMES[i]!r}: expected a finite number, got {arr[i]!r}')
        check_parameter_vector(arr)
        arr.setflags(write=False)
        object.__setattr__(self, '_values', arr)

    def __setattr__(self, name, value):
        raise AttributeError('ParameterSet is immutable')

    @property
    def values(self):
        """Read-only array (21,) in vector units (mm, rad)."""
        return self._values

    @property
    def vector(self):
        """Writable copy (21,) of the values in vector units (mm, rad)."""
        return self._values.copy()

    # --- construction --------------------------------------------------------------------
    @classmethod
    def nominal(cls):
        """All parameters zero: the machine as designed."""
        return cls(np.zeros(len(PARAM_NAMES)))

    @classmethod
    def from_vector(cls, vector):
        """Build from a (21,) vector in vector units (mm, rad)."""
        return cls(vector)

    @classmethod
    def from_dict(cls, data):
        """Build from ``{name: value}`` in mm and degrees.

        Missing names mean 0. An unknown name, a non-number, NaN or infinity raises
        ValueError naming the key.
        """
        if not isinstance(data, dict):
            raise ValueError(
                f'parameter set: expected a mapping of names to numbers, '
                f'got {type(data).__name__}')
        vec = np.zeros(len(PARAM_NAMES))
        for key, value in data.items():
            if key not in PARAM_INDEX:
                raise ValueError(f'parameter set: unknown key {clip_text(repr(key), 40)} '
                                 f'(known: {", ".join(PARAM_NAMES)})')
            vec[PARAM_INDEX[key]] = _number(key, value)
        vec[_ANGLE_MASK] = np.radians(vec[_ANGLE_MASK])
        return cls(vec)

    @classmethod
    def from_yaml(cls, path):
        """Load a YAML mapping ``{name: value}`` (mm, deg); an empty file is nominal."""
        with open(path, encoding='utf-8') as stream:
            try:
                data = load_yaml(stream)
            except yaml.YAMLError as exc:
                raise ValueError(f'parameter file {path}: not valid YAML: {exc}') from exc
        if data is None:
            data = {}
        try:
            return cls.from_dict(data)
        except ValueError as exc:
            raise ValueError(f'parameter file {path}: {exc}') from exc

    @classmethod
    def random(cls, rng, scale=1.0):
        """Draw every parameter uniformly in ``±scale * TOLERANCES``.

        Parameters
        ----------
        rng : numpy.random.Generator
        scale : float
            Multiplier of the docs/model.md tolerance bands.
        """
        return cls(rng.uniform(-1.0, 1.0, len(PARAM_NAMES)) * TOLERANCES * float(scale))

    # --- export --------------------------------------------------------------------------
    def to_dict(self):
        """Return ``{name: value}`` in mm and degrees, in vector order (plain floats)."""
        return to_file_units(self._values)

    def to_yaml(self, path):
        """Write the parameter set as a YAML mapping (mm, deg) that :meth:`from_yaml` reads."""
        header = ('# rps_calib kinematic error parameters: mm; a1 a2 a3 in degrees\n')
        text = yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=False)
        with open(path, 'w', encoding='utf-8') as stream:
            stream.write(header + text)

    # --- conveniences --------------------------------------------------------------------
    def __getitem__(self, name):
        """Value of ``name`` in file units (mm, deg)."""
        value = float(self._values[PARAM_INDEX[name]])
        return math.degrees(value) if name in ANGLE_PARAMS else value

    def replace(self, **changes):
        """Return a copy with some parameters changed (values in mm, deg)."""
        data = self.to_dict()
        for key in changes:
            if key not in PARAM_INDEX:
                raise ValueError(f'parameter set: unknown key {key!r}')
        data.update(changes)
        return ParameterSet.from_dict(data)

    def __eq__(self, other):
        if not isinstance(other, ParameterSet):
            return NotImplemented
        return bool(np.array_equal(self._values, other._values))

    def __hash__(self):
        return hash(self._values.tobytes())

    def __repr__(self):
        nonzero = {k: round(v, 6) for k, v in self.to_dict().items() if v != 0.0}
        return f'ParameterSet({nonzero})'

    def __reduce__(self):
        return (ParameterSet, (self._values.copy(),))


def check_parameter_vector(values, field='parameter'):
    """Bounds of a (21,) error-parameter vector in vector units (mm, rad a1-a3).

    Only applies when ``values`` has the 21 entries (the shape is checked by the
    callers); the message names the parameter.
    """
    arr = bounds.as_array(field, values)
    if arr is None or arr.shape != (len(PARAM_NAMES),):
        return
    for name, value in zip(PARAM_NAMES, arr.tolist()):
        angle = name in ANGLE_PARAMS
        bound = bounds.PARAM_ANGLE_MAX if angle else bounds.PARAM_LENGTH_MAX
        if math.isfinite(value) and abs(value) > bound:
            unit = 'rad' if angle else 'mm'
            raise BoundsError(f'{field} {name!r} = {fmt(value)} {unit} is outside the bound '
                              f'±{fmt(bound)} {unit}')


def check_params(params):
    """Bounds of the ``params`` argument of the kinematics (ParameterSet, vector or None)."""
    if params is not None and not isinstance(params, ParameterSet):
        check_parameter_vector(params, 'params:')


def to_file_units(vector):
    """``{name: value}`` of a (21,) vector in vector units (mm, rad) in mm and degrees."""
    return {name: math.degrees(value) if name in ANGLE_PARAMS else value
            for name, value in zip(PARAM_NAMES, np.asarray(vector, dtype=float).tolist())}
