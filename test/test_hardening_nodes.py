"""The node graph under attack, over DDS: rogue sets, huge numbers, huge ids, big requests.

Real processes on a leased domain (test/node_harness.py): a kinematics node with the
hand-off key and a small ``max_rows``, a controller with the same key. This process plays
a participant of the domain that does not have the key (or replays what it captured).
"""
import dataclasses
import os
import signal

from geometry_msgs.msg import Vector3
from hypothesis import given, HealthCheck, settings, strategies as st
import node_harness
import numpy as np
import pytest
from rps_calib_msgs.msg import KinematicParameters
from rps_calib_msgs.srv import (ApplyParameters, ForwardKinematics, InverseKinematics,
                                RollbackParameters, StartRecording)
import waiting

from rps_calib import handoff
from rps_calib.handoff.parameter_store import ParameterRecord
from rps_calib.model.parameters import PARAM_NAMES, ParameterSet, TOLERANCES
from rps_calib.nodes.common import LATCHED
from rps_calib.nodes.conversions import record_to_msg, sign_msg, sign_rollback

FK = ForwardKinematics.Response
IK = InverseKinematics.Response
#: max_rows of the kinematics node under test.
MAX_ROWS = 500
#: Generous bound of a wait for one answer, s (a bound, not a timing assertion).
ANSWER_WAIT = 20.0
#: Fuzzed request pairs sent over DDS.
DDS_EXAMPLES = 25


@pytest.fixture(scope='module')
def system(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('hardening')
    key_file = handoff.ensure_key(tmp / 'keys' / 'handoff.key')
    with node_harness.Harness(tmp, offset=71, timeout=60.0) as h:
        h.key = handoff.load_key(key_file)
        h.state_dir = tmp / 'state'
        h.parameters = h.collect(KinematicParameters, '/rps/kinematic_parameters', LATCHED)
        h.start('kinematics', key_file=str(key_file), max_rows=MAX_ROWS)
        h.start('controller', state_dir=str(h.state_dir), key_file=str(key_file))
        h.fk = h.client(ForwardKinematics, '/rps/forward_kinematics')
        h.ik = h.client(InverseKinematics, '/rps/inverse_kinematics')
        h.apply = h.client(ApplyParameters, '/rps/controller/apply_parameters')
        h.rollback = h.client(RollbackParameters, '/rps/controller/rollback')
        h.rogue = h.node.create_publisher(KinematicParameters, '/rps/kinematic_parameters',
                                          LATCHED)
        h.wait_message(h.parameters, lambda m: m.id == 'nominal' and m.signature,
                       'the controller publishes its signed active set')
        yield h
        h.check_alive()


def _fk_id(system):
    return system.call(system.fk, ForwardKinematics.Request(legs=[0.8, 0.8, 0.8])).\
        parameter_set_id


def _kinematics_log(system):
    return system.processes['kinematics'].output()


def _publish_rogue(system, msg):
    """Publish ``msg`` on the active-set topic; wait until the kinematics node ignored it.

    The node writes at most 5 such lines per 10 s (LogLimiter): this module publishes 5.
    """
    system.rogue.publish(msg)
    system.wait_for(lambda: f"ignored parameter set '{msg.id}'" in _kinematics_log(system),
                    f'the kinematics node ignores {msg.id}')


def _record(set_id, seed):
    params = ParameterSet.from_vector(np.random.default_rng(seed).uniform(-1, 1, 21)
                                      * TOLERANCES)
    return ParameterRecord(params, set_id, 'test', 1)


def test_rogue_publications_do_not_change_the_kinematics_set(system):
    before = _fk_id(system)
    unsigned = record_to_msg(_record('rogue-unsigned', 1))
    other_key = sign_msg(record_to_msg(_record('rogue-other-key', 2)), os.urandom(32),
                         purpose=handoff.ACTIVE_SET)
    handoff_signed = sign_msg(record_to_msg(_record('rogue-handoff', 3)), system.key)
    for msg in (unsigned, other_key, handoff_signed):
        _publish_rogue(system, msg)
        assert _fk_id(system) == before
    log = _kinematics_log(system)
    assert "'rogue-unsigned': unsigned" in log and "'rogue-other-key': bad_signature" in log
    assert "'rogue-handoff': bad_signature" in log

    # The controller's own change is adopted; its old publication replayed is not.
    captured = [m for m in system.parameters if m.id == before and m.signature][-1]
    answer = system.call(system.apply, ApplyParameters.Request(parameters=sign_msg(
        record_to_msg(_record('hard-1', 4)), system.key)))
    assert answer.accepted, answer.error_string
    system.wait_for(lambda: _fk_id(system) == 'hard-1', 'kinematics adopts hard-1')
    _publish_rogue(system, captured)
    assert "replayed" in _kinematics_log(system)
    assert _fk_id(system) == 'hard-1'


def test_rollback_needs_the_key(system):
    active = _fk_id(system)
    answer = system.call(system.rollback, RollbackParameters.Request(id='nominal'))
    assert not answer.success and 'refused (unsigned)' in answer.error_string
    forged = sign_rollback(RollbackParameters.Request(id='nominal'), os.urandom(32))
    answer = system.call(system.rollback, forged)
    assert not answer.success and 'bad_signature' in answer.error_string
    assert answer.active_id == active


def test_huge_legs_get_a_row_error_and_the_next_request_is_answered(system):
    request = ForwardKinematics.Request(legs=[1e200, 0.8, 0.8, 0.8, 0.8, 0.8])
    answer = system.call(system.fk, request, timeout=ANSWER_WAIT)
    assert list(answer.status) == [FK.STATUS_INVALID_INPUT, FK.STATUS_OK]
    assert 'outside the bound ±10 m' in answer.row_messages[0]
    assert len(answer.message) < 300
    legs = np.array([[800.0, 810.0, 820.0]])
    good = system.call(system.fk, ForwardKinematics.Request(legs=list(legs.ravel() * 1e-3)),
                       timeout=ANSWER_WAIT)
    assert good.success and good.parameter_set_id
    ik = system.call(system.ik, InverseKinematics.Request(
        focus_height=[1e200], axis=[Vector3(x=0.0, y=0.0, z=1.0)]), timeout=ANSWER_WAIT)
    assert list(ik.status) == [IK.STATUS_INVALID_INPUT] and 'bound' in ik.row_messages[0]
    system.check_alive()


def test_a_set_with_a_huge_value_is_ignored_and_fk_keeps_answering(system):
    active = _fk_id(system)
    msg = record_to_msg(_record('hard-huge', 5))
    msg.values[12] = 1e160                    # dl1 = 1e160 m, signed as if by the controller
    _publish_rogue(system, sign_msg(msg, system.key, purpose=handoff.ACTIVE_SET))
    assert "'dl1' = 1e+163 mm is outside the bound" in _kinematics_log(system)
    assert _fk_id(system) == active


def test_a_request_over_the_row_limit_is_refused_as_a_whole(system):
    answer = system.call(system.fk, ForwardKinematics.Request(legs=[0.8] * 3 * (MAX_ROWS + 1)))
    assert not answer.success and len(answer.status) == 0
    assert f'limit of {MAX_ROWS} rows per request' in answer.message
    answer = system.call(system.ik, InverseKinematics.Request(
        focus_height=[1.1] * (MAX_ROWS + 1), axis=[Vector3(z=1.0)] * (MAX_ROWS + 1)))
    assert not answer.success and f'limit of {MAX_ROWS}' in answer.message
    answer = system.call(system.fk, ForwardKinematics.Request(legs=[0.8] * 3 * MAX_ROWS))
    assert answer.success and len(answer.status) == MAX_ROWS


def test_a_megabyte_id_grows_the_audit_file_by_a_bounded_amount(system):
    audit = system.state_dir / 'audit.jsonl'
    log = system.processes['controller']
    before, log_before = audit.stat().st_size, len(log.output())
    huge = dataclasses.replace(_record('x', 6), id='x' * 1_000_000)
    for _ in range(3):
        answer = system.call(system.apply, ApplyParameters.Request(
            parameters=record_to_msg(huge)))
        assert not answer.accepted and len(answer.error_string) < 1000
    assert audit.stat().st_size - before < 3 * 1000
    assert len(log.output()) - log_before < 3 * 1000
    system.check_alive()


@pytest.mark.parametrize('name', ['controller', 'calibration', 'recorder'])
def test_repeated_ctrl_c_exits_cleanly(tmp_path, name):
    key_file = handoff.ensure_key(tmp_path / 'handoff.key')
    params = {'controller': {'state_dir': str(tmp_path / 'state'), 'key_file': str(key_file)},
              'calibration': {'key_file': str(key_file)},
              'recorder': {'output_dir': str(tmp_path / 'bags')}}[name]
    with node_harness.Harness(tmp_path, offset=73) as h:
        process = h.start(name, **params)
        h.wait_for(lambda: f'/{name}/get_parameters' in dict(
            h.node.get_service_names_and_types()), f'{name} up')
        if name == 'recorder':
            client = h.client(StartRecording, '/rps/recorder/start')
            assert h.call(client, StartRecording.Request(bag_name='ctrl-c')).success
        # Ctrl-C, then more of them every 20 ms until the node has exited: some land while
        # it shuts down (destroy_node, closing the bag).
        process.signal(signal.SIGINT)
        waiting.poll(lambda: not process.alive(), 20.0,
                     check=lambda: process.signal(signal.SIGINT))
        code = h.wait_exit(process, f'{name} exits')
        log = process.output()
        assert code == 0, log
        assert 'Traceback' not in log and 'KeyboardInterrupt' not in log, log


DOUBLE = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(0.7, 1.1),
                   st.sampled_from([1e200, -1e308, 5e-324]))


@settings(max_examples=DDS_EXAMPLES, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(legs=st.lists(DOUBLE, max_size=3 * 8), heights=st.lists(DOUBLE, max_size=8),
       axis=st.tuples(DOUBLE, DOUBLE, DOUBLE))
def test_fuzzed_requests_over_dds_are_all_answered(system, legs, heights, axis):
    fk = system.call(system.fk, ForwardKinematics.Request(legs=legs), timeout=ANSWER_WAIT)
    assert fk.message and (len(fk.status) * 3 == len(legs) or not fk.success)
    request = InverseKinematics.Request(focus_height=heights, axis=[
        Vector3(x=axis[0], y=axis[1], z=axis[2])] * len(heights))
    ik = system.call(system.ik, request, timeout=ANSWER_WAIT)
    assert ik.message and (len(ik.status) == len(heights) or not ik.success)
    assert system.call(system.fk, ForwardKinematics.Request(legs=[0.8, 0.8, 0.8]),
                       timeout=ANSWER_WAIT).success


@settings(max_examples=15, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(set_id=st.text(max_size=300), source=st.text(max_size=50),
       values=st.lists(DOUBLE, max_size=22), signature=st.text(max_size=70))
def test_fuzzed_hand_offs_over_dds_are_refused_and_change_nothing(system, set_id, source,
                                                                  values, signature):
    active = system.call(system.apply, ApplyParameters.Request()).active_id
    msg = KinematicParameters(id=set_id, source=source, names=list(PARAM_NAMES)[:len(values)],
                              values=values, signature=signature)
    answer = system.call(system.apply, ApplyParameters.Request(parameters=msg),
                         timeout=ANSWER_WAIT)
    assert not answer.accepted and answer.error_string.startswith('refused')
    assert answer.active_id == active
