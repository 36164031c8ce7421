"""Two machines on one ROS domain: two complete suites in two namespaces, side by side.

Two ``rps-calib up --namespace`` processes (real node processes, one leased domain) run
two different simulated machines with nothing but the namespace told apart: state
directory, hand-off key and bags come from the per-namespace defaults under one
``XDG_STATE_HOME``. Both suites run a campaign with the same campaign id at the same
time, record it, and calibrate every live record they received with ``apply``. Each must
identify its own machine (within the usual accuracy of its own truth, far from the
other's), hold only its own parameter sets, records and bag, and no endpoint of one
namespace may be matched with a node of the other.
"""
import json
import os
import signal
import subprocess

import node_harness
import pytest
from rps_calib_msgs.action import Calibrate, CollectMeasurements
from rps_calib_msgs.msg import Measurement
from rps_calib_msgs.srv import GetParameterHistory, StartRecording
from std_srvs.srv import Trigger

from rps_calib import handoff
from rps_calib.calibration.planning.design import make_design
from rps_calib.calibration.accuracy.evaluation import score_model
from rps_calib.io.bag import BagReader, read_measurements
from rps_calib.io.machine_file import random_machine
from rps_calib.model.parameters import ParameterSet
from rps_calib.nodes.conversions import vector_from_si
from rps_calib.suite import names

#: Two machines, one per namespace (the nominal model misses each by millimetres).
MACHINES = {'/hifu1': random_machine(31), '/hifu2': random_machine(29)}
POSES = 24
PLANES = (1015.0, 1215.0)
TIME_SCALE = 100.0
#: Largest true focus error of a calibrated model over docs/model.md's grid, mm (the other
#: DDS tests' bound for 30 poses is 0.3 mm; the demo's pass mark is 0.5 mm).
ACCURACY = 0.3
TIMEOUT = 120.0


class _Suite:
    """One ``rps-calib up --namespace NS`` and the test's clients of it."""

    def __init__(self, harness, tmp, namespace, env):
        self.namespace = namespace
        machine_file = tmp / f'machine{namespace.replace("/", "_")}.yaml'
        MACHINES[namespace].to_yaml(machine_file)
        self.out_path = tmp / f'up{namespace.replace("/", "_")}.out'
        self.out = open(self.out_path, 'wb')
        self.process = subprocess.Popen(
            [str(node_harness.BIN_DIR / 'rps-calib'), 'up', '--namespace', namespace[1:],
             '--machine', str(machine_file), '--time-scale', str(TIME_SCALE),
             '--stop-timeout', '5'],
            env=env, stdout=self.out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            start_new_session=True)
        self.harness = harness
        self.records = harness.collect(Measurement, self.name(names.MEASUREMENTS))

    def name(self, relative):
        return names.resolve(relative, self.namespace)

    def connect(self):
        h = self.harness
        self.collect = h.action_client(CollectMeasurements,
                                       self.name(names.COLLECT_MEASUREMENTS), TIMEOUT)
        self.calibrate = h.action_client(Calibrate, self.name(names.CALIBRATE), TIMEOUT)
        self.history = h.client(GetParameterHistory, self.name(names.HISTORY), TIMEOUT)
        self.start = h.client(StartRecording, self.name(names.RECORDER_START), TIMEOUT)
        self.stop = h.client(Trigger, self.name(names.RECORDER_STOP), TIMEOUT)

    def text(self):
        return self.out_path.read_text(errors='replace')

    def close(self):
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGINT)
            try:
                self.process.wait(30.0)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(10.0)
        self.out.close()
        return self.process.returncode


@pytest.fixture
def suites(tmp_path):
    env_state = tmp_path / 'xdg'
    with node_harness.Harness(tmp_path, offset=61, timeout=TIMEOUT) as h:
        env = dict(h.env, XDG_STATE_HOME=str(env_state))
        env.pop(handoff.KEY_ENV, None)
        started = []
        try:
            for namespace in MACHINES:
                started.append(_Suite(h, tmp_path, namespace, env))
            for suite in started:
                suite.connect()
            yield h, env_state, started
        finally:
            codes = [suite.close() for suite in started]
        assert codes == [0] * len(started), '\n'.join(s.text() for s in started)


def _goal():
    design = make_design(POSES, 'doptimal', PLANES)
    return CollectMeasurements.Goal(
        campaign_id='cal', plane_z=[float(z) * 1e-3 for z in design.plane_z],
        tilt=[float(t) for t in design.tilt], azimuth=[float(a) for a in design.azimuth])


def test_two_suites_in_two_namespaces_calibrate_each_its_own_machine(suites):
    h, state, (one, two) = suites
    for suite in (one, two):
        answer = h.call(suite.start, StartRecording.Request(bag_name='cal'))
        assert answer.success, answer.message
        suite.bag = answer.path
    # The same campaign id in both, at the same time.
    handles = {}
    for suite in (one, two):
        handles[suite] = h.send_goal(suite.collect, _goal())
        assert handles[suite].accepted
    for suite in (one, two):
        result = h.wait_future(handles[suite].get_result_async(),
                               f'campaign in {suite.namespace}', timeout=600.0).result
        assert result.error_code == CollectMeasurements.Result.SUCCESSFUL, result.error_string
        assert result.records == POSES + len(PLANES)
        h.wait_for(lambda: len(suite.records) >= result.records, 'records on the topic')
    for suite in (one, two):
        assert h.call(suite.stop, Trigger.Request()).success
        # campaign_id '' = every live record the calibration server received.
        _, wrapped, _ = h.run_goal(suite.calibrate, Calibrate.Goal(apply=True),
                                   timeout=TIMEOUT)
        result = wrapped.result
        assert result.error_code == Calibrate.Result.SUCCESS, result.error_string
        suite.set_id = result.parameters.id
        suite.model = ParameterSet(vector_from_si(result.parameters.values))
        # Every record it fitted is its own: one campaign of POSES + homes, nothing else.
        assert json.loads(result.report_json)['records'] == POSES + len(PLANES)
    assert one.set_id != two.set_id
    for suite, other in ((one, two), (two, one)):
        own, foreign = (max(s.stats()['max'] for s in score_model(
            MACHINES[x.namespace].parameters, suite.model)) for x in (suite, other))
        assert own < ACCURACY < 1.0 < foreign, (suite.namespace, own, foreign)
        # Only its own parameter sets, its own records (one campaign, each index once) ...
        history = h.call(suite.history, GetParameterHistory.Request())
        assert (list(history.ids), history.active_id) == (['nominal', suite.set_id],
                                                          suite.set_id)
        assert sorted(m.index for m in suite.records) == list(range(POSES + len(PLANES)))
        # ... in its own bag, in its own state directory, under its own names.
        root = state / 'rps_calib' / 'namespaces' / suite.namespace[1:]
        assert os.path.dirname(suite.bag) == str(root / 'bags')
        with BagReader(suite.bag) as reader:
            assert all(t.startswith(suite.namespace + '/') for t in reader.topics)
            assert reader.custom_data['namespace'] == suite.namespace
        assert len(read_measurements(suite.bag, 'cal')) == POSES + len(PLANES)
        assert (root / 'controller').is_dir()
    keys = [handoff.load_key(state / 'rps_calib' / 'namespaces' / s.namespace[1:]
                             / 'handoff.key') for s in (one, two)]
    assert keys[0] != keys[1]
    assert not (state / 'rps_calib' / 'handoff.key').exists()
    # No endpoint of one machine's topics belongs to a node of the other (contacts,
    # records, parameter sets, action topics alike).
    for topic, _ in h.node.get_topic_names_and_types():
        for suite in (one, two):
            if topic.startswith(suite.namespace + '/'):
                endpoints = (h.node.get_publishers_info_by_topic(topic)
                             + h.node.get_subscriptions_info_by_topic(topic))
                assert {e.node_namespace for e in endpoints} <= {suite.namespace, '/'}, topic
