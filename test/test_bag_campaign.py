"""Measurement records in bags, the sample bag, and the ``rps-calib bag``/``replay`` commands."""
import json
from pathlib import Path
import shutil

from click.testing import CliRunner
import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from rps_calib.io.bag import (BagError, BagReader, BagWriter, DEFAULT, export_csv, is_bag_dir,
                              measurement_messages, read_measurements)
from rps_calib.io.bag.campaign import MEASUREMENT_TOPIC, MEASUREMENT_TYPE
from rps_calib.io.bag.codec import encode
from rps_calib.cli import main as cli
from rps_calib.calibration.identification.estimate import identify
from rps_calib.calibration.campaign.measurements import MeasurementSet
from rps_calib.model.parameters import ParameterSet

ROOT = Path(__file__).resolve().parents[1]
START = 1_767_225_600_000_000_000


def _records():
    return MeasurementSet.from_arrays(
        plane_z=[1015.0, 1015.0, 1015.0, 1215.0, 1215.0],
        kind=['home', 'pose', 'pose', 'home', 'pose'],
        legs=[[773.3311, 773.3311, 773.3311], [741.4017, 811.8765, 811.8765],
              [800.125, 850.5, 900.0], [972.852, 972.852, 972.852],
              [987.2919, 946.7245, 1029.4605]],
        table_xy=[[0.0, 0.0], [79.2314, 0.0], [-12.345678901, 3.2], [0.0, 0.0], [4.2215, 83.4529]])


def _write(bag_dir, records, campaign_id='c1', start=START):
    with BagWriter(bag_dir, custom_data={'campaign_ids': campaign_id}) as writer:
        writer.add_topic(MEASUREMENT_TOPIC, MEASUREMENT_TYPE, [DEFAULT])
        for i, message in enumerate(measurement_messages(records, campaign_id)):
            writer.write(MEASUREMENT_TOPIC, encode(MEASUREMENT_TYPE, message),
                         start + i * 1_000_000, sync=True)
    return bag_dir


def test_records_round_trip_through_a_bag_in_si_units(tmp_path):
    records = _records()
    bag_dir = _write(tmp_path / 'run', records)
    with AnyReader([bag_dir]) as reader:
        raw = [reader.deserialize(r, c.msgtype) for c, _, r in reader.messages()]
    assert raw[1].legs.tolist() == pytest.approx([0.7414017, 0.8118765, 0.8118765], abs=1e-15)
    assert raw[1].table_x == pytest.approx(0.0792314, abs=1e-15)
    assert [m.kind for m in raw] == [0, 1, 1, 0, 1]
    back = read_measurements(bag_dir)
    assert np.array_equal(back.legs, records.legs)
    assert np.array_equal(back.table_xy, records.table_xy)
    assert np.array_equal(back.plane_z, records.plane_z)
    assert list(back.kind) == list(records.kind)
    assert back.labels == ('c1:0', 'c1:1', 'c1:2', 'c1:3', 'c1:4')
    assert 'campaign_ids: c1' in back.comments


def test_export_csv_reads_back_as_the_same_measurement_set(tmp_path):
    bag_dir = _write(tmp_path / 'run', _records())
    exported = export_csv(bag_dir, tmp_path / 'm.csv')
    text = (tmp_path / 'm.csv').read_text()
    assert 'plane_z,kind,s1,s2,s3,x,y\n1015.0,home,773.3311,773.3311,773.3311,0.0,0.0' in text
    again = MeasurementSet.from_csv(tmp_path / 'm.csv')
    assert np.array_equal(again.legs, exported.legs)
    assert np.array_equal(again.table_xy, exported.table_xy)


def test_campaign_filter_and_missing_records_are_reported(tmp_path):
    first = _write(tmp_path / 'one', _records(), 'alpha')
    assert len(read_measurements(first, 'alpha')) == 5
    with pytest.raises(BagError, match="no measurement record of campaign 'beta'"):
        read_measurements(first, 'beta')
    with BagWriter(tmp_path / 'nomeas') as writer:
        writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
    with pytest.raises(BagError, match='no topic of type rps_calib_msgs/msg/Measurement'):
        read_measurements(tmp_path / 'nomeas')
    with BagWriter(tmp_path / 'empty') as writer:
        writer.add_topic(MEASUREMENT_TOPIC, MEASUREMENT_TYPE)
    with pytest.raises(BagError, match='no measurement record'):
        read_measurements(tmp_path / 'empty')


def test_records_that_are_not_a_measurement_set_are_refused_by_label(tmp_path):
    messages = measurement_messages(_records(), 'bad')
    messages[2]['legs'][0] = float('nan')
    with BagWriter(tmp_path / 'nan') as writer:
        writer.add_topic(MEASUREMENT_TOPIC, MEASUREMENT_TYPE)
        for i, message in enumerate(messages):
            writer.write(MEASUREMENT_TOPIC, encode(MEASUREMENT_TYPE, message), START + i)
    with pytest.raises(BagError, match='bad:2.*not finite'):
        read_measurements(tmp_path / 'nan')


def test_sample_bag_is_small_complete_and_readable_by_rosbags(sample_bag):
    assert is_bag_dir(sample_bag)
    size = sum(p.stat().st_size for p in sample_bag.iterdir())
    assert size < 200_000
    with BagReader(sample_bag) as reader:
        counts = {name: t.message_count for name, t in reader.topics.items()}
        latched = reader.topics['/rps/kinematic_parameters'].offered_qos_profiles[0]
    assert counts['/rps/measurements'] == 21 and counts['/rps/kinematic_parameters'] == 1
    assert counts['/joint_states'] > 100 and counts['/rps/probe/contact'] == 42
    assert (latched.durability, latched.reliability, latched.depth) == \
        ('transient_local', 'reliable', 1)
    with AnyReader([sample_bag]) as reader:
        assert sum(1 for _ in reader.messages()) == sum(counts.values())


def test_sample_bag_regenerates_from_its_script(tmp_path, sample_bag):
    import importlib.util
    spec = importlib.util.spec_from_file_location('make_sample_bag',
                                                  ROOT / 'bags' / 'make_sample_bag.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    bag_dir = module.make_sample(tmp_path)
    assert (tmp_path / 'sample_campaign.truth.yaml').read_text() == \
        (ROOT / 'bags' / 'sample_campaign.truth.yaml').read_text()
    with BagReader(bag_dir) as new, BagReader(sample_bag) as old:
        assert [(m.topic, m.log_time, m.data) for m in new.messages()] == \
            [(m.topic, m.log_time, m.data) for m in old.messages()], \
            'bags/sample_campaign is stale: run python bags/make_sample_bag.py'


def test_calibration_from_the_sample_bag_is_deterministic_and_beats_nominal(sample_bag):
    from rps_calib.calibration.accuracy.evaluation import score_model
    first = identify(read_measurements(sample_bag))
    second = identify(read_measurements(sample_bag))
    assert first.success
    assert np.array_equal(first.parameters.vector, second.parameters.vector)
    truth = ParameterSet.from_yaml(sample_bag.parent / 'sample_campaign.truth.yaml')
    before = score_model(truth, ParameterSet.nominal())[0].stats()['max']
    after = score_model(truth, first.parameters)[0].stats()['max']
    assert after < before / 5


def test_cli_info_export_and_recover(tmp_path, sample_bag):
    runner = CliRunner()
    result = runner.invoke(cli, ['bag', 'info', str(sample_bag)])
    assert result.exit_code == 0, result.output
    assert '/rps/measurements' in result.output and 'sample-0001: 21 records' in result.output
    result = runner.invoke(cli, ['bag', 'info', str(sample_bag), '--json'])
    info = json.loads(result.output)
    assert info['message_count'] == sum(t['count'] for t in info['topics'])
    assert info['campaigns'] == {'sample-0001': {'records': 21, 'homes': 1, 'poses': 20}}
    result = runner.invoke(cli, ['bag', 'export', str(sample_bag), '--csv', '-o',
                                 str(tmp_path / 'm.csv')])
    assert result.exit_code == 0, result.output
    assert len(MeasurementSet.from_csv(tmp_path / 'm.csv')) == 21
    result = runner.invoke(cli, ['bag', 'export', str(sample_bag), '--csv'])
    assert result.output.count('\n1015.0,pose,') == 20
    copy = tmp_path / 'copy'
    shutil.copytree(sample_bag, copy)
    (copy / 'metadata.yaml').unlink()
    result = runner.invoke(cli, ['bag', 'info', str(copy)])
    assert result.exit_code == 2 and 'rps-calib bag recover' in result.output
    result = runner.invoke(cli, ['bag', 'recover', str(copy), '--json'])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)['kept'] == info['message_count']
    result = runner.invoke(cli, ['bag', 'info', str(tmp_path / 'absent')])
    assert result.exit_code == 2 and 'not a bag directory' in result.output


def test_cli_calibrate_accepts_a_bag_and_gives_the_same_parameters_every_time(
        tmp_path, sample_bag):
    runner = CliRunner()
    outputs = []
    for run in ('first', 'second'):
        out = tmp_path / f'{run}.yaml'
        result = runner.invoke(cli, ['calibrate', str(sample_bag), '--out', str(out)])
        assert result.exit_code == 0, result.output
        outputs.append(out.read_text())
    assert outputs[0] == outputs[1]
    offline = identify(read_measurements(sample_bag))
    assert np.array_equal(ParameterSet.from_yaml(tmp_path / 'first.yaml').vector,
                          ParameterSet.from_dict(offline.parameters.to_dict()).vector)


def test_wrong_types_and_undecodable_records_are_named(tmp_path):
    with BagWriter(tmp_path / 'wrongtype') as writer:
        writer.add_topic(MEASUREMENT_TOPIC, 'std_msgs/msg/String')
        writer.write(MEASUREMENT_TOPIC, encode('std_msgs/msg/String', {'data': 'x'}), START)
    with pytest.raises(BagError, match="'/rps/measurements': 'std_msgs/msg/String'"):
        read_measurements(tmp_path / 'wrongtype')
    with BagWriter(tmp_path / 'garbled') as writer:
        writer.add_topic(MEASUREMENT_TOPIC, MEASUREMENT_TYPE)
        writer.write(MEASUREMENT_TOPIC, b'\x00\x01\x00\x00\xff', START)
    with pytest.raises(BagError, match='rps_calib_msgs/msg/Measurement does not decode'):
        read_measurements(tmp_path / 'garbled')
