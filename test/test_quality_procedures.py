"""Qualification and acceptance test run on a machine interface (the controller's steps),
here the ROS-free simulated machine; the DDS runs are in test_nodes_quality.py."""
import numpy as np
import pytest

from rps_calib.calibration.acceptance import run_acceptance
from rps_calib.calibration.machine_sim import SimulatedMachine, true_focus
from rps_calib.calibration.noise import NoiseModel
from rps_calib.calibration.procedure import ProbeSettings
from rps_calib.calibration.qualification import qualify, run_qualification
from rps_calib.io.machine_file import load_machine_file
from rps_calib.model.parameters import ParameterSet

MACHINE = load_machine_file('config/machine_demo.yaml')
SETTINGS = ProbeSettings()


def _sim(noise=MACHINE.operator_noise, seed=3):
    m = MACHINE
    return SimulatedMachine(m.parameters, m.geometry, m.limits, m.planes, m.contact_tolerance,
                            m.probe_travel, noise, np.random.default_rng(seed))


def _truth(sim):
    """Ground truth after a move: the table point under the true focus and F_z (mm)."""
    def read(_moved):
        focus = true_focus(sim.parameters, sim.legs, sim.geometry)[0]
        return np.r_[focus[:2] - sim.table, focus[2]]
    return read


def test_qualification_on_a_machine_estimates_the_operator_noise():
    sim = _sim()
    data = run_qualification(sim, ParameterSet.nominal(), repeats=12,
                             geometry=MACHINE.geometry, limits=MACHINE.limits,
                             settings=SETTINGS)
    q = qualify(data, geometry=MACHINE.geometry)
    sigma = MACHINE.operator_noise.std
    assert q.alignment_ci[0] < sigma < q.alignment_ci[1]
    # exact probe: the touch-off resolution only (0.5 µm steps, 0.1 µm encoder)
    assert q.probe_repeatability < 0.002
    assert list(data.directions[:4]) == [1.0, -1.0, 1.0, -1.0]


def test_acceptance_on_a_machine_measures_the_true_accuracy_within_its_uncertainty():
    sim = _sim(NoiseModel('gauss', 0.01))
    data = run_qualification(sim, ParameterSet.nominal(), repeats=6,
                             geometry=MACHINE.geometry, limits=MACHINE.limits,
                             settings=SETTINGS)
    q = qualify(data, geometry=MACHINE.geometry)
    result = run_acceptance(sim, ParameterSet.nominal(), q, (1015.0,), 3, MACHINE.geometry,
                            MACHINE.limits, SETTINGS, truth=_truth(sim))
    assert len(result.poses) == 5 and result.verdict == 'fail'
    for pose in result.poses:
        assert pose['true']['ap'] > 1.0                      # the nominal model misses
        assert pose['measured']['ap'] == pytest.approx(pose['true']['ap'], abs=0.05)
    assert 'FAIL' in result.findings['summary']
    calibrated = run_acceptance(sim, MACHINE.parameters, q, (1015.0,), 3, MACHINE.geometry,
                                MACHINE.limits, SETTINGS, truth=_truth(sim))
    assert calibrated.verdict == 'pass'
    assert all(p['true']['ap'] < 1e-3 for p in calibrated.poses)
