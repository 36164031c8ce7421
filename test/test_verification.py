"""Held-out residuals of a model on a verification campaign (ROS-free)."""
import numpy as np
import pytest

from rps_calib.calibration.planning.design import random_design
from rps_calib.calibration.campaign.measurements import MeasurementSet
from rps_calib.calibration.campaign.noise import NoiseModel
from rps_calib.model.parameters import ParameterSet
from rps_calib.calibration.campaign.simulation import model_records as simulate_campaign
from rps_calib.calibration.accuracy.verification import holdout_residuals


@pytest.fixture(scope='module')
def machine():
    return ParameterSet.random(np.random.default_rng(11))


def _campaign(truth, noise, seed=3):
    design = random_design(12, planes=(1015.0, 1215.0), rng=np.random.default_rng(seed))
    return simulate_campaign(truth, design, noise=noise,
                             rng=np.random.default_rng(seed + 1)).measurements


def test_true_model_leaves_only_the_noise(machine):
    exact = holdout_residuals(machine, _campaign(machine, NoiseModel.parse('gauss:0')))
    assert exact.stats()['xy_max'] < 1e-8
    assert exact.stats()['z_max'] < 1e-8
    noisy = holdout_residuals(machine, _campaign(machine, NoiseModel.parse('gauss:0.2')))
    stats = noisy.stats()
    assert 0.1 < stats['xy_rms'] < 0.5
    assert stats['z_max'] < 1e-8


def test_nominal_model_misses_a_random_machine(machine):
    records = _campaign(machine, NoiseModel.parse('gauss:0'))
    stats = holdout_residuals(ParameterSet.nominal(), records).stats()
    assert stats['count'] == records.n_poses
    assert stats['failed'] == 0
    assert stats['xy_max'] > 1.0


def test_home_rows_only_is_refused():
    records = MeasurementSet.from_arrays([1015.0], ['home'], [[773.0, 773.0, 773.0]], [[0, 0]])
    with pytest.raises(ValueError, match='no pose record'):
        holdout_residuals(ParameterSet.nominal(), records)
