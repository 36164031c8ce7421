"""Read bag directories written by :class:`~rps_calib.io.bag.writer.BagWriter` or rosbag2.

:class:`BagReader` checks what other tools silently trip on before it yields
anything: every ``metadata.yaml`` key is present; the MCAP file has its
summary (a killed recording has none: ``rps-calib bag recover DIR``); every
topic of ``metadata.yaml`` has a channel whose schema name equals its ``type``
and whose ``offered_qos_profiles`` and ``topic_type_hash`` equal the metadata's;
and the message counts agree.  A mismatch raises :class:`BagError` naming the
topic and the field (the rosbags reader would return zero messages instead).
"""
from dataclasses import dataclass
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader

from rps_calib.io.bag.codec import decode
from rps_calib.io.bag.errors import BagError
from rps_calib.io.bag.metadata import TopicInfo, read_metadata
from rps_calib.io.bag.qos import profiles_from_value


@dataclass(frozen=True)
class BagMessage:
    """One stored message.

    Attributes
    ----------
    topic : str
        Topic name.
    type : str
        ``pkg/msg/Type``.
    log_time : int
        Receive time, ns since the epoch.
    publish_time : int
        Send time, ns since the epoch.
    sequence : int
        Publisher sequence number (0 if unknown).
    data : bytes
        The CDR bytes as recorded.
    """

    topic: str
    type: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes


def is_bag_dir(path):
    """Return True if ``path`` is a directory holding ``metadata.yaml`` or an ``.mcap`` file."""
    path = Path(path)
    return path.is_dir() and ((path / 'metadata.yaml').is_file() or any(path.glob('*.mcap')))


class BagReader:
    """Reader of one bag directory (one MCAP file, metadata version 9).

    Parameters
    ----------
    bag_dir : str or Path
        The bag directory.

    Attributes
    ----------
    bag_dir : Path
    info : dict
        The ``rosbag2_bagfile_information`` mapping.
    topics : dict of str to TopicInfo
        Topics in channel order, with definitions and counts.

    Raises
    ------
    BagError
        If the bag is incomplete or inconsistent (see the module docstring).
    """

    def __init__(self, bag_dir):
        self.bag_dir = Path(bag_dir)
        self.info, listed = read_metadata(self.bag_dir)
        if len(self.info['relative_file_paths']) != 1:
            raise BagError(f'{self.bag_dir}: split bags ({len(self.info["relative_file_paths"])} '
                           'files) are not supported')
        self.path = self.bag_dir / Path(self.info['relative_file_paths'][0]).name
        if not self.path.is_file():
            raise BagError(f'{self.path} is missing (listed in relative_file_paths)')
        self._stream = open(self.path, 'rb')
        try:
            self._reader = make_reader(self._stream)
            summary = self._read_summary()
            self.topics = self._check_topics(listed, summary)
        except BaseException:
            self._stream.close()
            raise
        self._summary = summary

    def _read_summary(self):
        try:
            self._reader.get_header()
            summary = self._reader.get_summary()
        except (McapError, ValueError, EOFError) as exc:
            raise BagError(f'{self.path}: not a complete MCAP file ({exc}); a recording killed '
                           f'before it closed can be rebuilt with: rps-calib bag recover '
                           f'{self.bag_dir}') from None
        if summary is None or summary.statistics is None:
            raise BagError(f'{self.path}: MCAP file has no summary; run: rps-calib bag recover '
                           f'{self.bag_dir}')
        if summary.statistics.message_count and not any(
                c.message_index_offsets for c in summary.chunk_indexes):
            raise BagError(f'{self.path}: MCAP file has no message indexes; run: rps-calib bag '
                           f'recover {self.bag_dir}')
        return summary

    def _check_topics(self, listed, summary):
        channels = {c.topic: c for c in summary.channels.values()}
        counts = summary.statistics.channel_message_counts
        topics = {}
        for info in listed:
            where = f'{self.bag_dir}: topic {info.name}'
            channel = channels.get(info.name)
            if channel is None:
                raise BagError(f'{where} is in metadata.yaml but has no channel in {self.path}')
            schema = summary.schemas.get(channel.schema_id)
            if schema is None or schema.name != info.type:
                raise BagError(f'{where}: metadata.yaml type {info.type!r} differs from the '
                               f'MCAP schema name {getattr(schema, "name", None)!r}')
            if schema.encoding != 'ros2msg':
                raise BagError(f'{where}: schema encoding {schema.encoding!r}, expected ros2msg')
            if channel.message_encoding != info.serialization_format or \
                    info.serialization_format != 'cdr':
                raise BagError(f'{where}: serialization format {channel.message_encoding!r} '
                               f'(metadata.yaml {info.serialization_format!r}), expected cdr')
            try:
                channel_qos = profiles_from_value(channel.metadata.get('offered_qos_profiles', ''))
            except ValueError as exc:
                raise BagError(f'{where}: channel offered_qos_profiles: {exc}') from None
            if channel_qos != info.offered_qos_profiles:
                raise BagError(f'{where}: offered_qos_profiles in metadata.yaml differ from the '
                               'MCAP channel metadata')
            channel_hash = channel.metadata.get('topic_type_hash', '')
            if channel_hash != info.type_description_hash:
                raise BagError(f'{where}: type_description_hash {info.type_description_hash!r} '
                               f'differs from the channel topic_type_hash {channel_hash!r}')
            if counts.get(channel.id, 0) != info.message_count:
                raise BagError(f'{where}: metadata.yaml counts {info.message_count} messages, '
                               f'the MCAP file {counts.get(channel.id, 0)}')
            topics[info.name] = TopicInfo(
                info.name, info.type, info.serialization_format, info.offered_qos_profiles,
                info.type_description_hash, info.message_count, schema.data.decode())
        extra = sorted(set(channels) - set(topics))
        if extra:
            raise BagError(f'{self.bag_dir}: channels {extra} are not in metadata.yaml')
        return topics

    @property
    def message_count(self):
        """Number of messages in the bag."""
        return self.info['message_count']

    @property
    def starting_time(self):
        """Log time of the earliest message, ns (2**63 - 1 for an empty bag)."""
        return self.info['starting_time']['nanoseconds_since_epoch']

    @property
    def duration(self):
        """Latest minus earliest log time, ns."""
        return self.info['duration']['nanoseconds']

    @property
    def custom_data(self):
        """Campaign metadata (dict of str to str; empty if none)."""
        return dict(self.info['custom_data'] or {})

    def messages(self, topics=None):
        """Yield :class:`BagMessage` in log-time order (file order for equal times).

        Parameters
        ----------
        topics : iterable of str, optional
            Only these topics; all if omitted.

        Raises
        ------
        BagError
            If a requested topic is not in the bag.
        """
        if topics is not None:
            topics = list(topics)
            unknown = [t for t in topics if t not in self.topics]
            if unknown:
                raise BagError(f'{self.bag_dir}: no topic(s) {unknown}; the bag has '
                               f'{sorted(self.topics)}')
        try:
            for schema, channel, message in self._reader.iter_messages(topics=topics):
                yield BagMessage(channel.topic, schema.name, message.log_time,
                                 message.publish_time, message.sequence, bytes(message.data))
        except (McapError, ValueError) as exc:
            raise BagError(f'{self.path}: unreadable chunk ({exc}); run: rps-calib bag recover '
                           f'{self.bag_dir}') from None

    def decode(self, message):
        """Decode a :class:`BagMessage` with the bag's own schema text."""
        return decode(message.type, message.data, self.topics[message.topic].definition)

    def close(self):
        """Close the MCAP file."""
        self._stream.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
