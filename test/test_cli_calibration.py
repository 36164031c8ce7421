"""``rps-calib design|simulate|calibrate|evaluate`` end to end (click runner, tmp_path)."""
import json

from click.testing import CliRunner
import numpy as np
import pytest

from rps_calib.cli import main
from rps_calib.calibration.campaign.measurements import MeasurementSet, PoseDesign
from rps_calib.model.parameters import ParameterSet


def _run(*args):
    result = CliRunner().invoke(main, [str(a) for a in args])
    return result


@pytest.fixture(scope='module')
def campaign(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('cli')
    poses, records, truth = tmp / 'poses.csv', tmp / 'm.csv', tmp / 'truth.yaml'
    out = _run('design', '--poses', 30, '--method', 'doptimal', '--planes', '1015,1215',
               '--out', poses)
    assert out.exit_code == 0, out.output
    design = json.loads(out.stdout)
    assert design['poses'] == 30 and set(design['per_plane']) == {'1015', '1215'}
    out = _run('simulate', '--random-machine', 3, '--poses', poses, '--noise', 'gauss:0.2',
               '--seed', 4, '--out', records, '--save-truth', truth)
    assert out.exit_code == 0, out.output
    summary = json.loads(out.stdout)
    assert summary['records'] == 32 and summary['homes'] == 2 and summary['skipped'] == []
    return tmp, poses, records, truth


def test_design_and_simulate_write_their_files(campaign):
    _, poses, records, truth = campaign
    assert len(PoseDesign.from_csv(poses)) == 30
    loaded = MeasurementSet.from_csv(records)
    assert loaded.n_poses == 30
    assert loaded.comments[0].startswith('simulated: random machine seed 3')
    assert ParameterSet.from_yaml(truth) == ParameterSet.random(np.random.default_rng(3))


def test_calibrate_then_evaluate(campaign):
    tmp, _, records, truth = campaign
    params, report = tmp / 'params.yaml', tmp / 'report'
    out = _run('calibrate', records, '--out', params, '--robust', '--report', report)
    assert out.exit_code == 0, out.output
    result = json.loads(out.stdout)
    assert result['status'] == 'converged' and result['rejected'] == []
    assert 'iteration 1: cost' in out.stderr
    names = [d['name'] for d in result['identifiability']['unidentifiable']]
    assert names[:2] == ['base translation x', 'base translation y']
    for name in ('report.md', 'residuals.png', 'parameters.png', 'predicted_error.png',
                 'result.json'):
        assert (report / name).is_file(), name
    assert '## Predicted accuracy' in (report / 'report.md').read_text()
    calibrated = json.loads(_run('evaluate', '--truth', truth, '--model', params).stdout)
    nominal = json.loads(_run('evaluate', '--truth', truth).stdout)
    assert nominal['model'] == 'nominal'
    for before, after in zip(nominal['planes'], calibrated['planes']):
        assert after['max'] < before['max'] / 10.0
        assert after['max'] < 0.3
        assert after['targets'] == 1640 and after['failed'] == 0


def test_cli_errors_are_clear(campaign, tmp_path):
    _, poses, records, truth = campaign
    out = _run('simulate', '--poses', poses, '--out', tmp_path / 'x.csv')
    assert out.exit_code != 0 and 'exactly one of --truth and --random-machine' in out.output
    bad = tmp_path / 'bad.csv'
    bad.write_text('plane_z,kind,s1,s2,s3,x,y\n1015,home,773,773,773,0,0\n'
                   '1015,pose,780,790,800,1,2\n')
    out = _run('calibrate', bad, '--out', tmp_path / 'p.yaml')
    assert out.exit_code != 0 and 'equations for 19 identifiable parameters' in out.output
    assert not (tmp_path / 'p.yaml').exists()
    out = _run('simulate', '--truth', truth, '--poses', poses, '--noise', 'laplace:1',
               '--out', tmp_path / 'x.csv')
    assert out.exit_code != 0 and 'noise' in out.output
    out = _run('design', '--poses', 5, '--planes', '1015,abc', '--out', tmp_path / 'd.csv')
    assert out.exit_code != 0 and 'comma-separated' in out.output
    out = _run('calibrate', records, '--out', tmp_path / 'p.yaml', '--parameters', 'xf,bogus')
    assert out.exit_code != 0 and "unknown ['bogus']" in out.output
