"""The ``kinematics`` node over DDS: batched FK/IK answers equal the library's.

Real processes: the node runs from the colcon install on a private domain
(test/node_harness.py); this test process plays the controller by publishing the
latched active parameter set.
"""
import math

from geometry_msgs.msg import Point, Vector3
import node_harness
import numpy as np
import pytest
from rps_calib_msgs.msg import KinematicParameters
from rps_calib_msgs.srv import ForwardKinematics, InverseKinematics

from rps_calib.nodes.common import LATCHED
from rps_calib.model.geometry import Geometry, MachineLimits
from rps_calib.model.kinematics import axis_from_tilt_azimuth, forward, inverse
from rps_calib.nodes.conversions import record_to_msg
from rps_calib.handoff.parameter_store import ParameterRecord
from rps_calib.model.parameters import ParameterSet

FK = ForwardKinematics.Response
IK = InverseKinematics.Response


@pytest.fixture(scope='module')
def system(tmp_path_factory):
    with node_harness.Harness(tmp_path_factory.mktemp('kinematics'), offset=1) as h:
        # No key file: unverified mode, this test process plays the controller.
        h.start('kinematics', key_file=str(h.tmp_dir / 'no-such-key'))
        h.fk = h.client(ForwardKinematics, '/rps/forward_kinematics')
        h.ik = h.client(InverseKinematics, '/rps/inverse_kinematics')
        _, height, axis, legs = _nominal_poses()
        h.fresh_fk = h.call(h.fk, _fk_request(legs))
        h.fresh_ik = h.call(h.ik, _ik_request(height, axis))
        h.publisher = h.node.create_publisher(KinematicParameters, '/rps/kinematic_parameters',
                                              LATCHED)
        yield h
        h.check_alive()


def _workspace(rng, n):
    """(height mm, axis) of n random targets in the working range."""
    height = rng.uniform(1015.0, 1215.0, n)
    axis = axis_from_tilt_azimuth(np.radians(rng.uniform(0.0, 20.0, n)),
                                  rng.uniform(0.0, 2 * math.pi, n))
    return height, axis


def _publish(system, record):
    system.publisher.publish(record_to_msg(record))
    system.wait_for(lambda: system.call(system.fk, ForwardKinematics.Request(
        legs=[0.8, 0.8, 0.8])).parameter_set_id == record.id, f'set {record.id} in use')


def _fk_request(legs_mm):
    return ForwardKinematics.Request(legs=[float(v) * 1e-3 for v in np.ravel(legs_mm)])


def _ik_request(height_mm, axis, target_mm=None):
    req = InverseKinematics.Request()
    req.focus_height = [float(z) * 1e-3 for z in height_mm]
    req.axis = [Vector3(x=float(a[0]), y=float(a[1]), z=float(a[2])) for a in axis]
    if target_mm is not None:
        req.target = [Point(x=float(t[0]) * 1e-3, y=float(t[1]) * 1e-3) for t in target_mm]
    return req


def _xyz(points):
    return np.array([[p.x, p.y, p.z] for p in points])


def _check_fk_equals_library(system, params, set_id, legs, response=None):
    response = response or system.call(system.fk, _fk_request(legs))
    lib = forward(params, legs, Geometry(), MachineLimits())
    assert response.parameter_set_id == set_id
    assert response.success, response.message
    assert list(response.status) == [FK.STATUS_OK] * len(legs)
    np.testing.assert_allclose(_xyz(response.focus) * 1e3, lib.focus, rtol=0, atol=1e-9)
    np.testing.assert_allclose(_xyz(response.axis), lib.axis, rtol=0, atol=1e-12)
    np.testing.assert_allclose(_xyz(response.vertices).reshape(-1, 3, 3) * 1e3, lib.vertices,
                               rtol=0, atol=1e-9)


def _check_ik_equals_library(system, params, set_id, height, axis, target, response=None):
    response = response or system.call(system.ik, _ik_request(height, axis, target))
    lib = inverse(params, height, axis, target, Geometry(), MachineLimits())
    assert response.parameter_set_id == set_id
    assert response.success, response.message
    assert np.all(lib.ok)
    np.testing.assert_allclose(np.reshape(response.legs, (-1, 3)) * 1e3, lib.legs, rtol=0,
                               atol=1e-9)
    np.testing.assert_allclose(_xyz(response.focus) * 1e3, lib.focus, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.reshape(response.table_offset, (-1, 2)) * 1e3,
                               lib.table_offset, rtol=0, atol=1e-9)


def _nominal_poses():
    rng = np.random.default_rng(1)
    height, axis = _workspace(rng, 200)
    return rng, height, axis, inverse(None, height, axis).legs


def test_nominal_until_a_set_is_published_then_that_set(system):
    # The answers of the fresh node, before any test published a set (fixture).
    rng, height, axis, legs = _nominal_poses()
    _check_fk_equals_library(system, None, 'nominal', legs, system.fresh_fk)
    _check_ik_equals_library(system, None, 'nominal', height, axis, None, system.fresh_ik)

    record = ParameterRecord(ParameterSet.random(rng), 'test-random-1', 'test', 1)
    _publish(system, record)
    target = rng.uniform(-30.0, 30.0, (200, 2))
    _check_fk_equals_library(system, record.params, record.id, legs)
    _check_ik_equals_library(system, record.params, record.id, height, axis, target)


def test_a_thousand_rows_in_one_request(system):
    rng = np.random.default_rng(2)
    record = ParameterRecord(ParameterSet.random(rng), 'test-random-2', 'test', 2)
    _publish(system, record)
    height, axis = _workspace(rng, 1000)
    legs = inverse(record.params, height, axis).legs
    _check_fk_equals_library(system, record.params, record.id, legs)
    _check_ik_equals_library(system, record.params, record.id, height, axis, None)


def test_bad_rows_get_a_status_and_a_message_and_the_rest_is_answered(system):
    height = [1015.0, 1015.0, 2500.0, 1015.0, 1015.0, 1015.0]
    axis = axis_from_tilt_azimuth(np.radians([10.0, 30.0, 0.0, 10.0, 10.0, 20.0]),
                                  np.zeros(6))
    axis[3] = [0.5, 0.0, 0.5]                 # not a unit vector
    height[4] = math.nan
    target = np.zeros((6, 2))
    target[5] = [300.0, 0.0]                  # table offset beyond the ±150 mm travel
    response = system.call(system.ik, _ik_request(height, axis, target))
    assert not response.success
    assert list(response.status) == [IK.STATUS_OK, IK.STATUS_TILT_LIMIT, IK.STATUS_OUT_OF_RANGE,
                                     IK.STATUS_INVALID_INPUT, IK.STATUS_INVALID_INPUT,
                                     IK.STATUS_TABLE_LIMIT]
    messages = list(response.row_messages)
    assert messages[0] == ''
    assert 'exceeds tilt_max' in messages[1]
    assert 'above stroke_max' in messages[2]
    assert 'norm' in messages[3]
    assert 'not finite' in messages[4]
    assert 'exceeds travel' in messages[5]
    assert '5 of 6 rows failed' in response.message
    assert np.isfinite(response.legs[:3]).all() and np.isnan(response.legs[9:15]).all()

    fk = system.call(system.fk, _fk_request([[800.0, 800.0, 800.0], [math.nan, 800.0, 800.0],
                                             [700.0, 800.0, 800.0], [730.0, 1040.0, 730.0]]))
    assert not fk.success
    assert list(fk.status)[:3] == [FK.STATUS_OK, FK.STATUS_INVALID_INPUT, FK.STATUS_OUT_OF_RANGE]
    assert fk.status[3] != FK.STATUS_OK and fk.row_messages[3]
    assert 'below stroke_min' in fk.row_messages[2]


def test_malformed_requests_are_refused_as_a_whole(system):
    fk = system.call(system.fk, ForwardKinematics.Request(legs=[0.8, 0.8, 0.8, 0.8]))
    assert not fk.success and 'multiple of 3' in fk.message and len(fk.focus) == 0
    fk = system.call(system.fk, ForwardKinematics.Request(legs=[]))
    assert not fk.success
    request = _ik_request([1015.0, 1015.0], [[0.0, 0.0, 1.0]])
    ik = system.call(system.ik, request)
    assert not ik.success and 'axis: 1 rows' in ik.message and len(ik.legs) == 0
    assert fk.parameter_set_id and ik.parameter_set_id
    system.check_alive()


def test_unreadable_parameter_message_keeps_the_active_set(system):
    good = ParameterRecord(ParameterSet.random(np.random.default_rng(3)), 'test-good', 't', 3)
    _publish(system, good)
    node = system.processes['kinematics']
    bad = record_to_msg(ParameterRecord(ParameterSet.nominal(), 'test-bad', 't', 4))
    bad.values[0] = math.nan
    wrong_names = record_to_msg(ParameterRecord(ParameterSet.nominal(), 'test-names', 't', 5))
    wrong_names.names[0] = 'bogus'
    for msg, reason in ((bad, 'not finite'), (wrong_names, 'unknown: [\'bogus\']')):
        system.publisher.publish(msg)   # depth 1: one at a time, each until it was refused
        system.wait_for(lambda: f"ignored parameter set '{msg.id}'" in node.output(),
                        f'refusal of {msg.id} in the node log')
        assert reason in node.output()
    response = system.call(system.fk, ForwardKinematics.Request(legs=[0.8, 0.8, 0.8]))
    assert response.parameter_set_id == 'test-good'


def test_without_a_key_the_node_says_it_is_unverified(system):
    response = system.call(system.fk, ForwardKinematics.Request(legs=[0.8, 0.8, 0.8]))
    assert response.success and '[UNVERIFIED' in response.message
    ik = system.call(system.ik, _ik_request([1015.0], [[0.0, 0.0, 1.0]]))
    assert '[UNVERIFIED' in ik.message
    assert 'UNVERIFIED mode: no hand-off key' in system.processes['kinematics'].output()
