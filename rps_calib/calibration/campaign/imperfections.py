"""A real machine's imperfections outside the 21-parameter model (mm, ppm).

The 21 parameters (``docs/model.md``) describe a rigid, exactly driven machine. A
real one adds, per actuator axis (legs 1-3 and table x, y):

- *repeatability* σ: each move lands off its commanded position by an independent
  normal draw N(0, σ²), kept until the axis moves again;
- *backlash / reversal error* b: the position reached depends on the direction of
  the last motion of the axis; approached moving up (+) it stops b/2 short, moving
  down (-) b/2 beyond, so the two approaches differ by b;
- *leg scale error* k (ppm, legs only; a wrong screw lead or thermal expansion):
  the leg travels s (1 + k 1e-6) for an input s. Unmodelled by the 21 parameters:
  its mean part is absorbed by dl_i, its variation over the stroke is not;

and, for the ball-end probe,

- *trigger repeatability* σ_p and *pre-travel* δ: the probe triggers with the focus
  δ + N(0, σ_p²) into the plane (one draw per approach) instead of exactly on it.

So the actual leg length and table position for a commanded input c on an axis
whose last motion had direction d (+1 or -1) are::

    leg:    c (1 + k 1e-6) - d b / 2 + e,     table:  c - d b / 2 + e

with e the repeatability draw of the last move. Every value defaults to 0, which
is the exact machine of the 21-parameter model: then no random number is drawn
and every result is bit-identical to a machine without this module.

:class:`ActuatorState` is the one implementation of these physics: the library
simulation (:mod:`rps_calib.calibration.campaign.simulation`) and the driver node both
call it.
"""
from dataclasses import dataclass
import math
import numbers

import numpy as np

#: Actuator axes, in the order of :attr:`ActuatorState.directions`.
AXES = ('leg1', 'leg2', 'leg3', 'table_x', 'table_y')
#: Keys of the ``imperfections`` mapping of a machine file.
KEYS = ('repeatability', 'backlash', 'leg_scale_ppm', 'probe')
#: Largest magnitude of a length imperfection (mm) and of a leg scale error (ppm).
MAX_MM = 10.0
MAX_PPM = 1e5


def _values(where, value, count, minimum=0.0, maximum=MAX_MM):
    """One number (all axes alike) or a list of ``count`` finite numbers in
    [``minimum``, ``maximum``] (``minimum`` None: |value| <= ``maximum``)."""
    items = value if isinstance(value, (list, tuple)) else [value] * count
    if len(items) != count:
        raise ValueError(f'{where}: expected one number or a list of {count}, got {value!r}')
    out = []
    for i, item in enumerate(items):
        if isinstance(item, bool) or not isinstance(item, numbers.Real) \
                or not math.isfinite(item):
            raise ValueError(f'{where}[{i}]: expected a finite number, got {item!r}')
        if minimum is not None and item < minimum:
            raise ValueError(f'{where}[{i}]: {item!r} must be >= {minimum:g}')
        if abs(item) > maximum:
            raise ValueError(f'{where}[{i}]: {item!r} exceeds the limit {maximum:g} in '
                             'magnitude')
        out.append(float(item))
    return tuple(out)


def checked_mapping(where, value, keys):
    """``value`` as a mapping with only ``keys`` ({} for None); ValueError names ``where``.

    Shared with the machine-file reader (:mod:`rps_calib.io.machine_file`).
    """
    keys = tuple(keys)      # may be a generator: used twice below
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ValueError(f'{where}: expected a mapping, got {type(value).__name__}')
    unknown = sorted(set(value) - set(keys))
    if unknown:
        raise ValueError(f'{where}: unknown key {unknown[0]!r} (known: {", ".join(keys)})')
    return value


@dataclass(frozen=True)
class Imperfections:
    """Imperfections of one machine (module docstring); all zero = the exact model.

    Attributes
    ----------
    leg_repeatability, table_repeatability : tuple of float
        σ per leg (3) and per table axis x, y (2), mm.
    leg_backlash, table_backlash : tuple of float
        Reversal error b per leg (3) and table axis (2), mm.
    leg_scale_ppm : tuple of float
        Scale error k per leg (3), ppm (signed).
    probe_repeatability : float
        Trigger repeatability σ_p, mm.
    probe_pretravel : float
        Pre-travel δ: how far the focus is into the plane when the probe triggers, mm.
    """

    leg_repeatability: tuple = (0.0, 0.0, 0.0)
    table_repeatability: tuple = (0.0, 0.0)
    leg_backlash: tuple = (0.0, 0.0, 0.0)
    table_backlash: tuple = (0.0, 0.0)
    leg_scale_ppm: tuple = (0.0, 0.0, 0.0)
    probe_repeatability: float = 0.0
    probe_pretravel: float = 0.0

    def __post_init__(self):
        for name, count, minimum in (('leg_repeatability', 3, 0.0),
                                     ('table_repeatability', 2, 0.0),
                                     ('leg_backlash', 3, 0.0), ('table_backlash', 2, 0.0),
                                     ('leg_scale_ppm', 3, None)):
            limit = MAX_PPM if name == 'leg_scale_ppm' else MAX_MM
            object.__setattr__(self, name, _values(f'imperfections {name}',
                                                   getattr(self, name), count, minimum,
                                                   limit))
        for name in ('probe_repeatability', 'probe_pretravel'):
            object.__setattr__(self, name, _values(f'imperfections {name}',
                                                   getattr(self, name), 1)[0])

    @property
    def is_zero(self):
        """True for the exact machine (every imperfection 0)."""
        return self == Imperfections()

    @property
    def legs_exact(self):
        """True when the legs move exactly as commanded (no leg imperfection)."""
        return not any(any(getattr(self, name)) for name in (
            'leg_repeatability', 'leg_backlash', 'leg_scale_ppm'))

    @property
    def repeatability(self):
        """σ per axis (:data:`AXES`), mm, shape (5,)."""
        return np.array(self.leg_repeatability + self.table_repeatability)

    @property
    def backlash(self):
        """Reversal error per axis (:data:`AXES`), mm, shape (5,)."""
        return np.array(self.leg_backlash + self.table_backlash)

    @property
    def leg_scale(self):
        """Leg scale errors as fractions (ppm 1e-6), shape (3,)."""
        return np.array(self.leg_scale_ppm) * 1e-6

    @classmethod
    def from_dict(cls, data, where='imperfections'):
        """Read the machine-file mapping (mm, ppm); ValueError names the key.

        ``repeatability`` and ``backlash`` take ``legs`` (one number or 3) and
        ``table`` (one number or 2); ``leg_scale_ppm`` one number or 3;
        ``probe`` ``repeatability`` and ``pretravel``. Missing keys are 0.
        """
        data = checked_mapping(where, data, KEYS)
        fields = {}
        for key in ('repeatability', 'backlash'):
            part = checked_mapping(f'{where}.{key}', data.get(key), ('legs', 'table'))
            if 'legs' in part:
                fields[f'leg_{key}'] = _values(f'{where}.{key}.legs', part['legs'], 3)
            if 'table' in part:
                fields[f'table_{key}'] = _values(f'{where}.{key}.table', part['table'], 2)
        if 'leg_scale_ppm' in data:
            fields['leg_scale_ppm'] = _values(f'{where}.leg_scale_ppm',
                                              data['leg_scale_ppm'], 3, None, MAX_PPM)
        probe = checked_mapping(f'{where}.probe', data.get('probe'),
                                ('repeatability', 'pretravel'))
        for key in ('repeatability', 'pretravel'):
            if key in probe:
                fields[f'probe_{key}'] = _values(f'{where}.probe.{key}', probe[key], 1)[0]
        return cls(**fields)

    def to_dict(self):
        """The machine-file mapping (mm, ppm); :meth:`from_dict` reads it back."""
        return {'repeatability': {'legs': list(self.leg_repeatability),
                                  'table': list(self.table_repeatability)},
                'backlash': {'legs': list(self.leg_backlash),
                             'table': list(self.table_backlash)},
                'leg_scale_ppm': list(self.leg_scale_ppm),
                'probe': {'repeatability': self.probe_repeatability,
                          'pretravel': self.probe_pretravel}}


class ActuatorState:
    """Direction of the last motion and repeatability draw per axis; the probe's trigger.

    Parameters
    ----------
    imperfections : Imperfections
    rng : numpy.random.Generator
        Source of the repeatability and trigger draws (only used for σ > 0).
    legs, table : array_like
        Commanded leg inputs (3) and table position (2) at start, mm.
    directions : array_like of 5, optional
        Direction (+1 / -1) of the last motion per axis (:data:`AXES`); default +1
        (every axis last moved up, e.g. when it was referenced).

    Attributes
    ----------
    commanded : ndarray (5,)
        Current commanded position per axis, mm.
    directions : ndarray (5,)
        +1 or -1 per axis.
    errors : ndarray (5,)
        Repeatability error of the last move per axis, mm.
    trigger : float
        Depth into the plane at which the probe triggers on this approach, mm.
    """

    def __init__(self, imperfections, rng, legs, table, directions=None):
        self.imperfections = imperfections
        self.rng = rng
        self.commanded = np.concatenate([np.asarray(legs, float).reshape(3),
                                         np.asarray(table, float).reshape(2)])
        self.directions = (np.ones(5) if directions is None
                           else np.asarray(directions, dtype=float).reshape(5).copy())
        self.errors = np.zeros(5)
        self.trigger = imperfections.probe_pretravel
        self._sigma = imperfections.repeatability
        self._lag = 0.5 * imperfections.backlash

    def move(self, legs=None, table=None):
        """Start a motion to the commanded ``legs`` (3) / ``table`` (2), mm (None: stay).

        Axes that move take the direction of the motion and a new repeatability
        draw; the probe draws a new trigger depth when a leg moves (a new approach of
        the focus to the plane; a table-only move slides the plane under a probe that
        stays as it was, in contact or not).
        """
        target = self.commanded.copy()
        if legs is not None:
            target[:3] = np.asarray(legs, dtype=float).reshape(3)
        if table is not None:
            target[3:] = np.asarray(table, dtype=float).reshape(2)
        self.set_directions(np.sign(target - self.commanded))
        self.commanded = target

    def stopped_at(self, legs, table):
        """The motion ended at ``legs`` (3) / ``table`` (2), mm, short of its target (a
        probing move stops at the trigger, a cancel where it is): the commanded position
        is where it stopped, so that the next motion's direction is taken from there."""
        self.commanded = np.concatenate([np.asarray(legs, float).reshape(3),
                                         np.asarray(table, float).reshape(2)])

    def set_directions(self, signs):
        """Record a motion with direction ``signs`` (5; 0 = the axis does not move)."""
        signs = np.asarray(signs, dtype=float).reshape(5)
        moving = signs != 0
        self.directions[moving] = signs[moving]
        draw = moving & (self._sigma > 0)
        if draw.any():
            self.errors[draw] = self.rng.normal(0.0, self._sigma[draw])
        if not moving[:3].any():
            return
        sigma_p = self.imperfections.probe_repeatability
        self.trigger = self.imperfections.probe_pretravel + (
            self.rng.normal(0.0, sigma_p) if sigma_p > 0 else 0.0)

    def offsets(self):
        """Actual minus scale-corrected commanded position per axis, mm, shape (5,)."""
        return self.errors - self.directions * self._lag

    def actual(self, legs, table):
        """Actual leg lengths (3) and table position (2), mm, for commanded ones (mm)."""
        return self.actual_legs(legs), np.asarray(table, dtype=float) + self.offsets()[3:]

    def actual_legs(self, legs):
        """Actual leg lengths (..., 3), mm, for commanded inputs ``legs`` (..., 3) mm
        (e.g. every sample of a probing path)."""
        return (np.asarray(legs, dtype=float) * (1.0 + self.imperfections.leg_scale)
                + self.offsets()[:3])

    def commanded_for(self, legs=None, table=None):
        """Inverse of :meth:`actual` with the current directions and errors, mm."""
        off = self.offsets()
        out = []
        if legs is not None:
            out.append((np.asarray(legs, dtype=float) - off[:3])
                       / (1.0 + self.imperfections.leg_scale))
        if table is not None:
            out.append(np.asarray(table, dtype=float) - off[3:])
        return out[0] if len(out) == 1 else tuple(out)
