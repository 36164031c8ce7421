"""Benchmark: the 50-pose campaign on one host, on two hosts, and on two hosts with link faults.

Each case starts a fresh suite on the same machine (random machine 31, time scale 50) and
runs test/suite_client.py (campaign of ``--poses`` D-optimal poses on two planes, recorded;
calibrate with apply; move_focus):

* ``same_host``: every node and the client on this host's loopback (LOCALHOST);
* ``two_hosts``: the driver in the ``machine`` network namespace, the rest and the client
  in ``workstation`` (test/two_hosts.py), DDS only over their link;
* ``two_hosts_netem``: the same with 20 ms one-way delay and 2 % loss on each direction of
  the link from the start (test/link_relay.py: this kernel has no ``sch_netem``);
* ``two_hosts_netem_fast_heartbeat``: the same faults, every process with
  ``config/fastdds_lossy_link.xml`` (100 ms heartbeats instead of Fast DDS's 3 s);
* ``two_hosts_cut``: the link cut for 5 s once a third of the poses are done;
* ``two_hosts_driver_gone``: once a third of the poses are done the link is cut for good
  and the driver killed (the machine's host is gone): how long until the campaign ends,
  and why.

Per case: the campaign's wall time, result code and reason, records reported and
received, records received twice, whether the records equal the same-host run's (the
first k of them for a campaign that ended early), the bag's records, the calibration and
the move's result codes, and the link's frame counts. Prints a table and writes
``bench/results/two_hosts.json``. Needs root (network namespaces); runs only the cases
asked for.

Usage: ``python bench/bench_two_hosts.py [--poses 50] [--cases same_host,two_hosts,...]``
"""
import argparse
import datetime
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import threading
import time

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'test'))

import two_hosts  # noqa: E402

from rps_calib import handoff  # noqa: E402
from rps_calib.io.bag import BagError, read_measurements  # noqa: E402
from rps_calib.io.machine_file import random_machine  # noqa: E402
from rps_calib.suite.domain_lease import DomainLease  # noqa: E402
from rps_calib.suite.process_group import format_parameter, node_environment  # noqa: E402

RESULTS = ROOT / 'bench' / 'results' / 'two_hosts.json'
CLIENT = ROOT / 'test' / 'suite_client.py'
BIN = ROOT / 'install' / 'rps_calib' / 'lib' / 'rps_calib'
TIME_SCALE = 50.0
WORKSTATION = ('kinematics', 'controller', 'calibration', 'recorder')
CASES = ('same_host', 'two_hosts', 'two_hosts_netem', 'two_hosts_netem_fast_heartbeat',
         'two_hosts_cut', 'two_hosts_driver_gone')
#: Fast DDS profile of the ``..._fast_heartbeat`` case (100 ms heartbeats).
LOSSY_LINK_PROFILE = ROOT / 'config' / 'fastdds_lossy_link.xml'
DELAY_MS, LOSS_PCT = 20.0, 2.0
CUT_S = 5.0


def _say(text):
    print(text, file=sys.stderr, flush=True)


def _argv(name, **params):
    argv = [str(BIN / name), '--ros-args']
    for key, value in params.items():
        argv += ['-p', f'{key}:={format_parameter(value)}']
    return argv


def _params(tmp, machine_file):
    key = handoff.ensure_key(tmp / 'handoff.key')
    return {'driver': {'machine_file': str(machine_file), 'time_scale': TIME_SCALE},
            'operator_sim': {'machine_file': str(machine_file)},
            'kinematics': {},
            'controller': {'state_dir': str(tmp / 'state'), 'key_file': str(key)},
            'calibration': {'key_file': str(key)},
            'recorder': {'output_dir': str(tmp / 'bags')}}


def _client(command, env, out, poses, on_feedback=None):
    """Run the client; return (its JSON, its output lines as (time.monotonic(), line))."""
    process = subprocess.Popen([*command, sys.executable, str(CLIENT), '--out', str(out),
                                '--poses', str(poses), '--timeout', '600'],
                               env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines = []
    try:
        for line in process.stdout:
            lines.append((time.monotonic(), line))
            if line.startswith('FEEDBACK a') and on_feedback is not None:
                on_feedback(int(line.split()[2]))
        process.wait(60.0)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(10.0)
    if not out.exists():
        raise RuntimeError('the client wrote nothing:\n' + ''.join(x for _, x in lines[-40:]))
    return json.loads(out.read_text()), lines


def _same_host(tmp, machine_file, poses, domain):
    env = node_environment(dict(os.environ, ROS_DOMAIN_ID=str(domain),
                                ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST'))
    env.pop('ROS_STATIC_PEERS', None)
    params = _params(tmp, machine_file)
    processes = []
    try:
        for name in ('driver', 'operator_sim', *WORKSTATION):
            log = open(tmp / f'{name}.log', 'ab')
            processes.append(subprocess.Popen(_argv(name, **params[name]), env=env,
                                              stdout=log, stderr=subprocess.STDOUT,
                                              stdin=subprocess.DEVNULL,
                                              start_new_session=True))
        report, _ = _client([], env, tmp / 'client.json', poses)
    finally:
        for process in processes:
            process.send_signal(2)
        for process in processes:
            try:
                process.wait(10.0)
            except subprocess.TimeoutExpired:
                process.kill()
    report['bags'] = str(tmp / 'bags')
    return report, {}


def _two_hosts(tmp, machine_file, poses, domain, case):
    params = _params(tmp, machine_file)
    extra = {}
    base = dict(os.environ)
    if case.endswith('fast_heartbeat'):
        base['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(LOSSY_LINK_PROFILE)
    with two_hosts.TwoHosts(domain, tmp / 'logs') as hosts:
        if case.startswith('two_hosts_netem'):
            hosts.impair(DELAY_MS, LOSS_PCT)
        hosts.start('machine', 'driver', _argv('driver', **params['driver']), env=base)
        hosts.start('machine', 'operator_sim', _argv('operator_sim', **params['operator_sim']),
                    env=base)
        for name in WORKSTATION:
            hosts.start('workstation', name, _argv(name, **params[name]), env=base)
        fired = threading.Event()
        trigger = max(1, poses // 3)

        def on_feedback(index):
            if index < trigger or fired.is_set():
                return
            fired.set()
            extra['fault_at_pose'] = index
            extra['fault_at'] = time.monotonic()
            hosts.impair(loss_pct=100.0)
            if case == 'two_hosts_cut':
                timer = threading.Timer(CUT_S, hosts.impair)
                timer.start()
                extra['restored_after_s'] = CUT_S
            else:
                hosts.processes['driver'].kill()

        report, lines = _client(hosts.command('workstation', []),
                                hosts.env('workstation', base),
                                tmp / 'client.json', poses,
                                on_feedback if case in ('two_hosts_cut',
                                                        'two_hosts_driver_gone') else None)
        extra['link_frames_forwarded_dropped'] = hosts.link_stats()
        ended = [at for at, line in lines if line.startswith('STEP calibrate')]
        if 'fault_at' in extra and ended:
            extra['campaign_ended_after_fault_s'] = round(ended[0] - extra['fault_at'], 2)
        extra.pop('fault_at', None)
        codes = {key: hosts.stop(key) for key in list(hosts.processes)}
        extra['exit_codes'] = codes
    report['bags'] = str(tmp / 'bags')
    return report, extra


def _summary(report, reference):
    campaign = report['campaigns']['a']
    records = campaign['records']
    out = {'wall_s': round(campaign['wall_s'], 2), 'error_code': campaign['error_code'],
           'error_string': campaign['error_string'],
           'records_reported': campaign['records_reported'], 'records_received': len(records),
           'duplicates': campaign['duplicates'],
           'indices_contiguous': [r[0] for r in records] == list(range(len(records))),
           'calibrate_code': report['calibrate']['error_code'],
           'move_focus_code': report['move_focus']['error_code']}
    if reference is not None:
        ref = reference['campaigns']['a']['records']
        out['records_equal_same_host'] = records == ref[:len(records)]
    try:
        bag = read_measurements(Path(report['bags']) / 'a', 'a')
        out['bag_records'] = len(bag)
    except BagError as exc:
        out['bag_records'] = f'unreadable: {exc}'
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--poses', type=int, default=50)
    parser.add_argument('--cases', default=','.join(CASES))
    args = parser.parse_args(argv)
    cases = [c for c in args.cases.split(',') if c]
    unknown = sorted(set(cases) - set(CASES))
    if unknown:
        parser.error(f'--cases: unknown {unknown}; known {list(CASES)}')
    reason = two_hosts.unavailable()
    if reason and cases != ['same_host']:
        parser.error(f'two hosts need network namespaces: {reason}')
    lease = DomainLease(offset=71)
    results = {}
    reference = None
    with tempfile.TemporaryDirectory(prefix='bench_two_hosts_') as tmp:
        tmp = Path(tmp)
        machine_file = tmp / 'machine.yaml'
        random_machine(31).to_yaml(machine_file)
        for case in (['same_host'] if 'same_host' not in cases else []) + cases:
            _say(f'bench_two_hosts: {case} ({args.poses} poses)')
            case_dir = tmp / case
            case_dir.mkdir(exist_ok=True)
            started = time.monotonic()
            if case == 'same_host':
                if reference is not None:
                    continue
                report, extra = _same_host(case_dir, machine_file, args.poses,
                                           lease.domain_id)
                reference = report
            else:
                report, extra = _two_hosts(case_dir, machine_file, args.poses,
                                           lease.domain_id, case)
            summary = _summary(report, None if case == 'same_host' else reference)
            summary['total_s'] = round(time.monotonic() - started, 2)
            summary.update(extra)
            results[case] = summary
            _say(f'  {json.dumps(summary)}')
    lease.release()
    out = {'date': datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'),
           'poses': args.poses, 'time_scale': TIME_SCALE,
           'faults': {'delay_ms': DELAY_MS, 'loss_pct': LOSS_PCT, 'cut_s': CUT_S},
           'link': 'user-space relay between two veth pairs (test/link_relay.py; no '
                   'sch_netem in this kernel)',
           'cases': results}
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(out, indent=2) + '\n')
    print(f'{"case":<32}{"wall s":>8}{"code":>6}{"records":>9}{"twice":>7}{"equal":>7}  reason')
    for case, s in results.items():
        print(f'{case:<32}{s["wall_s"]:>8.1f}{str(s["error_code"]):>6}'
              f'{s["records_received"]:>9}{s["duplicates"]:>7}'
              f'{str(s.get("records_equal_same_host", "-")):>7}  {s["error_string"][:60]}')
    print(f'wrote {RESULTS}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
