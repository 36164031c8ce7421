"""The demo's before/after table and report without ROS: which rows a run without
verification campaigns shows (the acceptance test's measured AP instead of held-out
residuals), and that the report then names no residual plot."""
import json

import numpy as np
import pytest

from rps_calib.calibration.accuracy.evaluation import score_model
from rps_calib.calibration.accuracy.verification import HoldoutResiduals
from rps_calib.demo.summary import DemoSummary, Stage, verdict_lines, write_report
from rps_calib.model.parameters import ParameterSet


def _acceptance(ap_max):
    return {'planes': {'1015': {'ap_max': ap_max}}}


def _summary(holdout):
    truth = ParameterSet.nominal()
    score = score_model(truth, truth)
    return DemoSummary(
        before=Stage('nominal', 'nominal', holdout, score, acceptance=_acceptance(6.5)),
        after=Stage('calibrated', 'cal-1', holdout, score,
                    [{'plane_z': 1015.0, 'p50': 0.08, 'p95': 0.14}],
                    acceptance=_acceptance(0.22)),
        target_mm=0.5, parameters=truth.to_dict(), std={}, truth=truth.to_dict(),
        calibration={'records': 34}, wall_time={'auto calibration': 9.0},
        measured={'verification campaigns': 'none (--verify-poses 0)'})


def test_without_verification_the_table_shows_the_acceptance_ap(tmp_path):
    summary = _summary(None)
    table = {name: (before, after) for name, before, after in summary.rows()}
    assert table['acceptance measured AP max, plane 1015'] == (6.5, 0.22)
    assert not any(name.startswith('held-out') for name in table)
    assert table['predicted p95 of the max, plane 1015'] == (None, 0.14)
    report = write_report(summary, tmp_path).read_text()
    assert 'residuals.png' not in report and not (tmp_path / 'residuals.png').exists()
    assert '- verification campaigns: none (--verify-poses 0)' in report
    assert json.loads((tmp_path / 'summary.json').read_text())['measured']


def test_with_verification_the_held_out_rows_are_kept(tmp_path):
    holdout = HoldoutResiduals(('a', 'b'), np.array([[0.1, 0.0], [0.0, 0.3]]),
                               np.zeros(2), np.zeros(2, bool))
    table = {name for name, _, _ in _summary(holdout).rows()}
    assert {'held-out residual RMS ‖r_xy‖', 'held-out residual max ‖r_xy‖'} <= table
    write_report(_summary(holdout), tmp_path)
    assert (tmp_path / 'residuals.png').stat().st_size > 0


def test_the_verdict_says_which_target_it_checked_and_what_a_real_machine_shows(tmp_path):
    summary = _summary(None)
    summary.after.acceptance['verdict'] = 'inconclusive'
    summary.auto = {'target_mm': 0.15, 'proven': True, 'batches': [
        {'batch': 1, 'poses': 12, 'rms_xy_mm': 0.1,
         'planes': [{'plane_z': 1015.0, 'p50': 0.08, 'p95': 0.14}]}],
        'poses': 12, 'records': 14, 'campaign_id': 'c', 'batch_size': 10, 'pose_budget': 80,
        'wall_time_s': 9.0}
    first, second = verdict_lines(summary)
    assert first.startswith('demo PASSED: checked the target on the true focus error '
                            "(simulation only: the simulated machine's true parameters")
    assert first.endswith('0.0000 mm on plane 1215, within the target 0.5 mm')
    assert second == ("a real machine has no true error; there the demo could have shown the "
                      "fit's predicted p95 of the grid maximum, 0.1400 mm on plane 1015 (auto "
                      'calibration target 0.15 mm: proven); the acceptance test after '
                      'calibration: INCONCLUSIVE (its line says what it showed and what would '
                      'decide it)')
    summary.auto = None                     # its plot is another test's
    report = write_report(summary, tmp_path).read_text()
    assert 'Result: **PASSED: checked the target on the true focus error' in report
    assert 'A real machine has no true error' in report


def test_a_missed_target_names_the_plane():
    summary = _summary(None)
    truth = ParameterSet.nominal()
    off = ParameterSet.from_dict(dict(truth.to_dict(), xf=truth.to_dict()['xf'] + 3.0))
    summary.after = Stage('calibrated', 'cal-1', None, score_model(off, truth))
    first, second = verdict_lines(summary)
    assert first.startswith('demo FAILED: checked the target on the true focus error')
    assert 'over the target 0.5 mm on plane 1015, 1215' in first
    assert second == "a real machine has no true error; there the demo could have shown only " \
        "the fit's prediction"


def test_the_demo_says_its_namespace_before_it_starts(tmp_path, monkeypatch, capsys,
                                                      repo_root):
    from rps_calib.demo import flow

    class Stop(Exception):
        pass

    class Group:
        def __init__(self, *args, **kwargs):
            pass

        def __enter__(self):
            raise Stop()

        def __exit__(self, *exc):
            return False

    monkeypatch.setattr(flow, 'ProcessGroup', Group)
    monkeypatch.setenv('ROS_DOMAIN_ID', '0')
    options = flow.DemoOptions(machine=repo_root / 'config' / 'machine_demo.yaml',
                               out_dir=tmp_path / 'out', namespace='/cell_7')
    with pytest.raises(Stop):
        flow._run_live(options, leased=False)
    assert 'namespace /cell_7, node logs in' in capsys.readouterr().err
