"""Predicted distribution of the grid-maximum focus error (prediction module), no DDS."""
import dataclasses

import numpy as np
import pytest

from rps_calib.calibration.planning.design import optimal_design
from rps_calib.calibration.accuracy.evaluation import score_model
from rps_calib.calibration.identification.estimate import IdentificationOptions, identify
from rps_calib.calibration.campaign.noise import NoiseModel
from rps_calib.calibration.accuracy.prediction import (Posterior, exact_max_errors,
                                                       linear_max_errors, predict_fit,
                                                       predict_max_error, sensitivity)
from rps_calib.calibration.campaign.simulation import simulate_campaign
from rps_calib.calibration.studies.target_study import CoverageConfig, run_coverage
from rps_calib.model.parameters import TOLERANCES, ParameterSet

PLANES = (1015.0, 1215.0)


@pytest.fixture(scope='module')
def campaign():
    truth = ParameterSet.random(np.random.default_rng(41))
    design = optimal_design(20, PLANES, 'ioptimal')
    rng = np.random.default_rng(42)
    records = simulate_campaign(truth, design, NoiseModel('gauss', 0.2), rng).measurements
    fit = identify(records, IdentificationOptions(predict_accuracy=False))
    return truth, records, fit


def test_linearised_maximum_matches_full_kinematics(campaign):
    _, records, fit = campaign
    posterior = Posterior.from_fit(fit, records)
    draws = posterior.draw(12, np.random.default_rng(1))
    gains = [g[0] for g in sensitivity(fit.parameters, PLANES)]
    linear = linear_max_errors(gains, draws)
    exact = exact_max_errors(fit.parameters, draws, PLANES)
    assert linear.shape == exact.shape == (2, 12)
    assert np.all(linear > 0.01)
    np.testing.assert_allclose(linear, exact, rtol=0.03)


def test_quantiles_are_ordered_and_scale_with_the_noise(campaign):
    _, records, fit = campaign
    base = predict_max_error(Posterior.from_fit(fit, records, noise_std=0.2), PLANES,
                             confidence=0.99)
    for plane in base.planes:
        assert 0.0 < plane.p50 < plane.p95 < plane.bound
        assert plane.failed == 0 and plane.targets == 1640
    known = Posterior.from_fit(fit, records, noise_std=0.2)
    assert known.dof is None
    np.testing.assert_allclose(known.identified, fit.covariance * (0.2 / fit.sigma) ** 2)
    # Without the prior, twice the noise is twice every quantile (same draws).
    bare = Posterior(fit.parameters, known.identified, np.zeros((21, 21)))
    double = Posterior(fit.parameters, 4.0 * known.identified, np.zeros((21, 21)))
    a, b = (predict_max_error(p, PLANES, rng=np.random.default_rng(3)) for p in (bare, double))
    for pa, pb in zip(a.planes, b.planes):
        assert pb.p95 == pytest.approx(2.0 * pa.p95, rel=1e-9)
    assert a.meets(a.planes[1].bound + 1e-9) and not a.meets(0.5 * a.planes[0].p50)
    # An estimated noise with few degrees of freedom widens the tail.
    estimated = Posterior.from_fit(fit, records)
    assert estimated.dof == 2 * records.n_poses - fit.rank


def test_identify_predicts_with_the_one_prediction(campaign):
    """identify()'s predicted accuracy is predict_fit's, the numbers the nodes report."""
    _, records, _ = campaign
    with_prediction = identify(records, IdentificationOptions(z_weight=7.0))
    fit = identify(records, IdentificationOptions(z_weight=7.0, predict_accuracy=False))
    direct = predict_fit(fit, records, z_weight=7.0, planes=PLANES)
    assert with_prediction.predicted is not None
    for got, want in zip(with_prediction.predicted.planes, direct.planes):
        assert (got.p50, got.p95, got.bound) == pytest.approx((want.p50, want.p95, want.bound))
    same = predict_max_error(Posterior.from_fit(fit, records, z_weight=7.0), PLANES)
    assert direct.worst == pytest.approx(same.worst) == max(p.bound for p in same.planes)
    data = with_prediction.to_dict()['predicted_accuracy']
    assert data['worst_bound'] == pytest.approx(direct.worst)
    assert data['confidence'] == 0.95 and data['samples'] == 500


def test_nothing_identified_has_no_prediction(campaign):
    _, records, fit = campaign
    assert predict_fit(dataclasses.replace(fit, sigma=float('nan')), records) is None
    assert predict_fit(dataclasses.replace(fit, rank=0), records) is None


def test_prediction_tracks_the_truth(campaign):
    truth, records, fit = campaign
    prediction = predict_max_error(Posterior.from_fit(fit, records), PLANES)
    true = [s.stats()['max'] for s in score_model(truth, fit.parameters, PLANES)]
    for plane, value in zip(prediction.planes, true):
        assert 0.2 * plane.p50 < value < plane.p95 * 1.5


def test_bad_input_names_the_field(campaign):
    _, records, fit = campaign
    posterior = Posterior.from_fit(fit, records)
    with pytest.raises(ValueError, match='confidence'):
        predict_max_error(posterior, PLANES, confidence=1.0)
    with pytest.raises(ValueError, match='samples'):
        predict_max_error(posterior, PLANES, samples=5)
    with pytest.raises(ValueError, match='noise_std'):
        Posterior.from_fit(fit, records, noise_std=-0.1)


def test_unseen_translation_carries_no_predicted_error():
    model = ParameterSet.random(np.random.default_rng(4))
    translation = np.zeros(21)
    translation[[0, 3, 6]] = TOLERANCES[0]
    posterior = Posterior(model, np.zeros((21, 21)), np.outer(translation, translation))
    for plane in predict_max_error(posterior, PLANES, samples=50).planes:
        assert plane.p95 < 1e-6


def test_quick_coverage_study_reports_every_figure():
    result = run_coverage(CoverageConfig(machines=4, practical_repeats=1, sizes=(20,),
                                         samples=100))
    cell = result['sizes']['20']
    assert cell['all']['campaigns'] == 5 and cell['all']['refused'] == 0
    for name in ('measuring', 'highest'):
        figures = cell['all'][name]
        assert 0.0 <= figures['share_below_p50'] <= figures['coverage_p95'] <= 1.0
        assert 0.3 < figures['median_ratio'] < 3.0
    assert len(cell['campaigns']['random']) == 4
