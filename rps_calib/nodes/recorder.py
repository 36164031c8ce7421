"""``recorder`` node: record the calibration topics into rosbag2-compatible MCAP bags.

Run as ``ros2 run rps_calib recorder [--ros-args -p output_dir:=DIR ...]``.

Every name below, and every relative topic name given, is relative to the node's
namespace (shown for the default ``/``; ``--ros-args -r __ns:=/hifu2`` gives
``/hifu2/rps/...``; see :mod:`rps_calib.suite.names`). Bags hold the absolute names,
as rosbag2's do, and the namespace in their custom data.

Topics are subscribed as soon as a publisher appears (polled every
``discovery_period``), with the QoS rosbag2 would request (reliable only if
every publisher offers it, transient_local only if every publisher offers
it), and raw: the CDR bytes are stored exactly as received, with
``log_time`` = the node clock at reception and ``publish_time`` = the
publisher's source timestamp.  The offered QoS of the publishers is stored
per topic; DDS discovery does not carry history and depth, so they are
written as keep_last 1 for transient_local offers and keep_last 10 otherwise.
The last message of every transient_local topic (e.g. the latched parameter
set) is also written at the start of each new bag.

A bag is open from ``/rps/recorder/start`` (rps_calib_msgs/srv/StartRecording:
bag name and topics) to ``/rps/recorder/stop`` (std_srvs/srv/Trigger); or from
launch when ``bag_name`` is set; or, with ``record_campaigns``, for the span
of every ``/rps/collect_measurements`` goal (from its action status topic:
from the goal's acceptance stamp, using a ``preroll`` buffer of recent
messages, to ``campaign_grace`` seconds after its end).

Crash safety: the bag file is flushed and fsynced after every message on a
``flush_topics`` topic (measurement records, parameter sets) and every
``flush_period`` seconds otherwise, so a recorder killed with SIGKILL loses at
most the record being written; ``rps-calib bag recover DIR`` rebuilds the bag.
While a bag is open, ``OUTPUT_DIR/.recording.json`` names it and its topics; a
recorder that starts and finds it (its predecessor died recording, e.g. restarted
by ``rps-calib up``) goes on recording the same topics into a new bag
``<name>_resumed_<UTC time>`` and says so in its log.
"""
from collections import deque
import json
import os
import sys
from datetime import datetime, timezone
from pathlib import Path

from action_msgs.msg import GoalStatus, GoalStatusArray
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.time import Time
from std_srvs.srv import Trigger

from rps_calib.io.bag import BagError, BagWriter
from rps_calib.nodes import qos
from rps_calib.nodes.bag_ros import message_class
from rps_calib.nodes.common import (answer_always, declare_all, failed_response, help_text,
                                    Param, run_node)
from rps_calib.suite import names
from rps_calib_msgs.msg import KinematicParameters, Measurement
from rps_calib_msgs.srv import StartRecording

#: Relative names, resolved against the node's namespace (absolute names stay as they are).
DEFAULT_TOPICS = (names.MEASUREMENTS, names.JOINT_STATES, names.PROBE_CONTACT,
                  names.KINEMATIC_PARAMETERS)
DEFAULT_FLUSH_TOPICS = (names.MEASUREMENTS, names.KINEMATIC_PARAMETERS)
CAMPAIGN_STATUS_TOPIC = names.COLLECT_MEASUREMENTS_STATUS
#: In the output directory while a bag is open: its name and topics (see the docstring).
RECORDING_MARKER = '.recording.json'
_ACTIVE = (GoalStatus.STATUS_ACCEPTED, GoalStatus.STATUS_EXECUTING,
           GoalStatus.STATUS_CANCELING)
#: Keys of custom_data that accumulate ids seen in the messages.
_ID_FIELDS = {Measurement: ('campaign_ids', 'campaign_id'),
              KinematicParameters: ('parameter_set_ids', 'id')}


PARAMS = (
    Param('output_dir', '.', "directory that receives the bag directories ('' = the "
          "machine's STATE/bags, see rps_calib.suite.names)"),
    Param('topics', DEFAULT_TOPICS, 'topics recorded when a start request names none'),
    Param('flush_topics', DEFAULT_FLUSH_TOPICS,
          'topics whose every message is flushed and fsynced to disk'),
    Param('flush_period', 0.5, '[s] flush period of the other topics', 0.01, 60.0),
    Param('discovery_period', 0.1, '[s] how often to look for new publishers', 0.01, 10.0),
    Param('bag_name', '', "bag to start recording at launch; '' = wait for a request"),
    Param('record_campaigns', False, 'record one bag per /rps/collect_measurements goal'),
    Param('campaign_grace', 1.0, '[s] campaign mode: how long the bag stays open after the '
          'goal ended, for records still in flight', 0.0, 60.0),
    Param('preroll', 10.0, '[s] messages kept in memory in campaign mode, so that a campaign '
          'bag starts at the goal acceptance even if its status comes late', 0.0, 600.0),
)


def _now_text():
    return datetime.now(timezone.utc).strftime('%Y%m%dT%H%M%S')


def _offered_profile(endpoint_qos):
    profile = qos.from_rclpy_qos(endpoint_qos)
    if profile.history in ('keep_last', 'keep_all') and profile.depth > 0:
        return profile
    depth = 1 if profile.durability == 'transient_local' else 10
    return profile.replace(history='keep_last', depth=depth)


class _Topic:
    """A subscribed topic: its type, offered profiles and the last latched message."""

    def __init__(self, name, type_name, message_type, offered, transient_local):
        self.name = name
        self.type_name = type_name
        self.message_type = message_type
        self.offered = offered
        self.transient_local = transient_local
        self.subscription = None
        self.last = None


class Recorder(Node):
    """Records the configured topics into one bag at a time."""

    def __init__(self):
        super().__init__('recorder')
        values = declare_all(self, PARAMS)
        self.output_dir = Path(values['output_dir']
                               or names.state_root(self.get_namespace()) / 'bags')
        self.default_topics = [self._resolve(t) for t in values['topics'] if t]
        self.flush_topics = {self._resolve(t) for t in values['flush_topics'] if t}
        self.topics = {}
        self.writer = None
        self.bag_topics = ()
        self.unflushed = False
        self.ids = {}
        self.campaign_goal = None
        self.start_service = self.create_service(
            StartRecording, names.RECORDER_START, self.start_callback)
        self.stop_service = self.create_service(Trigger, names.RECORDER_STOP,
                                                self.stop_callback)
        self.discovery_timer = self.create_timer(
            values['discovery_period'], self.discovery_callback)
        self.flush_timer = self.create_timer(
            values['flush_period'], self.flush_callback)
        self.preroll = deque()
        self.preroll_period = None
        self.seen_goals = set()
        self.pending_stop = None
        self.campaign_grace = values['campaign_grace']
        self.started_ns = self.get_clock().now().nanoseconds
        if values['record_campaigns']:
            self.preroll_period = int(values['preroll'] * 1e9)
            self.status_subscription = self.create_subscription(
                GoalStatusArray, CAMPAIGN_STATUS_TOPIC, self.campaign_status_callback,
                qos.ACTION_STATUS)
        bag_name = values['bag_name']
        if bag_name:
            self.start(bag_name, [])
        elif not values['record_campaigns']:    # (campaign mode: the goal status reopens)
            self._resume()

    def _resume(self):
        """Go on recording what a predecessor that died recording recorded (its marker)."""
        try:
            marker = json.loads((self.output_dir / RECORDING_MARKER).read_text())
            bag, topics = str(marker['bag']), [str(t) for t in marker['topics']]
        except FileNotFoundError:
            return
        except (OSError, ValueError, KeyError, TypeError) as exc:
            self.get_logger().error(f'ignored {self.output_dir / RECORDING_MARKER}: {exc}')
            return
        base = bag.split('_resumed_')[0]
        try:
            path = self.start(f'{base}_resumed_{_now_text()}', topics)
        except (BagError, OSError) as exc:
            self.get_logger().error(f'cannot go on recording {bag}: {exc}')
            return
        self.get_logger().warning(f'the recorder stopped while recording {bag} (recover it '
                                  f'with rps-calib bag recover); going on in {path}')

    # -- bags ---------------------------------------------------------------------------------

    def start(self, bag_name, topics, since=None):
        """Open a new bag; return its path.

        Parameters
        ----------
        bag_name : str
            Plain directory name ('' = ``rps_<UTC time>``).
        topics : list of str
            Topics to record ([] = the ``topics`` parameter).
        since : int, optional
            Also write the buffered messages received at or after this time, ns
            (campaign mode: the goal's acceptance time).

        Raises
        ------
        BagError
            If a bag is already open or the name is not a plain directory name.
        """
        if self.writer is not None:
            raise BagError(f'already recording {self.writer.bag_dir}; stop it first')
        bag_name = bag_name or f'rps_{_now_text()}'
        if os.sep in bag_name or bag_name in ('.', '..'):
            raise BagError(f'bag name {bag_name!r} must be a plain name, not a path')
        topics = [self._resolve(t) for t in topics if t] or self.default_topics
        writer = BagWriter(self.output_dir / bag_name, custom_data={
            'recorder': 'rps_calib recorder', 'started': datetime.now(timezone.utc).isoformat(),
            'namespace': self.get_namespace(), 'topics': ','.join(topics)})
        self.writer = writer
        self.bag_topics = tuple(topics)
        self.ids = {}
        for topic in self.topics.values():
            if topic.name in self.bag_topics:
                self._add_to_bag(topic, since)
        if since is not None:
            for topic, *stored in self.preroll:
                if stored[1] >= since and topic.name in self.bag_topics:
                    self._store(topic, *stored)
        self.discovery_callback()
        (self.output_dir / RECORDING_MARKER).write_text(json.dumps(
            {'bag': bag_name, 'topics': list(topics)}))
        self.get_logger().info(f'recording {topics} to {writer.bag_dir}')
        return writer.bag_dir

    def _resolve(self, topic):
        """The absolute name of ``topic`` (relative names: in the node's namespace)."""
        try:
            return self.resolve_topic_name(topic)
        except Exception as exc:  # noqa: BLE001 -- rclpy raises several types here
            raise BagError(f'topic {topic!r} is not a valid topic name: {exc}') from None

    def stop(self):
        """Close the open bag; return ``(path, message counts per topic)``."""
        if self.writer is None:
            raise BagError('not recording')
        writer, self.writer = self.writer, None
        counts = {name: info.message_count for name, info in writer.topics.items()}
        writer.close()
        (self.output_dir / RECORDING_MARKER).unlink(missing_ok=True)
        self.bag_topics = ()
        self.get_logger().info(f'closed {writer.bag_dir}: {counts}')
        return writer.bag_dir, counts

    def _add_to_bag(self, topic, since=None):
        self.writer.add_topic(topic.name, topic.type_name, topic.offered)
        if topic.last is not None and (since is None or topic.last[1] < since):
            self._store(topic, *topic.last)

    def _store(self, topic, data, log_time, publish_time, sequence):
        sync = topic.name in self.flush_topics or topic.transient_local
        self.writer.write(topic.name, data, log_time, publish_time, sequence, sync=sync)
        self.unflushed = not sync
        if topic.message_type in _ID_FIELDS:
            self._note_id(topic.message_type, data)

    # -- discovery and messages ---------------------------------------------------------------

    def discovery_callback(self):
        """Subscribe to wanted topics that have publishers now."""
        wanted = set(self.default_topics) | set(self.bag_topics)
        types = dict(self.get_topic_names_and_types())
        for name in sorted(wanted - set(self.topics)):
            endpoints = self.get_publishers_info_by_topic(name)
            if not endpoints or name not in types:
                continue
            type_name = types[name][0]
            try:
                message_type = message_class(type_name)
            except BagError as exc:
                self.get_logger().error(f'cannot record {name}: {exc}', once=True)
                continue
            offered = tuple(_offered_profile(e.qos_profile) for e in endpoints)
            reliable = all(p.reliability == 'reliable' for p in offered)
            latched = all(p.durability == 'transient_local' for p in offered)
            request = qos.request(reliable, latched)
            topic = _Topic(name, type_name, message_type, offered, latched)
            topic.subscription = self.create_subscription(
                message_type, name, self._make_callback(topic), request, raw=True)
            self.topics[name] = topic
            if self.writer is not None and name in self.bag_topics:
                self._add_to_bag(topic)

    def _make_callback(self, topic):
        def callback(data, info):
            self.message_callback(topic, data, info)
        return callback

    def message_callback(self, topic, data, info):
        """Store one received message (CDR bytes) in the open bag."""
        log_time = self.get_clock().now().nanoseconds
        publish_time = info.get('source_timestamp') or log_time
        sequence = info.get('publication_sequence_number') or 0
        if topic.transient_local:
            topic.last = (data, log_time, publish_time, sequence)
        if self.preroll_period is not None:
            self.preroll.append((topic, data, log_time, publish_time, sequence))
            oldest = log_time - self.preroll_period
            while self.preroll and self.preroll[0][2] < oldest:
                self.preroll.popleft()
        if self.writer is not None and topic.name in self.bag_topics:
            try:
                self._store(topic, data, log_time, publish_time, sequence)
            except OSError as exc:
                self._write_failed(exc)

    def _write_failed(self, exc):
        """A write to the open bag failed (a full disk): stop recording, keep what is written
        (``rps-calib bag recover`` repairs it), say so; the node goes on serving."""
        writer, self.writer, self.bag_topics = self.writer, None, ()
        try:
            writer.close()
        except OSError:
            pass        # the unfinished file stays for bag recover; the marker names it
        self.get_logger().error(f'cannot write {writer.bag_dir}: {exc.strerror}; recording '
                                'stopped (recover the bag with rps-calib bag recover)')

    def _note_id(self, message_type, data):
        key, field = _ID_FIELDS[message_type]
        value = getattr(deserialize_message(data, message_type), field)
        ids = self.ids.setdefault(key, [])
        if value and value not in ids:
            ids.append(value)
            self.writer.set_custom_data({key: ','.join(ids)})

    def flush_callback(self):
        """Flush the open bag if messages were written since the last flush."""
        if self.writer is not None and self.unflushed:
            try:
                self.writer.flush()
            except OSError as exc:
                self._write_failed(exc)
            self.unflushed = False

    # -- services and campaigns ---------------------------------------------------------------

    @answer_always(failed_response)
    def start_callback(self, request, response):
        try:
            response.path = str(self.start(request.bag_name, list(request.topics)))
            response.success = True
            response.message = f'recording to {response.path}'
        except (BagError, OSError, ValueError) as exc:
            response.success = False
            response.message = str(exc)
        return response

    @answer_always(failed_response)
    def stop_callback(self, request, response):
        try:
            path, counts = self.stop()
            response.success = True
            response.message = f'{path}: {sum(counts.values())} messages {counts}'
        except (BagError, OSError) as exc:
            response.success = False
            response.message = str(exc)
        return response

    def campaign_status_callback(self, message):
        """Record each /rps/collect_measurements goal from its acceptance to its end.

        A goal first seen already active starts a bag holding the buffered
        messages since the goal's acceptance stamp; one first seen already
        finished (the status arrived late) is written from the buffer.  Either
        bag closes ``campaign_grace`` seconds after the goal ended.
        """
        for status in message.status_list:
            goal = bytes(status.goal_info.goal_id.uuid).hex()
            accepted = Time.from_msg(status.goal_info.stamp).nanoseconds
            if goal == self.campaign_goal:
                if status.status not in _ACTIVE:
                    self.campaign_goal = None
                    self.pending_stop = self.create_timer(self.campaign_grace,
                                                          self.pending_stop_callback)
                continue
            if goal in self.seen_goals:
                continue
            self.seen_goals.add(goal)
            if self.pending_stop is not None:
                self.pending_stop_callback()
            if self.writer is not None or accepted < self.started_ns:
                continue
            try:
                self.start(f'campaign_{_now_text()}_{goal[:8]}', [], since=accepted)
            except (BagError, OSError) as exc:
                self.get_logger().error(f'cannot record the campaign: {exc}')
                continue
            if status.status in _ACTIVE:
                self.campaign_goal = goal
            else:
                self.pending_stop = self.create_timer(self.campaign_grace,
                                                      self.pending_stop_callback)

    def pending_stop_callback(self):
        """Close a finished campaign's bag once its last messages had time to arrive."""
        timer, self.pending_stop = self.pending_stop, None
        if timer is not None:
            self.destroy_timer(timer)
        if self.writer is not None:
            self.stop()

    def destroy_node(self):
        if self.writer is not None:
            self.stop()
        return super().destroy_node()


HELP = help_text('recorder', __doc__, PARAMS)


def main(args=None):
    """Entry point of the ``recorder`` executable; ``--help`` prints usage without ROS."""
    # A single-threaded executor, as rclpy.spin: the callbacks share the open bag unlocked.
    return run_node(Recorder, 'recorder', HELP, args=args, threads=1,
                    errors=(BagError, ValueError))


if __name__ == '__main__':
    sys.exit(main())
