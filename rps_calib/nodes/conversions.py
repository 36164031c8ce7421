"""Messages <-> library objects: SI units on the wire (m, rad), mm and rad in the library.

* ``KinematicParameters`` <-> :class:`~rps_calib.handoff.parameter_store.ParameterRecord`
  (:func:`record_to_msg`, :func:`record_from_msg`), with the hand-off signature
  (:func:`signed_fields`, :func:`sign_msg`, :func:`verify_msg`), the active-set check
  (:func:`verify_active_set`) and the rollback signature (:func:`sign_rollback`,
  :func:`verify_rollback`).
* ``Measurement`` <-> rows of ``MeasurementSet``
  (:func:`measurement_to_msg`, :func:`measurements_from_msgs`; the latter is
  :func:`rps_calib.io.bag.campaign.measurement_set_from_messages`, so live and bagged
  records give the same numbers bit for bit).
* ``ForwardKinematics`` / ``InverseKinematics`` requests and responses <-> the batched
  :func:`~rps_calib.model.kinematics.forward` / :func:`~rps_calib.model.kinematics.inverse`
  (:func:`solve_forward`, :func:`solve_inverse`): rows are checked one by one, a bad
  row gets ``STATUS_INVALID_INPUT`` and a message, the others are still solved.

Frames: base frame, z up (docs/model.md). Unit conversions: :mod:`rps_calib.model.units`
(``m * 1000``, ``mm / 1000``; angles stay in radians).
"""
import json
import math

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Vector3
import numpy as np

from rps_calib import handoff
from rps_calib.io.bag.campaign import measurement_set_from_messages
from rps_calib.model import bounds
from rps_calib.model.kinematics import AXIS_NORM_TOL, forward, inverse, Status
from rps_calib.calibration.campaign.measurements import HOME
from rps_calib.handoff.parameter_store import ParameterRecord
from rps_calib.model.parameters import PARAM_NAMES, ParameterSet
from rps_calib.model.units import M_PER_MM, MM_PER_M, vector_from_si, vector_to_si
from rps_calib_msgs.msg import KinematicParameters, Measurement
from rps_calib_msgs.srv import ForwardKinematics, InverseKinematics

#: Longest ``summary_json`` of a parameter set, characters.
SUMMARY_MAX = 65536


# ------------------------------------------------------------------------------------------
# Time
# ------------------------------------------------------------------------------------------
def time_to_ns(stamp):
    """``builtin_interfaces/Time`` -> int ns since the epoch."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_time(ns):
    """int ns since the epoch -> ``builtin_interfaces/Time``."""
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


# ------------------------------------------------------------------------------------------
# Kinematic parameters
# ------------------------------------------------------------------------------------------
def record_to_msg(record, stamp_ns=None):
    """:class:`ParameterRecord` -> unsigned ``KinematicParameters`` (SI units).

    Parameters
    ----------
    record : ParameterRecord
    stamp_ns : int, optional
        Header stamp, ns since the epoch (default: the record's ``created_ns``).
    """
    msg = KinematicParameters()
    msg.header.stamp = ns_to_time(record.created_ns if stamp_ns is None else stamp_ns)
    msg.header.frame_id = 'base'
    msg.id = record.id
    msg.source = record.source
    msg.created = ns_to_time(record.created_ns)
    msg.names = list(PARAM_NAMES)
    msg.values = vector_to_si(record.params.values)
    msg.std_devs = [] if record.std_devs is None else vector_to_si(record.std_devs)
    msg.rms_residual = float(record.rms_residual) * M_PER_MM
    msg.predicted_max_error = float(record.predicted_max_error) * M_PER_MM
    msg.record_count = int(record.record_count)
    msg.summary_json = json.dumps(record.summary) if record.summary else ''
    return msg


def record_from_msg(msg):
    """``KinematicParameters`` (SI) -> :class:`ParameterRecord` (mm, rad).

    Raises
    ------
    ValueError
        Naming the field: an id, source or summary longer than its limit
        (:data:`~rps_calib.model.bounds.ID_MAX`, ``TEXT_MAX``, :data:`SUMMARY_MAX`), names
        not exactly the 21 docs/model.md names (any order is accepted), unequal array lengths, a
        non-finite value or one beyond its physical bound, ``summary_json`` that is not a
        JSON object.
    """
    bounds.check_text('id', msg.id, bounds.ID_MAX)
    bounds.check_text('source', msg.source, bounds.TEXT_MAX)
    bounds.check_text('summary_json', msg.summary_json, SUMMARY_MAX)
    names = list(msg.names)
    if sorted(names) != sorted(PARAM_NAMES) or len(names) != len(PARAM_NAMES):
        missing = sorted(set(PARAM_NAMES) - set(names))
        unknown = sorted(set(names) - set(PARAM_NAMES))
        raise ValueError(f'names: expected the 21 parameter names exactly once each '
                         f'(missing: {missing or "none"}, unknown: {unknown or "none"}, '
                         f'{len(names)} given)')
    values = list(msg.values)
    if len(values) != len(names):
        raise ValueError(f'values: {len(values)} values for {len(names)} names')
    order = [names.index(n) for n in PARAM_NAMES]
    si = np.array([values[i] for i in order], dtype=float)
    bad = ~np.isfinite(si)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f'values: {PARAM_NAMES[i]} = {float(si[i])} is not finite')
    std = None
    if len(msg.std_devs):
        if len(msg.std_devs) != len(names):
            raise ValueError(f'std_devs: {len(msg.std_devs)} values for {len(names)} names '
                             '(empty = unknown)')
        std = vector_from_si([msg.std_devs[i] for i in order])
    summary = {}
    if msg.summary_json:
        try:
            summary = json.loads(msg.summary_json)
        except ValueError as exc:
            raise ValueError(f'summary_json: not JSON ({exc})') from None
        if not isinstance(summary, dict):
            raise ValueError('summary_json: expected a JSON object')
    return ParameterRecord(
        params=ParameterSet(vector_from_si(si)), id=str(msg.id), source=str(msg.source),
        created_ns=time_to_ns(msg.created), std_devs=std,
        rms_residual=float(msg.rms_residual) * MM_PER_M,
        predicted_max_error=float(msg.predicted_max_error) * MM_PER_M,
        record_count=int(msg.record_count), summary=summary)


def signed_fields(msg, purpose=handoff.HANDOFF):
    """The :class:`~rps_calib.handoff.SignedFields` of a ``KinematicParameters`` message.

    The signing stamp is ``msg.header.stamp``; every float exactly as transmitted;
    ``purpose`` is :data:`~rps_calib.handoff.HANDOFF` (a set handed to the controller) or
    :data:`~rps_calib.handoff.ACTIVE_SET` (the controller's publication).
    """
    return handoff.SignedFields(
        id=msg.id, source=msg.source, created_ns=time_to_ns(msg.created),
        stamp_ns=time_to_ns(msg.header.stamp), names=tuple(msg.names),
        values=tuple(float(v) for v in msg.values),
        std_devs=tuple(float(v) for v in msg.std_devs),
        rms_residual=msg.rms_residual, predicted_max_error=msg.predicted_max_error,
        record_count=msg.record_count, summary_json=msg.summary_json, nonce=msg.nonce,
        purpose=purpose)


def sign_msg(msg, key, now_ns=None, purpose=handoff.HANDOFF):
    """Sign ``msg`` in place: fresh nonce, stamp = now, HMAC signature for ``purpose``.

    Parameters
    ----------
    msg : KinematicParameters
    key : bytes
        The shared key (:func:`rps_calib.handoff.load_key`).
    now_ns : int, optional
        Signing time, ns since the epoch (default: the wall clock).
    purpose : str
        :data:`~rps_calib.handoff.HANDOFF` (default) or
        :data:`~rps_calib.handoff.ACTIVE_SET`.

    Returns
    -------
    KinematicParameters
        ``msg`` itself.
    """
    msg.header.stamp = ns_to_time(handoff.now_ns() if now_ns is None else now_ns)
    msg.nonce = handoff.new_nonce()
    msg.signature = handoff.sign(signed_fields(msg, purpose), key)
    return msg


def verify_msg(msg, key, **kwargs):
    """:func:`rps_calib.handoff.verify` of a hand-off message; keyword arguments passed on."""
    return handoff.verify(signed_fields(msg), msg.signature, key, **kwargs)


def sign_rollback(request, key, now_ns=None):
    """Sign a ``RollbackParameters`` request in place (fresh nonce, stamp = now); return it."""
    stamp = handoff.now_ns() if now_ns is None else int(now_ns)
    request.stamp = ns_to_time(stamp)
    request.nonce = handoff.new_nonce()
    request.signature = handoff.sign(handoff.rollback_fields(request.id, stamp, request.nonce),
                                     key)
    return request


def verify_rollback(request, key, **kwargs):
    """:func:`rps_calib.handoff.verify` of a ``RollbackParameters`` request."""
    fields = handoff.rollback_fields(request.id, time_to_ns(request.stamp), request.nonce)
    return handoff.verify(fields, request.signature, key, **kwargs)


def verify_active_set(gate, msg):
    """The :class:`~rps_calib.handoff.Verification` of a published active set by ``gate``
    (:class:`~rps_calib.handoff.ActiveSetGate`); returns ``(verdict, fields)``."""
    fields = signed_fields(msg, handoff.ACTIVE_SET)
    return gate.check(fields, msg.signature), fields


# ------------------------------------------------------------------------------------------
# Measurements
# ------------------------------------------------------------------------------------------
def measurement_to_msg(campaign_id, index, kind, plane_z, legs, table_xy, tilt=0.0,
                       azimuth=0.0, stamp_ns=0, touch_resolution=0.0):
    """One record (mm, rad) -> ``Measurement`` message (m, rad).

    Parameters
    ----------
    campaign_id : str
    index : int
        Position of the record in its campaign.
    kind : str
        ``'home'`` or ``'pose'`` (:mod:`rps_calib.calibration.campaign.measurements`).
    plane_z : float
        Nominal measuring plane height, mm.
    legs : array (3,)
        Leg inputs, mm.
    table_xy : array (2,)
        Table offset from that plane's origin, mm.
    tilt, azimuth : float
        Commanded focus-axis tilt and azimuth, rad.
    stamp_ns : int
        Header stamp, ns since the epoch.
    touch_resolution : float
        Resolution of the touch point along the probed path, mm (0 = not stated).
    """
    msg = Measurement()
    msg.touch_resolution = float(touch_resolution) * M_PER_MM
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = 'base'
    msg.campaign_id = str(campaign_id)
    msg.index = int(index)
    msg.kind = Measurement.KIND_HOME if kind == HOME else Measurement.KIND_POSE
    msg.plane_z = float(plane_z) * M_PER_MM
    msg.legs = [float(v) * M_PER_MM for v in legs]
    msg.table_x = float(table_xy[0]) * M_PER_MM
    msg.table_y = float(table_xy[1]) * M_PER_MM
    msg.commanded_tilt = float(tilt)
    msg.commanded_azimuth = float(azimuth)
    return msg


def measurements_from_msgs(msgs, comments=()):
    """``Measurement`` messages (m) -> ``MeasurementSet`` (mm).

    Labels are ``campaign_id:index``; the order is the order given (sort first if they
    arrived out of order). Raises ValueError as the measurement-set checks do.
    """
    return measurement_set_from_messages(msgs, comments=comments)


# ------------------------------------------------------------------------------------------
# Forward / inverse kinematics services
# ------------------------------------------------------------------------------------------
_NAN_POINT = (math.nan, math.nan, math.nan)


def _points(rows, cls):
    return [cls(x=float(x), y=float(y), z=float(z)) for x, y, z in rows]


def fk_status(code):
    """Library :class:`~rps_calib.model.Status` flags -> ``ForwardKinematics`` STATUS_*.

    The first that applies of: not converged, no solution (or off the branch), outside
    the stroke, beyond the tilt limit.
    """
    code = int(code)
    r = ForwardKinematics.Response
    if code == 0:
        return r.STATUS_OK
    if code & Status.NOT_CONVERGED:
        return r.STATUS_NOT_CONVERGED
    if code & (Status.NO_SOLUTION | Status.OFF_BRANCH):
        return r.STATUS_NO_SOLUTION
    if code & Status.OUT_OF_STROKE:
        return r.STATUS_OUT_OF_RANGE
    if code & Status.TILT_LIMIT:
        return r.STATUS_TILT_LIMIT
    return r.STATUS_NO_SOLUTION


def ik_status(code):
    """Library :class:`~rps_calib.model.Status` flags -> ``InverseKinematics`` STATUS_*."""
    code = int(code)
    r = InverseKinematics.Response
    if code == 0:
        return r.STATUS_OK
    for flag, status in ((Status.NO_SOLUTION | Status.OFF_BRANCH, r.STATUS_NO_SOLUTION),
                         (Status.NOT_CONVERGED, r.STATUS_NOT_CONVERGED),
                         (Status.TILT_LIMIT, r.STATUS_TILT_LIMIT),
                         (Status.OUT_OF_STROKE, r.STATUS_OUT_OF_RANGE),
                         (Status.TABLE_TRAVEL, r.STATUS_TABLE_LIMIT)):
        if code & flag:
            return status
    return r.STATUS_NO_SOLUTION


def _summary(response, n, what):
    failed = [i for i, s in enumerate(response.status) if s != 0]
    response.success = not failed
    if not failed:
        response.message = f'{n} {what} solved'
    else:
        first = failed[0]
        response.message = (f'{len(failed)} of {n} rows failed; row {first}: '
                            f'{response.row_messages[first]}')
    return response


#: Default most rows of one FK / IK request (the ``max_rows`` parameter of the node).
MAX_ROWS = 100_000
#: Largest magnitude of a length in a request, m (:data:`rps_calib.model.bounds.LENGTH_MAX`).
LENGTH_MAX_M = bounds.LENGTH_MAX * M_PER_MM


def _too_many(response, n, max_rows):
    """Refuse a request of ``n`` rows as a whole if over ``max_rows``; True if refused."""
    if n <= max_rows:
        return False
    response.success = False
    response.message = (f'{n} rows, more than the limit of {max_rows} rows per request '
                        '(parameter max_rows): refused as a whole; split the request')
    return True


def _row_values(row):
    return '[' + ', '.join(bounds.fmt(v) for v in row) + ']'


def solve_forward(response, params, set_id, legs_m, geometry, limits, max_rows=MAX_ROWS):
    """Fill a ``ForwardKinematics`` response for flat leg inputs ``legs_m`` (m, 3N).

    A request whose length is not a positive multiple of 3, or of more than ``max_rows``
    rows, is refused as a whole (``success = false``, no rows). Rows that are not finite
    or beyond the physical bound (|s| > 10 m, :mod:`rps_calib.model.bounds`) get
    ``STATUS_INVALID_INPUT``; the other rows are solved with ``params`` (ParameterSet) in
    one batched call, with the machine ``limits`` (stroke, tilt) flagged per row.
    ``success`` is true only when every row is OK. Returns ``response``.
    """
    response.parameter_set_id = set_id
    count = len(legs_m)
    if count == 0 or count % 3:
        response.success = False
        response.message = (f'legs: {count} values, expected a positive multiple of 3 '
                            '(s1, s2, s3 per row, m)')
        return response
    if _too_many(response, count // 3, max_rows):
        return response
    values = np.asarray(legs_m, dtype=float).reshape(-1, 3)
    n = values.shape[0]
    finite = np.isfinite(values).all(axis=1)
    with np.errstate(invalid='ignore'):
        inside = finite & (np.abs(values) <= LENGTH_MAX_M).all(axis=1)
    rows = np.where(inside[:, None], values, 0.0) * MM_PER_M
    focus = np.full((n, 3), math.nan)
    axis = np.full((n, 3), math.nan)
    vertices = np.full((n, 3, 3), math.nan)
    status = np.full(n, ForwardKinematics.Response.STATUS_INVALID_INPUT, dtype=int)
    messages = [''] * n
    for i in np.flatnonzero(~inside):
        messages[i] = (f'leg inputs {_row_values(values[i])} m are not finite' if not finite[i]
                       else f'leg inputs {_row_values(values[i])} m: outside the bound '
                            f'±{LENGTH_MAX_M:g} m')
    if inside.any():
        fk = forward(params, rows[inside], geometry=geometry, limits=limits)
        idx = np.flatnonzero(inside)
        focus[idx] = fk.focus * M_PER_MM
        axis[idx] = fk.axis
        vertices[idx] = fk.vertices * M_PER_MM
        for j, i in enumerate(idx):
            status[i] = fk_status(fk.status[j])
            messages[i] = fk.messages[j]
    response.focus = _points(focus, Point)
    response.axis = _points(axis, Vector3)
    response.vertices = _points(vertices.reshape(-1, 3), Point)
    response.status = [int(s) for s in status]
    response.row_messages = messages
    return _summary(response, n, 'rows')


def solve_inverse(response, params, set_id, heights_m, axes, targets, geometry, limits,
                  max_rows=MAX_ROWS):
    """Fill an ``InverseKinematics`` response (heights m, unit axes, targets m or empty).

    ``targets`` x, y are the library's ``target_xy`` (base frame, m; z ignored): the
    returned table offset is ``F_xy - target_xy``. Mismatched array lengths, or more than
    ``max_rows`` rows, refuse the request as a whole. Rows with non-finite values, lengths
    beyond the physical bound (10 m) or a non-unit axis (|norm - 1| > AXIS_NORM_TOL) get
    ``STATUS_INVALID_INPUT``; the others are solved in one batched call with the machine
    ``limits``. Returns ``response``.
    """
    response.parameter_set_id = set_id
    n = len(heights_m)
    if n == 0 or len(axes) != n or len(targets) not in (0, n):
        response.success = False
        response.message = (f'focus_height: {n} rows, axis: {len(axes)} rows, target: '
                            f'{len(targets)} rows; expected N >= 1 each (target may be '
                            'empty = origin)')
        return response
    if _too_many(response, n, max_rows):
        return response
    z = np.asarray(heights_m, dtype=float)
    k = np.array([[a.x, a.y, a.z] for a in axes], dtype=float)
    xy = (np.zeros((n, 2)) if len(targets) == 0
          else np.array([[t.x, t.y] for t in targets], dtype=float))
    messages = [''] * n
    finite = np.isfinite(z) & np.isfinite(k).all(axis=1) & np.isfinite(xy).all(axis=1)
    with np.errstate(invalid='ignore', over='ignore'):
        inside = (np.abs(z) <= LENGTH_MAX_M) & (np.abs(xy) <= LENGTH_MAX_M).all(axis=1)
        norm = np.sqrt((k * k).sum(axis=1))
        unit = np.abs(norm - 1.0) <= AXIS_NORM_TOL
    for i in range(n):
        if not finite[i]:
            messages[i] = (f'not finite (height {bounds.fmt(z[i])} m, axis '
                           f'{_row_values(k[i])}, target {_row_values(xy[i])} m)')
        elif not inside[i]:
            messages[i] = (f'height {bounds.fmt(z[i])} m or target {_row_values(xy[i])} m '
                           f'outside the bound ±{LENGTH_MAX_M:g} m')
        elif not unit[i]:
            messages[i] = (f'axis {_row_values(k[i])} has norm {bounds.fmt(norm[i])}, expected '
                           f'a unit vector (|norm - 1| <= {AXIS_NORM_TOL:g})')
    valid = finite & inside & unit
    legs = np.full((n, 3), math.nan)
    focus = np.full((n, 3), math.nan)
    offset = np.full((n, 2), math.nan)
    status = np.full(n, InverseKinematics.Response.STATUS_INVALID_INPUT, dtype=int)
    if valid.any():
        ik = inverse(params, z[valid] * MM_PER_M, k[valid], xy[valid] * MM_PER_M,
                     geometry=geometry, limits=limits)
        idx = np.flatnonzero(valid)
        legs[idx] = ik.legs * M_PER_MM
        focus[idx] = ik.focus * M_PER_MM
        offset[idx] = ik.table_offset * M_PER_MM
        for j, i in enumerate(idx):
            status[i] = ik_status(ik.status[j])
            messages[i] = ik.messages[j]
    response.legs = [float(v) for v in legs.ravel()]
    response.focus = _points(focus, Point)
    response.table_offset = [float(v) for v in offset.ravel()]
    response.status = [int(s) for s in status]
    response.row_messages = messages
    return _summary(response, n, 'rows')
