"""Model adequacy: clean fits pass, an unmodelled leg scale error is flagged and named."""
import numpy as np
import pytest

from rps_calib.calibration.quality.adequacy import (assess_fit, check_adequacy, compare_extended,
                                                    table_directions)
from rps_calib.calibration.planning.design import random_design
from rps_calib.calibration.accuracy.evaluation import score_imperfect_model
from rps_calib.calibration.identification.estimate import IdentificationOptions, identify
from rps_calib.calibration.campaign.imperfections import Imperfections
from rps_calib.calibration.identification.leg_scale import identify_leg_scale
from rps_calib.calibration.campaign.noise import NoiseModel
from rps_calib.calibration.quality.qualification import qualify, simulate_qualification
from rps_calib.calibration.campaign.simulation import simulate_campaign
from rps_calib.model.parameters import ParameterSet

NOISE = NoiseModel('gauss', 0.2)


def _fit(imperfections, seed):
    rng = np.random.default_rng(seed)
    truth = ParameterSet.random(rng)
    q = qualify(simulate_qualification(truth, noise=NOISE, imperfections=imperfections,
                                       rng=rng))
    design = random_design(50, (1015.0, 1215.0), rng)
    records = simulate_campaign(truth, design, NOISE, rng,
                                imperfections=imperfections).measurements
    result = identify(records, IdentificationOptions(predict_accuracy=False,
                                                     z_weight=q.z_weight))
    return truth, q, records, result


def test_clean_machine_is_not_flagged():
    flagged = 0
    for seed in range(6):
        _, q, records, result = _fit(Imperfections(), seed)
        adequacy = check_adequacy(records, result.parameters, result.rank, q)
        flagged += adequacy.flagged
        assert adequacy.dof == 3 * 50 + 2 - result.rank
        assert 'consistent with the qualified noise' in adequacy.message or adequacy.flagged
    assert flagged <= 1


def test_leg_scale_error_is_flagged_named_and_fixed_by_the_extended_model():
    imperfections = Imperfections(leg_scale_ppm=(0.0, 2000.0, 0.0))
    truth, q, records, result = _fit(imperfections, 1)
    adequacy = check_adequacy(records, result.parameters, result.rank, q)
    assert adequacy.flagged and adequacy.ratio > 3.0
    assert 'pattern consistent with a leg scale error on leg 2' in adequacy.message
    best = adequacy.candidates[0]
    assert best['name'] == 'leg scale error on leg 2'
    assert 1500 < best['estimate'] < 2600
    extended = identify_leg_scale(records, result.parameters, q.campaign_noise, q.z_noise)
    assert abs(extended.leg_scale_ppm[1] - 2000.0) < 5 * extended.leg_scale_std_ppm[1] + 50
    after = check_adequacy(records, extended.parameters, extended.rank, q,
                           leg_scale=extended.leg_scale_ppm * 1e-6)
    assert not after.flagged
    verdict = compare_extended(adequacy, after)
    assert verdict['helps'] and 'leg scale factors helps' in verdict['message']
    before = max(s.stats()['max'] for s in score_imperfect_model(
        truth, result.parameters, imperfections))
    fixed = max(s.stats()['max'] for s in score_imperfect_model(
        truth, extended.parameters, imperfections, extended.leg_scale_ppm * 1e-6))
    assert before > 0.5 and fixed < 0.2


def test_assess_fit_tries_leg_scales_only_when_a_leg_scale_pattern_is_found():
    _, q, records, result = _fit(Imperfections(leg_scale_ppm=(900.0, 0.0, 0.0)), 2)
    report = assess_fit(records, result, q)
    assert report['adequacy']['flagged']
    assert set(report['leg_scale']) == {'all legs', 'leg 1'}
    best = report['leg_scale']['leg 1']
    assert best['verdict']['helps'] and best['fit']['identifiability']['scaled_legs'] == [1]
    assert abs(best['fit']['leg_scale_ppm'][0] - 900.0) < 200.0
    _, q, records, result = _fit(Imperfections(), 2)
    assert set(assess_fit(records, result, q)) == {'adequacy'}


def test_table_directions_follow_the_record_order():
    design = random_design(6, (1015.0,), np.random.default_rng(0))
    records = simulate_campaign(ParameterSet.nominal(), design,
                                rng=np.random.default_rng(0)).measurements
    directions = table_directions(records)
    steps = np.sign(np.diff(records.table_xy, axis=0))
    assert np.all(directions[1:][steps != 0] == steps[steps != 0])


def test_too_few_degrees_of_freedom_are_refused():
    _, q, records, result = _fit(Imperfections(), 0)
    with pytest.raises(ValueError, match='degrees of freedom'):
        check_adequacy(records.select(np.arange(8)), result.parameters, 30, q)
