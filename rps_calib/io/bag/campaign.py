"""Measurement records in bags: ``rps_calib_msgs/msg/Measurement`` <-> :class:`MeasurementSet`.

Messages carry SI units (REP 103: metres); measurement sets and their CSV
files carry millimetres (converted as ``round(m * 1000, 9)``; use
:func:`measurement_set_from_messages` for live records too, so that live and
bag records give the same numbers bit for bit).  A record's label is
``campaign_id:index`` (the form the calibration action reports rejected
records in).  Reading is
deterministic: records come in the bag's log-time order (file order for equal
times), so the same bag always gives the same measurement set, bit for bit.
"""
import numpy as np

from rps_calib.io.bag.errors import BagError
from rps_calib.io.bag.reader import BagReader
from rps_calib.calibration.campaign.measurements import HOME, POSE, MeasurementSet
from rps_calib.model.units import MM_PER_M

MEASUREMENT_TOPIC = '/rps/measurements'
MEASUREMENT_TYPE = 'rps_calib_msgs/msg/Measurement'
PARAMETERS_TOPIC = '/rps/kinematic_parameters'
PARAMETERS_TYPE = 'rps_calib_msgs/msg/KinematicParameters'
#: Measurement.kind values (the message's KIND_HOME / KIND_POSE constants).
KIND_HOME = 0
KIND_POSE = 1
_KIND_NAMES = {KIND_HOME: HOME, KIND_POSE: POSE}
#: Decimals kept when converting to mm (1e-9 mm, far below any measurement resolution).
MM_DECIMALS = 9


def measurement_set_from_messages(messages, comments=()):
    """Build a measurement set (mm) from decoded Measurement messages (m).

    Parameters
    ----------
    messages : sequence of objects
        With the Measurement fields (``campaign_id``, ``index``, ``kind``,
        ``plane_z``, ``legs``, ``table_x``, ``table_y``) in metres.
    comments : sequence of str
        Free metadata for the set.

    Raises
    ------
    ValueError
        If there is no message, a kind is unknown, or the records fail the
        measurement-set checks (the message names the record ``campaign:index``).
    """
    messages = list(messages)
    if not messages:
        raise ValueError('no Measurement records')
    labels = [f'{m.campaign_id}:{m.index}' for m in messages]
    kinds = []
    for label, message in zip(labels, messages):
        if message.kind not in _KIND_NAMES:
            raise ValueError(f'record {label}: kind {message.kind} is neither KIND_HOME (0) '
                             'nor KIND_POSE (1)')
        kinds.append(_KIND_NAMES[message.kind])
    return MeasurementSet.from_arrays(
        plane_z=_to_mm([m.plane_z for m in messages]),
        kind=kinds,
        legs=_to_mm([list(m.legs) for m in messages]).reshape(-1, 3),
        table_xy=_to_mm([[m.table_x, m.table_y] for m in messages]),
        labels=labels, comments=comments)


def _to_mm(metres):
    """Metres to millimetres, rounded to 1e-9 mm so that 1.015 m reads 1015.0 mm."""
    return np.round(np.asarray(metres, dtype=float) * MM_PER_M, MM_DECIMALS)


def measurement_messages(measurement_set, campaign_id, tilt=None, azimuth=None):
    """Return Measurement message dicts (m) for a measurement set (mm), in record order.

    Parameters
    ----------
    measurement_set : MeasurementSet
    campaign_id : str
    tilt, azimuth : array-like, shape (N,), optional
        Commanded focus-axis tilt and azimuth per record, rad (0 if omitted).
    """
    n = len(measurement_set)
    tilt = np.zeros(n) if tilt is None else np.asarray(tilt, dtype=float)
    azimuth = np.zeros(n) if azimuth is None else np.asarray(azimuth, dtype=float)
    return [{
        'campaign_id': campaign_id,
        'index': i,
        'kind': KIND_HOME if measurement_set.kind[i] == HOME else KIND_POSE,
        'plane_z': float(measurement_set.plane_z[i]) / MM_PER_M,
        'legs': [float(v) / MM_PER_M for v in measurement_set.legs[i]],
        'table_x': float(measurement_set.table_xy[i, 0]) / MM_PER_M,
        'table_y': float(measurement_set.table_xy[i, 1]) / MM_PER_M,
        'commanded_tilt': float(tilt[i]),
        'commanded_azimuth': float(azimuth[i]),
    } for i in range(n)]


def measurement_topics(reader):
    """Return the names of the bag's topics of type Measurement."""
    return [name for name, info in reader.topics.items() if info.type == MEASUREMENT_TYPE]


def read_measurements(bag_dir, campaign_id=None):
    """Read the measurement records of a bag as a :class:`MeasurementSet` (mm).

    Parameters
    ----------
    bag_dir : str or Path
        Bag directory.
    campaign_id : str, optional
        Keep only this campaign's records; all records (in bag order) if omitted.

    Returns
    -------
    MeasurementSet
        Labels ``campaign_id:index``; comments name the bag and its custom data.

    Raises
    ------
    BagError
        If the bag is unreadable, has no Measurement topic, or no record of
        the campaign; or the records do not form a valid measurement set.
    """
    with BagReader(bag_dir) as reader:
        topics = measurement_topics(reader)
        if not topics:
            found = {name: info.type for name, info in reader.topics.items()}
            raise BagError(f'{bag_dir}: no topic of type {MEASUREMENT_TYPE} (topics: {found})')
        decoded = [reader.decode(m) for m in reader.messages(topics)]
        custom = reader.custom_data
    if campaign_id is not None:
        decoded = [m for m in decoded if m.campaign_id == campaign_id]
    if not decoded:
        which = f' of campaign {campaign_id!r}' if campaign_id is not None else ''
        raise BagError(f'{bag_dir}: no measurement record{which}')
    comments = [f'bag: {bag_dir}'] + [f'{key}: {value}' for key, value in sorted(custom.items())]
    try:
        return measurement_set_from_messages(decoded, comments)
    except ValueError as exc:
        raise BagError(f'{bag_dir}: {exc}') from None


def campaigns(bag_dir):
    """Return ``{campaign_id: {'records': n, 'homes': h, 'poses': p}}`` in order of appearance."""
    out = {}
    with BagReader(bag_dir) as reader:
        for message in reader.messages(measurement_topics(reader)):
            record = reader.decode(message)
            entry = out.setdefault(record.campaign_id, {'records': 0, 'homes': 0, 'poses': 0})
            entry['records'] += 1
            entry['homes' if record.kind == KIND_HOME else 'poses'] += 1
    return out


def export_csv(bag_dir, path, campaign_id=None):
    """Write a bag's measurement records as a measurement-set CSV (mm); return the set."""
    measurement_set = read_measurements(bag_dir, campaign_id)
    measurement_set.to_csv(path)
    return measurement_set
