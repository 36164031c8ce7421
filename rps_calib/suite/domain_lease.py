"""An exclusive ``ROS_DOMAIN_ID`` on this machine, held by an ``flock`` (no ROS import).

Every stack this project starts without a ``ROS_DOMAIN_ID`` of the user's (``rps-calib
demo``, the tests, the benchmarks) leases its domain here, so no two of them on one machine
share a domain by accident and cross-talk (one kinematics node adopting another stack's
parameter set).

A lease is an exclusive, non-blocking ``flock`` on ``<lock_dir>/<id>.lock`` for an id in
[:data:`DOMAIN_MIN`, :data:`DOMAIN_MAX`]; the search starts at a place derived from the
pid and a caller's offset and takes the first free id. The kernel drops the lock when the
holder exits, however it exits, so a crashed holder leaves no stale lease. The lock file
descriptor is not inherited by child processes (Python opens it close-on-exec): the lease
lives as long as the process that took it, which must outlive the stack it starts.

Fast DDS maps a domain id to UDP ports up to id 232; ids below :data:`DOMAIN_MIN` are left
to users' own stacks (``ROS_DOMAIN_ID`` 0 is the ROS default).
"""
from contextlib import contextmanager
import fcntl
import os
from pathlib import Path

#: Domain ids leased (inclusive).
DOMAIN_MIN = 102
DOMAIN_MAX = 230
#: Where the lock files live (shared by every user of this machine).
LOCK_DIR = Path('/tmp/rps_calib_test_domains')


class DomainLeaseError(RuntimeError):
    """Every domain id of the range is leased."""


class DomainLease:
    """An exclusive ``ROS_DOMAIN_ID`` until :meth:`release` (or the process exits).

    Parameters
    ----------
    offset : int
        Shifts where the search starts (distinct offsets for leases taken by one process).
    lock_dir : path
        Directory of the lock files (default :data:`LOCK_DIR`).

    Attributes
    ----------
    domain_id : int
        The leased id, in [:data:`DOMAIN_MIN`, :data:`DOMAIN_MAX`].

    Raises
    ------
    DomainLeaseError
        When every id of the range is leased.
    """

    def __init__(self, offset=0, lock_dir=LOCK_DIR):
        lock_dir = Path(lock_dir)
        lock_dir.mkdir(mode=0o777, exist_ok=True)
        try:
            os.chmod(lock_dir, 0o777)
        except PermissionError:
            pass                # another user's directory: already shared
        span = DOMAIN_MAX - DOMAIN_MIN + 1
        start = (os.getpid() * 7 + int(offset) * 13) % span
        self._fd = None
        for k in range(span):
            domain = DOMAIN_MIN + (start + k) % span
            fd = os.open(lock_dir / f'{domain}.lock', os.O_RDWR | os.O_CREAT, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                continue
            self.domain_id, self._fd = domain, fd
            return
        raise DomainLeaseError(f'no free ROS_DOMAIN_ID in {DOMAIN_MIN}-{DOMAIN_MAX} '
                               f'(every lock in {lock_dir} is held)')

    @property
    def held(self):
        """True until :meth:`release`."""
        return self._fd is not None

    def release(self):
        """Give the id back (idempotent)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()


@contextmanager
def domain_for(environ=None, offset=0):
    """The ``ROS_DOMAIN_ID`` a stack started now should use, as a context manager.

    Yields ``(domain_id, leased)``: the user's ``ROS_DOMAIN_ID`` from ``environ`` (default
    ``os.environ``) when it is set (their choice, not leased), else an id leased from
    :class:`DomainLease` and held until the ``with`` block ends.
    """
    environ = os.environ if environ is None else environ
    chosen = environ.get('ROS_DOMAIN_ID', '').strip()
    if chosen:
        yield int(chosen), False
        return
    with DomainLease(offset) as lease:
        yield lease.domain_id, True
