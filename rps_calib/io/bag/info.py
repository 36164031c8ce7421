"""Summaries of bags for people (``rps-calib bag info``) and scripts (JSON)."""
from datetime import datetime, timezone

from rps_calib.io.bag.campaign import campaigns, measurement_topics
from rps_calib.io.bag.reader import BagReader


def _iso(ns):
    return datetime.fromtimestamp(ns / 1e9, tz=timezone.utc).isoformat(timespec='milliseconds')


def bag_info(bag_dir):
    """Return a JSON-ready summary of a bag.

    Keys: ``path``, ``file``, ``size_bytes``, ``storage``, ``ros_distro``,
    ``message_count``, ``start_ns``, ``start`` (ISO 8601, UTC), ``duration_s``,
    ``topics`` (list of name, type, count, qos, type_hash), ``custom_data`` and
    ``campaigns`` (``{id: {records, homes, poses}}`` from the Measurement topic).

    Raises
    ------
    BagError
        If the bag cannot be read (see :class:`~rps_calib.io.bag.reader.BagReader`).
    """
    with BagReader(bag_dir) as reader:
        info = {
            'path': str(reader.bag_dir),
            'file': reader.path.name,
            'size_bytes': reader.path.stat().st_size,
            'storage': reader.info['storage_identifier'],
            'ros_distro': reader.info['ros_distro'],
            'message_count': reader.message_count,
            'start_ns': reader.starting_time if reader.message_count else None,
            'start': _iso(reader.starting_time) if reader.message_count else None,
            'duration_s': reader.duration / 1e9,
            'topics': [{
                'name': t.name, 'type': t.type, 'count': t.message_count,
                'qos': [p.to_dict() for p in t.offered_qos_profiles],
                'type_hash': t.type_description_hash,
            } for t in reader.topics.values()],
            'custom_data': reader.custom_data,
        }
        has_measurements = bool(measurement_topics(reader))
    info['campaigns'] = campaigns(bag_dir) if has_measurements else {}
    return info


def format_info(info):
    """Return the text of ``rps-calib bag info`` for a :func:`bag_info` summary."""
    lines = [
        f'Bag:           {info["path"]}',
        f'File:          {info["file"]} ({info["size_bytes"]} bytes, storage '
        f'{info["storage"]}, ROS {info["ros_distro"]})',
        f'Messages:      {info["message_count"]}',
        f'Start:         {info["start"] or "-"}',
        f'Duration:      {info["duration_s"]:.3f} s',
        'Topics:',
    ]
    width = max([len(t['name']) for t in info['topics']] + [5])
    for topic in info['topics']:
        qos = '; '.join(_qos_text(q) for q in topic['qos']) or 'no QoS'
        lines.append(f'  {topic["name"]:<{width}}  {topic["count"]:>6}  {topic["type"]}  [{qos}]')
    if info['custom_data']:
        lines.append('Campaign metadata:')
        lines.extend(f'  {key}: {value}' for key, value in sorted(info['custom_data'].items()))
    if info['campaigns']:
        lines.append('Campaigns:')
        for name, entry in info['campaigns'].items():
            lines.append(f'  {name or "(no id)"}: {entry["records"]} records '
                         f'({entry["homes"]} home, {entry["poses"]} pose)')
    return '\n'.join(lines)


def _qos_text(mapping):
    return (f'{mapping["reliability"]}, {mapping["durability"]}, '
            f'{mapping["history"]} {mapping["depth"]}')
