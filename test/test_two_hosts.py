"""The suite split across two hosts (network namespaces), against the same run on one host.

One host: every node and the client on this host's loopback (a leased domain). Two hosts
(test/two_hosts.py): the driver (the machine and its simulated operator) in the
``machine`` namespace; kinematics, controller, calibration, recorder and the client in the
``workstation`` namespace; DDS between them only over their veth link. The same sequence
runs on both (test/suite_client.py: campaign ``a`` -> calibrate with apply -> move_focus
-> campaign ``b``) on the same machine file, so its records, the identified set and the
true focus after the move must be equal, bit for bit; on two hosts campaign ``b`` runs
with 20 ms delay and 2 % loss on each direction of the link (and the lossy-link Fast DDS
profile, config/fastdds_lossy_link.xml). Meanwhile a raw capture on the
host's non-loopback interfaces must see no RTPS packet, and the namespaces are gone
after the test.
"""
import json
import os
import subprocess
import sys

import node_harness
import pytest
from rps_calib_msgs.action import Calibrate, CollectMeasurements, MoveFocus
import two_hosts

from rps_calib import handoff
from rps_calib.io.bag import read_measurements
from rps_calib.io.machine_file import random_machine
from rps_calib.suite.process_group import format_parameter

CLIENT = node_harness.ROOT / 'test' / 'suite_client.py'
MACHINE = random_machine(31)
TIME_SCALE = 50.0
POSES = 12
#: Poses of campaign ``b`` (under delay and loss).
SECOND = 4
#: The two hosts run with the lossy-link profile (100 ms heartbeats): with Fast DDS's
#: default 3 s a lost sample stalls its round trip that long and campaign ``b`` takes
#: several times as long (bench/bench_two_hosts.py measures both); the records are the same.
PROFILE = node_harness.ROOT / 'config' / 'fastdds_lossy_link.xml'
#: Link faults of campaign ``b`` on two hosts: one-way delay, ms, and loss, %.
DELAY_MS, LOSS_PCT = 20.0, 2.0
TIMEOUT = 300.0
WORKSTATION = ('kinematics', 'controller', 'calibration', 'recorder')

needs_namespaces = pytest.mark.skipif(bool(two_hosts.unavailable()),
                                      reason=f'two hosts in network namespaces: '
                                             f'{two_hosts.unavailable() or "available"}')


def _argv(name, **params):
    argv = [str(node_harness.executable(name)), '--ros-args']
    for key, value in params.items():
        argv += ['-p', f'{key}:={format_parameter(value)}']
    return argv


def _params(tmp):
    key = handoff.ensure_key(tmp / 'handoff.key')
    return {'driver': {'machine_file': str(tmp.parent / 'machine.yaml'),
                       'time_scale': TIME_SCALE},
            'operator_sim': {'machine_file': str(tmp.parent / 'machine.yaml')},
            'kinematics': {},
            'controller': {'state_dir': str(tmp / 'state'), 'key_file': str(key)},
            'calibration': {'key_file': str(key)},
            'recorder': {'output_dir': str(tmp / 'bags')}}


def _client(command, env, out, on_line=None):
    """Run the client to its end; return its JSON. ``on_line(line, stdin)`` sees its output."""
    process = subprocess.Popen([*command, sys.executable, str(CLIENT), '--out', str(out),
                                '--poses', str(POSES), '--second', str(SECOND),
                                '--pause-before-second', '--timeout', str(TIMEOUT)],
                               env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines = []
    try:
        for line in process.stdout:
            lines.append(line)
            if line.startswith('PAUSE'):
                if on_line is not None:
                    on_line(line)
                process.stdin.write('\n')
                process.stdin.flush()
        assert process.wait(TIMEOUT) == 0, ''.join(lines[-50:])
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(10.0)
    return json.loads(out.read_text())


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('two_hosts')
    MACHINE.to_yaml(tmp / 'machine.yaml')
    out = {}
    with node_harness.Harness(tmp / 'one', offset=67, timeout=60.0) as h:
        params = _params(tmp / 'one')
        for name in ('driver', 'operator_sim', *WORKSTATION):
            h.start(name, **params[name])
        out['one'] = _client([], h.env, tmp / 'one.json')
        out['one']['bags'] = tmp / 'one' / 'bags'
        for name in ('driver', 'operator_sim', *WORKSTATION):
            h.stop_cleanly(name)
        domain = h.domain_id
        params = _params(tmp / 'two')
        capture = two_hosts.RtpsCapture().start()
        try:
            with two_hosts.TwoHosts(domain, tmp / 'two' / 'logs') as hosts:
                base = dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=str(PROFILE))
                hosts.start('machine', 'driver', _argv('driver', **params['driver']), env=base)
                hosts.start('machine', 'operator_sim',
                            _argv('operator_sim', **params['operator_sim']), env=base)
                for name in WORKSTATION:
                    hosts.start('workstation', name, _argv(name, **params[name]), env=base)
                out['two'] = _client(hosts.command('workstation', []),
                                     hosts.env('workstation', base),
                                     tmp / 'two.json',
                                     lambda line: hosts.impair(DELAY_MS, LOSS_PCT))
                out['two']['bags'] = tmp / 'two' / 'bags'
                out['link'] = hosts.link_stats()
                hosts.impair()
                out['codes'] = {key: hosts.stop(key) for key in list(hosts.processes)}
        finally:
            capture.stop()
        out['capture'] = capture
        out['left'] = two_hosts.host_namespaces()
    return out


@needs_namespaces
def test_two_hosts_give_the_records_of_one_host(runs):
    one, two = runs['one'], runs['two']
    for name, count in (('a', POSES), ('b', SECOND)):
        for run in (one, two):
            campaign = run['campaigns'][name]
            assert campaign['error_code'] == CollectMeasurements.Result.SUCCESSFUL, campaign
            assert campaign['records_reported'] == count + 2
            assert len(campaign['records']) == count + 2
        # The same records, bit for bit, live and in the recorder's bags.
        assert two['campaigns'][name]['records'] == one['campaigns'][name]['records'], name
        bags = [read_measurements(run['bags'] / name, name) for run in (one, two)]
        assert (bags[1].legs == bags[0].legs).all() and (bags[1].table_xy ==
                                                         bags[0].table_xy).all()
    for run in (one, two):
        assert run['calibrate']['error_code'] == Calibrate.Result.SUCCESS, run['calibrate']
        assert run['move_focus']['error_code'] == MoveFocus.Result.SUCCESSFUL, \
            run['move_focus']
    assert two['calibrate']['values'] == one['calibrate']['values']
    assert two['move_focus']['true_focus'] == one['move_focus']['true_focus']
    assert set(runs['codes'].values()) == {0}, runs['codes']
    forwarded, dropped = runs['link']
    assert forwarded > 1000 and dropped > 0     # the traffic went over the faulty link


@needs_namespaces
def test_no_dds_packet_on_the_hosts_interfaces_and_nothing_left(runs):
    capture = runs['capture']
    assert capture.rtps == 0, capture.rtps_samples
    assert runs['left'] == []


def test_the_capture_recognises_rtps_over_udp():
    """The capture's parser on hand-made frames: RTPS over UDP/IPv4, IPv6, VLAN; not TCP."""
    def ipv4(protocol, payload):
        header = bytes([0x45, 0, 0, 20 + len(payload), 0, 0, 0, 0, 64, protocol, 0, 0]) \
            + bytes([10, 0, 0, 1, 10, 0, 0, 2])
        return header + payload
    udp = bytes(8) + b'RTPS\x02\x03'
    ethernet = bytes(12)
    assert two_hosts._udp_payload(ethernet + b'\x08\x00' + ipv4(17, udp)).startswith(b'RTPS')
    assert two_hosts._udp_payload(ethernet + b'\x81\x00\x00\x07\x08\x00'
                                  + ipv4(17, udp)).startswith(b'RTPS')
    ipv6 = bytes([0x60, 0, 0, 0, 0, len(udp), 17, 64]) + bytes(32)
    assert two_hosts._udp_payload(ethernet + b'\x86\xdd' + ipv6 + udp).startswith(b'RTPS')
    assert not two_hosts._udp_payload(ethernet + b'\x08\x00' + ipv4(6, udp))
    assert not two_hosts._udp_payload(ethernet + b'\x08\x06' + bytes(28))
