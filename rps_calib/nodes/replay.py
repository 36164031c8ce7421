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
"""
import dataclasses
import sys
import time

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from rps_calib.io.bag import BagError, BagReader
from rps_calib.io.bag.qos import DEFAULT
from rps_calib.nodes.bag_ros import message_class
from rps_calib.nodes.qos import to_rclpy_qos
from rps_calib.nodes.common import (declare_all, help_requested, help_text, Param,
                                    quiet_further_interrupts)
from rps_calib.nodes.compat import SpinThread

#: The replay's ROS parameters (all read-only); :class:`BagReplay`'s arguments override
#: the defaults.
PARAMS = (
    Param('bag', '', 'bag directory to replay (required)'),
    Param('rate', 1.0, '[1] time scale: K times faster than recorded (1.0 = recorded speed)',
          1e-3, 1e6),
    Param('topics', ('',), 'topics to replay; empty = all'),
    Param('wait_subscribers', 0, '[1] start once every replayed topic has this many '
          'subscribers', 0, 1000),
    Param('wait_timeout', 10.0, '[s] give up waiting for subscribers after this long'),
    Param('linger', 1.0, '[s] keep publishing endpoints alive after the last message'),
)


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
        given = {'bag': bag_dir or None, 'rate': rate,
                 'topics': tuple(topics) if topics else None,
                 'wait_subscribers': wait_subscribers, 'wait_timeout': wait_timeout,
                 'linger': linger}
        values = declare_all(self, [
            p if given[p.name] is None else dataclasses.replace(p, default=p.type(given[p.name]))
            for p in PARAMS])
        self.bag_dir = values['bag']
        if not self.bag_dir:
            raise ValueError('parameter bag (the bag directory) is required')
        self.rate = values['rate']
        self.wait_subscribers = values['wait_subscribers']
        self.wait_timeout = values['wait_timeout']
        self.linger = values['linger']
        wanted = [t for t in values['topics'] if t] or None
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
        node = BagReplay(bag_dir, rate, topics, wait_subscribers, wait_timeout, linger)
        return _run_spinning(node, progress)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def _run_spinning(node, progress):
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = SpinThread(executor, 'replay spin')
    try:
        return node.run(progress)
    finally:
        spinner.stop(5.0)
        executor.shutdown()


HELP = help_text('replay', __doc__, PARAMS)


def main(args=None):
    """Entry point of the ``replay`` executable; ``--help`` prints usage without ROS.

    Not :func:`~rps_calib.nodes.common.run_node`: the replay ends by itself when the bag
    is done, and its publishing runs on the main thread.
    """
    if help_requested(args):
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
    except (BagError, ValueError, TimeoutError) as exc:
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
