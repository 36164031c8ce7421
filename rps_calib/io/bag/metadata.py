"""``metadata.yaml`` of a rosbag2 bag directory, version 9 (ROS 2 Jazzy).

rosbag2 throws on a missing key, so :func:`build_metadata` always writes every
key in the order rosbag2 writes them::

    rosbag2_bagfile_information:
      version: 9
      storage_identifier: mcap
      duration: {nanoseconds: N}
      starting_time: {nanoseconds_since_epoch: T}     # earliest message
      message_count: M
      topics_with_message_count:
      - topic_metadata: {name, type, serialization_format,
                         offered_qos_profiles: [ {...} ], type_description_hash}
        message_count: K
      compression_format: ''
      compression_mode: ''
      relative_file_paths: [NAME_0.mcap]
      files:
      - {path: NAME_0.mcap, starting_time: {...}, duration: {...}, message_count: M}
      custom_data: {key: str, ...}     # null when empty, as rosbag2 writes it
      ros_distro: jazzy

An empty bag has ``starting_time`` = 2**63 - 1 and ``duration`` = 0, as rosbag2.
"""
import os
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from rps_calib.io.bag.errors import BagError
from rps_calib.io.bag.qos import profiles_from_value, profiles_to_list

VERSION = 9
STORAGE_IDENTIFIER = 'mcap'
ROS_DISTRO = 'jazzy'
#: starting_time of a bag with no message (time_point::max() in rosbag2).
NO_START = 2**63 - 1
_TOP = 'rosbag2_bagfile_information'
_KEYS = ('version', 'storage_identifier', 'duration', 'starting_time', 'message_count',
         'topics_with_message_count', 'compression_format', 'compression_mode',
         'relative_file_paths', 'files', 'custom_data', 'ros_distro')
_TOPIC_KEYS = ('name', 'type', 'serialization_format', 'offered_qos_profiles',
               'type_description_hash')
_FILE_KEYS = ('path', 'starting_time', 'duration', 'message_count')


@dataclass(frozen=True)
class TopicInfo:
    """One recorded topic.

    Attributes
    ----------
    name : str
        Topic name, e.g. ``/rps/measurements``.
    type : str
        ``pkg/msg/Type``; equals the MCAP schema name.
    serialization_format : str
        ``cdr``.
    offered_qos_profiles : tuple of QosProfile
        The publishers' offered profiles.
    type_description_hash : str
        RIHS01 hash, or ``''`` if unknown.
    message_count : int
        Messages on the topic.
    definition : str
        The schema text (``ros2msg``); ``''`` if not known.
    """

    name: str
    type: str
    serialization_format: str = 'cdr'
    offered_qos_profiles: tuple = ()
    type_description_hash: str = ''
    message_count: int = 0
    definition: str = field(default='', compare=False, repr=False)


def build_metadata(file_name, topics, starting_time, duration, custom_data=None):
    """Return the ``metadata.yaml`` mapping of a one-file MCAP bag.

    Parameters
    ----------
    file_name : str
        Name of the MCAP file in the bag directory (``NAME_0.mcap``).
    topics : list of TopicInfo
        In channel order, with message counts.
    starting_time : int
        Log time of the earliest message, ns since the epoch (ignored if no message).
    duration : int
        Latest minus earliest log time, ns.
    custom_data : dict of str to str, optional
        Free campaign metadata.
    """
    count = sum(t.message_count for t in topics)
    start = starting_time if count else NO_START
    duration = duration if count else 0
    custom = {str(k): str(v) for k, v in (custom_data or {}).items()} or None
    info = {
        'version': VERSION,
        'storage_identifier': STORAGE_IDENTIFIER,
        'duration': {'nanoseconds': int(duration)},
        'starting_time': {'nanoseconds_since_epoch': int(start)},
        'message_count': count,
        'topics_with_message_count': [
            {'topic_metadata': {
                'name': t.name,
                'type': t.type,
                'serialization_format': t.serialization_format,
                'offered_qos_profiles': profiles_to_list(t.offered_qos_profiles),
                'type_description_hash': t.type_description_hash,
            }, 'message_count': t.message_count}
            for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [file_name],
        'files': [{
            'path': file_name,
            'starting_time': {'nanoseconds_since_epoch': int(start)},
            'duration': {'nanoseconds': int(duration)},
            'message_count': count,
        }],
        'custom_data': custom,
        'ros_distro': ROS_DISTRO,
    }
    return {_TOP: info}


def dump_metadata(metadata):
    """Return the YAML text of a metadata mapping (key order kept)."""
    return yaml.safe_dump(metadata, sort_keys=False, default_flow_style=False)


def write_metadata(bag_dir, metadata):
    """Write ``bag_dir/metadata.yaml`` atomically (temporary file, fsync, rename)."""
    path = Path(bag_dir) / 'metadata.yaml'
    tmp = path.with_name('.metadata.yaml.tmp')
    with open(tmp, 'w') as stream:
        stream.write(dump_metadata(metadata))
        stream.flush()
        os.fsync(stream.fileno())
    os.replace(tmp, path)


def _require(mapping, keys, where):
    if not isinstance(mapping, dict):
        raise BagError(f'{where} must be a mapping, got {type(mapping).__name__}')
    missing = [k for k in keys if k not in mapping]
    if missing:
        raise BagError(f'{where} lacks key(s) {missing} (rosbag2 version {VERSION} '
                       'requires every key)')


def parse_metadata(text, source='metadata.yaml'):
    """Parse and check a version-9 ``metadata.yaml``.

    Returns
    -------
    info : dict
        The ``rosbag2_bagfile_information`` mapping.
    topics : list of TopicInfo
        One per entry of ``topics_with_message_count`` (definition left empty).

    Raises
    ------
    BagError
        If the YAML is malformed, a key is missing or a value has the wrong type.
    """
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise BagError(f'{source}: not valid YAML: {exc}') from None
    _require(document, (_TOP,), source)
    info = document[_TOP]
    _require(info, _KEYS, f'{source}: {_TOP}')
    if info['version'] != VERSION:
        raise BagError(f'{source}: version is {info["version"]!r}; only rosbag2 metadata '
                       f'version {VERSION} (Jazzy) is supported')
    if info['storage_identifier'] != STORAGE_IDENTIFIER:
        raise BagError(f'{source}: storage_identifier is {info["storage_identifier"]!r}, '
                       f'expected {STORAGE_IDENTIFIER!r}')
    if info['compression_mode'] not in ('', 'none', 'NONE'):
        raise BagError(f'{source}: compression_mode {info["compression_mode"]!r} '
                       'is not supported')
    _require(info['duration'], ('nanoseconds',), f'{source}: duration')
    _require(info['starting_time'], ('nanoseconds_since_epoch',), f'{source}: starting_time')
    if not isinstance(info['relative_file_paths'], list) or not info['relative_file_paths']:
        raise BagError(f'{source}: relative_file_paths must be a non-empty list')
    if not isinstance(info['files'], list):
        raise BagError(f'{source}: files must be a list')
    for index, entry in enumerate(info['files']):
        _require(entry, _FILE_KEYS, f'{source}: files[{index}]')
    if info['custom_data'] is not None and not isinstance(info['custom_data'], dict):
        raise BagError(f'{source}: custom_data must be a mapping or null')
    if not isinstance(info['topics_with_message_count'], list):
        raise BagError(f'{source}: topics_with_message_count must be a list')
    topics = []
    for index, entry in enumerate(info['topics_with_message_count']):
        where = f'{source}: topics_with_message_count[{index}]'
        _require(entry, ('topic_metadata', 'message_count'), where)
        meta = entry['topic_metadata']
        _require(meta, _TOPIC_KEYS, f'{where}.topic_metadata')
        try:
            profiles = profiles_from_value(meta['offered_qos_profiles'])
        except ValueError as exc:
            raise BagError(f'{where}.topic_metadata.offered_qos_profiles: {exc}') from None
        if not isinstance(entry['message_count'], int) or entry['message_count'] < 0:
            raise BagError(f'{where}.message_count must be an integer >= 0')
        topics.append(TopicInfo(
            name=meta['name'], type=meta['type'],
            serialization_format=meta['serialization_format'],
            offered_qos_profiles=profiles,
            type_description_hash=meta['type_description_hash'] or '',
            message_count=entry['message_count']))
    if not isinstance(info['message_count'], int) or \
            info['message_count'] != sum(t.message_count for t in topics):
        raise BagError(f'{source}: message_count {info["message_count"]!r} is not the sum '
                       'of the topics\' message counts')
    return info, topics


def read_metadata(bag_dir):
    """Read and check ``bag_dir/metadata.yaml``; see :func:`parse_metadata`.

    Raises
    ------
    BagError
        If the directory or the file is missing, or the file is invalid.
    """
    bag_dir = Path(bag_dir)
    if not bag_dir.is_dir():
        raise BagError(f'{bag_dir}: not a bag directory')
    path = bag_dir / 'metadata.yaml'
    if not path.is_file():
        raise BagError(f'{path} is missing (a recording that did not finish? '
                       f'run: rps-calib bag recover {bag_dir})')
    return parse_metadata(path.read_text(), str(path))
