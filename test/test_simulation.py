"""Simulated calibration campaigns run docs/model.md's measurement procedure (the
controller's, on the simulated machine)."""
import numpy as np
import pytest

from rps_calib.calibration.campaign.machine_sim import CONTACT_TOLERANCE
from rps_calib.calibration.campaign.measurements import PoseDesign
from rps_calib.calibration.campaign.noise import NoiseModel
from rps_calib.calibration.campaign.procedure import ProbeSettings
from rps_calib.calibration.campaign.simulation import simulate_campaign
from rps_calib.calibration.planning.design import random_design
from rps_calib.model.kinematics import forward
from rps_calib.model.parameters import ParameterSet

#: The slow probe's touch resolution (leading leg per servo period), mm.
RESOLUTION = ProbeSettings().resolution(1e-3)


@pytest.fixture(scope='module')
def truth():
    return ParameterSet.random(np.random.default_rng(11))


def test_noise_free_records_are_the_probes_contact_and_the_marks(truth):
    design = random_design(12, planes=(1015.0, 1215.0), rng=np.random.default_rng(2))
    campaign = simulate_campaign(truth, design, rng=np.random.default_rng(3),
                                 comments=['seeded test'])
    records = campaign.measurements
    assert campaign.skipped == ()
    assert records.comments == ('seeded test',)
    assert records.kind.tolist() == ['home'] + ['pose'] * 6 + ['home'] + ['pose'] * 6
    assert sorted(records.planes) == [1015.0, 1215.0]
    assert sorted(campaign.pose_index[records.is_pose]) == list(range(12))
    fk = forward(truth, records.legs)
    # The probe stops where the focus enters its band, contact_tolerance below the plane,
    # at the slow probe's resolution (the legs on the encoder grid).
    depth = fk.focus[:, 2] - records.plane_z
    assert np.all(depth >= -CONTACT_TOLERANCE - 1e-6)
    assert np.all(depth <= -CONTACT_TOLERANCE + 2 * RESOLUTION), depth
    # The operator puts the mark under the ball: the table reads the focus shift from the
    # plane's home (legs and table on the 0.1 µm encoder grid).
    expected = fk.focus[:, :2] - fk.focus[records.home_index, :2]
    np.testing.assert_allclose(records.table_xy, expected, atol=3e-4)
    np.testing.assert_allclose(campaign.true_focus, fk.focus, atol=3e-4)
    home = records.is_home
    assert np.ptp(records.legs[home], axis=1).max() == 0.0
    assert np.all(records.table_xy[home] == 0.0)
    # The poses have about the designed tilts: the path is the nominal model's IK.
    tilts = np.degrees(fk.tilt[records.is_pose])
    designed = design.tilt_deg[campaign.pose_index[records.is_pose]]
    np.testing.assert_allclose(tilts, designed, atol=0.2)


def test_noise_goes_on_the_table_axes_only(truth):
    design = random_design(60, rng=np.random.default_rng(4))
    clean = simulate_campaign(truth, design, rng=np.random.default_rng(5)).measurements
    noisy = simulate_campaign(truth, design, NoiseModel.parse('gauss:0.2'),
                              rng=np.random.default_rng(5)).measurements
    np.testing.assert_array_equal(noisy.legs, clean.legs)
    error = (noisy.table_xy - clean.table_xy)[noisy.is_pose]
    assert abs(error.std() - 0.2) < 0.04
    assert abs(error.mean()) < 0.06
    assert np.all(noisy.table_xy[noisy.is_home] == 0.0)
    uniform = simulate_campaign(truth, design, NoiseModel.parse('uniform:0.3'),
                                rng=np.random.default_rng(5)).measurements
    error = (uniform.table_xy - clean.table_xy)[uniform.is_pose]
    assert np.abs(error).max() <= 0.3 + 1e-4           # (the encoder's rounding)


def test_unreachable_poses_are_skipped_with_a_reason(truth):
    design = PoseDesign.from_degrees([1015, 1015, 1015], [10, 45, 5], [0, 0, 90])
    campaign = simulate_campaign(truth, design, rng=np.random.default_rng(0))
    assert [i for i, _ in campaign.skipped] == [1]
    assert 'unreachable' in campaign.skipped[0][1]
    assert campaign.measurements.n_poses == 2
