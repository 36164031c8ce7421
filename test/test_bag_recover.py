"""Recovering recordings cut short, and clear errors for damaged or wrong bags."""
import shutil

import pytest
from rosbags.highlevel import AnyReader
import yaml

from rps_calib.io.bag import BagError, BagReader, BagWriter, LATCHED, recover_bag
from rps_calib.io.bag.codec import encode

START = 1_767_225_600_000_000_000
BOOL = 'std_msgs/msg/Bool'
JOINT_STATE = 'sensor_msgs/msg/JointState'
RECORDS = 15


def _record_unclosed(bag_dir):
    """Write a recording the way the recorder does and leave it unclosed (a killed process)."""
    writer = BagWriter(bag_dir, custom_data={'campaign': 'killed'})
    writer.add_topic('/flag', BOOL, [LATCHED])
    writer.add_topic('/joint_states', JOINT_STATE)
    written = []
    for i in range(RECORDS):
        data = encode(BOOL, {'data': i % 2 == 0})
        writer.write('/joint_states', encode(JOINT_STATE, {'position': [float(i)]}),
                     START + 10 * i)
        writer.write('/flag', data, START + 10 * i + 1, START + 10 * i, sequence=i, sync=True)
        written.append(data)
    writer._stream.close()  # what SIGKILL leaves behind: no summary, no metadata.yaml
    return bag_dir / f'{bag_dir.name}_0.mcap', written


@pytest.fixture
def killed(tmp_path):
    return _record_unclosed(tmp_path / 'killed')


def test_unclosed_bag_is_refused_with_the_repair_command(killed):
    mcap_file, _ = killed
    with pytest.raises(BagError, match='metadata.yaml is missing.*rps-calib bag recover'):
        BagReader(mcap_file.parent)


def test_recover_keeps_every_flushed_record_in_place(killed):
    mcap_file, written = killed
    report = recover_bag(mcap_file.parent)
    assert report.kept == 2 * RECORDS
    assert report.per_topic == {'/flag': RECORDS, '/joint_states': RECORDS}
    assert report.dropped_bytes == 0
    assert report.backup.name == 'killed_0.mcap.truncated' and report.backup.exists()
    assert f'kept {2 * RECORDS} messages' in report.summary()
    with BagReader(mcap_file.parent) as reader:
        assert reader.custom_data == {'campaign': 'killed'}
        assert reader.topics['/flag'].offered_qos_profiles == (LATCHED,)
        flags = list(reader.messages(['/flag']))
    assert [m.data for m in flags] == written
    assert [(m.log_time, m.publish_time, m.sequence) for m in flags] == [
        (START + 10 * i + 1, START + 10 * i, i) for i in range(RECORDS)]
    with AnyReader([mcap_file.parent]) as reader:
        assert sum(1 for _ in reader.messages()) == 2 * RECORDS
    again = recover_bag(mcap_file.parent)
    assert again.was_complete and again.kept == 2 * RECORDS


def test_every_truncation_point_loses_at_most_the_record_being_written(killed, tmp_path):
    mcap_file, written = killed
    data = mcap_file.read_bytes()
    previous = 0
    for cut in range(len(data), 0, -37):
        bag_dir = tmp_path / f'cut{cut}'
        bag_dir.mkdir()
        (bag_dir / 'x_0.mcap').write_bytes(data[:cut])
        try:
            report = recover_bag(bag_dir, tmp_path / f'out{cut}')
        except BagError as exc:
            assert 'holds no complete MCAP record' in str(exc)
            assert cut < 1000, 'only a cut inside the first chunk keeps nothing'
            continue
        kept = report.per_topic.get('/flag', 0)
        with BagReader(report.bag_dir) as reader:
            assert reader.message_count == report.kept
            if kept:
                assert [m.data for m in reader.messages(['/flag'])] == written[:kept]
        if cut == len(data):
            assert kept == RECORDS
        assert kept <= previous or previous == 0
        previous = kept
        # each record is in its own chunk: a cut loses the chunk it falls in, no more
        if kept:
            assert report.dropped_bytes < len(data) // RECORDS + 200


def test_recover_to_another_directory_leaves_the_source_alone(killed, tmp_path):
    mcap_file, _ = killed
    before = mcap_file.read_bytes()
    report = recover_bag(mcap_file.parent, tmp_path / 'fixed')
    assert mcap_file.read_bytes() == before
    assert not (mcap_file.parent / 'metadata.yaml').exists()
    fixed = sorted(p.name for p in (tmp_path / 'fixed').iterdir())
    assert fixed == ['fixed_0.mcap', 'metadata.yaml']
    assert report.kept == 2 * RECORDS
    with pytest.raises(BagError, match='exists'):
        recover_bag(mcap_file.parent, tmp_path / 'fixed')


def test_garbage_and_missing_files_give_clear_errors(tmp_path):
    with pytest.raises(BagError, match='not a bag directory'):
        BagReader(tmp_path / 'nothing')
    (tmp_path / 'nomcap').mkdir()
    with pytest.raises(BagError, match='no .mcap file to recover'):
        recover_bag(tmp_path / 'nomcap')
    (tmp_path / 'garbage').mkdir()
    (tmp_path / 'garbage' / 'garbage_0.mcap').write_bytes(b'not an mcap file at all')
    with pytest.raises(BagError, match='holds no complete MCAP record'):
        recover_bag(tmp_path / 'garbage')


@pytest.fixture
def closed(tmp_path):
    bag_dir = tmp_path / 'good'
    with BagWriter(bag_dir) as writer:
        writer.add_topic('/flag', BOOL)
        writer.write('/flag', encode(BOOL, {'data': True}), START)
    return bag_dir


def _rewrite_metadata(bag_dir, edit):
    path = bag_dir / 'metadata.yaml'
    document = yaml.safe_load(path.read_text())
    edit(document['rosbag2_bagfile_information'])
    path.write_text(yaml.safe_dump(document))


@pytest.mark.parametrize('edit, message', [
    (lambda info: info.pop('ros_distro'), r"lacks key\(s\) \['ros_distro'\]"),
    (lambda info: info.update(version=8), 'only rosbag2 metadata version 9'),
    (lambda info: info.update(storage_identifier='sqlite3'), "expected 'mcap'"),
    (lambda info: info.update(message_count=7), 'not the sum'),
    (lambda info: info['topics_with_message_count'][0]['topic_metadata'].pop('type'),
     r"topic_metadata lacks key\(s\) \['type'\]"),
    (lambda info: (info['topics_with_message_count'][0].update(message_count=2),
                   info.update(message_count=2)),
     'metadata.yaml counts 2 messages, the MCAP file 1'),
    (lambda info: info.update(relative_file_paths=['other_0.mcap']), 'other_0.mcap is missing'),
    (lambda info: info['topics_with_message_count'][0]['topic_metadata'].update(
        offered_qos_profiles=[{'history': 'keep_last'}]), 'offered_qos_profiles: QoS profile'),
])
def test_wrong_metadata_is_named(closed, edit, message):
    _rewrite_metadata(closed, edit)
    with pytest.raises(BagError, match=message):
        BagReader(closed)


def test_malformed_yaml_and_truncated_mcap_are_named(closed, tmp_path):
    broken = tmp_path / 'broken'
    shutil.copytree(closed, broken)
    (broken / 'metadata.yaml').write_text('rosbag2_bagfile_information: [unclosed')
    with pytest.raises(BagError, match='not valid YAML'):
        BagReader(broken)
    shutil.copy(closed / 'metadata.yaml', broken / 'metadata.yaml')
    data = (closed / 'good_0.mcap').read_bytes()
    (broken / 'good_0.mcap').write_bytes(data[:-30])
    with pytest.raises(BagError, match='rps-calib bag recover'):
        BagReader(broken)
