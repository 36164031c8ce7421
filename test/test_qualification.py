"""Noise qualification: repeated poses give the noise and the reversal error with CIs."""
import json

from click.testing import CliRunner
import numpy as np
import pytest

from rps_calib.calibration.campaign.imperfections import Imperfections
from rps_calib.calibration.campaign.noise import NoiseModel
from rps_calib.calibration.planning.design import random_design
from rps_calib.calibration.identification.estimate import identify
from rps_calib.calibration.quality.qualification import (identification_options, Qualification,
                                                         QualificationData, qualify,
                                                         simulate_qualification, Z_NOISE_FLOOR)
from rps_calib.calibration.campaign.simulation import simulate_campaign
from rps_calib.cli import main
from rps_calib.model.parameters import ParameterSet

TRUTH = ParameterSet.random(np.random.default_rng(5))
IMPERFECT = Imperfections(table_backlash=(0.3, 0.0), probe_repeatability=0.02,
                          leg_repeatability=(0.002,) * 3, leg_scale_ppm=(300.0, 0, 0))


def test_estimates_cover_the_true_values():
    data = simulate_qualification(TRUTH, repeats=400, noise=NoiseModel('gauss', 0.1),
                                  imperfections=IMPERFECT, rng=np.random.default_rng(1))
    q = qualify(data)
    assert q.alignment_ci[0] < 0.1 < q.alignment_ci[1]
    assert q.alignment_ci[1] - q.alignment_ci[0] < 0.02
    # z noise: probe trigger plus the legs' repeatability seen in F_z (about 0.33 per leg)
    assert q.probe_ci[0] < 0.0201 < q.probe_ci[1]
    assert q.reversal_ci[0][0] < 0.3 < q.reversal_ci[0][1]
    assert q.reversal_ci[1][0] < 0.0 < q.reversal_ci[1][1]
    assert q.z_weight == pytest.approx(q.campaign_noise / q.probe_repeatability)
    assert q.campaign_noise > q.alignment_noise


def test_exact_machine_qualifies_to_the_floor_and_ten_repeats_give_wide_intervals():
    data = simulate_qualification(TRUTH, noise=NoiseModel('gauss', 0.2),
                                  rng=np.random.default_rng(2))
    q = qualify(data)
    assert q.repeats == 10 and q.dof_xy == 16 and q.dof_z == 8
    assert q.probe_repeatability < 1e-9 and q.z_noise == Z_NOISE_FLOOR
    low, high = q.alignment_ci
    assert low < q.alignment_noise < high and high / low > 1.8
    assert Qualification.from_dict(json.loads(json.dumps(q.to_dict()))) == q


def test_identification_records_the_qualification_it_weighs_with():
    q = qualify(simulate_qualification(TRUTH, noise=NoiseModel('gauss', 0.2),
                                       imperfections=IMPERFECT,
                                       rng=np.random.default_rng(4)))
    options = identification_options(q, predict_accuracy=False)
    assert options.z_weight == q.z_weight
    design = random_design(20, (1015.0, 1215.0), np.random.default_rng(1))
    records = simulate_campaign(TRUTH, design, NoiseModel('gauss', 0.2),
                                np.random.default_rng(2)).measurements
    report = identify(records, options).to_dict()
    assert report['qualification']['id'] == q.id
    assert identify(records).to_dict()['qualification'] is None


def test_bad_qualification_input_is_refused():
    with pytest.raises(ValueError, match='at least 2 repeats of each'):
        QualificationData(1015.0, 10.0, 0.0, np.ones(5), np.zeros((5, 3)), np.zeros((5, 2)))
    with pytest.raises(ValueError, match='repeats: 3, at least 4'):
        simulate_qualification(TRUTH, repeats=3)
    with pytest.raises(ValueError, match='missing or malformed key'):
        Qualification.from_dict({'id': 'x'})


def test_cli_qualify_then_calibrate_records_the_qualification(tmp_path):
    runner = CliRunner()
    q_path = tmp_path / 'q.json'
    out = runner.invoke(main, ['qualify', '--machine', 'config/machine_realistic.yaml',
                               '--out', str(q_path)])
    assert out.exit_code == 0, out.output
    q = Qualification.from_json(q_path)
    assert q.source.startswith('simulation config/machine_realistic.yaml')
    design = tmp_path / 'd.csv'
    records = tmp_path / 'm.csv'
    for args in (['design', '--poses', '20', '--method', 'random', '--seed', '1',
                  '--planes', '1015,1215', '--out', str(design)],
                 ['simulate', '--random-machine', '3', '--poses', str(design), '--noise',
                  'gauss:0.2', '--seed', '1', '--out', str(records)]):
        assert runner.invoke(main, args).exit_code == 0
    out = runner.invoke(main, ['calibrate', str(records), '--out', str(tmp_path / 'p.yaml'),
                               '--qualification', str(q_path)])
    assert out.exit_code == 0, out.output
    data = json.loads(out.stdout)
    assert data['qualification']['id'] == q.id
    assert data['qualification']['file'] == str(q_path)
    assert data['adequacy']['qualification_id'] == q.id
    assert data['z_weight'] == pytest.approx(q.z_weight)
