"""Two real processes exchange a custom service call and an action goal over DDS.

The server and the client are ``test/dds_peer.py``; they share a leased ``ROS_DOMAIN_ID``
(rps_calib.suite.domain_lease) and discover each other on loopback only.
"""
import os

import dds_peer
import pytest
from rps_calib_msgs.action import MoveActuators

from rps_calib.suite.domain_lease import DOMAIN_MAX, DOMAIN_MIN

TIMEOUT = 20.0  # s, for every wait of the client; the processes are bounded by 3x that


@pytest.fixture(scope='module')
def exchanged():
    return dds_peer.exchange(timeout=TIMEOUT)


def test_two_distinct_processes_on_a_private_domain(exchanged):
    assert exchanged['client_pid'] != exchanged['server_pid'] != os.getpid()
    assert DOMAIN_MIN <= exchanged['domain_id'] <= DOMAIN_MAX


def test_no_server_left_behind(exchanged):
    assert exchanged['server_returncode'] is not None
    with pytest.raises(ProcessLookupError):
        os.kill(exchanged['server_pid'], 0)


def test_service_answer_is_computed_from_the_request(exchanged):
    service = exchanged['service']
    rows = [dds_peer.FK_LEGS[i:i + 3] for i in range(0, len(dds_peer.FK_LEGS), 3)]
    assert service['success'], service['message']
    assert service['message'] == f'{len(rows)} rows'
    assert service['focus_z'] == pytest.approx([sum(row) for row in rows])
    assert service['vertices_z'] == pytest.approx(list(dds_peer.FK_LEGS))
    assert service['status'] == [0] * len(rows)


def test_action_goal_streams_feedback_then_succeeds(exchanged):
    move = exchanged['move']
    assert move['accepted']
    assert move['error_code'] == MoveActuators.Result.SUCCESSFUL, move['error_string']
    assert move['legs'] == pytest.approx(list(dds_peer.GOAL_LEGS))
    feedback = move['feedback']
    assert feedback, 'no feedback arrived'
    assert feedback[-1] == pytest.approx(list(dds_peer.GOAL_LEGS))
    # Every feedback lies between the start and the goal, moving towards the goal.
    for leg, (start, goal) in enumerate(zip(dds_peer.START_LEGS, dds_peer.GOAL_LEGS)):
        track = [start] + [row[leg] for row in feedback]
        assert track == sorted(track, reverse=goal < start)


def test_malformed_goal_is_refused_and_changes_nothing(exchanged):
    bad = exchanged['bad_move']
    assert bad['error_code'] == MoveActuators.Result.INVALID_GOAL
    assert 'legs: 2 values' in bad['error_string']
    assert bad['legs'] == pytest.approx(list(dds_peer.GOAL_LEGS))
    assert bad['feedback'] == []
