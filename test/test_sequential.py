"""Sequential pose selection to an accuracy target (library and CLI), no DDS."""
import json

from click.testing import CliRunner
import numpy as np
import pytest

from rps_calib.calibration.planning.design import candidate_pool
from rps_calib.calibration.accuracy.evaluation import score_model
from rps_calib.calibration.identification.estimate import identify
from rps_calib.calibration.campaign.imperfections import Imperfections
from rps_calib.calibration.campaign.noise import NoiseModel
from rps_calib.calibration.planning.sequential import (SequentialOptions, SimulatedCollector,
                                                       calibrate_to_target, next_batch)
from rps_calib.calibration.quality.qualification import qualify, simulate_qualification
from rps_calib.cli import main
from rps_calib.model.parameters import ParameterSet

NOISE = NoiseModel('gauss', 0.2)


def _collector(seed):
    truth = ParameterSet.random(np.random.default_rng(seed))
    return truth, SimulatedCollector(truth, NOISE, np.random.default_rng(seed + 1))


def test_loop_stops_when_the_target_is_proven():
    truth, collector = _collector(11)
    reports = []
    result = calibrate_to_target(collector, SequentialOptions(target=0.2, budget=60),
                                 progress=reports.append)
    assert result.status == 'proven' and result.proven
    assert [r.batch for r in reports] == list(range(len(reports)))
    assert reports[0].poses == 12 and result.records.n_poses == reports[-1].poses
    assert all(b.poses - a.poses == 5 for a, b in zip(reports, reports[1:]))
    assert not any(r.proven for r in reports[:-1]) and reports[-1].proven
    assert all(p.bound <= 0.2 for p in result.prediction.planes)
    # Every plane homed once, then poses only.
    assert result.records.n_homes == 2
    true = [s.stats()['max'] for s in score_model(truth, result.fit.parameters)]
    assert max(true) <= 0.2
    json.dumps(result.to_dict())


def test_budget_ends_the_loop_not_proven():
    _, collector = _collector(12)
    result = calibrate_to_target(collector, SequentialOptions(target=0.01, budget=20,
                                                              batch=6))
    assert result.status == 'budget' and not result.proven
    assert [b.poses for b in result.batches] == [12, 18, 20]
    assert 'NOT proven' in result.message and 'predicted bound' in result.message


def test_cancel_keeps_every_record():
    _, collector = _collector(13)
    calls = []

    def should_stop():
        calls.append(1)
        return len(calls) > 3
    result = calibrate_to_target(collector, SequentialOptions(target=0.01),
                                 should_stop=should_stop)
    assert result.status == 'cancelled'
    assert result.records is collector.records and result.records.n_poses == 17
    assert result.fit is not None and len(result.batches) == 1


def test_next_batch_picks_fresh_reachable_poses_that_help():
    _, collector = _collector(14)
    options = SequentialOptions(target=0.1)
    from rps_calib.calibration.planning.design import optimal_design
    start = optimal_design(12, options.planes, 'ioptimal')
    records = collector.measure(start)
    fit = identify(records, options.identification)
    design, bounds = next_batch(fit, records, options, count=4, measured=[start])
    assert len(design) == 4 and len(bounds) == 2
    pool = candidate_pool(options.planes, params=fit.parameters)
    keys = set(zip(pool.plane_z, pool.tilt, pool.azimuth))
    started = set(zip(start.plane_z, start.tilt, start.azimuth))
    for pose in zip(design.plane_z, design.tilt, design.azimuth):
        assert pose in keys and pose not in started
    assert 'weighting' in design.comments[0]


@pytest.mark.parametrize('field, value', [('target', -0.1), ('confidence', 1.0),
                                          ('batch', 0), ('budget', 5), ('start', 3),
                                          ('noise_std', 0.0)])
def test_bad_options_name_the_field(field, value):
    args = dict(target=0.15)
    args[field] = value
    with pytest.raises(ValueError, match=field):
        SequentialOptions(**args)


def test_cli_runs_the_loop_and_plots(tmp_path):
    plot = tmp_path / 'p95.png'
    out = CliRunner().invoke(main, ['calibrate-to-target', '--random-machine', '5', '--target',
                                    '0.3', '--seed', '2', '--plot', str(plot), '--out',
                                    str(tmp_path / 'p.yaml')])
    assert out.exit_code == 0, out.output
    data = json.loads(out.stdout)
    assert data['status'] == 'proven' and data['poses'] >= 12
    assert data['batches'][-1]['proven'] and plot.stat().st_size > 1000
    assert len(data['true_max_mm']) == 2
    # (equal up to the last bit of the file's degrees-to-radians round trip)
    assert ParameterSet.from_yaml(tmp_path / 'p.yaml').to_dict() == pytest.approx(
        data['parameters'], rel=1e-12, abs=1e-15)
    bad = CliRunner().invoke(main, ['calibrate-to-target', '--random-machine', '5',
                                    '--target', '-1'])
    assert bad.exit_code != 0 and 'target' in bad.output


def test_target_study_quick(tmp_path):
    out = CliRunner().invoke(main, ['target-study', '--quick', '--out', str(tmp_path)])
    assert out.exit_code == 0, out.output
    data = json.loads(out.stdout)
    cell = data['targets']['0.3']
    assert cell['machines'] == 2 and cell['fixed']['poses'] == 20
    assert 12 <= cell['sequential']['poses_min'] <= cell['sequential']['poses_max'] <= 22
    assert 0.0 <= data['coverage']['20']['coverage_p95_both'] <= 1.0
    assert '| 0.3 | 2 | sequential |' in (tmp_path / 'target_study.md').read_text()


def _leg_scale_collector(seed, ppm):
    truth = ParameterSet.random(np.random.default_rng(seed))
    imperfections = Imperfections(leg_scale_ppm=(ppm, 0.0, 0.0))
    return truth, imperfections, SimulatedCollector(truth, NOISE, np.random.default_rng(seed),
                                                    imperfections=imperfections)


@pytest.mark.parametrize('qualified', [True, False])
def test_a_fit_the_model_does_not_explain_is_not_proven(qualified):
    """A leg scale error of 2000 ppm (a wrong screw lead): the bound meets a loose target,
    but the residuals carry the leg's pattern, so the loop stops not proven and says what
    was flagged and that leg scale factors explain it; with the qualified noise or, without
    a qualification, by the pattern test alone."""
    truth, imperfections, collector = _leg_scale_collector(21, 2000.0)
    q = (qualify(simulate_qualification(truth, noise=NOISE, imperfections=imperfections,
                                        rng=np.random.default_rng(5))) if qualified else None)
    # (30 start poses: the pattern test alone needs more records than the noise test)
    options = SequentialOptions(target=5.0, budget=40, start=30, qualification=q)
    result = calibrate_to_target(collector, options)
    assert result.status == 'inadequate' and not result.proven
    assert result.prediction.meets(5.0)                   # the bound alone would prove it
    assert 'not proven: the model does not explain the measurements' in result.message
    assert 'leg scale factors (leg 1' in result.message
    assert result.adequacy['flagged'] and result.adequacy['extension']['helps']
    assert 1 in result.adequacy['extension']['legs']
    assert not result.batches[-1].proven
    assert json.loads(json.dumps(result.to_dict()))['adequacy']['flagged']


def test_an_adequate_fit_with_a_qualification_is_proven():
    truth, imperfections, collector = _leg_scale_collector(22, 0.0)
    q = qualify(simulate_qualification(truth, noise=NOISE, rng=np.random.default_rng(6)))
    result = calibrate_to_target(collector, SequentialOptions(target=0.3, budget=60,
                                                              qualification=q))
    assert result.status == 'proven', result.message
    assert result.adequacy is not None and not result.adequacy['flagged']
    assert 'consistent with the qualified noise' in result.adequacy['message']


def test_cli_says_not_proven_when_the_model_does_not_explain_the_records(tmp_path):
    """calibrate-to-target --machine simulates the file's imperfections: a wrong screw lead
    (2000 ppm on leg 1) is flagged, and the verdict is not proven, whatever the bound."""
    import dataclasses

    from rps_calib.io.machine_file import load_machine_file
    machine = load_machine_file('config/machine_demo.yaml')
    path = tmp_path / 'lead.yaml'
    dataclasses.replace(machine, imperfections=Imperfections(
        leg_scale_ppm=(2000.0, 0.0, 0.0))).to_yaml(path)
    out = CliRunner().invoke(main, ['calibrate-to-target', '--machine', str(path), '--target',
                                    '5', '--start', '30', '--budget', '40', '--seed', '3'])
    assert out.exit_code == 0, out.output
    data = json.loads(out.stdout)
    assert data['status'] == 'inadequate' and not data['proven']
    assert 'not proven: the model does not explain the measurements' in data['message']
    assert data['adequacy']['flagged']
