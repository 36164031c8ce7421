"""Imperfections outside the 21-parameter model: machine file, physics, simulation."""
import hashlib
import re

import numpy as np
import pytest

from rps_calib.calibration.planning.design import random_design
from rps_calib.calibration.campaign.imperfections import ActuatorState, Imperfections
from rps_calib.calibration.campaign.machine_sim import plan_probe, true_focus
from rps_calib.calibration.campaign.noise import NoiseModel
from rps_calib.calibration.campaign.simulation import simulate_campaign
from rps_calib.io.machine_file import load_machine_file, machine_from_dict
from rps_calib.model.geometry import Geometry
from rps_calib.model.kinematics import forward, home_legs
from rps_calib.model.parameters import ParameterSet


def _campaign(**kwargs):
    truth = ParameterSet.random(np.random.default_rng(11))
    design = random_design(40, planes=(1015.0, 1215.0), rng=np.random.default_rng(2))
    return truth, simulate_campaign(truth, design, NoiseModel.parse('gauss:0.2'),
                                    rng=np.random.default_rng(3), **kwargs)


def test_default_simulation_is_bit_identical_to_the_exact_model():
    """Zero imperfections change no bit of a campaign and draw no extra random number.

    (Compared within the run: a digest written down on another CPU differs in the last bits
    of numpy's vectorised trigonometry, e.g. with and without AVX-512.)
    """
    digests, draws = [], []
    for kwargs in ({}, {'imperfections': Imperfections()}):
        _, campaign = _campaign(**kwargs)
        m = campaign.measurements
        digests.append(hashlib.sha256(np.ascontiguousarray(m.legs).tobytes()
                                      + np.ascontiguousarray(m.table_xy).tobytes()
                                      + np.ascontiguousarray(campaign.true_focus).tobytes())
                       .hexdigest())
        rng = np.random.default_rng(3)
        truth = ParameterSet.random(np.random.default_rng(11))
        design = random_design(40, planes=(1015.0, 1215.0), rng=np.random.default_rng(2))
        simulate_campaign(truth, design, NoiseModel.parse('gauss:0.2'), rng=rng, **kwargs)
        draws.append(rng.random())
    assert digests[0] == digests[1]
    assert draws[0] == draws[1]


def test_existing_machine_files_read_and_write_as_before(tmp_path):
    machine = load_machine_file('config/machine_demo.yaml')
    assert machine.imperfections.is_zero
    assert 'imperfections' not in machine.to_dict()
    realistic = load_machine_file('config/machine_realistic.yaml')
    assert realistic.imperfections.table_backlash == (0.02, 0.02)
    assert realistic.imperfections.leg_scale_ppm == (100.0, -60.0, 40.0)
    realistic.to_yaml(tmp_path / 'm.yaml')
    assert load_machine_file(tmp_path / 'm.yaml').imperfections == realistic.imperfections


@pytest.mark.parametrize('data, message', [
    ({'backlash': {'legs': [0.1, 0.2]}}, 'imperfections.backlash.legs: expected one number'),
    ({'repeatability': {'table': -0.1}}, 'imperfections.repeatability.table[0]: -0.1 must'),
    ({'probe': {'jitter': 1}}, "imperfections.probe: unknown key 'jitter'"),
    ({'leg_scale_ppm': 'big'}, 'imperfections.leg_scale_ppm[0]: expected a finite'),
    ({'thermal': 1}, "imperfections: unknown key 'thermal'"),
    ({'backlash': {'table': 1e200}}, 'imperfections.backlash.table[0]: 1e+200 exceeds the '
                                     'limit 10'),
    ({'leg_scale_ppm': [0, -2e5, 0]}, 'imperfections.leg_scale_ppm[1]: -200000.0 exceeds'),
])
def test_bad_imperfections_name_the_key(data, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        machine_from_dict({'imperfections': data})


def test_backlash_depends_on_the_approach_direction():
    imp = Imperfections(leg_backlash=(0.1, 0.0, 0.0), table_backlash=(0.0, 0.04),
                        leg_scale_ppm=(1000.0, 0.0, 0.0))
    state = ActuatorState(imp, np.random.default_rng(0), [800.0] * 3, [0.0, 0.0])
    state.move(legs=[810.0, 810.0, 810.0], table=[5.0, 5.0])      # moving up
    up_legs, up_table = state.actual([810.0] * 3, [5.0, 5.0])
    state.move(legs=[820.0] * 3, table=[9.0, 9.0])
    state.move(legs=[810.0] * 3, table=[5.0, 5.0])                  # back down
    down_legs, down_table = state.actual([810.0] * 3, [5.0, 5.0])
    np.testing.assert_allclose(down_legs - up_legs, [0.1, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(down_table - up_table, [0.0, 0.04], atol=1e-12)
    np.testing.assert_allclose(up_legs[0], 810.0 * 1.001 - 0.05)
    path = state.actual_legs(np.full((4, 3), 810.0))
    np.testing.assert_array_equal(path, np.tile(down_legs, (4, 1)))
    legs, table = state.commanded_for(down_legs, down_table)
    np.testing.assert_allclose(legs, 810.0)
    np.testing.assert_allclose(table, 5.0)


def test_imperfect_records_move_the_true_focus_and_keep_home_legs_equal():
    imp = Imperfections(leg_scale_ppm=(2000.0, 0.0, 0.0), probe_pretravel=0.01,
                        probe_repeatability=0.005, table_backlash=(0.1, 0.1))
    truth, campaign = _campaign(imperfections=imp)
    m = campaign.measurements
    assert np.ptp(m.legs[m.is_home], axis=1).max() == 0.0
    # The true focus is pressed into the plane by the trigger depth, not on it.
    depth = campaign.true_focus[:, 2] - m.plane_z
    assert abs(depth.mean() - 0.01) < 0.003 and 0.002 < depth.std() < 0.009
    # The recorded (commanded) legs are not the actual ones: the exact model misses.
    fk = forward(truth, m.legs)
    assert np.abs(fk.focus[:, 2] - m.plane_z).max() > 0.1


def test_machine_sim_probe_triggers_at_the_actual_legs_and_the_trigger_depth():
    truth = ParameterSet.nominal()
    home = home_legs(truth, 1015.0)
    waypoints = np.array([home - 3.0, home + 3.0])
    args = (truth, Geometry(), [1015.0], 0.005, 10.0, waypoints, 1.0, 0.001, 1e-6)
    exact = plan_probe(*args)
    imp = Imperfections(probe_pretravel=0.05, leg_scale_ppm=(1000.0, 1000.0, 1000.0))
    state = ActuatorState(imp, np.random.default_rng(0), home - 3.0, np.zeros(2))
    state.move(legs=home + 3.0)
    imperfect = plan_probe(*args, actuators=state)
    assert exact.triggered and imperfect.triggered
    z_exact = true_focus(truth, exact.latched, Geometry())[0, 2]
    z_imperfect = true_focus(truth, imperfect.latched, Geometry(), state)[0, 2]
    assert abs(z_exact - 1014.995) < 0.01 and abs(z_imperfect - z_exact - 0.05) < 0.01
    # The legs (scale 1000 ppm) trigger about 0.77 mm earlier in commanded input.
    assert 0.5 < float(np.mean(exact.latched - imperfect.latched)) < 1.0
