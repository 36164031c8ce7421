"""Rebuild a valid bag from one whose recording was killed before it closed.

An MCAP file cut short has no summary and no footer, so seeking readers
refuse it; its complete chunks are still readable in file order.  The
recorder flushes (closes and fsyncs) a chunk after every measurement, so all
records but the one being written when it died are in complete chunks.

:func:`recover_bag` reads the file in order with a non-seeking MCAP reader,
keeps every record of every complete, CRC-valid chunk (schemas, channels with
their QoS and type-hash metadata, messages, and the ``rps_calib`` campaign
metadata), stops at the first truncated or corrupt record, and writes a new
MCAP file (with indexes and summary) and ``metadata.yaml``.  The damaged
original is kept beside it as ``<file>.truncated``; nothing is deleted.
"""
import os
import shutil
import struct
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from rps_calib.io.bag.errors import BagError
from rps_calib.io.bag.metadata import read_metadata
from rps_calib.io.bag.qos import profiles_from_value
from rps_calib.io.bag.reader import BagReader
from rps_calib.io.bag.writer import CUSTOM_DATA_RECORD, BagWriter

_READ_ERRORS = (McapError, struct.error, ValueError, EOFError, OSError, UnicodeDecodeError,
                IndexError, KeyError)


@dataclass
class RecoveryReport:
    """What :func:`recover_bag` found and kept.

    Attributes
    ----------
    bag_dir : Path
        The recovered bag directory.
    source : Path
        The MCAP file read.
    kept : int
        Messages kept.
    per_topic : dict of str to int
        Messages kept per topic.
    was_complete : bool
        The source had its summary and a valid ``metadata.yaml``: nothing was rewritten.
    dropped_bytes : int
        Bytes after the last complete record (a truncated chunk), not recoverable.
    backup : Path or None
        Where the damaged original was moved.
    problem : str
        Why reading stopped before the end of the file ('' if it did not).
    """

    bag_dir: Path
    source: Path
    kept: int
    per_topic: dict = field(default_factory=dict)
    was_complete: bool = False
    dropped_bytes: int = 0
    backup: Path = None
    problem: str = ''

    def summary(self):
        """One line for people: how many messages were kept and what was lost."""
        topics = ', '.join(f'{t}: {n}' for t, n in self.per_topic.items()) or 'no topic'
        if self.was_complete:
            return f'{self.bag_dir}: bag is complete, {self.kept} messages ({topics}); unchanged'
        text = f'{self.bag_dir}: kept {self.kept} messages ({topics}) from {self.source.name}'
        if self.dropped_bytes:
            text += f'; dropped a truncated tail of {self.dropped_bytes} bytes ({self.problem})'
        if self.backup:
            text += f'; original kept as {self.backup.name}'
        return text


def _source_file(bag_dir):
    try:
        info, _ = read_metadata(bag_dir)
        candidate = bag_dir / Path(info['relative_file_paths'][0]).name
        if candidate.is_file():
            return candidate
    except BagError:
        pass
    files = sorted(bag_dir.glob('*.mcap'))
    if not files:
        raise BagError(f'{bag_dir}: no .mcap file to recover')
    if len(files) > 1:
        raise BagError(f'{bag_dir}: several .mcap files {[f.name for f in files]}; '
                       'split bags are not supported')
    return files[0]


def _scan(path):
    """Return (records in file order, end offset of the last good record, problem)."""
    records = []
    good_end = 0
    problem = ''
    size = path.stat().st_size
    with open(path, 'rb') as stream:
        reader = StreamReader(stream, skip_magic=False, emit_chunks=True, validate_crcs=False,
                              record_size_limit=size)
        iterator = iter(reader.records)
        while True:
            try:
                record = next(iterator)
                if isinstance(record, Chunk):
                    inner = breakup_chunk(record, validate_crc=record.uncompressed_crc != 0)
                else:
                    inner = [record]
            except StopIteration:
                break
            except _READ_ERRORS as exc:
                problem = f'{type(exc).__name__}: {exc}' if str(exc) else type(exc).__name__
                break
            records.extend(inner)
            good_end = stream.tell()
            if isinstance(record, (DataEnd, Footer)):
                good_end = size
                if isinstance(record, Footer):
                    break
    if good_end == 0 and not records:
        raise BagError(f'{path}: holds no complete MCAP record ({problem})')
    return records, max(0, size - good_end), problem


def recover_bag(bag_dir, output=None):
    """Rebuild a bag (MCAP file and ``metadata.yaml``) from a truncated recording.

    Parameters
    ----------
    bag_dir : str or Path
        The damaged bag directory (``metadata.yaml`` may be missing).
    output : str or Path, optional
        Write the recovered bag to this new directory and leave ``bag_dir``
        untouched; by default ``bag_dir`` is repaired in place and the
        damaged file is kept as ``<file>.truncated``.

    Returns
    -------
    RecoveryReport

    Raises
    ------
    BagError
        If there is no MCAP file, or it is not MCAP at all.
    """
    bag_dir = Path(bag_dir)
    if not bag_dir.is_dir():
        raise BagError(f'{bag_dir}: not a bag directory')
    source = _source_file(bag_dir)
    if output is None:
        try:
            with BagReader(bag_dir) as reader:
                counts = {name: t.message_count for name, t in reader.topics.items()}
            return RecoveryReport(bag_dir, source, sum(counts.values()), counts,
                                  was_complete=True)
        except BagError:
            pass
    target = Path(output) if output is not None else bag_dir
    if output is not None and target.exists():
        raise BagError(f'{target} exists; choose a new directory for the recovered bag')
    records, dropped, problem = _scan(source)
    staging = target.parent / f'.{target.name}.recovering' / target.name
    shutil.rmtree(staging.parent, ignore_errors=True)
    try:
        report = _rewrite(records, staging, source, dropped, problem)
        if output is not None:
            os.replace(staging, target)
        else:
            report.backup = _keep_aside(source)
            if (bag_dir / 'metadata.yaml').exists():
                _keep_aside(bag_dir / 'metadata.yaml')
            for item in staging.iterdir():
                os.replace(item, bag_dir / item.name)
    finally:
        shutil.rmtree(staging.parent, ignore_errors=True)
    report.bag_dir = target
    return report


def _keep_aside(path):
    """Rename ``path`` to ``path.truncated`` (numbered if taken) and return the new path."""
    backup = path.with_name(path.name + '.truncated')
    number = 1
    while backup.exists():
        backup = path.with_name(f'{path.name}.truncated.{number}')
        number += 1
    os.replace(path, backup)
    return backup


def _rewrite(records, staging, source, dropped, problem):
    schemas = {}
    channels = {}
    custom = {}
    complete_custom = None
    kept = {}
    with BagWriter(staging) as writer:
        for record in records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                if record.id in channels:
                    continue
                schema = schemas.get(record.schema_id)
                if schema is None or schema.encoding != 'ros2msg':
                    continue
                channels[record.id] = record.topic
                try:
                    profiles = profiles_from_value(record.metadata.get('offered_qos_profiles', ''))
                except ValueError as exc:
                    raise BagError(f'{source}: channel {record.topic}: {exc}') from None
                writer.add_topic(record.topic, schema.name, profiles,
                                 definition=schema.data.decode(),
                                 type_hash=record.metadata.get('topic_type_hash', ''))
                kept.setdefault(record.topic, 0)
            elif isinstance(record, Message) and record.channel_id in channels:
                topic = channels[record.channel_id]
                writer.write(topic, record.data, record.log_time, record.publish_time,
                             record.sequence)
                kept[topic] += 1
            elif isinstance(record, Metadata) and record.name == CUSTOM_DATA_RECORD:
                custom.update(record.metadata)
            elif isinstance(record, Metadata) and record.name == 'rosbag2':
                complete_custom = _custom_from_rosbag2(record)
        custom_data = complete_custom if complete_custom is not None else custom
        if custom_data:
            writer.set_custom_data(custom_data)
    return RecoveryReport(staging, source, sum(kept.values()), kept, dropped_bytes=dropped,
                          problem=problem)


def _custom_from_rosbag2(record):
    try:
        info = yaml.safe_load(record.metadata.get('serialized_metadata', '')) or {}
        return dict(info.get('custom_data') or {})
    except (yaml.YAMLError, AttributeError, TypeError, ValueError):
        return None
