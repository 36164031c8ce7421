"""``/rps/qualify`` and ``/rps/acceptance_test`` over DDS on the simulated machine.

Driver, simulated operator and controller as processes (the tests run in any order): bad
goals end INVALID_GOAL naming the field and its limit and leave the stored qualification as
it was; an acceptance test before any qualification ends NOT_QUALIFIED; a qualification
(6 repeats) estimates the operator's noise, is stored and published latched on
``/rps/qualification``; a quick acceptance test of the nominal model (one plane, 2 cycles)
measures AP per pose within a few u(AP) of the driver's ground truth and fails; a second
goal is rejected while it runs and cancel ends it.
"""
import dataclasses
import json
import math

import node_harness
import numpy as np
import pytest
from rps_calib_msgs.action import AcceptanceTest, Calibrate, Qualify
from std_msgs.msg import String

from rps_calib import handoff
from rps_calib.calibration.planning.design import make_design
from rps_calib.calibration.identification.estimate import identify
from rps_calib.calibration.quality.qualification import (qualify, QualificationData,
                                                         simulate_qualification)
from rps_calib.calibration.campaign.simulation import simulate_campaign
from rps_calib.io.machine_file import random_machine
from rps_calib.nodes.calibration_server import options_from_goal, si_report
from rps_calib.nodes.common import LATCHED

TIME_SCALE = 50.0
MACHINE = random_machine(29)
Q = Qualify.Result
A = AcceptanceTest.Result


@pytest.fixture(scope='module')
def system(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('quality')
    MACHINE.to_yaml(tmp / 'machine.yaml')
    key_file = handoff.ensure_key(tmp / 'keys' / 'handoff.key')
    with node_harness.Harness(tmp, offset=53, timeout=60.0) as h:
        h.state_dir = tmp / 'state'
        h.key_file = key_file
        h.qualifications = h.collect(String, '/rps/qualification', LATCHED)
        h.start('driver', machine_file=str(tmp / 'machine.yaml'), time_scale=TIME_SCALE)
        h.start('operator_sim', machine_file=str(tmp / 'machine.yaml'))
        h.start('controller', state_dir=str(h.state_dir), key_file=str(key_file))
        h.qualify = h.action_client(Qualify, '/rps/qualify')
        h.accept = h.action_client(AcceptanceTest, '/rps/acceptance_test')
        yield h
        h.check_alive()


@pytest.fixture(scope='module')
def qualified(system):
    """The controller's first qualification (6 repeats): (result, feedback).

    Before it, an acceptance test ends NOT_QUALIFIED and nothing is stored (checked here,
    so that every test that needs a qualified controller can run in any order).
    """
    _, result, _ = system.run_goal(system.accept, AcceptanceTest.Goal(quick=True))
    assert result.result.error_code == A.NOT_QUALIFIED
    assert '/rps/qualify' in result.result.error_string
    assert not (system.state_dir / 'qualification.json').exists()
    _, result, feedback = system.run_goal(system.qualify, Qualify.Goal(repeats=6),
                                          timeout=120.0)
    return result.result, feedback


def _stored(system):
    path = system.state_dir / 'qualification.json'
    return path.read_bytes() if path.exists() else None


@pytest.mark.parametrize('field, value, words', [
    ('repeats', 2, 'repeats = 2 is outside [4, 1000]'),
    ('confidence', 1.0, 'confidence = 1 is outside [0.5, 0.999]'),
    ('tilt', 0.9, 'tilt = 0.9 rad is outside [0,'),
    ('plane_z', 1.1, 'plane_z = 1.1 m is not a measuring plane'),
    ('azimuth', math.nan, 'azimuth = nan rad'),
])
def test_bad_qualify_goals_name_the_field_and_store_nothing(system, field, value, words):
    goal = Qualify.Goal()
    setattr(goal, field, value)
    before = _stored(system)
    _, result, _ = system.run_goal(system.qualify, goal)
    assert result.result.error_code == Q.INVALID_GOAL
    assert words in result.result.error_string
    assert _stored(system) == before


def test_acceptance_checks_its_goal(system):
    for goal, words in ((AcceptanceTest.Goal(cycles=1), 'cycles = 1 is outside [2, 1000]'),
                        (AcceptanceTest.Goal(quick=True, limit=-1e-3), 'limit = -0.001 m'),
                        (AcceptanceTest.Goal(quick=True, plane_z=[1.0]), 'plane_z[0] = 1 m')):
        _, result, _ = system.run_goal(system.accept, goal)
        assert result.result.error_code == A.INVALID_GOAL
        assert words in result.result.error_string


def test_qualify_estimates_the_operator_noise_and_publishes_it(system, qualified):
    r, feedback = qualified
    assert r.error_code == Q.SUCCESSFUL, r.error_string
    assert r.repeats == 6 and {f.repeat for f in feedback} >= set(range(6))
    records = json.loads(r.qualification_json)['records']
    # The aligned table scatters exactly by the simulated operator's draws (its seeded
    # generator, one draw per alignment; where in its sequence depends on the tests run
    # before), and the estimate is theirs.
    draws = MACHINE.operator_noise.sample(np.random.default_rng(MACHINE.noise_seed),
                                          (200, 2))
    table = np.array(records['table_xy'])
    window = [k for k in range(len(draws) - 6)
              if np.allclose(table - table.mean(0), draws[k:k + 6] - draws[k:k + 6].mean(0),
                             atol=2e-3)]
    assert window, table
    data = QualificationData(1015.0, 10.0, 30.0, np.array(records['directions']),
                             np.array(records['legs']), draws[window[0]:window[0] + 6])
    expected = qualify(data, geometry=MACHINE.geometry).alignment_noise * 1e-3
    assert r.alignment_noise == pytest.approx(expected, rel=0.02)
    assert r.alignment_ci[0] < r.alignment_noise < r.alignment_ci[1]
    assert r.probe_repeatability < 2e-6             # exact probe: touch resolution only
    stored = json.loads((system.state_dir / 'qualification.json').read_text())
    assert stored['qualification']['id'] == r.qualification_id
    assert json.loads(r.qualification_json) == stored
    system.wait_for(lambda: any(json.loads(m.data)['qualification']['id']
                                == r.qualification_id for m in system.qualifications),
                    'the qualification on /rps/qualification')
    # ... signed by the controller: the calibration server's gate adopts it
    published = [json.loads(m.data) for m in system.qualifications]
    gate = handoff.DocumentGate(handoff.load_key(system.key_file))
    assert gate.check(published[-1]).ok


def test_bad_goals_after_a_qualification_leave_it_stored_and_published_as_it_was(system,
                                                                                 qualified):
    stored = (system.state_dir / 'qualification.json').read_bytes()
    published = len(system.qualifications)
    for field, value in (('plane_z', math.nan), ('tilt', math.inf), ('repeats', 2 ** 32 - 1),
                         ('confidence', -1e308), ('azimuth', 1e308)):
        goal = Qualify.Goal()
        setattr(goal, field, value)
        _, result, _ = system.run_goal(system.qualify, goal)
        assert result.result.error_code == Q.INVALID_GOAL
        assert result.result.error_string.startswith(field), result.result.error_string
    for goal in (AcceptanceTest.Goal(quick=True, limit=math.nan),
                 AcceptanceTest.Goal(quick=True, plane_z=[1.015, 1.215, 1.015])):
        _, result, _ = system.run_goal(system.accept, goal)
        assert result.result.error_code == A.INVALID_GOAL, result.result.error_string
    assert (system.state_dir / 'qualification.json').read_bytes() == stored
    assert len(system.qualifications) == published


def test_quick_acceptance_of_the_nominal_model_agrees_with_the_ground_truth(system,
                                                                            qualified):
    goal = AcceptanceTest.Goal(cycles=2, plane_z=[1.015])
    _, result, feedback = system.run_goal(system.accept, goal, timeout=300.0)
    r = result.result
    assert r.error_code == A.SUCCESSFUL, r.error_string
    assert r.has_truth and len(r.ap) == 5 and r.cycles == 2
    assert r.verdict == 'fail' and 'FAIL' in r.summary
    # The last feedback, sent before the result, can arrive after it (another topic).
    system.wait_for(lambda: max(f.cycle for f in feedback) == 9, 'the last cycle\'s feedback')
    assert max(feedback, key=lambda f: f.cycle).cycle_count == 10
    ap, true_ap, u_ap = (np.array(v) for v in (r.ap, r.true_ap, r.u_ap))
    assert (true_ap > 1e-3).all()                    # the nominal model misses by mm
    assert (np.abs(ap - true_ap) < 4 * u_ap + 2e-5).all(), (ap, true_ap, u_ap)
    report = json.loads(r.report_json)
    assert report['parameter_set_id'] == r.parameter_set_id
    assert report['findings']['true'].startswith('simulation ground truth')


def test_one_goal_at_a_time_and_cancel_stops_the_acceptance_test(system, qualified):
    handle, _ = system.goal_under_way(system.accept, AcceptanceTest.Goal(quick=True),
                                      'acceptance test under way',
                                      until=lambda fb: any(f.cycle >= 1 for f in fb))
    assert not system.send_goal(system.qualify, Qualify.Goal()).accepted
    system.wait_future(handle.cancel_goal_async(), 'cancel')
    result = system.wait_future(handle.get_result_async(), 'canceled result')
    assert result.result.error_code == A.CANCELED


def test_calibrate_weighs_with_the_published_qualification():
    q = qualify(simulate_qualification(MACHINE.parameters, noise=MACHINE.operator_noise,
                                       rng=np.random.default_rng(1)))
    assert options_from_goal(Calibrate.Goal(), 100, 10.0).z_weight == 10.0
    options = options_from_goal(Calibrate.Goal(), 100, 10.0, q)
    assert options.z_weight == q.z_weight != 10.0
    assert options.qualification['id'] == q.id
    # ... and the result's report records which qualification it weighed with.
    records = simulate_campaign(MACHINE.parameters, make_design(30, 'doptimal',
                                                                (1015.0, 1215.0)),
                                MACHINE.operator_noise, np.random.default_rng(2)).measurements
    report = si_report(identify(records, dataclasses.replace(options,
                                                             predict_accuracy=False)),
                       'set', 'test')
    assert report['qualification']['id'] == q.id
    assert report['qualification']['z_weight'] == pytest.approx(q.z_weight)
