"""Accuracy scoring over docs/model.md's grid."""
import numpy as np

from rps_calib.calibration.accuracy.evaluation import error_sensitivity, grid_angles, score_model
from rps_calib.model.parameters import TOLERANCES, ParameterSet


def test_grid_is_models_grid():
    tilt, azimuth = grid_angles()
    assert tilt.size == azimuth.size == 5 * 328
    np.testing.assert_allclose(np.unique(np.degrees(tilt)), [0, 5, 10, 15, 20])
    steps = np.diff(np.degrees(azimuth[:328]))
    np.testing.assert_allclose(steps, 1.1)
    assert np.degrees(azimuth).max() < 360.0


def test_perfect_model_scores_zero():
    truth = ParameterSet.random(np.random.default_rng(5))
    for plane in score_model(truth, truth):
        assert plane.stats()['max'] < 1e-9
        assert not plane.failed.any()


def test_nominal_model_of_random_machine_misses_by_millimetres():
    truth = ParameterSet.random(np.random.default_rng(6))
    measuring, highest = score_model(truth, ParameterSet.nominal())
    assert measuring.plane_z == 1015.0 and highest.plane_z == 1215.0
    stats = highest.stats()
    assert 0.5 < stats['max'] < 20.0
    assert stats['mean'] <= stats['p95'] <= stats['max']
    assert stats['worst_tilt_deg'] in (0.0, 5.0, 10.0, 15.0, 20.0)


def test_xy_error_is_relative_to_home_on_the_measuring_plane():
    # A horizontal translation of the whole base moves every focus alike; the
    # score (table offsets relative to home, absolute z) does not see it.
    truth = ParameterSet.random(np.random.default_rng(7))
    shifted = truth.vector
    shifted[[0, 3, 6]] += 1.5
    shifted[[1, 4, 7]] -= 0.7
    for plane in score_model(truth, ParameterSet.from_vector(shifted)):
        assert plane.stats()['max'] < 1e-8
    # A vertical shift is seen, in z only.
    lifted = truth.vector
    lifted[[2, 5, 8]] += 0.3
    for plane in score_model(truth, ParameterSet.from_vector(lifted)):
        np.testing.assert_allclose(plane.vectors[:, 2], -0.3, atol=2e-3)


def test_sensitivity_is_the_linearised_score():
    model = ParameterSet.random(np.random.default_rng(8))
    step = 1e-3 * TOLERANCES * np.random.default_rng(9).choice([-1.0, 1.0], TOLERANCES.size)
    truth = ParameterSet.from_vector(model.vector + step)
    exact = score_model(truth, model)
    linear = error_sensitivity(model)
    for plane, (_, _, jac, ok) in zip(exact, linear):
        assert ok.all()
        predicted = jac @ step
        scale = np.abs(plane.vectors).max()
        np.testing.assert_allclose(plane.vectors, predicted, atol=2e-3 * scale)
