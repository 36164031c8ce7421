"""``rps-calib up``: the node suite as processes, log locations, stop on SIGINT, exit on a death.

``up`` runs as a real process on a private domain (test/node_harness.py's lease); this
process checks over DDS that every node serves, then signals ``up`` or kills a node.
"""
import os
from pathlib import Path
import re
import signal
import subprocess

from click.testing import CliRunner
import node_harness
import numpy as np
import pytest
from rps_calib_msgs.action import Calibrate, CollectMeasurements, MoveFocus
from rps_calib_msgs.msg import Measurement
from rps_calib_msgs.srv import ApplyParameters, ForwardKinematics, StartRecording
import waiting

from rps_calib.calibration.planning.design import make_design
from rps_calib.cli import main as cli
from rps_calib.nodes.compat import call_service
from rps_calib.io.bag import BagReader
from rps_calib.io.bag.recover import recover_bag
from rps_calib.suite.process_group import SYSTEM_NODES

ROOT = Path(__file__).resolve().parents[1]
MACHINE = ROOT / 'config' / 'machine_demo.yaml'
TIMEOUT = 60.0
#: One line per node: name, pid, log path.
NODE_LINE = re.compile(r'^rps-calib up: +(\w+) +pid (\d+) +log (\S+)$', re.MULTILINE)


@pytest.fixture(scope='module')
def harness(tmp_path_factory):
    with node_harness.Harness(tmp_path_factory.mktemp('up'), offset=44,
                              timeout=TIMEOUT) as h:
        yield h


class _Up:
    """One ``rps-calib up`` process; its output goes to a file that is polled."""

    def __init__(self, harness, tmp, *args):
        self.out_path = tmp / 'up.out'
        env = dict(harness.env)
        env.pop('RPS_CALIB_HANDOFF_KEY', None)
        self.out = open(self.out_path, 'wb')
        self.process = subprocess.Popen(
            [str(node_harness.BIN_DIR / 'rps-calib'), 'up', '--state-dir', str(tmp / 'state'),
             '--stop-timeout', '5', *args],
            env=env, stdout=self.out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            start_new_session=True)
        self.harness = harness

    def text(self):
        return self.out_path.read_text(errors='replace')

    def nodes(self):
        """{name: (pid, log path)} once every node line is printed."""
        def ready():
            if self.process.poll() is not None:
                raise AssertionError(f'up exited early ({self.process.returncode}):\n'
                                     f'{self.text()}')
            found = {m[0]: (int(m[1]), Path(m[2])) for m in NODE_LINE.findall(self.text())}
            return found if len(found) == len(SYSTEM_NODES) else None
        return self.harness.wait_for(ready, 'up prints every node')

    def ready(self):
        """{name: (pid, log path)} once every node answers its parameter service.

        Only then is each node past its start-up (its imports take seconds under load): a
        SIGINT before that ends it with Python's KeyboardInterrupt (exit status -2).
        """
        nodes = self.nodes()
        for name in nodes:
            self.harness.wait_ready(name)
        return nodes

    def wait(self):
        try:
            return self.process.wait(TIMEOUT)
        finally:
            self.close()

    def close(self):
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait(TIMEOUT)
        self.out.close()


def _gone(pid, timeout=TIMEOUT):
    """True once process ``pid`` no longer exists (False after ``timeout`` s)."""
    def gone():
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        return False
    return bool(waiting.poll(gone, timeout))


def test_help_lists_the_options():
    result = CliRunner().invoke(cli, ['up', '--help'])
    assert result.exit_code == 0
    for option in ('--machine', '--time-scale', '--namespace', '--nodes', '--state-dir',
                   '--log-dir', '--key-file'):
        assert option in result.output


def test_up_starts_every_node_and_stops_them_on_sigint(harness, tmp_path):
    up = _Up(harness, tmp_path, '--machine', str(MACHINE), '--time-scale', '50')
    try:
        nodes = up.ready()
        assert list(nodes) == list(SYSTEM_NODES)
        assert f'ROS_DOMAIN_ID={harness.domain_id}' in up.text()
        assert 'ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST' in up.text()
        assert (f'recorder: no bag unless asked (/rps/recorder/start; --record-campaigns '
                f'records every campaign), bags in {tmp_path / "state" / "bags"}') in up.text()
        # Every node serves over DDS.
        fk = harness.client(ForwardKinematics, '/rps/forward_kinematics')
        harness.client(ApplyParameters, '/rps/controller/apply_parameters')
        harness.client(StartRecording, '/rps/recorder/start')
        for action, name in ((Calibrate, '/rps/calibrate'),
                             (CollectMeasurements, '/rps/collect_measurements'),
                             (MoveFocus, '/rps/move_focus')):
            harness.action_client(action, name)
        answer = harness.wait_for(lambda: (lambda r: r if r.success else None)(
            harness.call(fk, ForwardKinematics.Request(legs=[0.8, 0.8, 0.8]))),
            'an FK answer with the active set')
        assert answer.parameter_set_id == 'nominal'
        assert all(log.is_file() for _, log in nodes.values())
        log_dir = nodes['driver'][1].parent                 # one log per node, no copy
        assert not list(log_dir.glob('python_*.log')), sorted(log_dir.iterdir())
        assert 'time scale 50' in nodes['driver'][1].read_text()
        assert oct((tmp_path / 'state' / 'handoff.key').stat().st_mode & 0o777) == '0o600'
        os.kill(up.process.pid, signal.SIGINT)
        assert up.wait() == 0, up.text()
    finally:
        up.close()
    assert 'all nodes stopped' in up.text()
    for name, (pid, _) in nodes.items():
        assert f'{name:<12} stopped by SIGINT, exit status 0' in up.text()
        assert _gone(pid), f'{name} (pid {pid}) still runs'


def test_up_record_campaigns_sets_the_recorder_to_record_every_campaign(harness, tmp_path):
    up = _Up(harness, tmp_path, '--nodes', 'recorder', '--record-campaigns')
    try:
        pid = harness.wait_for(lambda: {m[0]: int(m[1]) for m in NODE_LINE.findall(
            up.text())}.get('recorder'), 'up prints the recorder')
        harness.wait_ready('recorder')
        argv = Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0')
        assert b'record_campaigns:=true' in argv
        assert f'recorder: one bag per campaign in {tmp_path / "state" / "bags"}' in up.text()
        os.kill(up.process.pid, signal.SIGINT)
        assert up.wait() == 0, up.text()
    finally:
        up.close()


def test_up_exits_non_zero_when_a_node_dies(harness, tmp_path):
    up = _Up(harness, tmp_path, '--time-scale', '50')
    try:
        nodes = up.ready()
        pid = nodes['driver'][0]
        os.kill(pid, signal.SIGKILL)
        assert up.wait() == 1, up.text()
    finally:
        up.close()
    assert (f'node driver (pid {pid}) exited with status -9; see '
            f'{nodes["driver"][1]}; stopping the others') in up.text()
    for name, (other, _) in nodes.items():
        assert _gone(other), f'{name} (pid {other}) still runs'


def test_help_says_what_a_crash_means():
    text = CliRunner().invoke(cli, ['up', '--help']).output
    assert 'restarted after 1, 2, 4' in text and 'docs/operating-faults.md' in text
    assert (ROOT / 'docs' / 'operating-faults.md').is_file()


def _restarted(up, harness, name, pid):
    harness.wait_for(lambda: re.search(rf'node {name} \(pid {pid}\) exited with status -9;'
                                       rf'.*restarting it in 1 s', up.text()),
                     f'up restarts {name}')
    found = harness.wait_for(lambda: re.search(rf'node {name} restarted: pid (\d+)',
                                               up.text()), f'{name} restarted')
    return int(found[1])


def test_a_recorder_crash_mid_campaign_restarts_it_and_the_campaign_completes(harness,
                                                                              tmp_path):
    up = _Up(harness, tmp_path, '--machine', str(MACHINE), '--time-scale', '50',
             '--probe-interval', '0.5')
    try:
        nodes = up.nodes()
        harness.wait_for(lambda: 'all nodes answer: ready' in up.text(), 'up: ready')
        records = harness.collect(Measurement, '/rps/measurements')
        start = harness.client(StartRecording, '/rps/recorder/start')
        # The recorder has matched this client once it answers a later probe (Fast DDS drops
        # a response sent before the match: seen once in CI as a 60 s timeout of this call).
        harness.wait_ready('recorder')
        answer = harness.call(start, StartRecording.Request(bag_name='campaign'))
        assert answer.success, answer.message
        collect = harness.action_client(CollectMeasurements, '/rps/collect_measurements')
        design = make_design(40, 'random', (1015.0, 1215.0), rng=np.random.default_rng(5))
        goal = CollectMeasurements.Goal(campaign_id='c-crash',
                                        plane_z=[z * 1e-3 for z in design.plane_z],
                                        tilt=list(design.tilt), azimuth=list(design.azimuth))
        handle = harness.send_goal(collect, goal)
        assert handle.accepted
        harness.wait_for(lambda: len(records) >= 3, 'three records', 120.0)
        pid = nodes['recorder'][0]
        os.kill(pid, signal.SIGKILL)
        new_pid = _restarted(up, harness, 'recorder', pid)
        harness.wait_for(lambda: list((tmp_path / 'state' / 'bags').glob(
            'campaign_resumed_*')), 'the resumed bag')
        after = len(records)
        result = harness.wait_future(handle.get_result_async(), 'campaign', 300.0).result
        assert result.error_code in (CollectMeasurements.Result.SUCCESSFUL,
                                     CollectMeasurements.Result.PARTIAL), result.error_string
        harness.wait_for(lambda: len(records) == result.records, 'every record')
        assert up.process.poll() is None and 'stopping the others' not in up.text()
        os.kill(up.process.pid, signal.SIGINT)
        assert up.wait() == 0, up.text()
    finally:
        up.close()
    assert 'recorder     stopped by SIGINT, exit status 0' in up.text()
    assert _gone(new_pid)
    bags = tmp_path / 'state' / 'bags'
    (resumed,) = bags.glob('campaign_resumed_*')
    recover_bag(bags / 'campaign', tmp_path / 'recovered')
    old_bag, new_bag = (_indices(tmp_path / 'recovered'), _indices(resumed))
    published = sorted(int(m.index) for m in records)
    # The new bag holds the rest: every record from its first to the campaign's last; the
    # old one every record up to the crash; only those published while no recorder was
    # subscribed (the restart: back-off, start-up, discovery) are in neither.
    assert new_bag == published[published.index(new_bag[0]):]
    assert old_bag == published[:len(old_bag)] and len(old_bag) >= 3
    gap = published[len(old_bag):published.index(new_bag[0])]
    # How many fall in the gap depends on how long DDS takes to match the new subscription
    # (seconds under load: 17 with 14 published by the time the new bag existed, in one CI
    # run); what must hold is that the new bag takes over and holds the rest.
    assert new_bag and len(gap) < len(published) - len(old_bag), (old_bag, gap, new_bag)
    assert published[-1] == new_bag[-1] and after >= len(old_bag)
    print(f'\nrecorder crash: {len(old_bag)} records in the old bag, {len(gap)} published '
          f'during the restart, {len(new_bag)} in the new bag')


def _indices(bag_dir):
    """The record indices on /rps/measurements in a bag, in order."""
    with BagReader(bag_dir) as reader:
        return [int(reader.decode(m).index) for m in reader.messages(['/rps/measurements'])]


def test_a_crashed_kinematics_node_is_restarted_and_serves_again(harness, tmp_path):
    up = _Up(harness, tmp_path, '--time-scale', '50', '--probe-interval', '0.5')
    try:
        nodes = up.nodes()
        harness.wait_for(lambda: 'all nodes answer: ready' in up.text(), 'up: ready')
        pid = nodes['kinematics'][0]
        os.kill(pid, signal.SIGKILL)
        new_pid = _restarted(up, harness, 'kinematics', pid)
        harness.wait_ready('kinematics')
        fk = harness.client(ForwardKinematics, '/rps/forward_kinematics')
        # Asked again while unanswered: the dead node's endpoints stay in discovery for
        # its lease (20 s), and a response in the new node's discovery gap is dropped.
        answer = call_service(fk, ForwardKinematics.Request(legs=[0.8, 0.8, 0.8]), TIMEOUT,
                              retry=2.0)
        assert answer is not None and answer.success
        os.kill(up.process.pid, signal.SIGINT)
        assert up.wait() == 0, up.text()
    finally:
        up.close()
    assert _gone(new_pid)


def test_up_names_a_node_that_stops_answering_and_says_when_it_answers_again(harness,
                                                                             tmp_path):
    # A probe timeout a healthy node meets under load too: only the stopped one is named.
    up = _Up(harness, tmp_path, '--time-scale', '50', '--probe-interval', '0.5',
             '--probe-timeout', '3')
    try:
        nodes = up.nodes()
        harness.wait_for(lambda: 'all nodes answer: ready' in up.text(), 'up: ready')
        pid = nodes['kinematics'][0]
        os.kill(pid, signal.SIGSTOP)         # still runs, answers nothing
        try:
            harness.wait_for(lambda: f'node kinematics (pid {pid}) does not answer'
                             in up.text(), 'up names the silent node')
        finally:
            os.kill(pid, signal.SIGCONT)
        harness.wait_for(lambda: f'node kinematics (pid {pid}) answers again' in up.text(),
                         'up says it answers again')
        assert up.process.poll() is None
        assert 'node driver' not in up.text()
        os.kill(up.process.pid, signal.SIGINT)
        assert up.wait() == 0, up.text()
    finally:
        up.close()
