"""The ``operator_sim`` node over DDS with the ``driver``: /rps/operator/align.

The simulated operator marks the home touch point, aligns the table to it within the
machine file's noise (jogging the table through the driver; the result is the driver's
encoder position), and refuses without contact or without a mark.
"""
import math

import node_harness
import numpy as np
from rps_calib_msgs.action import Align, MoveActuators
from sensor_msgs.msg import JointState
import pytest

from rps_calib.io.machine_file import random_machine
from rps_calib.model.kinematics import axis_from_tilt_azimuth, forward, home_legs, inverse

MACHINE = random_machine(12)
A = Align.Result


@pytest.fixture(scope='module')
def system(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('operator')
    MACHINE.to_yaml(tmp / 'machine.yaml')
    with node_harness.Harness(tmp, offset=5) as h:
        h.joints = h.collect(JointState, '/joint_states', node_harness.SENSOR)
        h.start('driver', machine_file=str(tmp / 'machine.yaml'), time_scale=50.0)
        h.start('operator_sim', machine_file=str(tmp / 'machine.yaml'))
        h.move = h.action_client(MoveActuators, '/rps/driver/move')
        h.align = h.action_client(Align, '/rps/operator/align')
        yield h
        h.check_alive()


def _move(system, legs=(), table=()):
    goal = MoveActuators.Goal(legs=[v * 1e-3 for v in legs], table=[v * 1e-3 for v in table])
    _, wrapped, _ = system.run_goal(system.move, goal)
    assert wrapped.result.error_code == MoveActuators.Result.SUCCESSFUL
    return wrapped.result


def _align(system, plane, mark, index=0, count=4):
    goal = Align.Goal(plane_z=plane * 1e-3, pose_index=index, pose_count=count, mark=mark)
    _, wrapped, _ = system.run_goal(system.align, goal)
    return wrapped.result


def test_operator_marks_home_and_aligns_within_the_noise(system):
    truth = MACHINE.parameters
    s_home = home_legs(truth, 1015.0)
    _move(system, s_home - 2.0, [3.0, -4.0])
    refused = _align(system, 1015.0, True)
    assert refused.error_code == A.REFUSED and 'does not touch' in refused.error_string
    _move(system, s_home)
    marked = _align(system, 1015.0, True)
    assert marked.error_code == A.CONFIRMED, marked.error_string
    np.testing.assert_allclose([marked.table_x * 1e3, marked.table_y * 1e3], [3.0, -4.0],
                               atol=1e-6)
    home_focus = forward(truth, s_home).focus[0]
    errors = []
    for i, (tilt, azimuth) in enumerate(((15.0, 30.0), (20.0, 200.0), (10.0, 100.0))):
        ik = inverse(truth, 1015.0, axis_from_tilt_azimuth(math.radians(tilt),
                                                           math.radians(azimuth)))
        _move(system, ik.legs[0])
        answer = _align(system, 1015.0, False, i + 1)
        assert answer.error_code == A.CONFIRMED, answer.error_string
        table = np.array([answer.table_x, answer.table_y]) * 1e3
        ideal = np.array([3.0, -4.0]) + ik.focus[0, :2] - home_focus[:2]
        errors.append(table - ideal)
        joints = np.array(system.wait_fresh(system.joints).position) * 1e3
        np.testing.assert_allclose(joints[3:], table, atol=1e-6)
    errors = np.array(errors)
    assert np.all(errors != 0.0) and np.all(np.abs(errors) < 5 * MACHINE.operator_noise.std)


def test_no_mark_and_bad_goals_are_refused(system):
    truth = MACHINE.parameters
    _move(system, home_legs(truth, 1215.0))
    answer = _align(system, 1215.0, False)
    assert answer.error_code == A.REFUSED and 'no mark on plane 1215 mm' in answer.error_string
    answer = _align(system, 1215.0, False, index=4, count=4)
    assert answer.error_code == A.INVALID_GOAL and 'index < count' in answer.error_string


def test_a_plane_the_machine_does_not_have_is_refused_and_nothing_moves(system):
    table = np.array(system.wait_fresh(system.joints).position[3:])
    for plane in (1e303, -1000.0, 1100.0, float('nan')):      # mm; mounted: 1015, 1215
        for mark in (True, False):
            answer = _align(system, plane, mark)
            assert answer.error_code == A.INVALID_GOAL, (plane, answer.error_string)
            assert 'is not a plane of the machine' in answer.error_string
            assert '(its planes: 1.015, 1.215 m)' in answer.error_string
    # Nothing moved: the table stands where it stood.
    np.testing.assert_array_equal(system.wait_fresh(system.joints).position[3:], table)
