"""ISO 9283-style acceptance test: AP / RP per pose, measured beside true."""
import json

from click.testing import CliRunner
import numpy as np
import pytest

from rps_calib.calibration.quality.acceptance import (acceptance_poses, noise_rp, pose_statistics,
                                                      simulate_acceptance)
from rps_calib.calibration.campaign.imperfections import Imperfections
from rps_calib.calibration.campaign.noise import NoiseModel
from rps_calib.calibration.quality.qualification import qualify, simulate_qualification
from rps_calib.cli import main
from rps_calib.model.parameters import ParameterSet

TRUTH = ParameterSet.random(np.random.default_rng(9))


def _qualification(noise, imperfections=Imperfections()):
    return qualify(simulate_qualification(TRUTH, repeats=200, noise=noise,
                                          imperfections=imperfections,
                                          rng=np.random.default_rng(0)))


def test_pose_statistics_follow_iso_9283():
    points = np.array([[1.0, 0.0, 0.0], [3.0, 0.0, 0.0], [2.0, 1.0, 0.0], [2.0, -1.0, 0.0]])
    stats = pose_statistics(points)
    assert stats['barycentre'] == [2.0, 0.0, 0.0] and stats['ap'] == 2.0
    assert stats['rp'] == pytest.approx(1.0)          # all l_j = 1, S_l = 0
    assert len(acceptance_poses((1015.0, 1215.0))) == 10
    assert acceptance_poses((1015.0,))[1] == (1015.0, 16.0, 0.0)
    assert noise_rp((0.0, 0.0, 0.0), 5) == 0.0


def test_exact_machine_and_model_pass_with_true_values_zero():
    q = _qualification(NoiseModel('gauss', 0.01))
    result = simulate_acceptance(TRUTH, TRUTH, q, NoiseModel('gauss', 0.01), cycles=5,
                                 rng=np.random.default_rng(1))
    assert result.verdict == 'pass'
    for pose in result.poses:
        assert pose['true']['ap'] < 1e-9 and pose['true']['rp'] < 1e-9
        assert pose['measured']['ap'] < 0.05 and pose['u_ap'] < 0.01


def test_nominal_model_fails_and_repeatability_shows_in_the_true_rp():
    imperfections = Imperfections(leg_repeatability=(0.02,) * 3,
                                  table_repeatability=(0.02,) * 2)
    q = _qualification(NoiseModel('gauss', 0.2), imperfections)
    result = simulate_acceptance(TRUTH, ParameterSet.nominal(), q, NoiseModel('gauss', 0.2),
                                 imperfections, cycles=10, rng=np.random.default_rng(2))
    assert result.verdict == 'fail'
    assert all(p['true_verdict'] == 'fail' and p['true']['ap'] > 0.5 for p in result.poses)
    assert all(0.03 < p['true']['rp'] < 0.3 for p in result.poses)
    measured = [p['measured']['rp'] for p in result.poses]
    assert min(measured) > max(p['true']['rp'] for p in result.poses)


def test_cli_acceptance_quick_writes_the_report(tmp_path):
    out = CliRunner().invoke(main, ['acceptance', '--machine', 'config/machine_realistic.yaml',
                                    '--quick', '--calibrate', '20', '--out', str(tmp_path)])
    assert out.exit_code == 0, out.output
    data = json.loads(out.stdout)
    assert set(data['tests']) == {'nominal model (before calibration)', 'after calibration'}
    assert data['tests']['nominal model (before calibration)']['verdict'] == 'fail'
    after = data['tests']['after calibration']['planes']
    assert all(p['true_ap_max'] < 0.3 for p in after.values())
    assert (tmp_path / 'acceptance.png').stat().st_size > 10000
    assert 'after calibration' in (tmp_path / 'acceptance.md').read_text()
