"""The ``driver`` node over DDS: motion at finite speed, limits, cancel, probing moves.

The driver runs a random machine from a machine file; the test compares what it reports
with the library's kinematics of the same true parameters.
"""
import math
import time

import node_harness
import numpy as np
import pytest
from geometry_msgs.msg import PointStamped
from rps_calib_msgs.action import MoveActuators, Probe
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool

from rps_calib.model.kinematics import axis_from_tilt_azimuth, forward, home_legs, inverse
from rps_calib.io.machine_file import random_machine

R = MoveActuators.Result
TIME_SCALE = 20.0
MACHINE = random_machine(11, leg_speed=10.0, table_speed=25.0)
#: Leg inputs within the stroke that tilt the true machine by 24 deg (> tilt_max).
TILTED = inverse(MACHINE.parameters, 1100.0, axis_from_tilt_azimuth(math.radians(24.0), 0.0),
                 limits=None).legs[0]


@pytest.fixture(scope='module')
def system(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('driver')
    MACHINE.to_yaml(tmp / 'machine.yaml')
    with node_harness.Harness(tmp, offset=2) as h:
        h.joints = h.collect(JointState, '/joint_states', node_harness.SENSOR)
        h.contact = h.collect(Bool, '/rps/probe/contact')
        h.truth = h.collect(PointStamped, '/rps/driver/true_focus')
        h.start('driver', machine_file=str(tmp / 'machine.yaml'), time_scale=TIME_SCALE)
        h.move = h.action_client(MoveActuators, '/rps/driver/move')
        h.probe = h.action_client(Probe, '/rps/driver/probe')
        yield h
        h.check_alive()


def _move(system, legs=(), table=()):
    goal = MoveActuators.Goal(legs=[v * 1e-3 for v in legs], table=[v * 1e-3 for v in table])
    handle, wrapped, feedback = system.run_goal(system.move, goal)
    assert handle.accepted
    return wrapped.result, feedback


def _latest_state(system):
    return np.array(system.wait_fresh(system.joints).position) * 1e3


def _fresh(system, messages):
    return system.wait_fresh(messages)


def test_joint_states_name_the_five_axes_in_metres(system):
    msg = system.wait_message(system.joints, what='/joint_states')
    assert list(msg.name) == ['leg1', 'leg2', 'leg3', 'table_x', 'table_y']
    assert len(msg.position) == 5
    assert all(0.7 < p < 1.1 for p in msg.position[:3])


def test_move_takes_the_time_the_speed_says_and_arrives(system):
    start = _latest_state(system)
    target_legs = start[:3] + [30.0, 20.0, 10.0]
    begun, sent_ns = time.monotonic(), time.time_ns()
    result, feedback = _move(system, target_legs, [10.0, -5.0])
    took, received_ns = time.monotonic() - begun, time.time_ns()
    assert result.error_code == R.SUCCESSFUL, result.error_string
    # The stamp is the end of the motion (system clock, shared with this host).
    ended_ns = result.stamp.sec * 10 ** 9 + result.stamp.nanosec
    expected = 30.0 / (MACHINE.leg_speed * TIME_SCALE)
    assert sent_ns + 0.9 * expected * 1e9 <= ended_ns <= received_ns
    np.testing.assert_allclose(np.array(result.legs) * 1e3, target_legs, atol=1e-9)
    np.testing.assert_allclose(np.array(result.table) * 1e3, [10.0, -5.0], atol=1e-9)
    assert took >= 0.9 * expected
    assert len(feedback) >= 3
    track = [fb.legs[0] for fb in feedback]
    assert track == sorted(track)


def test_out_of_range_and_malformed_goals_are_refused_with_a_reason(system):
    before, _ = _move(system)        # empty goal: stays, reports where it is
    assert before.error_code == R.SUCCESSFUL
    cases = [
        (dict(legs=[1050.0, 800.0, 800.0]), R.OUT_OF_RANGE, 'leg 1 target 1050.0000 mm is '
         'outside the stroke [730, 1040] mm'),
        (dict(legs=[800.0, 720.0, 800.0]), R.OUT_OF_RANGE, 'leg 2 target'),
        (dict(table=[0.0, 160.0]), R.OUT_OF_RANGE, 'table y target 160.0000 mm is outside'),
        (dict(legs=[730.0, 1040.0, 730.0]), R.OUT_OF_RANGE, 'no assembly found'),
        (dict(legs=list(TILTED)), R.OUT_OF_RANGE, 'exceeds tilt_max 21.0000 deg'),
        (dict(legs=[800.0, 800.0]), R.INVALID_GOAL, 'legs: 2 values, expected 0 or 3'),
        (dict(legs=[800.0, math.nan, 800.0]), R.INVALID_GOAL, 'non-finite'),
    ]
    for goal, code, reason in cases:
        result, feedback = _move(system, **goal)
        assert result.error_code == code, (goal, result.error_string)
        assert reason in result.error_string
        assert feedback == []
        assert list(result.legs) == list(before.legs)
        assert list(result.table) == list(before.table)


#: Time scale of the cancel test's own driver: 20 mm/s, so that a stroke of 145 mm or more
#: lasts 7 s or longer and the second goal and the cancel arrive mid-motion even when the
#: machine is loaded.
SLOW_TIME_SCALE = 2.0


@pytest.fixture()
def slow_system(tmp_path):
    MACHINE.to_yaml(tmp_path / 'machine.yaml')
    with node_harness.Harness(tmp_path, offset=5) as h:
        h.joints = h.collect(JointState, '/joint_states', node_harness.SENSOR)
        h.start('driver', machine_file=str(tmp_path / 'machine.yaml'),
                time_scale=SLOW_TIME_SCALE)
        h.move = h.action_client(MoveActuators, '/rps/driver/move')
        h.probe = h.action_client(Probe, '/rps/driver/probe')
        yield h
        h.check_alive()


def test_a_second_goal_is_rejected_while_a_motion_runs_and_the_first_completes(slow_system):
    system = slow_system
    start = _latest_state(system)
    # 100 mm towards the farther end of the stroke: 5 s at 20 mm/s.
    target = start[:3] + (100.0 if start[:3].mean() < 885.0 else -100.0)
    handle, _ = system.goal_under_way(
        system.move, MoveActuators.Goal(legs=[v * 1e-3 for v in target]), 'motion under way',
        until=lambda fb: len(fb) >= 1)
    second = system.send_goal(system.move, MoveActuators.Goal(table=[0.01, 0.01]))
    probe = system.send_goal(system.probe, Probe.Goal(
        legs=[v * 1e-3 for v in (*start[:3], *(start[:3] + 1.0))], feed_rate=0.005))
    assert not second.accepted and not probe.accepted
    wrapped = system.wait_future(handle.get_result_async(), 'the first motion')
    result = wrapped.result
    assert result.error_code == R.SUCCESSFUL, result.error_string
    np.testing.assert_allclose(np.array(result.legs) * 1e3, target, atol=1e-9)
    np.testing.assert_allclose(np.array(result.table) * 1e3, start[3:], atol=1e-9)
    for kind in ('move', 'probe'):
        system.wait_for(lambda: f'{kind} goal rejected: another motion is in progress' in
                        system.processes['driver'].output(), f'the {kind} rejection logged')
    after, _ = _move(system)            # the motion ended: the next goal is accepted
    np.testing.assert_allclose(np.array(after.legs) * 1e3, target, atol=1e-9)
    np.testing.assert_allclose(np.array(after.table) * 1e3, start[3:], atol=1e-9)


def test_cancel_stops_where_it_is(slow_system):
    system = slow_system
    start = _latest_state(system)[:3]
    # Towards the farther end of the stroke: at least 145 mm away.
    target = np.full(3, 1030.0 if start.mean() < 885.0 else 740.0)
    direction = np.sign(target - start)
    goal = MoveActuators.Goal(legs=[v * 1e-3 for v in target])
    handle, _ = system.goal_under_way(system.move, goal, 'motion under way', until=lambda fb: (
        fb and np.all((np.array(fb[-1].legs) * 1e3 - start) * direction > 1.0)))
    assert not system.send_goal(system.move, MoveActuators.Goal(table=[0.0, 0.0])).accepted
    system.wait_future(handle.cancel_goal_async(), 'cancel')
    result = system.wait_future(handle.get_result_async(), 'canceled result').result
    assert result.error_code == R.CANCELED, result.error_string
    stopped = np.array(result.legs) * 1e3
    assert np.all((stopped - start) * direction > 1.0)
    assert np.all((target - stopped) * direction > 1.0)
    # The goal policy is free before the result is sent (SingleGoal.releasing).
    after, _ = _move(system)
    np.testing.assert_allclose(np.array(after.legs) * 1e3, stopped, atol=1e-9)


def test_ctrl_c_mid_motion_stops_the_driver_cleanly(slow_system):
    system = slow_system
    start = _latest_state(system)[:3]
    target = np.full(3, 1030.0 if start.mean() < 885.0 else 740.0)
    system.goal_under_way(system.move, MoveActuators.Goal(legs=[v * 1e-3 for v in target]),
                          'motion under way', until=lambda fb: len(fb) >= 3)
    system.stop_cleanly('driver')


def test_probe_contact_and_true_focus_follow_the_true_machine(system):
    truth = MACHINE.parameters
    s_home = home_legs(truth, 1015.0)
    result, _ = _move(system, s_home - 1.0, [0.0, 0.0])
    assert result.error_code == R.SUCCESSFUL
    assert _fresh(system, system.contact).data is False
    result, _ = _move(system, s_home)
    assert _fresh(system, system.contact).data is True
    point = _fresh(system, system.truth).point
    focus = forward(truth, s_home).focus[0]
    assert [point.x * 1e3, point.y * 1e3, point.z * 1e3] == pytest.approx(focus, abs=1e-9)
    result, _ = _move(system, s_home + MACHINE.probe_travel + 1.0)
    assert _fresh(system, system.contact).data is False


P = Probe.Result


def _probe(system, waypoints, feed=5.0, table=(), edge=Probe.Goal.EDGE_RISING):
    goal = Probe.Goal(legs=[v * 1e-3 for v in np.ravel(waypoints)],
                      table=[v * 1e-3 for v in table], feed_rate=feed * 1e-3, edge=edge)
    handle, wrapped, feedback = system.run_goal(system.probe, goal)
    assert handle.accepted
    return wrapped.result, feedback


def test_probing_move_latches_where_the_true_probe_triggers(system):
    truth = MACHINE.parameters
    plane = dict(MACHINE.planes)[1015.0]
    s_home = home_legs(truth, 1015.0)
    path = [s_home - 3.0, s_home + 3.0]
    result, _ = _probe(system, path, 5.0, [1.0, 2.0])
    assert result.error_code == P.TRIGGERED, result.error_string
    assert result.servo_period == pytest.approx(1e-3)
    assert result.encoder_resolution == pytest.approx(1e-7)
    latched = np.array(result.latched_legs) * 1e3
    np.testing.assert_allclose(latched, np.round(latched / 1e-4) * 1e-4, atol=1e-9)
    np.testing.assert_allclose(np.array(result.latched_table) * 1e3, [1.0, 2.0], atol=1e-9)
    # The first servo sample in contact: within one sample (5 um of leg) past the edge.
    z = forward(truth, latched).focus[0, 2]
    z_before = forward(truth, latched - 0.005).focus[0, 2]
    edge = plane - MACHINE.contact_tolerance
    assert z >= edge - 1e-4 and z_before < edge + 1e-4
    # The probe stopped at the trigger and touches: a rising probe from here triggers at once.
    again, _ = _probe(system, [latched, latched + 1.0])
    assert again.error_code == P.ALREADY_TRIGGERED and len(again.latched_legs) == 0
    # No contact by the end of the path: stopped at its end.
    low = [s_home - 8.0, s_home - 6.0]
    result, _ = _probe(system, low, 5.0)
    assert result.error_code == P.NO_CONTACT, result.error_string
    np.testing.assert_allclose(np.array(result.legs) * 1e3, low[1], atol=1e-6)


def test_a_falling_edge_probe_from_contact_outward_latches_where_the_contact_releases(system):
    truth = MACHINE.parameters
    edge = dict(MACHINE.planes)[1015.0] - MACHINE.contact_tolerance
    s_home = home_legs(truth, 1015.0)
    first, _ = _probe(system, [s_home - 3.0, s_home + 3.0], 5.0)
    assert first.error_code == P.TRIGGERED, first.error_string
    # The procedure's touch: slow rising probe from 0.1 mm below the first trigger.
    start = np.array(first.latched_legs) * 1e3 - 0.1
    rising, _ = _probe(system, [start, start + 0.2], 0.5)
    assert rising.error_code == P.TRIGGERED, rising.error_string
    touch = np.array(rising.latched_legs) * 1e3
    # From the touch (in contact) outward at the same feed: stops where the contact releases.
    falling, _ = _probe(system, [touch, touch - 0.2], 0.5, edge=Probe.Goal.EDGE_FALLING)
    assert falling.error_code == P.TRIGGERED, falling.error_string
    release = np.array(falling.latched_legs) * 1e3
    assert forward(truth, release).focus[0, 2] < edge <= forward(truth, touch).focus[0, 2]
    # The two edges agree within the touch resolution (0.5 mm/s x 1 ms = 0.5 um of the
    # leading leg) plus the encoder's 0.1 um.
    gap = np.abs(touch - release).max()
    assert 0.0 < gap <= 0.5e-3 + 1e-4 + 1e-9
    np.testing.assert_allclose(np.array(falling.legs) * 1e3, release, atol=1e-4)
    # Out of contact at its start, a falling-edge probe is already in its stop state.
    again, _ = _probe(system, [release, release - 0.2], 0.5, edge=Probe.Goal.EDGE_FALLING)
    assert again.error_code == P.ALREADY_TRIGGERED and len(again.latched_legs) == 0


def test_bad_probing_goals_are_refused_and_nothing_moves(system):
    before = _latest_state(system)
    s = home_legs(MACHINE.parameters, 1015.0)
    for waypoints, feed, text, code in (
            ([s], 5.0, 'at least 2 waypoints', P.INVALID_GOAL),
            ([s, s + 1.0], 50.0, 'feed_rate 50 mm/s is outside', P.OUT_OF_RANGE),
            ([s, s + 1.0], math.nan, 'feed_rate value nan is not finite', P.INVALID_GOAL),
            ([s, [2000.0, s[1], s[2]]], 5.0, 'waypoint 1 leg 1', P.OUT_OF_RANGE),
            ([s, TILTED], 5.0, 'waypoint 1', P.OUT_OF_RANGE)):
        result, _ = _probe(system, waypoints, feed)
        assert result.error_code == code and text in result.error_string, result.error_string
    np.testing.assert_allclose(_latest_state(system), before, atol=1e-9)


@pytest.mark.parametrize('params, message', [
    ({'machine_file': '/nonexistent/machine.yaml'}, 'machine: [Errno 2]'),
    ({'time_scale': 0.0}, 'time_scale'),
    ({'publish_rate': 5000.0}, 'publish_rate'),
])
def test_bad_parameters_stop_the_driver_at_start_with_the_reason(system, params, message):
    process = system.start('driver', key='driver-bad', **params)
    system.wait_exit(process, 'the driver to refuse its parameters')
    assert process.popen.returncode == 1
    assert message in process.output()
    process.stop()
