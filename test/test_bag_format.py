"""Bags as rosbag2 (Jazzy, storage mcap) writes them: checked with mcap, rosbags and our reader.

Every bag here is written with :class:`rps_calib.io.bag.BagWriter` to ``tmp_path`` and read
back three ways: the ``mcap`` library (raw records), ``rosbags`` (the independent reader,
with a typestore built from the definitions embedded in the bag) and
:class:`rps_calib.io.bag.BagReader`.
"""
from mcap.reader import make_reader
import pytest
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability, QosHistory, QosReliability
import yaml

from rps_calib.io.bag import BagError, BagReader, BagWriter, DEFAULT, LATCHED, QosProfile
from rps_calib.io.bag.codec import encode
from rps_calib.io.bag.definitions import (DELIMITER, find_interface_file, message_definition,
                                          type_description_hash)
from rps_calib.io.bag.qos import INFINITE, profiles_to_yaml

START = 1_767_225_600_000_000_000  # 2026-01-01T00:00:00Z, ns
JOINT_STATE = 'sensor_msgs/msg/JointState'
BOOL = 'std_msgs/msg/Bool'
METADATA_KEYS = ['version', 'storage_identifier', 'duration', 'starting_time', 'message_count',
                 'topics_with_message_count', 'compression_format', 'compression_mode',
                 'relative_file_paths', 'files', 'custom_data', 'ros_distro']


def joint_state(i):
    return {'header': {'stamp': {'sec': 100 + i, 'nanosec': 1000 * i}, 'frame_id': 'base'},
            'name': ['leg1', 'leg2', 'leg3', 'table_x', 'table_y'],
            'position': [0.8 + i * 1e-3, 0.81, 0.82, -0.01 * i, 0.02],
            'velocity': [], 'effort': []}


@pytest.fixture
def sample(tmp_path):
    """A bag with a latched Bool topic and a JointState stream, and what was written."""
    bag_dir = tmp_path / 'campaign_a'
    written = []
    with BagWriter(bag_dir, custom_data={'campaign': 'A', 'machine': 'seed 7'}) as writer:
        writer.add_topic('/rps/probe/contact', BOOL, [LATCHED])
        writer.add_topic('/joint_states', JOINT_STATE, [DEFAULT])
        for i in range(12):
            log_time = START + i * 50_000_000 + (7 if i % 3 else 0)
            if i % 4 == 0:
                data = encode(BOOL, {'data': i % 8 == 0})
                writer.write('/rps/probe/contact', data, log_time, log_time - 11, sequence=i)
                written.append(('/rps/probe/contact', log_time, log_time - 11, i, data))
            data = encode(JOINT_STATE, joint_state(i))
            writer.write('/joint_states', data, log_time + 1, log_time - 5, sequence=100 + i)
            written.append(('/joint_states', log_time + 1, log_time - 5, 100 + i, data))
    return bag_dir, written


def test_directory_layout_and_metadata_has_every_key(sample):
    bag_dir, written = sample
    assert sorted(p.name for p in bag_dir.iterdir()) == ['campaign_a_0.mcap', 'metadata.yaml']
    info = yaml.safe_load((bag_dir / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert list(info) == METADATA_KEYS
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy'
    assert info['compression_format'] == '' and info['compression_mode'] == ''
    assert info['relative_file_paths'] == ['campaign_a_0.mcap']
    times = [w[1] for w in written]
    assert info['starting_time']['nanoseconds_since_epoch'] == min(times)
    assert info['duration']['nanoseconds'] == max(times) - min(times)
    assert info['message_count'] == len(written)
    assert info['files'] == [{'path': 'campaign_a_0.mcap',
                              'starting_time': {'nanoseconds_since_epoch': min(times)},
                              'duration': {'nanoseconds': max(times) - min(times)},
                              'message_count': len(written)}]
    assert info['custom_data'] == {'campaign': 'A', 'machine': 'seed 7'}
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    contact = topics['/rps/probe/contact']
    assert list(contact['topic_metadata']) == ['name', 'type', 'serialization_format',
                                               'offered_qos_profiles', 'type_description_hash']
    assert contact['message_count'] == 3
    assert contact['topic_metadata']['type'] == BOOL
    assert contact['topic_metadata']['serialization_format'] == 'cdr'
    assert contact['topic_metadata']['type_description_hash'] == type_description_hash(BOOL)
    assert contact['topic_metadata']['offered_qos_profiles'] == [{
        'history': 'keep_last', 'depth': 1, 'reliability': 'reliable',
        'durability': 'transient_local',
        'deadline': {'sec': 9223372036, 'nsec': 854775807},
        'lifespan': {'sec': 9223372036, 'nsec': 854775807},
        'liveliness': 'automatic',
        'liveliness_lease_duration': {'sec': 9223372036, 'nsec': 854775807},
        'avoid_ros_namespace_conventions': False}]
    assert topics['/joint_states']['message_count'] == 12


def test_mcap_records_are_what_rosbag2_writes(sample):
    bag_dir, written = sample
    with open(bag_dir / 'campaign_a_0.mcap', 'rb') as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == {BOOL, JOINT_STATE}
        for name, schema in schemas.items():
            assert schema.encoding == 'ros2msg'
            assert schema.data.decode() == message_definition(name)
        channels = {c.topic: c for c in summary.channels.values()}
        assert channels['/rps/probe/contact'].message_encoding == 'cdr'
        assert channels['/rps/probe/contact'].metadata == {
            'offered_qos_profiles': profiles_to_yaml([LATCHED]),
            'topic_type_hash': type_description_hash(BOOL)}
        assert channels['/joint_states'].metadata['topic_type_hash'] == \
            type_description_hash(JOINT_STATE)
        assert all(c.message_index_offsets for c in summary.chunk_indexes)
        got = [(c.topic, m.log_time, m.publish_time, m.sequence, m.data)
               for _, c, m in reader.iter_messages(log_time_order=False)]
        assert sorted(got) == sorted(written)
        assert {m.name for m in reader.iter_metadata()} >= {'rosbag2', 'rps_calib'}


def test_schema_text_appends_each_dependency_once_after_80_equals():
    text = message_definition(JOINT_STATE)
    parts = text.split('\n' + DELIMITER)
    assert len(DELIMITER) == 81 and DELIMITER == '=' * 80 + '\n'
    msg_file = find_interface_file(JOINT_STATE, '.msg')
    assert parts[0] == msg_file.read_text()
    assert parts[2].split('\n', 1)[1] == \
        find_interface_file('builtin_interfaces/msg/Time', '.msg').read_text()
    headers = [p.split('\n', 1)[0] for p in parts[1:]]
    assert headers == ['MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']
    assert 'std_msgs/Header header' in parts[0]
    assert 'builtin_interfaces/Time stamp' in parts[1]
    assert '# ' in parts[0], 'rosbag2 keeps the .msg text as is, comments included'


def test_rosbags_reads_every_field_and_stamp(sample):
    bag_dir, written = sample
    with AnyReader([bag_dir]) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == {
            '/rps/probe/contact': 3, '/joint_states': 12}
        for connection in reader.connections:
            assert connection.digest == type_description_hash(connection.msgtype)
        got = []
        for connection, timestamp, raw in reader.messages():
            message = reader.deserialize(raw, connection.msgtype)
            got.append((connection.topic, timestamp, raw, message))
    assert len(got) == len(written)
    expected = {(w[0], w[1]): w for w in written}
    for topic, timestamp, raw, message in got:
        assert raw == expected[(topic, timestamp)][4]
        if topic == '/joint_states':
            i = round((timestamp - 1 - START) / 50_000_000)
            ref = joint_state(i)
            assert message.header.stamp.sec == ref['header']['stamp']['sec']
            assert message.header.stamp.nanosec == ref['header']['stamp']['nanosec']
            assert message.header.frame_id == 'base'
            assert message.name == ref['name']
            assert list(message.position) == ref['position']
        else:
            i = round((timestamp - START) / 50_000_000)
            assert message.data == (i % 8 == 0)


def test_rosbags_qos_of_the_latched_topic_round_trips(sample):
    bag_dir, _ = sample
    with AnyReader([bag_dir]) as reader:
        contact = next(c for c in reader.connections if c.topic == '/rps/probe/contact')
        (qos,) = contact.ext.offered_qos_profiles
    assert qos.history == QosHistory.KEEP_LAST and qos.depth == 1
    assert qos.reliability == QosReliability.RELIABLE
    assert qos.durability == QosDurability.TRANSIENT_LOCAL
    assert (qos.deadline.sec, qos.deadline.nsec) == INFINITE


def test_our_reader_returns_every_field_in_log_time_order(sample):
    bag_dir, written = sample
    with BagReader(bag_dir) as reader:
        assert reader.topics['/rps/probe/contact'].offered_qos_profiles == (LATCHED,)
        assert reader.custom_data == {'campaign': 'A', 'machine': 'seed 7'}
        got = [(m.topic, m.log_time, m.publish_time, m.sequence, m.data)
               for m in reader.messages()]
        decoded = [reader.decode(m) for m in reader.messages(['/joint_states'])]
    assert got == sorted(written, key=lambda w: w[1])
    assert [d.header.stamp.sec for d in decoded] == [100 + i for i in range(12)]


def test_qos_profile_dict_round_trip_and_validation():
    profile = QosProfile(history='keep_all', depth=0, reliability='best_effort',
                         durability='volatile', deadline=(1, 500), lifespan=(2, 0),
                         liveliness='manual_by_topic', liveliness_lease_duration=(3, 4))
    assert QosProfile.from_dict(profile.to_dict()) == profile
    with pytest.raises(ValueError, match='reliability'):
        QosProfile(reliability='sometimes')
    with pytest.raises(ValueError, match='deadline'):
        QosProfile(deadline=(1, 1_000_000_000))
    with pytest.raises(ValueError, match='lacks'):
        QosProfile.from_dict({'history': 'keep_last'})


def test_empty_bag_is_valid_for_both_readers(tmp_path):
    with BagWriter(tmp_path / 'empty') as writer:
        writer.add_topic('/joint_states', JOINT_STATE)
    info = yaml.safe_load((tmp_path / 'empty' / 'metadata.yaml').read_text())
    info = info['rosbag2_bagfile_information']
    assert info['message_count'] == 0 and info['duration']['nanoseconds'] == 0
    assert info['starting_time']['nanoseconds_since_epoch'] == 2**63 - 1
    assert info['custom_data'] is None
    with BagReader(tmp_path / 'empty') as reader:
        assert list(reader.messages()) == []
        assert reader.topics['/joint_states'].message_count == 0
    with AnyReader([tmp_path / 'empty']) as reader:
        assert list(reader.messages()) == []


def test_writer_refuses_bad_input_and_loses_nothing(tmp_path):
    bag_dir = tmp_path / 'guarded'
    writer = BagWriter(bag_dir)
    writer.add_topic('/flag', BOOL, [LATCHED])
    writer.write('/flag', encode(BOOL, {'data': True}), START)
    with pytest.raises(BagError, match='add_topic'):
        writer.write('/other', b'\x00', START)
    with pytest.raises(TypeError, match='bytes'):
        writer.write('/flag', 'text', START)
    with pytest.raises(ValueError, match='>= 0'):
        writer.write('/flag', b'\x00\x01\x00\x00\x01', -1)
    with pytest.raises(BagError, match='already recorded as std_msgs/msg/Bool'):
        writer.add_topic('/flag', JOINT_STATE)
    with pytest.raises(ValueError, match='absolute'):
        writer.add_topic('flag', BOOL)
    with pytest.raises(ValueError, match='pkg/msg/Type'):
        writer.add_topic('/x', 'not a type')
    writer.close()
    with BagReader(bag_dir) as reader:
        assert reader.message_count == 1
    with pytest.raises(BagError, match='not an empty directory'):
        BagWriter(bag_dir)


def _edit_metadata(bag_dir, edit):
    path = bag_dir / 'metadata.yaml'
    document = yaml.safe_load(path.read_text())
    edit(document['rosbag2_bagfile_information'])
    path.write_text(yaml.safe_dump(document, sort_keys=False))


def _rosbags_count(bag_dir):
    with AnyReader([bag_dir]) as reader:
        return sum(1 for _ in reader.messages())


def _set_type(info):
    info['topics_with_message_count'][1]['topic_metadata']['type'] = 'sensor_msgs/JointState'


def _set_depth(info):
    info['topics_with_message_count'][0]['topic_metadata']['offered_qos_profiles'][0][
        'depth'] = 5


@pytest.mark.parametrize('edit, expected', [
    (_set_type, "type 'sensor_msgs/JointState' differs from the MCAP schema name"),
    (_set_depth, 'offered_qos_profiles in metadata.yaml differ from the MCAP channel'),
])
def test_inconsistencies_rosbags_hides_are_named(sample, edit, expected):
    bag_dir, written = sample
    assert _rosbags_count(bag_dir) == len(written)
    _edit_metadata(bag_dir, edit)
    hidden = _rosbags_count(bag_dir)
    assert hidden < len(written), 'rosbags silently drops the mismatched topic'
    with pytest.raises(BagError, match=expected):
        BagReader(bag_dir)


def test_missing_message_indexes_are_named(sample, tmp_path):
    from mcap.writer import CompressionType, IndexType, Writer
    bag_dir, written = sample
    source = bag_dir / 'campaign_a_0.mcap'
    with open(source, 'rb') as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        records = list(reader.iter_messages(log_time_order=False))
    with open(tmp_path / 'rewritten.mcap', 'wb') as stream:
        writer = Writer(stream, compression=CompressionType.NONE,
                        index_types=IndexType.CHUNK)
        writer.start(profile='ros2', library='test')
        for schema in summary.schemas.values():
            writer.register_schema(schema.name, schema.encoding, schema.data)
        for channel in summary.channels.values():
            writer.register_channel(channel.topic, channel.message_encoding, channel.schema_id,
                                    channel.metadata)
        for _, channel, message in records:
            writer.add_message(channel.id, message.log_time, message.data,
                               message.publish_time, message.sequence)
        writer.finish()
    (tmp_path / 'rewritten.mcap').replace(source)
    assert _rosbags_count(bag_dir) == 0, 'rosbags returns nothing without message indexes'
    with pytest.raises(BagError, match='no message indexes; run: rps-calib bag recover'):
        BagReader(bag_dir)


def test_rosbags_refuses_a_wrong_type_hash_so_we_write_the_right_one(sample):
    bag_dir, _ = sample

    def wrong_hash(info):
        info['topics_with_message_count'][0]['topic_metadata']['type_description_hash'] = \
            'RIHS01_' + '0' * 64
    _edit_metadata(bag_dir, wrong_hash)
    with pytest.raises(Exception, match='hash mismatch'):
        _rosbags_count(bag_dir)
    with pytest.raises(BagError, match='differs from the channel topic_type_hash'):
        BagReader(bag_dir)
