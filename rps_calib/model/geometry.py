"""Nominal geometry and machine limits of a 3-RPS machine of the HIFU family.

The error parameters (:mod:`rps_calib.model.parameters`) describe how one machine
deviates from its nominal design; :class:`Geometry` is that design and
:class:`MachineLimits` the envelope the machine may move in. Both are frozen
dataclasses so a different machine of the same family is described by
another instance, e.g. ``Geometry(base_radius=210.0)``.

Frames and units: the base frame has its origin at the centre of the base
circle, z up; all lengths are millimetres, angles radians (the ``*_deg``
keys of :meth:`MachineLimits.to_dict` are degrees).

Examples
--------
>>> Geometry().base_radius
200.0
>>> round(math.degrees(MachineLimits().tilt_max), 3)
21.0
"""
import dataclasses
import math

from rps_calib.model.bounds import check_magnitude, LENGTH_MAX

#: Angles (rad) of the three revolute joints A1, A2, A3 around z on the base circle.
BASE_ANGLES = (0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0)

#: Margin (deg) added to the 20 deg working tilt for :attr:`MachineLimits.tilt_max`: a
#: real machine commanded to 20 deg tilts by up to a few tenths of a degree more.
TILT_MARGIN_DEG = 1.0

#: Working tilt of the focus axis from z, deg (docs/model.md).
WORKING_TILT_DEG = 20.0


def _check_finite(owner, name, value, positive=True):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'{owner}.{name} must be a number, got {value!r}')
    unit = 'deg' if name.endswith('_deg') else 'rad' if name == 'tilt_max' else 'mm'
    check_magnitude(f'{owner}.{name}', value, LENGTH_MAX, unit)
    if not math.isfinite(value):
        raise ValueError(f'{owner}.{name} must be finite, got {value!r}')
    if positive and value <= 0.0:
        raise ValueError(f'{owner}.{name} must be > 0, got {value!r}')


def _from_mapping(cls, data, renames=None):
    if not isinstance(data, dict):
        raise ValueError(f'{cls.__name__}: expected a mapping, got {type(data).__name__}')
    renames = renames or {}
    fields = {f.name for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in data.items():
        name, convert = renames.get(key, (key, None))
        if name not in fields:
            known = sorted(fields - set(n for n, _ in renames.values()) | set(renames))
            raise ValueError(f'{cls.__name__}: unknown key {key!r} (known: {", ".join(known)})')
        _check_finite(cls.__name__, key, value, positive=False)
        kwargs[name] = convert(value) if convert else float(value)
    return cls(**kwargs)


@dataclasses.dataclass(frozen=True)
class Geometry:
    """Nominal design of the 3-RPS mechanism and its reference planes (mm).

    Attributes
    ----------
    base_radius : float
        R, radius of the circle of the revolute joints A_i in the base plane z = 0.
    platform_radius : float
        r, radius of the circle of the spherical joints a_i on the platform
        (nominal platform side sqrt(3) r).
    focus_offset : float
        f, nominal distance of the focus from the platform centre along the
        platform axis K.
    measuring_plane : float
        Height h_m of the calibration measuring plane (focus z at the home pose).
    highest_plane : float
        Height of the highest plane of the accuracy score.
    """

    base_radius: float = 200.0
    platform_radius: float = 140.0
    focus_offset: float = 244.0
    measuring_plane: float = 1015.0
    highest_plane: float = 1215.0

    def __post_init__(self):
        for field in dataclasses.fields(self):
            _check_finite('Geometry', field.name, getattr(self, field.name))
        if self.platform_radius >= self.base_radius:
            raise ValueError(
                f'Geometry.platform_radius ({self.platform_radius} mm) must be smaller than '
                f'base_radius ({self.base_radius} mm): the legs of this family lean inwards')

    @classmethod
    def from_dict(cls, data):
        """Build from a mapping of field names to mm; unknown keys are an error."""
        return _from_mapping(cls, data)

    def to_dict(self):
        """Return ``{field: value}`` in mm."""
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class MachineLimits:
    """Motion envelope of the machine.

    Attributes
    ----------
    stroke_min, stroke_max : float
        Admissible leg inputs s_i, mm (the commanded length, before dl_i).
    table_travel : float
        Half travel of the X-Y table per axis: |offset_x|, |offset_y| <= table_travel, mm.
    tilt_max : float
        Largest tilt of the focus axis K from z, rad: the 20 deg working tilt plus
        :data:`TILT_MARGIN_DEG`.
    """

    stroke_min: float = 730.0
    stroke_max: float = 1040.0
    table_travel: float = 150.0
    tilt_max: float = math.radians(WORKING_TILT_DEG + TILT_MARGIN_DEG)

    def __post_init__(self):
        for field in dataclasses.fields(self):
            _check_finite('MachineLimits', field.name, getattr(self, field.name))
        if self.stroke_min >= self.stroke_max:
            raise ValueError(
                f'MachineLimits.stroke_min ({self.stroke_min} mm) must be smaller than '
                f'stroke_max ({self.stroke_max} mm)')
        if self.tilt_max >= math.pi / 2:
            raise ValueError(
                f'MachineLimits.tilt_max ({math.degrees(self.tilt_max)} deg) must be < 90 deg')

    @classmethod
    def from_dict(cls, data):
        """Build from ``{stroke_min, stroke_max, table_travel: mm, tilt_max_deg: deg}``."""
        return _from_mapping(cls, data, {'tilt_max_deg': ('tilt_max', math.radians)})

    def to_dict(self):
        """Return the limits in mm and degrees (key ``tilt_max_deg``)."""
        return {'stroke_min': self.stroke_min, 'stroke_max': self.stroke_max,
                'table_travel': self.table_travel,
                'tilt_max_deg': math.degrees(self.tilt_max)}
