"""``replay`` node: republish a bag's messages live, with their QoS and timing.

Run as ``ros2 run rps_calib replay --ros-args -p bag:=DIR [-p rate:=K]`` or
``rps-calib replay DIR --rate K``.  Each topic gets a publisher with the QoS
its recorded publishers offered (as rosbag2 does: the recorded profile when
all recorded offers agree, else the default profile; an unknown history
becomes keep_last 10).  Messages go out as the CDR bytes recorded, in
log-time order, message *i* at ``t0 + (log_time_i - log_time_0) / rate``.
After the last message the publishers stay up for ``linger`` seconds (and
until reliable subscribers acknowledged everything, within that time), so
late subscribers of latched topics still get their message before it exits.

Parameters (all read-only after start):
  bag               string   bag directory
  rate              double   time scale K > 0 (1.0 = recorded speed)
  topics            string[] topics to replay; empty = all
  wait_subscribers  integer  start once every replayed topic has this many subscribers
  wait_timeout      double   [s] give up waiting for subscribers after this long
  linger            double   [s] keep publishers alive after the last message
"""
import importlib
import sys
import threading
import time

import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

from rps_calib.io.bag import BagError, BagReader, QosProfile
from rps_calib.io.bag.definitions import split_type_name
from rps_calib.io.bag.qos import DEFAULT
from rps_calib.nodes.common import quiet_further_interrupts

_POLICIES = {
    'history': HistoryPolicy,
    'reliability': ReliabilityPolicy,
    'durability': DurabilityPolicy,
    'liveliness': LivelinessPolicy,
}
_DURATIONS = ('deadline', 'lifespan', 'liveliness_lease_duration')
#: Depth used when a recorded profile does not say (rmw_qos_profile_default).
DEFAULT_DEPTH = 10


def to_rclpy_qos(profile):
    """Convert a bag :class:`~rps_calib.io.bag.QosProfile` to an rclpy ``QoSProfile``.

    An ``unknown`` or ``system_default`` history, or a keep_last depth of 0,
    becomes keep_last :data:`DEFAULT_DEPTH`.
    """
    history, depth = profile.history, profile.depth
    if history not in ('keep_last', 'keep_all') or (history == 'keep_last' and depth < 1):
        history, depth = 'keep_last', DEFAULT_DEPTH
    values = {name: _POLICIES[name][getattr(profile, name).upper()]
              for name in ('reliability', 'durability', 'liveliness')}
    for name in _DURATIONS:
        sec, nsec = getattr(profile, name)
        values[name] = Duration(nanoseconds=sec * 1_000_000_000 + nsec)
    return QoSProfile(history=HistoryPolicy[history.upper()], depth=max(depth, 1),
                      avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions,
                      **values)


def from_rclpy_qos(qos):
    """Convert an rclpy ``QoSProfile`` (e.g. a discovered offer) to a bag profile."""
    values = {name: getattr(qos, name).name.lower() for name in _POLICIES}
    for name in _DURATIONS:
        nanoseconds = getattr(qos, name).nanoseconds
        values[name] = divmod(nanoseconds, 1_000_000_000)
    return QosProfile(depth=int(qos.depth),
                      avoid_ros_namespace_conventions=bool(qos.avoid_ros_namespace_conventions),
                      **values)


def replay_profile(recorded):
    """Return the bag profile to publish with, from a topic's recorded offers.

    As rosbag2's ``adapt_offer_to_recorded_offers``: the recorded profile when
    all offers agree on the policies that affect compatibility (reliability,
    durability, deadline, liveliness and its lease), else the default profile.
    """
    if not recorded:
        return DEFAULT
    keys = ('reliability', 'durability', 'deadline', 'liveliness', 'liveliness_lease_duration')
    first = recorded[0]
    if all(all(getattr(p, k) == getattr(first, k) for k in keys) for p in recorded[1:]):
        return first
    return DEFAULT


def message_class(type_name):
    """Import the Python message class of ``pkg/msg/Type``.

    Raises
    ------
    BagError
        If the interface package is not installed.
    """
    package, namespace, name = split_type_name(type_name)
    try:
        return getattr(importlib.import_module(f'{package}.{namespace}'), name)
    except (ImportError, AttributeError):
        raise BagError(f'message type {type_name} is not installed here (build the interface '
                       'package and source env.sh)') from None


def schedule(log_times, rate):
    """Return the send offsets (s from the start) of messages with these log times (ns)."""
    if rate <= 0:
        raise ValueError(f'rate must be > 0, got {rate}')
    if not log_times:
        return []
    first = log_times[0]
    return [(t - first) / 1e9 / rate for t in log_times]


class BagReplay(Node):
    """Publishers for the topics of one bag, and the paced replay of its messages."""

    def __init__(self, bag_dir=None, rate=None, topics=None, wait_subscribers=None,
                 wait_timeout=None, linger=None):
        super().__init__('replay')
        read_only = {'read_only': True}
        self.declare_parameter('bag', bag_dir or '', ParameterDescriptor(
            description='bag directory to replay', **read_only))
        self.declare_parameter('rate', 1.0 if rate is None else float(rate), ParameterDescriptor(
            description='[1] time scale: K times faster than recorded',
            floating_point_range=[FloatingPointRange(from_value=1e-3, to_value=1e6)],
            **read_only))
        self.declare_parameter('topics', list(topics or ['']), ParameterDescriptor(
            description='topics to replay; empty = all', **read_only))
        self.declare_parameter('wait_subscribers', int(wait_subscribers or 0),
                               ParameterDescriptor(
                                   description='[1] subscribers each topic must have first',
                                   integer_range=[IntegerRange(from_value=0, to_value=1000)],
                                   **read_only))
        self.declare_parameter('wait_timeout', 10.0 if wait_timeout is None else
                               float(wait_timeout), ParameterDescriptor(
                                   description='[s] how long to wait for subscribers',
                                   **read_only))
        self.declare_parameter('linger', 1.0 if linger is None else float(linger),
                               ParameterDescriptor(
                                   description='[s] keep publishing endpoints alive after '
                                               'the last message', **read_only))
        self.bag_dir = self.get_parameter('bag').value
        if not self.bag_dir:
            raise ValueError('parameter bag (the bag directory) is required')
        self.rate = self.get_parameter('rate').value
        if not self.rate > 0:
            raise ValueError(f'parameter rate must be > 0, got {self.rate}')
        self.wait_subscribers = self.get_parameter('wait_subscribers').value
        self.wait_timeout = self.get_parameter('wait_timeout').value
        self.linger = self.get_parameter('linger').value
        wanted = [t for t in self.get_parameter('topics').value if t] or None
        self.reader = BagReader(self.bag_dir)
        names = wanted or list(self.reader.topics)
        unknown = [t for t in names if t not in self.reader.topics]
        if unknown:
            self.reader.close()
            raise BagError(f'{self.bag_dir}: no topic(s) {unknown}; the bag has '
                           f'{sorted(self.reader.topics)}')
        self.publishers_by_topic = {}
        for name in names:
            info = self.reader.topics[name]
            qos = to_rclpy_qos(replay_profile(info.offered_qos_profiles))
            self.publishers_by_topic[name] = self.create_publisher(
                message_class(info.type), name, qos)
        self.published = {name: 0 for name in names}

    def wait_for_subscribers(self):
        """Block until every publisher has ``wait_subscribers`` subscribers.

        Raises
        ------
        TimeoutError
            After ``wait_timeout`` seconds, naming the topics still short of subscribers.
        """
        deadline = time.monotonic() + self.wait_timeout
        while True:
            short = [t for t, p in self.publishers_by_topic.items()
                     if p.get_subscription_count() < self.wait_subscribers]
            if not short:
                return
            if time.monotonic() > deadline:
                raise TimeoutError(f'topics {short} have fewer than {self.wait_subscribers} '
                                   f'subscribers after {self.wait_timeout} s')
            time.sleep(0.02)

    def run(self, progress=None):
        """Publish every message at its scaled time; return a summary dict."""
        self.wait_for_subscribers()
        messages = list(self.reader.messages(list(self.publishers_by_topic)))
        offsets = schedule([m.log_time for m in messages], self.rate)
        total = len(messages)
        if progress:
            progress(f'replaying {total} messages from {self.bag_dir} at rate {self.rate}')
        start = time.monotonic()
        step = max(1, total // 10)
        for number, (message, offset) in enumerate(zip(messages, offsets), start=1):
            delay = start + offset - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            self.publishers_by_topic[message.topic].publish(message.data)
            self.published[message.topic] += 1
            if progress and (number % step == 0 or number == total):
                progress(f'  {number}/{total} messages')
        elapsed = time.monotonic() - start
        deadline = time.monotonic() + self.linger
        for publisher in self.publishers_by_topic.values():
            remaining = max(0.0, deadline - time.monotonic())
            publisher.wait_for_all_acked(Duration(nanoseconds=int(remaining * 1e9)))
        time.sleep(max(0.0, deadline - time.monotonic()))
        return {'bag': str(self.bag_dir), 'published': sum(self.published.values()),
                'per_topic': dict(self.published), 'rate': self.rate,
                'wall_time_s': round(elapsed, 6)}

    def destroy_node(self):
        self.reader.close()
        return super().destroy_node()


def replay_bag(bag_dir, rate=1.0, topics=None, wait_subscribers=0, wait_timeout=10.0,
               linger=1.0, progress=None, args=None):
    """Replay a bag in this process (rclpy initialised and shut down here).

    Returns
    -------
    dict
        ``bag``, ``published``, ``per_topic``, ``rate``, ``wall_time_s``.
    """
    rclpy.init(args=args)
    node = None
    try:
        try:
            node = BagReplay(bag_dir, rate, topics, wait_subscribers, wait_timeout, linger)
        except InvalidParameterValueException as exc:
            raise ValueError(str(exc)) from None
        return _run_spinning(node, progress)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def _run_spinning(node, progress):
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=_spin_quietly, args=(executor,), daemon=True)
    spinner.start()
    try:
        return node.run(progress)
    finally:
        executor.shutdown(timeout_sec=1.0)
        spinner.join(timeout=5.0)


def _spin_quietly(executor):
    try:
        executor.spin()
    except (ExternalShutdownException, RuntimeError):
        pass


HELP = __doc__


def main(args=None):
    """Entry point of the ``replay`` executable; ``--help`` prints usage without ROS."""
    argv = sys.argv[1:] if args is None else list(args)
    if '-h' in argv or '--help' in argv:
        print(HELP)
        return 0
    rclpy.init(args=args)
    node = None
    try:
        node = BagReplay()
        summary = _run_spinning(node, lambda text: node.get_logger().info(text))
        node.get_logger().info(f'done: {summary}')
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except (BagError, ValueError, TimeoutError, InvalidParameterValueException) as exc:
        print(f'replay: error: {exc}', file=sys.stderr)
        return 1
    finally:
        quiet_further_interrupts()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        quiet_further_interrupts()


if __name__ == '__main__':
    sys.exit(main())
