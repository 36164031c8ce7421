"""Analytic focus Jacobians against central finite differences of forward()."""
import numpy as np
import pytest

from rps_calib.model.jacobians import focus_jacobians
from rps_calib.model.kinematics import KinematicsError, axis_from_tilt_azimuth, forward, inverse
from rps_calib.model.parameters import ANGLE_PARAMS, PARAM_INDEX, PARAM_NAMES, ParameterSet

DEG = np.pi / 180.0
ANGLE_COLS = [PARAM_INDEX[n] for n in ANGLE_PARAMS]


def _poses(p, rng, n):
    z = rng.uniform(1015.0, 1215.0, n)
    k = axis_from_tilt_azimuth(rng.uniform(0.0, 20.0, n) * DEG, rng.uniform(0, 2 * np.pi, n))
    return inverse(p, z, k).legs


def _rel_err(analytic, numeric):
    """Largest error per column relative to that column's largest entry (over poses)."""
    scale = np.abs(numeric).max(axis=(0, 1))
    return np.abs(analytic - numeric).max(axis=(0, 1)) / scale


@pytest.mark.parametrize('seed', range(3))
def test_dF_dparams_matches_central_differences(seed):
    rng = np.random.default_rng(seed)
    p = ParameterSet.random(rng)
    legs = _poses(p, rng, 40)
    F, _, dF_dp = focus_jacobians(p, legs)
    np.testing.assert_allclose(F, forward(p, legs).focus, atol=0)
    v = p.vector
    numeric = np.empty_like(dF_dp)
    for j in range(len(PARAM_NAMES)):
        step = 1e-6 if j in ANGLE_COLS else 1e-3
        vp, vm = v.copy(), v.copy()
        vp[j] += step
        vm[j] -= step
        numeric[:, :, j] = (forward(vp, legs).focus - forward(vm, legs).focus) / (2 * step)
    assert _rel_err(dF_dp, numeric).max() <= 1e-6


@pytest.mark.parametrize('seed', range(3))
def test_dF_dlegs_matches_central_differences(seed):
    rng = np.random.default_rng(10 + seed)
    p = ParameterSet.random(rng)
    legs = _poses(p, rng, 40)
    _, dF_ds, dF_dp = focus_jacobians(p, legs)
    numeric = np.empty_like(dF_ds)
    for i in range(3):
        lp, lm = legs.copy(), legs.copy()
        lp[:, i] += 1e-3
        lm[:, i] -= 1e-3
        numeric[:, :, i] = (forward(p, lp).focus - forward(p, lm).focus) / 2e-3
    assert _rel_err(dF_ds, numeric).max() <= 1e-6
    # a leg-length offset acts exactly like the leg input
    cols = [PARAM_INDEX[f'dl{i}'] for i in (1, 2, 3)]
    np.testing.assert_allclose(dF_dp[:, :, cols], dF_ds, atol=1e-12)


def test_focus_offsets_enter_along_the_platform_frame():
    rng = np.random.default_rng(20)
    p = ParameterSet.random(rng)
    legs = _poses(p, rng, 10)
    _, _, dF_dp = focus_jacobians(p, legs)
    frame = forward(p, legs).frame
    cols = [PARAM_INDEX[n] for n in ('xf', 'yf', 'zf')]
    np.testing.assert_allclose(dF_dp[:, :, cols], frame.transpose(0, 2, 1), atol=1e-12)


def test_shapes_and_single_row():
    F, dF_ds, dF_dp = focus_jacobians(None, [800.0, 850.0, 900.0])
    assert F.shape == (1, 3) and dF_ds.shape == (1, 3, 3) and dF_dp.shape == (1, 3, 21)
    np.testing.assert_allclose(F[0], [85.0204, 54.4414, 1069.4395], atol=1e-4)


def test_rows_without_assembly_raise():
    with pytest.raises(KinematicsError, match='row 1'):
        focus_jacobians(None, [[800.0, 850.0, 900.0], [850.0, 1200.0, 850.0]])
    with pytest.raises(ValueError, match='legs'):
        focus_jacobians(None, [[800.0, np.nan, 900.0]])
