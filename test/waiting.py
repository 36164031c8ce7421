"""The one wait of the tests: poll a condition until it holds or a deadline passes.

A test never waits a fixed time for something to happen: it names the condition that
shows it happened and polls it with a deadline (:func:`wait_for`), so a slow machine only
makes the test slower, never wrong, and a wait that times out says what did not happen.
A fixed ``time.sleep`` stays only where letting time pass is the behaviour under test
(e.g. showing that nothing more arrives), with a comment saying so.

:func:`messages_written` is such a condition for a bag a recorder is still writing.

Used by :mod:`node_harness` (whose :meth:`~node_harness.Harness.wait_for` adds the node
logs and watches the node processes), by the helper processes (``suite_client.py``) and
by tests that wait for plain processes or files.
"""
from pathlib import Path
import struct
import time

from mcap.exceptions import McapError
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader

#: Default poll interval, s.
INTERVAL = 0.02


class WaitTimeout(AssertionError):
    """A condition did not hold within its deadline; the message names it."""


def poll(predicate, timeout, interval=INTERVAL, check=None):
    """Poll ``predicate()`` until it returns a true value or ``timeout`` s have passed.

    Parameters
    ----------
    predicate : callable
        No arguments; a true return value ends the wait.
    timeout : float
        Longest wait, s (monotonic clock). The predicate is asked at least once, and once
        more at the deadline.
    interval : float
        Pause between two polls, s.
    check : callable, optional
        Called between polls (e.g. raise when a watched process died).

    Returns
    -------
    object
        The predicate's first true value, or None when the deadline passed.
    """
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return None
        if check is not None:
            check()
        time.sleep(min(interval, remaining))


def wait_for(predicate, timeout, what, interval=INTERVAL, check=None, details=None):
    """Poll ``predicate()`` until it returns a true value; return that value.

    Parameters
    ----------
    predicate, timeout, interval, check
        As for :func:`poll`.
    what : str
        What the condition shows, for the error (``'<what>: not within <timeout> s'``).
    details : callable, optional
        Returns text appended to the error (e.g. the logs of the processes involved).

    Raises
    ------
    WaitTimeout
        When the predicate is still false at the deadline.
    """
    value = poll(predicate, timeout, interval, check)
    if not value:
        extra = f'\n{details()}' if details is not None else ''
        raise WaitTimeout(f'{what}: not within {timeout:g} s{extra}')
    return value


def messages_written(bag_dir, topic):
    """How many messages on ``topic`` a bag that may still be open holds on disk so far.

    The recorder flushes a complete chunk after every message of its flush topics (records,
    parameter sets, latched topics), so such messages count as soon as they are written; the
    file is read in order up to the first incomplete record (the one being written).

    Parameters
    ----------
    bag_dir : path
        The bag directory (its one ``*.mcap`` file).
    topic : str
        Absolute topic name.

    Returns
    -------
    int
        0 while the bag has no MCAP file yet.
    """
    files = sorted(Path(bag_dir).glob('*.mcap'))
    if not files:
        return 0
    channels, count = set(), 0
    with open(files[0], 'rb') as stream:
        try:
            for record in StreamReader(stream, skip_magic=False, validate_crcs=False).records:
                if isinstance(record, Channel) and record.topic == topic:
                    channels.add(record.id)
                elif isinstance(record, Message) and record.channel_id in channels:
                    count += 1
        except (McapError, struct.error, EOFError, ValueError):
            pass        # the end of what is written so far
    return count
