"""The locked ``ROS_DOMAIN_ID`` lease shared by the demo, the tests and the benchmarks."""
import subprocess
import sys

import pytest

from rps_calib.suite.domain_lease import (domain_for, DOMAIN_MAX, DOMAIN_MIN, DomainLease,
                                          DomainLeaseError)


def test_two_leases_never_share_an_id_and_a_released_one_is_free_again(tmp_path):
    first = DomainLease(lock_dir=tmp_path)
    second = DomainLease(lock_dir=tmp_path)     # same pid and offset: same starting point
    assert first.domain_id != second.domain_id
    assert DOMAIN_MIN <= first.domain_id <= DOMAIN_MAX
    taken = first.domain_id
    first.release()
    again = DomainLease(lock_dir=tmp_path)
    assert again.domain_id == taken and not first.held
    second.release()
    again.release()


def test_a_lease_held_by_another_process_is_skipped(tmp_path):
    code = ('import sys, time\n'
            'from rps_calib.suite.domain_lease import DomainLease\n'
            f'lease = DomainLease(lock_dir={str(tmp_path)!r})\n'
            'print(lease.domain_id, flush=True)\n'
            'sys.stdin.read()\n')
    holder = subprocess.Popen([sys.executable, '-c', code], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    try:
        held = int(holder.stdout.readline())
        mine = [DomainLease(lock_dir=tmp_path) for _ in range(5)]
        assert held not in [lease.domain_id for lease in mine]
    finally:
        holder.communicate('', timeout=30)
    for lease in mine:
        lease.release()


def test_a_full_range_is_an_error_naming_the_range(tmp_path):
    leases = [DomainLease(lock_dir=tmp_path) for _ in range(DOMAIN_MAX - DOMAIN_MIN + 1)]
    with pytest.raises(DomainLeaseError, match=f'{DOMAIN_MIN}-{DOMAIN_MAX}'):
        DomainLease(lock_dir=tmp_path)
    for lease in leases:
        lease.release()


def test_the_users_domain_is_kept_and_otherwise_one_is_leased():
    with domain_for({'ROS_DOMAIN_ID': '7'}) as (domain_id, leased):
        assert (domain_id, leased) == (7, False)
    with domain_for({}) as (domain_id, leased):
        assert leased and DOMAIN_MIN <= domain_id <= DOMAIN_MAX
