"""ISO 9283-style acceptance test: AP / RP per pose, measured beside true."""
import json

from click.testing import CliRunner
import numpy as np
import pytest

from rps_calib.calibration.quality.acceptance import (acceptance_poses, findings, noise_rp,
                                                      pose_statistics, simulate_acceptance)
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


def _pose(verdict, ap, u_ap, rp_interval, true_worst=None):
    return {'plane_z': 1215.0, 'tilt_deg': 16.0, 'azimuth_deg': 90.0, 'verdict': verdict,
            'measured': {'ap': ap, 'rp': 0.6}, 'u_ap': u_ap, 'ap_proven_max': ap + 2 * u_ap,
            'rp_noise': 0.4, 'rp_corrected_interval': list(rp_interval),
            'true': None if true_worst is None else {'ap': true_worst, 'rp': 0.0}}


def test_an_inconclusive_verdict_says_what_was_shown_what_not_and_what_decides():
    # The line: "INCONCLUSIVE: AP <= 0.512 mm proven (limit 0.5 mm)".
    found = findings([_pose('inconclusive', 0.452, 0.03, (0.0, 0.57)),
                      _pose('pass', 0.1, 0.01, (0.0, 0.1))], 'inconclusive', 0.5)
    summary = found['summary']
    assert summary.startswith('INCONCLUSIVE: shown: AP at most 0.512 mm at 2 u(AP), over the '
                              '0.5 mm limit, so not shown within it; not shown: AP + RP')
    assert 'at 1 of 2 poses' in summary and "machine's own RP up to 0.570 mm" in summary
    assert summary.endswith("would decide it: more cycles or a finer measurement than the "
                            "operator's alignment")
    assert 'proven' not in summary and 'proven' not in found['proven']
    assert '\n' not in summary


def test_decided_verdicts_leave_nothing_open_and_truth_is_named_as_simulation_only():
    passed = findings([_pose('pass', 0.1, 0.01, (0.0, 0.2), true_worst=0.05)], 'pass', 0.5)
    assert passed['summary'] == (
        'PASS: shown: every attained focus is within the 0.5 mm limit (AP + RP at most '
        "0.320 mm at 2 u(AP), the measuring chain's own RP allowed for); nothing left open"
        ' | simulation truth (not measurable on a real machine): AP + RP up to 0.050 mm, '
        'within the limit')
    failed = findings([_pose('fail', 0.9, 0.05, (0.1, 0.3)),
                       _pose('pass', 0.1, 0.01, (0.0, 0.1))], 'fail', 0.5)
    assert failed['summary'] == ('FAIL: shown: the attained focus misses the 0.5 mm limit at '
                                 '1 of 2 poses (AP + RP at least 0.900 mm at 2 u(AP)); '
                                 'nothing left open')
