"""Per-row outcome of FK and IK: status bit flags, their names and the row messages.

A row of :func:`rps_calib.model.forward_kinematics.forward` or
:func:`rps_calib.model.inverse_kinematics.inverse` carries a :class:`Status` (0 = OK) and
a message naming every reason with its numbers (mm, deg). Frames and the
assembly branch as in ``docs/model.md``.
"""
import enum
import math


class Status(enum.IntFlag):
    """Per-row outcome of FK and IK, as bit flags (several reasons can combine).

    ``OK`` (0) means the row is valid. Rows flagged ``NOT_CONVERGED``,
    ``NO_SOLUTION`` or ``OFF_BRANCH`` hold NaN geometry; rows flagged only with
    limits (``OUT_OF_STROKE``, ``TILT_LIMIT``, ``TABLE_TRAVEL``) hold the computed
    pose, which the machine cannot reach.
    """

    OK = 0
    #: FK: Newton did not converge (no assembly for these leg inputs, or singular).
    NOT_CONVERGED = 1
    #: IK: no platform pose has this axis and height for this machine.
    NO_SOLUTION = 2
    #: The solution is not on the assembly branch (legs inwards, above base, K_z > 0).
    OFF_BRANCH = 4
    #: A leg input lies outside [stroke_min, stroke_max].
    OUT_OF_STROKE = 8
    #: The tilt of K from z exceeds tilt_max.
    TILT_LIMIT = 16
    #: IK: the table offset exceeds the table travel on x or y.
    TABLE_TRAVEL = 32


#: ``{code: name}`` of the single-bit status codes.
STATUS_NAMES = {int(code): code.name for code in Status.__members__.values()}

#: Flags of rows without a valid pose (their geometry is NaN).
INVALID = int(Status.NOT_CONVERGED | Status.NO_SOLUTION | Status.OFF_BRANCH)


def status_name(code):
    """Return the names of the flags in ``code``, e.g. ``'OUT_OF_STROKE|TILT_LIMIT'``."""
    code = int(code)
    if code == 0:
        return 'OK'
    return '|'.join(name for bit, name in STATUS_NAMES.items() if bit and code & bit)


class KinematicsError(ValueError):
    """Raised where a caller needs every row valid (e.g. Jacobians) and some are not.

    Attributes
    ----------
    status : numpy.ndarray (N,) of int
        Status of every row.
    rows : numpy.ndarray of int
        Indices of the failing rows.
    """

    def __init__(self, message, status, rows):
        super().__init__(message)
        self.status = status
        self.rows = rows


def _stroke_message(s, limits):
    parts = []
    for i, si in enumerate(s):
        if si < limits.stroke_min:
            parts.append(f'leg {i + 1} input {si:.4f} mm below stroke_min '
                         f'{limits.stroke_min:g} mm')
        elif si > limits.stroke_max:
            parts.append(f'leg {i + 1} input {si:.4f} mm above stroke_max '
                         f'{limits.stroke_max:g} mm')
    if parts and all(0.0 < si * 1000.0 <= limits.stroke_max for si in s) and all(
            si * 1000.0 >= limits.stroke_min for si in s):
        parts.append('leg inputs are in mm: these look like metres (x 1000 is within the '
                     'stroke)')
    return parts


def _branch_message(h, v, kz, h_min):
    parts = []
    for i in range(3):
        if not h[i] < 0.0:
            parts.append(f'leg {i + 1} leans outwards')
        elif not h[i] > h_min[i]:
            parts.append(f'spherical joint {i + 1} crossed the machine axis')
        if not v[i] > 0.0:
            parts.append(f'spherical joint {i + 1} is not above the base')
    if not kz > 0.0:
        parts.append('platform normal K points down')
    return ('off the assembly branch (legs lean inwards without crossing the axis, platform '
            'above the base, K_z > 0): ' + ', '.join(parts))


def _tilt_message(kz, limits):
    return (f'tilt {math.degrees(math.acos(max(min(kz, 1.0), -1.0))):.4f} deg exceeds '
            f'tilt_max {math.degrees(limits.tilt_max):.4f} deg')


def _pose_parts(status, legs, hv, kz, limits, h_min):
    """The reasons FK and IK rows share: branch, stroke, tilt."""
    parts = []
    if status & Status.OFF_BRANCH:
        parts.append(_branch_message(hv[:3], hv[3:], kz, h_min))
    if status & Status.OUT_OF_STROKE:
        parts.extend(_stroke_message(legs, limits))
    if status & Status.TILT_LIMIT:
        parts.append(_tilt_message(kz, limits))
    return parts


def fk_message(s, hv, step, status, max_iter, limits, kz, h_min):
    """Reasons of one FK row's ``status`` (legs ``s`` mm, ``hv`` the six leg components)."""
    parts = []
    if status & Status.NOT_CONVERGED:
        parts.append(f'no assembly found on the machine branch: Newton on the leg angles did '
                     f'not converge within {max_iter} iterations, neither from the level pose '
                     f'nor along a path from equal legs (last step {step:.3g} mm)')
    return '; '.join(parts + _pose_parts(status, s, hv, kz, limits, h_min))


def ik_message(legs, offset, hv, kz, status, limits, h_min):
    """Reasons of one IK row's ``status`` (legs and table ``offset`` mm)."""
    parts = []
    if status & Status.NO_SOLUTION:
        parts.append('no platform pose of this machine has this focus axis')
    parts += _pose_parts(status, legs, hv, kz, limits, h_min)
    if status & Status.TABLE_TRAVEL:
        for q, name in enumerate('xy'):
            if abs(offset[q]) > limits.table_travel:
                parts.append(f'table offset {name} {offset[q]:.4f} mm exceeds travel '
                             f'±{limits.table_travel:g} mm')
    return '; '.join(parts)
