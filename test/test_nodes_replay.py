"""The ``replay`` node as a real process over DDS: bytes, timing, latched QoS, live calibration.

Processes (the installed node executables, in :meth:`node_harness.Harness.running`) run on
this module's own ``ROS_DOMAIN_ID`` (the harness's lease), loopback discovery only; every
wait has a timeout and every process is stopped at the end of its test.
"""
import json
import os
import re
import signal
import subprocess
import sys

import numpy as np
import pytest
from rps_calib_msgs.action import Calibrate
from rps_calib_msgs.msg import KinematicParameters
from rps_calib_msgs.srv import StartRecording
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger
import waiting

from rps_calib.io.bag import BagReader, BagWriter, DEFAULT, LATCHED, read_measurements
from rps_calib.io.bag.codec import encode
from rps_calib.calibration.identification.estimate import identify, IdentificationOptions
from rps_calib.nodes import qos as qos_profiles
from rps_calib.nodes.compat import LockedActionClient
from rps_calib.nodes.qos import to_rclpy_qos
from rps_calib.nodes.replay import replay_profile, schedule

TIMEOUT = 30.0  # s, every wait
#: Start of the domain search of the module's harness (conftest.harness).
HARNESS_OFFSET = 53
START = 1_767_225_600_000_000_000


def test_help_answers_without_starting_ros():
    run = subprocess.run([sys.executable, '-m', 'rps_calib.nodes.replay', '--help'],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and 'wait_subscribers' in run.stdout


def test_schedule_and_qos_follow_the_recording():
    assert schedule([10, 10 + 2_000_000_000, 10 + 3_000_000_000], 4.0) == [0.0, 0.5, 0.75]
    with pytest.raises(ValueError, match='rate'):
        schedule([1], 0.0)
    qos = to_rclpy_qos(replay_profile((LATCHED,)))
    assert (qos.durability.name, qos.reliability.name, qos.history.name, qos.depth) == \
        ('TRANSIENT_LOCAL', 'RELIABLE', 'KEEP_LAST', 1)
    mixed = replay_profile((LATCHED, DEFAULT))
    assert mixed == DEFAULT
    unknown = to_rclpy_qos(LATCHED.replace(history='unknown', depth=0))
    assert (unknown.history.name, unknown.depth) == ('KEEP_LAST', 10)


def test_replay_sends_the_recorded_bytes_in_order_at_the_scaled_pace(harness, tmp_path):
    bag_dir = tmp_path / 'paced'
    period = 100_000_000  # ns between recorded messages
    with BagWriter(bag_dir) as writer:
        writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
        for i in range(20):
            writer.write('/joint_states', encode('sensor_msgs/msg/JointState', {
                'name': ['leg1'], 'position': [0.8 + 1e-3 * i]}), START + i * period)
    with BagReader(bag_dir) as reader:
        recorded = [m.data for m in reader.messages()]
    got = []
    # The pace is the replay's: each message's source stamp (its publish time), not its
    # arrival here, which a loaded machine can bunch up.
    subscription = harness.node.create_subscription(
        JointState, '/joint_states',
        lambda data, info: got.append((info['source_timestamp'] * 1e-9, data)), 50, raw=True)
    try:
        with harness.running('replay', bag=str(bag_dir), rate=2.0, wait_subscribers=1,
                             linger=0.5) as process:
            harness.wait_for(lambda: len(got) == 20 or process.poll() is not None,
                             what='20 replayed messages')
            harness.wait_for(lambda: process.poll() is not None, what='replay exit')
            assert process.returncode == 0
    finally:
        harness.node.destroy_subscription(subscription)
    assert [data for _, data in got] == recorded
    span = got[-1][0] - got[0][0]
    expected = 19 * period / 1e9 / 2.0
    assert 0.8 * expected <= span <= expected + 5.0, f'{span:.3f} s for {expected:.3f} s'


def test_latched_topic_keeps_its_qos_from_recording_to_replay(harness, tmp_path):
    node = harness.node
    qos = qos_profiles.LATCHED
    publisher = node.create_publisher(KinematicParameters, '/rps/kinematic_parameters', qos)
    publisher.publish(KinematicParameters(id='latched-7', source='test', names=['d1x'],
                                          values=[2e-3]))
    start = node.create_client(StartRecording, '/rps/recorder/start')
    stop = node.create_client(Trigger, '/rps/recorder/stop')
    try:
        with harness.running('recorder', output_dir=str(tmp_path)) as recorder:
            harness.wait_ready(recorder.node_name)
            assert harness.call(start, StartRecording.Request(bag_name='latched')).success
            harness.wait_for(lambda: any(i.node_name == recorder.node_name for i in
                                         node.get_subscriptions_info_by_topic(
                                            '/rps/kinematic_parameters')),
                             what='recorder subscribed')
            harness.wait_for(lambda: waiting.messages_written(
                tmp_path / 'latched', '/rps/kinematic_parameters') == 1, 'the set written')
            assert harness.call(stop, Trigger.Request()).success
    finally:
        node.destroy_publisher(publisher)
        node.destroy_client(start)
        node.destroy_client(stop)
    with BagReader(tmp_path / 'latched') as reader:
        topic = reader.topics['/rps/kinematic_parameters']
        assert topic.message_count == 1
        (profile,) = topic.offered_qos_profiles
    assert (profile.durability, profile.reliability, profile.depth) == \
        ('transient_local', 'reliable', 1)
    late = []
    with harness.running('replay', bag=str(tmp_path / 'latched'), linger=15.0) as replay:
        harness.wait_for(lambda: any(i.node_name == replay.node_name for i in
                                     node.get_publishers_info_by_topic(
                                        '/rps/kinematic_parameters')),
                         what='replay publisher')
        # Subscribe only after the replay published the set: a latched topic still delivers.
        harness.wait_for(lambda: re.search(r' (\d+)/\1 messages', replay.output()),
                         'the replay published the bag')
        subscription = node.create_subscription(
            KinematicParameters, '/rps/kinematic_parameters', late.append, qos)
        try:
            harness.wait_for(lambda: late, what='latched parameter set from the replay')
        finally:
            node.destroy_subscription(subscription)
    assert late[0].id == 'latched-7' and list(late[0].values) == [2e-3]


def test_replay_into_live_calibration_equals_offline_calibration(harness, tmp_path, sample_bag):
    client = LockedActionClient(harness.node, Calibrate, '/rps/calibrate',
                                callback_group=harness.group)
    results = {}
    try:
        with harness.running('calibration',
                             key_file=str(tmp_path / 'absent.key')) as calibration:
            harness.wait_ready(calibration.node_name)
            with harness.running('replay', bag=str(sample_bag), rate=50.0,
                                 topics='[/rps/measurements]', wait_subscribers=1,
                                 linger=1.0) as replay:
                harness.wait_for(lambda: replay.poll() is not None, what='replay exit')
                assert replay.returncode == 0
            assert client.wait_for_server(timeout_sec=TIMEOUT)
            for source, goal in (('live', Calibrate.Goal(campaign_id='sample-0001')),
                                 ('bag', Calibrate.Goal(bag_path=str(sample_bag)))):
                sent = client.send_goal_async(goal)
                harness.wait_for(sent.done, what=f'{source} goal accepted')
                assert sent.result().accepted
                future = sent.result().get_result_async()
                harness.wait_for(future.done, timeout=120.0, what=f'{source} result')
                results[source] = future.result().result
    finally:
        client.destroy()
    for source, result in results.items():
        assert result.error_code == Calibrate.Result.SUCCESS, (source, result.error_string)
    live, offline = results['live'], results['bag']
    assert list(live.parameters.names) == list(offline.parameters.names)
    assert list(live.parameters.values) == list(offline.parameters.values), \
        'replayed live records must calibrate bit for bit like the bag'
    assert live.iterations == offline.iterations
    assert live.rms_residual == offline.rms_residual
    local = identify(read_measurements(sample_bag), IdentificationOptions(max_iterations=100))
    si = np.asarray(local.parameters.vector) * np.where(
        np.isin(np.asarray(live.parameters.names), ['a1', 'a2', 'a3']), 1.0, 1e-3)
    np.testing.assert_allclose(np.asarray(live.parameters.values), si, rtol=0, atol=1e-12)


def _cli(harness, *args):
    return subprocess.Popen([sys.executable, '-c', 'import sys; from rps_calib.cli import main; '
                             'sys.exit(main())', *args], env=harness.env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def test_cli_replay_publishes_the_chosen_topics_and_names_bad_input(harness, sample_bag):
    got = []
    subscription = harness.node.create_subscription(
        Bool, '/rps/probe/contact', lambda message: got.append(message.data), 100)
    process = _cli(harness, 'replay', str(sample_bag), '--rate', '100', '--topics',
                   '/rps/probe/contact', '--wait-subscribers', '1', '--linger', '0.5')
    try:
        harness.wait_for(lambda: process.poll() is not None, what='rps-calib replay exit')
        out, err = process.communicate(timeout=TIMEOUT)
        harness.wait_for(lambda: len(got) == 42, timeout=5.0, what='42 probe contact messages')
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=10)
        harness.node.destroy_subscription(subscription)
    assert process.returncode == 0, err
    summary = json.loads(out)
    assert summary['per_topic'] == {'/rps/probe/contact': 42}
    assert got == [True, False] * 21
    bad = _cli(harness, 'replay', str(sample_bag), '--topics', '/nope')
    out, err = bad.communicate(timeout=TIMEOUT)
    assert bad.returncode == 2 and "no topic(s) ['/nope']" in err
