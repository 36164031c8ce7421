"""Write rosbag2-compatible MCAP bag directories (rosbag2 Jazzy, storage ``mcap``).

A bag ``NAME/`` holds ``NAME_0.mcap`` and ``metadata.yaml``.  The MCAP file has
profile ``ros2``; one schema per type (name ``pkg/msg/Type``, encoding
``ros2msg``, data from :func:`~rps_calib.io.bag.definitions.message_definition`);
one channel per topic with message encoding ``cdr`` and the channel metadata
``offered_qos_profiles`` (YAML, see :mod:`rps_calib.io.bag.qos`) and
``topic_type_hash`` (RIHS01); messages with ``log_time`` = receive time and
``publish_time`` = send time in ns; chunks with message indexes and a summary;
on close an MCAP metadata record ``rosbag2`` with ``serialized_metadata``, as
rosbag2 writes it.  Messages are stored as the CDR bytes given, never re-encoded.

Crash safety: :meth:`BagWriter.flush` closes the open chunk, writes it with its
message indexes and fsyncs the file, so everything written before the last
flush survives a SIGKILL and :func:`rps_calib.io.bag.recover.recover_bag`
rebuilds it.  Campaign metadata (``custom_data``) is also written as MCAP
metadata records named ``rps_calib`` as soon as it is set, so that a recovered
bag keeps it.
"""
import os
import time
from pathlib import Path

import mcap
from mcap.writer import CompressionType, Writer

from rps_calib.io.bag.definitions import (message_definition, normalize_type_name,
                                          type_description_hash)
from rps_calib.io.bag.errors import BagError
from rps_calib.io.bag.metadata import TopicInfo, build_metadata, dump_metadata, write_metadata
from rps_calib.io.bag.qos import DEFAULT, profiles_to_yaml

#: MCAP metadata record holding the campaign's custom_data.
CUSTOM_DATA_RECORD = 'rps_calib'
LIBRARY = f'rps_calib (python mcap {mcap.__version__})'


def mcap_file_name(bag_dir):
    """Return the MCAP file name rosbag2 uses for the first file of a bag."""
    return f'{Path(bag_dir).name}_0.mcap'


class BagWriter:
    """Writer of one bag directory.

    Parameters
    ----------
    bag_dir : str or Path
        The bag directory to create; must not exist or be empty.
    custom_data : dict of str to str, optional
        Campaign metadata for ``metadata.yaml`` ``custom_data``.
    chunk_size : int
        Bytes after which a chunk is closed automatically (flush for durability).

    Examples
    --------
    >>> with BagWriter(tmp / 'run') as bag:               # doctest: +SKIP
    ...     bag.add_topic('/flag', 'std_msgs/msg/Bool', [LATCHED])
    ...     bag.write('/flag', b'\\x00\\x01\\x00\\x00\\x01', log_time=10**18)
    """

    def __init__(self, bag_dir, custom_data=None, chunk_size=64 * 1024):
        self.bag_dir = Path(bag_dir)
        if self.bag_dir.exists() and (not self.bag_dir.is_dir() or any(self.bag_dir.iterdir())):
            raise BagError(f'{self.bag_dir} exists and is not an empty directory; '
                           'choose another bag name')
        if chunk_size < 1:
            raise ValueError(f'chunk_size must be >= 1 byte, got {chunk_size}')
        self.bag_dir.mkdir(parents=True, exist_ok=True)
        self.file_name = mcap_file_name(self.bag_dir)
        self._stream = open(self.bag_dir / self.file_name, 'xb')
        self._writer = Writer(self._stream, chunk_size=chunk_size,
                              compression=CompressionType.NONE)
        self._writer.start(profile='ros2', library=LIBRARY)
        self._schemas = {}
        self._channels = {}
        self._topics = {}
        self._counts = {}
        self._first = None
        self._last = None
        self._custom = {}
        self._closed = False
        if custom_data:
            self.set_custom_data(custom_data)
        self.flush()

    @property
    def topics(self):
        """Dict of topic name to :class:`TopicInfo` with the current message counts."""
        return {name: _with_count(info, self._counts[name]) for name, info in self._topics.items()}

    @property
    def message_count(self):
        """Messages written so far."""
        return sum(self._counts.values())

    def set_custom_data(self, values):
        """Add or replace campaign metadata entries (strings) and write them at once."""
        self._check_open()
        update = {str(k): str(v) for k, v in dict(values).items()}
        self._custom.update(update)
        self._writer.add_metadata(CUSTOM_DATA_RECORD, dict(self._custom))

    def add_topic(self, name, type_name, offered_qos_profiles=(DEFAULT,), definition=None,
                  type_hash=None):
        """Register a topic (schema if new, and channel with QoS and type hash).

        Parameters
        ----------
        name : str
            Absolute topic name.
        type_name : str
            ``pkg/msg/Type`` or ``pkg/Type``.
        offered_qos_profiles : sequence of QosProfile
            Profiles offered by the topic's publishers.
        definition : str, optional
            Schema text; looked up in the installed packages if omitted.
        type_hash : str, optional
            RIHS01 hash; looked up in the installed packages if omitted.

        Raises
        ------
        BagError
            If the topic is already registered with another type.
        DefinitionNotFoundError
            If the definition or hash must be looked up and is not installed.
        """
        self._check_open()
        if not isinstance(name, str) or not name.startswith('/'):
            raise ValueError(f'topic name must be absolute (start with /), got {name!r}')
        type_name = normalize_type_name(type_name)
        if name in self._topics:
            if self._topics[name].type != type_name:
                raise BagError(f'topic {name} is already recorded as {self._topics[name].type}, '
                               f'not {type_name}')
            return
        if definition is None:
            definition = message_definition(type_name)
        if type_hash is None:
            type_hash = type_description_hash(type_name)
        profiles = tuple(offered_qos_profiles)
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding='ros2msg', data=definition.encode())
        self._channels[name] = self._writer.register_channel(
            topic=name, message_encoding='cdr', schema_id=self._schemas[type_name],
            metadata={'offered_qos_profiles': profiles_to_yaml(profiles),
                      'topic_type_hash': type_hash})
        self._topics[name] = TopicInfo(name=name, type=type_name, offered_qos_profiles=profiles,
                                       type_description_hash=type_hash,
                                       definition=definition)
        self._counts[name] = 0

    def write(self, topic, data, log_time=None, publish_time=None, sequence=0, sync=False):
        """Append one serialized message.

        Parameters
        ----------
        topic : str
            A registered topic.
        data : bytes
            The CDR-serialized message, stored as is.
        log_time : int, optional
            Receive time, ns since the epoch; now if omitted.
        publish_time : int, optional
            Send time, ns; ``log_time`` if omitted.
        sequence : int
            Publisher sequence number (kept modulo 2**32).
        sync : bool
            Flush and fsync after this message (per-record durability).
        """
        self._check_open()
        if topic not in self._channels:
            raise BagError(f'topic {topic} was not added to the bag (call add_topic first)')
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise TypeError(f'message data must be bytes, got {type(data).__name__}')
        log_time = time.time_ns() if log_time is None else int(log_time)
        publish_time = log_time if publish_time is None else int(publish_time)
        if log_time < 0 or publish_time < 0:
            raise ValueError('log_time and publish_time must be >= 0 ns')
        self._writer.add_message(channel_id=self._channels[topic], log_time=log_time,
                                 data=bytes(data), publish_time=publish_time,
                                 sequence=int(sequence) % 2**32)
        self._counts[topic] += 1
        self._first = log_time if self._first is None else min(self._first, log_time)
        self._last = log_time if self._last is None else max(self._last, log_time)
        if sync:
            self.flush()

    def flush(self):
        """Write the open chunk with its indexes and fsync the file."""
        self._check_open()
        self._writer.flush()
        os.fsync(self._stream.fileno())

    def metadata(self):
        """Return the ``metadata.yaml`` mapping for what was written so far."""
        first = self._first or 0
        return build_metadata(self.file_name, list(self.topics.values()), first,
                              (self._last or 0) - first, self._custom)

    def close(self):
        """Write the summary, the ``rosbag2`` metadata record and ``metadata.yaml``."""
        if self._closed:
            return
        metadata = self.metadata()
        self._writer.flush()
        self._writer.add_metadata(
            'rosbag2', {'serialized_metadata': dump_metadata(
                metadata['rosbag2_bagfile_information'])})
        self._writer.finish()
        self._stream.flush()
        os.fsync(self._stream.fileno())
        self._stream.close()
        self._closed = True
        write_metadata(self.bag_dir, metadata)

    def _check_open(self):
        if self._closed:
            raise BagError(f'bag {self.bag_dir} is closed')

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def _with_count(info, count):
    return TopicInfo(info.name, info.type, info.serialization_format,
                     info.offered_qos_profiles, info.type_description_hash, count,
                     info.definition)
