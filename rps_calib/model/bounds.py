"""Physical bounds of every input of the library, checked before any arithmetic.

No machine of the 3-RPS + X-Y table family (``docs/model.md``) has a leg, a height, a
table offset or a dimension beyond :data:`LENGTH_MAX` (10 m), an error parameter beyond
:data:`PARAM_LENGTH_MAX` / :data:`PARAM_ANGLE_MAX`, or a focus-axis angle beyond
:data:`ANGLE_MAX`. A value past its bound is a mistake (units, a typo, an attacker), not
a pose to compute: every public entry point (:func:`~rps_calib.model.kinematics.forward`,
``inverse``, ``home_legs``, :class:`~rps_calib.model.parameters.ParameterSet`, the
geometry, measurement sets, pose designs, machine files) refuses it with a
:class:`BoundsError` naming the field, the value (6 significant digits) and the bound.
The bounds keep every square and product of the kinematics far from float overflow, so
no ``OverflowError`` or ``inf`` path is reachable from an input.

Units: mm and rad, as in the library (messages in m are converted before the checks).

Examples
--------
>>> check_magnitude('legs', [800.0, 1e200, 800.0], LENGTH_MAX, 'mm')
Traceback (most recent call last):
...
rps_calib.model.bounds.BoundsError: legs[1] = 1e+200 mm is outside the bound ±10000 mm
"""
import math

import numpy as np

#: Largest length of any input, mm: leg inputs, heights, table offsets, targets, the
#: geometry's dimensions and limits (10 m, several times the largest machine of the family).
LENGTH_MAX = 10_000.0
#: Largest magnitude of a length error parameter (offsets, side and leg deviations,
#: focus offset), mm: 200 times the widest docs/model.md tolerance band.
PARAM_LENGTH_MAX = 1000.0
#: Largest magnitude of an angle error parameter (a1, a2, a3), rad (90 deg; the band is
#: 0.05 deg).
PARAM_ANGLE_MAX = math.pi / 2
#: Largest magnitude of a focus-axis angle (tilt, azimuth) at an interface, rad (one turn).
ANGLE_MAX = 2.0 * math.pi
#: Largest magnitude of an axis vector component (a unit vector has at most 1).
AXIS_COMPONENT_MAX = 2.0
#: Most rows of one library call, or records / poses of one set or design.
COUNT_MAX = 1_000_000


class BoundsError(ValueError):
    """An input outside its physical bound; the message names the field and the bound."""


def fmt(value):
    """A number for a message: 6 significant digits, never hundreds of them."""
    try:
        return f'{float(value):.6g}'
    except (OverflowError, TypeError, ValueError):
        text = str(value)
        return text if len(text) <= 24 else f'{text[:12]}...({len(text)} characters)'


def as_array(field, values, bound=''):
    """``values`` as a float array, or None when it is not numeric (left to the caller).

    A number too large for a float (a Python int of hundreds of digits) is a
    :class:`BoundsError` here, not an ``OverflowError``.
    """
    try:
        return np.asarray(values, dtype=float)
    except OverflowError:
        raise BoundsError(f'{field}: a value is too large for a float, outside the bound '
                          f'{bound}') from None
    except (TypeError, ValueError):
        return None


def check_count(field, n, limit=COUNT_MAX):
    """Raise :class:`BoundsError` if ``n`` (rows, records, poses) exceeds ``limit``."""
    if n > limit:
        raise BoundsError(f'{field}: {n} given, more than the limit of {limit}')


def check_magnitude(field, values, bound, unit, count_limit=COUNT_MAX):
    """Raise :class:`BoundsError` for the first finite value with ``|value| > bound``.

    Non-numeric and non-finite values are left to the caller's own checks (which say
    "not a number" / "not finite"); so is the shape. Returns None.

    Parameters
    ----------
    field : str
        Name used in the message (``legs``, ``height``, ...).
    values : scalar or array_like
    bound : float
        Largest admissible magnitude, in ``unit``.
    unit : str
        Unit of ``values`` and ``bound`` for the message.
    count_limit : int
        Most values along the first axis (rows).
    """
    arr = as_array(field, values, f'±{fmt(bound)} {unit}'.strip())
    if arr is None:
        return
    if arr.ndim:
        check_count(field, arr.shape[0], count_limit)
    with np.errstate(invalid='ignore'):
        bad = np.isfinite(arr) & (np.abs(arr) > bound)
    if bad.any():
        where = np.argwhere(bad)[0] if arr.ndim else ()
        index = ''.join(f'[{int(i)}]' for i in where) if arr.ndim else ''
        unit = f' {unit}' if unit else ''
        raise BoundsError(f'{field}{index} = {fmt(arr[tuple(where)])}{unit} is outside '
                          f'the bound ±{fmt(bound)}{unit}')


def check_fk_inputs(legs):
    """Bounds of :func:`~rps_calib.model.kinematics.forward`'s leg inputs (mm).

    The ``params`` argument is checked by :func:`rps_calib.model.parameters.check_params`.
    """
    check_magnitude('legs', legs, LENGTH_MAX, 'mm')


def check_ik_inputs(height, axis=None, target_xy=None):
    """Bounds of :func:`~rps_calib.model.kinematics.inverse` / ``home_legs`` inputs (mm).

    The ``params`` argument is checked by :func:`rps_calib.model.parameters.check_params`.
    """
    check_magnitude('height', height, LENGTH_MAX, 'mm')
    if axis is not None:
        check_magnitude('axis', axis, AXIS_COMPONENT_MAX, '')
    if target_xy is not None:
        check_magnitude('target_xy', target_xy, LENGTH_MAX, 'mm')


#: Longest parameter-set id, characters.
ID_MAX = 128
#: Longest provenance / source / path text, characters.
TEXT_MAX = 1024
#: Longest text quoted in a log line or an audit entry, characters.
QUOTE_MAX = 200


def check_text(field, text, limit):
    """Raise :class:`BoundsError` if ``text`` is longer than ``limit`` characters."""
    if len(text) > limit:
        raise BoundsError(f'{field}: {len(text)} characters, more than the limit of {limit}')


def clip_text(text, limit=QUOTE_MAX):
    """``text`` safe to quote in a log line or an audit entry.

    Control characters (newlines, escapes) become ``?`` so one entry stays one line and
    cannot fake another; beyond ``limit`` characters the rest is replaced by a note of the
    full length, so an entry's size is bounded whatever was sent.
    """
    text = str(text)
    head = ''.join(c if c.isprintable() else '?' for c in text[:limit])
    return head if len(text) <= limit else f'{head}...({len(text)} characters)'
