"""The ``recorder`` node as a real process over DDS: services, campaigns, SIGKILL mid-run.

Each test starts the ``recorder`` executable (:meth:`node_harness.Harness.running`) on this
module's own ``ROS_DOMAIN_ID`` (the harness's lease), loopback discovery only, talks to it
from the harness's rclpy node in this process (own context) and always stops it at the end.
"""
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from rclpy.duration import Duration
from action_msgs.msg import GoalStatus
from rclpy.action import ActionServer
from rclpy.callback_groups import ReentrantCallbackGroup
from rosbags.highlevel import AnyReader
from rps_calib_msgs.action import CollectMeasurements
from rps_calib_msgs.msg import KinematicParameters, Measurement
from rps_calib_msgs.srv import StartRecording
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
import waiting

from rps_calib.nodes.compat import LockedActionClient
from rps_calib.io.bag import BagError, BagReader, read_measurements, recover_bag
from rps_calib.nodes.qos import LATCHED

TIMEOUT = 20.0  # s, every wait
#: Start of the domain search of the module's harness (conftest.harness).
HARNESS_OFFSET = 37


def recorder(harness, tmp_path, **params):
    """The recorder node writing its bags into ``tmp_path``."""
    return harness.running('recorder', output_dir=str(tmp_path), **params)


def wait_subscribed(harness, process, topics):
    """Wait until this recorder process subscribes to every topic and knows our publishers.

    The second part is a parameter-service round trip with a client made after our
    publishers: discovery announces endpoints in order, so an answer means the recorder
    has matched the publishers announced before it.
    """
    def subscribed():
        return all(any(info.node_name == process.node_name
                       for info in harness.node.get_subscriptions_info_by_topic(topic))
                   for topic in topics)
    harness.wait_for(subscribed, what=f'{process.node_name} subscribed to {topics}')
    answer = harness.wait_ready(process.node_name, parameter='output_dir')
    assert answer.values, 'the recorder did not answer its parameter service'


def _measurement(i, campaign='run'):
    return Measurement(campaign_id=campaign, index=i, kind=0 if i == 0 else 1, plane_z=1.015,
                       legs=[0.7733311, 0.7733311, 0.7733311] if i == 0 else
                       [0.74 + 1e-4 * i, 0.81 - 1e-5 * i, 0.8118765],
                       table_x=0.0 if i == 0 else 0.001 * i, table_y=0.0 if i == 0 else -0.002)


def test_help_answers_without_starting_ros():
    run = subprocess.run([sys.executable, '-m', 'rps_calib.nodes.recorder', '--help'],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0
    assert '/rps/recorder/start' in run.stdout and 'flush_topics' in run.stdout


def test_services_start_and_stop_a_bag_of_every_message(harness, tmp_path):
    node = harness.node
    measurements = node.create_publisher(Measurement, '/rps/measurements', 10)
    parameters = node.create_publisher(KinematicParameters, '/rps/kinematic_parameters', LATCHED)
    parameters.publish(KinematicParameters(id='set-42', source='test', names=['d1x'],
                                           values=[1e-3]))
    start = node.create_client(StartRecording, '/rps/recorder/start')
    stop = node.create_client(Trigger, '/rps/recorder/stop')
    try:
        with recorder(harness, tmp_path) as process:
            # Up and matched with our clients (made before the probe): a call before that
            # can meet a server a killed recorder left in discovery and go unanswered.
            harness.wait_ready(process.node_name, parameter='output_dir')
            answer = harness.call(stop, Trigger.Request())
            assert not answer.success and 'not recording' in answer.message
            bad = harness.call(start, StartRecording.Request(bag_name='a/b'))
            assert not bad.success and 'plain name' in bad.message
            started = harness.call(start, StartRecording.Request(bag_name='svc'))
            assert started.success, started.message
            assert started.path == str(tmp_path / 'svc')
            again = harness.call(start, StartRecording.Request(bag_name='other'))
            assert not again.success and 'already recording' in again.message
            wait_subscribed(harness, process, ['/rps/measurements'])
            sent = [_measurement(i, 'svc') for i in range(8)]
            for message in sent:
                measurements.publish(message)
            assert measurements.wait_for_all_acked(Duration(seconds=TIMEOUT))
            # Acked is received, not yet written: stop once every record is on disk.
            harness.wait_for(lambda: waiting.messages_written(
                tmp_path / 'svc', '/rps/measurements') == len(sent), 'the 8 records written')
            stopped = harness.call(stop, Trigger.Request())
            assert stopped.success, stopped.message
            assert process.poll() is None
    finally:
        node.destroy_publisher(measurements)
        node.destroy_publisher(parameters)
        node.destroy_client(start)
        node.destroy_client(stop)
    bag_dir = tmp_path / 'svc'
    with BagReader(bag_dir) as reader:
        counts = {name: t.message_count for name, t in reader.topics.items()}
        latched = reader.topics['/rps/kinematic_parameters'].offered_qos_profiles
        decoded = [reader.decode(m) for m in reader.messages(['/rps/measurements'])]
        stamps = [(m.log_time, m.publish_time) for m in reader.messages()]
        custom = reader.custom_data
    assert counts == {'/rps/kinematic_parameters': 1, '/rps/measurements': 8}
    assert [(p.durability, p.reliability, p.history, p.depth) for p in latched] == [
        ('transient_local', 'reliable', 'keep_last', 1)]
    for got, message in zip(decoded, sent):
        assert (got.campaign_id, got.index, got.kind) == (message.campaign_id, message.index,
                                                          message.kind)
        assert list(got.legs) == list(message.legs)
        assert (got.table_x, got.table_y, got.plane_z) == (message.table_x, message.table_y,
                                                           message.plane_z)
    assert all(log >= publish > 0 for log, publish in stamps)
    assert custom['campaign_ids'] == 'svc' and custom['parameter_set_ids'] == 'set-42'
    with AnyReader([bag_dir]) as reader:
        assert sum(1 for _ in reader.messages()) == 9


KILL_AFTER = 20  # records published before the SIGKILL
RECORD_PERIOD = 0.2  # s between records, joint states at 50 Hz in between


STATUS_TOPIC = '/rps/collect_measurements/_action/status'


class _FakeCampaign:
    """A CollectMeasurements server that publishes a few records per goal.

    Each goal waits until ``bag_opened(goal count)`` (the recorder saw the goal), publishes
    its records, and succeeds once the recorder has acknowledged them all.
    """

    def __init__(self, harness, bag_opened):
        node = harness.node
        self.harness = harness
        self.bag_opened = bag_opened
        self.goals = 0
        group = ReentrantCallbackGroup()
        self.publisher = node.create_publisher(Measurement, '/rps/measurements', 10)
        self.server = ActionServer(node, CollectMeasurements, '/rps/collect_measurements',
                                   self.execute, callback_group=group)

    def execute(self, goal_handle):
        self.goals += 1
        self.harness.wait_for(lambda: self.bag_opened(self.goals), 'campaign bag opened')
        for i in range(5):
            self.publisher.publish(_measurement(i, goal_handle.request.campaign_id))
        assert self.publisher.wait_for_all_acked(Duration(seconds=TIMEOUT))
        goal_handle.succeed()
        return CollectMeasurements.Result(records=5)

    def destroy(self, node):
        self.server.destroy()
        node.destroy_publisher(self.publisher)


def test_one_bag_per_campaign_goal(harness, tmp_path):
    node = harness.node
    campaign = _FakeCampaign(harness, lambda goals: len(list(tmp_path.glob('campaign_*'))) >=
                             goals)
    client = LockedActionClient(node, CollectMeasurements, '/rps/collect_measurements',
                                callback_group=harness.group)
    try:
        with recorder(harness, tmp_path, record_campaigns=True) as process:
            wait_subscribed(harness, process, ['/rps/measurements', STATUS_TOPIC])
            for campaign_id in ('first', 'second'):
                assert client.wait_for_server(timeout_sec=TIMEOUT)
                sent = client.send_goal_async(CollectMeasurements.Goal(campaign_id=campaign_id))
                harness.wait_for(sent.done, what='goal accepted')
                result = sent.result().get_result_async()
                harness.wait_for(result.done, what='goal result')
                assert result.result().status == GoalStatus.STATUS_SUCCEEDED
                harness.wait_for(lambda: len(list(tmp_path.glob('campaign_*/metadata.yaml'))) ==
                                 (1 if campaign_id == 'first' else 2), what='bag closed')
    finally:
        client.destroy()
        campaign.destroy(node)
    bags = sorted(p.parent for p in tmp_path.glob('campaign_*/metadata.yaml'))
    ids = sorted(read_measurements(b).labels[0].split(':')[0] for b in bags)
    assert ids == ['first', 'second']
    for bag in bags:
        assert len(read_measurements(bag)) == 5


def test_a_real_campaign_of_the_node_suite_is_recorded_whole(harness, tmp_path):
    """driver + operator + controller + recorder: the campaign bag holds what the suite
    published."""
    from rps_calib import handoff
    from rps_calib.io.bag import measurement_set_from_messages
    from rps_calib.calibration.planning.design import random_design
    from rps_calib.io.machine_file import random_machine

    random_machine(5).to_yaml(tmp_path / 'machine.yaml')
    key = handoff.ensure_key(tmp_path / 'keys' / 'handoff.key')
    design = random_design(5, rng=np.random.default_rng(3))
    live = []
    subscription = harness.node.create_subscription(Measurement, '/rps/measurements', live.append,
                                                    100)
    client = LockedActionClient(harness.node, CollectMeasurements,
                                '/rps/collect_measurements', callback_group=harness.group)
    bags = tmp_path / 'bags'
    bags.mkdir()
    try:
        with harness.running('driver', machine_file=str(tmp_path / 'machine.yaml'),
                             time_scale=50.0), \
                harness.running('operator_sim',
                                machine_file=str(tmp_path / 'machine.yaml')), \
                harness.running('controller', state_dir=str(tmp_path / 'state'),
                                key_file=str(key)), \
                recorder(harness, bags, record_campaigns=True) as process:
            wait_subscribed(harness, process, ['/rps/measurements', STATUS_TOPIC])
            harness.wait_for(lambda: len(harness.node.get_publishers_info_by_topic(
                '/joint_states')) > 0, what='driver up')
            assert client.wait_for_server(timeout_sec=TIMEOUT)
            goal = CollectMeasurements.Goal(
                campaign_id='suite-1', plane_z=[float(z) * 1e-3 for z in design.plane_z],
                tilt=[float(t) for t in design.tilt], azimuth=[float(a) for a in design.azimuth])
            sent = client.send_goal_async(goal)
            harness.wait_for(sent.done, what='campaign accepted')
            assert sent.result().accepted
            result = sent.result().get_result_async()
            harness.wait_for(result.done, timeout=240.0, what='campaign result')
            outcome = result.result().result
            assert outcome.error_code == CollectMeasurements.Result.SUCCESSFUL, \
                outcome.error_string
            harness.wait_for(lambda: list(bags.glob('campaign_*/metadata.yaml')),
                             what='campaign bag closed')
            harness.wait_for(lambda: len(live) >= outcome.records, what='live records')
    finally:
        client.destroy()
        harness.node.destroy_subscription(subscription)
    (bag_dir,) = [p.parent for p in bags.glob('campaign_*/metadata.yaml')]
    with BagReader(bag_dir) as reader:
        topics = reader.topics
        assert topics['/rps/measurements'].message_count == outcome.records
        assert topics['/joint_states'].message_count > 10
        assert topics['/rps/probe/contact'].message_count > 0
        (latched,) = topics['/rps/kinematic_parameters'].offered_qos_profiles
        assert (latched.durability, latched.reliability, latched.depth) == \
            ('transient_local', 'reliable', 1)
        assert topics['/rps/kinematic_parameters'].message_count == 1
        assert reader.custom_data['campaign_ids'] == 'suite-1'
    recorded = read_measurements(bag_dir)
    received = measurement_set_from_messages([m for m in live if m.campaign_id == 'suite-1'])
    for field in ('plane_z', 'legs', 'table_xy'):
        assert np.array_equal(getattr(recorded, field), getattr(received, field)), field
    assert recorded.labels == received.labels
    with AnyReader([bag_dir]) as reader:
        assert sum(1 for _ in reader.messages()) == sum(t.message_count
                                                        for t in topics.values())


# Last in the module: after a participant is SIGKILLed, Fast DDS on this harness can take a
# while (the dead participant's lease) before it matches new nodes' endpoints again.
def test_sigkill_mid_campaign_loses_at_most_the_last_record(harness, tmp_path):
    node = harness.node
    measurements = node.create_publisher(Measurement, '/rps/measurements', 10)
    joints = node.create_publisher(JointState, '/joint_states', 10)
    sent = []
    try:
        with recorder(harness, tmp_path, bag_name='crash', flush_period=0.2) as process:
            wait_subscribed(harness, process, ['/rps/measurements', '/joint_states'])
            for i in range(2 * KILL_AFTER):
                sent.append(_measurement(i, 'crash'))
                measurements.publish(sent[-1])
                if len(sent) == KILL_AFTER:
                    os.killpg(process.pid, signal.SIGKILL)
                    break
                for _ in range(10):
                    joints.publish(JointState(name=['leg1'], position=[0.8 + 1e-3 * i]))
                    # The pace of a campaign is the scenario (records between joint states,
                    # flushes in between): not a wait for anything.
                    time.sleep(RECORD_PERIOD / 10)
            assert process.wait(timeout=TIMEOUT) == -signal.SIGKILL
    finally:
        node.destroy_publisher(measurements)
        node.destroy_publisher(joints)
    bag_dir = tmp_path / 'crash'
    with pytest.raises(BagError, match='rps-calib bag recover'):
        BagReader(bag_dir)
    report = recover_bag(bag_dir)
    records = read_measurements(bag_dir)
    kept = len(records)
    print(f'\ncrash test: kept {kept} of {len(sent)} records sent before SIGKILL; '
          f'{report.per_topic.get("/joint_states", 0)} joint states; {report.summary()}')
    assert len(sent) - 1 <= kept <= len(sent), f'kept {kept} of {len(sent)} records'
    assert records.labels == tuple(f'crash:{i}' for i in range(kept))
    expected = [[1000.0 * v for v in m.legs] for m in sent[:kept]]
    np.testing.assert_allclose(records.legs, np.reshape(expected, (-1, 3)), rtol=0, atol=1e-9)
    assert report.per_topic['/joint_states'] >= 10 * (kept - 2)


def test_the_new_topics_are_recorded_readable_by_rosbags_or_refused_by_name(harness, tmp_path):
    # /rps/qualification (std_msgs/String, latched) and an action's feedback topic (a type
    # with no .msg file, which the recorder called "not installed"): the recorder must stay
    # up, record what it can define and say truly why it cannot record the rest; rosbags
    # reads the bag.
    from rps_calib_msgs.action import Qualify
    from std_msgs.msg import String
    node = harness.node
    feedback_type = Qualify.Impl.FeedbackMessage
    qualification = node.create_publisher(String, '/rps/qualification', LATCHED)
    feedback = node.create_publisher(feedback_type, '/rps/qualify/_action/feedback', 10)
    qualification.publish(String(data='{"qualification": {"id": "q-1"}}'))
    start = node.create_client(StartRecording, '/rps/recorder/start')
    stop = node.create_client(Trigger, '/rps/recorder/stop')
    topics = ['/rps/qualification', '/rps/qualify/_action/feedback']
    try:
        with recorder(harness, tmp_path) as process:
            harness.wait_ready(process.node_name, parameter='output_dir')
            started = harness.call(start, StartRecording.Request(bag_name='new', topics=topics))
            assert started.success, started.message
            wait_subscribed(harness, process, ['/rps/qualification'])
            harness.wait_for(lambda: 'cannot record /rps/qualify/_action/feedback' in
                             process.output(), 'the recorder refuses the feedback topic')
            message = feedback_type()
            message.feedback.repeat, message.feedback.status = 3, 'repeat 3'
            for _ in range(3):
                feedback.publish(message)
            harness.wait_for(lambda: waiting.messages_written(
                tmp_path / 'new', '/rps/qualification') == 1, 'the latched result written')
            stopped = harness.call(stop, Trigger.Request())
            assert stopped.success, stopped.message
            assert process.poll() is None, process.output()
            output = process.output()
    finally:
        node.destroy_publisher(qualification)
        node.destroy_publisher(feedback)
        node.destroy_client(start)
        node.destroy_client(stop)
    with AnyReader([tmp_path / 'new']) as reader:
        seen = {c.topic: reader.deserialize(raw, c.msgtype)
                for c, _, raw in reader.messages()}
    assert seen['/rps/qualification'].data == '{"qualification": {"id": "q-1"}}'
    assert sorted(seen) == ['/rps/qualification']
    # the reason is the type's kind, not a missing installation (it is installed)
    assert ('cannot record /rps/qualify/_action/feedback: message type rps_calib_msgs/action/'
            'Qualify_FeedbackMessage is an action type' in output), output
    assert 'not installed' not in output, output
