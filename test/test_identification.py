"""Identification: recovery, identifiability, robustness, refusals, the result API."""
import json

import numpy as np
import pytest

from rps_calib.calibration.planning.design import random_design
from rps_calib.calibration.accuracy.evaluation import score_model
from rps_calib.calibration.identification.estimate import (CalibrationDataError,
                                                           IdentificationOptions, identify)
from rps_calib.model.kinematics import forward
from rps_calib.calibration.campaign.measurements import MeasurementSet
from rps_calib.calibration.campaign.noise import NoiseModel
from rps_calib.model.parameters import ANGLE_PARAMS, PARAM_NAMES, TOLERANCES, ParameterSet
from rps_calib.calibration.campaign.simulation import model_records as simulate_campaign

FAST = IdentificationOptions(predict_accuracy=False)


def _campaign(seed, poses=30, noise='none', planes=(1015.0,)):
    rng = np.random.default_rng(seed)
    truth = ParameterSet.random(rng)
    design = random_design(poses, planes=planes, rng=rng)
    return truth, simulate_campaign(truth, design, NoiseModel.parse(noise), rng).measurements


def _to_vector(file_units):
    vector = np.array(file_units, dtype=float)
    angles = [PARAM_NAMES.index(n) for n in ANGLE_PARAMS]
    vector[angles] = np.radians(vector[angles])
    return vector


def _record_residuals(vector, records, z_weight):
    """The record model written out independently of the library (FK only)."""
    focus = forward(vector, records.legs).focus
    pose = records.is_pose
    xy = focus[pose, :2] - focus[records.home_index[pose], :2] - records.table_xy[pose]
    return np.concatenate([xy.T.ravel(), z_weight * (focus[:, 2] - records.plane_z)])


@pytest.mark.parametrize('seed, planes', [(1, (1015.0,)), (2, (1015.0, 1215.0))])
def test_noise_free_records_recover_the_identifiable_part(seed, planes):
    truth, records = _campaign(seed, planes=planes)
    result = identify(records, FAST)
    assert result.success, result.message
    for plane in score_model(truth, result.parameters):
        assert plane.stats()['max'] < 1e-6
    # The difference is only the unidentifiable horizontal translation of the base.
    diff = result.parameters.vector - truth.vector
    for axis in range(2):
        column = diff[[axis, 3 + axis, 6 + axis]]
        np.testing.assert_allclose(column, column.mean(), atol=1e-6)
        assert abs(result.parameters.vector[[axis, 3 + axis, 6 + axis]].sum()) < 1e-9
    others = np.delete(diff, [0, 1, 3, 4, 6, 7])
    np.testing.assert_allclose(others, 0.0, atol=1e-5)
    assert result.rms_xy < 1e-9 and result.rank == 19


def test_unidentifiable_directions_match_numerical_null_space():
    truth, records = _campaign(3)
    result = identify(records, FAST)
    exact = [d for d in result.unidentifiable if d['std_bands'] is None]
    assert sorted(d['name'] for d in exact) == ['base translation x', 'base translation y']
    assert [d['expression'] for d in exact] == ['d1x + d2x + d3x', 'd1y + d2y + d3y']
    # Central-difference Jacobian of the record model (FK only) at the solution.
    x0 = result.parameters.vector
    h = 1e-4 * TOLERANCES
    jac = np.column_stack([
        (_record_residuals(x0 + h[j] * np.eye(21)[j], records, 10.0)
         - _record_residuals(x0 - h[j] * np.eye(21)[j], records, 10.0)) / 2.0
        for j in range(21)])
    _, s, vt = np.linalg.svd(jac, full_matrices=False)
    null = vt[s < 1e-9 * s[0]]
    assert null.shape[0] == len(exact) == 2
    reported = np.array([_to_vector(d['vector']) / TOLERANCES for d in exact])
    reported /= np.linalg.norm(reported, axis=1)[:, None]
    # Principal angles between the two subspaces are zero.
    cosines = np.linalg.svd(reported @ null.T, compute_uv=False)
    np.testing.assert_allclose(cosines, 1.0, atol=1e-6)


def test_noisy_calibration_beats_nominal_by_five():
    for seed in (4, 5, 6):
        truth, records = _campaign(seed, poses=30, noise='gauss:0.2')
        result = identify(records, FAST)
        before = score_model(truth, ParameterSet.nominal())[0].stats()['max']
        after = score_model(truth, result.parameters)[0].stats()['max']
        assert after < before / 5.0, (seed, before, after)
        assert 0.1 < result.sigma < 0.3


def test_noise_level_decides_what_is_identifiable():
    _, records = _campaign(7, poses=40, noise='gauss:0.2')
    result = identify(records, FAST)
    assert result.rank < 19
    names = [d['name'] for d in result.unidentifiable]
    assert names[:2] == ['base translation x', 'base translation y']
    # The leg offsets cannot be told from the joint heights at this noise.
    assert sum(name.startswith('joint') for name in names) == 3
    for direction in result.unidentifiable[2:]:
        assert direction['std_bands'] > 1.0
    for direction in result.weakest:
        assert direction['std_bands'] <= 1.0
    keep_all = identify(records, IdentificationOptions(predict_accuracy=False, std_limit=None))
    assert keep_all.rank == 19


def test_robust_option_rejects_and_names_an_outlier():
    truth, records = _campaign(8, poses=50, noise='gauss:0.2')
    xy = np.array(records.table_xy)
    bad = int(np.flatnonzero(records.is_pose)[17])
    xy[bad] += [5.0, 0.0]
    corrupted = MeasurementSet.from_arrays(records.plane_z, records.kind, records.legs, xy)
    plain = identify(corrupted, FAST)
    robust = identify(corrupted, IdentificationOptions(robust=True, predict_accuracy=False))
    assert [r['index'] for r in robust.rejected] == [bad]
    assert robust.rejected[0]['label'] == f'record {bad}'
    assert robust.rejected[0]['residual_mm'][0] == pytest.approx(-5.0, abs=0.8)
    assert f'record {bad}' in robust.message
    assert robust.n_records == len(records) - 1
    assert np.linalg.norm(robust.residuals[bad, :2]) > 4.0
    clean = identify(records, FAST)
    errors = {name: score_model(truth, r.parameters)[1].stats()['max']
              for name, r in (('plain', plain), ('robust', robust), ('clean', clean))}
    assert errors['robust'] < errors['plain']
    assert errors['robust'] < errors['clean'] + 0.05
    # No outlier: nothing rejected.
    assert identify(records, IdentificationOptions(robust=True,
                                                   predict_accuracy=False)).rejected == ()


def _records(legs, kinds=None, xy=None):
    n = len(legs)
    kinds = kinds or ['home'] + ['pose'] * (n - 1)
    return MeasurementSet.from_arrays([1015.0] * n, kinds, legs,
                                      np.zeros((n, 2)) if xy is None else xy)


def test_refuses_data_that_cannot_calibrate():
    _, records = _campaign(9, poses=5)
    with pytest.raises(CalibrationDataError, match='16 equations for 19 identifiable'):
        identify(records, FAST)
    home = records.legs[0]
    with pytest.raises(CalibrationDataError, match='no pose rows'):
        identify(_records([home]), FAST)
    _, records = _campaign(9, poses=2)
    pose = records.legs[1]
    with pytest.raises(CalibrationDataError, match='1 distinct pose rows'):
        identify(_records([home] + [pose] * 30), FAST)
    with pytest.raises(CalibrationDataError, match=r'record 2: legs .* outside the stroke'):
        identify(_records([home, pose, [700.0, 800.0, 800.0]] + [pose] * 10), FAST)
    with pytest.raises(TypeError, match='MeasurementSet'):
        identify({'legs': []}, FAST)
    with pytest.raises(ValueError, match='not finite'):
        _records([home, [np.nan, 800.0, 800.0]])


def test_result_is_json_able_in_file_units():
    _, records = _campaign(10, poses=25, noise='gauss:0.2')
    result = identify(records)
    data = json.loads(json.dumps(result.to_dict()))
    assert data['status'] == 'converged' and data['success'] is True
    assert set(data['parameters']) == set(PARAM_NAMES) == set(data['std'])
    assert data['std']['a1'] == pytest.approx(np.degrees(result.std[15]))
    assert data['identifiability']['rank'] == result.rank
    predicted = data['predicted_accuracy']
    assert len(predicted['planes']) == 2 and predicted['confidence'] == 0.95
    assert 'grid maximum' in predicted['meaning'] and predicted['samples'] == 500
    for plane in predicted['planes']:
        assert 0.0 < plane['p50'] < plane['p95'] <= plane['bound'] + 1e-12 < 1.0
    assert predicted['worst_bound'] == max(p['bound'] for p in predicted['planes'])
    assert data['residuals']['rms_xy_mm'] == pytest.approx(result.rms_xy)
    assert len(data['correlations']) == 5
    assert all(abs(c['rho']) <= 1.0 + 1e-9 for c in data['correlations'])


def test_callback_sees_iterations_and_can_cancel():
    _, records = _campaign(11, noise='gauss:0.2')
    seen = []
    result = identify(records, FAST, callback=lambda i, cost, rms: seen.append((i, cost, rms)))
    assert [s[0] for s in seen] == list(range(1, result.iterations + 1))
    assert seen[-1][2] == pytest.approx(result.rms_xy, rel=0.2)
    cancelled = identify(records, FAST, callback=lambda i, cost, rms: i < 2)
    assert cancelled.status == 'cancelled' and not cancelled.success
    assert cancelled.iterations == 2
    capped = identify(records, IdentificationOptions(max_iterations=1, predict_accuracy=False))
    assert capped.status == 'max_iterations'


def test_parameter_subset_and_finite_differences():
    truth = ParameterSet.from_dict({'xf': 3.0, 'yf': -2.0, 'zf': 1.5, 'dl2': 0.4})
    design = random_design(20, rng=np.random.default_rng(12))
    records = simulate_campaign(truth, design, rng=np.random.default_rng(0)).measurements
    options = IdentificationOptions(parameters=('zf', 'xf', 'yf', 'dl2'),
                                    predict_accuracy=False)
    result = identify(records, options)
    assert result.fitted == ('dl2', 'xf', 'yf', 'zf')
    np.testing.assert_allclose(result.parameters.vector, truth.vector, atol=1e-7)
    assert result.unidentifiable == ()
    assert result.std[0] == 0.0
    numeric = identify(records, IdentificationOptions(parameters=options.parameters,
                                                      predict_accuracy=False,
                                                      jacobian='3-point'))
    np.testing.assert_allclose(numeric.parameters.vector, truth.vector, atol=1e-6)
    with pytest.raises(ValueError, match="unknown \\['foo'\\]"):
        IdentificationOptions(parameters=('foo',))
    with pytest.raises(ValueError, match='max_iterations'):
        IdentificationOptions(max_iterations=0)
